//! MCAP logs for Foxglove: 3D scenes (`foxglove.SceneUpdate`), text (`foxglove.Log`) and scalar
//! curves, all JSON-encoded with `jsonschema` schemas, plus a file-level `Metadata` record.
//!
//! The file is written to a hidden temporary next to the target and renamed over it by
//! [`SceneWriter::finish`], so an interrupted run never leaves a half-written log under the real
//! name. Message log time = publish time = the time of the frame or sample (ns).

use super::foxglove::{self as fg, Color, LinePrimitive, Pose, SceneEntity, SceneUpdate, SpherePrimitive, TextPrimitive, TriangleListPrimitive};
use super::view::{self, palette, palette::Rgba, SequenceView};
use crate::atomic_file::PendingFile;
use crate::motion::skeleton::{joint, NUM_JOINTS};
use anyhow::{ensure, Context, Result};
use glam::{Quat, Vec3};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// The frame every entity lives in.
pub const WORLD_FRAME: &str = "world";
/// Topic of per-frame scenes written by [`write_sequence`].
pub const SCENE_TOPIC: &str = "/scene";
/// Topic of the sequence's text prompt.
pub const TEXT_TOPIC: &str = "/text";
/// Prefix of scalar curve topics: `/curves/<name>`.
pub const CURVE_PREFIX: &str = "/curves/";
/// Name of the file-level metadata record.
pub const METADATA_NAME: &str = "hoi-gpu";

/// What the file-level metadata records about a log.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RecordingInfo {
    /// Program and version that wrote the data, e.g. `hoi-gpu synth 0.1.0`.
    pub generator: String,
    pub seed: Option<u64>,
    pub sequence: Option<String>,
    pub object: Option<String>,
    /// Further key/value pairs (e.g. checkpoint, step).
    pub extra: BTreeMap<String, String>,
}

impl RecordingInfo {
    fn to_metadata(&self) -> BTreeMap<String, String> {
        let mut m = self.extra.clone();
        m.insert("generator".into(), self.generator.clone());
        m.insert("writer".into(), format!("hoi-gpu {}", env!("CARGO_PKG_VERSION")));
        if let Some(s) = self.seed {
            m.insert("seed".into(), s.to_string());
        }
        if let Some(s) = &self.sequence {
            m.insert("sequence".into(), s.clone());
        }
        if let Some(o) = &self.object {
            m.insert("object".into(), o.clone());
        }
        m
    }
}

/// A 3D scene for one instant: entities of lines, spheres, meshes and texts in [`WORLD_FRAME`].
#[derive(Clone, Debug, Default)]
pub struct Scene {
    entities: Vec<SceneEntity>,
}

fn color(c: Rgba) -> Color {
    Color::rgba(c)
}

impl Scene {
    pub fn new() -> Scene {
        Scene::default()
    }

    /// Line segments `segments[i] = (a, b)` as one LINE_LIST, `thickness_m` wide; `colors[i]`
    /// colours segment i (or `colors` has one entry for all).
    pub fn lines(&mut self, id: &str, segments: &[(Vec3, Vec3)], colors: &[Rgba], thickness_m: f32) -> &mut Self {
        let per_point: Vec<Color> = if colors.len() == segments.len() {
            colors.iter().flat_map(|c| [color(*c), color(*c)]).collect()
        } else {
            Vec::new()
        };
        let mut e = SceneEntity::new(id, WORLD_FRAME);
        e.lines.push(LinePrimitive {
            kind: fg::LINE_LIST,
            pose: Pose::identity(),
            thickness: thickness_m as f64,
            scale_invariant: false,
            points: segments.iter().flat_map(|(a, b)| [(*a).into(), (*b).into()]).collect(),
            color: color(colors.first().copied().unwrap_or(palette::BONE_CENTRE)),
            colors: per_point,
            indices: Vec::new(),
        });
        self.entities.push(e);
        self
    }

