//! Exploration noise of the Gaussian policy, white or temporally correlated.
//!
//! Each action dimension of each environment carries a unit-variance AR(1) process
//! n_t = α·n_{t−1} + √(1 − α²)·ε_t (ε_t standard normal), and the rollout acts
//! a_t = mean_t + σ·n_t. Every n_t is N(0, 1), so each action's marginal is the policy's
//! N(mean, σ²) and PPO's log-probabilities, ratio and KL use that marginal unchanged (the
//! "coloured noise" practice of Eberhard et al. 2023; the correlation only changes which states
//! the rollouts visit). Why correlate: under the training rules a humanoid driven by zero actions
//! plus white noise of σ = 0.05 ends its episodes after 24 policy steps instead of 39, because
//! every step's independent kick unsettles its balance; the same σ at α = 0.95 costs far less
//! (30 steps). A new episode (and every environment reset) starts from a fresh stationary draw.
//! With α = 0 the process is white and draws exactly what earlier versions drew.
//!
//! Measured (gait-2 data, 1.62M policy steps, otherwise the defaults): α = 0.95 lengthened the
//! training episodes (41 against 32 steps over the last 400 iterations) but the tracker held
//! fewer test frames under the evaluation rules (15.4 % against 18.7 % for white noise), so the
//! default stays 0.

use crate::rng::Rng;
use anyhow::{ensure, Result};

/// The noise state of `envs` environments × `dims` action dimensions.
pub struct ExplorationNoise {
    alpha: f32,
    dims: usize,
    state: Vec<f32>,
}

impl ExplorationNoise {
    pub fn new(alpha: f32, envs: usize, dims: usize) -> Result<ExplorationNoise> {
        validate_correlation(alpha)?;
        Ok(ExplorationNoise { alpha, dims, state: vec![0.0; envs * dims] })
    }

    /// Fresh stationary draws for every environment (after all of them were reset).
    pub fn restart_all(&mut self, rng: &mut Rng) {
        if self.alpha > 0.0 {
            self.state.iter_mut().for_each(|n| *n = rng.normal());
        }
    }

    /// A fresh stationary draw for environment `env` (its episode ended).
    pub fn restart(&mut self, env: usize, rng: &mut Rng) {
        if self.alpha > 0.0 {
            self.state[env * self.dims..(env + 1) * self.dims].iter_mut().for_each(|n| *n = rng.normal());
        }
    }

    /// Advances every process one step; returns n_t, [envs × dims] row-major.
    pub fn advance(&mut self, rng: &mut Rng) -> &[f32] {
        let (a, b) = (self.alpha, (1.0 - self.alpha * self.alpha).sqrt());
        self.state.iter_mut().for_each(|n| *n = a * *n + b * rng.normal());
        &self.state
    }
}

/// α must lie in [0, 1): 1 would freeze the noise for a whole episode.
pub fn validate_correlation(alpha: f32) -> Result<()> {
    ensure!(alpha.is_finite() && (0.0..1.0).contains(&alpha), "noise_correlation {alpha} must lie in [0, 1) (0 = white noise)");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Lag-1 autocorrelation and variance of one long run of one process.
    fn moments(alpha: f32, steps: usize) -> (f64, f64) {
        let mut noise = ExplorationNoise::new(alpha, 1, 1).unwrap();
        let mut rng = Rng::new(11);
        noise.restart_all(&mut rng);
        let xs: Vec<f64> = (0..steps).map(|_| noise.advance(&mut rng)[0] as f64).collect();
        let var = xs.iter().map(|x| x * x).sum::<f64>() / steps as f64;
        let lag1 = xs.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / (steps - 1) as f64;
        (lag1 / var, var)
    }

    #[test]
    fn the_process_has_unit_variance_and_the_asked_correlation() {
        for alpha in [0.0, 0.8, 0.95] {
            let (corr, var) = moments(alpha, 200_000);
            assert!((corr - alpha as f64).abs() < 0.01, "α {alpha}: lag-1 correlation {corr}");
            assert!((var - 1.0).abs() < 0.05, "α {alpha}: variance {var}");
        }
    }

    #[test]
    fn white_noise_draws_what_plain_normal_draws_would() {
        let mut noise = ExplorationNoise::new(0.0, 3, 2).unwrap();
        let (mut a, mut b) = (Rng::new(5), Rng::new(5));
        noise.restart_all(&mut a);
        noise.restart(1, &mut a);
        let drawn = noise.advance(&mut a).to_vec();
        let plain: Vec<f32> = (0..6).map(|_| b.normal()).collect();
        assert_eq!(drawn, plain);
    }

    #[test]
    fn a_restart_gives_only_that_environment_a_fresh_draw() {
        let mut noise = ExplorationNoise::new(0.9, 2, 3).unwrap();
        let mut rng = Rng::new(7);
        noise.restart_all(&mut rng);
        let before = noise.state.clone();
        noise.restart(1, &mut rng);
        assert_eq!(noise.state[..3], before[..3]);
        assert!(noise.state[3..].iter().zip(&before[3..]).all(|(x, y)| x != y));
    }

    #[test]
    fn a_correlation_of_one_or_more_is_refused() {
        for alpha in [1.0, 1.5, -0.1, f32::NAN] {
            let err = ExplorationNoise::new(alpha, 1, 1).err().expect("refused").to_string();
            assert!(err.contains("noise_correlation"), "{err}");
        }
    }
}
