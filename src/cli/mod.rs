//! Command-line front end. One file per area; each defines its clap subcommands and a `run`.

use clap::{Parser, Subcommand};
use hoi_gpu::data::dataset::SplitName;

mod bench;
mod data;
mod eval;
mod generator;
mod gpu;
mod infer;
mod method;
mod motion;
mod omomo;
mod parity;
mod pipeline;
mod rl;
mod sim;
mod task;
mod text;
mod viz;

#[derive(Parser)]
#[command(name = "hoi-gpu", version, about = "Physically realistic human-object interaction generation (SimGenHOI)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Top-level commands: one line per area.
#[derive(Subcommand)]
enum Command {
    /// Interaction datasets: generate (synth), summarise (info), measure quality (check),
    /// import OMOMO (import-omomo).
    #[command(subcommand)]
    Data(data::DataCommand),
    /// Print the skeleton (joint names, parents, rest offsets) of a body shape.
    Skeleton(motion::SkeletonArgs),
    /// Evaluate motions: generation metrics (`eval motion`) or tracking metrics (`eval track`).
    Eval(eval::EvalArgs),
    /// Extract key actions from a dataset's windows and report key counts and reconstruction error.
    Keyactions(motion::KeyActionsArgs),
    /// Baselines written as prediction folders (`baseline lin`: interpolated GT key actions).
    #[command(subcommand)]
    Baseline(pipeline::BaselineCommand),
    /// The end-to-end pipeline on the default procedural data: dataset, quality check, key
    /// actions, Lin baseline and its metrics, filmstrip and MCAP; writes OUT/report.md.
    Demo(pipeline::DemoArgs),
    /// Tracking task: reward/observation/termination config and the observation layout.
    #[command(subcommand)]
    Task(task::TaskCommand),
    /// Look at a sequence: MCAP for Foxglove, PNG filmstrip.
    #[command(subcommand)]
    Viz(viz::VizCommand),
    /// Show the GPU adapter the engine uses, its limits and features, and run a self-test.
    Info(gpu::InfoArgs),
    /// Cross-check a building block against another framework (see benches/peers).
    #[command(subcommand)]
    Parity(parity::ParityCommand),
    /// Physics simulation: PD standing test, open-loop replay of a sequence.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Generate interactions with the key-action generator: from a dataset split's conditions
    /// (--data) or from a task in a JSON file (--spec); writes a dataset folder.
    Generate(generator::GenerateArgs),
    /// Export models to other tools' formats (MJCF for MuJoCo).
    #[command(subcommand)]
    Export(sim::ExportCommand),
    /// Performance benchmarks: GPU kernels and the DiT (`kernels`), physics (`physics`).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Text conditioning: CLIP token ids and text embeddings of a local CLIP folder (`text embed`).
    #[command(subcommand)]
    Text(text::TextCommand),
    /// Train the whole method (`train --out RUN`: data, generator, tracker, rounds of mutual
    /// fine-tuning, report), or one learned part: `train generator`, `train tracker`.
    Train(TrainArgs),
    /// Track reference motions in physics with the trained policy (or `--open-loop`); writes the
    /// simulated motions as a dataset folder.
    Track(rl::TrackArgs),
    /// Generate a task from SPEC.json and execute it in physics with the tracker (Algorithm 1);
    /// writes the executed motion as a dataset folder with its figures.
    Infer(infer::InferArgs),
}

/// `hoi-gpu train`: the whole method, or one learned part with a subcommand.
#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
struct TrainArgs {
    #[command(subcommand)]
    part: Option<TrainCommand>,
    #[command(flatten)]
    method: method::MethodArgs,
}

/// `hoi-gpu train ...`: one subcommand per learned part.
#[derive(Subcommand)]
enum TrainCommand {
    /// Train the key-action generator (conditioned DiT, DDPM x0-prediction, L1) on a dataset's
    /// train split; checkpoints, curves and the model go to --out.
    Generator(generator::TrainGeneratorArgs),
    /// Train the contact-aware tracking policy with PPO on the train split's motions.
    Tracker(rl::TrainTrackerArgs),
}

/// Which split of a dataset folder a command reads (`--split`).
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum SplitArg {
    Train,
    Test,
}

impl From<SplitArg> for SplitName {
    fn from(s: SplitArg) -> SplitName {
        match s {
            SplitArg::Train => SplitName::Train,
            SplitArg::Test => SplitName::Test,
        }
    }
}

/// Parses the arguments and runs the command; errors are printed with their causes.
pub fn run() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Data(c) => data::run(c),
        Command::Skeleton(a) => motion::skeleton(a),
        Command::Eval(a) => eval::eval(a),
        Command::Keyactions(a) => motion::keyactions(a),
        Command::Task(c) => task::run(c),
        Command::Baseline(c) => pipeline::run(c),
        Command::Demo(a) => pipeline::demo(a),
        Command::Viz(c) => viz::run(c),
        Command::Info(a) => gpu::info(a),
        Command::Parity(c) => parity::run(c),
        Command::Sim(c) => sim::run_sim(c),
        Command::Export(c) => sim::run_export(c),
        Command::Generate(a) => generator::generate(a),
        Command::Bench(c) => bench::run(c),
        Command::Text(c) => text::run(c),
        Command::Train(TrainArgs { part: Some(TrainCommand::Generator(a)), .. }) => generator::train_generator_cli(a),
        Command::Train(TrainArgs { part: Some(TrainCommand::Tracker(a)), .. }) => rl::train_tracker_cmd(a),
        Command::Train(TrainArgs { part: None, method: a }) => method::run(a),
        Command::Track(a) => rl::track(a),
        Command::Infer(a) => infer::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
