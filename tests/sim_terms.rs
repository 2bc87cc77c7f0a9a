//! Observation, reward and termination terms on hand-made states with known answers.

use glam::{Quat, Vec3};
use hoi_gpu::motion::kinematics::{BodyState, SimState};
use hoi_gpu::motion::rotation::mat3_to_6d;
use hoi_gpu::motion::skeleton::{joint, BodyShape, Skeleton, NUM_JOINTS};
use hoi_gpu::sim::config::{ObsConfig, TaskConfig};
use hoi_gpu::sim::obs::{obs_dim, write_obs, Contacts, ObsInput, ObsLayout, RunningNorm};
use hoi_gpu::sim::reward::reward;
use hoi_gpu::sim::termination::{box_corners, keypoint_deviation, Mode, Termination, TerminationState};

/// Small deterministic generator for varied but reproducible states.
struct Lcg(u64);

impl Lcg {
    fn uniform(&mut self) -> f32 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
    fn vec3(&mut self, scale: f32) -> Vec3 {
        Vec3::new(self.uniform(), self.uniform(), self.uniform()) * scale
    }
    fn quat(&mut self) -> Quat {
        Quat::from_scaled_axis(self.vec3(1.5))
    }
}

/// A standing body near (0.3, −0.2) with random rotations and velocities, an object in front,
/// both hands expected in contact.
fn scene(seed: u64) -> SimState {
    let mut rng = Lcg(seed);
    let rest = Skeleton::neutral().rest_positions();
    let root = Vec3::new(0.3, -0.2, 0.95);
    let mut bodies: [BodyState; NUM_JOINTS] = std::array::from_fn(|j| BodyState {
        pos: root + rest[j] + rng.vec3(0.05),
        rot: rng.quat(),
        lin_vel: rng.vec3(1.0),
        ang_vel: rng.vec3(2.0),
    });
    bodies[0].pos = root;
    let object = BodyState { pos: root + Vec3::new(0.5, 0.0, -0.1), rot: rng.quat(), lin_vel: rng.vec3(0.5), ang_vel: rng.vec3(1.0) };
    SimState { bodies, object, contact: [1.0, 1.0, 0.0, 1.0] }
}

/// Contacts that agree with `s.contact` (palms on the object, feet on the floor as labelled).
fn matching_contacts(s: &SimState) -> Contacts {
    let bit = |on: f32, body: usize| if on > 0.5 { 1 << body } else { 0 };
    Contacts {
        object: bit(s.contact[0], joint::LEFT_PALM) | bit(s.contact[1], joint::RIGHT_PALM),
        floor: bit(s.contact[2], joint::LEFT_FOOT) | bit(s.contact[3], joint::RIGHT_FOOT),
        object_floor: false,
        hand_force_n: [0.0; 2],
    }
}

fn close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol
}

mod reward_terms {
    use super::*;

    #[test]
    fn identical_state_gives_every_weight() {
        let cfg = TaskConfig::default();
        let s = scene(1);
        let r = reward(&cfg, &s, &matching_contacts(&s), &s);
        let w = &cfg.reward;
        for (term, weight) in [
            (r.body_pos, w.human.pos), (r.body_rot, w.human.rot), (r.body_vel, w.human.vel),
            (r.body_ang_vel, w.human.ang_vel), (r.contact, w.contact), (r.obj_pos, w.object.pos),
            (r.obj_rot, w.object.rot), (r.obj_vel, w.object.vel), (r.obj_ang_vel, w.object.ang_vel),
        ] {
            assert!(close(term, weight, 1e-6), "{term} vs {weight}");
        }
        // 0.5·(0.5 + 0.3 + 0.1 + 0.1 + 0.2) + 0.5·(0.5 + 0.3 + 0.1 + 0.1) = 0.6 + 0.5
        assert!(close(r.total, 1.1, 1e-6), "{}", r.total);
        assert!(close(r.human, 1.2, 1e-6) && close(r.object, 1.0, 1e-6));
        let named = r.named();
        let terms: f32 = named[..10].iter().map(|(_, v)| v).sum();
        assert!(close(terms, r.human + r.object, 1e-6));
        assert_eq!(named[12], ("total", r.total));
        assert_eq!(r.grip, 0.0, "the grip term is off by default");
    }

