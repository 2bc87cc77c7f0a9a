//! Parallel environments: determinism across thread counts (with a falling object too), tracking
//! a standing reference, resets, failure-weighted starts.

use glam::{Mat3, Quat, Vec3};
use hoi_gpu::geometry::objects::object;
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::fk::forward;
use hoi_gpu::motion::kinematics::{frames_to_states, SimState};
use hoi_gpu::motion::skeleton::{joint, Skeleton, NUM_ROT_JOINTS};
use hoi_gpu::sim::config::TaskConfig;
use hoi_gpu::sim::humanoid::HumanoidDesc;
use hoi_gpu::sim::pd::PdMode;
use hoi_gpu::sim::start_sampler::HardStartConfig;
use hoi_gpu::sim::termination::Mode;
use hoi_gpu::sim::vec_env::{Reference, VecEnv, VecEnvConfig, ACTION_DIM, PHYSICS_STEPS_PER_POLICY_STEP};
use hoi_gpu::sim::world::{ObjectDesc, World};
use std::sync::Arc;

/// A standing body slowly raising its left arm, built by forward kinematics at 30 fps, with the
/// reference object still at 1 m in front, 0.6 m up; `object` names a catalogue object to
/// simulate there (it then falls to the floor), `None` leaves the object out of the simulation.
fn arm_raise(frames: usize, object_name: Option<&str>) -> Arc<Reference> {
    let skel = Skeleton::neutral();
    let root = Vec3::Z * skel.pelvis_rest_height();
    let frames: Vec<Frame> = (0..frames)
        .map(|t| {
            let mut local = [Quat::IDENTITY; NUM_ROT_JOINTS];
            local[joint::LEFT_SHOULDER] = Quat::from_rotation_x(0.5 * t as f32 / frames as f32);
            let pose = forward(&skel, root, &local);
            Frame {
                obj_pos: Vec3::new(1.0, 0.0, 0.6),
                obj_rot: Mat3::IDENTITY,
                joint_pos: pose.positions,
                joint_rot: std::array::from_fn(|j| Mat3::from_quat(pose.rotations[j])),
                contact: [0.0, 0.0, 1.0, 1.0],
            }
        })
        .collect();
    let task = TaskConfig::default();
    Arc::new(Reference {
        name: "arm_raise".into(),
        states: frames_to_states(&frames, 30.0),
        humanoid: Arc::new(HumanoidDesc::from_skeleton(&skel)),
        body_shape: skel.shape,
        object: object_name.map(|n| Arc::new(ObjectDesc::from(&object(n).expect("a catalogue object")))),
        geometry_code: vec![0.0; task.obs.geometry_code_dim],
    })
}

fn config(num_envs: usize, threads: usize) -> VecEnvConfig {
    VecEnvConfig { num_envs, threads, seed: 7, pd: PdMode::SoftLock, task: TaskConfig::default(), mode: Mode::Training, envs_per_world: 1 }
}

/// Small deterministic actions that differ per env and step.
fn actions(n: usize, step: usize) -> Vec<f32> {
    (0..n * ACTION_DIM).map(|i| 0.02 * ((i * 31 + step * 17) % 13) as f32 / 13.0 - 0.01).collect()
}

/// Observations, rewards and dones of 4 envs over 45 steps (episodes end and auto-reset).
fn rollout(reference: &Arc<Reference>, threads: usize) -> Vec<f32> {
    rollout_with(config(4, threads), reference)
}

fn rollout_with(cfg: VecEnvConfig, reference: &Arc<Reference>) -> Vec<f32> {
    let n = cfg.num_envs;
    let mut env = VecEnv::new(cfg, vec![reference.clone()]).expect("env");
    let mut log = env.observations().to_vec();
    for step in 0..45 {
        env.step(&actions(n, step)).expect("step");
        log.extend_from_slice(env.observations());
        log.extend_from_slice(env.rewards());
        log.extend_from_slice(env.dones());
    }
    log
}

fn assert_bit_identical(one: &[f32], two: &[f32]) {
    assert!(one.iter().all(|v| v.is_finite()));
    assert_eq!(one.len(), two.len());
    let differing = one.iter().zip(two).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    assert_eq!(differing, 0, "the two runs differ in {differing} of {} floats", one.len());
}

#[test]
fn buffers_are_bit_identical_for_1_and_2_threads() {
    let reference = arm_raise(40, None);
    assert_bit_identical(&rollout(&reference, 1), &rollout(&reference, 2));
}