    /// Spheres at `centres` with diameters `diameters_m[i]` and colours `colors[i]` (the three
    /// lists pair up; entries past the shortest are ignored).
    pub fn spheres(&mut self, id: &str, centres: &[Vec3], diameters_m: &[f32], colors: &[Rgba]) -> &mut Self {
        let mut e = SceneEntity::new(id, WORLD_FRAME);
        e.spheres = centres
            .iter()
            .zip(diameters_m.iter().zip(colors))
            .map(|(c, (d, col))| SpherePrimitive { pose: Pose::new(*c, Quat::IDENTITY), size: Vec3::splat(*d).into(), color: color(*col) })
            .collect();
        self.entities.push(e);
        self
    }

    /// A triangle mesh given in its rest frame, placed at `position` / `rotation`.
    pub fn mesh(&mut self, id: &str, vertices: &[Vec3], triangles: &[[u32; 3]], position: Vec3, rotation: Quat, rgba: Rgba) -> &mut Self {
        let mut e = SceneEntity::new(id, WORLD_FRAME);
        e.triangles.push(TriangleListPrimitive {
            pose: Pose::new(position, rotation),
            points: vertices.iter().map(|v| (*v).into()).collect(),
            color: color(rgba),
            colors: Vec::new(),
            indices: triangles.iter().flatten().copied().collect(),
        });
        self.entities.push(e);
        self
    }

    /// A billboard text label at `position`, `size_px` pixels high.
    pub fn text(&mut self, id: &str, position: Vec3, text: &str, size_px: f32) -> &mut Self {
        let mut e = SceneEntity::new(id, WORLD_FRAME);
        e.texts.push(TextPrimitive {
            pose: Pose::new(position, Quat::IDENTITY),
            billboard: true,
            font_size: size_px as f64,
            scale_invariant: true,
            color: color(palette::TEXT),
            text: text.to_string(),
        });
        self.entities.push(e);
        self
    }

    fn update_at(&self, t_ns: u64) -> SceneUpdate {
        let stamp = fg::Time::from_ns(t_ns);
        let entities = self.entities.iter().cloned().map(|mut e| {
            e.timestamp = stamp;
            e
        });
        SceneUpdate { deletions: Vec::new(), entities: entities.collect() }
    }
}

/// Streams Foxglove messages into an MCAP file (see the module doc).
pub struct SceneWriter {
    /// `None` once finished.
    writer: Option<mcap::Writer<BufWriter<File>>>,
    /// The temporary that becomes the log on `finish`; dropped unfinished, it is removed, so no
    /// partial file is left behind.
    pending: Option<PendingFile>,
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, u16>,
    sequence: u32,
}

impl SceneWriter {
    /// Starts a log at `path` (its folder must exist) and records `info` as file metadata.
    pub fn create(path: &Path, info: &RecordingInfo) -> Result<SceneWriter> {
        let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        ensure!(dir.is_dir(), "cannot write {}: folder {} does not exist (create it first)", path.display(), dir.display());
        let (pending, file) = PendingFile::create(path)?;
        let options = mcap::WriteOptions::new().library(format!("hoi-gpu {}", env!("CARGO_PKG_VERSION")));
        let mut w = SceneWriter {
            writer: Some(options.create(BufWriter::new(file)).context("cannot start the MCAP file")?),
            pending: Some(pending),
            schemas: HashMap::new(),
            channels: HashMap::new(),
            sequence: 0,
        };
        for (name, schema) in [(fg::SCENE_UPDATE, fg::scene_update_schema()), (fg::LOG, fg::log_schema()), (fg::SCALAR, fg::scalar_schema())] {
            let id = w.mcap()?.add_schema(name, "jsonschema", schema.to_string().as_bytes())?;
            w.schemas.insert(name, id);
        }
        w.mcap()?.write_metadata(&mcap::records::Metadata { name: METADATA_NAME.into(), metadata: info.to_metadata() })?;
        Ok(w)
    }

