//! A small software rasteriser for filmstrips of interaction sequences: a header with the
//! sequence's name and text, then `n` evenly spaced frames in two rows, a side view (x right,
//! z up, seen from −y) and a top view (x right, y up, seen from above). Each panel shows the floor
//! and a grid (0.5 m), the object mesh (flat-shaded triangles with a depth buffer), the skeleton
//! (thick bones coloured by side, joint dots; parts hidden behind the object are drawn faintly),
//! the waypoints, and contacts (hand and foot joints enlarged and coloured while in contact). The
//! top view also traces the whole path of the object and the pelvis.

use super::font;
use super::view::{self, palette, palette::Rgba, SequenceView};
use crate::atomic_file::write_atomic;
use crate::motion::features::Frame;
use crate::motion::skeleton::{joint, NUM_JOINTS};
use anyhow::{ensure, Context, Result};
use glam::{Vec2, Vec3};
use std::path::Path;

/// An RGB image, 8 bits per channel, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl Image {
    fn filled(width: u32, height: u32, c: Rgba) -> Image {
        let px = to_u8(c);
        Image { width, height, rgb: px.iter().copied().cycle().take((width * height * 3) as usize).collect() }
    }

    /// The colour of pixel (`x`, `y`); `None` outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> Option<[u8; 3]> {
        (x < self.width && y < self.height).then(|| {
            let i = ((y * self.width + x) * 3) as usize;
            [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
        })
    }

    /// `images` one above the other (all of the same width), e.g. two filmstrips to compare.
    pub fn stacked(images: &[Image]) -> Result<Image> {
        let first = images.first().context("no image to stack")?;
        ensure!(images.iter().all(|i| i.width == first.width), "stacked images must share a width ({:?})", images.iter().map(|i| i.width).collect::<Vec<_>>());
        Ok(Image { width: first.width, height: images.iter().map(|i| i.height).sum(), rgb: images.iter().flat_map(|i| i.rgb.iter().copied()).collect() })
    }

    /// PNG bytes.
    pub fn encode_png(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().context("cannot start the PNG")?;
        w.write_image_data(&self.rgb).context("cannot encode the PNG")?;
        w.finish().context("cannot finish the PNG")?;
        Ok(out)
    }

    /// Writes the image as a PNG file (atomically).
    pub fn write_png(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.encode_png()?)
    }
}

/// An RGBA palette colour as 8-bit RGB (alpha ignored).
pub fn to_u8(c: Rgba) -> [u8; 3] {
    [0, 1, 2].map(|i| (c[i].clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// Which projection a panel uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewKind {
    /// x to the right, z up, seen from −y (smaller y is nearer).
    Side,
    /// x to the right, y up, seen from above (larger z is nearer).
    Top,
}

/// An orthographic camera for one panel of the image.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub kind: ViewKind,
    /// Top-left corner of the panel and its size (px).
    pub origin_px: Vec2,
    pub size_px: Vec2,
    /// World (u, v) shown at the panel centre (m): (x, z) for side views, (x, y) for top views.
    pub centre_m: Vec2,
    pub px_per_m: f32,
}

impl Camera {
    /// (u, v, depth) of a world point for this view.
    fn uvd(&self, p: Vec3) -> Vec3 {
        match self.kind {
            ViewKind::Side => Vec3::new(p.x, p.z, p.y),
            ViewKind::Top => Vec3::new(p.x, p.y, -p.z),
        }
    }

    /// Image position (px, pixel centres at +0.5) and depth (m, smaller is nearer) of a world point.
    pub fn project(&self, p: Vec3) -> Vec3 {
        let q = self.uvd(p);
        let c = self.origin_px + self.size_px * 0.5;
        Vec3::new(c.x + (q.x - self.centre_m.x) * self.px_per_m, c.y - (q.y - self.centre_m.y) * self.px_per_m, q.z)
    }

    /// Pixel bounds of the panel: x0, y0 inclusive, x1, y1 exclusive.
    fn clip(&self) -> [i32; 4] {
        let o = self.origin_px;
        let e = o + self.size_px;
        [o.x as i32, o.y as i32, e.x as i32, e.y as i32]
    }
}

/// One panel of a filmstrip: which frame it shows and how.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Panel {
    pub frame: usize,
    pub camera: Camera,
}

