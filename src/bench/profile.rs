//! `hoi-gpu bench profile`: where a DiT step's (or a PPO iteration's) time goes, per op kind and
//! per layer shape.
//!
//! The step is the one `bench kernels` times (a training step: noising, forward, L1, backward,
//! AdamW; or one denoising step of the sampling loop) or one training iteration of `bench ppo`
//! (rollout and update; its physics runs on the CPU between dispatches). It runs once to warm
//! up, once timed unprofiled, then once more with every dispatch timed alone
//! (`Gpu::start_profile`). A sampling step gets its modulations computed ahead, as in the
//! sampling loop, so only the per-step work is profiled. Each profiled
//! dispatch also pays one submit-and-wait, so the per-op sum exceeds the unprofiled step; both
//! are reported, and the shares are of the per-op sum.

use super::ppo::bench_trainer;
use super::time_s;
use crate::diffusion::ddpm;
use crate::diffusion::schedule::{BetaKind, NoiseSchedule};
use crate::gpu::profile::DispatchRecord;
use crate::gpu::{Gpu, RngStream};
use crate::nn::dit::{steps_per_modulation_chunk, DitConfig, DitModel};
use crate::nn::params::Graph;
use crate::nn::init::{init_tensor, Init};
use crate::rl::train::TrainConfig;
use crate::rng::Rng;
use anyhow::{bail, Result};
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// Which step is profiled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProfileMode {
    Train,
    Sample,
    /// One PPO iteration of `bench ppo`'s load; `batch` is the number of environments.
    Ppo,
}

impl ProfileMode {
    pub fn parse(s: &str) -> Result<ProfileMode> {
        match s {
            "train" => Ok(ProfileMode::Train),
            "sample" => Ok(ProfileMode::Sample),
            "ppo" => Ok(ProfileMode::Ppo),
            other => bail!("unknown profile mode {other:?}: use train, sample or ppo"),
        }
    }
}

/// Shapes listed per op kind in the output (the slowest first).
const TOP_SHAPES: usize = 24;

/// Profiles one step of DiT `name` at `batch` windows (or one PPO iteration with `batch`
/// environments); returns JSON lines: a summary, one per op kind, one per (op, shape) among the
/// slowest.
pub fn profile(gpu: &Gpu, name: &str, mode: ProfileMode, batch: usize) -> Result<Vec<Value>> {
    match mode {
        ProfileMode::Ppo => profile_ppo(gpu, batch),
        ProfileMode::Train | ProfileMode::Sample => profile_dit(gpu, name, mode, batch),
    }
}

fn profile_dit(gpu: &Gpu, name: &str, mode: ProfileMode, batch: usize) -> Result<Vec<Value>> {
    let cfg = DitConfig::by_name(name)?;
    let model = DitModel::new(gpu, cfg, 7)?;
    let schedule = NoiseSchedule::new(BetaKind::Cosine, super::kernels::SAMPLE_STEPS)?;
    let mut step: Box<dyn FnMut() -> Result<()>> = if mode == ProfileMode::Train {
        let mut trainer = ddpm::Trainer::new(&model, schedule, ddpm::TrainOptions::default())?;
        let x0 = init_tensor(&mut Rng::new(3), gpu, &[batch, cfg.tokens, cfg.features], Init::Normal { std: 1.0 })?;
        let model = &model;
        Box::new(move || trainer.step(model, &x0).map(|_| ()))
    } else {
        // As in the sampling loop, the modulations of a chunk of steps are computed ahead, once
        // per chunk: the profiled step is the per-step work that follows.
        let steps = steps_per_modulation_chunk(batch).min(schedule.steps());
        let ts: Vec<f32> = (0..steps).rev().map(|t| t as f32).collect();
        let mods = model.step_modulations(&mut Graph::inference(&model.params), gpu, &ts, batch, None)?;
        let mut rng = RngStream::new(5);
        let mut x = rng.normal(gpu, &[batch, cfg.tokens, cfg.features])?;
        let model = &model;
        let t = steps - 1;
        // Each step denoises the last one's output, a new tensor as in the loop (a kept input
        // would skip the packing of the first product's operand).
        Box::new(move || {
            x = ddpm::denoise_step(model, &schedule, &mut rng, &x, &mods, 0, t)?;
            Ok(())
        })
    };
    step()?;
    gpu.sync()?;
    let ((), unprofiled_s) = time_s(|| {
        step()?;
        gpu.sync()
    })?;
    gpu.start_profile()?;
    step()?;
    let records = gpu.finish_profile()?;
    Ok(lines(name, mode, batch, unprofiled_s, &records))
}

