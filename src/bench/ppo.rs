//! `hoi-gpu bench ppo`: PPO throughput on this machine. The load is `sim::runs::standing_reference`
//! with the small box (as `bench physics`), the default tracker network and PPO settings. The first
//! iteration is a warm-up (pipeline creation); the next ones are timed: rollout (physics +
//! batched forwards + sampling), update (GAE + epochs × minibatches of loss, backward, AdamW), and
//! both together end to end.

use crate::geometry::objects::object;
use crate::gpu::Gpu;
use crate::motion::skeleton::Skeleton;
use crate::rl::train::{TrainConfig, Trainer};
use crate::sim::runs::standing_reference;
use anyhow::Result;
use serde_json::{json, Value};
use std::sync::Arc;

/// A trainer on the benchmark's load (`bench profile --mode ppo` profiles the same).
pub fn bench_trainer(gpu: &Gpu, envs: usize, config: &TrainConfig) -> Result<Trainer> {
    let box_ = object("smallbox")?;
    let config = TrainConfig { envs, ..config.clone() };
    let reference = Arc::new(standing_reference(&Skeleton::neutral(), Some(&box_), config.task.max_episode_steps + 1, &config.task));
    Trainer::new(gpu, config, vec![reference])
}

/// One JSON line for `envs` environments, timed over `iterations` iterations after a warm-up.
pub fn bench_ppo(gpu: &Gpu, envs: usize, iterations: usize, config: &TrainConfig) -> Result<Value> {
    let mut trainer = bench_trainer(gpu, envs, config)?;
    let config = trainer.config.clone();
    trainer.iterate()?;
    let (mut rollout_s, mut update_s) = (0.0, 0.0);
    for _ in 0..iterations.max(1) {
        let s = trainer.iterate()?;
        rollout_s += s.rollout_s;
        update_s += s.update_s;
    }
    let iters = iterations.max(1) as f64;
    let steps = (config.batch() as f64) * iters;
    Ok(json!({
        "bench": "ppo",
        "envs": envs,
        "envs_per_world": config.envs_per_world,
        "rollout_policy_steps_per_s": steps / rollout_s,
        "update_s": update_s / iters,
        "train_policy_steps_per_s": steps / (rollout_s + update_s),
        "samples_per_update": config.batch(),
        "epochs": config.epochs,
        "minibatch": config.minibatch,
        "hidden": config.policy.hidden,
        "obs_dim": trainer.model.obs_dim,
        "threads": config.threads,
        "adapter": gpu.adapter_info().name,
    }))
}
