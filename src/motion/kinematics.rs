//! R2G / G2R: dense reference frames <-> the simulator's per-body states. Body j sits at joint j
//! with joint j's global rotation (the palms take their wrist's); velocities come from finite
//! differences (central inside, one-sided at the ends), angular velocities in the world frame.

use super::features::Frame;
use super::fk::rotation_joint;
use super::skeleton::NUM_JOINTS;
use glam::{Mat3, Quat, Vec3};

/// Pose and velocity of one rigid body, world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    pub pos: Vec3,
    pub rot: Quat,
    /// m/s
    pub lin_vel: Vec3,
    /// rad/s, world axes
    pub ang_vel: Vec3,
}

impl BodyState {
    pub const REST: BodyState = BodyState { pos: Vec3::ZERO, rot: Quat::IDENTITY, lin_vel: Vec3::ZERO, ang_vel: Vec3::ZERO };
}

/// Everything the simulator needs of one frame: 24 human bodies, the object, contact labels.
#[derive(Clone, Debug, PartialEq)]
pub struct SimState {
    pub bodies: [BodyState; NUM_JOINTS],
    pub object: BodyState,
    /// left hand, right hand, left foot, right foot (DATA.md order)
    pub contact: [f32; 4],
}

/// R2G: reference frames at `fps` to simulator states.
pub fn frames_to_states(frames: &[Frame], fps: f32) -> Vec<SimState> {
    let n = frames.len();
    (0..n)
        .map(|t| {
            let (a, b) = (t.saturating_sub(1), (t + 1).min(n - 1));
            let dt = (b - a).max(1) as f32 / fps;
            let (fa, fb, f) = (&frames[a], &frames[b], &frames[t]);
            let bodies = std::array::from_fn(|j| {
                let r = rotation_joint(j);
                body(f.joint_pos[j], f.joint_rot[r], (fa.joint_pos[j], fa.joint_rot[r]), (fb.joint_pos[j], fb.joint_rot[r]), dt)
            });
            let object = body(f.obj_pos, f.obj_rot, (fa.obj_pos, fa.obj_rot), (fb.obj_pos, fb.obj_rot), dt);
            SimState { bodies, object, contact: f.contact }
        })
        .collect()
}

/// G2R: simulator states back to frames (positions, rotations, contacts).
pub fn states_to_frames(states: &[SimState]) -> Vec<Frame> {
    states
        .iter()
        .map(|s| Frame {
            obj_pos: s.object.pos,
            obj_rot: Mat3::from_quat(s.object.rot),
            joint_pos: std::array::from_fn(|j| s.bodies[j].pos),
            joint_rot: std::array::from_fn(|j| Mat3::from_quat(s.bodies[j].rot)),
            contact: s.contact,
        })
        .collect()
}

/// A body at `pos`/`rot` whose neighbours in time are `prev` and `next`, `dt` seconds apart.
fn body(pos: Vec3, rot: Mat3, prev: (Vec3, Mat3), next: (Vec3, Mat3), dt: f32) -> BodyState {
    BodyState {
        pos,
        rot: Quat::from_mat3(&rot).normalize(),
        lin_vel: (next.0 - prev.0) / dt,
        ang_vel: angular_velocity(prev.1, next.1, dt),
    }
}

