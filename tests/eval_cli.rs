//! `hoi-gpu eval motion` and `eval track` on two small dataset folders written by the test.

mod eval_support;

use eval_support::{interaction, shifted, smallbox};
use glam::Vec3;
use hoi_gpu::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split};
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::skeleton::Skeleton;
use std::path::Path;
use std::process::Command;

fn meta(name: &str) -> SequenceMeta {
    SequenceMeta {
        name: name.into(), subject: 16, object: "smallbox".into(), text: "Lift the small box.".into(),
        fps: 30.0, start: 0, len: 0, kind: Some("lift_carry".into()), rest_offsets: None,
    }
}

fn flat(frames: &[Frame]) -> Vec<f32> {
    frames.iter().flat_map(|f| f.to_vector()).collect()
}

/// A folder whose test split holds `seqs` (name, frames) and the small box mesh.
fn write_folder(dir: &Path, seqs: &[(&str, Vec<Frame>)]) {
    let mut test = Split::default();
    for (name, frames) in seqs {
        test.push(meta(name), &flat(frames)).expect("push");
    }
    let mut train = Split::default();
    train.push(meta("sub1_smallbox_0"), &flat(&seqs[0].1)).expect("push");
    let info = DatasetInfo { generator: "eval test".into(), seed: None, split_rule: "subjects".into(), counts: Default::default() };
    Dataset::write(dir, info, &train, &test, &[("smallbox".into(), smallbox().mesh.to_obj_string())]).expect("write dataset");
}

fn hoi_gpu(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).args(args).output().expect("run hoi-gpu")
}

