//! Checkpoints: round trip through a safetensors file, and clear errors for corrupt, truncated,
//! mismatched and wrongly typed files.

mod gpu_common;
use gpu_common::{gpu, Rng};
use hoi_gpu::gpu::{Checkpoint, Tensor};
use std::collections::BTreeMap;

fn sample() -> (Tensor, Tensor) {
    let mut rng = Rng::new(30);
    let g = gpu();
    (rng.host(&[3, 4]).to_gpu(g).unwrap(), rng.host(&[5]).to_gpu(g).unwrap())
}

fn err_text(e: anyhow::Error) -> String {
    format!("{e:#}")
}

#[test]
fn round_trip_restores_values_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    let (w, b) = sample();
    let meta = BTreeMap::from([("step".to_string(), "42".to_string())]);
    Checkpoint::from_gpu(&[("layer.weight", &w), ("layer.bias", &b)], meta.clone()).unwrap().save(&path).unwrap();
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left behind");

    let ck = Checkpoint::load(&path).unwrap();
    assert_eq!(ck.metadata, meta);
    let (w2, b2) = (Tensor::zeros(gpu(), &[3, 4]).unwrap(), Tensor::zeros(gpu(), &[5]).unwrap());
    ck.load_into(&[("layer.weight", &w2), ("layer.bias", &b2)]).unwrap();
    assert_eq!(w2.to_vec().unwrap(), w.to_vec().unwrap());
    assert_eq!(b2.to_vec().unwrap(), b.to_vec().unwrap());

    // The file is plain safetensors: 8-byte header length, JSON header with F32 entries.
    let bytes = std::fs::read(&path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    assert_eq!(header["layer.weight"]["dtype"], "F32");
    assert_eq!(header["layer.weight"]["shape"], serde_json::json!([3, 4]));
    assert_eq!(header["__metadata__"]["step"], "42");
}

#[test]
fn corrupt_and_truncated_files_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    let (w, b) = sample();
    Checkpoint::from_gpu(&[("w", &w), ("b", &b)], BTreeMap::new()).unwrap().save(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();

    let truncated = dir.path().join("truncated.safetensors");
    std::fs::write(&truncated, &bytes[..bytes.len() - 7]).unwrap();
    let e = err_text(Checkpoint::load(&truncated).unwrap_err());
    assert!(e.contains("truncated.safetensors") && e.contains("not a valid safetensors file"), "{e}");

    let garbage = dir.path().join("garbage.safetensors");
    std::fs::write(&garbage, b"this is not a checkpoint at all").unwrap();
    let e = err_text(Checkpoint::load(&garbage).unwrap_err());
    assert!(e.contains("not a valid safetensors file"), "{e}");

    let e = err_text(Checkpoint::load(&dir.path().join("missing.safetensors")).unwrap_err());
    assert!(e.contains("cannot read checkpoint"), "{e}");
}

#[test]
fn mismatched_shapes_and_names_are_reported_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    let (w, b) = sample();
    Checkpoint::from_gpu(&[("w", &w), ("b", &b)], BTreeMap::new()).unwrap().save(&path).unwrap();
    let ck = Checkpoint::load(&path).unwrap();
    let wrong = Tensor::zeros(gpu(), &[4, 3]).unwrap();
    let fine = Tensor::zeros(gpu(), &[5]).unwrap();
    let e = err_text(ck.load_into(&[("b", &fine), ("w", &wrong), ("missing", &fine)]).unwrap_err());
    assert!(e.contains("\"w\"") && e.contains("[3, 4]") && e.contains("[4, 3]"), "names the tensor and both shapes: {e}");
    assert!(e.contains("no tensor \"missing\""), "{e}");
    assert_eq!(fine.to_vec().unwrap(), vec![0.0; 5], "nothing loaded when anything mismatches");
}

#[test]
fn non_f32_tensors_are_rejected_with_their_dtype() {
    let data = [0u8; 8];
    let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F16, vec![4], &data).unwrap();
    let bytes = safetensors::tensor::serialize([("half", view)], None).unwrap();
    let e = err_text(Checkpoint::from_bytes(&bytes, "half.safetensors").unwrap_err());
    assert!(e.contains("\"half\"") && e.contains("F16"), "{e}");
}
