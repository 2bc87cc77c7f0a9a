//! `hoi-gpu train` without a subcommand: the whole method (see `pipeline::method`).

use anyhow::{Context, Result};
use clap::Args;
use hoi_gpu::gpu::Gpu;
use hoi_gpu::pipeline::method::{train_method, MethodConfig, MethodOptions, MODELS_FOLDER};
use std::path::PathBuf;

#[derive(Args)]
pub struct MethodArgs {
    /// Run folder: every stage's outputs, state.json, report.md/json, models/.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Config JSON (`--print-config` writes the defaults; unknown fields are an error).
    #[arg(long, conflicts_with = "quick")]
    config: Option<PathBuf>,
    /// Dataset folder (train and test splits) instead of the default procedural dataset.
    #[arg(long)]
    data: Option<PathBuf>,
    /// Continue the run in --out at the stage and step it was interrupted at.
    #[arg(long)]
    resume: bool,
    /// Every stage at toy size (minutes on a 2-core CPU): what CI and a first try use.
    #[arg(long)]
    quick: bool,
    /// Print the config (the defaults, or --quick's) as JSON and exit.
    #[arg(long)]
    print_config: bool,
    /// No progress output.
    #[arg(long)]
    quiet: bool,
}

pub fn run(a: MethodArgs) -> Result<()> {
    let config = match (&a.config, a.quick) {
        (Some(p), _) => MethodConfig::load(p)?,
        (None, true) => MethodConfig::quick(),
        (None, false) => MethodConfig::default(),
    };
    if a.print_config {
        println!("{}", serde_json::to_string_pretty(&config)?);
        return Ok(());
    }
    let out = a.out.context("give --out RUN (or a subcommand: `train generator`, `train tracker`)")?;
    let gpu = Gpu::new()?;
    let opts = MethodOptions { out: out.clone(), config, data: a.data, resume: a.resume, progress: !a.quiet };
    let state = train_method(&gpu, &opts)?;
    println!("finished {} stages; report: {}; models: {}", state.done.len(), out.join("report.md").display(), out.join(MODELS_FOLDER).display());
    Ok(())
}
