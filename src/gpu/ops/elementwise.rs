//! Element-wise ops: activations (ReLU, GELU tanh form and exact, SiLU, tanh, QuickGELU), exp,
//! abs, square, affine `alpha·x + beta`, and broadcasting add/sub/mul (numpy rules, up to 8 dimensions).
//! On CPU adapters large operands of the output's shape, and broadcasts that repeat along the
//! output (`repetition`), are read from flat textures (`elementwise_texture.wgsl`, about twice
//! the buffers' rate on lavapipe; ~5x for the broadcasts); the values are the same.

use crate::gpu::device::{Cost, KernelFlavor};
use crate::gpu::host::HostTensor;
use crate::gpu::shaders::{Io, Kernel, ELEMENTWISE, ELEMENTWISE_TEXTURE};
use crate::gpu::tensor::{numel, Tensor};
use crate::gpu::texture::{flat_textures_for, flat_textures_of_at_least, FLAT_TEXELS_PER_ROW, MIN_FLAT_TEXTURE_ELEMENTS};
use anyhow::{bail, ensure};

/// Highest rank the broadcasting kernels handle.
pub const MAX_RANK: usize = 8;

/// Unary ops; the discriminant is the shader's op code.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Unary {
    Relu,
    /// GELU, tanh approximation (as in the DiT reference); the tanh argument is clamped to ±15.
    Gelu,
    Silu,
    Abs,
    Square,
    /// `alpha · x + beta`.
    Affine { alpha: f32, beta: f32 },
    Tanh,
    /// QuickGELU `x·σ(1.702x)`, the MLP activation of OpenAI's CLIP.
    QuickGelu,
    /// Exact GELU `x·Φ(x) = x·(1 + erf(x/√2))/2` (PyTorch's default `gelu`), erf to 1.5e-7
    /// (Abramowitz & Stegun 7.1.26).
    GeluErf,
    /// `exp(x)`, the argument clamped to at most 80 so the result stays finite in f32 (Gaussian
    /// standard deviations, PPO probability ratios).
    Exp,
}

impl Unary {
    fn code(self) -> (u32, f32, f32) {
        match self {
            Unary::Relu => (0, 0.0, 0.0),
            Unary::Gelu => (1, 0.0, 0.0),
            Unary::Silu => (2, 0.0, 0.0),
            Unary::Abs => (3, 0.0, 0.0),
            Unary::Square => (4, 0.0, 0.0),
            Unary::Affine { alpha, beta } => (5, alpha, beta),
            Unary::Tanh => (6, 0.0, 0.0),
            Unary::QuickGelu => (7, 0.0, 0.0),
            Unary::GeluErf => (8, 0.0, 0.0),
            Unary::Exp => (9, 0.0, 0.0),
        }
    }

    /// CPU reference of the op (f64 internally).
    pub fn apply(self, x: f32) -> f32 {
        let xd = x as f64;
        let y = match self {
            Unary::Relu => xd.max(0.0),
            Unary::Gelu => 0.5 * xd * (1.0 + (GELU_C * (xd + GELU_A * xd * xd * xd)).clamp(-TANH_CLAMP, TANH_CLAMP).tanh()),
            Unary::Silu => xd * sigmoid(xd),
            Unary::Abs => xd.abs(),
            Unary::Square => xd * xd,
            Unary::Affine { alpha, beta } => alpha as f64 * xd + beta as f64,
            Unary::Tanh => xd.clamp(-TANH_CLAMP, TANH_CLAMP).tanh(),
            Unary::QuickGelu => xd * sigmoid(QUICK_GELU_K * xd),
            Unary::GeluErf => 0.5 * xd * (1.0 + erf(xd * std::f64::consts::FRAC_1_SQRT_2)),
            Unary::Exp => xd.min(EXP_MAX).exp(),
        };
        y as f32
    }

