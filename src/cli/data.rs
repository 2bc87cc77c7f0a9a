//! `hoi-gpu data`: generate a synthetic interaction dataset, summarise a dataset folder, and
//! measure its quality.

use anyhow::{ensure, Context, Result};
use hoi_gpu::data::dataset::{Dataset, SequenceMeta, Split};
use hoi_gpu::data::synth::generate::MAX_SEQUENCES;
use hoi_gpu::eval::dataset_quality::{measure_dataset, DatasetQuality, SequenceQuality, BODY_OVERLAP_TOLERANCE_M};
use hoi_gpu::data::synth::{write_dataset, DEFAULT_SEQUENCES};
use hoi_gpu::motion::skeleton::JOINT_NAMES;
use serde_json::json;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Subcommand)]
pub enum DataCommand {
    /// Generate the procedural interaction dataset (subjects 1-15 train, 16-17 test).
    Synth(SynthArgs),
    /// Counts per split, object, subject and kind; frames and hours.
    Info(InfoArgs),
    /// Quality report (METRICS.md FS, H_feet, P_hand, C_% averaged over whole sequences; palms on
    /// the surface, object above the floor, joint speeds, stance-foot slide).
    Check(CheckArgs),
    /// Import OMOMO sequences (npz files from tools/omomo_to_npz.py) into a dataset folder.
    ImportOmomo(super::omomo::ImportOmomoArgs),
}

#[derive(clap::Args)]
pub struct SynthArgs {
    /// Output dataset folder (created; must be empty or an existing dataset with --force).
    #[arg(long)]
    out: PathBuf,
    /// Number of sequences (default: every (object, kind) pair for every subject).
    #[arg(long, default_value_t = DEFAULT_SEQUENCES)]
    sequences: usize,
    /// Seed; the same seed gives byte-identical files.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Overwrite an existing dataset folder.
    #[arg(long)]
    force: bool,
}

#[derive(clap::Args)]
pub struct InfoArgs {
    /// Dataset folder.
    dir: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Which split(s) to check.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitChoice {
    Train,
    Test,
    All,
}

#[derive(clap::Args)]
pub struct CheckArgs {
    /// Dataset folder.
    dir: PathBuf,
    #[arg(long, value_enum, default_value_t = SplitChoice::Test)]
    split: SplitChoice,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(command: DataCommand) -> Result<()> {
    match command {
        DataCommand::Synth(a) => synth(a),
        DataCommand::Info(a) => info(a),
        DataCommand::Check(a) => check(a),
        DataCommand::ImportOmomo(a) => super::omomo::import_omomo(a),
    }
}

fn synth(a: SynthArgs) -> Result<()> {
    ensure!(a.sequences >= 1, "--sequences must be at least 1 (the default dataset has {DEFAULT_SEQUENCES})");
    ensure!(a.sequences <= MAX_SEQUENCES, "--sequences {} is more than the limit of {MAX_SEQUENCES}", a.sequences);
    Dataset::check_output_folder(&a.out, a.force)?;
    let bar = indicatif::ProgressBar::new(a.sequences as u64);
    bar.set_style(indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} sequences, {elapsed} elapsed, eta {eta}")
        .context("progress bar template")?);
    let started = Instant::now();
    let ds = write_dataset(&a.out, a.seed, a.sequences, &|| bar.inc(1))?;
    bar.finish_and_clear();
    let frames = ds.train.total_frames() + ds.test.total_frames();
    println!("wrote {} ({} train + {} test sequences, {frames} frames, {:.2} h, {:.1} MB) in {:.1} s",
        a.out.display(), ds.train.len(), ds.test.len(), hours(frames), folder_bytes(&a.out)? as f64 / 1e6, started.elapsed().as_secs_f64());
    Ok(())
}

fn folder_bytes(dir: &Path) -> Result<u64> {
    let mut total = 0;
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let meta = entry.metadata()?;
        total += if meta.is_dir() { folder_bytes(&entry.path())? } else { meta.len() };
    }
    Ok(total)
}

