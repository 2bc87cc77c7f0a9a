//! `hoi-gpu train` (the whole method at `--quick` size) and `hoi-gpu infer`, through the CLI.
//!
//! The resume test kills the run with SIGKILL twice (inside the generator's training and inside
//! the tracker's), resumes it each time, and compares the final models and checkpoints with an
//! uninterrupted run: every tensor byte for byte, and every metadata entry with its wall-time
//! fields (seconds, rollout_s, ...) removed.

use safetensors::SafeTensors;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn hoi() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hoi-gpu"))
}

fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("hoi-gpu runs");
    assert!(out.status.success(), "hoi-gpu failed:\n{}", String::from_utf8_lossy(&out.stderr));
    out
}

fn train_quick(out: &Path, resume: bool) -> Output {
    let mut c = hoi();
    c.args(["train", "--quick", "--quiet", "--out"]).arg(out);
    if resume {
        c.arg("--resume");
    }
    run_ok(&mut c)
}

/// Starts a quick run (resuming when asked) and kills it with SIGKILL as soon as `marker` exists.
/// Returns whether it was still running at that point.
fn kill_when(out: &Path, resume: bool, marker: &Path) -> bool {
    let mut c = hoi();
    c.args(["train", "--quick", "--quiet", "--out"]).arg(out).stdout(Stdio::null()).stderr(Stdio::null());
    if resume {
        c.arg("--resume");
    }
    let mut child = c.spawn().expect("hoi-gpu starts");
    let started = Instant::now();
    while !marker.exists() {
        if let Some(status) = child.try_wait().expect("poll") {
            panic!("the run ended ({status}) before {} appeared", marker.display());
        }
        assert!(started.elapsed() < Duration::from_secs(600), "{} never appeared", marker.display());
        std::thread::sleep(Duration::from_millis(5));
    }
    let running = child.try_wait().expect("poll").is_none();
    child.kill().expect("SIGKILL");
    child.wait().expect("reaped");
    running
}

/// Fields that record wall time, which a resumed run legitimately records differently.
const WALL_TIME_FIELDS: [&str; 5] = ["seconds", "rollout_s", "update_s", "elapsed_s", "training_s"];

/// A metadata value with every wall-time field removed (values that are JSON are compared as
/// JSON, everything else as text).
fn without_wall_time(key: &str, value: &str) -> Option<serde_json::Value> {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.retain(|k, _| !WALL_TIME_FIELDS.contains(&k.as_str()));
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    if WALL_TIME_FIELDS.contains(&key) {
        return None;
    }
    let mut v = serde_json::from_str(value).unwrap_or_else(|_| serde_json::Value::String(value.to_string()));
    strip(&mut v);
    Some(v)
}

/// Tensors (bytes) and metadata (without wall time, the run folder's path written as `RUN`) of a
/// safetensors file in `run`.
fn contents(run: &Path, path: &Path) -> (BTreeMap<String, Vec<u8>>, BTreeMap<String, serde_json::Value>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (_, header) = SafeTensors::read_metadata(&bytes).expect("header");
    let meta = header.metadata().clone().unwrap_or_default().into_iter().filter_map(|(k, v)| without_wall_time(&k, &v.replace(run.to_str().unwrap(), "RUN")).map(|v| (k, v))).collect();
    let st = SafeTensors::deserialize(&bytes).expect("tensors");
    let tensors = st.tensors().into_iter().map(|(n, t)| (n, t.data().to_vec())).collect();
    (tensors, meta)
}

fn done_stages(run: &Path) -> Vec<String> {
    let state: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(run.join("state.json")).unwrap_or_else(|_| "{\"done\":[]}".into())).unwrap();
    serde_json::from_value(state["done"].clone()).unwrap()
}

const COMPARED: [&str; 6] = [
    "models/generator/model.safetensors",
    "models/tracker/policy.safetensors",
    "generator/checkpoint.safetensors",
    "tracker/tracker.safetensors",
    "round1/generator/checkpoint.safetensors",
    "round1/tracker/tracker.safetensors",
];