    /// CPU reference of the derivative d op(x) / dx.
    pub fn derivative(self, x: f32) -> f32 {
        let xd = x as f64;
        let d = match self {
            Unary::Relu => (xd > 0.0) as u8 as f64,
            Unary::Gelu => {
                let t = (GELU_C * (xd + GELU_A * xd * xd * xd)).clamp(-TANH_CLAMP, TANH_CLAMP).tanh();
                0.5 * (1.0 + t) + 0.5 * xd * (1.0 - t * t) * GELU_C * (1.0 + 3.0 * GELU_A * xd * xd)
            }
            Unary::Silu => {
                let s = sigmoid(xd);
                s * (1.0 + xd * (1.0 - s))
            }
            Unary::Abs => {
                if xd > 0.0 {
                    1.0
                } else if xd < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
            Unary::Square => 2.0 * xd,
            Unary::Affine { alpha, .. } => alpha as f64,
            Unary::Tanh => {
                let t = xd.clamp(-TANH_CLAMP, TANH_CLAMP).tanh();
                1.0 - t * t
            }
            Unary::QuickGelu => {
                let s = sigmoid(QUICK_GELU_K * xd);
                s * (1.0 + QUICK_GELU_K * xd * (1.0 - s))
            }
            Unary::GeluErf => {
                let density = (-0.5 * xd * xd).exp() / (2.0 * std::f64::consts::PI).sqrt();
                0.5 * (1.0 + erf(xd * std::f64::consts::FRAC_1_SQRT_2)) + xd * density
            }
            Unary::Exp => xd.min(EXP_MAX).exp(),
        };
        d as f32
    }
}

const GELU_C: f64 = 0.7978845608028654;
const GELU_A: f64 = 0.044715;
const TANH_CLAMP: f64 = 15.0;
/// The sigmoid's slope in QuickGELU (CLIP's constant).
const QUICK_GELU_K: f64 = 1.702;

/// Abramowitz & Stegun 7.1.26 coefficients (p, a1..a5) of erf; absolute error below 1.5e-7.
const ERF_P: f64 = 0.3275911;
const ERF_A: [f64; 5] = [0.254829592, -0.284496736, 1.421413741, -1.453152027, 1.061405429];

/// erf(x) by Abramowitz & Stegun 7.1.26 (the shader uses the same formula in f32).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + ERF_P * x.abs());
    let poly = ERF_A.iter().rev().fold(0.0, |acc, a| acc * t + a) * t;
    (1.0 - poly * (-x * x).exp()).copysign(x)
}
/// Largest argument of [`Unary::Exp`] (exp(80) ≈ 5.5e34 is finite in f32).
const EXP_MAX: f64 = 80.0;

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x.clamp(-80.0, 80.0)).exp())
}

/// Broadcasting binary ops; the discriminant is the shader's op code.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binary {
    Add = 0,
    Sub = 1,
    Mul = 2,
}

impl Binary {
    pub fn apply(self, a: f32, b: f32) -> f32 {
        match self {
            Binary::Add => a + b,
            Binary::Sub => a - b,
            Binary::Mul => a * b,
        }
    }
}

/// Op code of the "broadcast a to the output shape" mode of the binary kernel.
const COPY_A: u32 = 3;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    op: u32,
    alpha: f32,
    beta: f32,
    rank: u32,
    same: u32,
    texels_per_row: u32,
    a_period: u32,
    b_period: u32,
    a_repeat: u32,
    b_repeat: u32,
    _pad: u32,
    shape: [u32; MAX_RANK],
    a_strides: [u32; MAX_RANK],
    b_strides: [u32; MAX_RANK],
}

const UNARY: Kernel = Kernel::new(&ELEMENTWISE, "unary", 1, 1);
const UNARY_BACKWARD: Kernel = Kernel::new(&ELEMENTWISE, "unary_backward", 2, 1);
const BINARY: Kernel = Kernel::new(&ELEMENTWISE, "binary", 2, 1);
/// Their flat-texture twins (binary: operands of the output's shape only). The unary ones come
/// one per op ([`Unary::code`]), which the shader's `UNARY_OP` fixes when the pipeline is made.
const UNARY_TEXTURE: [Kernel; UNARY_OPS] = unary_texture("unary", 1).per_constants(UNARY_OP);
const UNARY_BACKWARD_TEXTURE: [Kernel; UNARY_OPS] = unary_texture("unary_backward", 2).per_constants(UNARY_OP);
const BINARY_TEXTURE: Kernel = Kernel { shader: &ELEMENTWISE_TEXTURE, entry: "binary", reads: 2, writes: 1, constants: &[], io: Io::TexturesIn(2) };
/// The texture kernel for operands that repeat along the output ([`repetition`]).
const BINARY_REPEATING_TEXTURE: Kernel = Kernel { shader: &ELEMENTWISE_TEXTURE, entry: "binary_repeating", reads: 2, writes: 1, constants: &[], io: Io::TexturesIn(2) };

