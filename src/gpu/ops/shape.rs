//! Data movement: slice and concat along an axis, row gather (embedding lookup) and their
//! backwards. Reshape is free (see `Tensor::reshape`).

use crate::gpu::host::HostTensor;
use crate::gpu::shaders::{Kernel, SHAPE};
use crate::gpu::tensor::{numel, Tensor};
use anyhow::ensure;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    inner: u32,
    len: u32,
    src_axis: u32,
    dst_axis: u32,
    src_off: u32,
    dst_off: u32,
    parts: u32,
}

const COPY_BLOCK: Kernel = Kernel::new(&SHAPE, "copy_block", 1, 1);
const SPLIT_PARTS: Kernel = Kernel::new(&SHAPE, "split_parts", 1, MAX_SPLIT_PARTS as u32);
/// Parts [`split`] writes per dispatch (out0 .. out5 of split_parts).
const MAX_SPLIT_PARTS: usize = 6;
const GATHER_ROWS: Kernel = Kernel::new(&SHAPE, "gather_rows", 2, 1);
const SCATTER_ADD_ROWS: Kernel = Kernel::new(&SHAPE, "scatter_add_rows", 3, 1);

/// Largest row index representable exactly in the f32 index buffers.
const MAX_INDEX: usize = 1 << 24;

/// (outer, axis extent, inner) of `shape` around `axis`.
fn split_at_axis(shape: &[usize], axis: usize) -> anyhow::Result<(usize, usize, usize)> {
    ensure!(axis < shape.len(), "axis {axis} out of range for shape {shape:?}");
    Ok((numel(&shape[..axis]), shape[axis], numel(&shape[axis + 1..])))
}

/// Copies `len` entries along `axis` from `src[src_off..]` into `dst[dst_off..]`; both tensors
/// have the same shape except along `axis`.
fn copy_block(src: &Tensor, src_off: usize, dst: &Tensor, dst_off: usize, axis: usize, len: usize) -> anyhow::Result<()> {
    let (outer, src_axis, inner) = split_at_axis(src.shape(), axis)?;
    let (_, dst_axis, _) = split_at_axis(dst.shape(), axis)?;
    ensure!(src_off + len <= src_axis && dst_off + len <= dst_axis, "copy of {len} entries along axis {axis} out of range ({:?} -> {:?})", src.shape(), dst.shape());
    let n = outer * len * inner;
    let p = Params {
        n: n as u32,
        inner: inner as u32,
        len: len as u32,
        src_axis: src_axis as u32,
        dst_axis: dst_axis as u32,
        src_off: src_off as u32,
        dst_off: dst_off as u32,
        parts: 0,
    };
    let gpu = src.gpu();
    gpu.launch(&COPY_BLOCK, &p, &[src.buffer()], &[dst.buffer()], gpu.groups_1d(n, 256));
    Ok(())
}

/// Entries `start .. start + len` of `x` along `axis`.
pub fn slice(x: &Tensor, axis: usize, start: usize, len: usize) -> anyhow::Result<Tensor> {
    let (_, extent, _) = split_at_axis(x.shape(), axis)?;
    ensure!(start + len <= extent, "slice {start}..{} of axis {axis} with extent {extent} (shape {:?})", start + len, x.shape());
    let mut shape = x.shape().to_vec();
    shape[axis] = len;
    let out = Tensor::uninit(x.gpu(), &shape)?;
    copy_block(x, start, &out, 0, axis, len)?;
    Ok(out)
}

/// `n` equal parts of `x` along `axis` (the six adaLN vectors of a DiT block): up to six parts
/// per dispatch, where a slice per part takes a dispatch each.
pub fn split(x: &Tensor, axis: usize, n: usize) -> anyhow::Result<Vec<Tensor>> {
    let (outer, extent, inner) = split_at_axis(x.shape(), axis)?;
    ensure!(n > 0 && extent % n == 0, "split: axis {axis} of {:?} does not divide into {n} parts", x.shape());
    let len = extent / n;
    let mut shape = x.shape().to_vec();
    shape[axis] = len;
    let gpu = x.gpu();
    let parts = (0..n).map(|_| Tensor::uninit(gpu, &shape)).collect::<anyhow::Result<Vec<_>>>()?;
    let per_part = outer * len * inner;
    if per_part == 0 {
        return Ok(parts);
    }
    for (group, outs) in parts.chunks(MAX_SPLIT_PARTS).enumerate() {
        // The kernel binds six outputs; past the group's parts, one-value stand-ins it never writes.
        let stand_ins = (outs.len()..MAX_SPLIT_PARTS).map(|_| Tensor::uninit(gpu, &[1])).collect::<anyhow::Result<Vec<_>>>()?;
        let writes: Vec<&wgpu::Buffer> = outs.iter().chain(&stand_ins).map(Tensor::buffer).collect();
        let p = Params {
            n: per_part as u32,
            inner: inner as u32,
            len: len as u32,
            src_axis: extent as u32,
            dst_axis: len as u32,
            src_off: (group * MAX_SPLIT_PARTS * len) as u32,
            dst_off: 0,
            parts: outs.len() as u32,
        };
        gpu.launch(&SPLIT_PARTS, &p, &[x.buffer()], &writes, gpu.groups_1d(per_part, 256));
    }
    Ok(parts)
}

/// Backward of [`slice`]: `dy` placed at `start` along `axis` in zeros of `in_shape`.
pub fn slice_backward(dy: &Tensor, in_shape: &[usize], axis: usize, start: usize) -> anyhow::Result<Tensor> {
    let dx = Tensor::zeros(dy.gpu(), in_shape)?;
    copy_block(dy, 0, &dx, start, axis, dy.shape()[axis])?;
    Ok(dx)
}

