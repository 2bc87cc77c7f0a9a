//! Layer norm over the last axis, with or without a learned affine (gamma, beta).

use super::init::Init;
use super::params::{join, Builder, Graph, ParamId};
use crate::gpu::Var;
use anyhow::{ensure, Result};

#[derive(Clone, Debug)]
pub struct LayerNorm {
    pub dim: usize,
    pub eps: f32,
    /// (gamma, beta), both [dim]; None for a norm without parameters (the DiT's adaLN norm is
    /// the fused `Tape::layer_norm_modulate` instead).
    pub affine: Option<(ParamId, ParamId)>,
}

impl LayerNorm {
    /// A norm with `<name>.weight` (ones) and `<name>.bias` (zeros), as torch.nn.LayerNorm.
    pub fn affine(b: &mut Builder, name: &str, dim: usize, eps: f32) -> Result<LayerNorm> {
        let gamma = b.param(&join(name, "weight"), &[dim], Init::Ones)?;
        let beta = b.param(&join(name, "bias"), &[dim], Init::Zeros)?;
        Ok(LayerNorm { dim, eps, affine: Some((gamma, beta)) })
    }

    pub fn forward(&self, g: &mut Graph, x: &Var) -> Result<Var> {
        ensure!(x.shape().last() == Some(&self.dim), "layer norm over {} features got shape {:?}", self.dim, x.shape());
        let affine = self.affine.map(|(gamma, beta)| (g.param(gamma), g.param(beta)));
        g.tape.layer_norm(x, affine.as_ref().map(|(a, b)| (a, b)), self.eps)
    }
}
