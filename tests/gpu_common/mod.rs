//! Shared helpers of the GPU test binaries: one `Gpu` per binary and seeded random inputs.
#![allow(dead_code)] // each test binary uses a different subset of these helpers

use hoi_gpu::gpu::{check_close, Gpu, HostTensor, Tolerance};
use std::sync::OnceLock;

/// The binary's GPU context (lavapipe in CI), created once.
pub fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| Gpu::new().expect("a GPU adapter (install mesa-vulkan-drivers for lavapipe)"))
}

/// Deterministic xorshift generator for test inputs.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }

    /// Uniform in [-1, 1).
    pub fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    pub fn host(&mut self, shape: &[usize]) -> HostTensor {
        let n = shape.iter().product();
        HostTensor::new(shape, (0..n).map(|_| self.next()).collect()).expect("shape and data agree")
    }
}

/// The default GPU-vs-CPU tolerance of the op tests: |gpu − cpu| ≤ 1e-4 + 1e-4·|cpu|.
pub const OP_TOL: Tolerance = Tolerance::new(1e-4, 1e-4);

/// Asserts GPU and CPU results agree within [`OP_TOL`], every value finite.
pub fn assert_close(what: &str, gpu: &[f32], cpu: &[f32]) {
    assert_close_tol(what, gpu, cpu, OP_TOL);
}

pub fn assert_close_tol(what: &str, gpu: &[f32], cpu: &[f32], tol: Tolerance) {
    if let Err(e) = check_close(what, gpu, cpu, tol) {
        panic!("{e:#}");
    }
}

/// Central finite differences of a scalar CPU function at `x`, in f64 around f32 inputs.
pub fn finite_diff(x: &HostTensor, eps: f32, f: impl Fn(&HostTensor) -> f64) -> Vec<f32> {
    (0..x.numel())
        .map(|i| {
            let mut plus = x.clone();
            plus.data[i] += eps;
            let mut minus = x.clone();
            minus.data[i] -= eps;
            ((f(&plus) - f(&minus)) / (2.0 * eps as f64)) as f32
        })
        .collect()
}

/// Sum of `y · w` in f64 (a scalar probe of a tensor-valued function for finite differences).
pub fn dot(y: &HostTensor, w: &HostTensor) -> f64 {
    y.data.iter().zip(&w.data).map(|(a, b)| *a as f64 * *b as f64).sum()
}
