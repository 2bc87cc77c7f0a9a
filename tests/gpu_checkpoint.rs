//! Checkpoints: round trip through a safetensors file; AdamW saved, loaded and continued equals
//! an uninterrupted run; clear errors for corrupt (a flipped data byte), truncated, mismatched
//! (missing or extra tensors, shapes) and wrongly typed files.

mod gpu_common;
use gpu_common::{gpu, Rng};
use hoi_gpu::gpu::checkpoint::CHECKSUM_KEY;
use hoi_gpu::gpu::{AdamW, AdamWConfig, Checkpoint, Tape, Tensor};
use std::collections::BTreeMap;
use std::path::Path;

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
    assert!(header["__metadata__"][CHECKSUM_KEY].is_string(), "checksums are written");
}

/// The safetensors data section of a file: (offset of the first data byte, header JSON).
fn data_section(bytes: &[u8]) -> (usize, serde_json::Value) {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    (8 + n, serde_json::from_slice(&bytes[8..8 + n]).unwrap())
}

#[test]
fn a_flipped_data_byte_is_detected_and_names_the_tensor() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.safetensors");
    let (w, b) = sample();
    Checkpoint::from_gpu(&[("w", &w), ("b", &b)], BTreeMap::new()).unwrap().save(&path).unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    let (start, header) = data_section(&bytes);
    let w_start = header["w"]["data_offsets"][0].as_u64().unwrap() as usize;
    // One bit of one byte of w's data: still a valid safetensors file, with a slightly wrong value.
    bytes[start + w_start + 6] ^= 0x01;
    std::fs::write(&path, &bytes).unwrap();
    let e = err_text(Checkpoint::load(&path).unwrap_err());
    assert!(e.contains("\"w\"") && e.contains("checksum") && e.contains("corrupt"), "{e}");
}

/// Re-serialises `path` with `edit` applied to its tensors, keeping its metadata (checksums too).
fn rewrite_tensors(path: &Path, edit: impl FnOnce(&mut BTreeMap<String, (Vec<usize>, Vec<u8>)>)) {
    let bytes = std::fs::read(path).unwrap();
    let parsed = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut tensors: BTreeMap<String, (Vec<usize>, Vec<u8>)> =
        parsed.tensors().into_iter().map(|(n, v)| (n, (v.shape().to_vec(), v.data().to_vec()))).collect();
    edit(&mut tensors);
    let views: Vec<_> = tensors
        .iter()
        .map(|(n, (shape, data))| (n.clone(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), data).unwrap()))
        .collect();
    let metadata: std::collections::HashMap<String, String> = meta.metadata().clone().unwrap_or_default();
    std::fs::write(path, safetensors::serialize(views, Some(metadata)).unwrap()).unwrap();
}

#[test]
fn tensors_added_or_removed_after_writing_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (w, b) = sample();
    let original = Checkpoint::from_gpu(&[("w", &w), ("b", &b)], BTreeMap::new()).unwrap();
    let extra = dir.path().join("extra.safetensors");
    original.save(&extra).unwrap();
    rewrite_tensors(&extra, |t| {
        t.insert("intruder".into(), (vec![2], vec![0; 8]));
    });
    let e = err_text(Checkpoint::load(&extra).unwrap_err());
    assert!(e.contains("intruder") && e.contains("added"), "{e}");

    let missing = dir.path().join("missing.safetensors");
    original.save(&missing).unwrap();
    rewrite_tensors(&missing, |t| {
        t.remove("b");
    });
    let e = err_text(Checkpoint::load(&missing).unwrap_err());
    assert!(e.contains("\"b\"") && e.contains("missing"), "{e}");

    // A file from another tool (no checksums) loads: safetensors.torch.save_file writes those.
    let foreign = dir.path().join("foreign.safetensors");
    let data = [0u8; 8];
    let view = safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![2], &data).unwrap();
    std::fs::write(&foreign, safetensors::tensor::serialize([("x", view)], None).unwrap()).unwrap();
    assert_eq!(Checkpoint::load(&foreign).unwrap().tensors["x"].data, vec![0.0, 0.0]);
}

#[test]
fn loading_into_a_model_without_a_checkpoint_tensor_is_an_error() {
    // E.g. a depth-5 checkpoint into a depth-4 model: every wanted tensor is there, one is left over.
    let (w, b) = sample();
    let ck = Checkpoint::from_gpu(&[("w", &w), ("b", &b), ("blocks.4.w", &w)], BTreeMap::new()).unwrap();
    let (w2, b2) = (Tensor::zeros(gpu(), &[3, 4]).unwrap(), Tensor::zeros(gpu(), &[5]).unwrap());
    let e = err_text(ck.load_into(&[("w", &w2), ("b", &b2)]).unwrap_err());
    assert!(e.contains("\"blocks.4.w\"") && e.contains("no place in the model"), "{e}");
    assert_eq!(w2.to_vec().unwrap(), vec![0.0; 12], "nothing loaded");
}

const RESUME_STEPS: usize = 6;