/// A rendered filmstrip and the cameras used (so callers and tests can locate things in it).
#[derive(Clone, Debug)]
pub struct Filmstrip {
    pub image: Image,
    pub panels: Vec<Panel>,
}

/// Layout of a filmstrip.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilmstripOptions {
    /// Number of frames shown, evenly spaced from the first to the last.
    pub frames: usize,
    /// Width and height of one panel (px).
    pub panel_px: u32,
}

impl Default for FilmstripOptions {
    fn default() -> Self {
        FilmstripOptions { frames: 6, panel_px: 260 }
    }
}

const GAP_PX: u32 = 10;
const HEADER_PX: u32 = 60;
const TEXT_SCALE: u32 = 2;
/// Drawn sizes of bones, joint dots and contact markers: (metres, smallest px, largest px), so a
/// zoomed-out top view is not buried under markers.
const BONE_RADIUS: (f32, f32, f32) = (0.022, 1.2, 2.6);
const JOINT_RADIUS: (f32, f32, f32) = (0.024, 1.4, 2.8);
const CONTACT_RADIUS: (f32, f32, f32) = (0.05, 3.0, 5.5);

/// A size in pixels for this camera: `metres` scaled, clamped to [min, max] px.
fn radius_px(cam: &Camera, (metres, min, max): (f32, f32, f32)) -> f32 {
    (metres * cam.px_per_m).clamp(min, max)
}
const GRID_M: f32 = 0.5;
/// How strongly parts hidden behind the object still show (0 = not at all).
const XRAY: f32 = 0.3;
/// World direction towards the light for flat shading.
const LIGHT: Vec3 = Vec3::new(0.35, -0.55, 0.76);

/// Frame indices shown: `n` evenly spaced from the first to the last frame.
pub fn filmstrip_frames(len: usize, n: usize) -> Vec<usize> {
    match (len, n) {
        (0, _) | (_, 0) => Vec::new(),
        (_, 1) => vec![0],
        _ => (0..n).map(|i| ((i * (len - 1)) as f64 / (n - 1) as f64).round() as usize).collect(),
    }
}

/// Renders a filmstrip of `seq`.
pub fn filmstrip(seq: &SequenceView, opts: FilmstripOptions) -> Result<Filmstrip> {
    ensure!(!seq.frames.is_empty(), "sequence {} has no frames to render", seq.name);
    ensure!((1..=32).contains(&opts.frames), "--frames {} must be between 1 and 32", opts.frames);
    ensure!((64..=1024).contains(&opts.panel_px), "panel size {} px must be between 64 and 1024", opts.panel_px);
    seq.mesh.check().with_context(|| format!("object {} of sequence {}", seq.object, seq.name))?;
    let shown = filmstrip_frames(seq.frames.len(), opts.frames);
    let p = opts.panel_px;
    let width = shown.len() as u32 * (p + GAP_PX) + GAP_PX;
    let height = HEADER_PX + 2 * p + 2 * GAP_PX;
    let mut canvas = Canvas::new(width, height);
    draw_header(&mut canvas, seq);
    let side = SideFraming::new(seq, &shown, p as f32);
    let top = top_camera_framing(seq, p as f32);
    let mut panels = Vec::new();
    for (i, &t) in shown.iter().enumerate() {
        let x = (GAP_PX + i as u32 * (p + GAP_PX)) as f32;
        let size = Vec2::splat(p as f32);
        let side_cam = Camera { kind: ViewKind::Side, origin_px: Vec2::new(x, HEADER_PX as f32), size_px: size, centre_m: side.centre(seq, t), px_per_m: side.px_per_m };
        let top_cam = Camera { kind: ViewKind::Top, origin_px: Vec2::new(x, (HEADER_PX + p + GAP_PX) as f32), size_px: size, ..top };
        for cam in [side_cam, top_cam] {
            draw_panel(&mut canvas, seq, t, &cam);
            panels.push(Panel { frame: t, camera: cam });
        }
        let label = format!("frame {t}  {:.1} s", t as f32 / seq.fps);
        canvas.text(side_cam.origin_px + Vec2::new(6.0, 6.0), &label, palette::TEXT);
    }
    Ok(Filmstrip { image: canvas.image, panels })
}

