//! The text tower's tensors from a CLIP folder's `model.safetensors` (or the shards listed in
//! `model.safetensors.index.json`): `text_model.*` and `text_projection.weight`, in F32, F16 or
//! BF16 (converted to f32). The vision tower, `logit_scale` and the `position_ids` buffer are
//! skipped without being converted.

use crate::gpu::HostTensor;
use anyhow::{bail, Context, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Name prefix of the text transformer's tensors.
pub const TEXT_PREFIX: &str = "text_model.";
/// The projection from the end token's features to the embedding.
pub const PROJECTION: &str = "text_projection.weight";
/// A buffer some exports carry (integer position indices), not a weight.
const POSITION_IDS: &str = "text_model.embeddings.position_ids";

/// Whether a tensor of the checkpoint belongs to the text tower.
fn is_text_weight(name: &str) -> bool {
    (name.starts_with(TEXT_PREFIX) || name == PROJECTION) && name != POSITION_IDS
}

/// The safetensors files of a folder: the shards of `model.safetensors.index.json`, else
/// `model.safetensors`.
pub fn weight_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let index = dir.join("model.safetensors.index.json");
    if index.exists() {
        let text = std::fs::read_to_string(&index).with_context(|| format!("cannot read {}", index.display()))?;
        let parsed: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{} is not JSON", index.display()))?;
        let map = parsed.get("weight_map").and_then(|m| m.as_object()).with_context(|| format!("{} has no weight_map", index.display()))?;
        let shards: BTreeSet<&str> = map.iter().filter(|(name, _)| is_text_weight(name)).filter_map(|(_, f)| f.as_str()).collect();
        return Ok(shards.into_iter().map(|f| dir.join(f)).collect());
    }
    let single = dir.join("model.safetensors");
    if !single.exists() && dir.join("pytorch_model.bin").exists() {
        bail!(
            "{} has pytorch_model.bin but no model.safetensors; convert it once in Python: \
             CLIPModel.from_pretrained(DIR).save_pretrained(DIR, safe_serialization=True)",
            dir.display()
        );
    }
    Ok(vec![single])
}

/// Reads the text tower's tensors of every weight file, as f32.
pub fn read_text_weights(dir: &Path) -> Result<BTreeMap<String, HostTensor>> {
    let mut out = BTreeMap::new();
    for file in weight_files(dir)? {
        let bytes = std::fs::read(&file).with_context(|| format!("cannot read CLIP weights {}", file.display()))?;
        read_from_bytes(&bytes, &file.display().to_string(), &mut out)?;
    }
    Ok(out)
}

/// Shapes of the text tower's tensors in one safetensors file, from its header alone (the
/// 8-byte little-endian header length, then the JSON header).
pub fn header_shapes(file: &Path) -> Result<BTreeMap<String, Vec<usize>>> {
    use std::io::Read;
    let context = || format!("cannot read the safetensors header of {}", file.display());
    let mut f = std::fs::File::open(file).with_context(|| format!("cannot open CLIP weights {}", file.display()))?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len).with_context(context)?;
    let len = u64::from_le_bytes(len);
    let file_len = f.metadata().with_context(context)?.len();
    if len > file_len.saturating_sub(8) || len > 100 << 20 {
        bail!("{} is not a safetensors file (header length {len} does not fit the file)", file.display());
    }
    let mut header = vec![0u8; len as usize];
    f.read_exact(&mut header).with_context(context)?;
    let entries: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(&header).with_context(|| format!("{} is not a safetensors file (bad JSON header)", file.display()))?;
    let mut shapes = BTreeMap::new();
    for (name, entry) in entries.into_iter().filter(|(n, _)| is_text_weight(n)) {
        let shape = entry
            .get("shape")
            .and_then(|s| serde_json::from_value::<Vec<usize>>(s.clone()).ok())
            .with_context(|| format!("{}: tensor {name:?} has no valid shape in the header", file.display()))?;
        shapes.insert(name, shape);
    }
    Ok(shapes)
}

/// Adds the text tower's tensors of one safetensors buffer to `out`.
pub fn read_from_bytes(bytes: &[u8], origin: &str, out: &mut BTreeMap<String, HostTensor>) -> Result<()> {
    let parsed = safetensors::SafeTensors::deserialize(bytes)
        .map_err(|e| anyhow::anyhow!("{origin} is not a valid safetensors file (truncated or corrupt?): {e}"))?;
    for (name, view) in parsed.tensors() {
        if !is_text_weight(&name) {
            continue;
        }
        let data = to_f32(view.dtype(), view.data()).with_context(|| format!("{origin}: tensor {name:?}"))?;
        let tensor = HostTensor::new(view.shape(), data).with_context(|| format!("{origin}: tensor {name:?}"))?;
        if out.insert(name.clone(), tensor).is_some() {
            bail!("{origin}: tensor {name:?} appears in more than one weight file");
        }
    }
    Ok(())
}

