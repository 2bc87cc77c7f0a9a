//! What a picture of an interaction sequence shows, shared by the MCAP writer and the PNG renderer:
//! the sequence (decoded frames, object mesh, text), its waypoints, the bones to draw, which
//! joints light up for which contact label, and the colour palette.

use crate::data::dataset::{Dataset, SequenceMeta};
use crate::geometry::mesh::{load_obj, TriMesh};
use crate::motion::features::{Frame, FRAME_DIM};
use crate::motion::skeleton::{joint, JOINT_NAMES, NUM_JOINTS, PARENTS};
use glam::{Quat, Vec3};

/// Frames between waypoints: object x,y at frames 29, 59, 89, ... and x,y,z at the last frame,
/// like the generation protocol's conditions (METRICS.md).
pub const WAYPOINT_STRIDE: usize = 30;

/// A waypoint of the object's centroid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Waypoint {
    pub frame: usize,
    /// Centroid position (m); `z` only means something when `with_height`.
    pub pos: Vec3,
    /// The final waypoint constrains x, y and z; the others x and y only.
    pub with_height: bool,
}

/// The waypoints of a sequence: x,y every [`WAYPOINT_STRIDE`] frames, x,y,z at the last frame.
pub fn waypoints(frames: &[Frame]) -> Vec<Waypoint> {
    let Some(last) = frames.len().checked_sub(1) else { return Vec::new() };
    let mut out: Vec<Waypoint> = (WAYPOINT_STRIDE - 1..last)
        .step_by(WAYPOINT_STRIDE)
        .map(|t| Waypoint { frame: t, pos: frames[t].obj_pos, with_height: false })
        .collect();
    out.push(Waypoint { frame: last, pos: frames[last].obj_pos, with_height: true });
    out
}

/// An object mesh in its rest pose (centred at the vertex centroid, metres).
#[derive(Clone, Copy, Debug)]
pub struct MeshRef<'a> {
    pub vertices: &'a [Vec3],
    pub triangles: &'a [[u32; 3]],
}

impl MeshRef<'_> {
    /// The vertices placed at a frame's object pose (world = R·v + c).
    pub fn posed(&self, frame: &Frame) -> Vec<Vec3> {
        self.vertices.iter().map(|v| frame.obj_rot * *v + frame.obj_pos).collect()
    }

    /// Triangles whose indices all name a vertex; a bad index would otherwise panic a renderer.
    pub fn check(&self) -> anyhow::Result<()> {
        let n = self.vertices.len() as u32;
        if let Some(t) = self.triangles.iter().find(|t| t.iter().any(|&i| i >= n)) {
            anyhow::bail!("object mesh triangle {t:?} refers past its {n} vertices");
        }
        Ok(())
    }
}

/// One sequence ready to be shown.
#[derive(Clone, Debug)]
pub struct SequenceView<'a> {
    pub name: &'a str,
    pub text: &'a str,
    pub object: &'a str,
    pub fps: f32,
    pub frames: &'a [Frame],
    pub mesh: MeshRef<'a>,
    pub waypoints: Vec<Waypoint>,
}

impl SequenceView<'_> {
    /// Time of frame `t` in nanoseconds from the sequence start.
    pub fn frame_time_ns(&self, t: usize) -> u64 {
        (t as f64 * 1e9 / self.fps as f64).round() as u64
    }

    /// Object orientation of a frame as a unit quaternion.
    pub fn object_rotation(&self, t: usize) -> Quat {
        Quat::from_mat3(&self.frames[t].obj_rot).normalize()
    }
}

/// A sequence read from a dataset folder, owning what a [`SequenceView`] borrows.
#[derive(Clone, Debug)]
pub struct LoadedSequence {
    pub meta: SequenceMeta,
    pub frames: Vec<Frame>,
    pub mesh: TriMesh,
}

impl LoadedSequence {
    /// Finds `name` in either split of `ds`, decodes its frames and loads its object mesh.
    pub fn load(ds: &Dataset, name: &str) -> anyhow::Result<LoadedSequence> {
        let (split, i) = ds.find(name)?;
        let split = ds.split(split);
        let meta = split.sequences[i].clone();
        let frames = split.sequence_frames(i).chunks_exact(FRAME_DIM).map(Frame::from_vector).collect::<anyhow::Result<_>>()?;
        let mesh = load_obj(&ds.object_path(&meta.object))?;
        Ok(LoadedSequence { meta, frames, mesh })
    }

    pub fn view(&self) -> SequenceView<'_> {
        SequenceView {
            name: &self.meta.name,
            text: &self.meta.text,
            object: &self.meta.object,
            fps: self.meta.fps,
            frames: &self.frames,
            mesh: MeshRef { vertices: &self.mesh.vertices, triangles: &self.mesh.triangles },
            waypoints: waypoints(&self.frames),
        }
    }
}

/// Bones as (parent, child) joint pairs: every joint but the pelvis connects to its parent.
pub fn bones() -> impl Iterator<Item = (usize, usize)> {
    (0..NUM_JOINTS).filter_map(|j| PARENTS[j].map(|p| (p, j)))
}

