//! Generalised advantage estimation (Schulman et al. 2016) over a rollout of T steps × N
//! environments, row-major [T, N].
//!
//! δ_t = r_t + γ·(1 − done_t)·V_{t+1} − V_t;  A_t = δ_t + γλ·(1 − done_t)·A_{t+1};
//! returns = A + V[..T]. `done_t` = 1 when the episode ended after step t: nothing is bootstrapped
//! across it. An episode cut by the time limit is not terminal: the trainer adds γ·V(final
//! observation) to its last reward before calling this, so the cut is still a `done` here.

use anyhow::{ensure, Result};

/// Advantages and returns, both [T, N].
#[derive(Clone, Debug, PartialEq)]
pub struct Gae {
    pub advantages: Vec<f32>,
    pub returns: Vec<f32>,
}

/// GAE(γ, λ) of `rewards` [T, N], `values` [T + 1, N] (the last row: values of the observations
/// after the last step) and `dones` [T, N] (0 or 1), accumulated in f64.
pub fn gae(rewards: &[f32], values: &[f32], dones: &[f32], envs: usize, gamma: f32, lambda: f32) -> Result<Gae> {
    ensure!(envs > 0, "GAE needs at least one environment");
    ensure!(rewards.len().is_multiple_of(envs), "rewards hold {} floats, not a whole number of {envs}-env rows", rewards.len());
    let steps = rewards.len() / envs;
    ensure!(dones.len() == rewards.len(), "dones hold {} floats but rewards {}", dones.len(), rewards.len());
    ensure!(values.len() == (steps + 1) * envs, "values hold {} floats; [T + 1, N] = [{}, {envs}] needs {}", values.len(), steps + 1, (steps + 1) * envs);
    ensure!((0.0..=1.0).contains(&gamma) && (0.0..=1.0).contains(&lambda), "gamma {gamma} and lambda {lambda} must lie in [0, 1]");
    let (g, gl) = (gamma as f64, gamma as f64 * lambda as f64);
    let mut advantages = vec![0.0f32; rewards.len()];
    let mut next = vec![0.0f64; envs];
    for t in (0..steps).rev() {
        for (e, next) in next.iter_mut().enumerate() {
            let i = t * envs + e;
            let keep = 1.0 - dones[i] as f64;
            let delta = rewards[i] as f64 + g * keep * values[i + envs] as f64 - values[i] as f64;
            *next = delta + gl * keep * *next;
            advantages[i] = *next as f32;
        }
    }
    let returns = advantages.iter().zip(values).map(|(&a, &v)| a + v).collect();
    Ok(Gae { advantages, returns })
}
