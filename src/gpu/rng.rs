//! Counter-based random numbers (see shaders/rng.wgsl): element i of a draw depends only on the
//! seed and the stream position, so GPU and CPU give the same numbers (uniform: bit for bit;
//! normal: to rounding, as both use the same polynomial log and cosine).

use super::host::HostTensor;
use super::shaders::{Kernel, RNG};
use super::tensor::{numel, Tensor};
use super::Gpu;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    seed_lo: u32,
    seed_hi: u32,
    counter_lo: u32,
    counter_hi: u32,
    normal: u32,
    _pad: [u32; 2],
}

const RANDOM: Kernel = Kernel::new(&RNG, "random", 0, 1);

/// A random stream: a seed and a position that every draw advances by its element count.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RngStream {
    pub seed: u64,
    pub counter: u64,
}

fn pcg(v: u32) -> u32 {
    let state = v.wrapping_mul(747796405).wrapping_add(2891336453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277803737);
    (word >> 22) ^ word
}

fn hash(seed: u64, position: u64) -> u32 {
    pcg(pcg(pcg(pcg(position as u32) ^ (position >> 32) as u32) ^ (seed >> 32) as u32) ^ seed as u32)
}

const INV_2_24: f32 = 1.0 / (1u32 << 24) as f32;

/// CPU reference: the uniform value in [0, 1) at `position` of stream `seed`.
pub fn uniform_at(seed: u64, position: u64) -> f32 {
    (hash(seed, position) >> 8) as f32 * INV_2_24
}

/// CPU reference: the standard normal value at `position` of stream `seed`.
pub fn normal_at(seed: u64, position: u64) -> f32 {
    let h1 = hash(seed, position);
    let h2 = pcg(h1 ^ 0x9E37_79B9);
    let u1 = ((h1 >> 8) as f32 + 1.0) * INV_2_24;
    let u2 = (h2 >> 8) as f32 * INV_2_24;
    (-2.0 * ln_poly(u1)).sqrt() * cos_turns(u2)
}

/// Mirror of `ln_poly` in rng.wgsl (same f32 operations, same order).
fn ln_poly(u: f32) -> f32 {
    let bits = u.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    if m > std::f32::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let series = s * (2.0 + s2 * (0.666_666_7 + s2 * (0.4 + s2 * (0.285_714_3 + s2 * 0.222_222_22))));
    series + e as f32 * std::f32::consts::LN_2
}

/// Mirror of `cos_turns` in rng.wgsl: cos(2πt) for t in [0, 1).
fn cos_turns(t: f32) -> f32 {
    let q = t * 4.0;
    let k = q.floor();
    let a = (q - k) * std::f32::consts::FRAC_PI_2;
    let a2 = a * a;
    let c = 1.0
        + a2 * (-0.5
            + a2 * (4.166_666_8e-2
                + a2 * (-1.388_888_9e-3 + a2 * (2.480_158_7e-5 + a2 * (-2.755_732e-7 + a2 * (2.087_675_7e-9 + a2 * -1.147_074_6e-11))))));
    let sn = a
        * (1.0
            + a2 * (-0.166_666_67
                + a2 * (8.333_333e-3
                    + a2 * (-1.984_127e-4 + a2 * (2.755_732e-6 + a2 * (-2.505_210_8e-8 + a2 * (1.605_904_4e-10 + a2 * -7.647_164e-13)))))));
    match k as u32 {
        0 => c,
        1 => -sn,
        2 => -c,
        _ => sn,
    }
}

impl RngStream {
    pub fn new(seed: u64) -> RngStream {
        RngStream { seed, counter: 0 }
    }

    /// Uniform values in [0, 1) on the GPU.
    pub fn uniform(&mut self, gpu: &Gpu, shape: &[usize]) -> anyhow::Result<Tensor> {
        self.draw(gpu, shape, false)
    }

    /// Standard normal values on the GPU.
    pub fn normal(&mut self, gpu: &Gpu, shape: &[usize]) -> anyhow::Result<Tensor> {
        self.draw(gpu, shape, true)
    }

    /// CPU reference of [`RngStream::uniform`] (advances the stream the same way).
    pub fn uniform_cpu(&mut self, shape: &[usize]) -> HostTensor {
        self.draw_cpu(shape, uniform_at)
    }

    /// CPU reference of [`RngStream::normal`].
    pub fn normal_cpu(&mut self, shape: &[usize]) -> HostTensor {
        self.draw_cpu(shape, normal_at)
    }

    fn draw(&mut self, gpu: &Gpu, shape: &[usize], normal: bool) -> anyhow::Result<Tensor> {
        let n = numel(shape);
        let out = Tensor::uninit(gpu, shape)?;
        let p = Params {
            n: n as u32,
            seed_lo: self.seed as u32,
            seed_hi: (self.seed >> 32) as u32,
            counter_lo: self.counter as u32,
            counter_hi: (self.counter >> 32) as u32,
            normal: normal as u32,
            _pad: [0; 2],
        };
        gpu.launch(&RANDOM, &p, &[], &[out.buffer()], gpu.groups_1d(n, 256));
        self.counter = self.counter.wrapping_add(n as u64);
        Ok(out)
    }

    fn draw_cpu(&mut self, shape: &[usize], at: fn(u64, u64) -> f32) -> HostTensor {
        let n = numel(shape);
        let data = (0..n as u64).map(|i| at(self.seed, self.counter.wrapping_add(i))).collect();
        self.counter = self.counter.wrapping_add(n as u64);
        HostTensor { shape: shape.to_vec(), data }
    }
}

#[cfg(test)]
mod tests {
    use super::{cos_turns, ln_poly};

    #[test]
    fn polynomial_log_and_cosine_match_the_library_functions() {
        for i in 1..=4096u32 {
            let u = i as f32 / 4096.0;
            let (got, want) = (ln_poly(u) as f64, (u as f64).ln());
            assert!((got - want).abs() <= 2e-7 * want.abs().max(1.0), "ln({u}) = {got}, want {want}");
        }
        for u in [5.960_464_5e-8_f32, 1e-6, 0.999_999_94] {
            assert!((ln_poly(u) as f64 - (u as f64).ln()).abs() < 2e-6, "ln({u})");
        }
        for i in 0..4096u32 {
            let t = i as f32 / 4096.0;
            let want = (2.0 * std::f64::consts::PI * t as f64).cos();
            assert!((cos_turns(t) as f64 - want).abs() < 3e-7, "cos(2π·{t})");
        }
    }
}
