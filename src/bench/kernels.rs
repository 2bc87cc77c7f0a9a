//! GPU kernel and DiT benchmarks: matmul GFLOPS (square and the DiT's layer shapes), fused
//! attention, one DiT training step (fwd + bwd + AdamW) and a 200-step DDPM sampling loop.
//!
//! Every timing first runs the work once untimed (pipeline creation costs ~0.15 s per pipeline
//! on lavapipe), then records the timed repetitions into as few submits as the work allows and
//! waits for the GPU before stopping the clock. Long loops time fewer steps and scale; the line
//! then says so (`timed_steps` < `steps`).

use super::time_s;
use crate::diffusion::ddpm::{self, SampleOptions};
use crate::diffusion::schedule::{BetaKind, NoiseSchedule};
use crate::gpu::ops::{attention, matmul};
use crate::gpu::{Gpu, Tensor};
use crate::nn::dit::{DitConfig, DitModel};
use crate::nn::init::{init_tensor, Init};
use crate::rng::Rng;
use anyhow::Result;
use serde_json::{json, Value};

/// DDPM steps of the sampling benchmark (the paper's sampler).
pub const SAMPLE_STEPS: usize = 200;
/// Windows per training step.
pub const TRAIN_BATCH: usize = 32;

/// The benchmark names, in run order.
pub const BENCH_NAMES: [&str; 4] = ["matmul", "attention", "dit_train", "dit_sample"];

/// How long and which benchmarks run.
#[derive(Clone, Debug, Default)]
pub struct KernelBenchOptions {
    /// Fewer repetitions and steps (a smoke run of every figure).
    pub quick: bool,
    /// Run only these benchmarks (names from [`BENCH_NAMES`]); empty: all.
    pub only: Vec<String>,
    /// Run only these DiT configs (`d512`, `d256`, `d128`); empty: d512 and d256.
    pub configs: Vec<String>,
}

impl KernelBenchOptions {
    fn wants(&self, bench: &str) -> bool {
        self.only.is_empty() || self.only.iter().any(|o| o == bench)
    }
    /// d512 and d256 by default; d128 only when asked for.
    fn wants_config(&self, name: &str) -> bool {
        if self.configs.is_empty() {
            return name != "d128";
        }
        self.configs.iter().any(|c| c == name)
    }
    fn validate(&self) -> Result<()> {
        if let Some(bad) = self.only.iter().find(|o| !BENCH_NAMES.contains(&o.as_str())) {
            anyhow::bail!("unknown benchmark {bad:?}: choose from {BENCH_NAMES:?}");
        }
        for c in &self.configs {
            DitConfig::by_name(c)?;
        }
        Ok(())
    }
    /// Floating-point work per matmul figure.
    fn matmul_flops(&self) -> f64 {
        if self.quick { 1.0e9 } else { 4.0e9 }
    }
    /// Timed training steps: 10, as the PyTorch peer times (its `--train-iters`); 2 steps of a
    /// d512 step's ~2 s moved by ±30 % between runs on the noisy 2-core VM.
    fn train_steps(&self) -> usize {
        if self.quick { 1 } else { 10 }
    }
    /// Timed sampling steps at `batch` (scaled to SAMPLE_STEPS): the whole loop at batch 1, as
    /// the PyTorch peer times it (a loop's set-up, its weights' texture copies and the first
    /// chunk's modulations, is then counted once, not once per 20 steps), 20 steps at batch 32.
    /// Steps are submitted as `generate` submits them (`sampler::STEPS_PER_SUBMIT`).
    fn sample_steps(&self, batch: usize) -> usize {
        match (self.quick, batch) {
            (true, 1) => 10,
            (true, _) => 1,
            (false, 1) => SAMPLE_STEPS,
            (false, _) => 20,
        }
    }
}

/// (m, n, k, label) of the DiT's linear layers for `cfg` at the training batch: x [B·T, in] · Wᵀ.
pub fn dit_matmul_shapes(name: &str, cfg: &DitConfig) -> Vec<(usize, usize, usize, String)> {
    dit_layer_shapes(cfg, TRAIN_BATCH * cfg.tokens, name)
}

/// The same layers at batch 1 (one window's tokens), the rows of a batch-1 sampling step.
pub fn dit_batch1_matmul_shapes(name: &str, cfg: &DitConfig) -> Vec<(usize, usize, usize, String)> {
    dit_layer_shapes(cfg, cfg.tokens, &format!("{name}.b1"))
}

