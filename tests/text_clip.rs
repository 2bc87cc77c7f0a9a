//! The CLIP text encoder against `transformers` (the fixture made by
//! benches/peers/clip_text_parity.py: a tiny random CLIPModel, its own BPE vocabulary, token ids
//! and float64 embeddings), against a plain-Rust f64 reference, and on broken folders.

mod clip_support;
mod gpu_common;

use gpu_common::gpu;
use hoi_gpu::text::clip::config::ClipTextConfig;
use hoi_gpu::text::clip::{weights, ClipEncoder};
use hoi_gpu::text::{check_same_encoder, open_encoder, restore_encoder, TextEncoder};
use std::path::{Path, PathBuf};
use std::process::Command;

const FIXTURE: &str = "tests/fixtures/clip_tiny";

#[derive(serde::Deserialize)]
struct Expected {
    prompts: Vec<String>,
    tokens: Vec<Vec<u32>>,
    embeddings: Vec<Vec<f64>>,
}

fn expected() -> Expected {
    let text = std::fs::read_to_string(Path::new(FIXTURE).join("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// max |a - b| / max |b|: the error measure of the parity peer; infinite when any value is not
/// finite (a folded maximum would drop NaN).
fn rel_err(ours: &[f32], reference: &[f64]) -> f64 {
    assert_eq!(ours.len(), reference.len());
    if !ours.iter().all(|v| v.is_finite()) || !reference.iter().all(|v| v.is_finite()) {
        return f64::INFINITY;
    }
    let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    ours.iter().zip(reference).map(|(a, b)| (*a as f64 - b).abs()).fold(0.0, f64::max) / scale
}

/// A copy of the fixture folder to break.
fn fixture_copy() -> (tempfile::TempDir, PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("clip");
    std::fs::create_dir(&dir).unwrap();
    for f in ["config.json", "model.safetensors", "vocab.json", "merges.txt"] {
        std::fs::copy(Path::new(FIXTURE).join(f), dir.join(f)).unwrap();
    }
    (tmp, dir)
}

fn open_err(dir: &Path) -> String {
    format!("{:#}", ClipEncoder::open(dir.to_str().unwrap()).err().expect("opening should fail"))
}

#[test]
fn tokens_and_embeddings_match_transformers() {
    let want = expected();
    let mut enc = ClipEncoder::open(FIXTURE).unwrap();
    for (p, t) in want.prompts.iter().zip(&want.tokens) {
        assert_eq!(&enc.tokens(p), t, "tokens of {p:?}");
    }
    assert!(want.tokens.iter().any(|t| t.len() == 77), "the fixture has a prompt longer than the context");
    let got = enc.embed(gpu(), &want.prompts).unwrap();
    for ((p, g), w) in want.prompts.iter().zip(&got).zip(&want.embeddings) {
        let err = rel_err(g, w);
        assert!(err <= 1e-4, "embedding of {p:?}: relative error {err:.2e}");
    }
}

#[test]
fn gpu_model_matches_the_f64_reference_and_batching_changes_nothing() {
    let want = expected();
    let config = ClipTextConfig::from_folder(Path::new(FIXTURE)).unwrap();
    let w = weights::read_text_weights(Path::new(FIXTURE)).unwrap();
    let mut enc = ClipEncoder::open(FIXTURE).unwrap();
    let all = enc.embed(gpu(), &want.prompts).unwrap();
    for (i, (p, ids)) in want.prompts.iter().zip(&want.tokens).enumerate() {
        let pooled = ids.iter().position(|&t| t == *ids.last().unwrap()).unwrap();
        let reference: Vec<f64> = clip_support::text_features(&w, &config, ids, pooled).iter().map(|&v| v as f64).collect();
        assert!(rel_err(&all[i], &reference) <= 1e-4, "{p:?} against the CPU reference");
        // The same prompt alone (no padding, fresh encoder) gives the same numbers.
        let alone = ClipEncoder::open(FIXTURE).unwrap().embed(gpu(), std::slice::from_ref(p)).unwrap();
        assert!(rel_err(&alone[0], &all[i].iter().map(|&v| v as f64).collect::<Vec<_>>()) <= 1e-6, "{p:?} alone vs in a batch");
    }
}

#[test]
fn other_activations_and_text_only_config_layout() {
    let prompt = "push the large table".to_string();
    let quick = ClipEncoder::open(FIXTURE).unwrap().embed(gpu(), std::slice::from_ref(&prompt)).unwrap();
    for act in ["gelu_new", "gelu"] {
        let (_tmp, dir) = fixture_copy();
        let mut root: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap();
        let mut text = root["text_config"].take();
        text["hidden_act"] = act.into();
        text["projection_dim"] = root["projection_dim"].clone();
        std::fs::write(dir.join("config.json"), text.to_string()).unwrap();
        let config = ClipTextConfig::from_folder(&dir).unwrap();
        assert_eq!((config.hidden_act.as_str(), config.projection_dim), (act, 24));
        let w = weights::read_text_weights(&dir).unwrap();
        let mut enc = ClipEncoder::open(dir.to_str().unwrap()).unwrap();
        let ids = enc.tokens(&prompt);
        let got = enc.embed(gpu(), std::slice::from_ref(&prompt)).unwrap();
        let reference: Vec<f64> = clip_support::text_features(&w, &config, &ids, ids.len() - 1).iter().map(|&v| v as f64).collect();
        assert!(rel_err(&got[0], &reference) <= 1e-4, "{act}");
        assert!(rel_err(&got[0], &quick[0].iter().map(|&v| v as f64).collect::<Vec<_>>()) > 1e-3, "{act}: the activation matters");
    }
}

#[test]
fn half_precision_weights_load() {
    let (_tmp, dir) = fixture_copy();
    write_weights(&dir, &read_weights(&dir), safetensors::Dtype::BF16);
    let want = expected();
    let got = ClipEncoder::open(dir.to_str().unwrap()).unwrap().embed(gpu(), &want.prompts[..2]).unwrap();
    for (g, w) in got.iter().zip(&want.embeddings) {
        let err = rel_err(g, w);
        assert!(err < 0.1 && err > 1e-6, "bf16 weights: relative error {err} (rounded weights, so not exact)");
    }
}

/// (name, shape, values) of every tensor of a folder's F32 `model.safetensors`.
fn read_weights(dir: &Path) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let bytes = std::fs::read(dir.join("model.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(n, v)| (n, v.shape().to_vec(), v.data().chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect()))
        .collect()
}

/// Writes `model.safetensors` as F32 or BF16 (rounded to nearest even).
fn write_weights(dir: &Path, tensors: &[(String, Vec<usize>, Vec<f32>)], dtype: safetensors::Dtype) {
    let encode = |v: &[f32]| -> Vec<u8> {
        match dtype {
            safetensors::Dtype::BF16 => v.iter().flat_map(|x| bf16_bits(*x).to_le_bytes()).collect(),
            _ => bytemuck::cast_slice(v).to_vec(),
        }
    };
    let data: Vec<Vec<u8>> = tensors.iter().map(|(_, _, v)| encode(v)).collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .zip(&data)
        .map(|((n, s, _), d)| (n.clone(), safetensors::tensor::TensorView::new(dtype, s.clone(), d).unwrap()))
        .collect();
    std::fs::write(dir.join("model.safetensors"), safetensors::tensor::serialize(views, None).unwrap()).unwrap();
}

/// The bf16 nearest to a finite f32 (ties to even): its top 16 bits after rounding.
fn bf16_bits(x: f32) -> u16 {
    let b = x.to_bits();
    ((b + 0x7FFF + ((b >> 16) & 1)) >> 16) as u16
}

/// Rewrites a folder's weights (F32) with `edit` applied to the tensor list.
fn rewrite_weights(dir: &Path, edit: impl FnOnce(&mut Vec<(String, Vec<usize>, Vec<f32>)>)) {
    let mut tensors = read_weights(dir);
    edit(&mut tensors);
    write_weights(dir, &tensors, safetensors::Dtype::F32);
}

#[test]
fn missing_or_mismatched_weights_are_clear_errors() {
    let (_tmp, dir) = fixture_copy();
    rewrite_weights(&dir, |t| t.retain(|(n, _, _)| n != "text_model.encoder.layers.1.mlp.fc2.bias"));
    let err = open_err(&dir);
    assert!(err.contains("missing tensor text_model.encoder.layers.1.mlp.fc2.bias"), "{err}");

    let (_tmp, dir) = fixture_copy();
    rewrite_weights(&dir, |t| {
        let proj = t.iter_mut().find(|(n, _, _)| n == "text_projection.weight").unwrap();
        proj.1 = vec![12, 64];
    });
    let err = open_err(&dir);
    assert!(err.contains("text_projection.weight has shape [12, 64], config.json implies [24, 32]"), "{err}");

    let (_tmp, dir) = fixture_copy();
    let config = std::fs::read_to_string(dir.join("config.json")).unwrap().replace("\"num_hidden_layers\": 2", "\"num_hidden_layers\": 1");
    std::fs::write(dir.join("config.json"), config).unwrap();
    let err = open_err(&dir);
    assert!(err.contains("unexpected tensor text_model.encoder.layers.1."), "{err}");

    let (_tmp, dir) = fixture_copy();
    std::fs::write(dir.join("model.safetensors"), b"\x10\x00\x00\x00\x00\x00\x00\x00{not json}      ").unwrap();
    assert!(open_err(&dir).contains("not a safetensors file"));
    std::fs::remove_file(dir.join("model.safetensors")).unwrap();
    assert!(open_err(&dir).contains("model.safetensors"));

    let (_tmp, dir) = fixture_copy();
    std::fs::remove_file(dir.join("vocab.json")).unwrap();
    assert!(open_err(&dir).contains("vocab.json"));
    let err = open_err(&dir.join("nope"));
    assert!(err.contains("does not exist"), "{err}");

    let (_tmp, dir) = fixture_copy();
    let config = std::fs::read_to_string(dir.join("config.json")).unwrap().replace("\"vocab_size\": 640", "\"vocab_size\": 600");
    std::fs::write(dir.join("config.json"), config).unwrap();
    assert!(open_err(&dir).contains("vocabulary and model do not belong together"));
}

#[test]
fn text_encoder_interface_ids_cache_and_restore() {
    let spec = format!("clip:{FIXTURE}");
    let mut enc = open_encoder(&spec, &[]).unwrap();
    assert_eq!((enc.id(), enc.dim()), (spec.clone(), 24));
    let state: serde_json::Value = serde_json::from_str(&enc.state()).unwrap();
    assert_eq!(state["config"]["hidden_size"], 32);
    assert_eq!(state["weight_bytes"], std::fs::metadata(Path::new(FIXTURE).join("model.safetensors")).unwrap().len());
    let prompts: Vec<String> = ["lift the box", "push the chair", "lift the box"].map(String::from).to_vec();
    let e = enc.embed(gpu(), &prompts).unwrap();
    assert_eq!(e.len(), 3);
    assert_eq!(e[0], e[2]);
    assert_ne!(e[0], e[1]);
    assert_eq!(enc.embed(gpu(), &prompts[..1]).unwrap()[0], e[0], "cached");
    let mut again = restore_encoder(&enc.id(), &enc.state()).unwrap();
    assert_eq!(again.embed(gpu(), &prompts[1..2]).unwrap()[0], e[1]);
    assert!(check_same_encoder(&enc.id(), "builtin").is_err());
    // The same id over a changed folder is refused.
    let (_tmp, dir) = fixture_copy();
    let moved = format!("clip:{}", dir.display());
    let trained_state = open_encoder(&moved, &[]).unwrap().state();
    let config = std::fs::read_to_string(dir.join("config.json")).unwrap().replace("\"layer_norm_eps\": 1e-05", "\"layer_norm_eps\": 1e-06");
    std::fs::write(dir.join("config.json"), config).unwrap();
    let err = format!("{:#}", restore_encoder(&moved, &trained_state).err().expect("a changed folder is refused"));
    assert!(err.contains("has changed since the model was trained"), "{err}");
    assert!(open_encoder("clip:", &[]).is_err());
    assert!(format!("{:#}", open_encoder("clip:/no/such/folder", &[]).err().unwrap()).contains("does not exist"));
}

#[test]
fn text_embed_cli_prints_tokens_and_embeddings() {
    let want = expected();
    let bin = env!("CARGO_BIN_EXE_hoi-gpu");
    let out = Command::new(bin)
        .args(["text", "embed", "--clip", FIXTURE, "--json", "--text", &want.prompts[0], "--text", &want.prompts[3]])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 2);
    for (line, i) in lines.iter().zip([0, 3]) {
        let tokens: Vec<u32> = serde_json::from_value(line["tokens"].clone()).unwrap();
        let embedding: Vec<f32> = serde_json::from_value(line["embedding"].clone()).unwrap();
        assert_eq!(tokens, want.tokens[i]);
        assert!(rel_err(&embedding, &want.embeddings[i]) <= 1e-4);
    }
    let plain = Command::new(bin).args(["text", "embed", "--clip", FIXTURE, "--text", "lift the box"]).output().unwrap();
    let text = String::from_utf8(plain.stdout).unwrap();
    assert!(plain.status.success() && text.contains("tokens (") && text.contains("embedding (24 values"), "{text}");
    let bad = Command::new(bin).args(["text", "embed", "--clip", "/no/such/clip", "--text", "x"]).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("does not exist"));
}
