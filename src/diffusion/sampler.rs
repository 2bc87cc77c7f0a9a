//! Sampling the generator: DDPM ancestral sampling over the full 1000-step schedule or a
//! respaced one (e.g. 200 steps), and deterministic DDIM (η = 0). Batched windows; many
//! denoising steps are recorded per submit. The DiT's adaLN modulations of a chunk of steps are
//! computed at once (`DitModel::step_modulations`: the timesteps and conditions are known
//! before the loop), which spares a batch-1 loop its one-row products. After every step the given values S are written
//! into the model's x̂0 (x̂0 ← x̂0 + mask·(S − x̂0)), so conditions hold exactly.

use super::ddpm::posterior_step;
use super::generator::{ConditionBatch, Generator};
use super::schedule::{BetaKind, NoiseSchedule};
use crate::gpu::ops::elementwise as ew;
use crate::gpu::{RngStream, Tensor};
use crate::nn::dit::steps_per_modulation_chunk;
use crate::nn::params::{Graph, ParamStore};
use anyhow::{bail, Context, Result};
use serde::Serialize;

/// Denoising steps recorded per submit while sampling.
pub const STEPS_PER_SUBMIT: usize = 25;

/// Which sampler, with how many steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Sampler {
    /// Ancestral DDPM; fewer steps than the training schedule's means respaced.
    Ddpm { steps: usize },
    /// DDIM, η = 0, on evenly spaced timesteps.
    Ddim { steps: usize },
}

impl Sampler {
    /// From the CLI words `ddpm` / `ddim` and a step count.
    pub fn parse(kind: &str, steps: usize) -> Result<Sampler> {
        match kind {
            "ddpm" => Ok(Sampler::Ddpm { steps }),
            "ddim" => Ok(Sampler::Ddim { steps }),
            other => bail!("unknown sampler {other:?}: use ddpm or ddim"),
        }
    }

    /// From `kind:steps`, e.g. `ddpm:200` or `ddim:50` (configs and CLI flags).
    pub fn parse_pair(s: &str) -> Result<Sampler> {
        let (kind, steps) = s.split_once(':').with_context(|| format!("sampler {s:?} must look like ddpm:200 or ddim:50"))?;
        let steps: usize = steps.parse().with_context(|| format!("sampler {s:?}: steps must be a number"))?;
        anyhow::ensure!(steps > 0, "sampler {s:?}: at least one step");
        Sampler::parse(kind, steps)
    }

    pub fn steps(&self) -> usize {
        match *self {
            Sampler::Ddpm { steps } | Sampler::Ddim { steps } => steps,
        }
    }

    /// A short label, e.g. `DDPM 200`.
    pub fn label(&self) -> String {
        match self {
            Sampler::Ddpm { steps } => format!("DDPM {steps}"),
            Sampler::Ddim { steps } => format!("DDIM {steps}"),
        }
    }
}

/// Samples clean tokens [B, T, TOKEN_DIM] for the windows of `cond` with the weights `weights`
/// (the model's own store or its EMA copy). The same seed gives the same tokens.
pub fn sample_tokens(model: &Generator, weights: &ParamStore, cond: &ConditionBatch, sampler: Sampler, seed: u64) -> Result<Tensor> {
    let base_steps = model.spec.diffusion_steps;
    let (schedule, timesteps) = NoiseSchedule::respaced(BetaKind::Cosine, base_steps, sampler.steps())
        .with_context(|| format!("{} with a {base_steps}-step model", sampler.label()))?;
    let gpu = cond.values.gpu().clone();
    let terms = {
        let mut g = Graph::inference(weights);
        let t = model.condition_terms(&mut g, cond)?;
        (t.input_bias.value().clone(), t.text.value().clone())
    };
    let shape = cond.values.shape().to_vec();
    let mut rng = RngStream::new(seed);
    let mut x = rng.normal(&gpu, &shape).context("initial noise")?;
    let keep = ew::sub(&Tensor::full(&gpu, &shape, 1.0)?, &cond.mask)?;
    let given = ew::mul(&cond.values, &cond.mask)?;
    let (batch, order): (usize, Vec<usize>) = (shape[0], (0..timesteps.len()).rev().collect());
    let mut i = 0;
    for chunk in order.chunks(steps_per_modulation_chunk(batch)) {
        let ts: Vec<f32> = chunk.iter().map(|&step| timesteps[step] as f32).collect();
        let mods = {
            let mut g = Graph::inference(weights);
            let text = g.constant(&terms.1);
            model.dit.step_modulations(&mut g, &gpu, &ts, batch, Some(&text))?
        };
        for (j, &step) in chunk.iter().enumerate() {
            let mut g = Graph::inference(weights);
            let m = mods.rows(&mut g, j * batch, batch)?;
            let (xv, input_bias) = (g.constant(&x), g.constant(&terms.0));
            let x0 = model.dit.forward_modulated(&mut g, &xv, &m, Some(&input_bias))?;
            let x0 = ew::add(&ew::mul(x0.value(), &keep)?, &given)?;
            x = match sampler {
                Sampler::Ddpm { .. } => {
                    let z = if step > 0 { Some(rng.normal(&gpu, &shape)?) } else { None };
                    posterior_step(&schedule, step, &x, &x0, z.as_ref())?
                }
                Sampler::Ddim { .. } => ddim_step(&schedule, step, &x, &x0)?,
            };
            i += 1;
            if i % STEPS_PER_SUBMIT == 0 {
                gpu.submit();
            }
        }
    }
    gpu.submit();
    Ok(x)
}