fn dit_layer_shapes(cfg: &DitConfig, rows: usize, prefix: &str) -> Vec<(usize, usize, usize, String)> {
    let d = cfg.d_model;
    [("in_proj", cfg.features, d), ("qkv", d, 3 * d), ("proj", d, d), ("fc1", d, cfg.mlp_hidden), ("fc2", cfg.mlp_hidden, d), ("final", d, cfg.features)]
        .into_iter()
        .map(|(layer, k, n)| (rows, n, k, format!("{prefix}.{layer}")))
        .collect()
}

/// Runs every benchmark, calling `emit` with each result line as it is measured.
pub fn run(gpu: &Gpu, opts: &KernelBenchOptions, emit: &mut dyn FnMut(Value)) -> Result<()> {
    opts.validate()?;
    let adapter = gpu.adapter_info().name.clone();
    let mut out = |mut v: Value| {
        v["adapter"] = json!(adapter);
        emit(v)
    };
    let configs: Vec<(&str, DitConfig)> =
        [("d512", DitConfig::D512), ("d256", DitConfig::D256), ("d128", DitConfig::D128)].into_iter().filter(|(n, _)| opts.wants_config(n)).collect();
    if opts.wants("matmul") {
        for n in [256, 512, 1024] {
            bench_matmul(gpu, n, n, n, false, "square", opts)?.into_iter().for_each(&mut out);
        }
        for (name, cfg) in &configs {
            for (m, n, k, label) in dit_matmul_shapes(name, cfg).into_iter().chain(dit_batch1_matmul_shapes(name, cfg)) {
                bench_matmul(gpu, m, n, k, true, &label, opts)?.into_iter().for_each(&mut out);
            }
        }
    }
    for (name, cfg) in &configs {
        if opts.wants("attention") {
            out(bench_attention(gpu, name, cfg, opts)?);
        }
    }
    for (name, cfg) in &configs {
        if opts.wants("dit_train") {
            out(bench_dit_train(gpu, name, *cfg, opts)?);
        }
        if opts.wants("dit_sample") {
            for batch in [1, TRAIN_BATCH] {
                out(bench_dit_sample(gpu, name, *cfg, batch, opts)?);
            }
        }
    }
    Ok(())
}

fn random_tensor(gpu: &Gpu, rng: &mut Rng, shape: &[usize]) -> Result<Tensor> {
    init_tensor(rng, gpu, shape, Init::Normal { std: 1.0 })
}

/// GFLOPS of `reps` matmuls A [m, k] · B (B [k, n], or [n, k] with `trans_b`) in one submit,
/// with the kernel `matmul` chooses and, where that is the texture kernel, once more with the
/// storage-buffer kernel it replaces (`"kernel"` names each; `"chosen"` marks the first).
pub fn bench_matmul(gpu: &Gpu, m: usize, n: usize, k: usize, trans_b: bool, label: &str, opts: &KernelBenchOptions) -> Result<Vec<Value>> {
    let mut rng = Rng::new(1);
    let a = random_tensor(gpu, &mut rng, &[m, k])?;
    let b = random_tensor(gpu, &mut rng, &if trans_b { [n, k] } else { [k, n] })?;
    let flops = 2.0 * (m * n * k) as f64;
    let reps = ((opts.matmul_flops() / flops).ceil() as usize).clamp(3, 1000);
    let (chosen, buffer_kernel) = matmul::kernel_choice(gpu, a.shape(), b.shape(), false, trans_b)?;
    let kernels = if chosen == buffer_kernel { vec![chosen] } else { vec![chosen, buffer_kernel] };
    let mut lines = Vec::new();
    for kernel in kernels {
        matmul::matmul_using(&a, &b, false, trans_b, kernel)?;
        gpu.sync()?;
        let (_, secs) = time_s(|| {
            for _ in 0..reps {
                matmul::matmul_using(&a, &b, false, trans_b, kernel)?;
            }
            gpu.sync()
        })?;
        lines.push(json!({"bench": "matmul", "shape": label, "m": m, "n": n, "k": k, "trans_b": trans_b,
                          "kernel": format!("{kernel:?}"), "chosen": kernel == chosen,
                          "reps": reps, "ms_per_call": secs * 1e3 / reps as f64, "gflops": flops * reps as f64 / secs / 1e9}));
    }
    Ok(lines)
}