/// Joints highlighted by each contact label (left hand, right hand, left foot, right foot).
pub const CONTACT_JOINTS: [&[usize]; 4] = [
    &[joint::LEFT_PALM, joint::LEFT_WRIST],
    &[joint::RIGHT_PALM, joint::RIGHT_WRIST],
    &[joint::LEFT_ANKLE, joint::LEFT_FOOT],
    &[joint::RIGHT_ANKLE, joint::RIGHT_FOOT],
];

/// Whether joint `j` is highlighted by an active contact label of `frame` (label > 0.5), and by
/// which one.
pub fn contact_of(frame: &Frame, j: usize) -> Option<usize> {
    (0..4).find(|&c| frame.contact[c] > 0.5 && CONTACT_JOINTS[c].contains(&j))
}

/// Body side of a joint from its name: -1 right, 0 centre, +1 left.
pub fn side(j: usize) -> i8 {
    let name = JOINT_NAMES[j];
    if name.starts_with("left") { 1 } else if name.starts_with("right") { -1 } else { 0 }
}

/// RGBA colours, 0..1, used by both the 3D scene and the PNG.
pub mod palette {
    pub type Rgba = [f32; 4];
    pub const BACKGROUND: Rgba = [0.97, 0.97, 0.95, 1.0];
    pub const FLOOR: Rgba = [0.55, 0.55, 0.52, 1.0];
    pub const GRID: Rgba = [0.86, 0.86, 0.83, 1.0];
    pub const BONE_LEFT: Rgba = [0.16, 0.40, 0.80, 1.0];
    pub const BONE_RIGHT: Rgba = [0.80, 0.22, 0.20, 1.0];
    pub const BONE_CENTRE: Rgba = [0.22, 0.22, 0.28, 1.0];
    pub const JOINT: Rgba = [0.12, 0.12, 0.15, 1.0];
    pub const HAND_CONTACT: Rgba = [1.0, 0.62, 0.0, 1.0];
    pub const FOOT_CONTACT: Rgba = [0.05, 0.70, 0.30, 1.0];
    pub const OBJECT: Rgba = [0.78, 0.62, 0.42, 1.0];
    pub const WAYPOINT: Rgba = [0.55, 0.22, 0.75, 1.0];
    pub const GOAL: Rgba = [0.85, 0.10, 0.60, 1.0];
    pub const TRAIL: Rgba = [0.70, 0.70, 0.75, 1.0];
    pub const TEXT: Rgba = [0.10, 0.10, 0.10, 1.0];
}

/// Colour of a bone ending at `child`, by body side.
pub fn bone_color(child: usize) -> palette::Rgba {
    match side(child) {
        1 => palette::BONE_LEFT,
        -1 => palette::BONE_RIGHT,
        _ => palette::BONE_CENTRE,
    }
}

/// Colour of joint `j` at `frame`: contact colours while its label is on.
pub fn joint_color(frame: &Frame, j: usize) -> palette::Rgba {
    match contact_of(frame, j) {
        Some(0 | 1) => palette::HAND_CONTACT,
        Some(_) => palette::FOOT_CONTACT,
        None => palette::JOINT,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::skeleton::NUM_ROT_JOINTS;
    use glam::Mat3;

    fn still(n: usize) -> Vec<Frame> {
        (0..n)
            .map(|t| Frame {
                obj_pos: Vec3::new(t as f32, 0.0, 0.2),
                obj_rot: Mat3::IDENTITY,
                joint_pos: [Vec3::ZERO; NUM_JOINTS],
                joint_rot: [Mat3::IDENTITY; NUM_ROT_JOINTS],
                contact: [1.0, 0.0, 0.0, 1.0],
            })
            .collect()
    }

    #[test]
    fn waypoints_every_30_frames_then_goal() {
        let w = waypoints(&still(120));
        let frames: Vec<usize> = w.iter().map(|w| w.frame).collect();
        assert_eq!(frames, vec![29, 59, 89, 119]);
        assert!(w[3].with_height && !w[0].with_height);
        assert_eq!(w[1].pos.x, 59.0);
        assert_eq!(waypoints(&still(1)).len(), 1);
        assert!(waypoints(&[]).is_empty());
    }

    #[test]
    fn bones_and_contacts() {
        assert_eq!(bones().count(), NUM_JOINTS - 1);
        let f = &still(1)[0];
        assert_eq!(contact_of(f, joint::LEFT_PALM), Some(0));
        assert_eq!(contact_of(f, joint::RIGHT_PALM), None);
        assert_eq!(joint_color(f, joint::RIGHT_FOOT), palette::FOOT_CONTACT);
        assert_eq!(side(joint::LEFT_ELBOW), 1);
        assert_eq!(side(joint::SPINE2), 0);
    }

    #[test]
    fn posed_mesh_and_bad_indices() {
        let v = [Vec3::X, Vec3::Y, Vec3::Z];
        let mut f = still(1).remove(0);
        f.obj_rot = Mat3::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let m = MeshRef { vertices: &v, triangles: &[[0, 1, 2]] };
        let p = m.posed(&f);
        assert!((p[0] - Vec3::new(0.0, 1.0, 0.2)).length() < 1e-6);
        assert!(m.check().is_ok());
        assert!(MeshRef { vertices: &v, triangles: &[[0, 1, 3]] }.check().is_err());
    }
}
