//! Multi-head self-attention: qkv projection laid out [q | k | v], heads of D/n_heads
//! consecutive features, softmax scale 1/√(D/n_heads), optional key-padding mask, optional causal
//! mask (CLIP's text transformer), output projection. The attention itself is the engine's fused kernel.

use super::init::Init;
use super::linear::Linear;
use super::params::{join, Builder, Graph};
use crate::gpu::{Tensor, Var};
use anyhow::{ensure, Result};

#[derive(Clone, Debug)]
pub struct MultiHeadAttention {
    pub qkv: Linear,
    pub proj: Linear,
    pub n_heads: usize,
    pub d_model: usize,
    /// Token i attends only to tokens 0..=i.
    pub causal: bool,
}

impl MultiHeadAttention {
    /// Registers `<name>.qkv.*` [3D, D] and `<name>.proj.*` [D, D].
    pub fn new(b: &mut Builder, name: &str, d_model: usize, n_heads: usize, init: Init) -> Result<Self> {
        ensure!(n_heads > 0 && d_model.is_multiple_of(n_heads), "d_model {d_model} is not divisible by n_heads {n_heads}");
        let qkv = Linear::new(b, &join(name, "qkv"), d_model, 3 * d_model, true, init)?;
        let proj = Linear::new(b, &join(name, "proj"), d_model, d_model, true, init)?;
        Ok(MultiHeadAttention { qkv, proj, n_heads, d_model, causal: false })
    }

    /// The same layer with the causal mask on.
    pub fn causal(self) -> Self {
        MultiHeadAttention { causal: true, ..self }
    }

    /// x [B, T, D] → [B, T, D]. `key_valid` [B, T] holds 1 for real tokens and 0 for padding;
    /// padded keys get no attention weight.
    pub fn forward(&self, g: &mut Graph, x: &Var, key_valid: Option<&Tensor>) -> Result<Var> {
        let heads = self.heads(g, x, key_valid)?;
        self.proj.forward(g, &heads)
    }

    /// `base + forward(x) · gate` (a DiT block's gated residual), the projection and the residual
    /// fused at inference ([`Linear::forward_gated_residual`]).
    pub fn forward_gated_residual(&self, g: &mut Graph, x: &Var, key_valid: Option<&Tensor>, base: &Var, gate: &Var) -> Result<Var> {
        let heads = self.heads(g, x, key_valid)?;
        self.proj.forward_gated_residual(g, &heads, base, gate)
    }

    /// The heads' outputs, concatenated, before the output projection.
    fn heads(&self, g: &mut Graph, x: &Var, key_valid: Option<&Tensor>) -> Result<Var> {
        let qkv = self.qkv.forward(g, x)?;
        g.tape.attention_with(&qkv, self.n_heads, key_valid, self.causal)
    }
}