    #[test]
    fn grip_term_pays_for_the_force_of_the_hands_the_reference_holds_with() {
        // Reference: both hands on the object. Left presses 15 N, right 60 N: with 30 N for the
        // whole term, (0.5 + 1) / 2 of w_grip = 0.4 goes to r_g.
        let mut cfg = TaskConfig::default();
        cfg.reward.grip = 0.4;
        let s = scene(5);
        let pressing = Contacts { hand_force_n: [15.0, 60.0], ..matching_contacts(&s) };
        let r = reward(&cfg, &s, &pressing, &s);
        assert!(close(r.grip, 0.3, 1e-6), "{}", r.grip);
        let plain = reward(&TaskConfig::default(), &s, &pressing, &s);
        assert!(close(r.human, plain.human + 0.3, 1e-6) && close(r.total, plain.total + 0.5 * 0.3, 1e-6));
        // Only the hands the reference holds with count; none held, none guided: nothing.
        let mut one_hand = s.clone();
        one_hand.contact[0] = 0.0;
        assert!(close(reward(&cfg, &s, &pressing, &one_hand).grip, 0.4, 1e-6));
        let mut no_hands = one_hand.clone();
        no_hands.contact[1] = 0.0;
        assert_eq!(reward(&cfg, &s, &pressing, &no_hands).grip, 0.0);
        let unguided = TaskConfig { guided_contacts: vec![], ..cfg.clone() };
        assert_eq!(reward(&unguided, &s, &pressing, &s).grip, 0.0);
        cfg.reward.grip_force_n = 0.0;
        assert!(cfg.validate().unwrap_err().to_string().contains("grip_force_n"));
    }

    #[test]
    fn displaced_body_gives_hand_computed_position_term() {
        let cfg = TaskConfig { key_joints: vec![0, joint::RIGHT_KNEE], ..TaskConfig::default() };
        let reference = scene(2);
        let mut sim = reference.clone();
        sim.bodies[joint::RIGHT_KNEE].pos += Vec3::new(0.03, -0.04, 0.0);
        let r = reward(&cfg, &sim, &matching_contacts(&reference), &reference);
        // e = 0.05² / (3 axes · 2 bodies); 0.5·exp(−100·e) = 0.4795947
        assert!(close(r.body_pos, 0.479_594_7, 1e-6), "{}", r.body_pos);
        assert!(close(r.body_rot, 0.3, 1e-6) && close(r.obj_pos, 0.5, 1e-6));
        // A body outside the key joints does not count.
        sim.bodies[joint::HEAD].pos += Vec3::X;
        assert_eq!(reward(&cfg, &sim, &matching_contacts(&reference), &reference).body_pos, r.body_pos);
    }

    #[test]
    fn rotated_and_faster_bodies_give_hand_computed_terms() {
        let cfg = TaskConfig::default();
        let reference = scene(3);
        let mut sim = reference.clone();
        let axis = Vec3::new(1.0, 2.0, -2.0).normalize();
        sim.bodies[joint::LEFT_ANKLE].rot = Quat::from_axis_angle(axis, 0.3) * reference.bodies[joint::LEFT_ANKLE].rot;
        sim.bodies[joint::NECK].lin_vel += Vec3::new(1.0, 2.0, 2.0);
        let r = reward(&cfg, &sim, &matching_contacts(&reference), &reference);
        // 0.3·exp(−10·0.3²/24) and 0.1·exp(−0.1·9/72)
        assert!(close(r.body_rot, 0.288_958_3, 1e-5), "{}", r.body_rot);
        assert!(close(r.body_vel, 0.098_757_8, 1e-6), "{}", r.body_vel);
    }

