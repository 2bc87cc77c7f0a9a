//! `hoi-gpu info`: its matmul self-test passes on the adapter (every element finite and within
//! tolerance) and reports a small, finite error.

#[test]
fn info_self_test_passes_and_reports_a_finite_error() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).args(["info", "--json"]).output().expect("run hoi-gpu");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let err = json["self_test_matmul_max_rel_err"].as_f64().expect("a number (infinite would not serialise as one)");
    assert!((0.0..1e-4).contains(&err), "self-test error {err}");
    assert!(json["adapters_found"].as_array().is_some_and(|a| !a.is_empty()), "{json}");
}
