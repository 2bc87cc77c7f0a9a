//! `hoi-gpu train tracker` (PPO) and `hoi-gpu track` (tracking references in physics).

use super::SplitArg;
use anyhow::{ensure, Context, Result};
use clap::Args;
use hoi_gpu::data::dataset::{Dataset, SplitName};
use hoi_gpu::gpu::Gpu;
use hoi_gpu::rl::session::{split_references, train_tracker, Budget, SessionOptions};
use hoi_gpu::rl::track::{track_references, write_tracks, Controller};
use hoi_gpu::rl::train::{TrainConfig, TrainedPolicy};
use hoi_gpu::sim::config::TaskConfig;
use std::path::PathBuf;

/// Where the shipped tracker lives (used when `--policy` is not given).
pub const SHIPPED_TRACKER: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/models/tracker");

#[derive(Args)]
pub struct TrainTrackerArgs {
    /// Dataset folder whose train split holds the reference motions.
    #[arg(long)]
    data: PathBuf,
    /// Run folder: checkpoint (tracker.safetensors, policy.safetensors), curves.json/.mcap/.png.
    #[arg(long)]
    out: PathBuf,
    /// Wall-clock budget of this session in minutes (stops at a checkpoint boundary).
    #[arg(long, conflicts_with = "iterations")]
    minutes: Option<f64>,
    /// Total PPO iterations of the run (a resumed run continues up to this many).
    #[arg(long)]
    iterations: Option<u64>,
    /// Parallel environments.
    #[arg(long)]
    envs: Option<usize>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue the run in --out from its checkpoint.
    #[arg(long)]
    resume: bool,
    /// The ablation: no contact-guidance observation terms and no contact reward (w_jc = 0).
    #[arg(long)]
    no_contact_guidance: bool,
    /// Task config JSON (`hoi-gpu task config` prints the defaults).
    #[arg(long)]
    task: Option<PathBuf>,
    /// A prediction folder whose test-split motions are added to the references.
    #[arg(long)]
    refs: Option<PathBuf>,
    /// PPO/network config JSON (fields of `TrainConfig`; `--print-config` shows the defaults).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print the training config as JSON and exit.
    #[arg(long)]
    print_config: bool,
    /// Physics worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Environments per rapier world (default 1; 8 costs ~60 % of the physics per environment,
    /// but an environment's motion then depends on the others of its world).
    #[arg(long)]
    envs_per_world: Option<usize>,
    /// PHC's network size [1024, 512] instead of the default [256, 128].
    #[arg(long)]
    phc_network: bool,
    /// Failure-weighted episode starts with their default settings (`hard_starts` in the
    /// config JSON sets them): 2 s bins of each reference drawn more often the more often the
    /// policy's episodes from them end within 1 s.
    #[arg(long)]
    hard_starts: bool,
}

#[derive(Args)]
pub struct TrackArgs {
    /// Run folder or checkpoint of the policy (default: the shipped tracker).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Dataset folder with the reference motions.
    #[arg(long = "ref")]
    reference: PathBuf,
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
    /// Track only this sequence.
    #[arg(long)]
    sequence: Option<String>,
    /// Output dataset folder of the simulated motions (plus tracking.json).
    #[arg(long)]
    out: PathBuf,
    /// Overwrite --out when it already holds a dataset.
    #[arg(long)]
    force: bool,
    /// Print the tracking report as JSON.
    #[arg(long)]
    json: bool,
    /// No policy: open-loop PD replay of the references (the baseline) through the same path.
    #[arg(long, conflicts_with = "policy")]
    open_loop: bool,
    /// No policy and no PD: the body moves along each reference exactly (kinematic bodies) and
    /// only the object is simulated, a perfect (and rigid) tracker of the body. What it keeps of
    /// the object is what the reference's own trajectories do to it in this physics.
    #[arg(long, conflicts_with_all = ["policy", "open_loop"])]
    kinematic_body: bool,
    /// Task config JSON (default: the one the policy was trained with).
    #[arg(long)]
    task: Option<PathBuf>,
    /// References simulated at once.
    #[arg(long, default_value_t = 48)]
    envs: usize,
    #[arg(long)]
    threads: Option<usize>,
    /// Also write a Foxglove MCAP of the first tracked sequence: simulated motion and reference ghost.
    #[arg(long)]
    mcap: Option<PathBuf>,
}

fn all_cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}


