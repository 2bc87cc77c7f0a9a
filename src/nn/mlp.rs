//! Two-layer perceptron: fc2(act(fc1(x))).

use super::init::Init;
use super::linear::Linear;
use super::params::{join, Builder, Graph};
use crate::gpu::ops::elementwise::Unary;
use crate::gpu::Var;
use anyhow::Result;

#[derive(Clone, Debug)]
pub struct Mlp {
    pub fc1: Linear,
    pub fc2: Linear,
    pub activation: Unary,
}

impl Mlp {
    /// Registers `<name>.fc1.*` [hidden, in] and `<name>.fc2.*` [out, hidden] (with biases).
    pub fn new(b: &mut Builder, name: &str, in_features: usize, hidden: usize, out_features: usize, activation: Unary, init: Init) -> Result<Mlp> {
        let fc1 = Linear::new(b, &join(name, "fc1"), in_features, hidden, true, init)?;
        let fc2 = Linear::new(b, &join(name, "fc2"), hidden, out_features, true, init)?;
        Ok(Mlp { fc1, fc2, activation })
    }

    pub fn forward(&self, g: &mut Graph, x: &Var) -> Result<Var> {
        let h = self.hidden(g, x)?;
        self.fc2.forward(g, &h)
    }

    /// `base + forward(x) · gate` (a DiT block's gated residual), fc2 and the residual fused at
    /// inference ([`Linear::forward_gated_residual`]).
    pub fn forward_gated_residual(&self, g: &mut Graph, x: &Var, base: &Var, gate: &Var) -> Result<Var> {
        let h = self.hidden(g, x)?;
        self.fc2.forward_gated_residual(g, &h, base, gate)
    }

    /// act(fc1(x)), GELU fused into the product at inference.
    fn hidden(&self, g: &mut Graph, x: &Var) -> Result<Var> {
        if self.activation == Unary::Gelu {
            self.fc1.forward_gelu(g, x)
        } else {
            let h = self.fc1.forward(g, x)?;
            g.tape.unary(&h, self.activation)
        }
    }
}
