//! Row-wise ops over the last axis: softmax, layer norm (with or without affine gamma/beta) and
//! the DiT's layer norm with adaLN modulation `LN(x)·(1+scale)+shift` (scale/shift per batch
//! item, broadcast over tokens) in one pass; and the DiT's gated residual `base + v·gate`. The
//! fused forms save the full-size intermediates (and their dispatches) that a layer norm followed
//! by a modulation, or a broadcast multiply followed by an add, would write and read again.

use crate::gpu::host::HostTensor;
use crate::gpu::device::{Cost, KernelFlavor};
use crate::gpu::shaders::{Io, Kernel, LAYER_NORM_TEXTURE, NORM, NORM_TEXTURE};
use crate::gpu::tensor::Tensor;
use crate::gpu::texture::{flat_textures_for, flat_textures_of_at_least, ScratchTexture, FLAT_TEXELS_PER_ROW};
use anyhow::ensure;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    rows: u32,
    dim: u32,
    eps: f32,
    affine: u32,
    tokens: u32,
    with_base: u32,
    texels_per_row: u32,
    _pad: u32,
}

const SOFTMAX: Kernel = Kernel::new(&NORM, "softmax", 1, 1);
const SOFTMAX_BACKWARD: Kernel = Kernel::new(&NORM, "softmax_backward", 2, 1);
const LAYER_NORM: Kernel = Kernel::new(&NORM, "layer_norm", 3, 2);
const LAYER_NORM_BACKWARD: Kernel = Kernel::new(&NORM, "layer_norm_backward", 4, 1);
const LAYER_NORM_PARAM_GRADS: Kernel = Kernel::new(&NORM, "layer_norm_param_grads", 3, 2);
const GATED_RESIDUAL: Kernel = Kernel::new(&NORM, "gated_residual", 3, 1);
const GATE_GRAD: Kernel = Kernel::new(&NORM, "gate_grad", 2, 1);
/// The gated residual reading base, v and the gate from flat textures (CPU adapters).
const GATED_RESIDUAL_TEXTURE: Kernel = Kernel { shader: &NORM_TEXTURE, entry: "gated_residual", reads: 3, writes: 1, constants: &[], io: Io::TexturesIn(3) };
/// The gate's gradient from flat textures of v and dy (CPU adapters).
const GATE_GRAD_TEXTURE: Kernel = Kernel { shader: &NORM_TEXTURE, entry: "gate_grad", reads: 2, writes: 1, constants: &[], io: Io::TexturesIn(2) };
/// Layer norm, its input gradient and the modulation's gradients from flat textures of x (and
/// dy) and of the per-feature or per-item vectors, the buffer kernels' arithmetic (CPU adapters;
/// rows of a multiple of 4 values). The backward kernels read the row statistics from a buffer.
/// The forward and the input gradient come one per form (index: `Params::affine`), which the
/// shader's `AFFINE` fixes when the pipeline is made.
const LAYER_NORM_ROWS: [Kernel; 3] = row_kernel("layer_norm_rows", 2, 4).per_constants(AFFINE);
const LAYER_NORM_BACKWARD_ROWS: [Kernel; 3] = row_kernel("layer_norm_backward_rows", 1, 3).per_constants(AFFINE);
const LAYER_NORM_PARAM_GRADS_ROWS: Kernel = row_kernel("layer_norm_param_grads_rows", 2, 3);
/// The shader's `AFFINE` for each layer-norm form, in `Params::affine` order.
const AFFINE: [&[(&str, f64)]; 3] = [&[("AFFINE", 0.0)], &[("AFFINE", 1.0)], &[("AFFINE", 2.0)]];

/// The row kernel `entry`: 4 inputs, the first `textures` of them textures.
const fn row_kernel(entry: &'static str, writes: u32, textures: u32) -> Kernel {
    Kernel { shader: &LAYER_NORM_TEXTURE, entry, reads: 4, writes, constants: &[], io: Io::TexturesIn(textures) }
}

