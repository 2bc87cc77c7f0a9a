//! The same seed gives byte-identical dataset files, also from `hoi-gpu data synth` on 1 and on 2
//! threads; another seed gives different data.

use hoi_gpu::data::dataset::Dataset;
use hoi_gpu::data::synth::write_dataset;
use std::path::Path;

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in ["", "objects"] {
        let mut entries: Vec<_> = std::fs::read_dir(dir.join(sub)).expect("read dir").map(|e| e.expect("entry").path()).filter(|p| p.is_file()).collect();
        entries.sort();
        for p in entries {
            out.push((p.strip_prefix(dir).expect("inside").display().to_string(), std::fs::read(&p).expect("read")));
        }
    }
    out
}

#[test]
fn same_seed_same_bytes_other_seed_other_frames() {
    let (a, b, c) = (tempfile::tempdir().expect("dir"), tempfile::tempdir().expect("dir"), tempfile::tempdir().expect("dir"));
    // Sequences 15 and 16 belong to subjects 16 and 17, so both splits are filled.
    let count = 18;
    let da = write_dataset(a.path(), 9, count, &|| ()).expect("dataset a");
    write_dataset(b.path(), 9, count, &|| ()).expect("dataset b");
    let dc = write_dataset(c.path(), 10, count, &|| ()).expect("dataset c");
    let (fa, fb) = (files(a.path()), files(b.path()));
    assert_eq!(fa.len(), fb.len());
    for ((na, ba), (nb, bb)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(ba == bb, "{na} differs between two runs with the same seed");
    }
    assert_eq!(da.train.len() + da.test.len(), count);
    assert!(!da.test.is_empty(), "subject 16/17 sequences go to the test split");
    assert!(da.test.sequences.iter().all(|m| m.subject >= 16) && da.train.sequences.iter().all(|m| m.subject <= 15));
    assert_ne!(da.train.frames, dc.train.frames, "another seed gives other motion");
    let reopened = Dataset::open(a.path()).expect("open");
    assert_eq!(reopened.info.seed, Some(9));
    assert!(reopened.info.generator.starts_with("hoi-gpu synth"));
    assert_eq!(reopened.train, da.train);
}

/// `hoi-gpu data synth` with rayon's pool limited to `threads`.
fn synth_cli(out: &Path, threads: usize) {
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_hoi-gpu"))
        .args(["data", "synth", "--out", out.to_str().expect("utf-8"), "--sequences", "18", "--seed", "3"])
        .env("RAYON_NUM_THREADS", threads.to_string())
        .output()
        .expect("run hoi-gpu");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
}

#[test]
fn data_synth_is_byte_identical_on_1_and_2_threads() {
    let dir = tempfile::tempdir().expect("dir");
    let (one, two) = (dir.path().join("one"), dir.path().join("two"));
    synth_cli(&one, 1);
    synth_cli(&two, 2);
    let (f1, f2) = (files(&one), files(&two));
    assert!(f1.len() > 3, "dataset files and object meshes written: {:?}", f1.iter().map(|f| &f.0).collect::<Vec<_>>());
    assert_eq!(f1.iter().map(|f| &f.0).collect::<Vec<_>>(), f2.iter().map(|f| &f.0).collect::<Vec<_>>());
    for ((name, a), (_, b)) in f1.iter().zip(&f2) {
        assert!(a == b, "{name} differs between 1 and 2 threads");
    }
}
