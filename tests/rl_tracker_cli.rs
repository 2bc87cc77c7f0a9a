//! `hoi-gpu train tracker`, `track` and `eval track` end to end on a small dataset written here:
//! a run folder with checkpoints and curves, its --resume, the simulated motions read back as a
//! dataset with the references' names, open-loop tracking through the same path, and clear
//! errors for a corrupt checkpoint and a policy/observation-layout mismatch.

mod sim_support;

use hoi_gpu::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split};
use hoi_gpu::geometry::objects;
use hoi_gpu::motion::features::FRAME_DIM;
use std::path::Path;
use std::process::{Command, Output};

fn frames(lift_m_per_s: f32) -> Vec<f32> {
    sim_support::arm_raise_frames(45, lift_m_per_s)
}

fn dataset(dir: &Path) -> Dataset {
    let meta = |name: &str, subject| SequenceMeta { name: name.into(), subject, object: "smallbox".into(), text: "stand".into(), fps: 30.0, start: 0, len: 0, kind: None, rest_offsets: None };
    let (mut train, mut test) = (Split::default(), Split::default());
    train.push(meta("sub1_smallbox_0", 1), &frames(0.0)).unwrap();
    test.push(meta("sub16_smallbox_0", 16), &frames(0.0)).unwrap();
    test.push(meta("sub16_smallbox_1", 16), &frames(1.5)).unwrap();
    let mesh = objects::object("smallbox").unwrap().mesh.to_obj_string();
    let info = DatasetInfo { generator: "test".into(), seed: None, split_rule: "sub1 train, sub16 test".into(), counts: Default::default() };
    Dataset::write(dir, info, &train, &test, &[("smallbox".into(), mesh)]).unwrap()
}

fn hoi_gpu(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).args(args).output().expect("run hoi-gpu")
}