fn draw_header(canvas: &mut Canvas, seq: &SequenceView) {
    let advance = ((font::GLYPH_W + 1) * TEXT_SCALE) as usize;
    let max_chars = (canvas.image.width - 2 * GAP_PX) as usize / advance;
    let mut line = format!("{} ({}): {}", seq.name, seq.object, seq.text);
    if line.chars().count() > max_chars {
        line = line.chars().take(max_chars.saturating_sub(3)).collect::<String>() + "...";
    }
    canvas.text(Vec2::new(GAP_PX as f32, 10.0), &line, palette::TEXT);
    draw_legend(canvas, Vec2::new(GAP_PX as f32, 34.0));
}

/// One row explaining the colours: a dot, then its meaning.
fn draw_legend(canvas: &mut Canvas, at: Vec2) {
    let items = [
        (palette::BONE_LEFT, "left side"),
        (palette::BONE_RIGHT, "right side"),
        (palette::HAND_CONTACT, "hand contact"),
        (palette::FOOT_CONTACT, "foot contact"),
        (palette::OBJECT, "object"),
        (palette::WAYPOINT, "waypoint x,y"),
        (palette::GOAL, "goal x,y,z"),
    ];
    let full = [0, 0, canvas.image.width as i32, canvas.image.height as i32];
    let advance = ((font::GLYPH_W + 1) * TEXT_SCALE) as f32;
    let mut x = at.x;
    for (rgba, label) in items {
        let dot = Vec3::new(x + 6.0, at.y + 7.0, 0.0);
        canvas.segment(full, dot, dot, 5.5, rgba, Depth::Overlay);
        canvas.text(Vec2::new(x + 16.0, at.y), label, palette::TEXT);
        x += 16.0 + advance * (label.len() as f32 + 2.0);
    }
}

/// Side views share one scale and vertical range; each is centred on its frame's content in x.
struct SideFraming {
    px_per_m: f32,
    centre_z: f32,
}

impl SideFraming {
    fn new(seq: &SequenceView, shown: &[usize], panel_px: f32) -> SideFraming {
        let (mut span_x, mut top_z) = (0.0f32, 1.0f32);
        for &t in shown {
            let (lo, hi) = content_bounds(seq, t);
            span_x = span_x.max(hi.x - lo.x);
            top_z = top_z.max(hi.z);
        }
        let bottom_z = -0.15;
        let top_z = top_z + 0.2;
        let px_per_m = (panel_px / (span_x + 0.5)).min(panel_px / (top_z - bottom_z));
        SideFraming { px_per_m, centre_z: 0.5 * (top_z + bottom_z) }
    }

    fn centre(&self, seq: &SequenceView, t: usize) -> Vec2 {
        let (lo, hi) = content_bounds(seq, t);
        Vec2::new(0.5 * (lo.x + hi.x), self.centre_z)
    }
}

/// Bounding box of a frame's joints and posed object.
fn content_bounds(seq: &SequenceView, t: usize) -> (Vec3, Vec3) {
    let f = &seq.frames[t];
    let pts = f.joint_pos.iter().copied().chain(seq.mesh.posed(f));
    pts.fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), p| (lo.min(p), hi.max(p)))
}

/// One top-view camera for all panels, showing the whole path: every frame's joints, the object
/// (centroid ± its radius) and the waypoints, with a margin.
fn top_camera_framing(seq: &SequenceView, panel_px: f32) -> Camera {
    let radius = seq.mesh.vertices.iter().map(|v| v.length()).fold(0.0f32, f32::max);
    let mut lo = Vec2::splat(f32::INFINITY);
    let mut hi = Vec2::splat(f32::NEG_INFINITY);
    for f in seq.frames {
        for p in &f.joint_pos {
            lo = lo.min(p.truncate());
            hi = hi.max(p.truncate());
        }
        lo = lo.min(f.obj_pos.truncate() - radius);
        hi = hi.max(f.obj_pos.truncate() + radius);
    }
    for w in &seq.waypoints {
        lo = lo.min(w.pos.truncate());
        hi = hi.max(w.pos.truncate());
    }
    let span = (hi - lo + 0.6).max(Vec2::splat(1.0));
    Camera {
        kind: ViewKind::Top,
        origin_px: Vec2::ZERO,
        size_px: Vec2::splat(panel_px),
        centre_m: 0.5 * (lo + hi),
        px_per_m: (panel_px / span.x).min(panel_px / span.y),
    }
}

