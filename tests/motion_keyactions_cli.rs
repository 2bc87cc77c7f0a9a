//! `hoi-gpu keyactions` on a small dataset written by the test.

use glam::{Mat3, Quat, Vec3};
use hoi_gpu::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split};
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::fk::forward;
use hoi_gpu::motion::skeleton::{Skeleton, NUM_ROT_JOINTS};
use std::path::Path;
use std::process::Command;

/// `len` frames at 30 fps: every joint swings about its own axis, the root walks along x.
/// With `swing = 0` the body glides at constant velocity (an exactly linear motion).
fn motion(len: usize, swing: f32) -> Vec<f32> {
    let skel = Skeleton::neutral();
    let mut out = Vec::new();
    for t in 0..len {
        let time_s = t as f32 / 30.0;
        let local: [Quat; NUM_ROT_JOINTS] = std::array::from_fn(|j| {
            let axis = Vec3::new(1.0, (j % 3) as f32, (j % 5) as f32 - 2.0).normalize();
            Quat::from_axis_angle(axis, swing * (2.0 * time_s + j as f32).sin())
        });
        let root = Vec3::new(0.8 * time_s, 0.0, 0.95);
        let pose = forward(&skel, root, &local);
        let frame = Frame {
            obj_pos: root + Vec3::new(0.4, 0.0, 0.1),
            obj_rot: Mat3::IDENTITY,
            joint_pos: pose.positions,
            joint_rot: pose.rotations.map(Mat3::from_quat),
            contact: [1.0, 1.0, 0.0, 0.0],
        };
        out.extend_from_slice(&frame.to_vector());
    }
    out
}

fn meta(name: &str, subject: u32) -> SequenceMeta {
    SequenceMeta {
        name: name.into(), subject, object: "smallbox".into(), text: "Carry the small box.".into(),
        fps: 30.0, start: 0, len: 0, kind: None, rest_offsets: None,
    }
}

fn write_dataset(dir: &Path) {
    let mut train = Split::default();
    train.push(meta("sub1_smallbox_0", 1), &motion(120, 0.4)).expect("push");
    let mut test = Split::default();
    test.push(meta("sub16_smallbox_0", 16), &motion(240, 0.4)).expect("push");
    test.push(meta("sub16_smallbox_1", 16), &motion(130, 0.0)).expect("push");
    test.push(meta("sub17_smallbox_0", 17), &motion(50, 0.4)).expect("push");
    let info = DatasetInfo { generator: "test".into(), seed: None, split_rule: "subjects".into(), counts: Default::default() };
    let cube = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";
    Dataset::write(dir, info, &train, &test, &[("smallbox".into(), cube.into())]).expect("write dataset");
}

fn run(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).arg("keyactions").args(args).output().expect("run hoi-gpu");
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn json(args: &[&str]) -> serde_json::Value {
    let (ok, stdout, stderr) = run(args);
    assert!(ok, "hoi-gpu keyactions {args:?} failed: {stderr}");
    serde_json::from_str(&stdout).expect("one JSON object")
}

#[test]
fn reports_keys_compression_and_error_per_sequence() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_dataset(dir.path());
    let data = dir.path().to_str().expect("utf-8 path");
    let v = json(&["--data", data, "--threshold", "0.03", "--json"]);
    let seqs = v["sequences"].as_array().expect("sequences");
    assert_eq!(seqs.len(), 2);
    assert_eq!(v["too_short"], serde_json::json!(["sub17_smallbox_0"]));
    let swing = &seqs[0];
    assert_eq!((swing["name"].as_str(), swing["windows"].as_u64()), (Some("sub16_smallbox_0"), Some(2)));
    assert!(swing["keys_per_window"].as_f64().expect("number") > 2.0);
    assert!(swing["max_weighted_error_m"].as_f64().expect("number") < 0.03);
    // Non-critical joints weigh 0.5, so their error may reach twice the threshold.
    assert!(swing["max_joint_error_m"].as_f64().expect("number") < 0.06);
    let glide = &seqs[1];
    assert_eq!(glide["keys_per_window"].as_f64(), Some(2.0), "a constant-velocity window needs only its endpoints");
    assert_eq!(glide["compression_ratio"].as_f64(), Some(60.0));
    assert!(glide["max_joint_error_m"].as_f64().expect("number") < 1e-4);
    let total = &v["total"];
    assert_eq!((total["windows"].as_u64(), total["frames"].as_u64()), (Some(3), Some(360)));
    let keys = swing["keys"].as_u64().expect("count") + 2;
    assert_eq!(total["keys"].as_u64(), Some(keys));

    let capped = json(&["--data", data, "--sequence", "sub16_smallbox_0", "--max-keys", "4", "--force-frames", "29,59", "--json"]);
    let s = &capped["sequences"][0];
    assert_eq!((s["max_keys_per_window"].as_u64(), s["split"].as_str()), (Some(4), Some("test")));

    let train = json(&["--data", data, "--split", "train", "--json"]);
    assert_eq!(train["sequences"][0]["name"], "sub1_smallbox_0");

    let (ok, table, _) = run(&["--data", data]);
    assert!(ok);
    assert!(table.contains("| sequence | split |") && table.contains("| sub16_smallbox_1 | test | 1 | 2.00 (2-2) | 60.00 |"), "{table}");
    assert!(table.contains("Left out (shorter than 120 frames): sub17_smallbox_0"));
}

#[test]
fn bad_requests_fail_with_clear_messages() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_dataset(dir.path());
    let data = dir.path().to_str().expect("utf-8 path");
    for (args, expected) in [
        (vec!["--data", data, "--sequence", "nope"], "no sequence called `nope`"),
        (vec!["--data", data, "--max-keys", "1"], "fewer than the 2"),
        (vec!["--data", data, "--force-frames", "130"], "outside"),
        (vec!["--data", data, "--threshold", "0"], "positive"),
        (vec!["--data", data, "--sequence", "sub17_smallbox_0"], "shorter --window"),
        (vec!["--data", "/nonexistent/dataset"], "does not exist"),
    ] {
        let (ok, _, stderr) = run(&args);
        assert!(!ok, "{args:?} should fail");
        assert!(stderr.contains(expected), "{args:?}: {stderr}");
    }
}
