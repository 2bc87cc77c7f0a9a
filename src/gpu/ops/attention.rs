//! Fused multi-head self-attention on a packed `qkv` tensor `[B, T, 3D]` (`[q | k | v]`, each
//! split into heads of `D / heads` consecutive features, as in the DiT reference), with an
//! optional key-padding mask `[B, T]` (1 = attend, 0 = padding) and an optional causal mask
//! (token i attends to tokens 0..=i: CLIP's text transformer). Output `[B, T, D]`, heads
//! concatenated. Softmax scale `1 / sqrt(D / heads)`. The head size must be a multiple of 4
//! (the kernels move features as vec4).

use crate::gpu::host::HostTensor;
use crate::gpu::device::{Cost, KernelFlavor};
use crate::gpu::Gpu;
use crate::gpu::shaders::{Io, Kernel, ATTENTION, ATTENTION_TEXTURE};
use crate::gpu::texture::stored_texture;
use crate::gpu::tensor::Tensor;
use anyhow::ensure;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    batch: u32,
    tokens: u32,
    heads: u32,
    head_dim: u32,
    scale: f32,
    has_mask: u32,
    causal: u32,
    write_probs: u32,
}

const FORWARD: Kernel = Kernel::new(&ATTENTION, "attention_forward", 2, 2);
/// The forward for at most [`SHORT_TOKENS`] tokens (each query row's scores in the invocation's
/// own array, P written only when asked).
const FORWARD_SHORT: Kernel = Kernel::new(&ATTENTION, "attention_forward_short", 2, 2);
/// The forwards reading qkv from a texture (CPU adapters, where texture loads are vectorised);
/// their second input is dO's texture slot of the backward, unused (bound to qkv's texture).
const FORWARD_TEXTURE: Kernel = texture_kernel("attention_forward", 3, 2);
const FORWARD_SHORT_TEXTURE: Kernel = texture_kernel("attention_forward_short", 3, 2);
/// Most tokens the short forward takes (`SHORT_TOKENS` of attention_common.wgsl).
const SHORT_TOKENS: usize = 32;
/// The backward kernels (dq and dS, then dk and dv), general and for at most [`SHORT_TOKENS`]
/// tokens (rows of P and dS in the invocation's own arrays), indexed by `short as usize`.
const BACKWARD_Q: [Kernel; 2] = [Kernel::new(&ATTENTION, "attention_backward_q", 3, 2), Kernel::new(&ATTENTION, "attention_backward_q_short", 3, 2)];
const BACKWARD_KV: [Kernel; 2] = [Kernel::new(&ATTENTION, "attention_backward_kv", 4, 1), Kernel::new(&ATTENTION, "attention_backward_kv_short", 4, 1)];
/// The backward kernels reading qkv and dO from textures (CPU adapters), P and dS from buffers.
const BACKWARD_Q_TEXTURE: [Kernel; 2] = [texture_kernel("attention_backward_q", 3, 2), texture_kernel("attention_backward_q_short", 3, 2)];
const BACKWARD_KV_TEXTURE: [Kernel; 2] = [texture_kernel("attention_backward_kv", 4, 1), texture_kernel("attention_backward_kv_short", 4, 1)];

/// An attention kernel reading qkv and dO from textures (its first two inputs).
const fn texture_kernel(entry: &'static str, reads: u32, writes: u32) -> Kernel {
    Kernel { shader: &ATTENTION_TEXTURE, entry, reads, writes, constants: &[], io: Io::TexturesIn(2) }
}

/// Attention output and the probabilities `[B, H, T, T]` its backward needs.
pub struct AttentionOut {
    pub y: Tensor,
    pub probs: Tensor,
}

/// (batch, tokens, model dim) checked against heads and mask.
fn dims(qkv: &[usize], heads: usize, mask: Option<&[usize]>) -> anyhow::Result<(usize, usize, usize)> {
    ensure!(qkv.len() == 3 && qkv[2].is_multiple_of(3), "attention expects qkv as [batch, tokens, 3·dim], got {qkv:?}");
    let (b, t, d) = (qkv[0], qkv[1], qkv[2] / 3);
    ensure!(heads > 0 && d % heads == 0, "attention: model dim {d} is not divisible into {heads} heads");
    ensure!((d / heads).is_multiple_of(4), "attention: head size {} (dim {d} / {heads} heads) must be a multiple of 4", d / heads);
    if let Some(m) = mask {
        ensure!(m == [b, t], "attention key-padding mask must be [{b}, {t}], got {m:?}");
    }
    Ok((b, t, d))
}

fn params(b: usize, t: usize, d: usize, heads: usize, has_mask: bool, causal: bool) -> Params {
    let head_dim = d / heads;
    Params {
        batch: b as u32,
        tokens: t as u32,
        heads: heads as u32,
        head_dim: (head_dim / 4) as u32,
        scale: 1.0 / (head_dim as f32).sqrt(),
        has_mask: has_mask as u32,
        causal: causal as u32,
        write_probs: 1,
    }
}