fn draw_panel(canvas: &mut Canvas, seq: &SequenceView, t: usize, cam: &Camera) {
    let f = &seq.frames[t];
    canvas.fill(cam.clip(), palette::BACKGROUND);
    draw_grid(canvas, cam);
    if cam.kind == ViewKind::Top {
        draw_trails(canvas, seq, cam);
    }
    draw_waypoints(canvas, seq, cam);
    draw_object(canvas, seq, f, cam);
    draw_skeleton(canvas, f, cam);
}

/// Grid lines every [`GRID_M`] (twice that in zoomed-out top views), and in side views a darker
/// floor line at z = 0.
fn draw_grid(canvas: &mut Canvas, cam: &Camera) {
    let clip = cam.clip();
    let spacing = if cam.kind == ViewKind::Top && cam.px_per_m < 80.0 { 2.0 * GRID_M } else { GRID_M };
    let half = cam.size_px * 0.5 / cam.px_per_m;
    let lines = |lo: f32, hi: f32| {
        let first = (lo / spacing).ceil() as i32;
        let last = (hi / spacing).floor() as i32;
        (first..=last).map(move |k| k as f32 * spacing)
    };
    let (u0, u1) = (cam.centre_m.x - half.x, cam.centre_m.x + half.x);
    let (v0, v1) = (cam.centre_m.y - half.y, cam.centre_m.y + half.y);
    let far = f32::INFINITY;
    let at = |u: f32, v: f32| match cam.kind {
        ViewKind::Side => cam.project(Vec3::new(u, 0.0, v)),
        ViewKind::Top => cam.project(Vec3::new(u, v, 0.0)),
    };
    for u in lines(u0, u1) {
        canvas.segment(clip, at(u, v0).with_z(far), at(u, v1).with_z(far), 0.5, palette::GRID, Depth::Overlay);
    }
    for v in lines(v0, v1) {
        canvas.segment(clip, at(u0, v).with_z(far), at(u1, v).with_z(far), 0.5, palette::GRID, Depth::Overlay);
    }
    if cam.kind == ViewKind::Side {
        canvas.segment(clip, at(u0, 0.0).with_z(far), at(u1, 0.0).with_z(far), 1.2, palette::FLOOR, Depth::Overlay);
    }
}

/// Top views: the object's centroid path and the pelvis path over the whole sequence.
fn draw_trails(canvas: &mut Canvas, seq: &SequenceView, cam: &Camera) {
    let clip = cam.clip();
    let path = |canvas: &mut Canvas, pts: Vec<Vec3>, rgba: Rgba| {
        for w in pts.windows(2) {
            canvas.segment(clip, cam.project(w[0].with_z(0.0)), cam.project(w[1].with_z(0.0)), 0.9, rgba, Depth::Test);
        }
    };
    path(canvas, seq.frames.iter().map(|f| f.obj_pos).collect(), palette::TRAIL);
    path(canvas, seq.frames.iter().map(|f| f.joint_pos[joint::PELVIS]).collect(), palette::GRID);
}

fn draw_waypoints(canvas: &mut Canvas, seq: &SequenceView, cam: &Camera) {
    let clip = cam.clip();
    for w in &seq.waypoints {
        let (p, rgba, r) = if w.with_height { (w.pos, palette::GOAL, 5.0) } else { (w.pos.with_z(0.0), palette::WAYPOINT, 3.5) };
        let c = cam.project(p);
        canvas.segment(clip, c, c, r + 1.2, palette::BACKGROUND, Depth::Test);
        canvas.segment(clip, c, c, r, rgba, Depth::Test);
    }
}

