//! Command-line front end. One file per area; each defines its clap subcommands and a `run`.

use clap::{Parser, Subcommand};

mod bench;
mod motion;
mod parity;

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
    /// Cross-check a building block against another framework (see benches/peers).
    #[command(subcommand)]
    Parity(parity::ParityCommand),
    /// Performance benchmarks (kernels and the DiT).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Parses the arguments and runs the command; errors are printed with their causes.
pub fn run() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Skeleton(a) => motion::skeleton(a),
        Command::Parity(c) => parity::run(c),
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
