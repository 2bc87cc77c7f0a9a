//! The Lin baseline on a small dataset the test writes: walking bodies built by forward kinematics
//! (swinging legs and arms, a turning torso) carrying a small box along a smooth path.

use glam::{Mat3, Quat, Vec3};
use hoi_gpu::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split, SplitName};
use hoi_gpu::eval::dataset_eval::{evaluate_motion, MotionEvaluation, Window};
use hoi_gpu::geometry::objects::object;
use hoi_gpu::motion::features::{Frame, FRAME_DIM, OBJ_POS};
use hoi_gpu::motion::fk::forward;
use hoi_gpu::motion::skeleton::{joint, BodyShape, Skeleton, NUM_ROT_JOINTS};
use hoi_gpu::pipeline::baseline::{write_lin, LinOptions, CONDITION_FRAMES};
use std::path::Path;
use std::process::Command;

const FPS: f32 = 30.0;

/// `len` frames of a body of `height_m` walking along `heading_rad` at 0.8 m/s; `phase` shifts the
/// gait. The box moves along a smooth curve beside the right hand, held (label on) in 40..100.
fn walking_motion(len: usize, height_m: f32, heading_rad: f32, phase: f32) -> (Skeleton, Vec<f32>) {
    let skel = Skeleton::from_shape(BodyShape { height_m, ..BodyShape::default() });
    let heading = Quat::from_rotation_z(heading_rad);
    let mut frames = Vec::with_capacity(len * FRAME_DIM);
    for t in 0..len {
        let s = t as f32 / FPS;
        let gait = std::f32::consts::TAU * 0.9 * s + phase;
        let mut local = [Quat::IDENTITY; NUM_ROT_JOINTS];
        local[joint::PELVIS] = heading * Quat::from_rotation_z(0.15 * gait.sin());
        local[joint::LEFT_HIP] = Quat::from_rotation_y(0.5 * gait.sin());
        local[joint::RIGHT_HIP] = Quat::from_rotation_y(-0.5 * gait.sin());
        local[joint::LEFT_KNEE] = Quat::from_rotation_y(0.4 * (1.0 + gait.cos()));
        local[joint::RIGHT_KNEE] = Quat::from_rotation_y(0.4 * (1.0 - gait.cos()));
        local[joint::SPINE2] = Quat::from_rotation_x(0.2 * (0.7 * s).sin());
        local[joint::LEFT_SHOULDER] = Quat::from_rotation_z(-1.2) * Quat::from_rotation_y(0.6 * gait.sin());
        local[joint::RIGHT_SHOULDER] = Quat::from_rotation_z(1.2 + 0.3 * (1.3 * s).sin());
        local[joint::RIGHT_ELBOW] = Quat::from_rotation_z(0.8 * (1.0 + (1.1 * s).sin()));
        let root = heading * Vec3::new(0.8 * s, 0.0, 0.0) + Vec3::new(0.0, 0.0, skel.pelvis_rest_height() - 0.03 * (2.0 * gait).cos());
        let pose = forward(&skel, root, &local);
        let held = (40..100).contains(&t);
        let frame = Frame {
            obj_pos: root + heading * Vec3::new(0.4 + 0.1 * (0.9 * s).sin(), -0.3, -0.3 + 0.2 * (0.6 * s).sin()),
            obj_rot: Mat3::from_rotation_z(0.3 * s) * Mat3::from_rotation_x(0.1 * (1.7 * s).sin()),
            joint_pos: pose.positions,
            joint_rot: pose.rotations.map(Mat3::from_quat),
            contact: [0.0, if held { 1.0 } else { 0.0 }, 1.0, 1.0],
        };
        frames.extend_from_slice(&frame.to_vector());
    }
    (skel, frames)
}

fn meta(name: &str, subject: u32, skel: &Skeleton) -> SequenceMeta {
    SequenceMeta {
        name: name.into(), subject, object: "smallbox".into(), text: "Carry the small box forward.".into(),
        fps: FPS, start: 0, len: 0, kind: Some("one_hand_carry".into()),
        rest_offsets: Some(skel.offsets.iter().map(|o| o.to_array()).collect()),
    }
}

