//! `hoi-gpu parity dit-block`: a round trip on a tiny block checked against the f64 reference,
//! and clear errors on bad input files (these fail before any GPU work).

mod common;

use common::dit_reference::{assert_matches_reference, Dims, Problem};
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

#[test]
fn round_trip_matches_the_reference() {
    let p = Problem::random(Dims { batch: 2, tokens: 4, d: 12, hidden: 20, heads: 3 }, 40);
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("IN.safetensors");
    let tensors = p.tensors();
    let bytes: Vec<Vec<u8>> = tensors.iter().map(|(_, _, v)| v.iter().flat_map(|&x| (x as f32).to_le_bytes()).collect()).collect();
    let views: Vec<_> = tensors
        .iter()
        .zip(&bytes)
        .map(|((n, s, _), b)| (n.clone(), safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b).unwrap()))
        .collect();
    let meta = HashMap::from([("n_heads".to_string(), "3".to_string())]);
    std::fs::write(&input, safetensors::serialize(views, Some(meta)).unwrap()).unwrap();

    let (ok, stderr, output) = run_parity(dir.path(), &input);
    assert!(ok, "parity failed: {stderr}");
    let out_bytes = std::fs::read(&output).unwrap();
    let out = safetensors::SafeTensors::deserialize(&out_bytes).unwrap();
    let expected = p.expected();
    let mut names = out.names();
    names.sort();
    let mut want: Vec<&str> = expected.keys().map(String::as_str).collect();
    want.sort();
    assert_eq!(names, want, "output tensors");
    for (name, reference) in &expected {
        let view = out.tensor(name).unwrap();
        let got: Vec<f64> = view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64).collect();
        assert_matches_reference(name, &got, reference);
    }
    let shape = out.tensor("grad.qkv.weight").unwrap().shape().to_vec();
    assert_eq!(shape, vec![36, 12]);
}

#[test]
fn non_f32_tensors_are_rejected_with_a_hint() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("IN.safetensors");
    let mut shapes = valid_shapes();
    shapes.retain(|(n, _)| *n != "x");
    write_input(&input, &shapes, Some("2"));
    // Re-encode with x as F64.
    let original = std::fs::read(&input).unwrap();
    let file = safetensors::SafeTensors::deserialize(&original).unwrap();
    let x64: Vec<u8> = (0..48).flat_map(|i| (i as f64).to_le_bytes()).collect();
    let mut views: Vec<(String, safetensors::tensor::TensorView)> = file.tensors();
    views.push(("x".into(), safetensors::tensor::TensorView::new(safetensors::Dtype::F64, vec![2, 3, 8], &x64).unwrap()));
    let meta = HashMap::from([("n_heads".to_string(), "2".to_string())]);
    std::fs::write(&input, safetensors::serialize(views, Some(meta)).unwrap()).unwrap();
    let (ok, stderr, _) = run_parity(dir.path(), &input);
    assert!(!ok && stderr.contains("`x` is F64") && stderr.contains("tensor.float()"), "{stderr}");
}