fn draw_object(canvas: &mut Canvas, seq: &SequenceView, f: &Frame, cam: &Camera) {
    let clip = cam.clip();
    let world = seq.mesh.posed(f);
    let light = LIGHT.normalize();
    for tri in seq.mesh.triangles {
        let [a, b, c] = tri.map(|i| world[i as usize]);
        let n = (b - a).cross(c - a).normalize_or_zero();
        let shade = 0.5 + 0.5 * n.dot(light).abs();
        let base = palette::OBJECT;
        let rgba = [base[0] * shade, base[1] * shade, base[2] * shade, 1.0];
        canvas.triangle(clip, [a, b, c].map(|p| cam.project(p)), rgba);
    }
}

fn draw_skeleton(canvas: &mut Canvas, f: &Frame, cam: &Camera) {
    let clip = cam.clip();
    let px: [Vec3; NUM_JOINTS] = std::array::from_fn(|j| cam.project(f.joint_pos[j]));
    let (bone, dot, contact) = (radius_px(cam, BONE_RADIUS), radius_px(cam, JOINT_RADIUS), radius_px(cam, CONTACT_RADIUS));
    for (p, c) in view::bones() {
        canvas.segment(clip, px[p], px[c], bone, view::bone_color(c), Depth::Test);
    }
    for (j, &c) in px.iter().enumerate() {
        if view::contact_of(f, j).is_none() {
            canvas.segment(clip, c - Vec3::Z * 0.01, c - Vec3::Z * 0.01, dot, palette::JOINT, Depth::Test);
        }
    }
    for (j, &c) in px.iter().enumerate() {
        if view::contact_of(f, j).is_some() {
            canvas.segment(clip, c, c, contact + 1.2, palette::JOINT, Depth::Overlay);
            canvas.segment(clip, c, c, contact, view::joint_color(f, j), Depth::Overlay);
        }
    }
}

/// How a primitive meets the depth buffer.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Depth {
    /// Nearer than what is there: drawn and depth written; farther: drawn faintly ([`XRAY`]).
    Test,
    /// Drawn on top, depth untouched (grid, labels, contact markers).
    Overlay,
}

/// Image plus depth buffer (m, smaller is nearer).
struct Canvas {
    image: Image,
    depth: Vec<f32>,
}

impl Canvas {
    fn new(width: u32, height: u32) -> Canvas {
        Canvas { image: Image::filled(width, height, palette::BACKGROUND), depth: vec![f32::INFINITY; (width * height) as usize] }
    }

    fn fill(&mut self, clip: [i32; 4], rgba: Rgba) {
        let c = to_u8(rgba);
        for y in clip[1].max(0)..clip[3].min(self.image.height as i32) {
            for x in clip[0].max(0)..clip[2].min(self.image.width as i32) {
                let i = (y as u32 * self.image.width + x as u32) as usize;
                self.image.rgb[3 * i..3 * i + 3].copy_from_slice(&c);
                self.depth[i] = f32::INFINITY;
            }
        }
    }

    /// Blends `rgba` into pixel (x, y) with `coverage` (0..1) under the depth rule.
    fn shade(&mut self, x: i32, y: i32, depth: f32, coverage: f32, rgba: Rgba, mode: Depth) {
        let i = (y as u32 * self.image.width + x as u32) as usize;
        let alpha = match mode {
            Depth::Overlay => coverage,
            Depth::Test if depth <= self.depth[i] => {
                if coverage >= 0.5 {
                    self.depth[i] = depth;
                }
                coverage
            }
            Depth::Test => coverage * XRAY,
        };
        for (dst, src) in self.image.rgb[3 * i..3 * i + 3].iter_mut().zip(to_u8(rgba)) {
            let d = *dst as f32;
            *dst = (d + (src as f32 - d) * alpha).round() as u8;
        }
    }

    /// Pixel rows/columns of a box, clipped to the panel and the image.
    fn pixel_range(&self, clip: [i32; 4], lo: Vec2, hi: Vec2) -> (std::ops::Range<i32>, std::ops::Range<i32>) {
        let x0 = (lo.x.floor() as i32).max(clip[0]).max(0);
        let y0 = (lo.y.floor() as i32).max(clip[1]).max(0);
        let x1 = (hi.x.ceil() as i32 + 1).min(clip[2]).min(self.image.width as i32);
        let y1 = (hi.y.ceil() as i32 + 1).min(clip[3]).min(self.image.height as i32);
        (x0..x1.max(x0), y0..y1.max(y0))
    }

