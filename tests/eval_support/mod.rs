//! A small synthetic interaction shared by the evaluation tests: a neutral body standing still in
//! the T-pose while a small box sits on the floor, is held 2 cm under the right palm (frames 40..80),
//! and is put down elsewhere.

use glam::{Mat3, Vec3};
use hoi_gpu::geometry::objects::{object, CatalogueObject};
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::skeleton::{joint, Skeleton, NUM_ROT_JOINTS};

/// Frames of the synthetic sequence.
pub const FRAMES: usize = 120;
/// Frames in which the right palm holds the box (2 cm above its top face).
pub const CONTACT_FRAMES: std::ops::Range<usize> = 40..80;
/// Gap between the right palm and the box top while held (m).
pub const PALM_GAP_M: f32 = 0.02;

pub fn smallbox() -> CatalogueObject {
    object("smallbox").expect("catalogue")
}

/// The standing body: rest pose with soles on the floor.
pub fn standing_pose(skel: &Skeleton) -> [Vec3; 24] {
    let pelvis = Vec3::new(0.0, 0.0, skel.pelvis_rest_height());
    skel.rest_positions().map(|p| p + pelvis)
}

pub fn interaction(skel: &Skeleton) -> Vec<Frame> {
    let box_ = smallbox();
    let half_z = box_.size_m().z * 0.5;
    let pose = standing_pose(skel);
    let palm = pose[joint::RIGHT_PALM];
    (0..FRAMES)
        .map(|t| {
            let held = CONTACT_FRAMES.contains(&t);
            let (obj_pos, obj_rot) = if held {
                (palm - Vec3::Z * (half_z + PALM_GAP_M), Mat3::from_rotation_z(0.02 * t as f32))
            } else if t < CONTACT_FRAMES.start {
                (Vec3::new(0.9, -0.6, box_.rest_height()), Mat3::IDENTITY)
            } else {
                (Vec3::new(0.5, -1.4 - 0.001 * t as f32, box_.rest_height()), Mat3::from_rotation_z(0.5))
            };
            Frame {
                obj_pos,
                obj_rot,
                joint_pos: pose,
                joint_rot: [Mat3::IDENTITY; NUM_ROT_JOINTS],
                contact: [0.0, if held { 1.0 } else { 0.0 }, 1.0, 1.0],
            }
        })
        .collect()
}

/// Every position of the motion (joints and object) moved by `v`.
pub fn shifted(frames: &[Frame], v: Vec3) -> Vec<Frame> {
    frames
        .iter()
        .map(|f| Frame { obj_pos: f.obj_pos + v, joint_pos: f.joint_pos.map(|p| p + v), ..f.clone() })
        .collect()
}
