//! The 220-float frame vector of DATA.md (world coordinates, CHOIS order) and its decoded form;
//! the canonical frame of a training window ([`CanonicalFrame`]) and the min-max normalisation of
//! positions with training-set statistics ([`PositionNormalizer`]).

use super::rotation::{mat3_from_6d, mat3_from_rows, mat3_to_6d, mat3_to_rows};
use super::skeleton::{joint, NUM_JOINTS, NUM_ROT_JOINTS};
use crate::atomic_file::write_atomic;
use anyhow::{bail, ensure, Context, Result};
use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};
use std::ops::Range;
use std::path::Path;

/// Floats per frame.
pub const FRAME_DIM: usize = 220;
/// Object centroid position (m).
pub const OBJ_POS: Range<usize> = 0..3;
/// Object rotation matrix, row-major (world from the object's rest pose).
pub const OBJ_ROT: Range<usize> = 3..12;
/// 24 joint positions (m).
pub const JOINT_POS: Range<usize> = 12..84;
/// 22 global joint rotations in 6D (first two rows).
pub const JOINT_ROT6D: Range<usize> = 84..216;
/// Contact labels in {0, 1}: left hand, right hand, left foot, right foot.
pub const CONTACT: Range<usize> = 216..220;
/// Contact label order.
pub const CONTACT_NAMES: [&str; 4] = ["left_hand", "right_hand", "left_foot", "right_foot"];

/// One decoded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub obj_pos: Vec3,
    pub obj_rot: Mat3,
    pub joint_pos: [Vec3; NUM_JOINTS],
    pub joint_rot: [Mat3; NUM_ROT_JOINTS],
    pub contact: [f32; 4],
}

impl Frame {
    /// Encodes into the 220-float layout.
    pub fn to_vector(&self) -> [f32; FRAME_DIM] {
        let mut v = [0.0; FRAME_DIM];
        v[OBJ_POS].copy_from_slice(&self.obj_pos.to_array());
        v[OBJ_ROT].copy_from_slice(&mat3_to_rows(self.obj_rot));
        for (j, p) in self.joint_pos.iter().enumerate() {
            let o = JOINT_POS.start + 3 * j;
            v[o..o + 3].copy_from_slice(&p.to_array());
        }
        for (j, r) in self.joint_rot.iter().enumerate() {
            let o = JOINT_ROT6D.start + 6 * j;
            v[o..o + 6].copy_from_slice(&mat3_to_6d(*r));
        }
        v[CONTACT].copy_from_slice(&self.contact);
        v
    }

    /// Decodes a 220-float slice; rotations go through Gram-Schmidt so they are proper even when
    /// the vector came from a network.
    pub fn from_vector(v: &[f32]) -> anyhow::Result<Frame> {
        anyhow::ensure!(v.len() == FRAME_DIM, "frame vector has {} floats, expected {FRAME_DIM}", v.len());
        let vec3 = |o: usize| Vec3::new(v[o], v[o + 1], v[o + 2]);
        let mut rows = [0.0; 9];
        rows.copy_from_slice(&v[OBJ_ROT]);
        let joint_pos = std::array::from_fn(|j| vec3(JOINT_POS.start + 3 * j));
        let joint_rot = std::array::from_fn(|j| {
            let o = JOINT_ROT6D.start + 6 * j;
            let mut d = [0.0; 6];
            d.copy_from_slice(&v[o..o + 6]);
            mat3_from_6d(&d)
        });
        let mut contact = [0.0; 4];
        contact.copy_from_slice(&v[CONTACT]);
        Ok(Frame { obj_pos: vec3(0), obj_rot: mat3_from_rows(&rows), joint_pos, joint_rot, contact })
    }

    /// Position of joint `j` read straight from a frame vector.
    pub fn joint_from_vector(v: &[f32], j: usize) -> Vec3 {
        let o = JOINT_POS.start + 3 * j;
        Vec3::new(v[o], v[o + 1], v[o + 2])
    }
}