/// Rows per workgroup of the row kernels (`ROW_GROUP` of layer_norm_texture.wgsl, kept equal by
/// a test): one SIMD batch of llvmpipe, so that one window's 25 rows are 4 workgroups.
const ROW_GROUP: u32 = 8;

/// `Params::affine` of the three layer-norm forms.
const PLAIN: u32 = 0;
const PER_FEATURE: u32 = 1;
const PER_ITEM_MODULATION: u32 = 2;

/// Workgroup size of every kernel in norm.wgsl.
const GROUP: u32 = 64;

/// (rows, row length) of a tensor viewed as rows along its last axis.
fn rows_dim(shape: &[usize]) -> anyhow::Result<(usize, usize)> {
    ensure!(!shape.is_empty(), "row-wise op on a scalar shape");
    let dim = shape[shape.len() - 1];
    ensure!(dim > 0, "row-wise op on rows of length 0 (shape {shape:?})");
    Ok((shape.iter().product::<usize>() / dim, dim))
}

fn params(rows: usize, dim: usize) -> Params {
    Params { rows: rows as u32, dim: dim as u32, ..bytemuck::Zeroable::zeroed() }
}

/// Softmax along the last axis.
pub fn softmax(x: &Tensor) -> anyhow::Result<Tensor> {
    let (rows, dim) = rows_dim(x.shape())?;
    let gpu = x.gpu();
    let y = Tensor::uninit(gpu, x.shape())?;
    gpu.launch(&SOFTMAX, &params(rows, dim), &[x.buffer()], &[y.buffer()], gpu.groups_1d(rows, GROUP));
    Ok(y)
}

/// Backward of [`softmax`] from its output `y`: `y·(dy − Σ dy·y)`.
pub fn softmax_backward(y: &Tensor, dy: &Tensor) -> anyhow::Result<Tensor> {
    ensure!(y.shape() == dy.shape(), "softmax backward: y {:?} and dy {:?} differ", y.shape(), dy.shape());
    let (rows, dim) = rows_dim(y.shape())?;
    let gpu = y.gpu();
    let dx = Tensor::uninit(gpu, y.shape())?;
    gpu.launch(&SOFTMAX_BACKWARD, &params(rows, dim), &[y.buffer(), dy.buffer()], &[dx.buffer()], gpu.groups_1d(rows, GROUP));
    Ok(dx)
}

/// Layer norm output and the per-row `(mean, rstd)` statistics `[rows, 2]` its backward needs.
pub struct LayerNormOut {
    pub y: Tensor,
    pub stats: Tensor,
}

/// Layer norm along the last axis with `eps` inside the square root; `affine` = (gamma, beta),
/// each of the row length.
pub fn layer_norm(x: &Tensor, affine: Option<(&Tensor, &Tensor)>, eps: f32) -> anyhow::Result<LayerNormOut> {
    layer_norm_for(x, affine, eps, x.gpu().flavor())
}

/// [`layer_norm`] with the kernel of adapter family `flavor` (tests run both on any adapter).
pub fn layer_norm_for(x: &Tensor, affine: Option<(&Tensor, &Tensor)>, eps: f32, flavor: KernelFlavor) -> anyhow::Result<LayerNormOut> {
    let (rows, dim) = rows_dim(x.shape())?;
    if let Some((g, b)) = affine {
        ensure!(g.shape() == [dim] && b.shape() == [dim], "layer norm gamma {:?} / beta {:?} must both be [{dim}]", g.shape(), b.shape());
    }
    let gpu = x.gpu();
    let y = Tensor::uninit(gpu, x.shape())?;
    let stats = Tensor::uninit(gpu, &[rows, 2])?;
    let form = if affine.is_some() { PER_FEATURE } else { PLAIN };
    let out = LayerNormOut { y, stats };
    launch_layer_norm(Params { eps, affine: form, ..params(rows, dim) }, x, affine.map(|(g, b)| [g, b]), &out, flavor);
    Ok(out)
}