    fn mcap(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>> {
        self.writer.as_mut().context("the MCAP file was already finished")
    }

    /// Declares `topic` with extra channel metadata (call before its first message to attach the
    /// metadata; otherwise it is declared without).
    pub fn declare(&mut self, topic: &str, schema: &'static str, metadata: BTreeMap<String, String>) -> Result<u16> {
        if let Some(&id) = self.channels.get(topic) {
            return Ok(id);
        }
        let schema_id = *self.schemas.get(schema).with_context(|| format!("unknown schema {schema}"))?;
        let id = self.mcap()?.add_channel(schema_id, topic, "json", &metadata)?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    fn write_json<T: Serialize>(&mut self, topic: &str, schema: &'static str, t_ns: u64, msg: &T) -> Result<()> {
        let channel_id = self.declare(topic, schema, BTreeMap::new())?;
        let data = serde_json::to_vec(msg)?;
        self.sequence += 1;
        let header = mcap::records::MessageHeader { channel_id, sequence: self.sequence, log_time: t_ns, publish_time: t_ns };
        self.mcap()?.write_to_known_channel(&header, &data).with_context(|| format!("cannot write a message on {topic}"))
    }

    /// Writes `scene` on `topic` at time `t_ns` (every entity gets that timestamp).
    pub fn write_scene(&mut self, topic: &str, t_ns: u64, scene: &Scene) -> Result<()> {
        self.write_json(topic, fg::SCENE_UPDATE, t_ns, &scene.update_at(t_ns))
    }

    /// Writes an INFO log line on `topic`.
    pub fn write_log(&mut self, topic: &str, t_ns: u64, message: &str) -> Result<()> {
        let msg = fg::Log { timestamp: fg::Time::from_ns(t_ns), level: fg::LOG_INFO, message: message.into(), name: "hoi-gpu".into(), file: String::new(), line: 0 };
        self.write_json(topic, fg::LOG, t_ns, &msg)
    }

    /// Writes one sample of the curve `name` on `/curves/<name>`.
    pub fn write_scalar(&mut self, name: &str, t_ns: u64, value: f64) -> Result<()> {
        ensure!(value.is_finite(), "curve {name} got a non-finite value {value} at {t_ns} ns");
        self.write_json(&format!("{CURVE_PREFIX}{name}"), fg::SCALAR, t_ns, &fg::Scalar { value })
    }

    /// Completes the file (summary, indexes) and moves it to its final name.
    pub fn finish(mut self) -> Result<PathBuf> {
        let mut w = self.writer.take().context("the MCAP file was already finished")?;
        w.finish().context("cannot finish the MCAP file")?;
        let file = w.into_inner().into_inner().map_err(|e| e.into_error()).context("cannot flush the MCAP file")?;
        self.pending.take().context("the MCAP file was already finished")?.commit(file)
    }
}

/// Sizes (m) of the drawn skeleton.
const BONE_THICKNESS_M: f32 = 0.025;
const JOINT_DIAMETER_M: f32 = 0.045;
const CONTACT_DIAMETER_M: f32 = 0.08;
const WAYPOINT_DIAMETER_M: f32 = 0.07;

/// The scene of frame `t` of a sequence: bones (one LINE_LIST), joints (spheres, contact joints
/// larger and coloured), the posed object mesh, waypoints and the text above the head.
pub fn sequence_scene(seq: &SequenceView, t: usize) -> Scene {
    let f = &seq.frames[t];
    let mut scene = Scene::new();
    let (segments, colors): (Vec<_>, Vec<_>) =
        view::bones().map(|(p, c)| ((f.joint_pos[p], f.joint_pos[c]), view::bone_color(c))).unzip();
    scene.lines("skeleton", &segments, &colors, BONE_THICKNESS_M);
    let sizes: Vec<f32> = (0..NUM_JOINTS)
        .map(|j| if view::contact_of(f, j).is_some() { CONTACT_DIAMETER_M } else { JOINT_DIAMETER_M })
        .collect();
    let joint_colors: Vec<Rgba> = (0..NUM_JOINTS).map(|j| view::joint_color(f, j)).collect();
    scene.spheres("joints", &f.joint_pos, &sizes, &joint_colors);
    scene.mesh("object", seq.mesh.vertices, seq.mesh.triangles, f.obj_pos, seq.object_rotation(t), palette::OBJECT);
    let centres: Vec<Vec3> = seq.waypoints.iter().map(|w| if w.with_height { w.pos } else { w.pos.with_z(0.0) }).collect();
    let colors: Vec<Rgba> = seq.waypoints.iter().map(|w| if w.with_height { palette::GOAL } else { palette::WAYPOINT }).collect();
    scene.spheres("waypoints", &centres, &vec![WAYPOINT_DIAMETER_M; centres.len()], &colors);
    if !seq.text.is_empty() {
        scene.text("text", f.joint_pos[joint::HEAD] + Vec3::Z * 0.35, seq.text, 14.0);
    }
    scene
}

/// Counts of what [`write_sequence`] wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SequenceLogSummary {
    pub scenes: usize,
    pub bytes: u64,
}

/// Writes a whole sequence to `path`: one scene per frame on [`SCENE_TOPIC`] at the frame's time,
/// the text on [`TEXT_TOPIC`] at time 0, and `info` as file metadata.
pub fn write_sequence(path: &Path, info: &RecordingInfo, seq: &SequenceView) -> Result<SequenceLogSummary> {
    write_sequence_with_ghost(path, info, seq, None)
}

/// Topic of the reference shown next to a simulated motion (`hoi-gpu track --mcap`).
pub const GHOST_TOPIC: &str = "/reference";

/// [`write_sequence`], plus (with `ghost`) a second sequence on [`GHOST_TOPIC`] at the same
/// times (frames past its end are not drawn), e.g. the reference a simulation tracked.
pub fn write_sequence_with_ghost(path: &Path, info: &RecordingInfo, seq: &SequenceView, ghost: Option<&SequenceView>) -> Result<SequenceLogSummary> {
    ensure!(!seq.frames.is_empty(), "sequence {} has no frames", seq.name);
    ensure!(seq.fps > 0.0 && seq.fps.is_finite(), "sequence {} has frame rate {} fps", seq.name, seq.fps);
    seq.mesh.check().with_context(|| format!("object {} of sequence {}", seq.object, seq.name))?;
    let mut w = SceneWriter::create(path, info)?;
    let channel_meta = BTreeMap::from([
        ("frame_id".to_string(), WORLD_FRAME.to_string()),
        ("fps".to_string(), seq.fps.to_string()),
        ("units".to_string(), "m, z up".to_string()),
        ("sequence".to_string(), seq.name.to_string()),
        ("object".to_string(), seq.object.to_string()),
    ]);
    w.declare(SCENE_TOPIC, fg::SCENE_UPDATE, channel_meta.clone())?;
    if ghost.is_some() {
        w.declare(GHOST_TOPIC, fg::SCENE_UPDATE, channel_meta)?;
    }
    w.declare(TEXT_TOPIC, fg::LOG, BTreeMap::from([("sequence".to_string(), seq.name.to_string())]))?;
    w.write_log(TEXT_TOPIC, 0, seq.text)?;
    for t in 0..seq.frames.len() {
        w.write_scene(SCENE_TOPIC, seq.frame_time_ns(t), &sequence_scene(seq, t))?;
        if let Some(g) = ghost.filter(|g| t < g.frames.len()) {
            w.write_scene(GHOST_TOPIC, seq.frame_time_ns(t), &sequence_scene(g, t))?;
        }
    }
    let path = w.finish()?;
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    Ok(SequenceLogSummary { scenes: seq.frames.len(), bytes })
}
