//! `hoi-gpu parity dit-block`: clear errors on bad input files (these fail before any GPU work).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Shapes of a valid block input for B=2, T=3, D=8, H=16.
fn valid_shapes() -> Vec<(&'static str, Vec<usize>)> {
    let (b, t, d, h) = (2, 3, 8, 16);
    vec![
        ("x", vec![b, t, d]),
        ("c", vec![b, d]),
        ("gy", vec![b, t, d]),
        ("qkv.weight", vec![3 * d, d]),
        ("qkv.bias", vec![3 * d]),
        ("proj.weight", vec![d, d]),
        ("proj.bias", vec![d]),
        ("fc1.weight", vec![h, d]),
        ("fc1.bias", vec![h]),
        ("fc2.weight", vec![d, h]),
        ("fc2.bias", vec![d]),
        ("ada.weight", vec![6 * d, d]),
        ("ada.bias", vec![6 * d]),
    ]
}

/// Writes a safetensors file of small deterministic values with the given shapes and metadata.
fn write_input(path: &Path, shapes: &[(&str, Vec<usize>)], n_heads: Option<&str>) {
    let data: Vec<Vec<u8>> = shapes
        .iter()
        .map(|(_, s)| (0..s.iter().product::<usize>()).flat_map(|i| ((i % 7) as f32 * 0.1 - 0.3).to_le_bytes()).collect())
        .collect();
    let views: Vec<_> = shapes
        .iter()
        .zip(&data)
        .map(|((n, s), d)| (n.to_string(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), d).unwrap()))
        .collect();
    let meta = n_heads.map(|h| HashMap::from([("n_heads".to_string(), h.to_string())]));
    std::fs::write(path, safetensors::serialize(views, meta).unwrap()).unwrap();
}

/// Runs the parity command on `input`; returns (success, stderr, output path).
fn run_parity(dir: &Path, input: &Path) -> (bool, String, PathBuf) {
    let output = dir.join("OUT.safetensors");
    let out = Command::new(env!("CARGO_BIN_EXE_hoi-gpu"))
        .args(["parity", "dit-block", "--input"])
        .arg(input)
        .arg("--output")
        .arg(&output)
        .output()
        .expect("the hoi-gpu binary runs");
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned(), output)
}

fn expect_error(shapes: &[(&str, Vec<usize>)], n_heads: Option<&str>, needles: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("IN.safetensors");
    write_input(&input, shapes, n_heads);
    let (ok, stderr, output) = run_parity(dir.path(), &input);
    assert!(!ok, "bad input was accepted");
    for n in needles {
        assert!(stderr.contains(n), "error message lacks {n:?}: {stderr}");
    }
    assert!(!output.exists(), "no output may be written on error");
}

#[test]
fn missing_tensor_is_named() {
    let shapes: Vec<_> = valid_shapes().into_iter().filter(|(n, _)| *n != "ada.bias").collect();
    expect_error(&shapes, Some("2"), &["`ada.bias` is missing"]);
}

#[test]
fn wrong_shape_names_both_shapes() {
    let mut shapes = valid_shapes();
    shapes[3].1 = vec![24, 9];
    expect_error(&shapes, Some("2"), &["`qkv.weight`", "[24, 9]", "[24, 8]"]);
}

#[test]
fn missing_or_invalid_n_heads_is_explained() {
    expect_error(&valid_shapes(), None, &["`n_heads` is missing"]);
    expect_error(&valid_shapes(), Some("two"), &["`n_heads`", "\"two\"", "not a positive integer"]);
    expect_error(&valid_shapes(), Some("0"), &["not a positive integer"]);
}

#[test]
fn d_model_not_divisible_by_heads_is_rejected() {
    expect_error(&valid_shapes(), Some("3"), &["d_model 8", "not divisible by n_heads 3"]);
}

#[test]
fn unreadable_and_corrupt_files_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, stderr, _) = run_parity(dir.path(), &dir.path().join("absent.safetensors"));
    assert!(!ok && stderr.contains("cannot read parity input"), "{stderr}");
    let corrupt = dir.path().join("corrupt.safetensors");
    std::fs::write(&corrupt, b"\x10\x00\x00\x00\x00\x00\x00\x00{not json at all").unwrap();
    let (ok, stderr, _) = run_parity(dir.path(), &corrupt);
    assert!(!ok && stderr.contains("not a valid safetensors"), "{stderr}");
}
