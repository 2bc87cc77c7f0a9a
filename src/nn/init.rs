//! Seeded parameter initialisers (host side; values are uploaded once at model creation).

use crate::gpu::{Gpu, Tensor};
use anyhow::Result;

/// How a parameter's initial values are drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    Zeros,
    Ones,
    /// Normal(0, std²).
    Normal { std: f32 },
    /// Glorot/Xavier uniform for a weight [out, in]: U(±√(6 / (in + out))).
    XavierUniform,
}

/// splitmix64 stream: deterministic, seedable, good enough for initial weights.
pub struct InitRng(u64);

impl InitRng {
    pub fn new(seed: u64) -> InitRng {
        InitRng(seed ^ 0x5DEE_CE66_D1CE_4E5B)
    }

    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Values of a tensor of `shape` drawn by `init`.
    pub fn values(&mut self, shape: &[usize], init: Init) -> Vec<f32> {
        let n: usize = shape.iter().product();
        match init {
            Init::Zeros => vec![0.0; n],
            Init::Ones => vec![1.0; n],
            Init::Normal { std } => (0..n).map(|_| (self.normal() * std as f64) as f32).collect(),
            Init::XavierUniform => {
                let (fan_out, fan_in) = match shape {
                    [o, i] => (*o, *i),
                    _ => (n, n),
                };
                let bound = (6.0 / (fan_in + fan_out) as f64).sqrt();
                (0..n).map(|_| ((self.uniform() * 2.0 - 1.0) * bound) as f32).collect()
            }
        }
    }

    /// A GPU tensor of `shape` drawn by `init`.
    pub fn tensor(&mut self, gpu: &Gpu, shape: &[usize], init: Init) -> Result<Tensor> {
        Tensor::from_slice(gpu, shape, &self.values(shape, init))
    }
}
