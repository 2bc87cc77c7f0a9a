//! `hoi-gpu task`: the tracking task's constants (reward, observation, termination) and the
//! observation layout they imply.

use hoi_gpu::sim::config::TaskConfig;
use hoi_gpu::sim::obs::ObsLayout;
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum TaskCommand {
    /// Print the task config as JSON (the defaults, or FILE after validation); edit and pass it back.
    Config(TaskArgs),
    /// Print the observation layout: every block with its offset and length.
    Layout(LayoutArgs),
}

#[derive(clap::Args)]
pub struct TaskArgs {
    /// JSON task config; missing fields take their defaults.
    #[arg(long)]
    config: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct LayoutArgs {
    #[command(flatten)]
    task: TaskArgs,
    /// Print JSON (one object with `obs_dim` and `blocks`) instead of a markdown table.
    #[arg(long)]
    json: bool,
}

pub fn run(command: TaskCommand) -> anyhow::Result<()> {
    match command {
        TaskCommand::Config(a) => {
            println!("{}", serde_json::to_string_pretty(&load(&a)?)?);
            Ok(())
        }
        TaskCommand::Layout(a) => layout(&load(&a.task)?, a.json),
    }
}

fn load(a: &TaskArgs) -> anyhow::Result<TaskConfig> {
    match &a.config {
        Some(path) => TaskConfig::load(path),
        None => Ok(TaskConfig::default()),
    }
}

fn layout(cfg: &TaskConfig, json: bool) -> anyhow::Result<()> {
    let layout = ObsLayout::new(cfg);
    if json {
        let blocks: Vec<_> = layout
            .blocks()
            .into_iter()
            .map(|(name, r)| serde_json::json!({"name": name, "offset": r.start, "len": r.len()}))
            .collect();
        println!("{}", serde_json::json!({"obs_dim": layout.dim, "blocks": blocks}));
        return Ok(());
    }
    println!("| block | offset | floats |");
    println!("|---|---|---|");
    for (name, r) in layout.blocks() {
        println!("| {name} | {} | {} |", r.start, r.len());
    }
    println!("| total (obs_dim) | | {} |", layout.dim);
    Ok(())
}