    #[test]
    fn object_terms_match_hand_computed_values() {
        let cfg = TaskConfig::default();
        let reference = scene(4);
        let mut sim = reference.clone();
        sim.object.pos.z += 0.1;
        sim.object.rot = reference.object.rot * Quat::from_rotation_y(0.5);
        sim.object.lin_vel.x += 0.3;
        sim.object.ang_vel.y -= 0.3;
        let r = reward(&cfg, &sim, &matching_contacts(&reference), &reference);
        assert!(close(r.obj_pos, 0.358_265_7, 1e-6), "{}", r.obj_pos); // 0.5·exp(−100·0.01/3)
        assert!(close(r.obj_rot, 0.024_625_5, 1e-5), "{}", r.obj_rot); // 0.3·exp(−10·0.25)
        assert!(close(r.obj_vel, 0.086_070_8, 1e-6), "{}", r.obj_vel); // 0.1·exp(−5·0.09/3)
        assert!(close(r.obj_ang_vel, 0.086_070_8, 1e-6), "{}", r.obj_ang_vel);
        let object = 0.358_265_7 + 0.024_625_5 + 2.0 * 0.086_070_8;
        assert!(close(r.total, 0.5 * 1.2 + 0.5 * object, 1e-5), "{}", r.total);
    }

    #[test]
    fn contact_term_is_xnor_of_reference_and_measurement() {
        let cfg = TaskConfig { guided_contacts: vec![0], ..TaskConfig::default() };
        for (expected, touching, xnor) in [(false, false, 1.0), (false, true, 0.0), (true, false, 0.0), (true, true, 1.0)] {
            let mut reference = scene(5);
            reference.contact[0] = f32::from(u8::from(expected));
            let mut contacts = Contacts::NONE;
            contacts.object = u32::from(touching) << joint::LEFT_WRIST;
            let r = reward(&cfg, &reference, &contacts, &reference);
            assert_eq!(r.contact, cfg.reward.contact * xnor, "expected {expected}, touching {touching}");
        }
    }

    #[test]
    fn exploded_state_earns_zero_not_nan() {
        let cfg = TaskConfig::default();
        let reference = scene(6);
        let mut sim = reference.clone();
        sim.object.ang_vel.z = f32::INFINITY;
        let r = reward(&cfg, &sim, &matching_contacts(&reference), &reference);
        assert_eq!((r.total, r.human, r.obj_ang_vel, r.body_pos), (0.0, 0.0, 0.0, 0.0));
    }

    #[test]
    fn contact_labels_read_the_right_bodies() {
        let mut c = Contacts { floor: 1 << joint::LEFT_PALM, ..Contacts::NONE };
        assert!(!c.label(0), "a palm on the floor is not hand-object contact");
        c.object |= 1 << joint::RIGHT_PALM;
        c.floor |= 1 << joint::RIGHT_ANKLE;
        assert_eq!([c.label(0), c.label(1), c.label(2), c.label(3)], [false, true, false, true]);
        assert_eq!(c.labels(), [0.0, 1.0, 0.0, 1.0]);
        assert!(c.touches_object(joint::RIGHT_PALM) && !c.touches_object(joint::LEFT_PALM));
    }

    #[test]
    fn rotation_term_uses_the_geodesic_angle_whatever_the_quaternion_sign() {
        let cfg = TaskConfig::default();
        let reference = scene(7);
        let mut sim = reference.clone();
        sim.bodies[joint::SPINE2].rot = -reference.bodies[joint::SPINE2].rot;
        let r = reward(&cfg, &sim, &matching_contacts(&reference), &reference);
        assert!(close(r.body_rot, 0.3, 1e-6), "−q is the same rotation: {}", r.body_rot);
        sim.bodies[joint::SPINE2].rot = reference.bodies[joint::SPINE2].rot * Quat::from_rotation_y(3.0);
        let r = reward(&cfg, &sim, &matching_contacts(&reference), &reference);
        // 3 rad (not 2π − 3): 0.3·exp(−10·9/24)
        assert!(close(r.body_rot, 0.007_055_3, 1e-5), "{}", r.body_rot);
    }
}

mod observation {
    use super::*;