/// A linear layer (w [3, 4], b [3]) fitted by MSE with AdamW (clipping, no decay on b).
struct Fit {
    params: Vec<Tensor>,
    opt: AdamW,
    x: Tensor,
    y: Tensor,
}

impl Fit {
    fn new(params: Vec<Tensor>) -> Fit {
        let mut rng = Rng::new(31);
        let (x, y) = (rng.host(&[8, 4]).to_gpu(gpu()).unwrap(), rng.host(&[8, 3]).to_gpu(gpu()).unwrap());
        let cfg = AdamWConfig { lr: 0.05, weight_decay: 0.1, ..AdamWConfig::default() };
        let mut opt = AdamW::new(cfg, &params.iter().collect::<Vec<_>>()).unwrap();
        opt.exclude_from_weight_decay(1);
        Fit { params, opt, x, y }
    }

    fn step(&mut self) {
        let mut tape = Tape::new();
        let (w, b) = (tape.param(&self.params[0]), tape.param(&self.params[1]));
        let x = tape.constant(&self.x);
        let h = tape.matmul(&x, &w, false, true).unwrap();
        let h = tape.add(&h, &b).unwrap();
        let target = tape.constant(&self.y);
        let loss = tape.mse(&h, &target).unwrap();
        let grads = tape.backward(&loss).unwrap();
        let g = [grads.get(&w).unwrap(), grads.get(&b).unwrap()];
        self.opt.step(&self.params.iter().collect::<Vec<_>>(), &g, Some(0.5)).unwrap();
    }

    fn values(&self) -> Vec<Vec<f32>> {
        self.params.iter().map(|p| p.to_vec().unwrap()).collect()
    }
}

fn initial_params() -> Vec<Tensor> {
    let mut rng = Rng::new(32);
    vec![rng.host(&[3, 4]).to_gpu(gpu()).unwrap(), rng.host(&[3]).to_gpu(gpu()).unwrap()]
}

fn save_fit(fit: &Fit, path: &Path) {
    let (step, moments) = fit.opt.state();
    let names = ["w", "b"];
    let mut named: Vec<(String, &Tensor)> = Vec::new();
    for (i, (m, v)) in moments.iter().enumerate() {
        named.extend([(format!("param.{}", names[i]), &fit.params[i]), (format!("adam_m.{}", names[i]), m), (format!("adam_v.{}", names[i]), v)]);
    }
    let named: Vec<(&str, &Tensor)> = named.iter().map(|(n, t)| (n.as_str(), *t)).collect();
    Checkpoint::from_gpu(&named, BTreeMap::from([("step".to_string(), step.to_string())])).unwrap().save(path).unwrap();
}

/// A fresh process's view: zero tensors and a new optimiser, filled from the file.
fn load_fit(path: &Path) -> Fit {
    let ck = Checkpoint::load(path).unwrap();
    let zeros = |shape: &[usize]| Tensor::zeros(gpu(), shape).unwrap();
    let mut fit = Fit::new(vec![zeros(&[3, 4]), zeros(&[3])]);
    let moments: Vec<(Tensor, Tensor)> = fit.params.iter().map(|p| (zeros(p.shape()), zeros(p.shape()))).collect();
    let names = ["w", "b"];
    let owned: Vec<(String, &Tensor)> = (0..2)
        .flat_map(|i| [(format!("param.{}", names[i]), &fit.params[i]), (format!("adam_m.{}", names[i]), &moments[i].0), (format!("adam_v.{}", names[i]), &moments[i].1)])
        .collect();
    ck.load_into(&owned.iter().map(|(n, t)| (n.as_str(), *t)).collect::<Vec<_>>()).unwrap();
    fit.opt.load_state(ck.metadata["step"].parse().unwrap(), &moments).unwrap();
    fit
}

#[test]
fn adamw_saved_loaded_and_continued_equals_an_uninterrupted_run() {
    let mut straight = Fit::new(initial_params());
    for _ in 0..RESUME_STEPS {
        straight.step();
    }

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.safetensors");
    let mut first = Fit::new(initial_params());
    for _ in 0..RESUME_STEPS / 2 {
        first.step();
    }
    save_fit(&first, &path);
    drop(first);
    let mut resumed = load_fit(&path);
    assert_eq!(resumed.opt.steps(), (RESUME_STEPS / 2) as u64);
    for _ in 0..RESUME_STEPS / 2 {
        resumed.step();
    }
    assert_eq!(resumed.values(), straight.values(), "resumed run differs from the uninterrupted one");

    // The comparison can fail: continuing from the saved weights with fresh moments (step 0)
    // ends elsewhere.
    let ck = Checkpoint::load(&path).unwrap();
    let mut weights_only = Fit::new(vec![ck.tensors["param.w"].to_gpu(gpu()).unwrap(), ck.tensors["param.b"].to_gpu(gpu()).unwrap()]);
    for _ in 0..RESUME_STEPS / 2 {
        weights_only.step();
    }
    assert_ne!(weights_only.values(), straight.values(), "moments and step count matter");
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
    assert!(e.contains("`half` is F16") && e.contains("tensor.float()"), "{e}");
}