fn train_config(a: &TrainTrackerArgs) -> Result<TrainConfig> {
    let mut c = match &a.config {
        Some(p) => serde_json::from_str(&std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?)
            .with_context(|| format!("{} is not a valid training config (see --print-config)", p.display()))?,
        None => TrainConfig::default(),
    };
    if let Some(p) = &a.task {
        c.task = TaskConfig::load(p)?;
    }
    if a.no_contact_guidance {
        c.task.guided_contacts.clear();
        c.task.reward.contact = 0.0;
    }
    if a.phc_network {
        c.policy = hoi_gpu::rl::policy::PolicyConfig::phc();
    }
    if a.hard_starts && c.hard_starts.is_none() {
        c.hard_starts = Some(hoi_gpu::sim::start_sampler::HardStartConfig::default());
    }
    if let Some(n) = a.envs {
        c.envs = n;
    }
    if let Some(k) = a.envs_per_world {
        c.envs_per_world = k;
    }
    c.seed = a.seed;
    c.threads = a.threads.unwrap_or_else(all_cores);
    c.validate()?;
    Ok(c)
}

pub fn train_tracker_cmd(a: TrainTrackerArgs) -> Result<()> {
    let config = train_config(&a)?;
    if a.print_config {
        println!("{}", serde_json::to_string_pretty(&config)?);
        return Ok(());
    }
    let budget = match (a.minutes, a.iterations) {
        (Some(m), None) => {
            ensure!(m.is_finite() && m > 0.0, "--minutes {m} must be positive");
            Budget::Minutes(m)
        }
        (None, Some(n)) => Budget::Iterations(n),
        _ => anyhow::bail!("give the training budget: --minutes M or --iterations N"),
    };
    let gpu = Gpu::new()?;
    eprintln!("adapter: {}; {} envs × {} steps per iteration, network {:?}", gpu.adapter_info().name, config.envs, config.horizon, config.policy.hidden);
    let opts = SessionOptions { data: a.data, refs: a.refs, out: a.out.clone(), budget, resume: a.resume, config, progress: true };
    let t = train_tracker(&gpu, &opts)?;
    println!("trained {} iterations ({} policy steps, {:.0} s); checkpoint in {}", t.iteration, t.policy_steps, t.seconds, a.out.display());
    Ok(())
}

pub fn track(a: TrackArgs) -> Result<()> {
    let ds = Dataset::open(&a.reference)?;
    let split: SplitName = a.split.into();
    hoi_gpu::pipeline::baseline::check_output_folder(&a.out, &a.reference, a.force)?;
    let gpu;
    let policy = if a.open_loop || a.kinematic_body {
        None
    } else {
        gpu = Gpu::new()?;
        let path = a.policy.clone().unwrap_or_else(|| PathBuf::from(SHIPPED_TRACKER));
        Some(TrainedPolicy::load(&gpu, &path)?)
    };
    let task = match (&a.task, &policy) {
        (Some(p), _) => TaskConfig::load(p)?,
        (None, Some(p)) => p.config.task.clone(),
        (None, None) => TaskConfig::default(),
    };
    let s = ds.split(split);
    let picked: Vec<usize> = match &a.sequence {
        Some(name) => vec![s.find(name).with_context(|| format!("no sequence `{name}` in the {} split of {}", hoi_gpu::pipeline::baseline::split_label(split), a.reference.display()))?],
        None => (0..s.len()).collect(),
    };
    ensure!(!picked.is_empty(), "the {} split of {} is empty", hoi_gpu::pipeline::baseline::split_label(split), a.reference.display());
    let all = split_references(&ds, split, &task)?;
    let refs: Vec<_> = picked.iter().map(|&i| all[i].clone()).collect();
    let (controller, label) = match &policy {
        Some(p) => (Controller::Policy(p), format!("policy {}", a.policy.as_ref().map_or(SHIPPED_TRACKER.to_string(), |p| p.display().to_string()))),
        None if a.kinematic_body => (Controller::KinematicBody, "kinematic body (the reference's poses; the object simulated)".to_string()),
        None => (Controller::OpenLoop, "open-loop PD replay".to_string()),
    };
    let tracks = track_references(&controller, &refs, &task, a.envs, a.threads.unwrap_or_else(all_cores))?;
    if let Some(path) = &a.mcap {
        hoi_gpu::rl::track::write_ghost_mcap(path, &ds, split, picked[0], &tracks[0].1)?;
    }
    let report = write_tracks(&ds, split, &picked, tracks, &label, &a.out)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for r in &report.sequences {
            println!("{:<28} {:>5}/{:<5} frames  {}", r.name, r.frames_tracked, r.frames_total, r.termination.as_deref().unwrap_or("tracked to the end"));
        }
        println!("{} sequences, {} tracked to the end, mean tracked fraction {:.1} %; wrote {}", report.sequences.len(), report.completed, 100.0 * report.mean_tracked_fraction, a.out.display());
    }
    Ok(())
}