    fn inputs<'a>(sim: &'a SimState, contacts: &'a Contacts, reference: &'a [SimState], code: &'a [f32], shape: &'a BodyShape) -> ObsInput<'a> {
        ObsInput { sim, contacts, reference, next: 1, body_shape: shape, geometry_code: code }
    }

    fn observe(cfg: &TaskConfig, input: &ObsInput) -> Vec<f32> {
        let layout = ObsLayout::new(cfg);
        let mut out = vec![f32::NAN; layout.dim];
        write_obs(cfg, &layout, input, &mut out).expect("valid input");
        out
    }

    /// The whole scene rotated about z by `yaw` and shifted by `shift` (horizontal).
    fn turned(s: &SimState, yaw: f32, shift: Vec3) -> SimState {
        let q = Quat::from_rotation_z(yaw);
        let turn = |b: &BodyState| BodyState { pos: q * b.pos + shift, rot: q * b.rot, lin_vel: q * b.lin_vel, ang_vel: q * b.ang_vel };
        SimState { bodies: std::array::from_fn(|j| turn(&s.bodies[j])), object: turn(&s.object), contact: s.contact }
    }

    #[test]
    fn default_dimension_matches_the_hand_count_and_blocks_tile_it() {
        let cfg = TaskConfig::default();
        // s_p 1 + 23·3 + 24·(6+3+3) + 4 = 362; s_g 24·24 = 576; object 21 + 2 + 9 + 2 + 10·9 = 124;
        // geometry code 64.
        assert_eq!(obs_dim(&cfg), 362 + 576 + 124 + 64);
        let layout = ObsLayout::new(&cfg);
        let mut at = 0;
        for (name, r) in layout.blocks() {
            assert_eq!(r.start, at, "block {name}");
            at = r.end;
        }
        assert_eq!(at, layout.dim);
        let small = TaskConfig {
            key_joints: vec![0, 20, 21],
            guided_contacts: Vec::new(),
            obs: ObsConfig { body_shape: false, future_object_frames: 2, geometry_code_dim: 0, ..ObsConfig::default() },
            ..TaskConfig::default()
        };
        assert_eq!(obs_dim(&small), 358 + 3 * 24 + 21 + 9 + 18);
    }

    #[test]
    fn every_float_is_written() {
        let cfg = TaskConfig::default();
        let reference = [scene(10), scene(11), scene(12)];
        let sim = scene(13);
        let contacts = matching_contacts(&sim);
        let code = vec![0.25; cfg.obs.geometry_code_dim];
        let obs = observe(&cfg, &inputs(&sim, &contacts, &reference, &code, &BodyShape::default()));
        assert!(obs.iter().all(|v| v.is_finite()), "a NaN placeholder survived");
    }

    #[test]
    fn turning_the_whole_scene_about_z_leaves_the_observation_unchanged() {
        let cfg = TaskConfig::default();
        let reference = [scene(20), scene(21), scene(22)];
        let sim = scene(23);
        let contacts = matching_contacts(&sim);
        let code = vec![0.5; cfg.obs.geometry_code_dim];
        let shape = BodyShape::default();
        let base = observe(&cfg, &inputs(&sim, &contacts, &reference, &code, &shape));
        let shift = Vec3::new(2.0, -3.0, 0.0);
        let turned_ref = reference.clone().map(|s| turned(&s, 1.1, shift));
        let turned_sim = turned(&sim, 1.1, shift);
        let other = observe(&cfg, &inputs(&turned_sim, &contacts, &turned_ref, &code, &shape));
        for (i, (a, b)) in base.iter().zip(&other).enumerate() {
            assert!(close(*a, *b, 2e-5), "obs[{i}]: {a} vs {b}");
        }
        // Tilting the scene (about x) is not a heading change and must show.
        let q = Quat::from_rotation_x(0.3);
        let mut tilted = sim.clone();
        tilted.bodies[0].rot = q * tilted.bodies[0].rot;
        let changed = observe(&cfg, &inputs(&tilted, &contacts, &reference, &code, &shape));
        assert!(base.iter().zip(&changed).any(|(a, b)| (a - b).abs() > 1e-3));
    }

    #[test]
    fn known_state_gives_known_entries() {
        let cfg = TaskConfig {
            key_joints: vec![joint::LEFT_HIP],
            obs: ObsConfig { future_object_frames: 3, ..ObsConfig::default() },
            ..TaskConfig::default()
        };
        let yaw90 = Quat::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let mut sim = scene(30);
        sim.bodies[0] = BodyState { pos: Vec3::new(1.0, 2.0, 0.9), rot: yaw90, lin_vel: Vec3::new(0.0, 1.0, 0.0), ang_vel: Vec3::ZERO };
        sim.bodies[joint::LEFT_HIP].pos = Vec3::new(1.0, 3.0, 0.9);
        sim.bodies[joint::LEFT_HIP].rot = yaw90;
        let mut next = sim.clone();
        next.bodies[joint::LEFT_HIP].rot = yaw90 * Quat::from_rotation_x(0.4);
        next.bodies[joint::LEFT_HIP].pos = Vec3::new(1.0, 3.0, 1.0);
        let reference = [sim.clone(), next];
        let contacts = Contacts::NONE;
        let code = vec![0.0; cfg.obs.geometry_code_dim];
        let obs = observe(&cfg, &inputs(&sim, &contacts, &reference, &code, &BodyShape::default()));
        let l = ObsLayout::new(&cfg);
        assert!(close(obs[l.root_height.start], 0.9, 1e-6));
        // Hip 1 m to the root's world +y, which is the heading frame's +x; root velocity likewise.
        let hip = &obs[l.body_pos.start..l.body_pos.start + 3];
        assert!(close(hip[0], 1.0, 1e-6) && close(hip[1], 0.0, 1e-6) && close(hip[2], 0.0, 1e-6), "{hip:?}");
        assert!(close(obs[l.body_vel.start], 1.0, 1e-6) && close(obs[l.body_vel.start + 1], 0.0, 1e-6));
        // World difference = rotation of 0.4 about world y; in the heading frame about x.
        let expected = mat3_to_6d(glam::Mat3::from_rotation_x(0.4));
        for (a, b) in obs[l.ref_rot_diff.clone()].iter().zip(expected) {
            assert!(close(*a, b, 1e-6), "{:?} vs {expected:?}", &obs[l.ref_rot_diff.clone()]);
        }
        assert!(close(obs[l.ref_pos_diff.start + 2], 0.1, 1e-6));
        let ref_pos = &obs[l.ref_pos.clone()];
        assert!(close(ref_pos[0], 1.0, 1e-6) && close(ref_pos[1], 0.0, 1e-6) && close(ref_pos[2], 0.1, 1e-6), "{ref_pos:?}");
        // Both hands expected, none measured: XNOR 0, reference contact 1.
        assert_eq!(&obs[l.contact_xnor.clone()], &[0.0, 0.0]);
        assert_eq!(&obs[l.ref_contact.clone()], &[1.0, 1.0]);
        // Future frames past the end repeat the last reference frame.
        let f = &obs[l.obj_future.clone()];
        assert_eq!(&f[0..9], &f[9..18]);
        assert_eq!(&f[9..18], &f[18..27]);
    }

    #[test]
    fn bad_inputs_are_clear_errors() {
        let cfg = TaskConfig::default();
        let layout = ObsLayout::new(&cfg);
        let s = scene(40);
        let reference = [s.clone()];
        let contacts = Contacts::NONE;
        let shape = BodyShape::default();
        let code = vec![0.0; cfg.obs.geometry_code_dim];
        let mut short = vec![0.0; layout.dim - 1];
        let e = write_obs(&cfg, &layout, &inputs(&s, &contacts, &reference, &code, &shape), &mut short).expect_err("short buffer");
        assert!(e.to_string().contains("obs_dim"), "{e}");
        let mut out = vec![0.0; layout.dim];
        let e = write_obs(&cfg, &layout, &inputs(&s, &contacts, &reference, &code[1..], &shape), &mut out).expect_err("short code");
        assert!(e.to_string().contains("geometry_code_dim"), "{e}");
        let e = write_obs(&cfg, &layout, &inputs(&s, &contacts, &[], &code, &shape), &mut out).expect_err("no reference");
        assert!(e.to_string().contains("no frames"), "{e}");
    }
}