/// Number of whole frames in `frames`; an error unless it is a positive multiple of 220 floats.
pub fn frame_count(frames: &[f32]) -> Result<usize> {
    ensure!(!frames.is_empty() && frames.len().is_multiple_of(FRAME_DIM),
        "expected a positive multiple of {FRAME_DIM} floats (one frame vector each), got {}", frames.len());
    Ok(frames.len() / FRAME_DIM)
}

/// The canonical frame of a window: a rotation about world z by `yaw_rad` after moving the first
/// frame's pelvis to x = y = 0 (z kept), so that `canonical = Rz(yaw) · (world − origin)`.
///
/// Heading: the first frame's right_hip -> left_hip direction, projected on xy, is turned onto
/// +y, so a body whose hips are level faces +x. DATA.md words this as "pelvis -> left_hip"; our
/// rest offsets put the hips 2 cm behind the pelvis, which would turn a rest body 18° off +x, so
/// we use the hip-to-hip axis (what CHOIS's "across" vector does too).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CanonicalFrame {
    /// Rotation about world z (rad) from world to canonical axes.
    pub yaw_rad: f32,
    /// World x, y (m) of the first frame's pelvis: the canonical origin (z is not shifted).
    pub origin_xy_m: [f32; 2],
}

impl CanonicalFrame {
    /// The frame defined by the first frame of `window` (one or more 220-float frames).
    pub fn of_window(window: &[f32]) -> Result<CanonicalFrame> {
        frame_count(window)?;
        let pelvis = Frame::joint_from_vector(window, joint::PELVIS);
        let across = Frame::joint_from_vector(window, joint::LEFT_HIP) - Frame::joint_from_vector(window, joint::RIGHT_HIP);
        ensure!(across.x.hypot(across.y) > 1e-6,
            "cannot find the heading of the first frame: its hips lie on one vertical line (right_hip {:?}, left_hip {:?})",
            Frame::joint_from_vector(window, joint::RIGHT_HIP), Frame::joint_from_vector(window, joint::LEFT_HIP));
        let yaw_rad = std::f32::consts::FRAC_PI_2 - across.y.atan2(across.x);
        Ok(CanonicalFrame { yaw_rad, origin_xy_m: [pelvis.x, pelvis.y] })
    }

    fn origin(&self) -> Vec3 {
        Vec3::new(self.origin_xy_m[0], self.origin_xy_m[1], 0.0)
    }

    /// A world point (m) in canonical coordinates.
    pub fn point_to_canonical(&self, p: Vec3) -> Vec3 {
        Mat3::from_rotation_z(self.yaw_rad) * (p - self.origin())
    }

    /// A canonical point (m) in world coordinates.
    pub fn point_to_world(&self, p: Vec3) -> Vec3 {
        Mat3::from_rotation_z(-self.yaw_rad) * p + self.origin()
    }

    /// A world rotation (world from body) as a canonical one.
    pub fn rotation_to_canonical(&self, r: Mat3) -> Mat3 {
        Mat3::from_rotation_z(self.yaw_rad) * r
    }

    /// A canonical rotation as a world one.
    pub fn rotation_to_world(&self, r: Mat3) -> Mat3 {
        Mat3::from_rotation_z(-self.yaw_rad) * r
    }

    /// Rewrites world frames (object pose, joints, 6D rotations; contacts untouched) in canonical
    /// coordinates, in place.
    pub fn to_canonical(&self, frames: &mut [f32]) -> Result<()> {
        frame_count(frames)?;
        for f in frames.chunks_exact_mut(FRAME_DIM) {
            map_frame(f, self.yaw_rad, |p| self.point_to_canonical(p));
        }
        Ok(())
    }

    /// Inverse of [`CanonicalFrame::to_canonical`], in place.
    pub fn to_world(&self, frames: &mut [f32]) -> Result<()> {
        frame_count(frames)?;
        for f in frames.chunks_exact_mut(FRAME_DIM) {
            map_frame(f, -self.yaw_rad, |p| self.point_to_world(p));
        }
        Ok(())
    }
}