fn ok(args: &[&str]) -> String {
    let o = hoi_gpu(args);
    assert!(o.status.success(), "hoi-gpu {args:?} failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The error message of a failing command (it must fail cleanly, not panic).
fn fails(args: &[&str]) -> String {
    let o = hoi_gpu(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(!o.status.success(), "hoi-gpu {args:?} should fail");
    assert!(err.contains("error:") && !err.contains("panicked"), "not a clean error: {err}");
    err
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// A tiny network and short iterations: the CLI path, not the learning, is under test here.
fn tiny_config(dir: &Path, data: &str) -> String {
    let out = ok(&["train", "tracker", "--data", data, "--out", "unused", "--print-config"]);
    let mut c: serde_json::Value = serde_json::from_str(&out).expect("config JSON");
    c["policy"]["hidden"] = serde_json::json!([16, 8]);
    c["horizon"] = 8.into();
    c["epochs"] = 1.into();
    c["minibatch"] = 16.into();
    c["checkpoint_every"] = 1.into();
    let path = dir.join("ppo.json");
    std::fs::write(&path, c.to_string()).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn train_then_track_writes_a_dataset_that_eval_track_scores() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, run, sim, open) = (tmp.path().join("data"), tmp.path().join("run"), tmp.path().join("sim"), tmp.path().join("open"));
    dataset(&data);
    let cfg = tiny_config(tmp.path(), s(&data));
    let printed: serde_json::Value = serde_json::from_str(&ok(&["train", "tracker", "--data", s(&data), "--out", "unused", "--hard-starts", "--print-config"])).unwrap();
    assert_eq!(printed["hard_starts"]["bin_frames"], 60, "{printed}");
    // --refs adds a prediction folder's test split (here the same folder's) to the references;
    // with --hard-starts the resume below also restores the start sampler's counts.
    ok(&["train", "tracker", "--data", s(&data), "--out", s(&run), "--iterations", "1", "--envs", "2", "--config", &cfg, "--refs", s(&data), "--hard-starts"]);
    let err = fails(&["train", "tracker", "--data", s(&data), "--out", s(&tmp.path().join("r2")), "--iterations", "1", "--refs", s(&tmp.path().join("nowhere"))]);
    assert!(err.contains("--refs"), "{err}");
    for f in ["tracker.safetensors", "policy.safetensors", "curves.json", "curves.mcap", "curves.png"] {
        assert!(run.join(f).is_file(), "run folder has {f}");
    }
    let again = fails(&["train", "tracker", "--data", s(&data), "--out", s(&run), "--iterations", "2", "--envs", "2", "--config", &cfg]);
    assert!(again.contains("--resume"), "{again}");
    let other_refs = fails(&["train", "tracker", "--data", s(&data), "--out", s(&run), "--iterations", "2", "--resume"]);
    assert!(other_refs.contains("the same --data and --refs"), "the start sampler's counts fit only the run's references: {other_refs}");
    ok(&["train", "tracker", "--data", s(&data), "--out", s(&run), "--iterations", "2", "--resume", "--refs", s(&data)]);
    let curves: Vec<serde_json::Value> = serde_json::from_str(&std::fs::read_to_string(run.join("curves.json")).unwrap()).unwrap();
    assert_eq!(curves.len(), 2, "the resumed run continued to iteration 2");

    let report: serde_json::Value = serde_json::from_str(&ok(&["track", "--policy", s(&run), "--ref", s(&data), "--out", s(&sim), "--json"])).unwrap();
    let back = Dataset::open(&sim).expect("track output reads back as a dataset");
    let reference = Dataset::open(&data).unwrap();
    assert_eq!(back.test.sequences.iter().map(|m| &m.name).collect::<Vec<_>>(), reference.test.sequences.iter().map(|m| &m.name).collect::<Vec<_>>());
    for (i, seq) in report["sequences"].as_array().unwrap().iter().enumerate() {
        let tracked = seq["frames_tracked"].as_u64().unwrap() as usize;
        let ended = usize::from(!seq["termination"].is_null());
        assert_eq!(back.test.sequences[i].len, tracked + ended, "{seq}");
        assert!(back.test.sequence_frames(i).len() == back.test.sequences[i].len * FRAME_DIM);
    }
    assert!(sim.join("tracking.json").is_file());
    let eval: serde_json::Value = serde_json::from_str(&ok(&["eval", "track", "--sim", s(&sim), "--ref", s(&data), "--json"])).unwrap();
    assert!(eval.get("summary").is_some(), "{eval}");

    let open_report: serde_json::Value = serde_json::from_str(&ok(&["track", "--open-loop", "--ref", s(&data), "--out", s(&open), "--json"])).unwrap();
    let seqs = open_report["sequences"].as_array().unwrap();
    assert!(seqs[0]["termination"].is_null(), "PD alone follows the standing reference: {}", seqs[0]);
    assert!(!seqs[1]["termination"].is_null(), "nobody follows a body flying up at 1.5 m/s: {}", seqs[1]);
    ok(&["track", "--open-loop", "--ref", s(&data), "--out", s(&open), "--force", "--sequence", "sub16_smallbox_1", "--mcap", s(&tmp.path().join("ghost.mcap"))]);
    assert!(tmp.path().join("ghost.mcap").is_file());

    // A task with another observation layout does not fit the policy.
    let task = tmp.path().join("task.json");
    std::fs::write(&task, r#"{"obs": {"future_object_frames": 4}}"#).unwrap();
    let err = fails(&["track", "--policy", s(&run), "--task", s(&task), "--ref", s(&data), "--out", s(&tmp.path().join("x"))]);
    assert!(err.contains("trained on"), "{err}");

    // A corrupt checkpoint is a clear error.
    let broken = tmp.path().join("broken");
    std::fs::create_dir_all(&broken).unwrap();
    let bytes = std::fs::read(run.join("policy.safetensors")).unwrap();
    std::fs::write(broken.join("policy.safetensors"), &bytes[..bytes.len() / 2]).unwrap();
    let err = fails(&["track", "--policy", s(&broken), "--ref", s(&data), "--out", s(&tmp.path().join("y"))]);
    assert!(err.contains("policy.safetensors"), "{err}");
}

#[test]
fn the_shipped_tracker_runs_without_policy() {
    let tmp = tempfile::tempdir().unwrap();
    let (data, sim) = (tmp.path().join("data"), tmp.path().join("sim"));
    dataset(&data);
    let report: serde_json::Value = serde_json::from_str(&ok(&["track", "--ref", s(&data), "--out", s(&sim), "--sequence", "sub16_smallbox_0", "--json"])).unwrap();
    let seqs = report["sequences"].as_array().unwrap();
    assert_eq!(seqs.len(), 1);
    assert!(seqs[0]["frames_tracked"].as_u64().unwrap() > 0, "{report}");
    assert!(report["controller"].as_str().unwrap().contains("assets/models/tracker"), "{report}");
    assert_eq!(Dataset::open(&sim).unwrap().test.sequences[0].name, "sub16_smallbox_0");
}
