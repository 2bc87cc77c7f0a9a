//! Criterion benches of the physics: one 120 Hz step of one world (humanoid alone, humanoid +
//! smallbox), and one policy step of 16 worlds on 1 and 2 threads. Run: `cargo bench --bench physics`.

use criterion::{criterion_group, criterion_main, Criterion};
use hoi_gpu::geometry::objects;
use hoi_gpu::motion::skeleton::Skeleton;
use hoi_gpu::sim::config::TaskConfig;
use hoi_gpu::sim::humanoid::HumanoidDesc;
use hoi_gpu::sim::pd::PdMode;
use hoi_gpu::sim::runs::standing_reference;
use hoi_gpu::sim::termination::Mode;
use hoi_gpu::sim::vec_env::{VecEnv, VecEnvConfig, ACTION_DIM};
use hoi_gpu::sim::world::{ObjectDesc, World};
use std::sync::Arc;

fn one_world(c: &mut Criterion) {
    let humanoid = Arc::new(HumanoidDesc::from_skeleton(&Skeleton::neutral()));
    let smallbox = objects::object("smallbox").expect("catalogue object");
    for (name, object) in [("physics_step/humanoid", None), ("physics_step/humanoid+smallbox", Some(Arc::new(ObjectDesc::from(&smallbox))))] {
        let mut w = World::new(humanoid.clone(), object, PdMode::SoftLock).expect("world");
        c.bench_function(name, |b| b.iter(|| w.step()));
    }
}

fn policy_steps(c: &mut Criterion) {
    let task = TaskConfig::default();
    let smallbox = objects::object("smallbox").expect("catalogue object");
    let reference = Arc::new(standing_reference(&Skeleton::neutral(), Some(&smallbox), task.max_episode_steps + 1, &task));
    for threads in [1, 2] {
        let cfg = VecEnvConfig { num_envs: 16, threads, seed: 1, pd: PdMode::SoftLock, task: task.clone(), mode: Mode::Training, envs_per_world: 1 };
        let mut env = VecEnv::new(cfg, vec![reference.clone()]).expect("env");
        let actions = vec![0.0; 16 * ACTION_DIM];
        c.bench_function(&format!("policy_step/16_envs_{threads}_threads"), |b| b.iter(|| env.step(&actions).expect("step")));
    }
}

criterion_group!(benches, one_world, policy_steps);
criterion_main!(benches);