/// Number of unary op codes.
const UNARY_OPS: usize = 10;

/// The shader's `UNARY_OP` for every op code, in code order.
const UNARY_OP: [&[(&str, f64)]; UNARY_OPS] = [
    &[("UNARY_OP", 0.0)],
    &[("UNARY_OP", 1.0)],
    &[("UNARY_OP", 2.0)],
    &[("UNARY_OP", 3.0)],
    &[("UNARY_OP", 4.0)],
    &[("UNARY_OP", 5.0)],
    &[("UNARY_OP", 6.0)],
    &[("UNARY_OP", 7.0)],
    &[("UNARY_OP", 8.0)],
    &[("UNARY_OP", 9.0)],
];

const fn unary_texture(entry: &'static str, reads: u32) -> Kernel {
    Kernel { shader: &ELEMENTWISE_TEXTURE, entry, reads, writes: 1, constants: &[], io: Io::TexturesIn(reads) }
}

/// Runs `kernel` on `inputs` into `out` (4 elements per invocation), or its flat-texture twin
/// where the kernels of `flavor` read the inputs from textures.
fn launch_elementwise(kernels: (&Kernel, &Kernel), params: Params, inputs: &[&Tensor], out: &Tensor, flavor: KernelFlavor) {
    let gpu = out.gpu();
    let groups = gpu.groups_1d(out.numel().div_ceil(4), 256);
    match flat_textures_for(gpu, flavor, inputs) {
        Some(textures) => {
            let params = Params { texels_per_row: FLAT_TEXELS_PER_ROW, ..params };
            let reads: Vec<_> = textures.iter().map(|t| t.binding()).collect();
            let cost = Cost { flops: None, bytes: textures.iter().map(|t| t.bytes()).sum::<u64>() + out.buffer().size() };
            gpu.launch_bound(kernels.1, &params, &reads, &[out.buffer().as_entire_binding()], groups, cost);
        }
        None => gpu.launch(kernels.0, &params, &inputs.iter().map(|t| t.buffer()).collect::<Vec<_>>(), &[out.buffer()], groups),
    }
}

fn unary_params(n: usize, op: Unary) -> Params {
    let (code, alpha, beta) = op.code();
    Params { n: n as u32, op: code, alpha, beta, ..bytemuck::Zeroable::zeroed() }
}

/// `op(x)` element-wise on the GPU.
pub fn unary(x: &Tensor, op: Unary) -> anyhow::Result<Tensor> {
    unary_for(x, op, x.gpu().flavor())
}

/// [`unary`] with the kernels of adapter family `flavor` (tests run both on any adapter).
pub fn unary_for(x: &Tensor, op: Unary, flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    let out = Tensor::uninit(x.gpu(), x.shape())?;
    launch_elementwise((&UNARY, &UNARY_TEXTURE[op.code().0 as usize]), unary_params(x.numel(), op), &[x], &out, flavor);
    Ok(out)
}

/// `dy · op'(x)` element-wise on the GPU (the backward of [`unary`]).
pub fn unary_backward(x: &Tensor, dy: &Tensor, op: Unary) -> anyhow::Result<Tensor> {
    unary_backward_for(x, dy, op, x.gpu().flavor())
}

/// [`unary_backward`] with the kernels of adapter family `flavor`.
pub fn unary_backward_for(x: &Tensor, dy: &Tensor, op: Unary, flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    ensure!(x.shape() == dy.shape(), "unary backward: x {:?} and dy {:?} differ in shape", x.shape(), dy.shape());
    let out = Tensor::uninit(x.gpu(), x.shape())?;
    launch_elementwise((&UNARY_BACKWARD, &UNARY_BACKWARD_TEXTURE[op.code().0 as usize]), unary_params(x.numel(), op), &[x, dy], &out, flavor);
    Ok(out)
}

/// `alpha · x` on the GPU.
pub fn scale(x: &Tensor, alpha: f32) -> anyhow::Result<Tensor> {
    unary(x, Unary::Affine { alpha, beta: 0.0 })
}

