//! DDPM noise schedules: betas, cumulative alphas and the posterior q(x_{t-1} | x_t, x_0).
//!
//! Everything is computed in f64 and stored as f32 (the precision the GPU kernels use).
//! Step indices run 0..steps; step t noises with `alphas_cumprod[t]`.

use anyhow::{bail, Result};

/// How betas grow over the diffusion steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BetaKind {
    /// Betas linear from 1e-4 to 0.02, both scaled by 1000 / steps (Nichol & Dhariwal) so a
    /// short schedule still ends near pure noise.
    Linear,
    /// alphas_cumprod = cos²(((t/steps) + s) / (1 + s) · π/2), s = 0.008, betas clipped at 0.999.
    Cosine,
}

impl std::str::FromStr for BetaKind {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "linear" => Ok(Self::Linear),
            "cosine" => Ok(Self::Cosine),
            other => bail!("unknown beta schedule {other:?}: use \"linear\" or \"cosine\""),
        }
    }
}

/// Per-step constants of a DDPM schedule (all vectors have `steps` entries).
#[derive(Clone, Debug)]
pub struct NoiseSchedule {
    pub kind: BetaKind,
    pub betas: Vec<f32>,
    /// ᾱ_t = Π_{s≤t} (1 − β_s).
    pub alphas_cumprod: Vec<f32>,
    /// ᾱ_{t−1}, with ᾱ_{−1} = 1.
    pub alphas_cumprod_prev: Vec<f32>,
    /// β̃_t = β_t (1 − ᾱ_{t−1}) / (1 − ᾱ_t); zero at t = 0.
    pub posterior_variance: Vec<f32>,
    /// Coefficient of x̂_0 in the posterior mean: β_t √ᾱ_{t−1} / (1 − ᾱ_t).
    pub posterior_coef_x0: Vec<f32>,
    /// Coefficient of x_t in the posterior mean: (1 − ᾱ_{t−1}) √α_t / (1 − ᾱ_t).
    pub posterior_coef_xt: Vec<f32>,
}

/// Cosine schedule offset s (keeps β_0 from being vanishingly small).
const COSINE_OFFSET: f64 = 0.008;
/// Upper clip of cosine betas (avoids a singular last step).
const COSINE_MAX_BETA: f64 = 0.999;

impl NoiseSchedule {
    /// Builds a schedule of `steps` steps (200 and 1000 are the usual choices; at least 2).
    pub fn new(kind: BetaKind, steps: usize) -> Result<Self> {
        if steps < 2 {
            bail!("a diffusion schedule needs at least 2 steps, got {steps}");
        }
        Ok(Self::from_betas(kind, &base_betas(kind, steps)))
    }

    /// The schedule of `steps` (≤ `base_steps`) evenly spaced timesteps of the `base_steps`
    /// schedule of `kind` (Nichol & Dhariwal respacing): β'_i = 1 − ᾱ_{t_i} / ᾱ_{t_{i−1}}, so the
    /// kept steps have exactly the base schedule's ᾱ. Returns the kept base timesteps (ascending,
    /// first 0 and last `base_steps − 1`): the step index the model is told.
    pub fn respaced(kind: BetaKind, base_steps: usize, steps: usize) -> Result<(NoiseSchedule, Vec<usize>)> {
        if steps < 2 || steps > base_steps {
            bail!("cannot respace a {base_steps}-step schedule to {steps} steps (need 2..={base_steps})");
        }
        let kept: Vec<usize> = (0..steps).map(|i| (i * (base_steps - 1) + (steps - 1) / 2) / (steps - 1)).collect();
        let acp = cumulative_f64(&base_betas(kind, base_steps));
        let betas: Vec<f64> = kept.iter().enumerate()
            .map(|(i, &t)| 1.0 - acp[t] / if i == 0 { 1.0 } else { acp[kept[i - 1]] })
            .collect();
        Ok((Self::from_betas(kind, &betas), kept))
    }

    fn from_betas(kind: BetaKind, betas: &[f64]) -> Self {
        let acp = cumulative_f64(betas);
        let acp_prev: Vec<f64> = std::iter::once(1.0).chain(acp[..acp.len() - 1].iter().copied()).collect();
        let per_step = |f: &dyn Fn(usize) -> f64| -> Vec<f32> { (0..betas.len()).map(|t| f(t) as f32).collect() };
        Self {
            kind,
            betas: per_step(&|t| betas[t]),
            alphas_cumprod: per_step(&|t| acp[t]),
            alphas_cumprod_prev: per_step(&|t| acp_prev[t]),
            posterior_variance: per_step(&|t| betas[t] * (1.0 - acp_prev[t]) / (1.0 - acp[t])),
            posterior_coef_x0: per_step(&|t| betas[t] * acp_prev[t].sqrt() / (1.0 - acp[t])),
            posterior_coef_xt: per_step(&|t| (1.0 - acp_prev[t]) * (1.0 - betas[t]).sqrt() / (1.0 - acp[t])),
        }
    }

    /// Number of diffusion steps.
    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// (√ᾱ_t, √(1 − ᾱ_t)): the weights of x_0 and the noise in q(x_t | x_0).
    pub fn noising_weights(&self, t: usize) -> (f32, f32) {
        let a = self.alphas_cumprod[t] as f64;
        (a.sqrt() as f32, (1.0 - a).sqrt() as f32)
    }
}

fn base_betas(kind: BetaKind, steps: usize) -> Vec<f64> {
    match kind {
        BetaKind::Linear => linear_betas(steps),
        BetaKind::Cosine => cosine_betas(steps),
    }
}

/// ᾱ_t = Π_{s≤t} (1 − β_s), in f64.
fn cumulative_f64(betas: &[f64]) -> Vec<f64> {
    let mut running = 1.0f64;
    betas.iter().map(|b| {
        running *= 1.0 - b;
        running
    }).collect()
}

fn linear_betas(steps: usize) -> Vec<f64> {
    let scale = 1000.0 / steps as f64;
    let (start, end) = (1e-4 * scale, 0.02 * scale);
    (0..steps).map(|i| start + (end - start) * i as f64 / (steps - 1) as f64).collect()
}

fn cosine_betas(steps: usize) -> Vec<f64> {
    let f = |i: usize| {
        let u = (i as f64 / steps as f64 + COSINE_OFFSET) / (1.0 + COSINE_OFFSET);
        (u * std::f64::consts::FRAC_PI_2).cos().powi(2)
    };
    (0..steps).map(|i| (1.0 - f(i + 1) / f(i)).min(COSINE_MAX_BETA)).collect()
}