/// Multi-head self-attention forward (every token may attend to every unpadded token).
pub fn attention(qkv: &Tensor, heads: usize, mask: Option<&Tensor>) -> anyhow::Result<AttentionOut> {
    attention_with(qkv, heads, mask, false)
}

/// Multi-head self-attention forward; with `causal`, token i attends only to tokens 0..=i.
pub fn attention_with(qkv: &Tensor, heads: usize, mask: Option<&Tensor>, causal: bool) -> anyhow::Result<AttentionOut> {
    attention_for(qkv, heads, mask, causal, qkv.gpu().flavor())
}

/// [`attention_with`] with the forward kernel the given adapter family would choose: on CPU
/// adapters qkv is read from a texture (~27 % faster on lavapipe at the DiT's shapes), on GPUs
/// from its buffer. Tests exercise both families on any adapter.
pub fn attention_for(qkv: &Tensor, heads: usize, mask: Option<&Tensor>, causal: bool, flavor: KernelFlavor) -> anyhow::Result<AttentionOut> {
    let (b, t, _) = dims(qkv.shape(), heads, mask.map(Tensor::shape))?;
    let probs = Tensor::uninit(qkv.gpu(), &[b, heads, t, t])?;
    let y = forward(qkv, heads, mask, causal, flavor, Some(&probs))?;
    Ok(AttentionOut { y, probs })
}

/// The output of [`attention_for`] without the probabilities, for a forward no backward follows
/// (sampling): up to [`SHORT_TOKENS`] tokens nothing is written but the output.
pub fn attention_output_for(qkv: &Tensor, heads: usize, mask: Option<&Tensor>, causal: bool, flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    forward(qkv, heads, mask, causal, flavor, None)
}

/// The forward dispatch: the short kernel up to [`SHORT_TOKENS`] tokens (writing P only into
/// `probs`, if given), else the general one (P into `probs` or into scratch).
fn forward(qkv: &Tensor, heads: usize, mask: Option<&Tensor>, causal: bool, flavor: KernelFlavor, probs: Option<&Tensor>) -> anyhow::Result<Tensor> {
    let (b, t, d) = dims(qkv.shape(), heads, mask.map(Tensor::shape))?;
    let gpu = qkv.gpu();
    let y = Tensor::uninit(gpu, &[b, t, d])?;
    let short = t <= SHORT_TOKENS;
    let scratch = match (probs, short) {
        (None, false) => Some(Tensor::uninit(gpu, &[b, heads, t, t])?),
        _ => None,
    };
    // Unwritten by the short kernel without `probs`: the output's buffer fills the binding.
    let probs_out = probs.or(scratch.as_ref()).map_or(y.buffer(), Tensor::buffer);
    let m = mask.map(Tensor::buffer).unwrap_or(qkv.buffer());
    let p = Params { write_probs: u32::from(probs.is_some()), ..params(b, t, d, heads, mask.is_some(), causal) };
    let groups = gpu.groups_1d(b * heads * t, 64);
    if reads_qkv_texture(gpu, flavor, b * t, d) {
        let texture = stored_texture(gpu, qkv, (b * t, 3 * d), b * t);
        let reads = [wgpu::BindingResource::TextureView(texture.view()), wgpu::BindingResource::TextureView(texture.view()), m.as_entire_binding()];
        let writes = [y.buffer().as_entire_binding(), probs_out.as_entire_binding()];
        let p_bytes = if p.write_probs == 1 || !short { (b * heads * t * t * 4) as u64 } else { 0 };
        let cost = Cost { flops: None, bytes: texture.bytes() + m.size() + y.buffer().size() + p_bytes };
        gpu.launch_bound(if short { &FORWARD_SHORT_TEXTURE } else { &FORWARD_TEXTURE }, &p, &reads, &writes, groups, cost);
    } else {
        gpu.launch(if short { &FORWARD_SHORT } else { &FORWARD }, &p, &[qkv.buffer(), m], &[y.buffer(), probs_out], groups);
    }
    Ok(y)
}

/// Whether the kernels for `flavor` read the packed qkv of `rows` tokens from a texture: on CPU
/// adapters, where texture loads are vectorised, when it fits one.
fn reads_qkv_texture(gpu: &Gpu, flavor: KernelFlavor, rows: usize, d: usize) -> bool {
    let max_side = gpu.limits().max_texture_dimension_2d as usize;
    flavor == KernelFlavor::Cpu && rows <= max_side && 3 * d / 4 <= max_side
}

/// Gradient of the packed `qkv` from the output gradient `dy` `[B, T, D]`. Masks need not be
/// passed: masked keys have probability 0 in `probs`, which zeroes their gradients.
pub fn attention_backward(qkv: &Tensor, probs: &Tensor, dy: &Tensor, heads: usize) -> anyhow::Result<Tensor> {
    attention_backward_for(qkv, probs, dy, heads, qkv.gpu().flavor())
}

