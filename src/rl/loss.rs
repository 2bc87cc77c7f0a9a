//! The PPO loss on the tape, and its plain CPU reference.
//!
//! logp = Σ_A log N(action; mean, exp(log_std)²); ratio = exp(logp − old_logp);
//! policy = mean(max(−adv·ratio, −adv·clip(ratio, 1−ε, 1+ε))); value = mean((V − returns)²);
//! entropy = mean over N of Σ_A (½ + ½ln 2π + log_std); bound = mean over N of
//! Σ_A (relu(mean − 1)² + relu(−1 − mean)²) (keeps the action means inside the range the
//! environment clamps to, as PHC's bounds loss); approx_kl = mean((ratio − 1) − ln ratio).
//! loss = policy + value_coef·value − entropy_coef·entropy + bound_coef·bound.
//!
//! clip and max are built from ReLUs: clip(r) = lo + relu(r − lo) − relu(r − hi) and
//! max(a, b) = b + relu(a − b), which give the same gradients as PyTorch's clamp/maximum except
//! on the measure-zero boundaries.

use super::policy::{ActorCritic, HALF_LN_2PI};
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

/// A minibatch on the GPU: `obs` [N, O] (normalised), `actions` [N, A], `old_logp`,
/// `advantages`, `returns` [N].
pub struct Batch {
    pub obs: Tensor,
    pub actions: Tensor,
    pub old_logp: Tensor,
    pub advantages: Tensor,
    pub returns: Tensor,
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
        for (name, t) in [("actions", &self.actions), ("old_logp", &self.old_logp), ("advantages", &self.advantages), ("returns", &self.returns)] {
            ensure!(t.shape.first() == Some(&n), "`{name}` has shape {:?} but `obs` has {n} rows", t.shape);
        }
        Ok(Batch {
            obs: self.obs.to_gpu(gpu)?,
            actions: self.actions.to_gpu(gpu)?,
            old_logp: self.old_logp.to_gpu(gpu)?,
            advantages: self.advantages.to_gpu(gpu)?,
            returns: self.returns.to_gpu(gpu)?,
        })
    }
}

/// The loss terms as tape variables (each shape [1]).
pub struct LossVars {
    pub loss: Var,
    pub policy: Var,
    pub value: Var,
    pub entropy: Var,
    pub bound: Var,
    pub approx_kl: Var,
    /// Fraction of samples whose ratio lies outside [1 − ε, 1 + ε].
    pub clip_fraction: Var,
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
    pub clip_fraction: f64,
}

impl LossVars {
    /// Reads every term back with one submit.
    pub fn read(&self) -> Result<LossValues> {
        let v = Tensor::read_many(&[
            self.loss.value(), self.policy.value(), self.value.value(), self.entropy.value(),
            self.bound.value(), self.approx_kl.value(), self.clip_fraction.value(),
        ])?;
        let s = |i: usize| v[i][0] as f64;
        Ok(LossValues { loss: s(0), policy: s(1), value: s(2), entropy: s(3), bound: s(4), approx_kl: s(5), clip_fraction: s(6) })
    }
}