#[test]
fn buffers_are_bit_identical_for_1_and_2_threads_with_a_falling_object() {
    let reference = arm_raise(40, Some("smallbox"));
    let one = rollout(&reference, 1);
    assert_bit_identical(&one, &rollout(&reference, 2));
    // The object is simulated (it falls, so its reward terms drop): not a copy of the reference.
    assert_ne!(one, rollout(&arm_raise(40, None), 1), "the simulated object changes observations and rewards");
}

#[test]
fn shared_worlds_are_bit_identical_for_1_and_2_threads() {
    // 6 environments, 4 per world: a full world and one of 2, stepped on different threads.
    let reference = arm_raise(40, Some("smallbox"));
    let shared = |threads| rollout_with(VecEnvConfig { envs_per_world: 4, ..config(6, threads) }, &reference);
    let one = shared(1);
    assert_bit_identical(&one, &shared(2));
    // rapier solves a shared world in another order than six own worlds (how far the motion
    // drifts is chaotic with a falling box; tests/sim_world.rs bounds it for standing humanoids).
    assert_ne!(one, rollout_with(config(6, 1), &reference));
}

#[test]
fn reseeding_shared_worlds_gives_a_fresh_vec_env() {
    let reference = arm_raise(40, Some("smallbox"));
    let cfg = VecEnvConfig { envs_per_world: 3, ..config(6, 1) };
    let mut used = VecEnv::new(cfg.clone(), vec![reference.clone()]).expect("env");
    for step in 0..30 {
        used.step(&actions(6, step)).expect("step");
    }
    used.reseed_and_reset(7).expect("reseed");
    let mut fresh = VecEnv::new(cfg, vec![reference]).expect("env");
    for step in 0..20 {
        assert_bit_identical(used.observations(), fresh.observations());
        used.step(&actions(6, step)).expect("step");
        fresh.step(&actions(6, step)).expect("step");
        assert_bit_identical(used.rewards(), fresh.rewards());
    }
}

#[test]
fn envs_per_world_out_of_range_is_a_clear_error() {
    for k in [0, 16] {
        let e = VecEnv::new(VecEnvConfig { envs_per_world: k, ..config(4, 1) }, vec![arm_raise(10, None)]).err().expect("rejected");
        assert!(format!("{e:#}").contains("envs_per_world"), "{e:#}");
    }
}

#[test]
fn pd_tracks_a_slow_reference_until_its_end_then_resets() {
    let reference = arm_raise(20, None);
    let task = TaskConfig::default();
    let mut env = VecEnv::new(config(2, 1), vec![reference]).expect("env");
    let zero = vec![0.0; 2 * ACTION_DIM];
    let mut ended = [false; 2];
    // Without a simulated object the object terms see the reference's own object, so they are at
    // their maximum and r = α·r_g + (1 − α)·Σ w_obj: recover the humanoid term r_g from r.
    let w = &task.reward.object;
    let object_max = w.pos + w.rot + w.vel + w.ang_vel;
    let alpha = task.reward.alpha;
    let mut worst_human = f32::INFINITY;
    for _ in 0..19 {
        env.step(&zero).expect("step");
        for (k, &d) in env.dones().iter().enumerate() {
            ended[k] |= d == 1.0;
        }
        for &r in env.rewards() {
            worst_human = worst_human.min((r - (1.0 - alpha) * object_max) / alpha);
        }
        assert!(env.terminated().iter().all(|&t| t == 0.0), "terminated: {:?}", env.last_episode_ends());
    }
    // Measured 1.1995 of the 1.2 maximum (body terms 1.0 + hand contacts 0.2): one wrong hand
    // contact label costs 0.1, an RMS joint error of 3 cm per axis costs 0.05 of body_pos alone.
    assert!(worst_human > 1.15, "humanoid tracking term {worst_human} (rewards {:?})", env.rewards());
    assert_eq!(ended, [true, true], "every episode reaches the end of its 20-frame reference");
    let ends = env.last_episode_ends();
    assert!(ends.iter().all(|e| e.is_some_and(|e| e.termination.is_none() && e.steps >= 1)), "{ends:?}");
}

#[test]
fn wrong_action_length_is_an_error() {
    let mut env = VecEnv::new(config(2, 1), vec![arm_raise(10, None)]).expect("env");
    let err = env.step(&[0.0; 5]).expect_err("must fail");
    assert!(format!("{err:#}").contains("action floats"));
}