/// Concatenation along `axis`; all parts agree on the other dimensions.
pub fn concat(parts: &[&Tensor], axis: usize) -> anyhow::Result<Tensor> {
    let first = parts.first().ok_or_else(|| anyhow::anyhow!("concat of no tensors"))?;
    split_at_axis(first.shape(), axis)?;
    let without_axis = |s: &[usize]| {
        let mut s = s.to_vec();
        s[axis] = 0;
        s
    };
    let mut shape = without_axis(first.shape());
    for p in parts {
        ensure!(
            p.shape().len() == shape.len() && without_axis(p.shape()) == without_axis(first.shape()),
            "concat along axis {axis}: shapes {:?} and {:?} differ elsewhere",
            p.shape(),
            first.shape()
        );
        shape[axis] += p.shape()[axis];
    }
    let out = Tensor::uninit(first.gpu(), &shape)?;
    let mut off = 0;
    for p in parts {
        copy_block(p, 0, &out, off, axis, p.shape()[axis])?;
        off += p.shape()[axis];
    }
    Ok(out)
}

/// Uploads row numbers as f32 (exact below 2^24).
fn index_tensor(gpu: &crate::gpu::Gpu, values: &[usize]) -> anyhow::Result<Tensor> {
    let data: Vec<f32> = values.iter().map(|&v| v as f32).collect();
    Tensor::from_slice(gpu, &[values.len()], &data)
}

/// Rows `table[indices[r]]` of a `[rows, dim]` table: output `[indices.len(), dim]`.
pub fn gather_rows(table: &Tensor, indices: &[usize]) -> anyhow::Result<Tensor> {
    ensure!(table.shape().len() == 2, "gather expects a [rows, dim] table, got {:?}", table.shape());
    let (rows, dim) = (table.shape()[0], table.shape()[1]);
    ensure!(rows < MAX_INDEX, "gather table of {rows} rows exceeds {MAX_INDEX}");
    if let Some(bad) = indices.iter().find(|&&i| i >= rows) {
        anyhow::bail!("gather index {bad} out of range for a table of {rows} rows");
    }
    let gpu = table.gpu();
    let idx = index_tensor(gpu, indices)?;
    let out = Tensor::uninit(gpu, &[indices.len(), dim])?;
    let n = indices.len() * dim;
    let p = Params { n: n as u32, inner: dim as u32, ..bytemuck::Zeroable::zeroed() };
    gpu.launch(&GATHER_ROWS, &p, &[table.buffer(), idx.buffer()], &[out.buffer()], gpu.groups_1d(n, 256));
    Ok(out)
}

/// Backward of [`gather_rows`]: `dtable[v] = Σ dy[r]` over the r with `indices[r] = v`.
pub fn gather_rows_backward(dy: &Tensor, indices: &[usize], table_rows: usize) -> anyhow::Result<Tensor> {
    let dim = dy.shape()[1];
    let mut starts = vec![0usize; table_rows + 1];
    for &i in indices {
        starts[i + 1] += 1;
    }
    for v in 0..table_rows {
        starts[v + 1] += starts[v];
    }
    let mut fill = starts.clone();
    let mut positions = vec![0usize; indices.len()];
    for (r, &i) in indices.iter().enumerate() {
        positions[fill[i]] = r;
        fill[i] += 1;
    }
    let gpu = dy.gpu();
    let (starts_t, positions_t) = (index_tensor(gpu, &starts)?, index_tensor(gpu, &positions)?);
    let out = Tensor::uninit(gpu, &[table_rows, dim])?;
    let n = table_rows * dim;
    let p = Params { n: n as u32, inner: dim as u32, ..bytemuck::Zeroable::zeroed() };
    gpu.launch(&SCATTER_ADD_ROWS, &p, &[dy.buffer(), starts_t.buffer(), positions_t.buffer()], &[out.buffer()], gpu.groups_1d(n, 256));
    Ok(out)
}

/// CPU reference of [`slice`].
pub fn slice_cpu(x: &HostTensor, axis: usize, start: usize, len: usize) -> anyhow::Result<HostTensor> {
    let (outer, extent, inner) = split_at_axis(&x.shape, axis)?;
    ensure!(start + len <= extent, "slice out of range");
    let mut shape = x.shape.clone();
    shape[axis] = len;
    let mut data = Vec::with_capacity(outer * len * inner);
    for o in 0..outer {
        data.extend_from_slice(&x.data[(o * extent + start) * inner..(o * extent + start + len) * inner]);
    }
    HostTensor::new(&shape, data)
}

/// CPU reference of [`concat`].
pub fn concat_cpu(parts: &[&HostTensor], axis: usize) -> anyhow::Result<HostTensor> {
    let first = parts.first().ok_or_else(|| anyhow::anyhow!("concat of no tensors"))?;
    let (outer, _, inner) = split_at_axis(&first.shape, axis)?;
    let mut shape = first.shape.clone();
    shape[axis] = parts.iter().map(|p| p.shape[axis]).sum();
    let mut data = Vec::with_capacity(numel(&shape));
    for o in 0..outer {
        for p in parts {
            let e = p.shape[axis];
            data.extend_from_slice(&p.data[o * e * inner..(o + 1) * e * inner]);
        }
    }
    HostTensor::new(&shape, data)
}

/// CPU reference of [`gather_rows`].
pub fn gather_rows_cpu(table: &HostTensor, indices: &[usize]) -> anyhow::Result<HostTensor> {
    let dim = table.shape[1];
    let mut data = Vec::with_capacity(indices.len() * dim);
    for &i in indices {
        ensure!(i < table.shape[0], "gather index {i} out of range");
        data.extend_from_slice(&table.data[i * dim..(i + 1) * dim]);
    }
    HostTensor::new(&[indices.len(), dim], data)
}