/// Records the PPO loss of `batch` on `g`.
pub fn ppo_loss(g: &mut Graph, model: &ActorCritic, batch: &Batch, coefs: &LossCoefs) -> Result<LossVars> {
    let n = batch.obs.shape()[0];
    let a = model.act_dim;
    ensure!(batch.actions.shape() == [n, a], "actions have shape {:?}, expected [{n}, {a}]", batch.actions.shape());
    for (name, t) in [("old_logp", &batch.old_logp), ("advantages", &batch.advantages), ("returns", &batch.returns)] {
        ensure!(t.shape() == [n], "{name} has shape {:?}, expected [{n}]", t.shape());
    }
    let t = &mut *g;
    let obs = t.constant(&batch.obs);
    let heads = model.forward(t, &obs)?;
    let log_std = t.param(model.log_std);
    let tape = &mut t.tape;
    let (actions, old_logp, adv, returns) = (tape.constant(&batch.actions), tape.constant(&batch.old_logp), tape.constant(&batch.advantages), tape.constant(&batch.returns));

    // log-density of the actions
    let neg_log_std = tape.scale(&log_std, -1.0)?;
    let inv_std = tape.exp(&neg_log_std)?;
    let diff = tape.sub(&actions, &heads.mean)?;
    let z = tape.mul(&diff, &inv_std)?;
    let z2 = tape.unary(&z, crate::gpu::ops::elementwise::Unary::Square)?;
    let sum_z2 = tape.sum(&z2, 1, false)?;
    let sum_log_std = tape.sum_all(&log_std)?;
    let norm = tape.affine(&sum_log_std, 1.0, (a as f64 * HALF_LN_2PI) as f32)?;
    let half = tape.scale(&sum_z2, -0.5)?;
    let logp = tape.sub(&half, &norm)?;

    // clipped surrogate
    let log_ratio = tape.sub(&logp, &old_logp)?;
    let ratio = tape.exp(&log_ratio)?;
    let (lo, hi) = (1.0 - coefs.clip, 1.0 + coefs.clip);
    let above_lo = tape.affine(&ratio, 1.0, -lo)?;
    let above_lo = tape.relu(&above_lo)?;
    let above_hi = tape.affine(&ratio, 1.0, -hi)?;
    let above_hi = tape.relu(&above_hi)?;
    let inside = tape.sub(&above_lo, &above_hi)?;
    let clipped = tape.affine(&inside, 1.0, lo)?;
    let neg_adv = tape.scale(&adv, -1.0)?;
    let surr1 = tape.mul(&neg_adv, &ratio)?;
    let surr2 = tape.mul(&neg_adv, &clipped)?;
    let gap = tape.sub(&surr1, &surr2)?;
    let gap = tape.relu(&gap)?;
    let per_sample = tape.add(&surr2, &gap)?;
    let policy = tape.mean_all(&per_sample)?;

    let value = tape.mse(&heads.value, &returns)?;
    let entropy = tape.affine(&sum_log_std, 1.0, (a as f64 * (0.5 + HALF_LN_2PI)) as f32)?;

    // action bounds
    let over = tape.affine(&heads.mean, 1.0, -1.0)?;
    let over = tape.relu(&over)?;
    let under = tape.affine(&heads.mean, -1.0, -1.0)?;
    let under = tape.relu(&under)?;
    let out_of_range = tape.add(&over, &under)?;
    let out_sq = tape.unary(&out_of_range, crate::gpu::ops::elementwise::Unary::Square)?;
    let bound = tape.mean_all(&out_sq)?;
    let bound = tape.scale(&bound, a as f32)?;

    // diagnostics (no gradient needed, but cheap)
    let kl_terms = tape.sub(&ratio, &log_ratio)?;
    let kl_terms = tape.affine(&kl_terms, 1.0, -1.0)?;
    let approx_kl = tape.mean_all(&kl_terms)?;
    let clip_fraction = clip_fraction(tape, &ratio, lo, hi)?;

    let weighted_value = tape.scale(&value, coefs.value_coef)?;
    let weighted_entropy = tape.scale(&entropy, -coefs.entropy_coef)?;
    let weighted_bound = tape.scale(&bound, coefs.bound_coef)?;
    let loss = tape.add(&policy, &weighted_value)?;
    let loss = tape.add(&loss, &weighted_entropy)?;
    let loss = tape.add(&loss, &weighted_bound)?;
    Ok(LossVars { loss, policy, value, entropy, bound, approx_kl, clip_fraction })
}

/// mean(relu(sign(...))): the share of ratios outside [lo, hi], from two steep ReLU steps
/// (exact for ratios more than 1e-6 outside the range).
fn clip_fraction(tape: &mut crate::gpu::Tape, ratio: &Var, lo: f32, hi: f32) -> Result<Var> {
    let steep = 1e6;
    let step_of = |tape: &mut crate::gpu::Tape, alpha: f32, beta: f32| -> Result<Var> {
        let x = tape.affine(ratio, alpha * steep, beta * steep)?;
        let x = tape.relu(&x)?;
        let x = tape.affine(&x, -1.0, 1.0)?;
        let x = tape.relu(&x)?;
        tape.affine(&x, -1.0, 1.0)
    };
    let high = step_of(tape, 1.0, -hi)?;
    let low = step_of(tape, -1.0, lo)?;
    let both = tape.add(&high, &low)?;
    tape.mean_all(&both)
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