/// Three test sequences (150, 120 and 200 frames) and one train sequence.
fn write_gt(dir: &Path) -> Dataset {
    let mut test = Split::default();
    for (i, (len, height, heading)) in [(150, 1.62, 0.3), (120, 1.75, -1.2), (200, 1.85, 2.4)].into_iter().enumerate() {
        let (skel, frames) = walking_motion(len, height, heading, i as f32);
        test.push(meta(&format!("sub{}_smallbox_{i}", 16 + i % 2), 16 + i as u32 % 2, &skel), &frames).expect("push test");
    }
    let mut train = Split::default();
    let (skel, frames) = walking_motion(130, 1.7, 0.0, 0.5);
    train.push(meta("sub3_smallbox_9", 3, &skel), &frames).expect("push train");
    let info = DatasetInfo { generator: "pipeline test".into(), seed: Some(5), split_rule: "subjects 1-15 train, 16-17 test".into(), counts: Default::default() };
    let mesh = object("smallbox").expect("catalogue").mesh.to_obj_string();
    Dataset::write(dir, info, &train, &test, &[("smallbox".into(), mesh)]).expect("write GT")
}

fn evaluate(pred: &Dataset, gt: &Dataset) -> MotionEvaluation {
    evaluate_motion(pred, gt, SplitName::Test, Window::First(120)).expect("evaluate")
}

#[test]
fn lin_prediction_keeps_gt_key_frames_and_meets_the_threshold() {
    let dir = tempfile::tempdir().expect("tempdir");
    let gt = write_gt(&dir.path().join("gt"));
    let opts = LinOptions::default();
    let (pred, lin) = write_lin(&gt, &dir.path().join("lin"), &opts).expect("Lin baseline");

    assert!(pred.train.is_empty(), "only the test split is predicted");
    assert_eq!(pred.test.len(), gt.test.len());
    assert!(pred.object_path("smallbox").is_file(), "objects are copied");
    for (i, keys) in lin.sequences.iter().enumerate() {
        let g = gt.test.find(&keys.name).expect("same names");
        assert_eq!(pred.test.sequences[i].len, 120, "{}: the protocol window", keys.name);
        assert!(CONDITION_FRAMES.iter().all(|f| keys.keys.contains(f)), "{}: keys {:?} lack a condition frame", keys.name, keys.keys);
        for &k in &keys.keys {
            assert_eq!(pred.test.frame(i, k), gt.test.frame(g, k), "{}: frame {k} is a key and must be the GT frame", keys.name);
        }
        let interior = (1..119).find(|t| !keys.keys.contains(t)).expect("not every frame is a key");
        assert_ne!(pred.test.frame(i, interior)[OBJ_POS], gt.test.frame(g, interior)[OBJ_POS], "non-key frames are interpolated");
    }
    let stats = &lin.stats;
    assert_eq!(stats.sequences, 3);
    assert!(stats.min_keys >= CONDITION_FRAMES.len() && stats.max_keys < 120, "{stats:?}");
    assert!(stats.pooled.max_weighted_error_m < opts.threshold_m, "{stats:?}");
    assert_eq!(stats.budget_limited, 0);

    let eval = evaluate(&pred, &gt);
    for s in &eval.sequences {
        let m = &s.metrics;
        assert_eq!((m.t_s_mm, m.t_e_mm, m.t_xy_mm), (0.0, 0.0, 0.0), "{}: condition frames are keys", s.name);
        // Measured on these three walks (threshold 0.05 m): T_root 2.49-2.63 mm, MPJPE 3.18-3.34 mm,
        // T_obj 2.49-2.63 mm. The bounds allow about 1.6× that (a frame off in the interpolation
        // would cost ~27 mm at 0.8 m/s); interpolation is not exact (> 1 mm).
        assert!(m.t_root_mm > 1.0 && m.t_root_mm < 4.2, "{}: T_root {} mm", s.name, m.t_root_mm);
        assert!(m.mpjpe_mm > 1.0 && m.mpjpe_mm < 5.3, "{}: MPJPE {} mm", s.name, m.mpjpe_mm);
        assert!(m.t_obj_mm > 1.0 && m.t_obj_mm < 4.2, "{}: T_obj {} mm", s.name, m.t_obj_mm);
    }
}