/// Result shape of broadcasting `a` with `b` (numpy rules: align right, 1 stretches).
pub fn broadcast_shape(a: &[usize], b: &[usize]) -> anyhow::Result<Vec<usize>> {
    let rank = a.len().max(b.len());
    let dim = |s: &[usize], i: usize| if i + s.len() >= rank { s[i + s.len() - rank] } else { 1 };
    (0..rank)
        .map(|i| match (dim(a, i), dim(b, i)) {
            (x, y) if x == y => Ok(x),
            (1, y) => Ok(y),
            (x, 1) => Ok(x),
            _ => bail!("shapes {a:?} and {b:?} cannot be broadcast together"),
        })
        .collect()
}

/// Element strides of a tensor of shape `s` read at every position of `out` (0 where broadcast).
fn broadcast_strides(s: &[usize], out: &[usize]) -> Vec<usize> {
    let offset = out.len() - s.len();
    let mut strides = vec![0; out.len()];
    let mut step = 1;
    for i in (0..s.len()).rev() {
        if s[i] != 1 {
            strides[offset + i] = step;
        }
        step *= s[i];
    }
    strides
}

fn binary_params(a: &[usize], b: &[usize], out: &[usize], op: u32) -> anyhow::Result<Params> {
    ensure!(out.len() <= MAX_RANK, "broadcasting supports at most {MAX_RANK} dimensions, got {out:?}");
    let mut p = Params { n: numel(out) as u32, op, rank: out.len() as u32, same: (a == out && b == out) as u32, ..bytemuck::Zeroable::zeroed() };
    for (i, ((&d, sa), sb)) in out.iter().zip(broadcast_strides(a, out)).zip(broadcast_strides(b, out)).enumerate() {
        p.shape[i] = d as u32;
        p.a_strides[i] = sa as u32;
        p.b_strides[i] = sb as u32;
    }
    Ok(p)
}

/// `a (op) b` with broadcasting on the GPU.
pub fn binary(a: &Tensor, b: &Tensor, op: Binary) -> anyhow::Result<Tensor> {
    binary_for(a, b, op, a.gpu().flavor())
}

/// [`binary`] with the kernels of adapter family `flavor` (the texture kernel takes operands of
/// the output's shape; broadcasts read the buffers on every adapter).
pub fn binary_for(a: &Tensor, b: &Tensor, op: Binary, flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    let shape = broadcast_shape(a.shape(), b.shape())?;
    let params = binary_params(a.shape(), b.shape(), &shape, op as u32)?;
    let out = Tensor::uninit(a.gpu(), &shape)?;
    if params.same == 1 {
        launch_elementwise((&BINARY, &BINARY_TEXTURE), params, &[a, b], &out, flavor);
    } else {
        launch_broadcast(params, a, b, &out, flavor);
    }
    Ok(out)
}

/// How an operand of shape `s` repeats along the flat output of shape `out` when its sizes other
/// than 1 are one run of the output's dimensions: output element i reads its element
/// (i / repeat) % period, as `(repeat, period)`. A bias [F] over [B, T, F] is (1, F), per-window
/// factors [B, 1, 1] (T · F, B), a scalar (1, 1); None for any other broadcast.
fn repetition(s: &[usize], out: &[usize]) -> Option<(usize, usize)> {
    let offset = out.len().checked_sub(s.len())?;
    let first = s.iter().position(|&d| d != 1).unwrap_or(s.len());
    let last = s.iter().rposition(|&d| d != 1).map_or(first, |l| l + 1);
    (s[first..last] == out[offset + first..offset + last]).then(|| (numel(&out[offset + last..]), numel(&s[first..last])))
}

/// A broadcasting binary op into `out`: on flat textures where the kernels of `flavor` read
/// them, the output is large enough and both operands repeat along it ([`repetition`]); else
/// the buffer kernel, which walks every dimension per element. An operand passed as both `a`
/// and `b` (`broadcast_to`) is copied into one texture, bound twice.
fn launch_broadcast(params: Params, a: &Tensor, b: &Tensor, out: &Tensor, flavor: KernelFlavor) {
    let gpu = out.gpu();
    let groups = gpu.groups_1d(out.numel().div_ceil(4), 256);
    let operands: &[&Tensor] = if std::ptr::eq(a, b) { &[a] } else { &[a, b] };
    let textured = repetition(a.shape(), out.shape())
        .zip(repetition(b.shape(), out.shape()))
        .filter(|_| out.numel() >= MIN_FLAT_TEXTURE_ELEMENTS)
        .and_then(|repeats| Some((repeats, flat_textures_of_at_least(gpu, flavor, operands, 0)?)));
    match textured {
        Some((((a_repeat, a_period), (b_repeat, b_period)), textures)) => {
            let [a_repeat, a_period, b_repeat, b_period] = [a_repeat, a_period, b_repeat, b_period].map(|v| v as u32);
            let params = Params { texels_per_row: FLAT_TEXELS_PER_ROW, a_period, b_period, a_repeat, b_repeat, ..params };
            let (first, last) = (&textures[0], &textures[textures.len() - 1]);
            let cost = Cost { flops: None, bytes: textures.iter().map(|t| t.bytes()).sum::<u64>() + out.buffer().size() };
            gpu.launch_bound(&BINARY_REPEATING_TEXTURE, &params, &[first.binding(), last.binding()], &[out.buffer().as_entire_binding()], groups, cost);
        }
        None => gpu.launch(&BINARY, &params, &[a.buffer(), b.buffer()], &[out.buffer()], groups),
    }
}