/// Fused attention at the training batch: forward and forward + backward, ms per call.
pub fn bench_attention(gpu: &Gpu, name: &str, cfg: &DitConfig, opts: &KernelBenchOptions) -> Result<Value> {
    let mut rng = Rng::new(2);
    let shape = [TRAIN_BATCH, cfg.tokens, 3 * cfg.d_model];
    let qkv = random_tensor(gpu, &mut rng, &shape)?;
    let dy = random_tensor(gpu, &mut rng, &[TRAIN_BATCH, cfg.tokens, cfg.d_model])?;
    let reps = if opts.quick { 5 } else { 20 };
    let fwd_bwd = || -> Result<()> {
        let out = attention::attention(&qkv, cfg.n_heads, None)?;
        attention::attention_backward(&qkv, &out.probs, &dy, cfg.n_heads)?;
        Ok(())
    };
    fwd_bwd()?;
    gpu.sync()?;
    let (_, fwd_s) = time_s(|| {
        for _ in 0..reps {
            attention::attention(&qkv, cfg.n_heads, None)?;
        }
        gpu.sync()
    })?;
    let (_, both_s) = time_s(|| {
        for _ in 0..reps {
            fwd_bwd()?;
        }
        gpu.sync()
    })?;
    Ok(json!({"bench": "attention", "config": name, "batch": TRAIN_BATCH, "tokens": cfg.tokens,
              "d_model": cfg.d_model, "heads": cfg.n_heads, "reps": reps,
              "fwd_ms": fwd_s * 1e3 / reps as f64, "fwd_bwd_ms": both_s * 1e3 / reps as f64}))
}

/// Training windows per second: noising, DiT forward, L1 loss, backward and AdamW, one submit
/// per step, the loss read back only at the end.
pub fn bench_dit_train(gpu: &Gpu, name: &str, cfg: DitConfig, opts: &KernelBenchOptions) -> Result<Value> {
    let model = DitModel::new(gpu, cfg, 7)?;
    let schedule = NoiseSchedule::new(BetaKind::Cosine, SAMPLE_STEPS)?;
    let mut trainer = ddpm::Trainer::new(&model, schedule, ddpm::TrainOptions::default())?;
    let mut rng = Rng::new(3);
    let x0 = random_tensor(gpu, &mut rng, &[TRAIN_BATCH, cfg.tokens, cfg.features])?;
    trainer.step(&model, &x0)?;
    gpu.sync()?;
    let steps = opts.train_steps();
    let (dispatches_before, submits_before) = gpu.counters();
    let (loss, secs) = time_s(|| {
        let mut loss = None;
        for _ in 0..steps {
            loss = Some(trainer.step(&model, &x0)?);
        }
        loss.expect("at least one step").to_scalar()
    })?;
    let (dispatches, submits) = per_step(gpu, (dispatches_before, submits_before), steps);
    Ok(json!({"bench": "dit_train", "config": name, "batch": TRAIN_BATCH, "timed_steps": steps,
              "s_per_step": secs / steps as f64, "windows_per_s": (TRAIN_BATCH * steps) as f64 / secs,
              "params": model.params.numel(), "last_loss": loss,
              "dispatches_per_step": dispatches, "submits_per_step": submits}))
}

/// Seconds per window of a SAMPLE_STEPS-step ancestral sampling loop at `batch`, all timed steps
/// in one submit.
pub fn bench_dit_sample(gpu: &Gpu, name: &str, cfg: DitConfig, batch: usize, opts: &KernelBenchOptions) -> Result<Value> {
    let model = DitModel::new(gpu, cfg, 7)?;
    let schedule = NoiseSchedule::new(BetaKind::Cosine, SAMPLE_STEPS)?;
    let timed = opts.sample_steps(batch);
    let run = |steps: usize| -> Result<()> {
        let x = ddpm::sample(&model, &schedule, gpu, SampleOptions { batch, seed: 5, steps_per_submit: crate::diffusion::sampler::STEPS_PER_SUBMIT, steps: Some(steps) })?;
        x.to_vec().map(|_| ())
    };
    run(1)?;
    let before = gpu.counters();
    let (_, secs) = time_s(|| run(timed))?;
    let (dispatches, submits) = per_step(gpu, before, timed);
    let loop_s = secs * SAMPLE_STEPS as f64 / timed as f64;
    let mut line = json!({"bench": "dit_sample", "config": name, "batch": batch, "steps": SAMPLE_STEPS,
                          "timed_steps": timed, "s_per_loop": loop_s, "s_per_window": loop_s / batch as f64,
                          "dispatches_per_step": dispatches, "submits_per_step": submits});
    if timed < SAMPLE_STEPS {
        line["note"] = json!(format!("timed {timed} steps, scaled to {SAMPLE_STEPS}"));
    }
    Ok(line)
}

/// (dispatches, submits) per step since `before`.
fn per_step(gpu: &Gpu, before: (u64, u64), steps: usize) -> (f64, f64) {
    let (d, s) = gpu.counters();
    ((d - before.0) as f64 / steps as f64, (s - before.1) as f64 / steps as f64)
}
