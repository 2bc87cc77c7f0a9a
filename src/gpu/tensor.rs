//! `Tensor`: a row-major f32 array in a pooled GPU buffer. Clones share the buffer (in-place ops
//! such as the optimiser step are seen by every clone); `reshape` is free.

use super::device::Gpu;
use super::pool::{size_class, STORAGE_USAGE};
use anyhow::{bail, ensure, Context};
use std::sync::{Arc, Mutex};

/// A pooled buffer; returns itself to the pool when the last tensor using it is dropped.
pub(crate) struct Storage {
    buffer: Option<wgpu::Buffer>,
    pool: Arc<Mutex<super::pool::BufferPool>>,
}

impl Drop for Storage {
    fn drop(&mut self) {
        if let (Some(b), Ok(mut pool)) = (self.buffer.take(), self.pool.lock()) {
            pool.give_back(b);
        }
    }
}

/// f32 tensor on the GPU.
#[derive(Clone)]
pub struct Tensor {
    gpu: Gpu,
    storage: Arc<Storage>,
    shape: Vec<usize>,
}

impl std::fmt::Debug for Tensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Tensor{:?}", self.shape)
    }
}

/// Number of elements of a shape (1 for a scalar shape `[]`).
pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

impl Tensor {
    /// A tensor with unspecified contents (an op output that the op fully overwrites).
    pub(crate) fn uninit(gpu: &Gpu, shape: &[usize]) -> anyhow::Result<Tensor> {
        let bytes = (numel(shape) as u64) * 4;
        let max = gpu.inner.limits.max_storage_buffer_binding_size;
        ensure!(
            bytes <= max,
            "tensor of shape {shape:?} needs {bytes} bytes, more than this adapter's largest storage binding ({max} bytes); use a smaller batch"
        );
        let class = size_class(bytes);
        let pooled = gpu.pool().take(class);
        let buffer = pooled.unwrap_or_else(|| {
            gpu.inner.device.create_buffer(&wgpu::BufferDescriptor { label: None, size: class, usage: STORAGE_USAGE, mapped_at_creation: false })
        });
        Ok(Tensor::wrap(gpu, buffer, shape))
    }

    fn wrap(gpu: &Gpu, buffer: wgpu::Buffer, shape: &[usize]) -> Tensor {
        let storage = Arc::new(Storage { buffer: Some(buffer), pool: gpu.inner.pool.clone() });
        Tensor { gpu: gpu.clone(), storage, shape: shape.to_vec() }
    }

