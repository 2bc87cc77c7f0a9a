//! Command-line front end. One file per area; each defines its clap subcommands and a `run`.

use clap::{Parser, Subcommand};

mod gpu;
mod motion;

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
    /// Show the GPU adapter the engine uses, its limits and features, and run a self-test.
    Info(gpu::InfoArgs),
}

/// Parses the arguments and runs the command; errors are printed with their causes.
pub fn run() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Skeleton(a) => motion::skeleton(a),
        Command::Info(a) => gpu::info(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
