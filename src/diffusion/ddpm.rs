//! DDPM with x0-prediction: the training loss (L1 between the predicted and the clean window)
//! and ancestral sampling on the GPU. A sampling loop records many denoising steps into one
//! submit (`steps_per_submit`), so the CPU never waits on the GPU between steps.

use super::schedule::NoiseSchedule;
use crate::gpu::ops::elementwise as ew;
use crate::gpu::optim::{AdamW, AdamWConfig};
use crate::gpu::{Gpu, RngStream, Tensor, Var};
use crate::nn::dit::{steps_per_modulation_chunk, DitModel, Modulations};
use crate::nn::params::Graph;
use crate::rng::Rng;
use anyhow::{ensure, Context, Result};

/// q(x_t | x_0) for one timestep per window: √ᾱ_t · x0 + √(1 − ᾱ_t) · ε, x0 and ε [B, T, F].
pub fn noised(schedule: &NoiseSchedule, x0: &Tensor, noise: &Tensor, timesteps: &[usize]) -> Result<Tensor> {
    let (signal, sigma) = per_window_weights(schedule, x0, timesteps)?;
    let a = ew::mul(x0, &signal)?;
    let b = ew::mul(noise, &sigma)?;
    ew::add(&a, &b)
}

/// [B, 1, 1] tensors of √ᾱ_t and √(1 − ᾱ_t) per window.
fn per_window_weights(schedule: &NoiseSchedule, x0: &Tensor, timesteps: &[usize]) -> Result<(Tensor, Tensor)> {
    let batch = x0.shape().first().copied().unwrap_or(0);
    ensure!(timesteps.len() == batch, "{} timesteps for a batch of {batch} windows", timesteps.len());
    if let Some(&t) = timesteps.iter().find(|&&t| t >= schedule.steps()) {
        anyhow::bail!("timestep {t} is outside the schedule's {} steps", schedule.steps());
    }
    let (signal, sigma): (Vec<f32>, Vec<f32>) = timesteps.iter().map(|&t| schedule.noising_weights(t)).unzip();
    let gpu = x0.gpu();
    Ok((Tensor::from_slice(gpu, &[batch, 1, 1], &signal)?, Tensor::from_slice(gpu, &[batch, 1, 1], &sigma)?))
}

/// Training loss of x0-prediction: L1(model(x_t, c(t)), x0), with x_t noised from x0 by `noise`
/// at `timesteps` (one per window). Returns the scalar loss on `g`'s tape.
pub fn training_loss(
    g: &mut Graph,
    model: &DitModel,
    schedule: &NoiseSchedule,
    x0: &Tensor,
    noise: &Tensor,
    timesteps: &[usize],
) -> Result<Var> {
    let xt = noised(schedule, x0, noise, timesteps)?;
    let t: Vec<f32> = timesteps.iter().map(|&t| t as f32).collect();
    let c = model.timestep_condition(g, x0.gpu(), &t)?;
    let xt = g.constant(&xt);
    let pred = model.forward(g, &xt, &c)?;
    let target = g.constant(x0);
    g.tape.l1(&pred, &target)
}

/// Optimiser settings of DiT training.
#[derive(Clone, Copy, Debug)]
pub struct TrainOptions {
    pub adamw: AdamWConfig,
    /// Global gradient-norm clip (None: no clipping).
    pub max_grad_norm: Option<f32>,
    /// Seed of the timestep draws and the noise stream.
    pub seed: u64,
}

impl Default for TrainOptions {
    /// AdamW lr 1e-4, no weight decay, no clipping (the PyTorch peer's settings).
    fn default() -> Self {
        TrainOptions { adamw: AdamWConfig { lr: 1e-4, weight_decay: 0.0, ..AdamWConfig::default() }, max_grad_norm: None, seed: 0 }
    }
}

/// DiT training state: schedule, optimiser moments, timestep and noise streams.
pub struct Trainer {
    pub schedule: NoiseSchedule,
    pub optimizer: AdamW,
    pub options: TrainOptions,
    timestep_rng: Rng,
    noise: RngStream,
}

impl Trainer {
    pub fn new(model: &DitModel, schedule: NoiseSchedule, options: TrainOptions) -> Result<Trainer> {
        let params: Vec<&Tensor> = model.params.tensors().iter().collect();
        let optimizer = AdamW::new(options.adamw, &params)?;
        Ok(Trainer { schedule, optimizer, options, timestep_rng: Rng::new(options.seed), noise: RngStream::new(options.seed) })
    }