#[test]
fn the_final_observation_of_a_cut_episode_survives_the_auto_reset() {
    // Two copies with the same seed: one auto-resets, the other stops where its episode ended.
    // At the step an episode is cut by the end of its reference, the first one's final
    // observation must be the second one's observation, and differ from its own (reset) row.
    let reference = arm_raise(12, None);
    let mut resetting = VecEnv::new(config(3, 1), vec![reference.clone()]).expect("env");
    let mut stopping = VecEnv::new(config(3, 1), vec![reference]).expect("env");
    stopping.set_auto_reset(false);
    let dim = resetting.obs_dim();
    let zero = vec![0.0; 3 * ACTION_DIM];
    let mut seen = [false; 3];
    for _ in 0..12 {
        resetting.step(&zero).expect("step");
        stopping.step(&zero).expect("step");
        let ended: Vec<usize> = (0..3).filter(|&e| !seen[e] && resetting.dones()[e] == 1.0).collect();
        for e in ended {
            seen[e] = true;
            assert_eq!(stopping.dones()[e], 1.0, "env {e}: both copies end together");
            assert_eq!(resetting.terminated()[e], 0.0, "env {e} was cut by the end of its reference, not terminated");
            let row = e * dim..(e + 1) * dim;
            let final_row = &resetting.final_observations()[row.clone()];
            assert_eq!(final_row, &stopping.observations()[row.clone()], "env {e}: final observation");
            assert_ne!(final_row, &resetting.observations()[row], "env {e}: the reset row is a new episode");
        }
    }
    assert_eq!(seen, [true; 3], "every episode ends within the 12-frame reference");
    for e in 0..3 {
        assert!(stopping.is_finished(e), "without auto-reset env {e} waits for reset_to");
    }
    let frozen = stopping.observations().to_vec();
    stopping.step(&zero).expect("step");
    assert_eq!(stopping.observations(), &frozen[..], "finished environments are not stepped");
    stopping.reset_to(1, 0, 0).expect("reset_to");
    assert!(!stopping.is_finished(1) && stopping.frame(1) == 0);
    assert!(stopping.reset_to(1, 0, 11).is_err(), "the last frame cannot start an episode");
}

/// With `pd_target_lead_frames` = L a policy step drives the PD toward reference frame t + 1 + L
/// (the last frame once that runs past the end): the environment's state after one step equals a
/// world stepped by hand toward exactly that frame, bit for bit, and differs from lead 0.
#[test]
fn pd_targets_lead_the_reference_by_the_configured_frames_clamped_at_its_end() {
    let reference = arm_raise(30, None);
    let step_env = |lead: usize, frame: usize| {
        let mut cfg = config(1, 1);
        cfg.task.pd_target_lead_frames = lead;
        let mut env = VecEnv::new(cfg, vec![reference.clone()]).expect("env");
        env.reset_to(0, 0, frame).expect("reset");
        env.step(&vec![0.0; ACTION_DIM]).expect("step");
        env.sim_state(0)
    };
    let by_hand = |target_frame: usize, frame: usize| {
        let mut world = World::new(reference.humanoid.clone(), None, PdMode::SoftLock).expect("world");
        world.reset(&reference.states[frame]).expect("reset");
        let global: Vec<Quat> = reference.states[target_frame].bodies.iter().map(|b| b.rot).collect();
        world.set_pd_targets(&reference.humanoid.local_rotations(&global));
        for _ in 0..PHYSICS_STEPS_PER_POLICY_STEP {
            world.step();
        }
        world.state()
    };
    let positions = |s: &hoi_gpu::motion::kinematics::SimState| s.bodies.iter().flat_map(|b| b.pos.to_array()).collect::<Vec<f32>>();
    for (lead, frame, target) in [(0, 5, 6), (4, 5, 10), (4, 26, 29), (100, 0, 29)] {
        assert_bit_identical(&positions(&step_env(lead, frame)), &positions(&by_hand(target, frame)));
    }
    assert_ne!(positions(&step_env(4, 5)), positions(&step_env(0, 5)), "a lead of 4 frames changes the step");
}

