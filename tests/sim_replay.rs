//! `hoi-gpu sim replay` end to end on a dataset written here: an FK reference the PD can follow
//! survives to its end, an impossible one (the body flies up) terminates early; the MCAP is written.

mod sim_support;

use hoi_gpu::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split};
use hoi_gpu::geometry::objects;
use std::process::Command;

/// 60 frames at 30 fps: standing, left arm rising slowly; the root rises `lift_m_per_s`.
fn frames(lift_m_per_s: f32) -> Vec<f32> {
    sim_support::arm_raise_frames(60, lift_m_per_s)
}

fn dataset(dir: &std::path::Path) -> Dataset {
    let mut train = Split::default();
    for (name, lift) in [("sub1_smallbox_0", 0.0), ("sub1_smallbox_1", 1.5)] {
        let meta = SequenceMeta { name: name.into(), subject: 1, object: "smallbox".into(), text: "stand".into(), fps: 30.0, start: 0, len: 0, kind: None, rest_offsets: None };
        train.push(meta, &frames(lift)).expect("push");
    }
    let mesh = objects::object("smallbox").expect("catalogue").mesh.to_obj_string();
    let info = DatasetInfo { generator: "test".into(), seed: None, split_rule: "all train".into(), counts: Default::default() };
    Dataset::write(dir, info, &train, &Split::default(), &[("smallbox".into(), mesh)]).expect("dataset")
}

fn replay(dir: &std::path::Path, sequence: &str, out: &std::path::Path) -> serde_json::Value {
    let o = Command::new(env!("CARGO_BIN_EXE_hoi-gpu"))
        .args(["sim", "replay", "--json", "--sequence", sequence, "--data"])
        .arg(dir)
        .arg("--out")
        .arg(out)
        .output()
        .expect("run hoi-gpu");
    assert!(o.status.success(), "replay failed: {}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("one JSON object")
}

#[test]
fn replay_reports_survival_and_writes_the_simulated_motion() {
    let tmp = tempfile::tempdir().expect("tmp");
    dataset(tmp.path());
    let out = tmp.path().join("follow.mcap");
    let follow = replay(tmp.path(), "sub1_smallbox_0", &out);
    assert_eq!(follow["frames_survived"], 60, "{follow}");
    assert!(follow["termination"].is_null(), "{follow}");
    assert!(std::fs::metadata(&out).expect("mcap written").len() > 1000);
    let fly = replay(tmp.path(), "sub1_smallbox_1", &tmp.path().join("fly.mcap"));
    let survived = fly["frames_survived"].as_u64().expect("count");
    assert!(survived < 30, "a body rising 1.5 m/s cannot be tracked: {fly}");
    assert_eq!(fly["termination"].as_str().map(|s| s.contains("on average")), Some(true), "{fly}");
}

#[test]
fn replay_of_an_unknown_sequence_is_a_clear_error() {
    let tmp = tempfile::tempdir().expect("tmp");
    dataset(tmp.path());
    let o = Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).args(["sim", "replay", "--sequence", "nope", "--data"]).arg(tmp.path()).output().expect("run");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope"));
}