pub fn add(a: &Tensor, b: &Tensor) -> anyhow::Result<Tensor> {
    binary(a, b, Binary::Add)
}

pub fn sub(a: &Tensor, b: &Tensor) -> anyhow::Result<Tensor> {
    binary(a, b, Binary::Sub)
}

pub fn mul(a: &Tensor, b: &Tensor) -> anyhow::Result<Tensor> {
    binary(a, b, Binary::Mul)
}

/// Repeats `x` along its size-1 (or missing leading) dimensions to `shape` on the GPU.
pub fn broadcast_to(x: &Tensor, shape: &[usize]) -> anyhow::Result<Tensor> {
    broadcast_to_for(x, shape, x.gpu().flavor())
}

/// [`broadcast_to`] with the kernels of adapter family `flavor`.
pub fn broadcast_to_for(x: &Tensor, shape: &[usize], flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    let full = broadcast_shape(x.shape(), shape)?;
    ensure!(full == shape, "cannot broadcast {:?} to {shape:?}", x.shape());
    let params = binary_params(x.shape(), x.shape(), shape, COPY_A)?;
    let out = Tensor::uninit(x.gpu(), shape)?;
    launch_broadcast(Params { same: 0, ..params }, x, x, &out, flavor);
    Ok(out)
}

/// CPU reference of [`unary`].
pub fn unary_cpu(x: &HostTensor, op: Unary) -> HostTensor {
    x.map(|v| op.apply(v))
}

/// CPU reference of [`unary_backward`].
pub fn unary_backward_cpu(x: &HostTensor, dy: &HostTensor, op: Unary) -> HostTensor {
    let data = x.data.iter().zip(&dy.data).map(|(&xv, &g)| g * op.derivative(xv)).collect();
    HostTensor { shape: x.shape.clone(), data }
}

/// CPU reference of [`binary`].
pub fn binary_cpu(a: &HostTensor, b: &HostTensor, op: Binary) -> anyhow::Result<HostTensor> {
    let shape = broadcast_shape(&a.shape, &b.shape)?;
    let (sa, sb) = (broadcast_strides(&a.shape, &shape), broadcast_strides(&b.shape, &shape));
    let mut out = HostTensor::zeros(&shape);
    for (i, o) in out.data.iter_mut().enumerate() {
        let (ia, ib) = source_indices(i, &shape, &sa, &sb);
        *o = op.apply(a.data[ia], b.data[ib]);
    }
    Ok(out)
}

/// CPU reference of [`broadcast_to`].
pub fn broadcast_to_cpu(x: &HostTensor, shape: &[usize]) -> anyhow::Result<HostTensor> {
    ensure!(broadcast_shape(&x.shape, shape)? == shape, "cannot broadcast {:?} to {shape:?}", x.shape);
    let s = broadcast_strides(&x.shape, shape);
    let mut out = HostTensor::zeros(shape);
    for (i, o) in out.data.iter_mut().enumerate() {
        *o = x.data[source_indices(i, shape, &s, &s).0];
    }
    Ok(out)
}

/// Flat indices into two broadcast operands for flat output index `i`.
fn source_indices(mut i: usize, shape: &[usize], sa: &[usize], sb: &[usize]) -> (usize, usize) {
    let (mut ia, mut ib) = (0, 0);
    for d in (0..shape.len()).rev() {
        let c = i % shape[d];
        i /= shape[d];
        ia += c * sa[d];
        ib += c * sb[d];
    }
    (ia, ib)
}