#[test]
fn hard_starts_record_where_each_episode_began_and_stay_thread_independent() {
    let refs = vec![arm_raise(25, None), arm_raise(12, None)];
    let lengths = [25, 12];
    let run = |threads: usize| {
        let mut env = VecEnv::new(config(4, threads), refs.clone()).expect("env");
        env.use_hard_starts(HardStartConfig { bin_frames: 5, fail_steps: 3, floor: 0.1, decay: 1.0 }).expect("sampler");
        env.reset_all().expect("reset");
        let (mut observed, mut ended) = (Vec::new(), 0usize);
        for step in 0..40 {
            env.step(&actions(4, step)).expect("step");
            observed.extend_from_slice(env.observations());
            for (end, &done) in env.last_episode_ends().iter().zip(env.dones()) {
                if done < 0.5 {
                    continue;
                }
                let end = end.expect("a done environment has an episode end");
                assert!(end.termination.is_none(), "the slow arm raise is tracked: {end:?}");
                assert_eq!(end.start_frame + end.steps, lengths[end.reference] - 1, "an unterminated episode runs from its start to its reference's last frame: {end:?}");
                ended += 1;
            }
        }
        (observed, env.start_sampler().expect("set above").counts(), ended)
    };
    let (one, counts_one, ended) = run(1);
    let (two, counts_two, _) = run(2);
    assert_bit_identical(&one, &two);
    assert_eq!(counts_one, counts_two);
    let (failures, episodes) = counts_one.split_at(counts_one.len() / 2);
    assert!(ended >= 8, "only {ended} episodes ended");
    assert_eq!(episodes.iter().sum::<f32>() as usize, ended, "every ended episode is counted once");
    assert!(failures.iter().all(|&f| f == 0.0), "no episode was terminated: {failures:?}");
}

#[test]
fn first_frame_starts_take_their_share_of_the_resets() {
    let refs = vec![arm_raise(30, None), arm_raise(20, None)];
    let mut env = VecEnv::new(config(64, 2), refs).expect("env");
    let at_zero = |env: &VecEnv| (0..64).filter(|&i| env.frame(i) == 0).count();
    // Uniform starts put ~1/24 of the episodes at frame 0.
    assert!(at_zero(&env) < 12, "{} of 64 at frame 0", at_zero(&env));
    env.use_first_frame_starts(1.0).expect("share");
    env.reset_all().expect("reset");
    assert_eq!(at_zero(&env), 64);
    env.use_first_frame_starts(0.5).expect("share");
    env.reset_all().expect("reset");
    assert!((20..=44).contains(&at_zero(&env)), "{} of 64 at frame 0", at_zero(&env));
    assert!(env.use_first_frame_starts(1.5).is_err());
}

/// `track --kinematic-body`: the body follows its reference exactly and the object alone is
/// simulated, so a body walking into a box shoves it, and a body standing still leaves it be.
#[test]
fn a_kinematic_body_follows_its_reference_and_moves_the_object_it_walks_into() {
    use hoi_gpu::rl::track::{track_references, Controller};
    use hoi_gpu::sim::runs::standing_reference;
    let task = TaskConfig::default();
    let boxed = object("smallbox").unwrap();
    let still = standing_reference(&Skeleton::neutral(), Some(&boxed), 61, &task);
    // The same reference walking 0.6 m toward the box (at x = 0.7 m) over 2 s.
    let mut walking = standing_reference(&Skeleton::neutral(), Some(&boxed), 61, &task);
    for (t, s) in walking.states.iter_mut().enumerate() {
        for b in &mut s.bodies {
            b.pos.x += 0.01 * t as f32;
            b.lin_vel.x += 0.3;
        }
    }
    let walking = Arc::new(walking);
    let runs = track_references(&Controller::KinematicBody, &[Arc::new(still), walking.clone()], &task, 2, 1).unwrap();
    let object_x = |states: &[SimState]| states.iter().map(|s| s.object.pos.x).collect::<Vec<_>>();
    let (still_track, still_states) = &runs[0];
    assert_eq!(still_track.termination, None, "nothing disturbs a box beside a statue");
    let xs = object_x(still_states);
    assert!(xs.iter().all(|x| (x - xs[0]).abs() < 1e-3), "the box beside the statue moved: {xs:?}");
    let (_, walked) = &runs[1];
    for (t, s) in walked.iter().enumerate() {
        for (b, r) in s.bodies.iter().zip(&walking.states[t].bodies) {
            assert!((b.pos - r.pos).length() < 1e-4 && b.rot.angle_between(r.rot) < 1e-3, "frame {t}: body {:?} off its reference {:?}", b.pos, r.pos);
        }
    }
    let xs = object_x(walked);
    assert!(xs[xs.len() - 1] - xs[0] > 0.05, "the box the body walked into stayed: {xs:?}");
}