/// Applies `point` to every position and the z rotation by `yaw_rad` to every rotation. The
/// 6D rotations are mapped linearly (the first two rows of Rz·M depend only on the first two
/// rows of M), so even a non-orthonormal 6D vector from a network maps exactly and invertibly.
fn map_frame(f: &mut [f32], yaw_rad: f32, point: impl Fn(Vec3) -> Vec3) {
    let (s, c) = yaw_rad.sin_cos();
    for o in std::iter::once(OBJ_POS.start).chain(JOINT_POS.step_by(3)) {
        let p = point(Vec3::new(f[o], f[o + 1], f[o + 2]));
        f[o..o + 3].copy_from_slice(&p.to_array());
    }
    let mut rows = [0.0; 9];
    rows.copy_from_slice(&f[OBJ_ROT]);
    f[OBJ_ROT].copy_from_slice(&mat3_to_rows(Mat3::from_rotation_z(yaw_rad) * mat3_from_rows(&rows)));
    for o in JOINT_ROT6D.step_by(6) {
        let r0 = [f[o], f[o + 1], f[o + 2]];
        let r1 = [f[o + 3], f[o + 4], f[o + 5]];
        for k in 0..3 {
            f[o + k] = c * r0[k] - s * r1[k];
            f[o + 3 + k] = s * r0[k] + c * r1[k];
        }
    }
}

/// Moves a window into its canonical frame in place and returns that frame (for `to_world` later).
pub fn canonicalize(window: &mut [f32]) -> Result<CanonicalFrame> {
    let c = CanonicalFrame::of_window(window)?;
    c.to_canonical(window)?;
    Ok(c)
}

/// Frame-vector indices that hold positions (m): the object centroid, then the 24 joints.
pub fn position_indices() -> impl Iterator<Item = usize> {
    OBJ_POS.chain(JOINT_POS)
}

/// Number of position floats per frame (3 object + 72 joint).
pub const NUM_POSITION_DIMS: usize = 3 + 3 * NUM_JOINTS;

/// Smallest range (m) a position dimension is given, so a dimension that never moved in the
/// training set (e.g. a constant height) maps to a finite value instead of dividing by zero.
pub const MIN_POSITION_RANGE_M: f32 = 1e-3;

/// Per-dimension min-max normalisation of the 75 position floats of a frame to [-1, 1]
/// (`x' = 2 (x − min) / range − 1`, range = max(max − min, [`MIN_POSITION_RANGE_M`])), with the
/// statistics of the training windows. Rotations and contact labels are left as they are.
/// Saved as JSON next to a model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PositionNormalizer {
    format: String,
    frame_dim: usize,
    min_m: Vec<f32>,
    max_m: Vec<f32>,
}

impl PositionNormalizer {
    /// Format tag written into the JSON file and checked on load.
    pub const FORMAT: &'static str = "hoi-gpu position min-max v1";

