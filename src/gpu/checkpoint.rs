//! Checkpoints as safetensors files (f32, little endian: `safetensors.torch.load_file` reads them),
//! written atomically (temporary file + rename) and loaded with name, dtype and shape checks.

use super::host::HostTensor;
use super::tensor::{numel, Tensor};
use anyhow::{bail, ensure, Context};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Tensors and string metadata of a checkpoint, in host memory.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Checkpoint {
    pub tensors: BTreeMap<String, HostTensor>,
    pub metadata: BTreeMap<String, String>,
}

impl Checkpoint {
    /// Downloads `named` GPU tensors (one submit for all of them).
    pub fn from_gpu(named: &[(&str, &Tensor)], metadata: BTreeMap<String, String>) -> anyhow::Result<Checkpoint> {
        let tensors: Vec<&Tensor> = named.iter().map(|(_, t)| *t).collect();
        let values = Tensor::read_many(&tensors)?;
        let mut out = Checkpoint { tensors: BTreeMap::new(), metadata };
        for ((name, t), data) in named.iter().zip(values) {
            ensure!(out.tensors.insert(name.to_string(), HostTensor::new(t.shape(), data)?).is_none(), "tensor name {name:?} used twice");
        }
        Ok(out)
    }

    /// Serialises to safetensors bytes.
    pub fn to_bytes(&self) -> anyhow::Result<Vec<u8>> {
        let views = self
            .tensors
            .iter()
            .map(|(name, t)| {
                let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, t.shape.clone(), bytemuck::cast_slice(&t.data))
                    .with_context(|| format!("tensor {name}"))?;
                Ok((name.clone(), view))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let metadata: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        safetensors::tensor::serialize(views, Some(metadata)).context("serialising the checkpoint")
    }

    /// Writes the checkpoint atomically: a crash mid-write leaves the previous file intact.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let bytes = self.to_bytes()?;
        crate::atomic_file::write_atomic(path, &bytes).with_context(|| format!("writing checkpoint {}", path.display()))
    }

    /// Parses safetensors bytes; only f32 tensors are accepted.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> anyhow::Result<Checkpoint> {
        let parsed = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| anyhow::anyhow!("{origin} is not a valid safetensors file (truncated or corrupt?): {e}"))?;
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| anyhow::anyhow!("{origin}: bad safetensors header: {e}"))?;
        let mut out = Checkpoint { tensors: BTreeMap::new(), metadata: header.metadata().clone().unwrap_or_default().into_iter().collect() };
        for (name, view) in parsed.tensors() {
            if view.dtype() != safetensors::Dtype::F32 {
                bail!("{origin}: tensor {name:?} has dtype {:?}; hoi-gpu checkpoints hold F32 tensors only (convert with tensor.float())", view.dtype());
            }
            let data: Vec<f32> = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            out.tensors.insert(name, HostTensor::new(view.shape(), data)?);
        }
        Ok(out)
    }

    /// Reads and parses a checkpoint file.
    pub fn load(path: &Path) -> anyhow::Result<Checkpoint> {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read checkpoint {}", path.display()))?;
        Checkpoint::from_bytes(&bytes, &path.display().to_string())
    }

    /// The tensor `name`, checked to have `shape`.
    pub fn get(&self, name: &str, shape: &[usize]) -> anyhow::Result<&HostTensor> {
        let t = self.tensors.get(name).with_context(|| {
            let names: Vec<&str> = self.tensors.keys().map(String::as_str).collect();
            format!("checkpoint has no tensor {name:?} (it has: {})", names.join(", "))
        })?;
        ensure!(t.shape == shape, "checkpoint tensor {name:?} has shape {:?} but the model expects {shape:?}", t.shape);
        Ok(t)
    }

    /// Copies every named tensor into the given GPU tensors after checking all of them (names and
    /// shapes), so a mismatch changes nothing; the error lists every problem found.
    pub fn load_into(&self, named: &[(&str, &Tensor)]) -> anyhow::Result<()> {
        let problems: Vec<String> = named.iter().filter_map(|(name, t)| self.get(name, t.shape()).err().map(|e| e.to_string())).collect();
        ensure!(problems.is_empty(), "checkpoint does not fit the model:\n  {}", problems.join("\n  "));
        for (name, t) in named {
            let src = self.get(name, t.shape())?;
            debug_assert_eq!(numel(&src.shape), t.numel());
            t.copy_from(&src.to_gpu(t.gpu())?)?;
        }
        Ok(())
    }
}