/// World-frame angular velocity taking `from` to `to` in `dt`: axis-angle of to·fromᵀ over dt.
pub fn angular_velocity(from: Mat3, to: Mat3, dt: f32) -> Vec3 {
    let delta = Quat::from_mat3(&(to * from.transpose())).normalize();
    let delta = if delta.w < 0.0 { -delta } else { delta };
    delta.to_scaled_axis() / dt
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::features::FRAME_DIM;
    use crate::motion::skeleton::NUM_ROT_JOINTS;
    use crate::motion::test_support::{smooth_random_motion, Rng};

    fn spinning_frames(n: usize, fps: f32, omega: f32, vel: Vec3) -> Vec<Frame> {
        (0..n)
            .map(|t| {
                let time = t as f32 / fps;
                let r = Mat3::from_rotation_z(omega * time);
                Frame {
                    obj_pos: vel * time,
                    obj_rot: r,
                    joint_pos: std::array::from_fn(|j| vel * time + Vec3::Z * j as f32),
                    joint_rot: [r; NUM_ROT_JOINTS],
                    contact: [1.0, 0.0, 0.0, 1.0],
                }
            })
            .collect()
    }

    #[test]
    fn constant_motion_gives_exact_velocities() {
        let vel = Vec3::new(0.5, -0.2, 0.1);
        let frames = spinning_frames(10, 30.0, 1.5, vel);
        let states = frames_to_states(&frames, 30.0);
        for s in [&states[0], &states[5], &states[9]] {
            assert!((s.object.lin_vel - vel).length() < 1e-4);
            assert!((s.object.ang_vel - Vec3::Z * 1.5).length() < 1e-3, "{:?}", s.object.ang_vel);
            assert!((s.bodies[23].ang_vel - Vec3::Z * 1.5).length() < 1e-3);
            assert!((s.bodies[7].lin_vel - vel).length() < 1e-4);
        }
        assert_eq!(states[3].contact, [1.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn states_to_frames_inverts_frames_to_states() {
        let frames = spinning_frames(5, 30.0, 0.7, Vec3::X);
        let back = states_to_frames(&frames_to_states(&frames, 30.0));
        for (a, b) in frames.iter().zip(&back) {
            assert_eq!(a.joint_pos, b.joint_pos);
            assert!(a.obj_rot.abs_diff_eq(b.obj_rot, 1e-5));
            assert!(a.joint_rot[21].abs_diff_eq(b.joint_rot[21], 1e-5));
        }
    }

    #[test]
    fn angular_velocity_is_in_world_axes() {
        // R(t) = exp(ω t) · R0 with a tilted R0: the world-frame angular velocity is ω itself,
        // while the body-frame one (R0ᵀ ω) would differ.
        let mut rng = Rng::new(41);
        for _ in 0..20 {
            let r0 = Mat3::from_quat(rng.rotation());
            let omega = rng.vec3(3.0);
            let fps = 30.0;
            let frames: Vec<Frame> = (0..5)
                .map(|t| {
                    let r = Mat3::from_quat(Quat::from_scaled_axis(omega * (t as f32 / fps))) * r0;
                    Frame { obj_pos: Vec3::ZERO, obj_rot: r, joint_pos: [Vec3::ZERO; NUM_JOINTS], joint_rot: [r; NUM_ROT_JOINTS], contact: [0.0; 4] }
                })
                .collect();
            let states = frames_to_states(&frames, fps);
            for s in &states {
                assert!((s.object.ang_vel - omega).length() < 2e-3 * omega.length().max(1.0), "{:?} vs {omega:?}", s.object.ang_vel);
                assert!((s.bodies[12].ang_vel - omega).length() < 2e-3 * omega.length().max(1.0));
            }
        }
    }

    #[test]
    fn velocities_use_central_differences_inside_and_one_sided_at_the_ends() {
        // p(t) = a t² (t in frames): central differences are exact inside, (v = 2 a t per frame);
        // the first frame's forward difference is a and the last's backward difference a (2n − 3).
        let a = Vec3::new(0.01, -0.02, 0.005);
        let fps = 30.0;
        let n = 6;
        let frames: Vec<Frame> = (0..n)
            .map(|t| {
                let p = a * (t * t) as f32;
                Frame { obj_pos: p, obj_rot: Mat3::IDENTITY, joint_pos: [p; NUM_JOINTS], joint_rot: [Mat3::IDENTITY; NUM_ROT_JOINTS], contact: [0.0; 4] }
            })
            .collect();
        let states = frames_to_states(&frames, fps);
        for (t, s) in states.iter().enumerate() {
            let per_frame = match t {
                0 => a,
                t if t == n - 1 => a * (2 * n - 3) as f32,
                t => a * (2 * t) as f32,
            };
            assert!((s.object.lin_vel - per_frame * fps).length() < 1e-4, "frame {t}");
            assert!((s.bodies[3].lin_vel - per_frame * fps).length() < 1e-4, "frame {t}");
            assert_eq!(s.object.ang_vel, Vec3::ZERO);
        }
    }

    #[test]
    fn a_single_frame_has_zero_velocity_and_palms_ride_their_wrists() {
        let mut rng = Rng::new(42);
        let (_, v) = smooth_random_motion(&mut rng, 1);
        let frame = Frame::from_vector(&v).expect("one frame");
        let states = frames_to_states(std::slice::from_ref(&frame), 30.0);
        assert_eq!(states.len(), 1);
        let s = &states[0];
        assert!(s.bodies.iter().all(|b| b.lin_vel == Vec3::ZERO && b.ang_vel.length() < 1e-6));
        for (palm, wrist) in [(22, 20), (23, 21)] {
            assert_eq!(s.bodies[palm].rot, s.bodies[wrist].rot);
            assert_eq!(s.bodies[palm].pos, frame.joint_pos[palm]);
        }
        assert!(frames_to_states(&[], 30.0).is_empty());
    }

    #[test]
    fn round_trip_on_smooth_random_motion() {
        let mut rng = Rng::new(43);
        let (_, v) = smooth_random_motion(&mut rng, 30);
        let frames: Vec<Frame> = v.chunks_exact(FRAME_DIM).map(|f| Frame::from_vector(f).expect("frame")).collect();
        let back = states_to_frames(&frames_to_states(&frames, 30.0));
        for (a, b) in frames.iter().zip(&back) {
            assert_eq!(a.joint_pos, b.joint_pos);
            assert_eq!(a.contact, b.contact);
            for j in 0..NUM_ROT_JOINTS {
                assert!(a.joint_rot[j].abs_diff_eq(b.joint_rot[j], 1e-5), "joint {j}");
            }
        }
    }
}
