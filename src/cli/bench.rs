//! `hoi-gpu bench ...`: throughput measurements of the project's hot paths.

use super::sim;

#[derive(clap::Subcommand)]
pub enum BenchCommand {
    /// Physics: env-steps/s and µs per physics step, with and without an object, 1 and all threads.
    Physics(sim::BenchPhysicsArgs),
}

pub fn run(c: BenchCommand) -> anyhow::Result<()> {
    match c {
        BenchCommand::Physics(a) => sim::bench_physics(a),
    }
}
