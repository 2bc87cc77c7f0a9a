//! Command-line front end. One file per area; each defines its clap subcommands and a `run`.

use clap::{Parser, Subcommand};

mod bench;
mod motion;
mod sim;
mod task;

#[derive(Parser)]
#[command(name = "hoi-gpu", version, about = "Physically realistic human-object interaction generation (SimGenHOI)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Top-level commands: one line per area.
#[derive(Subcommand)]
enum Command {
    /// Print the skeleton (joint names, parents, rest offsets) of a body shape.
    Skeleton(motion::SkeletonArgs),
    /// Extract key actions from a dataset's windows and report key counts and reconstruction error.
    Keyactions(motion::KeyActionsArgs),
    /// Tracking task: reward/observation/termination config and the observation layout.
    #[command(subcommand)]
    Task(task::TaskCommand),
    /// Physics simulation: PD standing test, open-loop replay of a sequence.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Export models to other tools' formats (MJCF for MuJoCo).
    #[command(subcommand)]
    Export(sim::ExportCommand),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Parses the arguments and runs the command; errors are printed with their causes.
pub fn run() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Skeleton(a) => motion::skeleton(a),
        Command::Keyactions(a) => motion::keyactions(a),
        Command::Task(c) => task::run(c),
        Command::Sim(c) => sim::run_sim(c),
        Command::Export(c) => sim::run_export(c),
        Command::Bench(c) => bench::run(c),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