mod normaliser {
    use super::*;

    fn data() -> Vec<f32> {
        let mut rng = Lcg(99);
        (0..3 * 50).map(|i| rng.uniform() * (1.0 + (i % 3) as f32) + 10.0 * (i % 3) as f32).collect()
    }

    /// Two-pass mean and population variance per column of `dim`-wide rows.
    fn two_pass(x: &[f32], dim: usize) -> (Vec<f64>, Vec<f64>) {
        let n = (x.len() / dim) as f64;
        let mean: Vec<f64> = (0..dim).map(|d| x.iter().skip(d).step_by(dim).map(|&v| f64::from(v)).sum::<f64>() / n).collect();
        let var = (0..dim).map(|d| x.iter().skip(d).step_by(dim).map(|&v| (f64::from(v) - mean[d]).powi(2)).sum::<f64>() / n).collect();
        (mean, var)
    }

    #[test]
    fn batches_and_merges_match_two_pass_statistics() {
        let x = data();
        let (mean, var) = two_pass(&x, 3);
        let mut a = RunningNorm::new(3, 5.0);
        a.update(&x[..60]).expect("whole rows");
        a.update(&x[60..90]).expect("whole rows");
        let mut b = RunningNorm::new(3, 5.0);
        b.update(&x[90..]).expect("whole rows");
        a.merge(&b).expect("same dim");
        assert_eq!(a.count(), 50.0);
        for d in 0..3 {
            assert!((f64::from(a.mean()[d]) - mean[d]).abs() < 1e-5, "mean {d}");
            assert!((f64::from(a.var()[d]) - var[d]).abs() < 1e-4, "var {d}");
        }
        let mut one = RunningNorm::new(3, 5.0);
        one.update(&x).expect("whole rows");
        for d in 0..3 {
            assert!((one.mean()[d] - a.mean()[d]).abs() < 1e-5 && (one.var()[d] - a.var()[d]).abs() < 1e-4);
        }
    }