/// The DiT's `LN(x)·(1 + scale) + shift` (LN without affine): x `[B, T, D]`, scale and shift
/// `[B, D]`.
pub fn layer_norm_modulate(x: &Tensor, scale: &Tensor, shift: &Tensor, eps: f32) -> anyhow::Result<LayerNormOut> {
    layer_norm_modulate_for(x, scale, shift, eps, x.gpu().flavor())
}

/// [`layer_norm_modulate`] with the kernel of adapter family `flavor`.
pub fn layer_norm_modulate_for(x: &Tensor, scale: &Tensor, shift: &Tensor, eps: f32, flavor: KernelFlavor) -> anyhow::Result<LayerNormOut> {
    let (b, t, d) = item_dims(x.shape(), scale.shape(), shift.shape())?;
    let gpu = x.gpu();
    let out = LayerNormOut { y: Tensor::uninit(gpu, x.shape())?, stats: Tensor::uninit(gpu, &[b * t, 2])? };
    let p = Params { eps, affine: PER_ITEM_MODULATION, ..item_params(b, t, d) };
    launch_layer_norm(p, x, Some([scale, shift]), &out, flavor);
    Ok(out)
}

/// Smallest tensor the layer norm's row kernels take: their workgroups of 8 rows also spread few
/// rows over every core, so they pay below the element-wise kernels' threshold (one window's 25
/// rows of 512 at batch-1 d512 sampling: layer norms and texture copies 9.1 -> 7.0 ms median per
/// step on the 2-core VM; at 25 rows of 128, d128, 5.2 -> 6.7 ms with textures, so not there).
const MIN_ROW_TEXTURE_ELEMENTS: usize = 4096;

/// Flat textures for the row kernels where the kernels of `flavor` read them and rows of `dim`
/// values start on a texel: of the row tensors `rows` (x, dy: when large enough to pay) and then
/// of the per-feature or per-item `vectors` (any size: they are read once per row).
fn row_textures(x: &Tensor, dim: u32, flavor: KernelFlavor, rows: &[&Tensor], vectors: &[&Tensor]) -> Option<Vec<ScratchTexture>> {
    if !dim.is_multiple_of(4) {
        return None;
    }
    let mut textures = flat_textures_of_at_least(x.gpu(), flavor, rows, MIN_ROW_TEXTURE_ELEMENTS)?;
    textures.extend(flat_textures_of_at_least(x.gpu(), flavor, vectors, 1)?);
    Some(textures)
}

/// The layer norm of `x`'s rows into `out`: `modulation` holds gamma and beta, or scale and
/// shift (None when plain).
fn launch_layer_norm(p: Params, x: &Tensor, modulation: Option<[&Tensor; 2]>, out: &LayerNormOut, flavor: KernelFlavor) {
    let gpu = x.gpu();
    let rows = p.rows as usize;
    let writes = [out.y.buffer(), out.stats.buffer()];
    let vectors: &[&Tensor] = match &modulation {
        Some(m) => m,
        None => &[],
    };
    match row_textures(x, p.dim, flavor, &[x], vectors) {
        Some(textures) => {
            // Plain: x's texture stands in for the unread vectors.
            let x_t = &textures[0];
            let (m1, m2) = (textures.get(1).unwrap_or(x_t), textures.get(2).unwrap_or(x_t));
            let reads = [x_t.binding(), x_t.binding(), m1.binding(), m2.binding()];
            let cost = Cost { flops: None, bytes: textures.iter().map(|t| t.bytes()).sum::<u64>() + writes.iter().map(|w| w.size()).sum::<u64>() };
            let p = Params { texels_per_row: FLAT_TEXELS_PER_ROW, ..p };
            let writes = writes.map(wgpu::Buffer::as_entire_binding);
            gpu.launch_bound(&LAYER_NORM_ROWS[p.affine as usize], &p, &reads, &writes, gpu.groups_1d(rows, ROW_GROUP), cost);
        }
        None => {
            let [m1, m2] = modulation.map_or([x.buffer(), x.buffer()], |[a, b]| [a.buffer(), b.buffer()]);
            gpu.launch(&LAYER_NORM, &p, &[x.buffer(), m1, m2], &writes, gpu.groups_1d(rows, GROUP));
        }
    }
}

