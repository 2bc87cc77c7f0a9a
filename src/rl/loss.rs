//! The PPO loss on the tape, and its plain CPU reference.
//!
//! logp = Σ_A log N(action; mean, exp(log_std)²); ratio = exp(logp − old_logp);
//! policy = mean(max(−adv·ratio, −adv·clip(ratio, 1−ε, 1+ε))); value = mean((V − returns)²);
//! entropy = mean over N of Σ_A (½ + ½ln 2π + log_std); bound = mean over N of
//! Σ_A (relu(mean − 1)² + relu(−1 − mean)²) (keeps the action means inside the range the
//! environment clamps to, as PHC's bounds loss); approx_kl = mean((ratio − 1) − ln ratio).
//! loss = policy + value_coef·value − entropy_coef·entropy + bound_coef·bound.
//!
//! The per-sample terms come from one fused kernel and its backward (`gpu::ops::ppo`), whose
//! clamp and max pass gradients as PyTorch's do (except on the measure-zero boundaries).

use super::policy::{ActorCritic, HALF_LN_2PI};
use crate::gpu::ops::ppo::PpoTermCoefs;
use crate::gpu::{HostTensor, Tensor, Var};
use crate::nn::params::{Graph, ParamGrads};
use anyhow::{ensure, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Loss weights and the clip range.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossCoefs {
    /// ε of the clipped surrogate.
    pub clip: f32,
    pub value_coef: f32,
    pub entropy_coef: f32,
    pub bound_coef: f32,
}

impl Default for LossCoefs {
    /// PHC-like: ε 0.2, value weight 0.5 (value and policy have separate optimisers here, so the
    /// weight only scales the critic's learning signal), no entropy bonus, bounds weight 10.
    fn default() -> Self {
        LossCoefs { clip: 0.2, value_coef: 0.5, entropy_coef: 0.0, bound_coef: 10.0 }
    }
}

/// A minibatch on the GPU: `obs` [N, O] (normalised), `actions` [N, A], and per sample
/// (old log-probability, advantage, return) [N, 3], the layout the fused loss kernel reads.
pub struct Batch {
    pub obs: Tensor,
    pub actions: Tensor,
    pub samples: Tensor,
}

/// The same minibatch in host memory.
#[derive(Clone, Debug)]
pub struct HostBatch {
    pub obs: HostTensor,
    pub actions: HostTensor,
    pub old_logp: HostTensor,
    pub advantages: HostTensor,
    pub returns: HostTensor,
}

impl HostBatch {
    pub fn to_gpu(&self, gpu: &crate::gpu::Gpu) -> Result<Batch> {
        let n = self.obs.shape[0];
        ensure!(self.actions.shape.first() == Some(&n), "`actions` has shape {:?} but `obs` has {n} rows", self.actions.shape);
        for (name, t) in [("old_logp", &self.old_logp), ("advantages", &self.advantages), ("returns", &self.returns)] {
            ensure!(t.shape == [n], "`{name}` has shape {:?}, expected [{n}] (one per row of `obs`)", t.shape);
        }
        let samples: Vec<f32> = (0..n).flat_map(|i| [self.old_logp.data[i], self.advantages.data[i], self.returns.data[i]]).collect();
        Ok(Batch { obs: self.obs.to_gpu(gpu)?, actions: self.actions.to_gpu(gpu)?, samples: Tensor::from_slice(gpu, &[n, 3], &samples)? })
    }
}

/// The loss and its terms as tape variables: `loss` [1]; `means` [6], the per-sample terms of
/// [`PPO_TERMS`](crate::gpu::ops::ppo::PPO_TERMS) averaged over the minibatch; `entropy` [1].
pub struct LossVars {
    pub loss: Var,
    pub means: Var,
    pub entropy: Var,
}

/// Loss terms as numbers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LossValues {
    pub loss: f64,
    pub policy: f64,
    pub value: f64,
    pub entropy: f64,
    pub bound: f64,
    pub approx_kl: f64,
    /// Fraction of samples whose ratio lies outside [1 − ε, 1 + ε].
    pub clip_fraction: f64,
}

impl LossVars {
    /// Reads every term back with one submit.
    pub fn read(&self) -> Result<LossValues> {
        let v = Tensor::read_many(&[self.loss.value(), self.means.value(), self.entropy.value()])?;
        let m = |i: usize| v[1][i] as f64;
        Ok(LossValues { loss: v[0][0] as f64, policy: m(1), value: m(2), entropy: v[2][0] as f64, bound: m(3), approx_kl: m(4), clip_fraction: m(5) })
    }
}