#[test]
fn smaller_key_budgets_give_larger_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let gt = write_gt(&dir.path().join("gt"));
    let run = |max_keys: Option<usize>, name: &str| {
        let opts = LinOptions { threshold_m: 0.02, max_keys, ..LinOptions::default() };
        let (pred, lin) = write_lin(&gt, &dir.path().join(name), &opts).expect("Lin baseline");
        (evaluate(&pred, &gt).mean, lin.stats)
    };
    let (forced_only, forced_stats) = run(Some(CONDITION_FRAMES.len()), "lin5");
    let (two_more, two_more_stats) = run(Some(CONDITION_FRAMES.len() + 2), "lin7");
    let (unlimited, unlimited_stats) = run(None, "lin");
    assert_eq!((forced_stats.min_keys, forced_stats.max_keys), (5, 5));
    assert_eq!((two_more_stats.min_keys, two_more_stats.max_keys), (7, 7));
    assert!(unlimited_stats.min_keys > 7, "the test motion needs more than 7 keys: {unlimited_stats:?}");
    assert_eq!(forced_stats.budget_limited, 3);
    // Mean errors of the budget-limited runs are above the unlimited run's (a single added key may
    // trade a little mean error for a smaller worst error, so only the extremes are compared).
    for (key, a, b, c) in [
        ("MPJPE", forced_only.mpjpe_mm, two_more.mpjpe_mm, unlimited.mpjpe_mm),
        ("T_root", forced_only.t_root_mm, two_more.t_root_mm, unlimited.t_root_mm),
        ("T_obj", forced_only.t_obj_mm, two_more.t_obj_mm, unlimited.t_obj_mm),
    ] {
        assert!(a > c && b > c, "{key}: budgets 5 ({a}) and 7 ({b}) must exceed unlimited ({c})");
    }
    // The worst weighted error, which extraction splits greedily, falls with every budget step.
    assert!(forced_stats.pooled.max_weighted_error_m > two_more_stats.pooled.max_weighted_error_m);
    assert!(two_more_stats.pooled.max_weighted_error_m > unlimited_stats.pooled.max_weighted_error_m);
}

fn hoi_gpu(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).args(args).output().expect("run hoi-gpu")
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

#[test]
fn cli_writes_a_folder_that_eval_motion_scores() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (gt_dir, lin_dir) = (dir.path().join("gt"), dir.path().join("lin"));
    write_gt(&gt_dir);
    let out = hoi_gpu(&["baseline", "lin", "--data", path_str(&gt_dir), "--out", path_str(&lin_dir)]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("keys/window") && stdout.contains("eval motion"), "{stdout}");

    let out = hoi_gpu(&["eval", "motion", "--pred", path_str(&lin_dir), "--gt", path_str(&gt_dir), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(json["sequences"].as_array().map(Vec::len), Some(3));
    assert_eq!(json["mean"]["t_s_mm"].as_f64(), Some(0.0));

    let again = hoi_gpu(&["baseline", "lin", "--data", path_str(&gt_dir), "--out", path_str(&lin_dir)]);
    assert!(!again.status.success() && String::from_utf8_lossy(&again.stderr).contains("--force"), "an existing prediction is kept");
    let forced = hoi_gpu(&["baseline", "lin", "--data", path_str(&gt_dir), "--out", path_str(&lin_dir), "--force", "--max-keys", "9"]);
    assert!(forced.status.success(), "{}", String::from_utf8_lossy(&forced.stderr));
}

#[test]
fn cli_refuses_bad_outputs_and_budgets() {
    let dir = tempfile::tempdir().expect("tempdir");
    let gt_dir = dir.path().join("gt");
    write_gt(&gt_dir);
    let before = std::fs::read(gt_dir.join("test.safetensors")).expect("read GT");
    let into_gt = hoi_gpu(&["baseline", "lin", "--data", path_str(&gt_dir), "--out", path_str(&gt_dir), "--force"]);
    let err = String::from_utf8_lossy(&into_gt.stderr);
    assert!(!into_gt.status.success() && err.contains("ground-truth folder"), "{err}");
    assert_eq!(std::fs::read(gt_dir.join("test.safetensors")).expect("read GT"), before, "the GT is untouched");

    let budget = hoi_gpu(&["baseline", "lin", "--data", path_str(&gt_dir), "--out", path_str(&dir.path().join("a")), "--max-keys", "3"]);
    let err = String::from_utf8_lossy(&budget.stderr);
    assert!(!budget.status.success() && err.contains("--max-keys 3"), "{err}");

    let other = dir.path().join("notes");
    std::fs::create_dir(&other).expect("mkdir");
    std::fs::write(other.join("todo.txt"), "keep me").expect("write");
    let clash = hoi_gpu(&["baseline", "lin", "--data", path_str(&gt_dir), "--out", path_str(&other), "--force"]);
    assert!(!clash.status.success() && String::from_utf8_lossy(&clash.stderr).contains("not a dataset"));
    assert_eq!(std::fs::read_to_string(other.join("todo.txt")).expect("kept"), "keep me");
}
