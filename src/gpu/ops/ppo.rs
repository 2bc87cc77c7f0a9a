//! The PPO loss terms of every sample in one fused kernel (and their gradients in another), in
//! place of the ~50 element-wise dispatches per direction the loss took on the tape. The terms
//! are defined in `shaders/ppo_loss.wgsl` and `rl::loss`, whose `ppo_loss_cpu` is the f64 CPU
//! reference the tests hold them to.

use crate::gpu::ops::reduce;
use crate::gpu::shaders::{Kernel, PPO_LOSS};
use crate::gpu::tensor::Tensor;
use anyhow::ensure;

/// Columns of the per-sample terms: the weighted loss without the entropy, policy, value,
/// bound, and two diagnostics that pass no gradient, kl and clipped.
pub const PPO_TERMS: usize = 6;

/// Clip range and the weights folded into column 0 of the terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PpoTermCoefs {
    pub clip: f32,
    pub value_coef: f32,
    pub bound_coef: f32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    a: u32,
    clip: f32,
    value_coef: f32,
    bound_coef: f32,
    _pad: [u32; 3],
}

const TERMS: Kernel = Kernel::new(&PPO_LOSS, "ppo_terms", 5, 1);
const TERMS_BACKWARD: Kernel = Kernel::new(&PPO_LOSS, "ppo_terms_backward", 6, 3);
const GROUP: u32 = 64;

/// The operands of [`ppo_terms`]: action means [N, A], log-std [A], values [N], actions [N, A],
/// and per sample (old log-probability, advantage, return) [N, 3].
pub struct PpoInputs<'a> {
    pub mean: &'a Tensor,
    pub log_std: &'a Tensor,
    pub value: &'a Tensor,
    pub actions: &'a Tensor,
    pub samples: &'a Tensor,
}

impl PpoInputs<'_> {
    /// (N, A), with every shape checked.
    fn dims(&self) -> anyhow::Result<(usize, usize)> {
        let s = self.mean.shape();
        ensure!(s.len() == 2, "PPO terms: action means must be [N, A], got {s:?}");
        let (n, a) = (s[0], s[1]);
        ensure!(self.log_std.shape() == [a], "PPO terms: log_std must be [{a}], got {:?}", self.log_std.shape());
        ensure!(self.value.shape() == [n], "PPO terms: values must be [{n}], got {:?}", self.value.shape());
        ensure!(self.actions.shape() == [n, a], "PPO terms: actions must be [{n}, {a}], got {:?}", self.actions.shape());
        ensure!(self.samples.shape() == [n, 3], "PPO terms: (old_logp, advantage, return) must be [{n}, 3], got {:?}", self.samples.shape());
        Ok((n, a))
    }

    fn params(&self, coefs: PpoTermCoefs) -> anyhow::Result<Params> {
        let (n, a) = self.dims()?;
        Ok(Params { n: n as u32, a: a as u32, clip: coefs.clip, value_coef: coefs.value_coef, bound_coef: coefs.bound_coef, _pad: [0; 3] })
    }

    fn buffers(&self) -> [&wgpu::Buffer; 5] {
        [self.mean.buffer(), self.log_std.buffer(), self.value.buffer(), self.actions.buffer(), self.samples.buffer()]
    }
}

/// Per-sample terms [N, 6] (see [`PPO_TERMS`]).
pub fn ppo_terms(x: &PpoInputs, coefs: PpoTermCoefs) -> anyhow::Result<Tensor> {
    let p = x.params(coefs)?;
    let gpu = x.mean.gpu();
    let terms = Tensor::uninit(gpu, &[p.n as usize, PPO_TERMS])?;
    gpu.launch(&TERMS, &p, &x.buffers(), &[terms.buffer()], gpu.groups_1d(p.n as usize, GROUP));
    Ok(terms)
}

/// Gradients (d mean [N, A], d log_std [A], d values [N]) of `sum(terms · dterms)` over the
/// first four columns (the diagnostics pass none).
pub fn ppo_terms_backward(x: &PpoInputs, coefs: PpoTermCoefs, dterms: &Tensor) -> anyhow::Result<(Tensor, Tensor, Tensor)> {
    let p = x.params(coefs)?;
    let (n, a) = (p.n as usize, p.a as usize);
    ensure!(dterms.shape() == [n, PPO_TERMS], "PPO terms backward: upstream gradient must be [{n}, {PPO_TERMS}], got {:?}", dterms.shape());
    let gpu = x.mean.gpu();
    let (dmean, dlog_std_rows, dvalue) = (Tensor::uninit(gpu, &[n, a])?, Tensor::uninit(gpu, &[n, a])?, Tensor::uninit(gpu, &[n])?);
    let [m, s, v, act, smp] = x.buffers();
    gpu.launch(&TERMS_BACKWARD, &p, &[m, s, v, act, smp, dterms.buffer()], &[dmean.buffer(), dlog_std_rows.buffer(), dvalue.buffer()], gpu.groups_1d(n, GROUP));
    Ok((dmean, reduce::sum_to(&dlog_std_rows, &[a])?, dvalue))
}