/// Records the PPO loss of `batch` on `g`: the per-sample terms in one fused kernel
/// ([`Tape::ppo_terms`](crate::gpu::Tape::ppo_terms)), their mean over the minibatch, and the
/// entropy, which depends on the log-std alone.
pub fn ppo_loss(g: &mut Graph, model: &ActorCritic, batch: &Batch, coefs: &LossCoefs) -> Result<LossVars> {
    let n = batch.obs.shape()[0];
    let a = model.act_dim;
    ensure!(batch.actions.shape() == [n, a], "actions have shape {:?}, expected [{n}, {a}]", batch.actions.shape());
    ensure!(batch.samples.shape() == [n, 3], "per-sample data has shape {:?}, expected [{n}, 3]", batch.samples.shape());
    let t = &mut *g;
    let obs = t.constant(&batch.obs);
    let heads = model.forward(t, &obs)?;
    let log_std = t.param(model.log_std);
    let tape = &mut t.tape;
    let term_coefs = PpoTermCoefs { clip: coefs.clip, value_coef: coefs.value_coef, bound_coef: coefs.bound_coef };
    let terms = tape.ppo_terms(&heads.mean, &log_std, &heads.value, &batch.actions, &batch.samples, term_coefs)?;
    let means = tape.mean(&terms, 0, false)?;
    let weighted = tape.slice(&means, 0, 0, 1)?;
    let sum_log_std = tape.sum_all(&log_std)?;
    let entropy = tape.affine(&sum_log_std, 1.0, (a as f64 * (0.5 + HALF_LN_2PI)) as f32)?;
    let weighted_entropy = tape.scale(&entropy, -coefs.entropy_coef)?;
    let loss = tape.add(&weighted, &weighted_entropy)?;
    Ok(LossVars { loss, means, entropy })
}

/// Gradients of the loss for every parameter, in store order (zeros where it has none).
pub fn loss_gradients(model: &ActorCritic, grads: &ParamGrads) -> Result<Vec<Tensor>> {
    model.store.ids().map(|id| match grads.get(id) {
        Some(g) => Ok(g.clone()),
        None => Tensor::zeros(model.store.get(id).gpu(), model.store.get(id).shape()),
    }).collect()
}

/// CPU reference (f64) of [`ppo_loss`]'s terms for weights named as in the store (`actor.0.weight`,
/// ..., `log_std`) and a host batch. Hidden layers are inferred from the weight names.
pub fn ppo_loss_cpu(weights: &BTreeMap<String, HostTensor>, batch: &HostBatch, coefs: &LossCoefs) -> Result<LossValues> {
    let (n, _o) = (batch.obs.shape[0], batch.obs.shape[1]);
    let mean = mlp_cpu(weights, "actor", &batch.obs)?;
    let value = mlp_cpu(weights, "critic", &batch.obs)?;
    let log_std = weights.get("log_std").context("weights have no `log_std`")?;
    let a = log_std.data.len();
    let (lo, hi) = (1.0 - coefs.clip as f64, 1.0 + coefs.clip as f64);
    let mut out = LossValues::default();
    let sum_log_std: f64 = log_std.data.iter().map(|&v| v as f64).sum();
    for i in 0..n {
        let mut logp = 0.0;
        let mut bound = 0.0;
        for k in 0..a {
            let (m, ls) = (mean[i * a + k], log_std.data[k] as f64);
            let z = (batch.actions.data[i * a + k] as f64 - m) / ls.exp();
            logp += -0.5 * z * z - ls - HALF_LN_2PI;
            bound += (m - 1.0).max(0.0).powi(2) + (-1.0 - m).max(0.0).powi(2);
        }
        let log_ratio = logp - batch.old_logp.data[i] as f64;
        let ratio = log_ratio.exp();
        let adv = batch.advantages.data[i] as f64;
        out.policy += (-adv * ratio).max(-adv * ratio.clamp(lo, hi));
        out.value += (value[i] - batch.returns.data[i] as f64).powi(2);
        out.bound += bound;
        out.approx_kl += ratio - 1.0 - log_ratio;
        out.clip_fraction += f64::from(u8::from(!(lo..=hi).contains(&ratio)));
    }
    let nf = n as f64;
    out.policy /= nf;
    out.value /= nf;
    out.bound /= nf;
    out.approx_kl /= nf;
    out.clip_fraction /= nf;
    out.entropy = sum_log_std + a as f64 * (0.5 + HALF_LN_2PI);
    out.loss = out.policy + coefs.value_coef as f64 * out.value - coefs.entropy_coef as f64 * out.entropy + coefs.bound_coef as f64 * out.bound;
    Ok(out)
}

/// `prefix.0`, `prefix.2`, ... Linear layers with SiLU between them, in f64; returns [N × out].
fn mlp_cpu(weights: &BTreeMap<String, HostTensor>, prefix: &str, x: &HostTensor) -> Result<Vec<f64>> {
    let n = x.shape[0];
    let mut h: Vec<f64> = x.data.iter().map(|&v| v as f64).collect();
    let mut width = x.shape[1];
    let mut k = 0;
    while let Some(w) = weights.get(&format!("{prefix}.{k}.weight")) {
        let b = weights.get(&format!("{prefix}.{k}.bias")).with_context(|| format!("weights have no `{prefix}.{k}.bias`"))?;
        ensure!(w.shape.len() == 2 && w.shape[1] == width, "`{prefix}.{k}.weight` has shape {:?}, expected [_, {width}]", w.shape);
        let out = w.shape[0];
        let mut y = vec![0.0f64; n * out];
        for i in 0..n {
            for o in 0..out {
                let mut s = b.data[o] as f64;
                for j in 0..width {
                    s += h[i * width + j] * w.data[o * width + j] as f64;
                }
                y[i * out + o] = s;
            }
        }
        k += 2;
        if weights.contains_key(&format!("{prefix}.{k}.weight")) {
            y.iter_mut().for_each(|v| *v *= 1.0 / (1.0 + (-*v).exp()));
        }
        h = y;
        width = out;
    }
    ensure!(k > 0, "weights have no `{prefix}.0.weight`");
    Ok(h)
}
