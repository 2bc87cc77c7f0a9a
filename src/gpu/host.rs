//! `HostTensor`: the plain-Rust twin of `Tensor` that the CPU reference of every op works on.

use super::tensor::{numel, Tensor};
use anyhow::ensure;

/// Row-major f32 array in host memory.
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl HostTensor {
    pub fn new(shape: &[usize], data: Vec<f32>) -> anyhow::Result<HostTensor> {
        ensure!(data.len() == numel(shape), "{} values given for shape {shape:?}", data.len());
        Ok(HostTensor { shape: shape.to_vec(), data })
    }

    pub fn zeros(shape: &[usize]) -> HostTensor {
        HostTensor { shape: shape.to_vec(), data: vec![0.0; numel(shape)] }
    }

    /// Downloads a GPU tensor.
    pub fn from_gpu(t: &Tensor) -> anyhow::Result<HostTensor> {
        Ok(HostTensor { shape: t.shape().to_vec(), data: t.to_vec()? })
    }

    /// Uploads to the GPU.
    pub fn to_gpu(&self, gpu: &super::Gpu) -> anyhow::Result<Tensor> {
        Tensor::from_slice(gpu, &self.shape, &self.data)
    }

    pub fn numel(&self) -> usize {
        self.data.len()
    }

    /// Same data with a new shape of equal size.
    pub fn reshape(&self, shape: &[usize]) -> anyhow::Result<HostTensor> {
        HostTensor::new(shape, self.data.clone())
    }

    /// Element-wise map.
    pub fn map(&self, f: impl Fn(f32) -> f32) -> HostTensor {
        HostTensor { shape: self.shape.clone(), data: self.data.iter().map(|&x| f(x)).collect() }
    }
}
