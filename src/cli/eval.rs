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
    /// Table 4, the ablation: Full / w.o. key action / w.o. contact guidance / w.o. fine-tune,
    /// each pair generating and executing one object's test windows.
    Ablation(AblationArgs),
}

#[derive(Args)]
struct AblationArgs {
    /// A `hoi-gpu train` run: its models/ (Full) and generator/ + tracker/ (w.o. fine-tune).
    #[arg(long)]
    run: PathBuf,
    /// Dataset folder whose test split is used.
    #[arg(long)]
    data: PathBuf,
    /// A generator trained with `train generator --dense` (row w.o. key action).
    #[arg(long)]
    dense: Option<PathBuf>,
    /// A tracker trained with `train tracker --no-contact-guidance` (row w.o. contact guidance).
    #[arg(long)]
    no_contact_guidance: Option<PathBuf>,
    /// Objects whose test sequences are used (the paper: smallbox).
    #[arg(long, default_values_t = vec!["smallbox".to_string()], conflicts_with = "all_objects")]
    object: Vec<String>,
    /// Every test sequence instead.
    #[arg(long)]
    all_objects: bool,
    /// Sampler of the generated motions, e.g. ddim:50 or ddpm:200.
    #[arg(long, default_value = "ddim:50")]
    sampler: String,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also write the table to FILE.md and FILE.json.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Working folder for the generated and executed motions (default: RUN/ablation).
    #[arg(long)]
    work: Option<PathBuf>,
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
        EvalCommand::Ablation(a) => ablation(a),
    }
}

fn ablation(a: AblationArgs) -> anyhow::Result<()> {
    use hoi_gpu::pipeline::ablation::{ablation_table, rows_of_run, AblationOptions};
    let gpu = hoi_gpu::gpu::Gpu::new()?;
    let opts = AblationOptions {
        data: a.data,
        objects: if a.all_objects { Vec::new() } else { a.object },
        rows: rows_of_run(&a.run, a.dense.as_deref(), a.no_contact_guidance.as_deref()),
        sampling: hoi_gpu::diffusion::generate::GenerateOptions { sampler: hoi_gpu::diffusion::sampler::Sampler::parse_pair(&a.sampler)?, seed: a.seed, batch: 32 },
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        work: a.work.unwrap_or_else(|| a.run.join("ablation")),
    };
    let table = ablation_table(&gpu, &opts)?;
    let md = table.markdown();
    print!("{md}");
    if let Some(out) = &a.out {
        hoi_gpu::atomic_file::write_atomic(&out.with_extension("md"), md.as_bytes())?;
        hoi_gpu::atomic_file::write_atomic(&out.with_extension("json"), serde_json::to_string_pretty(&table)?.as_bytes())?;
    }
    Ok(())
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