    #[test]
    fn normalises_clips_and_round_trips_through_plain_vectors() {
        let x = data();
        let (mean, var) = two_pass(&x, 3);
        let mut n = RunningNorm::new(3, 2.0);
        n.update(&x).expect("whole rows");
        let mut row = [x[0], x[1], 1000.0];
        n.normalize(&mut row).expect("one row");
        let z0 = (f64::from(x[0]) - mean[0]) / (var[0] + 1e-5).sqrt();
        assert!((f64::from(row[0]) - z0.clamp(-2.0, 2.0)).abs() < 1e-4);
        assert_eq!(row[2], 2.0, "clipped");
        let back = RunningNorm::from_state(&n.to_state(), 2.0).expect("valid state");
        assert_eq!(back.mean(), n.mean());
        assert!(back.var().iter().zip(n.var()).all(|(a, b)| (a - b).abs() <= 1e-6 * b.abs()));
        assert!(n.update(&x[..4]).is_err(), "a partial row is an error");
        assert!(n.merge(&RunningNorm::new(2, 2.0)).is_err());
        let mut bad = n.to_state();
        bad.var[1] = -1.0;
        assert!(RunningNorm::from_state(&bad, 2.0).is_err());
    }

    #[test]
    fn empty_normaliser_is_the_identity() {
        let n = RunningNorm::new(2, 5.0);
        let mut row = [0.5, -1.5];
        n.normalize(&mut row).expect("one row");
        assert!(close(row[0], 0.5, 1e-5) && close(row[1], -1.5, 1e-5));
    }
}

mod termination {
    use super::*;

    fn check(cfg: &TaskConfig, mode: Mode, sim: &SimState, contacts: &Contacts, reference: &SimState) -> Option<Termination> {
        TerminationState::new().check(cfg, mode, sim, contacts, reference, &[])
    }

    #[test]
    fn body_distance_fires_just_above_the_training_threshold() {
        let cfg = TaskConfig::default();
        let reference = scene(50);
        let contacts = matching_contacts(&reference);
        let limit = cfg.termination.train_body_dist_m;
        for (d, fires) in [(limit - 0.001, false), (limit + 0.001, true)] {
            let mut sim = reference.clone();
            sim.bodies[joint::LEFT_ELBOW].pos.x += d;
            let t = check(&cfg, Mode::Training, &sim, &contacts, &reference);
            assert_eq!(matches!(t, Some(Termination::BodyTooFar { body: joint::LEFT_ELBOW, .. })), fires, "{d}: {t:?}");
        }
    }

