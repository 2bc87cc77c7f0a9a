//! Test-only helpers shared by the motion modules' unit tests: the seeded PRNG,
//! random rotations, and smooth random motions built from forward kinematics.

use super::features::{Frame, FRAME_DIM};
use super::fk::forward;
use super::skeleton::{BodyShape, Skeleton, NUM_ROT_JOINTS};
use glam::{Mat3, Quat, Vec3};

/// The project's seeded generator, re-exported for the motion tests.
pub use crate::rng::Rng;

/// A sum of three sinusoids per axis: smooth, bounded by `3 · amplitude` per axis.
struct SmoothCurve {
    amplitude: [Vec3; 3],
    omega_rad_s: [f32; 3],
    phase: [Vec3; 3],
}

impl SmoothCurve {
    fn random(rng: &mut Rng, amplitude: f32) -> SmoothCurve {
        SmoothCurve {
            amplitude: std::array::from_fn(|_| rng.vec3(amplitude)),
            omega_rad_s: std::array::from_fn(|_| rng.range(0.5, 2.5)),
            phase: std::array::from_fn(|_| rng.vec3(std::f32::consts::PI)),
        }
    }

    fn at(&self, time_s: f32) -> Vec3 {
        (0..3)
            .map(|k| {
                let arg = Vec3::splat(self.omega_rad_s[k] * time_s) + self.phase[k];
                self.amplitude[k] * Vec3::new(arg.x.sin(), arg.y.sin(), arg.z.sin())
            })
            .sum()
    }
}

/// A random body shape and `len` frames (30 fps) of a smooth random motion: every joint's local
/// rotation follows a smooth axis-angle curve (up to ~1 rad), the root walks with a wobble and a
/// random heading, the object drifts and turns smoothly, contacts switch on and off.
pub fn smooth_random_motion(rng: &mut Rng, len: usize) -> (Skeleton, Vec<f32>) {
    let skel = Skeleton::from_shape(BodyShape { height_m: rng.range(1.55, 1.9), ..BodyShape::default() });
    let joints: Vec<SmoothCurve> = (0..NUM_ROT_JOINTS).map(|_| SmoothCurve::random(rng, 0.3)).collect();
    let heading = Quat::from_rotation_z(rng.range(-3.1, 3.1));
    let start = Vec3::new(rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), 0.95);
    let velocity = Vec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), 0.0);
    let wobble = SmoothCurve::random(rng, 0.03);
    let obj_path = SmoothCurve::random(rng, 0.3);
    let obj_turn = SmoothCurve::random(rng, 0.4);
    let contact = SmoothCurve::random(rng, 1.0);
    let mut frames = Vec::with_capacity(len * FRAME_DIM);
    for t in 0..len {
        let time_s = t as f32 / 30.0;
        let mut local: [Quat; NUM_ROT_JOINTS] = std::array::from_fn(|j| Quat::from_scaled_axis(joints[j].at(time_s)));
        local[0] = heading * local[0];
        let root = start + velocity * time_s + wobble.at(time_s);
        let pose = forward(&skel, root, &local);
        let c = contact.at(time_s);
        let frame = Frame {
            obj_pos: root + Vec3::new(0.4, 0.0, -0.2) + obj_path.at(time_s),
            obj_rot: Mat3::from_quat(Quat::from_scaled_axis(obj_turn.at(time_s))),
            joint_pos: pose.positions,
            joint_rot: pose.rotations.map(Mat3::from_quat),
            contact: [c.x, c.y, c.z, -c.x].map(|v| if v > 0.0 { 1.0 } else { 0.0 }),
        };
        frames.extend_from_slice(&frame.to_vector());
    }
    (skel, frames)
}