/// dx of a layer norm of `x`'s rows: `factor` holds gamma or scale (None when plain); from
/// `textures` of x, dy and the factor (when there is one) where given ([`row_textures`]).
fn launch_layer_norm_backward(p: Params, x: &Tensor, stats: &Tensor, factor: Option<&Tensor>, dy: &Tensor, dx: &Tensor, textures: Option<&[ScratchTexture]>) {
    let gpu = x.gpu();
    let rows = p.rows as usize;
    match textures {
        Some(textures) => {
            // Plain: x's texture stands in for the unread factor.
            let factor_t = textures.get(2).unwrap_or(&textures[0]);
            let reads = [textures[0].binding(), textures[1].binding(), factor_t.binding(), stats.buffer().as_entire_binding()];
            let bytes = textures.iter().map(|t| t.bytes()).sum::<u64>() + stats.buffer().size() + dx.buffer().size();
            let p = Params { texels_per_row: FLAT_TEXELS_PER_ROW, ..p };
            let groups = gpu.groups_1d(rows, ROW_GROUP);
            gpu.launch_bound(&LAYER_NORM_BACKWARD_ROWS[p.affine as usize], &p, &reads, &[dx.buffer().as_entire_binding()], groups, Cost { flops: None, bytes });
        }
        None => {
            let factor = factor.unwrap_or(x).buffer();
            gpu.launch(&LAYER_NORM_BACKWARD, &p, &[x.buffer(), stats.buffer(), factor, dy.buffer()], &[dx.buffer()], gpu.groups_1d(rows, GROUP));
        }
    }
}

/// Gradients (dx, dscale, dshift) of [`layer_norm_modulate`].
pub fn layer_norm_modulate_backward(x: &Tensor, stats: &Tensor, scale: &Tensor, dy: &Tensor) -> anyhow::Result<(Tensor, Tensor, Tensor)> {
    layer_norm_modulate_backward_for(x, stats, scale, dy, x.gpu().flavor())
}

/// [`layer_norm_modulate_backward`] with the kernels of adapter family `flavor`.
pub fn layer_norm_modulate_backward_for(x: &Tensor, stats: &Tensor, scale: &Tensor, dy: &Tensor, flavor: KernelFlavor) -> anyhow::Result<(Tensor, Tensor, Tensor)> {
    let (b, t, d) = item_dims(x.shape(), scale.shape(), scale.shape())?;
    ensure!(dy.shape() == x.shape(), "layer norm modulate backward: dy {:?} vs x {:?}", dy.shape(), x.shape());
    let gpu = x.gpu();
    let p = Params { affine: PER_ITEM_MODULATION, ..item_params(b, t, d) };
    let dx = Tensor::uninit(gpu, x.shape())?;
    let textures = row_textures(x, p.dim, flavor, &[x, dy], &[scale]);
    launch_layer_norm_backward(p, x, stats, Some(scale), dy, &dx, textures.as_deref());
    let (dscale, dshift) = (Tensor::uninit(gpu, &[b, d])?, Tensor::uninit(gpu, &[b, d])?);
    let writes = [dscale.buffer(), dshift.buffer()];
    match textures {
        Some(textures) => {
            let reads = [textures[0].binding(), textures[1].binding(), textures[0].binding(), stats.buffer().as_entire_binding()];
            let bytes = textures[..2].iter().map(|t| t.bytes()).sum::<u64>() + stats.buffer().size() + 2 * dscale.buffer().size();
            let p = Params { texels_per_row: FLAT_TEXELS_PER_ROW, ..p };
            let groups = gpu.groups_1d(b * d / 4, GROUP);
            gpu.launch_bound(&LAYER_NORM_PARAM_GRADS_ROWS, &p, &reads, &writes.map(wgpu::Buffer::as_entire_binding), groups, Cost { flops: None, bytes });
        }
        None => gpu.launch(&LAYER_NORM_PARAM_GRADS, &p, &[x.buffer(), stats.buffer(), dy.buffer()], &writes, gpu.groups_1d(b * d, GROUP)),
    }
    Ok((dx, dscale, dshift))
}

