//! `hoi-gpu viz mcap` and `hoi-gpu viz png` on a small dataset folder this test writes.

use glam::{Mat3, Quat, Vec3};
use hoi_gpu::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split};
use hoi_gpu::geometry::mesh::TriMesh;
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::fk::forward;
use hoi_gpu::motion::skeleton::{Skeleton, NUM_ROT_JOINTS};
use std::collections::HashMap;
use std::path::Path;
use std::process::{Command, Output};

/// 40 frames of a T-posed body gliding along +x next to a box on the floor.
fn frames() -> Vec<f32> {
    let skel = Skeleton::neutral();
    (0..40)
        .flat_map(|t| {
            let pose = forward(&skel, Vec3::new(0.02 * t as f32, 0.0, skel.pelvis_rest_height()), &[Quat::IDENTITY; NUM_ROT_JOINTS]);
            Frame { obj_pos: Vec3::new(1.5, 0.0, 0.2), obj_rot: Mat3::IDENTITY, joint_pos: pose.positions, joint_rot: pose.rotations.map(Mat3::from_quat), contact: [0.0, 0.0, 1.0, 1.0] }.to_vector()
        })
        .collect()
}

fn dataset(dir: &Path) {
    let meta = |name: &str, subject| SequenceMeta {
        name: name.into(), subject, object: "smallbox".into(), text: "Walk past the small box.".into(),
        fps: 30.0, start: 0, len: 0, kind: None, rest_offsets: None,
    };
    let (mut train, mut test) = (Split::default(), Split::default());
    train.push(meta("sub1_smallbox_000", 1), &frames()).expect("push");
    test.push(meta("sub16_smallbox_000", 16), &frames()).expect("push");
    let info = DatasetInfo { generator: "viz_cli test".into(), seed: Some(5), split_rule: "subjects".into(), counts: HashMap::new() };
    let obj = TriMesh::cuboid(Vec3::splat(0.2)).to_obj_string();
    Dataset::write(dir, info, &train, &test, &[("smallbox".into(), obj)]).expect("write dataset");
}

fn hoi(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).args(args).output().expect("run hoi-gpu")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

#[test]
fn viz_commands_write_files_and_explain_bad_input() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("ds");
    dataset(&data);
    let png = dir.path().join("strip.png");
    let run = hoi(&["viz", "png", "--data", s(&data), "--sequence", "sub16_smallbox_000", "--out", s(&png), "--frames", "4"]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(String::from_utf8_lossy(&run.stdout).contains("[0, 13, 26, 39]"));
    assert_eq!(&std::fs::read(&png).expect("png")[..8], b"\x89PNG\r\n\x1a\n");

    let mcap = dir.path().join("seq.mcap");
    let run = hoi(&["viz", "mcap", "--data", s(&data), "--sequence", "sub1_smallbox_000", "--out", s(&mcap)]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let bytes = std::fs::read(&mcap).expect("mcap");
    let summary = mcap::Summary::read(&bytes).expect("summary").expect("present");
    assert_eq!(summary.stats.expect("stats").message_count, 41, "40 scenes and one text");
    let index = summary.metadata_indexes.first().expect("metadata");
    let meta = mcap::read::metadata(&bytes, index).expect("metadata");
    assert_eq!((meta.metadata["generator"].as_str(), meta.metadata["seed"].as_str()), ("viz_cli test", "5"));

    let run = hoi(&["viz", "png", "--data", s(&data), "--sequence", "sub9_nothing_1", "--out", s(&png)]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("sub9_nothing_1") && err.contains("sub16_smallbox_000"), "{err}");
    let run = hoi(&["viz", "mcap", "--data", s(&dir.path().join("nope")), "--sequence", "x", "--out", s(&mcap)]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("does not exist"), "{err}");
    let run = hoi(&["viz", "mcap", "--data", s(&data), "--sequence", "sub1_smallbox_000", "--out", s(&dir.path().join("no/dir/x.mcap"))]);
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("does not exist"), "{err}");
}
