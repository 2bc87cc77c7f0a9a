//! `hoi-gpu skeleton`: inspect the body model. `hoi-gpu keyactions`: key-action statistics of a
//! dataset.

use super::SplitArg;
use anyhow::Context;
use hoi_gpu::data::dataset::{Dataset, SplitName, WINDOW_LEN};
use hoi_gpu::motion::keyactions::{ExtractOptions, KeyActionSummary, DEFAULT_THRESHOLD_M};
use hoi_gpu::motion::skeleton::{BodyShape, Skeleton, JOINT_NAMES, NUM_JOINTS, PARENTS};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct SkeletonArgs {
    /// Standing height (m).
    #[arg(long, default_value_t = 1.70)]
    height: f32,
    /// Print JSON instead of a markdown table.
    #[arg(long)]
    json: bool,
}

pub fn skeleton(a: SkeletonArgs) -> anyhow::Result<()> {
    anyhow::ensure!((1.0..=2.5).contains(&a.height), "--height {} m is outside 1.0..2.5 m", a.height);
    let s = Skeleton::from_shape(BodyShape { height_m: a.height, ..BodyShape::default() });
    let rest = s.rest_positions();
    let pelvis_z = s.pelvis_rest_height();
    if a.json {
        let joints: Vec<_> = (0..NUM_JOINTS)
            .map(|j| serde_json::json!({
                "index": j, "name": JOINT_NAMES[j], "parent": PARENTS[j],
                "offset_m": s.offsets[j].to_array(),
                "rest_height_m": pelvis_z + rest[j].z,
            }))
            .collect();
        println!("{}", serde_json::json!({"height_m": a.height, "pelvis_rest_height_m": pelvis_z, "joints": joints}));
        return Ok(());
    }
    println!("| idx | joint | parent | offset x, y, z (m) | rest height (m) |");
    println!("|---|---|---|---|---|");
    for j in 0..NUM_JOINTS {
        let o = s.offsets[j];
        let parent = PARENTS[j].map_or("-".to_string(), |p| JOINT_NAMES[p].to_string());
        println!("| {j} | {} | {parent} | {:.3}, {:.3}, {:.3} | {:.3} |", JOINT_NAMES[j], o.x, o.y, o.z, pelvis_z + rest[j].z);
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct KeyActionsArgs {
    /// Dataset folder (DATA.md layout).
    #[arg(long)]
    data: PathBuf,
    /// Only this sequence (looked up in both splits); default: every sequence of --split.
    #[arg(long)]
    sequence: Option<String>,
    /// Split to report when no --sequence is given.
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
    /// Extraction threshold on the weighted joint error (m); critical joints weigh 1.0, others 0.5.
    #[arg(long, default_value_t = DEFAULT_THRESHOLD_M)]
    threshold: f32,
    /// Upper bound on key frames per window (first, last and forced frames included).
    #[arg(long)]
    max_keys: Option<usize>,
    /// Frames of each window that are always keys, e.g. the waypoint frames `29,59,89,119`.
    #[arg(long, value_delimiter = ',')]
    force_frames: Vec<usize>,
    /// Window length (frames); windows are consecutive, a shorter tail is left out.
    #[arg(long, default_value_t = WINDOW_LEN)]
    window: usize,
    /// Print one JSON object instead of a markdown table.
    #[arg(long)]
    json: bool,
}

/// `hoi-gpu keyactions`: how many key frames each window needs and how well they reproduce it.
pub fn keyactions(a: KeyActionsArgs) -> anyhow::Result<()> {
    let ds = Dataset::open(&a.data)?;
    let opts = ExtractOptions { threshold_m: a.threshold, forced: a.force_frames.clone(), max_keys: a.max_keys, ..ExtractOptions::default() };
    let selected: Vec<(SplitName, usize)> = match &a.sequence {
        Some(name) => vec![ds.find(name)?],
        None => {
            let split = SplitName::from(a.split);
            anyhow::ensure!(!ds.split(split).is_empty(), "split `{}` of {} has no sequences", split_label(split), a.data.display());
            (0..ds.split(split).len()).map(|i| (split, i)).collect()
        }
    };
    let mut rows = Vec::new();
    let mut too_short = Vec::new();
    for (split, i) in selected {
        let s = ds.split(split);
        let meta = &s.sequences[i];
        let summary = KeyActionSummary::of_motion(s.sequence_frames(i), a.window, &opts)
            .with_context(|| format!("sequence {}", meta.name))?;
        match summary {
            Some(summary) => rows.push((meta.name.clone(), split, summary)),
            None => too_short.push(meta.name.clone()),
        }
    }
    let parts: Vec<KeyActionSummary> = rows.iter().map(|r| r.2.clone()).collect();
    let Some(total) = KeyActionSummary::combine(&parts) else {
        anyhow::bail!("no selected sequence has {} frames (the window length); pass a shorter --window", a.window);
    };
    if a.json {
        let sequences: Vec<_> = rows.iter().map(|(name, split, s)| summary_json(s, Some((name, *split)))).collect();
        let out = serde_json::json!({
            "threshold_m": a.threshold, "max_keys": a.max_keys, "force_frames": a.force_frames, "window": a.window,
            "sequences": sequences, "too_short": too_short, "total": summary_json(&total, None),
        });
        println!("{out}");
        return Ok(());
    }
    println!("Key actions: threshold {} m (weighted), window {} frames, forced frames {:?}, max keys {}",
        a.threshold, a.window, a.force_frames, a.max_keys.map_or("none".to_string(), |k| k.to_string()));
    println!();
    println!("| sequence | split | windows | keys/window (min-max) | compression (frames/key) | max joint err (m) | mean joint err (m) | max object err (m) | contact agreement |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for (name, split, s) in &rows {
        print_row(name, split_label(*split), s);
    }
    print_row("**all**", "", &total);
    if !too_short.is_empty() {
        println!();
        println!("Left out (shorter than {} frames): {}", a.window, too_short.join(", "));
    }
    Ok(())
}

fn split_label(s: SplitName) -> &'static str {
    match s {
        SplitName::Train => "train",
        SplitName::Test => "test",
    }
}

fn print_row(name: &str, split: &str, s: &KeyActionSummary) {
    println!("| {name} | {split} | {} | {:.2} ({}-{}) | {:.2} | {:.4} | {:.4} | {:.4} | {:.3} |",
        s.windows, s.keys_per_window(), s.min_keys_per_window, s.max_keys_per_window, s.compression_ratio(),
        s.max_joint_error_m, s.mean_joint_error_m, s.max_object_error_m, s.contact_agreement);
}

/// A summary as JSON, with the derived ratios and, for one sequence, its name and split.
fn summary_json(s: &KeyActionSummary, sequence: Option<(&String, SplitName)>) -> serde_json::Value {
    let mut v = serde_json::json!(s);
    v["keys_per_window"] = serde_json::json!(s.keys_per_window());
    v["compression_ratio"] = serde_json::json!(s.compression_ratio());
    if let Some((name, split)) = sequence {
        v["name"] = serde_json::json!(name);
        v["split"] = serde_json::json!(split_label(split));
    }
    v
}
