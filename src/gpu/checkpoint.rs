//! Checkpoints as safetensors files (f32, little endian: `safetensors.torch.load_file` reads them),
//! written atomically (temporary file + rename) and loaded with name, dtype and shape checks.
//! Every file we write carries a checksum of each tensor's bytes in its metadata
//! ([`CHECKSUM_KEY`]), so a flipped byte in the data, or a tensor added or removed after writing,
//! is an error on load rather than silently wrong weights. Files without it (written by other
//! tools) load unchecked.

use super::host::HostTensor;
use super::tensor::{numel, Tensor};
use anyhow::{bail, ensure, Context};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// Metadata key of the per-tensor checksums (a JSON object: tensor name → FNV-1a 64 hex digest of
/// its little-endian bytes). Added on save, verified and removed on load.
pub const CHECKSUM_KEY: &str = "hoi_gpu.tensor_fnv1a64";

/// FNV-1a, 64 bit: any change of a single byte changes the digest (each step is a bijection).
fn fnv1a64(bytes: &[u8]) -> String {
    let hash = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3));
    format!("{hash:016x}")
}

/// Checks the tensors parsed from `origin` against the checksums written with them.
fn verify_checksums(origin: &str, checksums: &str, tensors: &BTreeMap<String, HostTensor>) -> anyhow::Result<()> {
    let want: BTreeMap<String, String> =
        serde_json::from_str(checksums).with_context(|| format!("{origin}: unreadable tensor checksums in the metadata"))?;
    let missing: Vec<&str> = want.keys().filter(|n| !tensors.contains_key(*n)).map(String::as_str).collect();
    let extra: Vec<&str> = tensors.keys().filter(|n| !want.contains_key(*n)).map(String::as_str).collect();
    ensure!(missing.is_empty(), "{origin}: tensors {missing:?} were written but are missing from the file");
    ensure!(extra.is_empty(), "{origin}: tensors {extra:?} were added to the file after it was written");
    for (name, t) in tensors {
        ensure!(
            fnv1a64(bytemuck::cast_slice(&t.data)) == want[name],
            "{origin}: the data of tensor {name:?} does not match its checksum: the file is corrupt"
        );
    }
    Ok(())
}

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
        let checksums: BTreeMap<&str, String> = self.tensors.iter().map(|(n, t)| (n.as_str(), fnv1a64(bytemuck::cast_slice(&t.data)))).collect();
        let mut metadata: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        metadata.insert(CHECKSUM_KEY.to_string(), serde_json::to_string(&checksums)?);
        safetensors::tensor::serialize(views, Some(metadata)).context("serialising the checkpoint")
    }

    /// Writes the checkpoint atomically: a crash mid-write leaves the previous file intact.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let bytes = self.to_bytes()?;
        crate::atomic_file::write_atomic(path, &bytes).with_context(|| format!("writing checkpoint {}", path.display()))
    }

    /// Parses safetensors bytes; only f32 tensors are accepted; checksums are verified when present.
    pub fn from_bytes(bytes: &[u8], origin: &str) -> anyhow::Result<Checkpoint> {
        let parsed = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| anyhow::anyhow!("{origin} is not a valid safetensors file (truncated or corrupt?): {e}"))?;
        let (_, header) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| anyhow::anyhow!("{origin}: bad safetensors header: {e}"))?;
        let mut out = Checkpoint { tensors: BTreeMap::new(), metadata: header.metadata().clone().unwrap_or_default().into_iter().collect() };
        for (name, view) in parsed.tensors() {
            if view.dtype() != safetensors::Dtype::F32 {
                bail!("{origin}: tensor `{name}` is {:?}; hoi-gpu reads F32 tensors only (in PyTorch: tensor.float())", view.dtype());
            }
            let data: Vec<f32> = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
            out.tensors.insert(name, HostTensor::new(view.shape(), data)?);
        }
        if let Some(checksums) = out.metadata.remove(CHECKSUM_KEY) {
            verify_checksums(origin, &checksums, &out.tensors)?;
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
    /// shapes, and that the checkpoint holds no tensor beyond `named`, e.g. a deeper model's
    /// blocks), so a mismatch changes nothing; the error lists every problem found.
    pub fn load_into(&self, named: &[(&str, &Tensor)]) -> anyhow::Result<()> {
        let mut problems: Vec<String> = named.iter().filter_map(|(name, t)| self.get(name, t.shape()).err().map(|e| e.to_string())).collect();
        let wanted: std::collections::BTreeSet<&str> = named.iter().map(|(n, _)| *n).collect();
        problems.extend(self.tensors.keys().filter(|n| !wanted.contains(n.as_str())).map(|n| format!("checkpoint tensor {n:?} has no place in the model")));
        ensure!(problems.is_empty(), "checkpoint does not fit the model:\n  {}", problems.join("\n  "));
        for (name, t) in named {
            let src = self.get(name, t.shape())?;
            debug_assert_eq!(numel(&src.shape), t.numel());
            t.copy_from(&src.to_gpu(t.gpu())?)?;
        }
        Ok(())
    }
}
