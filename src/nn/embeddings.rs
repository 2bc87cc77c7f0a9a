//! Timestep embedding: sinusoidal features of the diffusion step, then an MLP (DiT's
//! TimestepEmbedder): c = fc2(silu(fc1(sinusoid(t)))).

use super::init::Init;
use super::mlp::Mlp;
use super::params::{Builder, Graph};
use crate::gpu::ops::elementwise::Unary;
use crate::gpu::{Gpu, Tensor, Var};
use anyhow::{ensure, Result};

/// Width of the sinusoidal features (as in DiT).
pub const TIMESTEP_FREQ_DIM: usize = 256;
/// Longest period of the sinusoids, in steps.
const MAX_PERIOD: f64 = 10_000.0;

/// [cos(t·f_0), …, cos(t·f_{h−1}), sin(t·f_0), …, sin(t·f_{h−1})] per timestep, with h = dim/2 and
/// f_i = MAX_PERIOD^(−i/h); row-major [timesteps.len(), dim].
pub fn timestep_sinusoid(timesteps: &[f32], dim: usize) -> Vec<f32> {
    let half = dim / 2;
    let mut out = vec![0.0f32; timesteps.len() * dim];
    for (row, &t) in out.chunks_mut(dim).zip(timesteps) {
        for i in 0..half {
            let arg = t as f64 * (-MAX_PERIOD.ln() * i as f64 / half as f64).exp();
            row[i] = arg.cos() as f32;
            row[half + i] = arg.sin() as f32;
        }
    }
    out
}

#[derive(Clone, Debug)]
pub struct TimestepEmbedding {
    pub mlp: Mlp,
    pub freq_dim: usize,
}

impl TimestepEmbedding {
    /// Registers `<name>.fc1.*` [out, freq_dim] and `<name>.fc2.*` [out, out], Normal(0, 0.02) weights.
    pub fn new(b: &mut Builder, name: &str, out_features: usize) -> Result<Self> {
        let init = Init::Normal { std: 0.02 };
        let mlp = Mlp::new(b, name, TIMESTEP_FREQ_DIM, out_features, out_features, Unary::Silu, init)?;
        Ok(TimestepEmbedding { mlp, freq_dim: TIMESTEP_FREQ_DIM })
    }

    /// One embedding per timestep (diffusion step indices, fractional allowed): [len, out].
    pub fn forward(&self, g: &mut Graph, gpu: &Gpu, timesteps: &[f32]) -> Result<Var> {
        ensure!(!timesteps.is_empty(), "timestep embedding of an empty batch");
        let feats = Tensor::from_slice(gpu, &[timesteps.len(), self.freq_dim], &timestep_sinusoid(timesteps, self.freq_dim))?;
        let feats = g.constant(&feats);
        self.mlp.forward(g, &feats)
    }
}