/// [`attention_backward`] with the kernels the given adapter family would choose: on CPU
/// adapters qkv and dy are read from textures, with the same arithmetic in the same order, so the
/// same gradients (tests exercise both families on any adapter).
pub fn attention_backward_for(qkv: &Tensor, probs: &Tensor, dy: &Tensor, heads: usize, flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    let (b, t, d) = dims(qkv.shape(), heads, None)?;
    ensure!(dy.shape() == [b, t, d], "attention backward: dy {:?} should be [{b}, {t}, {d}]", dy.shape());
    let gpu = qkv.gpu();
    let dqkv = Tensor::uninit(gpu, qkv.shape())?;
    let ds = Tensor::uninit(gpu, probs.shape())?;
    let p = params(b, t, d, heads, false, false);
    let groups = gpu.groups_1d(b * heads * t, 64);
    let short = usize::from(t <= SHORT_TOKENS);
    if reads_qkv_texture(gpu, flavor, b * t, d) {
        let texture = stored_texture(gpu, qkv, (b * t, 3 * d), b * t);
        let dy_texture = stored_texture(gpu, dy, (b * t, d), b * t);
        let (qkv_view, dy_view) = (|| wgpu::BindingResource::TextureView(texture.view()), || wgpu::BindingResource::TextureView(dy_texture.view()));
        let q_reads = [qkv_view(), dy_view(), probs.buffer().as_entire_binding()];
        let q_writes = [dqkv.buffer().as_entire_binding(), ds.buffer().as_entire_binding()];
        let bytes = texture.bytes() + dy_texture.bytes() + probs.buffer().size();
        gpu.launch_bound(&BACKWARD_Q_TEXTURE[short], &p, &q_reads, &q_writes, groups, Cost { flops: None, bytes: bytes + dqkv.buffer().size() + ds.buffer().size() });
        let kv_reads = [qkv_view(), dy_view(), probs.buffer().as_entire_binding(), ds.buffer().as_entire_binding()];
        let kv_writes = [dqkv.buffer().as_entire_binding()];
        gpu.launch_bound(&BACKWARD_KV_TEXTURE[short], &p, &kv_reads, &kv_writes, groups, Cost { flops: None, bytes: bytes + ds.buffer().size() + dqkv.buffer().size() });
    } else {
        gpu.launch(&BACKWARD_Q[short], &p, &[qkv.buffer(), probs.buffer(), dy.buffer()], &[dqkv.buffer(), ds.buffer()], groups);
        gpu.launch(&BACKWARD_KV[short], &p, &[qkv.buffer(), probs.buffer(), dy.buffer(), ds.buffer()], &[dqkv.buffer()], groups);
    }
    Ok(dqkv)
}

/// CPU reference of [`attention`] (output only; f64 inside).
pub fn attention_cpu(qkv: &HostTensor, heads: usize, mask: Option<&HostTensor>) -> anyhow::Result<HostTensor> {
    attention_with_cpu(qkv, heads, mask, false)
}

/// CPU reference of [`attention_with`] (output only; f64 inside).
pub fn attention_with_cpu(qkv: &HostTensor, heads: usize, mask: Option<&HostTensor>, causal: bool) -> anyhow::Result<HostTensor> {
    let (b, t, d) = dims(&qkv.shape, heads, mask.map(|m| &m.shape[..]))?;
    let dh = d / heads;
    let scale = 1.0 / (dh as f64).sqrt();
    let at = |bi: usize, ti: usize, part: usize, h: usize, k: usize| qkv.data[(bi * t + ti) * 3 * d + part * d + h * dh + k] as f64;
    let mut out = HostTensor::zeros(&[b, t, d]);
    for bi in 0..b {
        for h in 0..heads {
            for i in 0..t {
                let keep: Vec<bool> = (0..t).map(|j| (!causal || j <= i) && mask.is_none_or(|m| m.data[bi * t + j] > 0.5)).collect();
                let scores: Vec<f64> = (0..t).map(|j| (0..dh).map(|k| at(bi, i, 0, h, k) * at(bi, j, 1, h, k)).sum::<f64>() * scale).collect();
                let mx = (0..t).filter(|&j| keep[j]).map(|j| scores[j]).fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = (0..t).map(|j| if keep[j] { (scores[j] - mx).exp() } else { 0.0 }).collect();
                let total: f64 = e.iter().sum();
                for k in 0..dh {
                    let acc: f64 = (0..t).map(|j| e[j] * at(bi, j, 2, h, k)).sum();
                    out.data[(bi * t + i) * d + h * dh + k] = if total > 0.0 { (acc / total) as f32 } else { 0.0 };
                }
            }
        }
    }
    Ok(out)
}
