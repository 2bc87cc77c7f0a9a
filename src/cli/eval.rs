//! `hoi-gpu eval motion` (generation metrics of a prediction folder against a ground-truth folder)
//! and `hoi-gpu eval track` (tracking metrics of simulated motions against their references).

use super::SplitArg;
use clap::{Args, Subcommand};
use hoi_gpu::data::dataset::Dataset;
use hoi_gpu::eval::dataset_eval::{evaluate_motion, evaluate_tracking, Window};
use hoi_gpu::eval::report::{generation_table, physical_table, tracking_table};
use std::path::PathBuf;

#[derive(Args)]
pub struct EvalArgs {
    #[command(subcommand)]
    command: EvalCommand,
}

#[derive(Subcommand)]
enum EvalCommand {
    /// Generation metrics (METRICS.md) of predicted motions against the ground truth.
    Motion(MotionArgs),
    /// Tracking metrics of simulated motions against the references they tracked.
    Track(TrackArgs),
    /// Table 1 of the key-action generator (with baselines and oracles), the long-horizon table
    /// and the sampling speed.
    Generator(super::generator::EvalGeneratorArgs),
}

#[derive(Args)]
struct MotionArgs {
    /// Dataset folder with the predicted sequences (same names as the ground truth).
    #[arg(long)]
    pred: PathBuf,
    /// Dataset folder with the ground truth; its object meshes are used.
    #[arg(long)]
    gt: PathBuf,
    /// Print one JSON object with every metric (means, per sequence, warnings) instead of the table.
    #[arg(long)]
    json: bool,
    /// Which split of both folders to evaluate.
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
    /// Frames evaluated per sequence from frame 0 (the test protocol's 120); 0 = whole sequences.
    #[arg(long, default_value_t = 120)]
    frames: usize,
}

#[derive(Args)]
struct TrackArgs {
    /// Dataset folder with the simulated motions; their hand contact labels are the measured contacts.
    #[arg(long)]
    sim: PathBuf,
    /// Dataset folder with the reference motions that were tracked.
    #[arg(long = "ref")]
    reference: PathBuf,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    json: bool,
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
}

pub fn eval(a: EvalArgs) -> anyhow::Result<()> {
    match a.command {
        EvalCommand::Motion(m) => motion(m),
        EvalCommand::Track(t) => track(t),
        EvalCommand::Generator(g) => super::generator::eval_generator(g),
    }
}

fn motion(a: MotionArgs) -> anyhow::Result<()> {
    let pred = Dataset::open(&a.pred)?;
    let gt = Dataset::open(&a.gt)?;
    let window = if a.frames == 0 { Window::Whole } else { Window::First(a.frames) };
    let result = evaluate_motion(&pred, &gt, a.split.into(), window)?;
    for w in &result.warnings {
        eprintln!("warning: {w}");
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
        return Ok(());
    }
    println!("Generation metrics, {} split, {} sequences, {}:\n", result.split, result.sequences.len(), match window {
        Window::First(n) => format!("first {n} frames each"),
        Window::Whole => "whole sequences".to_string(),
    });
    let rows = vec![
        ("prediction".to_string(), serde_json::to_value(&result.mean)?),
        ("ground truth".to_string(), serde_json::to_value(&result.gt_mean)?),
    ];
    print!("{}", generation_table(&rows));
    println!();
    for n in &result.notes {
        println!("note: {n}");
    }
    Ok(())
}

fn track(a: TrackArgs) -> anyhow::Result<()> {
    let sim = Dataset::open(&a.sim)?;
    let reference = Dataset::open(&a.reference)?;
    let result = evaluate_tracking(&sim, &reference, a.split.into())?;
    for w in &result.warnings {
        eprintln!("warning: {w}");
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
        return Ok(());
    }
    println!("Tracking metrics, {} split:\n", result.split);
    print!("{}", tracking_table(&[("simulation".to_string(), &result.summary)]));
    println!("\nPhysical consistency:\n");
    let rows = vec![
        ("after tracking".to_string(), serde_json::to_value(&result.sim_physical)?),
        ("reference".to_string(), serde_json::to_value(&result.reference_physical)?),
    ];
    print!("{}", physical_table(&rows));
    Ok(())
}