#[test]
fn quick_run_killed_twice_and_resumed_ends_with_the_same_models() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    train_quick(&a, false);
    let report = std::fs::read_to_string(a.join("report.md")).expect("report.md");
    for heading in ["Per round: kept executions", "Table 1 per round", "Table 3 per round", "w/o fine-tune (round 0)", "round 1"] {
        assert!(report.contains(heading), "report.md lacks `{heading}`:\n{report}");
    }
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(a.join("report.json")).unwrap()).unwrap();
    assert_eq!(json["evaluations"].as_array().map(Vec::len), Some(2), "round 0 and round 1 are evaluated");
    assert!(a.join("round1/executed/tracking.json").is_file() && a.join("round1/mixed/dataset.json").is_file());

    assert!(kill_when(&b, false, &b.join("generator/checkpoint.safetensors")), "the first kill must land inside the run");
    assert!(!done_stages(&b).contains(&"generator".to_string()), "killed inside the generator stage");
    assert!(kill_when(&b, true, &b.join("tracker/tracker.safetensors")), "the second kill must land inside the run");
    assert!(!done_stages(&b).contains(&"report".to_string()));
    train_quick(&b, true);
    assert_eq!(done_stages(&a), done_stages(&b));
    for file in COMPARED {
        let (pa, pb) = (a.join(file), b.join(file));
        if !pa.exists() {
            assert!(!pb.exists(), "{file} exists only in the resumed run");
            continue;
        }
        let (ta, ma) = contents(&a, &pa);
        let (tb, mb) = contents(&b, &pb);
        assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>(), "{file}: tensor names");
        for (name, bytes) in &ta {
            assert!(bytes == &tb[name], "{file}: tensor {name} differs after kill and resume");
        }
        for (k, v) in &ma {
            assert!(mb.get(k) == Some(v), "{file}: metadata `{k}` differs after kill and resume");
        }
        assert_eq!(ma.len(), mb.len(), "{file}: metadata keys");
    }

    // A finished run resumes to nothing new; a fresh start into it is refused.
    train_quick(&b, true);
    let refused = hoi().args(["train", "--quick", "--quiet", "--out"]).arg(&b).output().unwrap();
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("not empty"), "{}", String::from_utf8_lossy(&refused.stderr));

    infer_on_the_quick_models(tmp.path(), &a.join("models"));
    ablation_table_of_the_quick_run(tmp.path(), &a);
}

/// `eval ablation` on the quick run: one row per pair given, each scored on every test sequence.
fn ablation_table_of_the_quick_run(tmp: &Path, run: &Path) {
    let out = tmp.join("table4");
    let o = run_ok(hoi().args(["eval", "ablation", "--all-objects", "--sampler", "ddim:4", "--run"]).arg(run).arg("--data").arg(run.join("data"))
        .arg("--no-contact-guidance").arg(run.join("tracker")).arg("--out").arg(&out));
    let md = String::from_utf8_lossy(&o.stdout);
    for needle in ["| Succ | E_pos^obj (mm) | E_rot^obj (rad) | E_pos (mm) |", "| Full |", "| w.o. contact guidance |", "| w.o. fine-tune |"] {
        assert!(md.contains(needle), "Table 4 lacks `{needle}`:\n{md}");
    }
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap()).unwrap();
    let rows = json["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    for r in rows {
        assert_eq!(r["summary"]["sequences"], 4, "{r}");
    }
    let missing = hoi().args(["eval", "ablation", "--object", "nosuchobject", "--run"]).arg(run).arg("--data").arg(run.join("data")).output().unwrap();
    assert!(!missing.status.success() && String::from_utf8_lossy(&missing.stderr).contains("no sequence of nosuchobject"));
}