/// One DDIM (η = 0) step: x_prev = √ᾱ_prev·x̂0 + √(1 − ᾱ_prev)·ε̂ with ε̂ = (x_t − √ᾱ_t·x̂0) / √(1 − ᾱ_t).
pub fn ddim_step(schedule: &NoiseSchedule, step: usize, xt: &Tensor, x0: &Tensor) -> Result<Tensor> {
    let (cx0, cxt) = ddim_coefficients(schedule, step);
    ew::add(&ew::scale(x0, cx0)?, &ew::scale(xt, cxt)?)
}

/// (coefficient of x̂0, coefficient of x_t) of a DDIM step, from f64.
pub fn ddim_coefficients(schedule: &NoiseSchedule, step: usize) -> (f32, f32) {
    let a = schedule.alphas_cumprod[step] as f64;
    let a_prev = schedule.alphas_cumprod_prev[step] as f64;
    let ratio = ((1.0 - a_prev) / (1.0 - a)).sqrt();
    ((a_prev.sqrt() - ratio * a.sqrt()) as f32, ratio as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn respaced_schedules_keep_the_base_alphas_and_ddim_moves_along_the_noise_direction() {
        let base = NoiseSchedule::new(BetaKind::Cosine, 1000).unwrap();
        let (s, kept) = NoiseSchedule::respaced(BetaKind::Cosine, 1000, 200).unwrap();
        assert_eq!((kept[0], kept[199], kept.len()), (0, 999, 200));
        for (i, &t) in kept.iter().enumerate() {
            assert!((s.alphas_cumprod[i] - base.alphas_cumprod[t]).abs() < 1e-6, "step {i} (t = {t})");
        }
        let (full, all) = NoiseSchedule::respaced(BetaKind::Cosine, 1000, 1000).unwrap();
        assert_eq!(all, (0..1000).collect::<Vec<_>>());
        assert!(full.betas.iter().zip(&base.betas).all(|(a, b)| (a - b).abs() < 1e-6));
        assert!(NoiseSchedule::respaced(BetaKind::Cosine, 1000, 1001).is_err());
        // x_t built from (x0, ε) exactly: one DDIM step lands on √ᾱ_prev·x0 + √(1 − ᾱ_prev)·ε.
        let (x0, eps) = (0.7f64, -1.3f64);
        for step in [0usize, 1, 100, 199] {
            let (a, ap) = (s.alphas_cumprod[step] as f64, s.alphas_cumprod_prev[step] as f64);
            let xt = a.sqrt() * x0 + (1.0 - a).sqrt() * eps;
            let (cx0, cxt) = ddim_coefficients(&s, step);
            let got = cx0 as f64 * x0 + cxt as f64 * xt;
            let want = ap.sqrt() * x0 + (1.0 - ap).sqrt() * eps;
            assert!((got - want).abs() < 1e-5, "step {step}: {got} vs {want}");
        }
        assert_eq!(ddim_coefficients(&s, 0), (1.0, 0.0));
    }
}