/// dx of [`layer_norm`] (gamma given when it was affine).
pub fn layer_norm_backward(x: &Tensor, stats: &Tensor, gamma: Option<&Tensor>, dy: &Tensor) -> anyhow::Result<Tensor> {
    layer_norm_backward_for(x, stats, gamma, dy, x.gpu().flavor())
}

/// [`layer_norm_backward`] with the kernel of adapter family `flavor`.
pub fn layer_norm_backward_for(x: &Tensor, stats: &Tensor, gamma: Option<&Tensor>, dy: &Tensor, flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    let (rows, dim) = rows_dim(x.shape())?;
    ensure!(dy.shape() == x.shape(), "layer norm backward: dy {:?} vs x {:?}", dy.shape(), x.shape());
    let gpu = x.gpu();
    let dx = Tensor::uninit(gpu, x.shape())?;
    let p = Params { affine: if gamma.is_some() { PER_FEATURE } else { PLAIN }, ..params(rows, dim) };
    let vectors: &[&Tensor] = match &gamma {
        Some(g) => std::slice::from_ref(g),
        None => &[],
    };
    launch_layer_norm_backward(p, x, stats, gamma, dy, &dx, row_textures(x, p.dim, flavor, &[x, dy], vectors).as_deref());
    Ok(dx)
}

/// (dgamma, dbeta) of an affine [`layer_norm`].
pub fn layer_norm_param_grads(x: &Tensor, stats: &Tensor, dy: &Tensor) -> anyhow::Result<(Tensor, Tensor)> {
    let (rows, dim) = rows_dim(x.shape())?;
    let gpu = x.gpu();
    let dgamma = Tensor::uninit(gpu, &[dim])?;
    let dbeta = Tensor::uninit(gpu, &[dim])?;
    let outs = [dgamma.buffer(), dbeta.buffer()];
    // One batch item of all rows: the per-item sums are the per-feature ones.
    gpu.launch(&LAYER_NORM_PARAM_GRADS, &item_params(1, rows, dim), &[x.buffer(), stats.buffer(), dy.buffer()], &outs, gpu.groups_1d(dim, GROUP));
    Ok((dgamma, dbeta))
}

/// (batch, tokens, dim) of x `[B, T, D]` with two per-item vectors `[B, D]`, checked.
fn item_dims(x: &[usize], a: &[usize], b: &[usize]) -> anyhow::Result<(usize, usize, usize)> {
    ensure!(x.len() == 3, "expected [batch, tokens, dim], got {x:?}");
    let (n, t, d) = (x[0], x[1], x[2]);
    ensure!(a == [n, d] && b == [n, d], "per-item vectors {a:?} and {b:?} must be [{n}, {d}] for {x:?}");
    Ok((n, t, d))
}

fn item_params(b: usize, t: usize, d: usize) -> Params {
    Params { tokens: t as u32, ..params(b * t, d) }
}

/// The DiT's gated residual `base + v·gate`; base and v `[B, T, D]`, gate `[B, D]`.
pub fn gated_residual(base: &Tensor, v: &Tensor, gate: &Tensor) -> anyhow::Result<Tensor> {
    gated_residual_for(base, v, gate, v.gpu().flavor())
}

/// [`gated_residual`] with the kernel of adapter family `flavor` (tests run both on any adapter).
pub fn gated_residual_for(base: &Tensor, v: &Tensor, gate: &Tensor, flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    let (b, t, d) = item_dims(v.shape(), gate.shape(), gate.shape())?;
    ensure!(base.shape() == v.shape(), "gated residual: base {:?} and v {:?} differ", base.shape(), v.shape());
    let y = Tensor::uninit(v.gpu(), v.shape())?;
    launch_gated(Params { with_base: 1, ..item_params(b, t, d) }, base, v, gate, &y, flavor);
    Ok(y)
}

