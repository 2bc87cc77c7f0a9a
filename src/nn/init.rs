//! Seeded parameter initialisers (host side, drawn from the project's CPU generator
//! `crate::rng::Rng`; values are uploaded once at model creation).

use crate::gpu::{Gpu, Tensor};
use crate::rng::Rng;
use anyhow::Result;

/// How a parameter's initial values are drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    Zeros,
    Ones,
    /// Normal(0, std²).
    Normal { std: f32 },
    /// Glorot/Xavier uniform for a weight [out, in]: U(±√(6 / (in + out))); other shapes use
    /// fan_in = fan_out = the element count.
    XavierUniform,
}

/// Values of a tensor of `shape` drawn by `init`.
pub fn init_values(rng: &mut Rng, shape: &[usize], init: Init) -> Vec<f32> {
    let n: usize = shape.iter().product();
    match init {
        Init::Zeros => vec![0.0; n],
        Init::Ones => vec![1.0; n],
        Init::Normal { std } => (0..n).map(|_| (rng.normal_f64() * std as f64) as f32).collect(),
        Init::XavierUniform => {
            let (fan_out, fan_in) = match shape {
                [o, i] => (*o, *i),
                _ => (n, n),
            };
            let bound = (6.0 / (fan_in + fan_out) as f64).sqrt();
            (0..n).map(|_| ((rng.unit_f64() * 2.0 - 1.0) * bound) as f32).collect()
        }
    }
}

/// A GPU tensor of `shape` drawn by `init`.
pub fn init_tensor(rng: &mut Rng, gpu: &Gpu, shape: &[usize], init: Init) -> Result<Tensor> {
    Tensor::from_slice(gpu, shape, &init_values(rng, shape, init))
}