/// [`profile`] of one PPO iteration with the default tracker network and settings; the summary
/// also gives the unprofiled iteration's rollout and update seconds.
fn profile_ppo(gpu: &Gpu, envs: usize) -> Result<Vec<Value>> {
    let mut trainer = bench_trainer(gpu, envs, &TrainConfig::default())?;
    trainer.iterate()?;
    let stats = trainer.iterate()?;
    gpu.start_profile()?;
    trainer.iterate()?;
    let records = gpu.finish_profile()?;
    let mut out = lines("tracker", ProfileMode::Ppo, envs, stats.rollout_s + stats.update_s, &records);
    out[0]["rollout_s"] = json!(stats.rollout_s);
    out[0]["update_s"] = json!(stats.update_s);
    Ok(out)
}

/// Sums of a group of dispatches.
#[derive(Default)]
struct Group {
    dispatches: usize,
    seconds: f64,
    bytes: u64,
    flops: f64,
    counted_seconds: f64,
}

impl Group {
    fn add(&mut self, r: &DispatchRecord) {
        self.dispatches += 1;
        self.seconds += r.seconds;
        self.bytes += r.bytes;
        if let Some(f) = r.flops {
            self.flops += f;
            self.counted_seconds += r.seconds;
        }
    }

    fn json(&self, total_s: f64) -> Value {
        json!({
            "dispatches": self.dispatches,
            "ms": self.seconds * 1e3,
            "share": self.seconds / total_s.max(1e-12),
            "gflops": (self.counted_seconds > 0.0).then(|| self.flops / self.counted_seconds / 1e9),
            "gb_per_s": self.bytes as f64 / self.seconds.max(1e-12) / 1e9,
        })
    }
}

fn lines(name: &str, mode: ProfileMode, batch: usize, unprofiled_s: f64, records: &[DispatchRecord]) -> Vec<Value> {
    let total: f64 = records.iter().map(|r| r.seconds).sum();
    let mut kinds: BTreeMap<&str, Group> = BTreeMap::new();
    let mut shapes: BTreeMap<(&str, Vec<u32>), Group> = BTreeMap::new();
    for r in records {
        kinds.entry(r.kernel).or_default().add(r);
        shapes.entry((r.kernel, r.params.clone())).or_default().add(r);
    }
    let mode_name = match mode {
        ProfileMode::Train => "train",
        ProfileMode::Sample => "sample",
        ProfileMode::Ppo => "ppo",
    };
    let mut out = vec![json!({
        "bench": "profile", "config": name, "mode": mode_name, "batch": batch, "dispatches": records.len(),
        "unprofiled_step_ms": unprofiled_s * 1e3, "profiled_sum_ms": total * 1e3,
        "note": "each profiled dispatch is submitted and waited for alone: shares are of the profiled sum",
    })];
    let mut by_time: Vec<(&&str, &Group)> = kinds.iter().collect();
    by_time.sort_by(|a, b| b.1.seconds.total_cmp(&a.1.seconds));
    for (kernel, g) in by_time {
        let mut v = g.json(total);
        v["op"] = json!(kernel);
        out.push(v);
    }
    let mut by_shape: Vec<(&(&str, Vec<u32>), &Group)> = shapes.iter().collect();
    by_shape.sort_by(|a, b| b.1.seconds.total_cmp(&a.1.seconds));
    for ((kernel, params), g) in by_shape.into_iter().take(TOP_SHAPES) {
        let mut v = g.json(total);
        v["op"] = json!(kernel);
        v["params"] = json!(params);
        out.push(v);
    }
    out
}
