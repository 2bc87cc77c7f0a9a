//! Linear layer in the PyTorch convention: y = x·Wᵀ + b with W [out, in].

use super::init::Init;
use super::params::{Builder, Graph, ParamId};
use crate::gpu::ops::elementwise::Unary;
use crate::gpu::Var;
use anyhow::{ensure, Result};

#[derive(Clone, Debug)]
pub struct Linear {
    pub weight: ParamId,
    pub bias: Option<ParamId>,
    pub in_features: usize,
    pub out_features: usize,
}

impl Linear {
    /// Registers `<name>.weight` [out, in] (drawn by `init`) and, with `bias`, `<name>.bias` [out]
    /// (zeros).
    pub fn new(b: &mut Builder, name: &str, in_features: usize, out_features: usize, bias: bool, init: Init) -> Result<Linear> {
        let weight = b.param(&format!("{name}.weight"), &[out_features, in_features], init)?;
        let bias = if bias { Some(b.param(&format!("{name}.bias"), &[out_features], Init::Zeros)?) } else { None };
        Ok(Linear { weight, bias, in_features, out_features })
    }

    /// x [..., in] → [..., out].
    pub fn forward(&self, g: &mut Graph, x: &Var) -> Result<Var> {
        let w = self.weight_for(g, x)?;
        match self.bias {
            Some(b) => {
                let b = g.param(b);
                g.tape.matmul_bias(x, &w, false, true, &b)
            }
            None => g.tape.matmul(x, &w, false, true),
        }
    }

    /// GELU (tanh form) of the layer's output, fused into the product at inference.
    pub fn forward_gelu(&self, g: &mut Graph, x: &Var) -> Result<Var> {
        match self.bias {
            Some(b) => {
                let w = self.weight_for(g, x)?;
                let b = g.param(b);
                g.tape.linear_gelu(x, &w, &b)
            }
            None => {
                let y = self.forward(g, x)?;
                g.tape.unary(&y, Unary::Gelu)
            }
        }
    }

    /// `base + layer(x) · gate` (a DiT block's gated residual, gate [B, out] per batch item),
    /// fused into the product at inference.
    pub fn forward_gated_residual(&self, g: &mut Graph, x: &Var, base: &Var, gate: &Var) -> Result<Var> {
        match self.bias {
            Some(b) => {
                let w = self.weight_for(g, x)?;
                let b = g.param(b);
                g.tape.linear_gated_residual(x, &w, &b, base, gate)
            }
            None => {
                let y = self.forward(g, x)?;
                g.tape.gated_residual(base, &y, gate)
            }
        }
    }

    /// The weight, once `x` is checked to have the layer's input features.
    fn weight_for(&self, g: &mut Graph, x: &Var) -> Result<Var> {
        ensure!(
            x.shape().last() == Some(&self.in_features),
            "linear layer expects {} input features, got a tensor of shape {:?}",
            self.in_features,
            x.shape()
        );
        Ok(g.param(self.weight))
    }
}
