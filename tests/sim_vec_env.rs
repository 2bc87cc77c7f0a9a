//! Parallel environments: determinism across thread counts, tracking a standing reference, resets.

use glam::{Mat3, Quat, Vec3};
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::fk::forward;
use hoi_gpu::motion::kinematics::frames_to_states;
use hoi_gpu::motion::skeleton::{joint, Skeleton, NUM_ROT_JOINTS};
use hoi_gpu::sim::config::TaskConfig;
use hoi_gpu::sim::humanoid::HumanoidDesc;
use hoi_gpu::sim::pd::PdMode;
use hoi_gpu::sim::termination::Mode;
use hoi_gpu::sim::vec_env::{Reference, VecEnv, VecEnvConfig, ACTION_DIM};
use std::sync::Arc;

/// A standing body slowly raising its left arm, built by forward kinematics at 30 fps.
fn arm_raise(frames: usize) -> Arc<Reference> {
    let skel = Skeleton::neutral();
    let root = Vec3::Z * skel.pelvis_rest_height();
    let frames: Vec<Frame> = (0..frames)
        .map(|t| {
            let mut local = [Quat::IDENTITY; NUM_ROT_JOINTS];
            local[joint::LEFT_SHOULDER] = Quat::from_rotation_x(0.5 * t as f32 / frames as f32);
            let pose = forward(&skel, root, &local);
            Frame {
                obj_pos: Vec3::new(1.0, 0.0, 0.2),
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
        object: None,
        geometry_code: vec![0.0; task.obs.geometry_code_dim],
    })
}

fn config(num_envs: usize, threads: usize) -> VecEnvConfig {
    VecEnvConfig { num_envs, threads, seed: 7, pd: PdMode::SoftLock, task: TaskConfig::default(), mode: Mode::Training }
}

/// Small deterministic actions that differ per env and step.
fn actions(n: usize, step: usize) -> Vec<f32> {
    (0..n * ACTION_DIM).map(|i| 0.02 * ((i * 31 + step * 17) % 13) as f32 / 13.0 - 0.01).collect()
}

#[test]
fn buffers_are_bit_identical_for_1_and_2_threads() {
    let reference = arm_raise(40);
    let run = |threads: usize| {
        let mut env = VecEnv::new(config(4, threads), vec![reference.clone()]).expect("env");
        let mut log = env.observations().to_vec();
        for step in 0..45 {
            env.step(&actions(4, step)).expect("step");
            log.extend_from_slice(env.observations());
            log.extend_from_slice(env.rewards());
            log.extend_from_slice(env.dones());
        }
        log
    };
    let (one, two) = (run(1), run(2));
    assert!(one.iter().all(|v| v.is_finite()));
    assert!(one.iter().zip(&two).all(|(a, b)| a.to_bits() == b.to_bits()), "1 vs 2 threads differ");
}

#[test]
fn pd_tracks_a_slow_reference_until_its_end_then_resets() {
    let reference = arm_raise(20);
    let mut env = VecEnv::new(config(2, 1), vec![reference]).expect("env");
    let zero = vec![0.0; 2 * ACTION_DIM];
    let mut ended = [false; 2];
    for _ in 0..19 {
        env.step(&zero).expect("step");
        for (k, &d) in env.dones().iter().enumerate() {
            ended[k] |= d == 1.0;
        }
        assert!(env.rewards().iter().all(|&r| r > 0.3), "tracking reward {:?}", env.rewards());
        assert!(env.terminated().iter().all(|&t| t == 0.0), "terminated: {:?}", env.last_episode_ends());
    }
    assert_eq!(ended, [true, true], "every episode reaches the end of its 20-frame reference");
    let ends = env.last_episode_ends();
    assert!(ends.iter().all(|e| e.is_some_and(|e| e.termination.is_none() && e.steps >= 1)), "{ends:?}");
}

#[test]
fn wrong_action_length_is_an_error() {
    let mut env = VecEnv::new(config(2, 1), vec![arm_raise(10)]).expect("env");
    let err = env.step(&[0.0; 5]).expect_err("must fail");
    assert!(format!("{err:#}").contains("action floats"));
}

#[test]
fn the_final_observation_of_a_cut_episode_survives_the_auto_reset() {
    // Two copies with the same seed: one auto-resets, the other stops where its episode ended.
    // At the step an episode is cut by the end of its reference, the first one's final
    // observation must be the second one's observation, and differ from its own (reset) row.
    let reference = arm_raise(12);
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
