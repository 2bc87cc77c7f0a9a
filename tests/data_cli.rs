//! `hoi-gpu data synth | info | check` end to end, and clear errors on bad arguments.

use std::path::Path;
use std::process::{Command, Output};

fn hoi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).args(args).output().expect("run hoi-gpu")
}

fn stdout(o: &Output) -> String {
    assert!(o.status.success(), "failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    assert!(!o.status.success(), "should have failed: {}", String::from_utf8_lossy(&o.stdout));
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8 temp path")
}

#[test]
fn synth_then_info_and_check_report_the_dataset() {
    let tmp = tempfile::tempdir().expect("dir");
    let out = tmp.path().join("ds");
    stdout(&hoi(&["data", "synth", "--out", p(&out), "--sequences", "17", "--seed", "4"]));
    let ds = hoi_gpu::data::dataset::Dataset::open(&out).expect("the folder is a dataset");
    let info: serde_json::Value = serde_json::from_str(&stdout(&hoi(&["data", "info", p(&out), "--json"]))).expect("json");
    assert_eq!(info["train"]["sequences"], ds.train.len());
    assert_eq!(info["test"]["sequences"], ds.test.len());
    assert_eq!(ds.train.len() + ds.test.len(), 17);
    assert_eq!(info["train"]["frames"], ds.train.total_frames());
    let kinds: usize = info["train"]["kinds"].as_object().expect("kinds").values().map(|v| v.as_u64().unwrap_or(0) as usize).sum();
    assert_eq!(kinds, ds.train.len());
    let subj16 = ds.test.sequences.iter().filter(|m| m.subject == 16).count();
    assert_eq!(info["test"]["subjects"]["16"].as_u64().unwrap_or(0) as usize, subj16);
    let hours = info["train"]["hours"].as_f64().expect("hours");
    assert!((hours - ds.train.total_frames() as f64 / 30.0 / 3600.0).abs() < 1e-9);
    assert!(stdout(&hoi(&["data", "info", p(&out)])).contains("train:"));

    let check: serde_json::Value = serde_json::from_str(&stdout(&hoi(&["data", "check", p(&out), "--split", "all", "--json"]))).expect("json");
    assert_eq!(check["sequences"], 17);
    assert!(check["palm_within_2cm_fraction"].as_f64().expect("fraction") >= 0.95);
    assert!(check["min_object_height_m"].as_f64().expect("height") >= 0.0);
    assert!(check["max_joint_speed_mps"].as_f64().expect("speed") < 4.0);
    assert_eq!(check["objects"].as_array().expect("objects").len(), 15, "17 consecutive sequences cover the 15 objects");
    // Every object is a catalogue object, so every sequence's body-object overlap is measured;
    // each overlapping frame is attributed to exactly one deepest body.
    assert_eq!(check["overlap_measured_sequences"], 17);
    let by_body: u64 = check["overlap_frames_by_body"].as_object().expect("by body").values().map(|v| v.as_u64().unwrap_or(0)).sum();
    assert_eq!(check["body_overlap_frames"].as_u64(), Some(by_body));
    assert!(check["body_overlap_sequences"].as_u64().expect("sequences") <= 17);
    let (free_frames, free_sequences) = (check["free_hand_overlap_frames"].as_u64().expect("frames"), check["free_hand_overlap_sequences"].as_u64().expect("sequences"));
    assert!(free_sequences <= 17 && free_frames >= free_sequences, "{free_frames} frames in {free_sequences} sequences");
    // A frame counts exactly when a free hand reaches beyond the 10 mm tolerance.
    assert_eq!(free_frames > 0, check["max_free_hand_overlap_m"].as_f64().expect("depth") > 0.01);

    let again = stderr(&hoi(&["data", "synth", "--out", p(&out), "--sequences", "2"]));
    assert!(again.contains("already holds a dataset") && again.contains("--force"), "{again}");
    stdout(&hoi(&["data", "synth", "--out", p(&out), "--sequences", "2", "--force"]));
    assert_eq!(hoi_gpu::data::dataset::Dataset::open(&out).expect("open").train.len(), 2);
}

#[test]
fn bad_arguments_give_clear_errors() {
    let tmp = tempfile::tempdir().expect("dir");
    let zero = stderr(&hoi(&["data", "synth", "--out", p(&tmp.path().join("z")), "--sequences", "0"]));
    assert!(zero.contains("--sequences must be at least 1"), "{zero}");
    std::fs::write(tmp.path().join("notes.txt"), "keep me").expect("write");
    let busy = stderr(&hoi(&["data", "synth", "--out", p(tmp.path()), "--sequences", "1"]));
    assert!(busy.contains("not a dataset"), "{busy}");
    assert_eq!(std::fs::read_to_string(tmp.path().join("notes.txt")).expect("kept"), "keep me");
    let missing = stderr(&hoi(&["data", "info", p(&tmp.path().join("absent"))]));
    assert!(missing.contains("does not exist"), "{missing}");
    let not_ds = stderr(&hoi(&["data", "check", p(tmp.path())]));
    assert!(not_ds.contains("dataset.json"), "{not_ds}");
}