#[test]
fn eval_motion_reports_a_known_shift() {
    let gt_frames = interaction(&Skeleton::neutral());
    let v = Vec3::new(0.02, 0.0, -0.015);
    let dir = tempfile::tempdir().expect("tempdir");
    let (gt_dir, pred_dir) = (dir.path().join("gt"), dir.path().join("pred"));
    write_folder(&gt_dir, &[("sub16_smallbox_0", gt_frames.clone()), ("sub17_smallbox_3", gt_frames.clone())]);
    // Predictions are longer than the window (extra frames must be ignored) and one has no GT.
    let mut long = shifted(&gt_frames, v);
    long.extend(shifted(&gt_frames[..30], Vec3::new(9.0, 9.0, 9.0)));
    write_folder(&pred_dir, &[("sub16_smallbox_0", long.clone()), ("sub17_smallbox_3", long), ("sub16_smallbox_99", gt_frames)]);

    let out = hoi_gpu(&["eval", "motion", "--pred", pred_dir.to_str().expect("utf8"), "--gt", gt_dir.to_str().expect("utf8"), "--json"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("sub16_smallbox_99"), "warns about the unmatched prediction: {stderr}");
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON output");
    let mean = &json["mean"];
    let want = v.length() as f64 * 1000.0;
    for key in ["t_obj_mm", "t_root_mm", "t_s_mm", "t_e_mm"] {
        let got = mean[key].as_f64().expect("number");
        assert!((got - want).abs() < 1e-2, "{key}: {got} vs {want}");
    }
    assert!((mean["t_xy_mm"].as_f64().expect("number") - 20.0).abs() < 1e-2);
    assert_eq!(mean["c_f1"].as_f64(), Some(1.0));
    assert_eq!(json["sequences"].as_array().expect("list").len(), 2);
    assert_eq!(json["sequences"][0]["frames"].as_u64(), Some(120));
    assert_eq!(json["unmatched"]["only_in_first"][0].as_str(), Some("sub16_smallbox_99"));
    // A rigid translation of the whole scene keeps root-relative joints, rotations and palm-object
    // distances (so contacts: the palm holds the box in 40 of 120 frames); the floor drops 15 mm.
    let gt_mean = &json["gt_mean"];
    let number = |v: &serde_json::Value, key: &str| v[key].as_f64().unwrap_or_else(|| panic!("{key} is not a number: {v}"));
    for (key, want, tol) in [
        ("mpjpe_mm", 0.0, 1e-3),
        ("o_obj", 0.0, 1e-6),
        ("c_prec", 1.0, 0.0),
        ("c_rec", 1.0, 0.0),
        ("c_percent", 40.0 / 120.0, 1e-6),
        ("h_feet_mm", number(gt_mean, "h_feet_mm") - 15.0, 1e-2),
        ("fs_mm", number(gt_mean, "fs_mm"), 1e-3),
        ("p_hand_mm", number(gt_mean, "p_hand_mm"), 1e-3),
    ] {
        let got = number(mean, key);
        assert!((got - want).abs() <= tol, "{key}: {got} vs {want}");
    }

    let table = hoi_gpu(&["eval", "motion", "--pred", pred_dir.to_str().expect("utf8"), "--gt", gt_dir.to_str().expect("utf8")]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(table.status.success());
    assert!(text.contains("| T_s (mm) |") && text.contains("| prediction | 25.000 |"), "{text}");

    // Tracking view of the same folders: simulations longer than their references are cut (warned).
    let track = hoi_gpu(&["eval", "track", "--sim", pred_dir.to_str().expect("utf8"), "--ref", gt_dir.to_str().expect("utf8"), "--json"]);
    assert!(track.status.success() && String::from_utf8_lossy(&track.stderr).contains("longer than its reference"));
    let json: serde_json::Value = serde_json::from_slice(&track.stdout).expect("JSON");
    assert!((json["summary"]["e_pos_obj_mm"].as_f64().expect("number") - want).abs() < 1e-2);
}

#[test]
fn eval_motion_of_identical_copies_is_exact() {
    let frames = interaction(&Skeleton::neutral());
    let dir = tempfile::tempdir().expect("tempdir");
    let (gt_dir, pred_dir) = (dir.path().join("gt"), dir.path().join("pred"));
    write_folder(&gt_dir, &[("sub16_smallbox_0", frames.clone())]);
    write_folder(&pred_dir, &[("sub16_smallbox_0", frames)]);
    let out = hoi_gpu(&["eval", "motion", "--pred", pred_dir.to_str().expect("utf8"), "--gt", gt_dir.to_str().expect("utf8"), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON output");
    let mean = &json["mean"];
    for key in ["t_s_mm", "t_e_mm", "t_xy_mm", "mpjpe_mm", "t_root_mm", "t_obj_mm"] {
        assert_eq!(mean[key].as_f64(), Some(0.0), "{key}");
    }
    // ‖I − R Rᵀ‖ of a rotation decoded from 6D is not exactly 0 in f32 (measured 3.5e-9).
    assert!(mean["o_obj"].as_f64().expect("o_obj") < 1e-6, "o_obj {}", mean["o_obj"]);
    for key in ["c_prec", "c_rec", "c_f1"] {
        assert_eq!(mean[key].as_f64(), Some(1.0), "{key}");
    }
    for key in ["h_feet_mm", "fs_mm", "p_hand_mm", "c_percent"] {
        assert_eq!(mean[key], json["gt_mean"][key], "{key}: the prediction's physical metrics are the GT's");
    }
}

#[test]
fn eval_track_reports_success_counts() {
    let reference = interaction(&Skeleton::neutral());
    let dir = tempfile::tempdir().expect("tempdir");
    let (ref_dir, sim_dir) = (dir.path().join("ref"), dir.path().join("sim"));
    write_folder(&ref_dir, &[("sub16_smallbox_0", reference.clone()), ("sub16_smallbox_1", reference.clone())]);
    write_folder(&sim_dir, &[("sub16_smallbox_0", shifted(&reference, Vec3::new(0.0, 0.1, 0.0))), ("sub16_smallbox_1", shifted(&reference[..60], Vec3::X))]);
    let out = hoi_gpu(&["eval", "track", "--sim", sim_dir.to_str().expect("utf8"), "--ref", ref_dir.to_str().expect("utf8"), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let s = &json["summary"];
    assert_eq!(s["sequences"].as_u64(), Some(2));
    assert_eq!(s["succ_count"].as_u64(), Some(1), "the truncated, 1 m-off sequence failed");
    assert_eq!(s["succ_tgt_count"].as_u64(), Some(1));
    assert!((s["ttr"].as_f64().expect("ttr") - 1.0).abs() < 1e-6, "0.1 m < 0.12 m on every frame");
    // Body and object 0.1 m off in one sequence, 1 m in the other: 550 mm on average.
    for key in ["e_pos_mm", "e_pos_obj_mm"] {
        assert!((s[key].as_f64().expect(key) - 550.0).abs() < 1e-2, "{key}: {}", s[key]);
    }
    let table = hoi_gpu(&["eval", "track", "--sim", sim_dir.to_str().expect("utf8"), "--ref", ref_dir.to_str().expect("utf8")]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(text.contains("| simulation | 1/2 | 1/2 | 100.0 |"), "{text}");
}

#[test]
fn eval_motion_errors_are_clear() {
    let frames = interaction(&Skeleton::neutral());
    let dir = tempfile::tempdir().expect("tempdir");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    write_folder(&a, &[("sub16_smallbox_0", frames.clone())]);
    write_folder(&b, &[("sub17_smallbox_5", frames)]);
    let out = hoi_gpu(&["eval", "motion", "--pred", a.to_str().expect("utf8"), "--gt", b.to_str().expect("utf8")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no sequence") && err.contains("sub16_smallbox_0"), "{err}");
    let out = hoi_gpu(&["eval", "motion", "--pred", dir.path().join("missing").to_str().expect("utf8"), "--gt", b.to_str().expect("utf8")]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("does not exist"), "{err}");
}
