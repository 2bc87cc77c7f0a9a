//! `hoi-gpu export mjcf` then `hoi-gpu sim stand --mjcf` on that file: the simulator loads the
//! exported model and the PD humanoid stands; bad files give clear errors.

use std::process::Command;

fn hoi(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).args(args).output().expect("run hoi-gpu")
}

#[test]
fn exported_mjcf_loads_and_stands() {
    let tmp = tempfile::tempdir().expect("tmp");
    let xml = tmp.path().join("humanoid.xml");
    let xml = xml.to_str().expect("utf-8 path");
    let o = hoi(&["export", "mjcf", "--height", "1.8", "--out", xml]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = hoi(&["sim", "stand", "--seconds", "5", "--json", "--mjcf", xml]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON");
    assert_eq!(r["fell"], false, "{r}");
    let rest = r["rest_root_height_m"].as_f64().expect("rest");
    assert!((rest - 0.98 * 1.8 / 1.7).abs() < 0.02, "a 1.8 m body stands taller: {rest}");
    assert!(rest - r["min_root_height_m"].as_f64().expect("min") < 0.05, "{r}");
}

#[test]
fn broken_mjcf_is_a_clear_error() {
    let tmp = tempfile::tempdir().expect("tmp");
    let xml = tmp.path().join("broken.xml");
    std::fs::write(&xml, "<mujoco><worldbody></mujoco>").expect("write");
    let o = hoi(&["sim", "stand", "--mjcf", xml.to_str().expect("utf-8 path")]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("broken.xml") && err.contains("closes"), "{err}");
}