/// `infer` with the quick run's models: a dataset folder with the executed motion, the reference,
/// and figures consistent with what it wrote.
fn infer_on_the_quick_models(tmp: &Path, models: &Path) {
    let out = tmp.join("infer");
    let spec = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("assets/specs/carry_smallbox.json");
    let png = tmp.join("infer.png");
    let o = run_ok(hoi().args(["infer", "--sampler", "ddim", "--steps", "4", "--json", "--spec"]).arg(&spec).arg("--models").arg(models).arg("--out").arg(&out).arg("--png").arg(&png));
    let figures: serde_json::Value = serde_json::from_slice(&o.stdout).expect("--json prints the figures");
    let stored: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("infer.json")).unwrap()).unwrap();
    assert_eq!(figures, stored);
    assert_eq!(figures["frames"], 120);
    let executed = figures["simulated"]["frames"].as_u64().unwrap();
    assert!((1..=120).contains(&executed));
    assert_eq!(figures["generated"]["frames"], 120);
    assert_eq!(figures["simulated"]["waypoint_errors_m"].as_array().unwrap().len(), 3);
    assert_eq!(figures["termination"].is_null(), executed == 120);

    let info = run_ok(hoi().args(["data", "info"]).arg(&out));
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(text.contains("test: 1 sequences") && text.contains("smallbox"), "the executed motion reads back as a dataset:\n{text}");
    run_ok(hoi().args(["data", "info"]).arg(out.join("reference")));
    let frames_in_split = hoi_gpu::data::dataset::Dataset::open(&out).unwrap().test.total_frames();
    assert_eq!(frames_in_split as u64, executed);
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);

    let again = hoi().args(["infer", "--spec"]).arg(&spec).arg("--models").arg(models).arg("--out").arg(&out).output().unwrap();
    assert!(!again.status.success(), "infer must not overwrite its output without --force");

    // A mesh outside the catalogue is executed too (one box over its bounds).
    let dir = tmp.join("objspec");
    std::fs::create_dir_all(&dir).unwrap();
    let corners: Vec<String> = (0..8).map(|i| format!("v {} {} {}", if i & 4 == 0 { -0.15 } else { 0.15 }, if i & 2 == 0 { -0.15 } else { 0.15 }, if i & 1 == 0 { -0.1 } else { 0.1 })).collect();
    let faces = ["1 2 4 3", "5 7 8 6", "1 5 6 2", "3 4 8 7", "1 3 7 5", "2 6 8 4"];
    let obj = corners.join("\n") + "\n" + &faces.iter().map(|f| format!("f {f}")).collect::<Vec<_>>().join("\n") + "\n";
    std::fs::write(dir.join("crate.obj"), obj).unwrap();
    let mut spec_json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&spec).unwrap()).unwrap();
    spec_json["object"] = "crate.obj".into();
    spec_json["mass"] = 3.0.into();
    std::fs::write(dir.join("spec.json"), spec_json.to_string()).unwrap();
    let o = run_ok(hoi().args(["infer", "--sampler", "ddim", "--steps", "4", "--json", "--spec"]).arg(dir.join("spec.json")).arg("--models").arg(models).arg("--out").arg(dir.join("out")));
    let figures: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(figures["object"], "crate");
    assert!(figures["simulated"]["frames"].as_u64().unwrap() >= 1);
}

#[test]
fn config_errors_are_clear() {
    let tmp = tempfile::tempdir().unwrap();
    let printed = run_ok(hoi().args(["train", "--print-config"]));
    let mut config: serde_json::Value = serde_json::from_slice(&printed.stdout).expect("the defaults are JSON");
    let path = tmp.path().join("c.json");
    let check = |config: &serde_json::Value, expect: &str| {
        std::fs::write(&path, serde_json::to_string(config).unwrap()).unwrap();
        let o = hoi().args(["train", "--out"]).arg(tmp.path().join("run")).arg("--config").arg(&path).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(expect), "expected an error naming `{expect}`, got:\n{err}");
    };
    config["finetune"]["roundz"] = 3.into();
    check(&config, "unknown field `roundz`");
    config["finetune"].as_object_mut().unwrap().remove("roundz");
    config["finetune"]["sampler"] = "ddim50".into();
    check(&config, "finetune.sampler");
    config["finetune"]["sampler"] = "ddim:50".into();
    config["finetune"]["generated_share"] = 1.5.into();
    check(&config, "generated_share");
    let o = hoi().args(["train", "--quick", "--resume", "--out"]).arg(tmp.path().join("none")).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("holds no `hoi-gpu train` run"));
    assert!(!tmp.path().join("run").exists(), "a bad config must not create the run folder");
}
