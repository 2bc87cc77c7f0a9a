//! Shared helpers of the GPU test binaries: one `Gpu` per binary and seeded random inputs.
#![allow(dead_code)] // each test binary uses a different subset of these helpers

use hoi_gpu::gpu::{Gpu, HostTensor};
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

/// Asserts GPU and CPU results agree to relative error 1e-4 (absolute below magnitude 1).
pub fn assert_close(what: &str, gpu: &[f32], cpu: &[f32]) {
    assert_close_tol(what, gpu, cpu, 1e-4);
}

pub fn assert_close_tol(what: &str, gpu: &[f32], cpu: &[f32], tol: f32) {
    assert_eq!(gpu.len(), cpu.len(), "{what}: lengths differ");
    let err = hoi_gpu::gpu::max_rel_err(gpu, cpu);
    assert!(err <= tol, "{what}: max relative error {err} > {tol}");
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