    /// Uploads `data` (row-major, `numel(shape)` values) into a fresh buffer.
    pub fn from_slice(gpu: &Gpu, shape: &[usize], data: &[f32]) -> anyhow::Result<Tensor> {
        ensure!(data.len() == numel(shape), "{} values given for a tensor of shape {shape:?} ({} values)", data.len(), numel(shape));
        let bytes = (data.len() as u64) * 4;
        let max = gpu.inner.limits.max_storage_buffer_binding_size;
        ensure!(bytes <= max, "tensor of shape {shape:?} ({bytes} bytes) exceeds the adapter's storage binding limit ({max} bytes)");
        // A fresh mapped buffer, never a pooled one: a pooled buffer may still be read by pending
        // commands, and write_buffer would land before them.
        let buffer = gpu.inner.device.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: size_class(bytes),
            usage: STORAGE_USAGE,
            mapped_at_creation: true,
        });
        {
            let mut view = buffer.get_mapped_range_mut(..).context("mapping a new upload buffer")?;
            view.slice(..bytes as usize).copy_from_slice(bytemuck::cast_slice(data));
        }
        buffer.unmap();
        Ok(Tensor::wrap(gpu, buffer, shape))
    }

    /// A tensor of zeros.
    pub fn zeros(gpu: &Gpu, shape: &[usize]) -> anyhow::Result<Tensor> {
        let t = Tensor::uninit(gpu, shape)?;
        t.fill_zero();
        Ok(t)
    }

    /// A tensor with every element equal to `value`.
    pub fn full(gpu: &Gpu, shape: &[usize], value: f32) -> anyhow::Result<Tensor> {
        Tensor::from_slice(gpu, shape, &vec![value; numel(shape)])
    }

    /// Sets every element to 0 in place (recorded into the pending encoder).
    pub fn fill_zero(&self) {
        let mut rec = self.gpu.recorder();
        rec.clear(&self.gpu.inner.device, self.buffer(), self.bytes());
    }

    /// Copies `src` (same number of elements) into this tensor in place.
    pub fn copy_from(&self, src: &Tensor) -> anyhow::Result<()> {
        ensure!(self.numel() == src.numel(), "cannot copy a {:?} tensor into a {:?} tensor", src.shape, self.shape);
        let mut rec = self.gpu.recorder();
        rec.copy(&self.gpu.inner.device, src.buffer(), 0, self.buffer(), 0, self.bytes());
        Ok(())
    }

    /// A new tensor with its own buffer holding the same values.
    pub fn duplicate(&self) -> anyhow::Result<Tensor> {
        let t = Tensor::uninit(&self.gpu, &self.shape)?;
        t.copy_from(self)?;
        Ok(t)
    }

    /// Downloads the values (submits pending work and waits).
    pub fn to_vec(&self) -> anyhow::Result<Vec<f32>> {
        Ok(Tensor::read_many(&[self])?.pop().unwrap_or_default())
    }

    /// Downloads several tensors with one submit and one wait.
    pub fn read_many(tensors: &[&Tensor]) -> anyhow::Result<Vec<Vec<f32>>> {
        let Some(first) = tensors.first() else { return Ok(Vec::new()) };
        let gpu = first.gpu.clone();
        let mut offsets = Vec::with_capacity(tensors.len());
        let mut total = 0u64;
        for t in tensors {
            offsets.push(total);
            total += t.bytes();
        }
        if total == 0 {
            return Ok(tensors.iter().map(|_| Vec::new()).collect());
        }
        let device = &gpu.inner.device;
        let staging = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("hoi-gpu readback"),
            size: total,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        {
            let mut rec = gpu.recorder();
            for (t, &off) in tensors.iter().zip(&offsets) {
                rec.copy(device, t.buffer(), 0, &staging, off, t.bytes());
            }
            rec.submit(&gpu.inner.queue);
        }
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        gpu.wait()?;
        rx.recv().context("readback callback never ran")?.context("mapping the readback buffer failed")?;
        let view = staging.get_mapped_range(..).context("reading the mapped readback buffer")?;
        let all: &[f32] = bytemuck::cast_slice(&view);
        let out = tensors.iter().zip(&offsets).map(|(t, &off)| all[(off / 4) as usize..(off / 4) as usize + t.numel()].to_vec()).collect();
        drop(view);
        staging.unmap();
        Ok(out)
    }

    /// The single value of a one-element tensor (e.g. a loss).
    pub fn to_scalar(&self) -> anyhow::Result<f32> {
        ensure!(self.numel() == 1, "to_scalar on a tensor of shape {:?}", self.shape);
        Ok(self.to_vec()?[0])
    }

    /// Same data, new shape with the same number of elements.
    pub fn reshape(&self, shape: &[usize]) -> anyhow::Result<Tensor> {
        if numel(shape) != self.numel() {
            bail!("cannot reshape {:?} ({} values) to {shape:?} ({} values)", self.shape, self.numel(), numel(shape));
        }
        Ok(Tensor { gpu: self.gpu.clone(), storage: self.storage.clone(), shape: shape.to_vec() })
    }

    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    pub fn numel(&self) -> usize {
        numel(&self.shape)
    }

    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// True when both tensors use the same buffer.
    pub fn same_storage(&self, other: &Tensor) -> bool {
        Arc::ptr_eq(&self.storage, &other.storage)
    }

    pub(crate) fn buffer(&self) -> &wgpu::Buffer {
        self.storage.buffer.as_ref().expect("storage buffer is only taken on drop")
    }

    fn bytes(&self) -> u64 {
        self.numel() as u64 * 4
    }
}