    /// A thick anti-aliased segment (a disc when `a == b`) between projected points, depth
    /// interpolated along it.
    fn segment(&mut self, clip: [i32; 4], a: Vec3, b: Vec3, radius_px: f32, rgba: Rgba, mode: Depth) {
        let (a2, b2) = (a.truncate(), b.truncate());
        let r = radius_px + 1.0;
        let (xs, ys) = self.pixel_range(clip, a2.min(b2) - r, a2.max(b2) + r);
        let ab = b2 - a2;
        let len2 = ab.length_squared();
        for y in ys {
            for x in xs.clone() {
                let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                let s = if len2 > 0.0 { ((p - a2).dot(ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
                let dist = (p - (a2 + ab * s)).length();
                let coverage = (radius_px + 0.5 - dist).clamp(0.0, 1.0);
                if coverage > 0.0 {
                    self.shade(x, y, a.z + (b.z - a.z) * s, coverage, rgba, mode);
                }
            }
        }
    }

    /// A filled, depth-tested triangle of projected points (either winding).
    fn triangle(&mut self, clip: [i32; 4], v: [Vec3; 3], rgba: Rgba) {
        let [a, b, c] = v.map(|p| p.truncate());
        let area = (b - a).perp_dot(c - a);
        if area.abs() < 1e-9 {
            return;
        }
        let (xs, ys) = self.pixel_range(clip, a.min(b).min(c), a.max(b).max(c));
        for y in ys {
            for x in xs.clone() {
                let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                let w0 = (c - b).perp_dot(p - b) / area;
                let w1 = (a - c).perp_dot(p - c) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                    let depth = w0 * v[0].z + w1 * v[1].z + w2 * v[2].z;
                    self.shade(x, y, depth, 1.0, rgba, Depth::Test);
                }
            }
        }
    }

    /// Text in the 5x7 font at [`TEXT_SCALE`], top-left corner at `at` (px).
    fn text(&mut self, at: Vec2, text: &str, rgba: Rgba) {
        let s = TEXT_SCALE as i32;
        let full = [0, 0, self.image.width as i32, self.image.height as i32];
        for (k, ch) in text.chars().enumerate() {
            let x0 = at.x as i32 + k as i32 * (font::GLYPH_W as i32 + 1) * s;
            for row in 0..font::GLYPH_H {
                for col in 0..font::GLYPH_W {
                    if font::is_set(ch, col, row) {
                        let lo = Vec2::new((x0 + col as i32 * s) as f32, at.y + (row as i32 * s) as f32);
                        let (xs, ys) = self.pixel_range(full, lo, lo + (s - 1) as f32);
                        for y in ys {
                            for x in xs.clone() {
                                self.shade(x, y, 0.0, 1.0, rgba, Depth::Overlay);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// One series of a line chart: its name, colour and (x, y) points.
pub type Series<'a> = (&'a str, Rgba, &'a [(f32, f32)]);

/// A line chart of named series of (x, y) points on shared axes, with the y range printed at the
/// left, the x range below and a legend; y is log-scaled when every value is positive and the
/// range spans more than a decade (loss curves).
pub fn line_plot(series: &[Series], x_label: &str, width: u32, height: u32) -> Result<Image> {
    let points = || series.iter().flat_map(|(_, _, p)| p.iter()).filter(|(x, y)| x.is_finite() && y.is_finite());
    anyhow::ensure!(points().next().is_some(), "nothing to plot: every series is empty");
    let (mut x0, mut x1, mut y0, mut y1) = (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
    for &(x, y) in points() {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let log = y0 > 0.0 && y1 / y0 > 10.0;
    let ty = |y: f32| if log { y.ln() } else { y };
    let (ly0, ly1) = (ty(y0), ty(y1).max(ty(y0) + 1e-6));
    let x1 = x1.max(x0 + 1e-6);
    let mut c = Canvas::new(width, height);
    let (left, right, top, bottom) = (90.0, width as f32 - 20.0, 20.0, height as f32 - 40.0);
    let to_px = |x: f32, y: f32| Vec3::new(left + (x - x0) / (x1 - x0) * (right - left), bottom - (ty(y) - ly0) / (ly1 - ly0) * (bottom - top), 0.0);
    let full = [0, 0, width as i32, height as i32];
    let axis = [0.5, 0.5, 0.5, 1.0];
    c.segment(full, Vec3::new(left, bottom, 0.0), Vec3::new(right, bottom, 0.0), 0.6, axis, Depth::Overlay);
    c.segment(full, Vec3::new(left, top, 0.0), Vec3::new(left, bottom, 0.0), 0.6, axis, Depth::Overlay);
    let ink = [0.1, 0.1, 0.1, 1.0];
    c.text(Vec2::new(4.0, top), &format!("{y1:.4}"), ink);
    c.text(Vec2::new(4.0, bottom - 14.0), &format!("{y0:.4}"), ink);
    c.text(Vec2::new(left, bottom + 8.0), &format!("{x0:.0}"), ink);
    let x_end = format!("{x1:.0} {x_label}");
    c.text(Vec2::new(right - 12.0 * x_end.len() as f32, bottom + 8.0), &x_end, ink);
    for (k, (name, rgba, pts)) in series.iter().enumerate() {
        for w in pts.windows(2) {
            c.segment(full, to_px(w[0].0, w[0].1), to_px(w[1].0, w[1].1), 1.0, *rgba, Depth::Overlay);
        }
        if let [only] = pts {
            c.segment(full, to_px(only.0, only.1), to_px(only.0, only.1), 2.5, *rgba, Depth::Overlay);
        }
        c.text(Vec2::new(left + 20.0 + 200.0 * k as f32, 4.0), name, *rgba);
    }
    Ok(c.image)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_plot_draws_each_series_in_its_colour() {
        let red = [1.0, 0.0, 0.0, 1.0];
        let img = line_plot(&[("a", red, &[(0.0, 1.0), (10.0, 1.0)])], "step", 200, 100).unwrap();
        let reds = img.rgb.chunks(3).filter(|p| p[0] > 200 && p[1] < 80 && p[2] < 80).count();
        assert!(reds > 100, "{reds} red pixels");
        assert!(line_plot(&[("a", red, &[])], "step", 200, 100).is_err());
    }

    #[test]
    fn frames_are_evenly_spaced_and_include_both_ends() {
        assert_eq!(filmstrip_frames(151, 6), vec![0, 30, 60, 90, 120, 150]);
        assert_eq!(filmstrip_frames(3, 6), vec![0, 0, 1, 1, 2, 2]);
        assert_eq!(filmstrip_frames(10, 1), vec![0]);
        assert!(filmstrip_frames(0, 6).is_empty());
    }

    #[test]
    fn triangle_fills_its_inside_only_and_respects_depth() {
        let mut c = Canvas::new(20, 20);
        let full = [0, 0, 20, 20];
        c.triangle(full, [Vec3::new(2.0, 2.0, 1.0), Vec3::new(18.0, 2.0, 1.0), Vec3::new(2.0, 18.0, 1.0)], [1.0, 0.0, 0.0, 1.0]);
        assert_eq!(c.image.pixel(4, 4), Some([255, 0, 0]));
        assert_eq!(c.image.pixel(16, 16), Some(to_u8(palette::BACKGROUND)));
        // A nearer blue triangle covers it; a farther green one only tints it.
        c.triangle(full, [Vec3::new(0.0, 0.0, 0.5), Vec3::new(10.0, 0.0, 0.5), Vec3::new(0.0, 10.0, 0.5)], [0.0, 0.0, 1.0, 1.0]);
        assert_eq!(c.image.pixel(3, 3), Some([0, 0, 255]));
        c.segment(full, Vec3::new(3.5, 3.5, 2.0), Vec3::new(3.5, 3.5, 2.0), 2.0, [0.0, 1.0, 0.0, 1.0], Depth::Test);
        let px = c.image.pixel(3, 3).expect("inside");
        assert!(px[1] > 0 && px[2] > 150, "farther disc drawn faintly over the blue: {px:?}");
    }
}