    /// One step on the windows x0 [B, T, F]: uniform timesteps, fresh noise, L1 loss, backward,
    /// AdamW; recorded into one submit. Returns the loss tensor `[1]` (read it back only when
    /// logging).
    pub fn step(&mut self, model: &DitModel, x0: &Tensor) -> Result<Tensor> {
        let gpu = x0.gpu();
        let batch = x0.shape().first().copied().unwrap_or(0);
        let steps = self.schedule.steps();
        let timesteps: Vec<usize> = (0..batch).map(|_| ((self.timestep_rng.unit_f64() * steps as f64) as usize).min(steps - 1)).collect();
        let noise = self.noise.normal(gpu, x0.shape())?;
        let mut g = Graph::training(&model.params);
        let loss = training_loss(&mut g, model, &self.schedule, x0, &noise, &timesteps)?;
        let grads = g.backward(&loss)?;
        let grads: Vec<Tensor> = model
            .params
            .ids()
            .map(|id| grads.get(id).cloned().map_or_else(|| Tensor::zeros(gpu, model.params.get(id).shape()), Ok))
            .collect::<Result<_>>()?;
        let params: Vec<&Tensor> = model.params.tensors().iter().collect();
        self.optimizer.step(&params, &grads.iter().collect::<Vec<_>>(), self.options.max_grad_norm)?;
        gpu.submit();
        Ok(loss.value().clone())
    }
}

/// One ancestral step from the model's x̂0: x_{t−1} = c_x0[t]·x̂0 + c_xt[t]·x_t + √β̃_t · z
/// (no noise at t = 0; `noise` may then be None).
pub fn posterior_step(schedule: &NoiseSchedule, t: usize, xt: &Tensor, x0_hat: &Tensor, noise: Option<&Tensor>) -> Result<Tensor> {
    ensure!(t < schedule.steps(), "timestep {t} is outside the schedule's {} steps", schedule.steps());
    let a = ew::scale(x0_hat, schedule.posterior_coef_x0[t])?;
    let b = ew::scale(xt, schedule.posterior_coef_xt[t])?;
    let mean = ew::add(&a, &b)?;
    let var = schedule.posterior_variance[t];
    match noise {
        Some(z) if var > 0.0 => {
            let z = ew::scale(z, var.sqrt())?;
            ew::add(&mean, &z)
        }
        _ => Ok(mean),
    }
}

/// CPU reference of [`posterior_step`] on host values.
pub fn posterior_step_cpu(schedule: &NoiseSchedule, t: usize, xt: &[f32], x0_hat: &[f32], noise: &[f32]) -> Vec<f32> {
    let sd = (schedule.posterior_variance[t] as f64).sqrt();
    let (cx0, cxt) = (schedule.posterior_coef_x0[t] as f64, schedule.posterior_coef_xt[t] as f64);
    xt.iter()
        .zip(x0_hat)
        .zip(noise)
        .map(|((&x, &x0), &z)| (cx0 * x0 as f64 + cxt * x as f64 + sd * z as f64) as f32)
        .collect()
}

/// One step of [`sample`] at timestep `t`: x̂0 from the model with this step's modulations (the
/// rows of `mods` from `row` on, one per window of `x`), then the ancestral posterior step.
pub fn denoise_step(model: &DitModel, schedule: &NoiseSchedule, rng: &mut RngStream, x: &Tensor, mods: &Modulations, row: usize, t: usize) -> Result<Tensor> {
    let mut g = Graph::inference(&model.params);
    let m = mods.rows(&mut g, row, x.shape()[0])?;
    let xv = g.constant(x);
    let x0_hat = model.forward_modulated(&mut g, &xv, &m, None)?;
    let z = if t > 0 { Some(rng.normal(x.gpu(), x.shape())?) } else { None };
    posterior_step(schedule, t, x, x0_hat.value(), z.as_ref())
}

/// How a sampling loop runs.
#[derive(Clone, Copy, Debug)]
pub struct SampleOptions {
    pub batch: usize,
    pub seed: u64,
    /// Denoising steps recorded per submit (the whole loop is one submit when ≥ the step count).
    pub steps_per_submit: usize,
    /// Run only the last `steps` of the schedule's steps (None: all), e.g. to time a shorter loop.
    pub steps: Option<usize>,
}

/// Ancestral sampling from pure noise: x_T ~ N(0, I), then T denoising steps down to x_0;
/// returns x_0 [batch, tokens, features] (not read back). Noise comes from the engine's
/// counter-based stream `opts.seed`, so a seed gives the same samples on every adapter.
pub fn sample(model: &DitModel, schedule: &NoiseSchedule, gpu: &Gpu, opts: SampleOptions) -> Result<Tensor> {
    let cfg = model.config;
    ensure!(opts.batch > 0, "sampling needs a batch of at least one window");
    let steps = opts.steps.unwrap_or(schedule.steps()).min(schedule.steps());
    let shape = [opts.batch, cfg.tokens, cfg.features];
    let mut rng = RngStream::new(opts.seed);
    let mut x = rng.normal(gpu, &shape).context("initial noise")?;
    let order: Vec<usize> = (0..steps).rev().collect();
    let mut i = 0;
    for chunk in order.chunks(steps_per_modulation_chunk(opts.batch)) {
        let ts: Vec<f32> = chunk.iter().map(|&t| t as f32).collect();
        let mods = model.step_modulations(&mut Graph::inference(&model.params), gpu, &ts, opts.batch, None)?;
        for (j, &t) in chunk.iter().enumerate() {
            x = denoise_step(model, schedule, &mut rng, &x, &mods, j * opts.batch, t)?;
            i += 1;
            if i % opts.steps_per_submit.max(1) == 0 {
                gpu.submit();
            }
        }
    }
    gpu.submit();
    Ok(x)
}
