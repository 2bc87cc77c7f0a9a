//! Reference motions shared by the simulation CLI tests.

use glam::{Mat3, Quat, Vec3};
use hoi_gpu::geometry::objects;
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::fk::forward;
use hoi_gpu::motion::skeleton::{joint, Skeleton, NUM_ROT_JOINTS};

/// `len` frames at 30 fps of the neutral body standing, its left arm rising 0.4 rad over the
/// sequence, a small box on the floor 0.7 m in front; the root rises `lift_m_per_s` (1.5 m/s is
/// impossible to follow and terminates).
pub fn arm_raise_frames(len: usize, lift_m_per_s: f32) -> Vec<f32> {
    let skel = Skeleton::neutral();
    let smallbox = objects::object("smallbox").expect("catalogue");
    (0..len)
        .flat_map(|t| {
            let mut local = [Quat::IDENTITY; NUM_ROT_JOINTS];
            local[joint::LEFT_SHOULDER] = Quat::from_rotation_x(0.4 * t as f32 / len as f32);
            let root = Vec3::Z * (skel.pelvis_rest_height() + lift_m_per_s * t as f32 / 30.0);
            let pose = forward(&skel, root, &local);
            Frame {
                obj_pos: Vec3::new(0.7, 0.0, smallbox.rest_height()),
                obj_rot: Mat3::IDENTITY,
                joint_pos: pose.positions,
                joint_rot: std::array::from_fn(|j| Mat3::from_quat(pose.rotations[j])),
                contact: [0.0, 0.0, 1.0, 1.0],
            }
            .to_vector()
        })
        .collect()
}
