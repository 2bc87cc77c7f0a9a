//! `hoi-gpu baseline lin` (the Lin baseline as a prediction folder) and `hoi-gpu demo` (the
//! end-to-end pipeline with its report).

use super::SplitArg;
use clap::{Args, Subcommand};
use hoi_gpu::data::dataset::Dataset;
use hoi_gpu::motion::keyactions::DEFAULT_THRESHOLD_M;
use hoi_gpu::pipeline::baseline::{check_output_folder, key_count_table, split_label, write_lin, LinOptions};
use hoi_gpu::pipeline::demo::{run_demo, DemoOptions};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum BaselineCommand {
    /// GT key actions (condition frames 0, 29, 59, 89, 119 forced) interpolated back to dense
    /// frames, for the first 120 frames of every sequence; score it with `hoi-gpu eval motion`.
    Lin(LinArgs),
}

#[derive(Args)]
pub struct LinArgs {
    /// Ground-truth dataset folder (DATA.md layout).
    #[arg(long)]
    data: PathBuf,
    /// Output prediction folder (created; an existing dataset folder needs --force).
    #[arg(long)]
    out: PathBuf,
    /// Key-action threshold on the weighted joint error (m); critical joints weigh 1.0, others 0.5.
    #[arg(long, default_value_t = DEFAULT_THRESHOLD_M)]
    threshold: f32,
    /// Upper bound on keys per window, the 5 condition frames included.
    #[arg(long)]
    max_keys: Option<usize>,
    /// Split to predict.
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
    /// Overwrite an existing dataset folder at --out.
    #[arg(long)]
    force: bool,
    /// Print the key statistics as one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(command: BaselineCommand) -> anyhow::Result<()> {
    match command {
        BaselineCommand::Lin(a) => lin(a),
    }
}

fn lin(a: LinArgs) -> anyhow::Result<()> {
    let gt = Dataset::open(&a.data)?;
    check_output_folder(&a.out, &a.data, a.force)?;
    let opts = LinOptions { threshold_m: a.threshold, max_keys: a.max_keys, split: a.split.into() };
    let (_, lin) = write_lin(&gt, &a.out, &opts)?;
    if a.json {
        let out = serde_json::json!({ "options": lin.options, "stats": lin.stats, "sequences": lin.sequences, "out": a.out.display().to_string() });
        println!("{out}");
        return Ok(());
    }
    println!("Lin baseline of {} ({} split): threshold {} m, max keys {}; wrote {}\n",
        a.data.display(), split_label(opts.split), opts.threshold_m, opts.max_keys.map_or("none".to_string(), |k| k.to_string()), a.out.display());
    print!("{}", key_count_table(&[("Lin", &lin.stats)]));
    println!("\nscore it with: hoi-gpu eval motion --pred {} --gt {} --split {}", a.out.display(), a.data.display(), split_label(opts.split));
    Ok(())
}

#[derive(Args)]
pub struct DemoArgs {
    /// Output folder: data/, lin/, lin_conditions/, viz/, models/, report.md, report.json.
    #[arg(long)]
    out: PathBuf,
    /// Sequences to generate (default: the embedded default dataset; 17 with --quick).
    #[arg(long)]
    sequences: Option<usize>,
    /// Seed of the procedural dataset.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// A small dataset (one sequence per subject): a first look in seconds.
    #[arg(long)]
    quick: bool,
    /// Regenerate OUT/data even if it already holds a dataset (default: reuse it).
    #[arg(long)]
    fresh: bool,
    /// Models of the learned stage: a folder with `generator/` and `tracker/` (default: the
    /// shipped ones in assets/models; `hoi-gpu train` writes RUN/models).
    #[arg(long)]
    models: Option<PathBuf>,
}

/// `hoi-gpu demo`: every stage, then the report on stdout.
pub fn demo(a: DemoArgs) -> anyhow::Result<()> {
    let models = a.models.unwrap_or_else(hoi_gpu::pipeline::infer::default_models_dir);
    let opts = DemoOptions { out: a.out, sequences: a.sequences, seed: a.seed, quick: a.quick, fresh: a.fresh, models };
    let report = run_demo(&opts)?;
    print!("{}", report.markdown()?);
    eprintln!("wrote {} and {}", opts.out.join("report.md").display(), opts.out.join("report.json").display());
    Ok(())
}