    #[test]
    fn evaluation_uses_the_mean_body_distance_and_the_object_centroid() {
        let cfg = TaskConfig::default();
        let reference = scene(51);
        let contacts = Contacts::NONE;
        for (d, fires) in [(0.499, false), (0.501, true)] {
            let mut sim = reference.clone();
            sim.bodies.iter_mut().for_each(|b| b.pos.y += d);
            let t = check(&cfg, Mode::Evaluation, &sim, &contacts, &reference);
            assert_eq!(matches!(t, Some(Termination::MeanBodyTooFar { .. })), fires, "{d}: {t:?}");
        }
        for (d, fires) in [(0.249, false), (0.251, true)] {
            let mut sim = reference.clone();
            sim.object.pos.z += d;
            let t = check(&cfg, Mode::Evaluation, &sim, &contacts, &reference);
            assert_eq!(matches!(t, Some(Termination::ObjectTooFar { .. })), fires, "{d}: {t:?}");
        }
    }

    #[test]
    fn floor_contact_ignores_the_feet() {
        let cfg = TaskConfig::default();
        let reference = scene(52);
        let mut contacts = matching_contacts(&reference);
        for b in [joint::LEFT_ANKLE, joint::RIGHT_ANKLE, joint::LEFT_FOOT, joint::RIGHT_FOOT] {
            contacts.floor |= 1 << b;
        }
        assert_eq!(check(&cfg, Mode::Training, &reference, &contacts, &reference), None);
        contacts.floor |= 1 << joint::RIGHT_KNEE;
        assert_eq!(
            check(&cfg, Mode::Training, &reference, &contacts, &reference),
            Some(Termination::FloorContact { body: joint::RIGHT_KNEE })
        );
    }

    #[test]
    fn object_keypoints_fire_just_above_half_a_metre() {
        let cfg = TaskConfig::default();
        let reference = scene(53);
        let contacts = matching_contacts(&reference);
        let corners = box_corners(Vec3::splat(-0.1), Vec3::splat(0.1));
        for (d, fires) in [(0.499, false), (0.501, true)] {
            let mut sim = reference.clone();
            sim.object.pos.x -= d;
            let t = TerminationState::new().check(&cfg, Mode::Training, &sim, &contacts, &reference, &corners);
            assert_eq!(matches!(t, Some(Termination::ObjectKeypointsTooFar { .. })), fires, "{d}: {t:?}");
        }
        // Half a turn about the box's own z moves every corner by 2·sqrt(0.1² + 0.1²).
        let r = BodyState { rot: Quat::IDENTITY, ..reference.object };
        let s = BodyState { rot: Quat::from_rotation_z(std::f32::consts::PI), ..r };
        assert!(close(keypoint_deviation(&corners, &s, &r), 0.282_842_7, 1e-6));
    }

    #[test]
    fn missing_contact_fires_on_the_eleventh_frame_and_resets_on_contact() {
        let cfg = TaskConfig { guided_contacts: vec![0], ..TaskConfig::default() };
        let reference = scene(54);
        let mut touching = matching_contacts(&reference);
        touching.object |= 1 << joint::LEFT_PALM;
        let mut missing = touching;
        missing.object &= !(1 << joint::LEFT_PALM);
        let mut state = TerminationState::new();
        let mut step = |c: &Contacts| state.check(&cfg, Mode::Training, &reference, c, &reference, &[]);
        for _ in 0..10 {
            assert_eq!(step(&missing), None);
        }
        assert_eq!(step(&touching), None, "contact resets the counter");
        for _ in 0..10 {
            assert_eq!(step(&missing), None);
        }
        assert_eq!(step(&missing), Some(Termination::ContactLost { label: 0, frames: 11 }));
        // No expected contact: no count.
        let mut free = reference.clone();
        free.contact[0] = 0.0;
        let mut state = TerminationState::new();
        for _ in 0..20 {
            assert_eq!(state.check(&cfg, Mode::Training, &free, &missing, &free, &[]), None);
        }
        assert_eq!(state.contact_absent_frames(0), 0);
    }

    #[test]
    fn non_finite_state_ends_the_episode() {
        let cfg = TaskConfig::default();
        let reference = scene(55);
        let mut sim = reference.clone();
        sim.bodies[joint::HEAD].lin_vel.x = f32::NAN;
        let t = check(&cfg, Mode::Evaluation, &sim, &Contacts::NONE, &reference);
        assert_eq!(t, Some(Termination::NonFinite));
        assert_eq!(t.map(|t| t.name()), Some("non_finite"));
        assert_eq!(
            Termination::BodyTooFar { body: joint::HEAD, dist_m: 0.3 }.to_string(),
            "head is 0.300 m from its reference"
        );
    }
}