/// Little-endian F32, F16 or BF16 bytes as f32 values.
fn to_f32(dtype: safetensors::Dtype, data: &[u8]) -> Result<Vec<f32>> {
    use safetensors::Dtype;
    Ok(match dtype {
        Dtype::F32 => data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect(),
        Dtype::F16 => data.chunks_exact(2).map(|b| f16_to_f32(u16::from_le_bytes([b[0], b[1]]))).collect(),
        Dtype::BF16 => data.chunks_exact(2).map(|b| f32::from_bits((u16::from_le_bytes([b[0], b[1]]) as u32) << 16)).collect(),
        other => bail!("has dtype {other:?}; CLIP weights must be F32, F16 or BF16"),
    })
}

/// IEEE half precision to single precision (exact: every f16 is an f32).
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = if h & 0x8000 != 0 { -1.0f32 } else { 1.0 };
    let exponent = ((h >> 10) & 0x1F) as i32;
    let mantissa = (h & 0x3FF) as f32;
    match exponent {
        0 => sign * mantissa * 2f32.powi(-24),
        31 if mantissa == 0.0 => sign * f32::INFINITY,
        31 => f32::NAN,
        e => sign * (1.0 + mantissa / 1024.0) * 2f32.powi(e - 15),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_precision_values_convert_exactly() {
        assert_eq!(f16_to_f32(0x3C00), 1.0);
        assert_eq!(f16_to_f32(0xC000), -2.0);
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
        assert_eq!(f16_to_f32(0x0001), 2f32.powi(-24), "smallest subnormal");
        assert_eq!(f16_to_f32(0x7BFF), 65504.0, "largest finite");
        assert_eq!(f16_to_f32(0xFC00), f32::NEG_INFINITY);
        assert!(f16_to_f32(0x7E00).is_nan());
    }

    #[test]
    fn keeps_the_text_tower_in_any_float_dtype() {
        use safetensors::tensor::TensorView;
        use safetensors::Dtype;
        let f32s: Vec<u8> = [1.5f32, -2.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        let f16s: Vec<u8> = [0x3C00u16, 0xC000].iter().flat_map(|v| v.to_le_bytes()).collect();
        let bf16s: Vec<u8> = [0x3FC0u16, 0x4000].iter().flat_map(|v| v.to_le_bytes()).collect();
        let ids: Vec<u8> = [0i64, 1].iter().flat_map(|v| v.to_le_bytes()).collect();
        let views = vec![
            ("text_model.a", TensorView::new(Dtype::F32, vec![2], &f32s).unwrap()),
            ("text_model.b", TensorView::new(Dtype::F16, vec![1, 2], &f16s).unwrap()),
            ("text_projection.weight", TensorView::new(Dtype::BF16, vec![2], &bf16s).unwrap()),
            ("text_model.embeddings.position_ids", TensorView::new(Dtype::I64, vec![2], &ids).unwrap()),
            ("vision_model.x", TensorView::new(Dtype::I64, vec![2], &ids).unwrap()),
        ];
        let bytes = safetensors::tensor::serialize(views, None).unwrap();
        let mut out = BTreeMap::new();
        read_from_bytes(&bytes, "test", &mut out).unwrap();
        assert_eq!(out.keys().collect::<Vec<_>>(), ["text_model.a", "text_model.b", "text_projection.weight"]);
        assert_eq!(out["text_model.a"].data, [1.5, -2.0]);
        assert_eq!(out["text_model.b"].shape, [1, 2]);
        assert_eq!(out["text_model.b"].data, [1.0, -2.0]);
        assert_eq!(out["text_projection.weight"].data, [1.5, 2.0]);
        let bad = safetensors::tensor::serialize(vec![("text_model.c", TensorView::new(Dtype::I64, vec![2], &ids).unwrap())], None).unwrap();
        let err = format!("{:#}", read_from_bytes(&bad, "bad.safetensors", &mut BTreeMap::new()).unwrap_err());
        assert!(err.contains("text_model.c") && err.contains("I64"), "{err}");
        assert!(read_from_bytes(b"not a file", "junk", &mut BTreeMap::new()).is_err());
    }
}
