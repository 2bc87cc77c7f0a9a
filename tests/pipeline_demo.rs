//! `hoi-gpu demo --quick` end to end into a temporary folder: every stage's table in report.md,
//! consistent numbers in report.json, resume and --fresh, and stage-named errors.

use std::path::Path;
use std::process::{Command, Output};

fn hoi_gpu(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hoi-gpu")).args(args).output().expect("run hoi-gpu")
}

fn demo(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["demo", "--quick", "--out", out.to_str().expect("utf-8 temp path")];
    args.extend_from_slice(extra);
    hoi_gpu(&args)
}

fn report_json(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).expect("report.json")).expect("valid JSON")
}

fn modified(p: &Path) -> std::time::SystemTime {
    std::fs::metadata(p).and_then(|m| m.modified()).expect("mtime")
}

#[test]
fn quick_demo_reports_every_stage_and_resumes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("demo");
    let run = demo(&out, &[]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    for stage in ["gpu", "data", "check", "keyactions", "baseline", "views", "physics", "models"] {
        assert!(stderr.contains(&format!("{stage} done")), "progress names stage {stage}: {stderr}");
    }

    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert_eq!(String::from_utf8_lossy(&run.stdout), md, "stdout is the report");
    for needle in [
        "## 0. Compute adapter", "| adapter | type | backend |",
        "## 1. Data", "| train sequences | test sequences |",
        "## 2. Ground-truth quality", "| palms within 2 cm of the surface",
        "## 3. Key actions", "| train |", "| test |",
        "## 4. Lin baseline", "| T_s (mm) | T_e (mm) | T_xy (mm) |", "| Lin (GT keys, threshold 0.05 m) |", "| ground truth |",
        "## 5. Views", "_gt.png)", "_lin.png)", ".mcap",
        "## 6. Physics", "| survived (frames) |", "_sim.png)",
        "## 7. The shipped models", "| shipped generator, DDIM 50 |", "| shipped tracker, ground-truth references |", "| open-loop PD, ground-truth references |",
        "| shipped tracker executing the generated motions |", "_tracked.png)", "| `assets/specs/carry_smallbox.json` |", "spec_carry_smallbox_long.png)",
        "## Timings",
    ] {
        assert!(md.contains(needle), "report.md lacks `{needle}`:\n{md}");
    }

    let json = report_json(&out);
    assert_eq!(json["data"]["reused"], false);
    assert_eq!(json["data"]["train_sequences"], 30);
    assert_eq!(json["data"]["test_sequences"], 4);
    let lin = &json["baseline"][0];
    assert_eq!(lin["evaluation"]["sequences"].as_array().map(Vec::len), Some(4));
    for key in ["t_s_mm", "t_e_mm", "t_xy_mm"] {
        assert_eq!(lin["evaluation"]["mean"][key].as_f64(), Some(0.0), "{key}: condition frames are GT keys");
    }
    let (mpjpe, mpjpe_5) = (lin["evaluation"]["mean"]["mpjpe_mm"].as_f64().expect("MPJPE"), json["baseline"][1]["evaluation"]["mean"]["mpjpe_mm"].as_f64().expect("MPJPE"));
    assert!(mpjpe > 0.0 && mpjpe < mpjpe_5, "more keys, smaller error: {mpjpe} vs {mpjpe_5}");
    let views = &json["views"];
    for key in ["gt_png", "lin_png", "mcap"] {
        let file = out.join(views[key].as_str().expect("path"));
        let bytes = std::fs::read(&file).expect("view file");
        assert!(bytes.len() > 1000, "{} is too small", file.display());
    }
    assert_eq!(&std::fs::read(out.join(views["gt_png"].as_str().expect("path"))).expect("png")[..4], b"\x89PNG");
    assert_eq!(views["mcap_scenes"], views["frames"]);
    let replays = json["physics"]["replays"]["rows"].as_array().expect("replay rows");
    assert_eq!(replays.len(), 4, "every test sequence is replayed");
    for r in replays {
        let (survived, total) = (r["frames_survived"].as_u64().expect("frames"), r["frames_total"].as_u64().expect("frames"));
        assert!(survived >= 1 && survived <= total, "{r}");
        assert_eq!(r["termination"].is_null(), survived == total, "a replay ends early only by a termination rule: {r}");
    }
    assert!(out.join(json["physics"]["sim_png"].as_str().expect("path")).is_file());
    let models = &json["models"];
    for row in models["tracking"].as_array().expect("tracking rows") {
        assert_eq!(row[1]["sequences"], 4, "every test sequence is executed: {row}");
    }
    let specs = models["specs"].as_array().expect("spec runs");
    assert_eq!(specs.len(), 2, "both built-in specs run");
    for r in specs {
        let (asked, executed) = (r["report"]["frames"].as_u64().expect("frames"), r["report"]["simulated"]["frames"].as_u64().expect("frames"));
        assert!(executed >= 1 && executed <= asked && r["report"]["generated"]["frames"] == asked, "{r}");
        assert!(out.join(r["png"].as_str().expect("path")).is_file());
    }
    assert!(out.join(models["tracked_png"].as_str().expect("path")).is_file());

    // Resume: the dataset is reused, not rewritten.
    let data_file = out.join("data/test.safetensors");
    let (bytes, mtime) = (std::fs::read(&data_file).expect("data"), modified(&data_file));
    let again = demo(&out, &[]);
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    assert_eq!(report_json(&out)["data"]["reused"], true);
    assert_eq!(modified(&data_file), mtime, "the data folder is reused as is");
    assert_eq!(std::fs::read(&data_file).expect("data"), bytes);

    // --fresh regenerates it (same seed: same bytes).
    let fresh = demo(&out, &["--fresh"]);
    assert!(fresh.status.success(), "{}", String::from_utf8_lossy(&fresh.stderr));
    assert_eq!(report_json(&out)["data"]["reused"], false);
    assert_eq!(std::fs::read(&data_file).expect("data"), bytes, "the generator is deterministic");
}

#[test]
fn failing_stages_are_named_and_lose_nothing() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("demo");
    std::fs::create_dir_all(out.join("data")).expect("mkdir");
    std::fs::write(out.join("data/dataset.json"), "not json").expect("write");
    let broken = demo(&out, &[]);
    let err = String::from_utf8_lossy(&broken.stderr);
    assert!(!broken.status.success() && err.contains("demo stage `data` failed") && err.contains("--fresh"), "{err}");

    let out = dir.path().join("demo2");
    std::fs::create_dir_all(out.join("lin")).expect("mkdir");
    std::fs::write(out.join("lin/notes.txt"), "mine").expect("write");
    let clash = demo(&out, &[]);
    let err = String::from_utf8_lossy(&clash.stderr);
    assert!(!clash.status.success() && err.contains("demo stage `baseline` failed") && err.contains("not a dataset"), "{err}");
    assert_eq!(std::fs::read_to_string(out.join("lin/notes.txt")).expect("kept"), "mine");
    assert!(!out.join("report.md").exists(), "no report from a failed run");

    let none = demo(&dir.path().join("demo3"), &["--sequences", "0"]);
    assert!(!none.status.success() && String::from_utf8_lossy(&none.stderr).contains("at least 1"));
}