fn hours(frames: usize) -> f64 {
    frames as f64 / 30.0 / 3600.0
}

/// Sequence counts by a key, plus frames per split.
fn split_summary(split: &Split) -> serde_json::Value {
    fn count<K: Ord>(split: &Split, key: impl Fn(&SequenceMeta) -> K) -> BTreeMap<K, usize> {
        let mut m = BTreeMap::new();
        for s in &split.sequences {
            *m.entry(key(s)).or_insert(0) += 1;
        }
        m
    }
    let frames = split.total_frames();
    json!({
        "sequences": split.len(),
        "frames": frames,
        "hours": hours(frames),
        "objects": count(split, |s| s.object.clone()),
        "subjects": count(split, |s| s.subject),
        "kinds": count(split, |s| s.kind.clone().unwrap_or_else(|| "unknown".into())),
    })
}

fn info(a: InfoArgs) -> Result<()> {
    let ds = Dataset::open(&a.dir)?;
    let summary = json!({
        "dir": a.dir.display().to_string(),
        "generator": ds.info.generator,
        "seed": ds.info.seed,
        "split_rule": ds.info.split_rule,
        "train": split_summary(&ds.train),
        "test": split_summary(&ds.test),
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    let seed = ds.info.seed.map_or("none".to_string(), |s| s.to_string());
    println!("{} ({}, seed {seed}; {})", a.dir.display(), ds.info.generator, ds.info.split_rule);
    for name in ["train", "test"] {
        let s = &summary[name];
        println!("{name}: {} sequences, {} frames, {:.2} h", s["sequences"], s["frames"], s["hours"].as_f64().unwrap_or(0.0));
        for key in ["objects", "subjects", "kinds"] {
            let prefix = if key == "subjects" { "sub" } else { "" };
            let mut parts: Vec<(String, String)> = s[key].as_object().map(|m| m.iter().map(|(k, v)| (k.clone(), v.to_string())).collect()).unwrap_or_default();
            parts.sort_by_key(|(k, _)| (k.parse::<u32>().unwrap_or(0), k.clone()));
            let parts: Vec<String> = parts.iter().map(|(k, v)| format!("{prefix}{k} {v}")).collect();
            println!("  {key}: {}", parts.join(", "));
        }
    }
    Ok(())
}

/// (body name, frames) of every body that was the deepest overlap in some frame.
fn overlap_by_body(q: &SequenceQuality) -> BTreeMap<&'static str, usize> {
    q.overlap_frames_by_body.iter().enumerate().filter(|(_, n)| **n > 0).map(|(j, n)| (JOINT_NAMES[j], *n)).collect()
}

fn check(a: CheckArgs) -> Result<()> {
    let ds = Dataset::open(&a.dir)?;
    let splits: Vec<&Split> = match a.split {
        SplitChoice::Train => vec![&ds.train],
        SplitChoice::Test => vec![&ds.test],
        SplitChoice::All => vec![&ds.train, &ds.test],
    };
    let n: usize = splits.iter().map(|s| s.len()).sum();
    ensure!(n > 0, "the {:?} split of {} has no sequences", a.split, a.dir.display());
    let DatasetQuality { sequences, quality: total, physical, objects, kinds } = measure_dataset(&ds, &splits)?;
    let (fs_mm, h_feet_mm, p_hand_mm, c_percent) = (physical.fs_mm, physical.h_feet_mm, physical.p_hand_mm, physical.c_percent);
    let report = json!({
        "split": format!("{:?}", a.split).to_lowercase(),
        "sequences": sequences,
        "fs_mm": fs_mm,
        "h_feet_mm": h_feet_mm,
        "p_hand_mm": p_hand_mm,
        "c_percent": c_percent,
        "palm_within_2cm_fraction": total.palm_fraction(),
        "contact_frames": total.contact_frames,
        "max_palm_distance_m": total.max_palm_distance_m,
        "min_object_height_m": total.min_object_height_m,
        "max_joint_speed_mps": total.max_joint_speed_mps,
        "max_joint_jump_m": total.max_joint_jump_m,
        "fastest_joint": JOINT_NAMES[total.fastest_joint],
        "max_object_jump_m": total.max_object_jump_m,
        "max_stance_slide_m": total.max_stance_slide_m,
        "max_bone_error_m": total.max_bone_error_m,
        "overlap_measured_sequences": total.overlap_measured_sequences,
        "body_overlap_frames": total.body_overlap_frames,
        "body_overlap_sequences": total.body_overlap_sequences,
        "max_body_overlap_m": total.max_body_overlap_m,
        "deepest_overlap_body": JOINT_NAMES[total.deepest_overlap_body],
        "overlap_frames_by_body": overlap_by_body(&total),
        "free_hand_overlap_frames": total.free_hand_overlap_frames,
        "free_hand_overlap_sequences": total.free_hand_overlap_sequences,
        "max_free_hand_overlap_m": total.max_free_hand_overlap_m,
        "objects": objects,
        "kinds": kinds,
    });
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!("quality of {} ({} split, {} sequences)", a.dir.display(), report["split"].as_str().unwrap_or(""), sequences);
    println!("| measure | value |\n|---|---|");
    println!("| FS, ground truth (mm/frame, height-weighted; OMOMO mocap ~3) | {fs_mm:.3} |");
    println!("| H_feet, floor height from the toes (mm) | {h_feet_mm:.2} |");
    println!("| P_hand, hand penetration (mm) | {p_hand_mm:.3} |");
    println!("| C_%, frames with a palm within 5 cm of the object | {c_percent:.3} |");
    println!("| palms within 2 cm of the surface (fraction of {} contact frames) | {:.4} |", total.contact_frames, total.palm_fraction());
    println!("| max palm-surface distance in contact (mm) | {:.1} |", total.max_palm_distance_m * 1000.0);
    println!("| min object height above the floor (mm) | {:.2} |", total.min_object_height_m * 1000.0);
    println!("| max joint speed (m/s) | {:.2} ({}) |", total.max_joint_speed_mps, JOINT_NAMES[total.fastest_joint]);
    println!("| max frame-to-frame joint jump (m) | {:.3} |", total.max_joint_jump_m);
    println!("| max frame-to-frame object move (m) | {:.3} |", total.max_object_jump_m);
    println!("| max stance-foot slide per frame (mm) | {:.4} |", total.max_stance_slide_m * 1000.0);
    println!("| max bone length error (mm) | {:.4} |", total.max_bone_error_m * 1000.0);
    if total.overlap_measured_sequences == 0 {
        println!("| bodies other than the hands inside the object | not measured (no catalogue object, so no collision model) |");
    } else {
        println!(
            "| bodies other than the hands > {:.0} mm inside the object (frames / sequences, of {} with a collision model) | {} / {} |",
            BODY_OVERLAP_TOLERANCE_M * 1000.0,
            total.overlap_measured_sequences,
            total.body_overlap_frames,
            total.body_overlap_sequences
        );
        println!("| deepest such overlap (mm) | {:.1} ({}) |", total.max_body_overlap_m * 1000.0, JOINT_NAMES[total.deepest_overlap_body]);
        let by_body: Vec<String> = overlap_by_body(&total).iter().map(|(name, n)| format!("{name} {n}")).collect();
        println!(
            "| hand blocks > {:.0} mm inside the object with their contact label off (frames / sequences; reaches and releases through it) | {} / {} |",
            BODY_OVERLAP_TOLERANCE_M * 1000.0,
            total.free_hand_overlap_frames,
            total.free_hand_overlap_sequences
        );
        println!("| deepest such hand overlap (mm) | {:.1} |", total.max_free_hand_overlap_m * 1000.0);
        if !by_body.is_empty() {
            println!("overlap frames by deepest body: {}", by_body.join(", "));
        }
    }
    println!("objects ({}): {}", objects.len(), objects.join(", "));
    println!("kinds ({}): {}", kinds.len(), kinds.join(", "));
    Ok(())
}