    /// Statistics over every frame of every window (each a positive multiple of 220 floats).
    pub fn fit<'a>(windows: impl IntoIterator<Item = &'a [f32]>) -> Result<PositionNormalizer> {
        let mut min_m = vec![f32::INFINITY; NUM_POSITION_DIMS];
        let mut max_m = vec![f32::NEG_INFINITY; NUM_POSITION_DIMS];
        let mut frames = 0;
        for (w, window) in windows.into_iter().enumerate() {
            frames += frame_count(window).with_context(|| format!("window {w}"))?;
            for f in window.chunks_exact(FRAME_DIM) {
                for (k, i) in position_indices().enumerate() {
                    min_m[k] = min_m[k].min(f[i]);
                    max_m[k] = max_m[k].max(f[i]);
                }
            }
        }
        ensure!(frames > 0, "cannot fit position statistics: no training windows were given");
        let n = PositionNormalizer { format: Self::FORMAT.into(), frame_dim: FRAME_DIM, min_m, max_m };
        n.validate()?;
        Ok(n)
    }

    /// Per-dimension minimum (m), in [`position_indices`] order.
    pub fn min_m(&self) -> &[f32] {
        &self.min_m
    }

    /// Per-dimension maximum (m), in [`position_indices`] order.
    pub fn max_m(&self) -> &[f32] {
        &self.max_m
    }

    /// Maps the positions of `frames` to [-1, 1] (training-set range) in place.
    pub fn normalize(&self, frames: &mut [f32]) -> Result<()> {
        self.map(frames, |x, lo, range| 2.0 * (x - lo) / range - 1.0)
    }

    /// Inverse of [`PositionNormalizer::normalize`], in place.
    pub fn denormalize(&self, frames: &mut [f32]) -> Result<()> {
        self.map(frames, |x, lo, range| (x + 1.0) * 0.5 * range + lo)
    }

    fn map(&self, frames: &mut [f32], f: impl Fn(f32, f32, f32) -> f32) -> Result<()> {
        frame_count(frames)?;
        for frame in frames.chunks_exact_mut(FRAME_DIM) {
            for (k, i) in position_indices().enumerate() {
                let range = (self.max_m[k] - self.min_m[k]).max(MIN_POSITION_RANGE_M);
                frame[i] = f(frame[i], self.min_m[k], range);
            }
        }
        Ok(())
    }

    /// Writes the statistics as JSON (atomically).
    pub fn save(&self, path: &Path) -> Result<()> {
        write_atomic(path, serde_json::to_string_pretty(self)?.as_bytes())
    }

    /// Reads statistics written by [`PositionNormalizer::save`] and checks they fit this frame layout.
    pub fn load(path: &Path) -> Result<PositionNormalizer> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read position statistics {}", path.display()))?;
        let n: PositionNormalizer = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a position-statistics JSON file", path.display()))?;
        n.validate().with_context(|| format!("{} does not match this build's frame layout; re-fit the statistics on the training set", path.display()))?;
        Ok(n)
    }

    fn validate(&self) -> Result<()> {
        ensure!(self.format == Self::FORMAT, "format is `{}`, expected `{}`", self.format, Self::FORMAT);
        ensure!(self.frame_dim == FRAME_DIM, "statistics are for {}-float frames, expected {FRAME_DIM}", self.frame_dim);
        ensure!(self.min_m.len() == NUM_POSITION_DIMS && self.max_m.len() == NUM_POSITION_DIMS,
            "statistics have {} minima and {} maxima, expected {NUM_POSITION_DIMS} each", self.min_m.len(), self.max_m.len());
        for (k, (lo, hi)) in self.min_m.iter().zip(&self.max_m).enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                bail!("position dimension {k} has min {lo} and max {hi} (need finite values with min <= max)");
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_vector_round_trip() {
        let f = Frame {
            obj_pos: Vec3::new(1.0, 2.0, 0.3),
            obj_rot: Mat3::from_rotation_z(0.4),
            joint_pos: std::array::from_fn(|j| Vec3::splat(j as f32 * 0.1)),
            joint_rot: std::array::from_fn(|j| Mat3::from_rotation_x(j as f32 * 0.05)),
            contact: [1.0, 0.0, 1.0, 1.0],
        };
        let v = f.to_vector();
        let back = Frame::from_vector(&v).expect("220 floats");
        assert_eq!(back.joint_pos, f.joint_pos);
        assert!(back.obj_rot.abs_diff_eq(f.obj_rot, 1e-6));
        for j in 0..NUM_ROT_JOINTS {
            assert!(back.joint_rot[j].abs_diff_eq(f.joint_rot[j], 1e-5));
        }
        assert_eq!(Frame::joint_from_vector(&v, 5), f.joint_pos[5]);
        assert!(Frame::from_vector(&v[..219]).is_err());
    }

    use crate::motion::fk::forward;
    use crate::motion::skeleton::Skeleton;
    use crate::motion::test_support::{smooth_random_motion, Rng};
    use glam::Quat;

    /// Largest |a − b|; infinite when any value is not finite (a folded max would drop NaN).
    fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(x, y)| if x.is_finite() && y.is_finite() { (x - y).abs() } else { f32::INFINITY }).fold(0.0, f32::max)
    }

    #[test]
    fn canonical_to_world_is_the_identity() {
        let mut rng = Rng::new(21);
        for _ in 0..20 {
            let (_, world) = smooth_random_motion(&mut rng, 40);
            let mut frames = world.clone();
            let c = canonicalize(&mut frames).expect("valid window");
            assert!(max_abs_diff(&frames, &world) > 1e-2, "canonicalisation moved something");
            c.to_world(&mut frames).expect("valid window");
            assert!(max_abs_diff(&frames, &world) < 1e-4, "round trip {}", max_abs_diff(&frames, &world));
            let p = rng.vec3(3.0);
            assert!((c.point_to_world(c.point_to_canonical(p)) - p).length() < 1e-5);
        }
    }

    #[test]
    fn arbitrary_network_style_frames_round_trip_exactly() {
        // Not rotations at all: every float random. The map is linear, so it still inverts.
        let mut rng = Rng::new(26);
        let world: Vec<f32> = (0..3 * FRAME_DIM).map(|_| rng.range(-2.0, 2.0)).collect();
        let mut frames = world.clone();
        let c = canonicalize(&mut frames).expect("hips apart in xy");
        c.to_world(&mut frames).expect("valid window");
        assert!(max_abs_diff(&frames, &world) < 1e-5);
        assert_eq!(&frames[CONTACT], &world[CONTACT]);
    }

    #[test]
    fn canonical_window_keeps_the_rigid_geometry() {
        let mut rng = Rng::new(22);
        let (_, world) = smooth_random_motion(&mut rng, 10);
        let mut can = world.clone();
        let c = canonicalize(&mut can).expect("valid window");
        for (fw, fc) in world.chunks_exact(FRAME_DIM).zip(can.chunks_exact(FRAME_DIM)) {
            let (w, k) = (Frame::from_vector(fw).expect("frame"), Frame::from_vector(fc).expect("frame"));
            // Distances and heights are preserved; rotations and positions move together.
            assert!(((w.joint_pos[20] - w.obj_pos).length() - (k.joint_pos[20] - k.obj_pos).length()).abs() < 1e-5);
            assert!((w.joint_pos[15].z - k.joint_pos[15].z).abs() < 1e-6);
            assert!(c.rotation_to_canonical(w.joint_rot[7]).abs_diff_eq(k.joint_rot[7], 1e-5));
            assert!(c.rotation_to_canonical(w.obj_rot).abs_diff_eq(k.obj_rot, 1e-5));
            assert_eq!(w.contact, k.contact);
        }
    }

    #[test]
    fn first_canonical_frame_faces_plus_x_at_the_origin() {
        let mut rng = Rng::new(23);
        let skel = Skeleton::neutral();
        for _ in 0..20 {
            // Random heading for the pelvis, random limbs and spine; the hips stay level.
            let yaw = rng.range(-3.1, 3.1);
            let mut local: [Quat; NUM_ROT_JOINTS] = std::array::from_fn(|_| rng.small_rotation(0.8));
            local[0] = Quat::from_rotation_z(yaw);
            let root = Vec3::new(rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), 0.93);
            let pose = forward(&skel, root, &local);
            let frame = Frame {
                obj_pos: root + Vec3::X,
                obj_rot: Mat3::IDENTITY,
                joint_pos: pose.positions,
                joint_rot: pose.rotations.map(Mat3::from_quat),
                contact: [0.0; 4],
            };
            let mut v = frame.to_vector().to_vec();
            canonicalize(&mut v).expect("valid frame");
            let k = Frame::from_vector(&v).expect("frame");
            let forward_axis = k.joint_rot[0] * Vec3::X;
            assert!((forward_axis - Vec3::X).length() < 1e-5, "pelvis faces {forward_axis:?}");
            assert!(k.joint_pos[0].x.abs() < 1e-5 && k.joint_pos[0].y.abs() < 1e-5);
            assert!((k.joint_pos[0].z - 0.93).abs() < 1e-6, "height kept");
            let across = k.joint_pos[1] - k.joint_pos[2];
            assert!(across.x.abs() < 1e-5 && across.y > 0.0, "hips along +y: {across:?}");
        }
    }

    #[test]
    fn degenerate_or_malformed_windows_are_rejected() {
        assert!(CanonicalFrame::of_window(&[0.0; FRAME_DIM]).is_err(), "hips on one vertical");
        assert!(CanonicalFrame::of_window(&[0.0; 100]).is_err());
        let c = CanonicalFrame { yaw_rad: 0.1, origin_xy_m: [0.0, 0.0] };
        assert!(c.to_world(&mut [0.0; FRAME_DIM + 1]).is_err());
    }

    #[test]
    fn normalisation_maps_the_training_range_to_minus_one_one_and_back() {
        let mut rng = Rng::new(24);
        let windows: Vec<Vec<f32>> = (0..4).map(|_| smooth_random_motion(&mut rng, 30).1).collect();
        let n = PositionNormalizer::fit(windows.iter().map(|w| w.as_slice())).expect("fit");
        let mut lo = f32::INFINITY;
        let mut hi = f32::NEG_INFINITY;
        for w in &windows {
            let mut x = w.clone();
            n.normalize(&mut x).expect("normalize");
            for (f, original) in x.chunks_exact(FRAME_DIM).zip(w.chunks_exact(FRAME_DIM)) {
                for i in position_indices() {
                    lo = lo.min(f[i]);
                    hi = hi.max(f[i]);
                }
                assert_eq!(&f[JOINT_ROT6D], &original[JOINT_ROT6D], "rotations untouched");
            }
            n.denormalize(&mut x).expect("denormalize");
            assert!(max_abs_diff(&x, w) < 1e-5);
        }
        assert!((lo + 1.0).abs() < 1e-5 && (hi - 1.0).abs() < 1e-5, "range [{lo}, {hi}]");
    }

    #[test]
    fn normalisation_by_hand_values_and_constant_dimensions() {
        let mut a = [0.0; FRAME_DIM];
        let mut b = [0.0; FRAME_DIM];
        a[0] = 1.0;
        b[0] = 3.0;
        let n = PositionNormalizer::fit([a.as_slice(), b.as_slice()]).expect("fit");
        let mut x = [0.0; FRAME_DIM];
        x[0] = 2.5;
        x[1] = 0.0005;
        n.normalize(&mut x).expect("normalize");
        assert!((x[0] - 0.5).abs() < 1e-6, "2.5 in [1, 3] -> 0.5");
        assert!((x[1] - 0.0).abs() < 1e-6, "a constant dimension gets a 1 mm range");
        assert_eq!(n.min_m()[0], 1.0);
        assert_eq!(n.max_m()[0], 3.0);
        assert!(PositionNormalizer::fit(std::iter::empty()).is_err());
    }

    #[test]
    fn normalizer_saves_loads_and_rejects_mismatches() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("positions.json");
        let mut rng = Rng::new(25);
        let (_, w) = smooth_random_motion(&mut rng, 5);
        let n = PositionNormalizer::fit([w.as_slice()]).expect("fit");
        n.save(&path).expect("save");
        assert_eq!(PositionNormalizer::load(&path).expect("load"), n);
        let text = std::fs::read_to_string(&path).expect("read");
        let mut json: serde_json::Value = serde_json::from_str(&text).expect("json");
        json["min_m"].as_array_mut().expect("array").pop();
        std::fs::write(&path, json.to_string()).expect("write");
        let err = format!("{:#}", PositionNormalizer::load(&path).expect_err("short"));
        assert!(err.contains("74 minima") && err.contains("re-fit"), "{err}");
        std::fs::write(&path, "{").expect("write");
        assert!(PositionNormalizer::load(&path).is_err());
        assert!(PositionNormalizer::load(&dir.path().join("absent.json")).is_err());
    }
}
