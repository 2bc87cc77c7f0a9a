//! Reductions: `sum_to` (sum over the dimensions where a target shape has 1s; the backward of
//! broadcasting), sum/mean along one axis, and sum/mean of a whole tensor.

use crate::gpu::device::{Cost, KernelFlavor};
use crate::gpu::host::HostTensor;
use crate::gpu::ops::elementwise::{broadcast_shape, MAX_RANK};
use crate::gpu::ops::matmul::TEXTURE_MIN_ROWS;
use crate::gpu::shaders::{Io, Kernel, REDUCE, REDUCE_TEXTURE};
use crate::gpu::tensor::{numel, Tensor};
use crate::gpu::texture::stored_texture;
use anyhow::ensure;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    rank: u32,
    n_reduced: u32,
    scale: f32,
    red_stride: u32,
    _pad: [u32; 3],
    out_shape: [u32; MAX_RANK],
    in_strides: [u32; MAX_RANK],
    red_shape: [u32; MAX_RANK],
}

const SUM_TO: Kernel = Kernel::new(&REDUCE, "sum_to", 1, 1);
const SUM_ROWS_TEXTURE: Kernel = Kernel { shader: &REDUCE_TEXTURE, entry: "sum_rows_texture", reads: 1, writes: 1, constants: &[], io: Io::TexturesIn(1) };
const SUM_ALL_PARTIAL: Kernel = Kernel::new(&REDUCE, "sum_all_partial", 1, 1);

/// Uniforms of reduce_texture.wgsl.
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct RowsParams {
    rows: u32,
    cols: u32,
    _pad: [u32; 2],
}

/// Workgroups of the first pass of a full reduction (the second pass reduces their partials).
const PARTIAL_GROUPS: usize = 256;

/// Input shape `x` padded on the left to the rank of `target`, checked to broadcast to `x`.
fn aligned_target(x: &[usize], target: &[usize]) -> anyhow::Result<Vec<usize>> {
    ensure!(target.len() <= x.len() && broadcast_shape(x, target)? == x, "cannot sum a {x:?} tensor down to {target:?}");
    let mut t = vec![1; x.len() - target.len()];
    t.extend_from_slice(target);
    Ok(t)
}

/// Merged (kept extent, reduced extent, stride) runs: adjacent dimensions of the same kind fuse.
fn merged_dims(x: &[usize], t: &[usize]) -> Vec<(usize, usize, usize)> {
    let mut dims: Vec<(usize, usize, usize)> = Vec::new();
    let mut stride = 1;
    for d in (0..x.len()).rev() {
        if x[d] == 1 {
            continue;
        }
        let reduced = t[d] == 1;
        match dims.last_mut() {
            Some(last) if (last.1 > 1) == reduced && last.2 * (if reduced { last.1 } else { last.0 }) == stride => {
                if reduced { last.1 *= x[d] } else { last.0 *= x[d] }
            }
            _ => dims.push(if reduced { (1, x[d], stride) } else { (x[d], 1, stride) }),
        }
        stride *= x[d];
    }
    dims.reverse();
    dims
}

/// Sums `x` over the dimensions where `target` (right-aligned) has extent 1, times `scale`.
fn sum_to_scaled(x: &Tensor, target: &[usize], scale: f32) -> anyhow::Result<Tensor> {
    let t = aligned_target(x.shape(), target)?;
    let gpu = x.gpu();
    if numel(target) == 1 && x.numel() > 1 {
        return sum_all_scaled(x, scale)?.reshape(target);
    }
    let dims = merged_dims(x.shape(), &t);
    ensure!(dims.len() <= MAX_RANK, "reduction of {:?} needs more than {MAX_RANK} merged dimensions", x.shape());
    let mut p = Params { n: numel(target) as u32, rank: dims.len() as u32, n_reduced: (x.numel() / numel(target).max(1)) as u32, scale, ..bytemuck::Zeroable::zeroed() };
    for (i, &(kept, red, stride)) in dims.iter().enumerate() {
        p.out_shape[i] = kept as u32;
        p.red_shape[i] = red as u32;
        p.in_strides[i] = stride as u32;
    }
    let reduced: Vec<_> = dims.iter().filter(|d| d.1 > 1).collect();
    if let [only] = reduced[..] {
        p.red_stride = only.2 as u32;
    }
    let out = Tensor::uninit(gpu, target)?;
    gpu.launch(&SUM_TO, &p, &[x.buffer()], &[out.buffer()], gpu.groups_1d(numel(target), 256));
    Ok(out)
}

/// `scale · Σ x` as a `[1]` tensor, by a two-pass workgroup tree reduction.
fn sum_all_scaled(x: &Tensor, scale: f32) -> anyhow::Result<Tensor> {
    let gpu = x.gpu();
    let groups = x.numel().div_ceil(256).clamp(1, PARTIAL_GROUPS);
    let partials = Tensor::uninit(gpu, &[groups])?;
    let p1 = Params { n: x.numel() as u32, scale: 1.0, ..bytemuck::Zeroable::zeroed() };
    gpu.launch(&SUM_ALL_PARTIAL, &p1, &[x.buffer()], &[partials.buffer()], [groups as u32, 1, 1]);
    let out = Tensor::uninit(gpu, &[1])?;
    let p2 = Params { n: groups as u32, scale, ..bytemuck::Zeroable::zeroed() };
    gpu.launch(&SUM_ALL_PARTIAL, &p2, &[partials.buffer()], &[out.buffer()], [1, 1, 1]);
    Ok(out)
}