/// `y = base + v·gate` (or `v·gate` without `with_base`), from flat textures of base, v and the
/// gate where the kernels of `flavor` read them.
fn launch_gated(p: Params, base: &Tensor, v: &Tensor, gate: &Tensor, y: &Tensor, flavor: KernelFlavor) {
    let gpu = v.gpu();
    // The backward passes dy as both: one texture serves.
    let same = base.buffer() == v.buffer();
    let inputs: &[&Tensor] = if same { &[v] } else { &[base, v] };
    match gated_textures(v, flavor, inputs, gate) {
        Some((textures, gate_t)) => launch_gated_textures(p, [&textures[0], &textures[textures.len() - 1], &gate_t], y),
        None => gpu.launch(&GATED_RESIDUAL, &p, &[base.buffer(), v.buffer(), gate.buffer()], &[y.buffer()], gated_groups(y)),
    }
}

/// Flat textures of `rows` ([B, T, D] tensors large enough to pay) and of the per-item `gate`
/// (any size) where the kernels of `flavor` read them.
fn gated_textures(v: &Tensor, flavor: KernelFlavor, rows: &[&Tensor], gate: &Tensor) -> Option<(Vec<ScratchTexture>, ScratchTexture)> {
    let textures = flat_textures_for(v.gpu(), flavor, rows)?;
    let gate_t = flat_textures_of_at_least(v.gpu(), flavor, &[gate], 1)?.pop()?;
    Some((textures, gate_t))
}

fn gated_groups(y: &Tensor) -> [u32; 3] {
    y.gpu().groups_1d(y.numel().div_ceil(4), GROUP)
}

/// The texture kernel of [`launch_gated`] from the textures of base, v and the gate.
fn launch_gated_textures(p: Params, [base, v, gate]: [&ScratchTexture; 3], y: &Tensor) {
    let gpu = y.gpu();
    let reads = [base.binding(), v.binding(), gate.binding()];
    let cost = Cost { flops: None, bytes: base.bytes() + v.bytes() + gate.bytes() + y.buffer().size() };
    let p = Params { texels_per_row: FLAT_TEXELS_PER_ROW, ..p };
    gpu.launch_bound(&GATED_RESIDUAL_TEXTURE, &p, &reads, &[y.buffer().as_entire_binding()], gated_groups(y), cost);
}

/// Gradients (dv, dgate) of [`gated_residual`] (dbase is dy itself).
pub fn gated_residual_backward(v: &Tensor, gate: &Tensor, dy: &Tensor) -> anyhow::Result<(Tensor, Tensor)> {
    gated_residual_backward_for(v, gate, dy, v.gpu().flavor())
}

/// [`gated_residual_backward`] with the kernels of adapter family `flavor`: on CPU adapters both
/// kernels read one set of textures (dy's serves as base and v of dv = dy·gate).
pub fn gated_residual_backward_for(v: &Tensor, gate: &Tensor, dy: &Tensor, flavor: KernelFlavor) -> anyhow::Result<(Tensor, Tensor)> {
    let (b, t, d) = item_dims(v.shape(), gate.shape(), gate.shape())?;
    ensure!(dy.shape() == v.shape(), "gated residual backward: dy {:?} vs v {:?}", dy.shape(), v.shape());
    let gpu = v.gpu();
    let p = item_params(b, t, d);
    let dv = Tensor::uninit(gpu, v.shape())?;
    let dgate = Tensor::uninit(gpu, &[b, d])?;
    match gated_textures(v, flavor, &[dy, v], gate).filter(|_| d % 4 == 0) {
        Some((textures, gate_t)) => {
            let (dy_t, v_t) = (&textures[0], &textures[1]);
            launch_gated_textures(p, [dy_t, dy_t, &gate_t], &dv);
            let cost = Cost { flops: None, bytes: dy_t.bytes() + v_t.bytes() + dgate.buffer().size() };
            let p = Params { texels_per_row: FLAT_TEXELS_PER_ROW, ..p };
            let groups = gpu.groups_1d(b * d / 4, GROUP);
            gpu.launch_bound(&GATE_GRAD_TEXTURE, &p, &[v_t.binding(), dy_t.binding()], &[dgate.buffer().as_entire_binding()], groups, cost);
        }
        None => {
            gpu.launch(&GATED_RESIDUAL, &p, &[dy.buffer(), dy.buffer(), gate.buffer()], &[dv.buffer()], gated_groups(&dv));
            gpu.launch(&GATE_GRAD, &p, &[v.buffer(), dy.buffer()], &[dgate.buffer()], gpu.groups_1d(b * d, GROUP));
        }
    }
    Ok((dv, dgate))
}

