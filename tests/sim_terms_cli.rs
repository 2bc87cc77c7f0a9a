//! `hoi-gpu task config` / `task layout` from the command line.

use hoi_gpu::sim::config::TaskConfig;
use hoi_gpu::sim::obs::obs_dim;
use std::process::Command;

fn hoi_gpu(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).args(args).output().expect("the binary runs")
}

#[test]
fn printed_config_reads_back_and_layout_matches_obs_dim() {
    let out = hoi_gpu(&["task", "config"]);
    assert!(out.status.success());
    let printed: TaskConfig = serde_json::from_slice(&out.stdout).expect("config JSON");
    assert_eq!(printed, TaskConfig::default());

    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("task.json");
    std::fs::write(&path, r#"{"key_joints": [0, 20, 21], "obs": {"future_object_frames": 4}}"#).expect("write");
    let out = hoi_gpu(&["task", "layout", "--json", "--config", path.to_str().expect("utf-8 path")]);
    assert!(out.status.success());
    let layout: serde_json::Value = serde_json::from_slice(&out.stdout).expect("layout JSON");
    let cfg = TaskConfig::load(&path).expect("valid");
    assert_eq!(layout["obs_dim"].as_u64(), Some(obs_dim(&cfg) as u64));
    assert_eq!(layout["blocks"][6]["name"], "ref_rot_diff");
    assert_eq!(layout["blocks"][6]["len"], 18);
}

#[test]
fn invalid_config_fails_with_the_field_named() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("bad.json");
    std::fs::write(&path, r#"{"termination": {"train_body_dist_m": -1}}"#).expect("write");
    let out = hoi_gpu(&["task", "layout", "--config", path.to_str().expect("utf-8 path")]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("termination.train_body_dist_m"), "{err}");
}