/// Sums `x` down to `target` (the backward of broadcasting `target` up to `x`'s shape).
pub fn sum_to(x: &Tensor, target: &[usize]) -> anyhow::Result<Tensor> {
    sum_to_scaled(x, target, 1.0)
}

/// Column sums of `x` [.., N] over all its rows: [N] (a linear layer's bias gradient).
pub fn sum_rows(x: &Tensor) -> anyhow::Result<Tensor> {
    sum_rows_for(x, x.gpu().flavor())
}

/// [`sum_rows`] with the kernel of adapter family `flavor` (tests run both on any adapter): on
/// CPU adapters, from at least as many rows as the texture matmul takes, x is read from its
/// operand texture (the one the weight-gradient product of the same layer keeps, so usually no
/// copy), 4 columns per invocation; otherwise `sum_to`. The same sums in the same order.
pub fn sum_rows_for(x: &Tensor, flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    ensure!(!x.shape().is_empty(), "sum_rows needs a tensor of at least one axis");
    let cols = x.shape()[x.shape().len() - 1];
    let rows = x.numel() / cols.max(1);
    let gpu = x.gpu();
    let max_side = gpu.limits().max_texture_dimension_2d as usize;
    if flavor != KernelFlavor::Cpu || rows < TEXTURE_MIN_ROWS || rows > max_side || cols.div_ceil(4) > max_side {
        return sum_to(x, &[cols]);
    }
    let texture = stored_texture(gpu, x, (rows, cols), rows);
    let out = Tensor::uninit(gpu, &[cols])?;
    let p = RowsParams { rows: rows as u32, cols: cols as u32, _pad: [0; 2] };
    let cost = Cost { flops: None, bytes: texture.bytes() + out.buffer().size() };
    gpu.launch_bound(&SUM_ROWS_TEXTURE, &p, &[wgpu::BindingResource::TextureView(texture.view())], &[out.buffer().as_entire_binding()], gpu.groups_1d(cols.div_ceil(4), 64), cost);
    Ok(out)
}

/// Shape with `axis` set to 1 (keepdim) or removed.
fn reduced_shape(shape: &[usize], axis: usize, keepdim: bool) -> anyhow::Result<Vec<usize>> {
    ensure!(axis < shape.len(), "axis {axis} out of range for shape {shape:?}");
    let mut s = shape.to_vec();
    if keepdim { s[axis] = 1 } else { s.remove(axis); }
    Ok(s)
}

/// Sum along `axis`.
pub fn sum(x: &Tensor, axis: usize, keepdim: bool) -> anyhow::Result<Tensor> {
    let keep = reduced_shape(x.shape(), axis, true)?;
    sum_to_scaled(x, &keep, 1.0)?.reshape(&reduced_shape(x.shape(), axis, keepdim)?)
}

/// Mean along `axis`.
pub fn mean(x: &Tensor, axis: usize, keepdim: bool) -> anyhow::Result<Tensor> {
    let keep = reduced_shape(x.shape(), axis, true)?;
    let n = x.shape()[axis].max(1) as f32;
    sum_to_scaled(x, &keep, 1.0 / n)?.reshape(&reduced_shape(x.shape(), axis, keepdim)?)
}

/// Sum of every element, shape `[1]`.
pub fn sum_all(x: &Tensor) -> anyhow::Result<Tensor> {
    sum_all_scaled(x, 1.0)
}

/// Mean of every element, shape `[1]`.
pub fn mean_all(x: &Tensor) -> anyhow::Result<Tensor> {
    ensure!(x.numel() > 0, "mean of an empty tensor");
    sum_all_scaled(x, 1.0 / x.numel() as f32)
}

/// CPU reference of [`sum_to`] (f64 accumulation).
pub fn sum_to_cpu(x: &HostTensor, target: &[usize]) -> anyhow::Result<HostTensor> {
    let t = aligned_target(&x.shape, target)?;
    let mut acc = vec![0.0f64; numel(target)];
    for (i, &v) in x.data.iter().enumerate() {
        let (mut rest, mut o, mut step) = (i, 0, 1);
        for d in (0..x.shape.len()).rev() {
            let c = rest % x.shape[d];
            rest /= x.shape[d];
            if t[d] != 1 {
                o += c * step;
                step *= t[d];
            }
        }
        acc[o] += v as f64;
    }
    HostTensor::new(target, acc.into_iter().map(|v| v as f32).collect())
}

/// CPU reference of [`sum`] and [`mean`] (`mean = true`).
pub fn reduce_axis_cpu(x: &HostTensor, axis: usize, keepdim: bool, mean: bool) -> anyhow::Result<HostTensor> {
    let mut s = sum_to_cpu(x, &reduced_shape(&x.shape, axis, true)?)?;
    if mean {
        let n = x.shape[axis].max(1) as f32;
        s = s.map(|v| v / n);
    }
    s.reshape(&reduced_shape(&x.shape, axis, keepdim)?)
}