/// CPU reference of [`softmax`].
pub fn softmax_cpu(x: &HostTensor) -> anyhow::Result<HostTensor> {
    let (_, dim) = rows_dim(&x.shape)?;
    let mut out = x.clone();
    for row in out.data.chunks_mut(dim) {
        let mx = row.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64;
        let total: f64 = row.iter().map(|&v| (v as f64 - mx).exp()).sum();
        for v in row.iter_mut() {
            *v = ((*v as f64 - mx).exp() / total) as f32;
        }
    }
    Ok(out)
}

/// CPU reference of [`layer_norm`] (output only).
pub fn layer_norm_cpu(x: &HostTensor, affine: Option<(&HostTensor, &HostTensor)>, eps: f32) -> anyhow::Result<HostTensor> {
    let (_, dim) = rows_dim(&x.shape)?;
    let mut out = x.clone();
    for row in out.data.chunks_mut(dim) {
        let mean = row.iter().map(|&v| v as f64).sum::<f64>() / dim as f64;
        let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / dim as f64;
        let rstd = 1.0 / (var + eps as f64).sqrt();
        for (j, v) in row.iter_mut().enumerate() {
            let mut y = (*v as f64 - mean) * rstd;
            if let Some((g, b)) = affine {
                y = y * g.data[j] as f64 + b.data[j] as f64;
            }
            *v = y as f32;
        }
    }
    Ok(out)
}

/// CPU reference of [`gated_residual`].
pub fn gated_residual_cpu(base: &HostTensor, v: &HostTensor, gate: &HostTensor) -> anyhow::Result<HostTensor> {
    let (_, t, d) = item_dims(&v.shape, &gate.shape, &gate.shape)?;
    ensure!(base.shape == v.shape, "gated residual: base {:?} and v {:?} differ", base.shape, v.shape);
    let mut out = base.clone();
    for (i, y) in out.data.iter_mut().enumerate() {
        *y += v.data[i] * gate.data[(i / (t * d)) * d + i % d];
    }
    Ok(out)
}

/// CPU reference of the modulation that [`layer_norm_modulate`] applies after the layer norm.
pub fn modulate_cpu(x: &HostTensor, scale: &HostTensor, shift: &HostTensor) -> anyhow::Result<HostTensor> {
    let (_, t, d) = item_dims(&x.shape, &scale.shape, &shift.shape)?;
    let mut out = x.clone();
    for (i, v) in out.data.iter_mut().enumerate() {
        let c = (i / (t * d)) * d + i % d;
        *v = *v * (1.0 + scale.data[c]) + shift.data[c];
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::ROW_GROUP;
    use crate::gpu::shaders::LAYER_NORM_TEXTURE;

    #[test]
    fn row_kernels_dispatch_the_workgroup_size_their_shader_declares() {
        // row_of in the shader and groups_1d here must agree on the rows per workgroup.
        let declared = format!("const ROW_GROUP: u32 = {ROW_GROUP}u;");
        assert!(LAYER_NORM_TEXTURE.source.contains(&declared), "layer_norm_texture.wgsl must declare {declared}");
        assert_eq!(LAYER_NORM_TEXTURE.source.matches("@workgroup_size(ROW_GROUP)").count(), 2, "both row kernels run ROW_GROUP invocations");
    }
}
