//! `hoi-gpu bench ...`: performance figures, one JSON object per line with `--json`.

use anyhow::Result;
use hoi_gpu::bench::kernels::{self, KernelBenchOptions};
use hoi_gpu::gpu::Gpu;
use serde_json::Value;

use super::sim;

#[derive(clap::Subcommand)]
pub enum BenchCommand {
    /// GPU kernels and the DiT: matmul GFLOPS (256³, 512³, 1024³ and the DiT's layer shapes),
    /// attention, a DiT training step (windows/s) and a 200-step DDPM sampling loop (s/window)
    /// for configs d512 and d256.
    Kernels(KernelsArgs),
    /// Physics: env-steps/s and µs per physics step, with and without an object, 1 and all threads.
    Physics(sim::BenchPhysicsArgs),
    /// PPO: rollout policy steps/s, update seconds and end-to-end training policy steps/s.
    Ppo(PpoArgs),
    /// Where a DiT step's (or a PPO iteration's) time goes: ms, share, GFLOPS and GB/s per op
    /// kind and per layer shape, with dispatch counts (every dispatch timed alone).
    Profile(ProfileArgs),
}

#[derive(clap::Args)]
pub struct ProfileArgs {
    /// DiT size: d512, d256, d128, d32 (not used by ppo).
    #[arg(long, default_value = "d512")]
    config: String,
    /// train (one DiT training step), sample (one denoising step) or ppo (one PPO iteration of
    /// `bench ppo`'s load with the default tracker network).
    #[arg(long, default_value = "train")]
    mode: String,
    /// Windows per step (ppo: environments).
    #[arg(long, default_value_t = hoi_gpu::bench::kernels::TRAIN_BATCH)]
    batch: usize,
    /// One JSON object per line instead of tables.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct PpoArgs {
    /// Environment counts to measure (default: 16 and 64).
    #[arg(long)]
    envs: Vec<usize>,
    /// Timed iterations per setting (after one warm-up iteration).
    #[arg(long, default_value_t = 2)]
    iterations: usize,
    /// Environments per rapier world (`train tracker --envs-per-world`).
    #[arg(long, default_value_t = 1)]
    envs_per_world: usize,
    /// One JSON object per line.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct KernelsArgs {
    /// One JSON object per line instead of a readable line.
    #[arg(long)]
    json: bool,
    /// Fewer repetitions and steps: a smoke run of every figure.
    #[arg(long)]
    quick: bool,
    /// Run only this benchmark (repeatable): matmul, attention, dit_train, dit_sample.
    #[arg(long)]
    only: Vec<String>,
    /// Run only this DiT config (repeatable): d512, d256.
    #[arg(long)]
    config: Vec<String>,
}

pub fn run(cmd: BenchCommand) -> Result<()> {
    match cmd {
        BenchCommand::Physics(a) => sim::bench_physics(a),
        BenchCommand::Ppo(a) => {
            let gpu = Gpu::new()?;
            let envs = if a.envs.is_empty() { vec![16, 64] } else { a.envs };
            let config = hoi_gpu::rl::train::TrainConfig { envs_per_world: a.envs_per_world, ..Default::default() };
            for n in envs {
                let line = hoi_gpu::bench::ppo::bench_ppo(&gpu, n, a.iterations, &config)?;
                println!("{}", if a.json { line.to_string() } else { readable(&line) });
            }
            Ok(())
        }
        BenchCommand::Profile(a) => {
            let gpu = Gpu::new()?;
            anyhow::ensure!(a.batch > 0, "--batch must be at least 1");
            let mode = hoi_gpu::bench::profile::ProfileMode::parse(&a.mode)?;
            let lines = hoi_gpu::bench::profile::profile(&gpu, &a.config, mode, a.batch)?;
            for line in &lines {
                println!("{}", if a.json { line.to_string() } else { profile_row(line, gpu.adapter_info().name.as_str()) });
            }
            Ok(())
        }
        BenchCommand::Kernels(a) => {
            let gpu = Gpu::new()?;
            if !a.json {
                println!("adapter: {}", gpu.adapter_info().name);
            }
            let opts = KernelBenchOptions { quick: a.quick, only: a.only, configs: a.config };
            kernels::run(&gpu, &opts, &mut |line| {
                if a.json {
                    println!("{line}");
                } else {
                    println!("{}", readable(&line));
                }
            })
        }
    }
}

/// `bench key=value ...` without the adapter (printed once above).
/// One readable line of a profile: the summary, or an op kind / shape row.
fn profile_row(line: &Value, adapter: &str) -> String {
    if line.get("bench").is_some() {
        return format!("profile {} {} batch {} on {adapter}: {} dispatches, unprofiled step {:.1} ms, profiled sum {:.1} ms\n{:<34} {:>22} {:>6} {:>9} {:>6} {:>8} {:>7}",
            line["config"].as_str().unwrap_or("?"), line["mode"].as_str().unwrap_or("?"), line["batch"], line["dispatches"], line["unprofiled_step_ms"].as_f64().unwrap_or(0.0), line["profiled_sum_ms"].as_f64().unwrap_or(0.0),
            "op", "shape (first params)", "calls", "ms", "share", "GFLOPS", "GB/s");
    }
    let shape = line.get("params").map_or("(all shapes)".to_string(), |p| p.to_string());
    let gflops = line["gflops"].as_f64().map_or("-".to_string(), |g| format!("{g:.1}"));
    format!("{:<34} {:>22} {:>6} {:>9.2} {:>5.1}% {:>8} {:>7.1}", line["op"].as_str().unwrap_or("?"), shape, line["dispatches"],
        line["ms"].as_f64().unwrap_or(0.0), 100.0 * line["share"].as_f64().unwrap_or(0.0), gflops, line["gb_per_s"].as_f64().unwrap_or(0.0))
}

fn readable(line: &Value) -> String {
    let Some(obj) = line.as_object() else { return line.to_string() };
    let mut parts = vec![obj.get("bench").and_then(Value::as_str).unwrap_or("?").to_string()];
    for (k, v) in obj.iter().filter(|(k, _)| *k != "bench" && *k != "adapter") {
        parts.push(match v {
            Value::Number(n) if n.is_f64() => format!("{k}={:.4}", n.as_f64().unwrap_or(f64::NAN)),
            Value::String(s) => format!("{k}={s}"),
            other => format!("{k}={other}"),
        });
    }
    parts.join(" ")
}
