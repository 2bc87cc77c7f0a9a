//! `hoi-gpu sim stand|replay`, `hoi-gpu export mjcf` and `hoi-gpu bench physics`.

use anyhow::{anyhow, Context, Result};
use hoi_gpu::data::dataset::Dataset;
use hoi_gpu::eval::dataset_eval::decode_frames;
use hoi_gpu::geometry::objects;
use hoi_gpu::io::mcap::{write_sequence, RecordingInfo};
use hoi_gpu::io::view::{MeshRef, SequenceView};
use hoi_gpu::motion::skeleton::{BodyShape, Skeleton};
use hoi_gpu::sim::config::TaskConfig;
use hoi_gpu::sim::humanoid::HumanoidDesc;
use hoi_gpu::sim::mjcf;
use hoi_gpu::sim::pd::PdMode;
use hoi_gpu::sim::runs;
use hoi_gpu::sim::termination::Mode;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(clap::Subcommand)]
pub enum SimCommand {
    /// Hold the rest pose with PD from a standing start; print the root height over time.
    Stand(StandArgs),
    /// Open-loop PD tracking of a dataset sequence (no policy): how long until termination, and
    /// an MCAP of the simulated motion.
    Replay(ReplayArgs),
}

#[derive(clap::Subcommand)]
pub enum ExportCommand {
    /// Write the humanoid as MJCF (MuJoCo's XML): free root, 23 ball joints with PD gains.
    Mjcf(MjcfArgs),
}

/// Which body to build: a height, a dataset subject, or an MJCF file.
#[derive(clap::Args)]
pub struct BodyArgs {
    /// Standing height of a neutral-proportion body (m).
    #[arg(long, default_value_t = 1.70)]
    height: f32,
    /// Subject number: the skeleton of that subject's first sequence in --data.
    #[arg(long, requires = "data")]
    subject: Option<u32>,
    /// Dataset folder for --subject.
    #[arg(long)]
    data: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct MjcfArgs {
    #[command(flatten)]
    body: BodyArgs,
    /// Output file (.xml).
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
pub struct StandArgs {
    #[arg(long, default_value_t = 10.0)]
    seconds: f32,
    #[command(flatten)]
    body: BodyArgs,
    /// Load the humanoid from this MJCF file (as written by `export mjcf`) instead.
    #[arg(long, conflicts_with_all = ["subject", "data"])]
    mjcf: Option<PathBuf>,
    /// PD law: soft (default), motor, or explicit:N (N sub-steps per physics step).
    #[arg(long, default_value = "soft")]
    pd: String,
    /// End with one JSON object (`fell`, `min_root_height_m`, ...) instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct ReplayArgs {
    /// Dataset folder.
    #[arg(long)]
    data: PathBuf,
    /// Sequence name.
    #[arg(long)]
    sequence: String,
    /// Where to write the simulated motion (MCAP, Foxglove scene).
    #[arg(long)]
    out: Option<PathBuf>,
    /// PD law: soft (default), motor, or explicit:N; or kinematic: no PD, the body moved along
    /// the reference exactly and only the object simulated.
    #[arg(long, default_value = "soft")]
    pd: String,
    /// Termination rules: evaluation (mean body distance > 0.5 m, object > 0.25 m) or training.
    #[arg(long, default_value = "evaluation")]
    rules: String,
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct BenchPhysicsArgs {
    /// Environments stepped together.
    #[arg(long, default_value_t = 16)]
    envs: usize,
    /// Policy steps (4 physics steps each) per measurement. With 150 (0.3 s per figure on 2
    /// cores) the 2-thread speed-up scattered from 1.54× to 1.90× between back-to-back runs.
    #[arg(long, default_value_t = 1000)]
    steps: usize,
    /// Threads of the "all threads" runs (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// Environments per rapier world (`train tracker --envs-per-world`).
    #[arg(long, default_value_t = 1)]
    envs_per_world: usize,
    /// One JSON object per line.
    #[arg(long)]
    json: bool,
}

pub fn run_sim(c: SimCommand) -> Result<()> {
    match c {
        SimCommand::Stand(a) => stand(a),
        SimCommand::Replay(a) => replay(a),
    }
}

pub fn run_export(c: ExportCommand) -> Result<()> {
    match c {
        ExportCommand::Mjcf(a) => {
            let h = HumanoidDesc::from_skeleton(&skeleton(&a.body)?);
            let text = mjcf::write(&h);
            hoi_gpu::atomic_file::write_atomic(&a.out, text.as_bytes()).with_context(|| format!("writing {}", a.out.display()))?;
            println!("wrote {} ({} bodies, {:.1} kg)", a.out.display(), h.bodies.len(), h.total_mass_kg());
            Ok(())
        }
    }
}

fn skeleton(b: &BodyArgs) -> Result<Skeleton> {
    anyhow::ensure!((1.0..=2.5).contains(&b.height), "--height {} m is outside 1.0..2.5 m", b.height);
    match (b.subject, &b.data) {
        (Some(k), Some(dir)) => {
            let ds = Dataset::open(dir)?;
            let meta = ds.train.sequences.iter().chain(&ds.test.sequences).find(|m| m.subject == k);
            Ok(meta.ok_or_else(|| anyhow!("dataset {} has no sequence of subject {k}", dir.display()))?.skeleton())
        }
        _ => Ok(Skeleton::from_shape(BodyShape { height_m: b.height, ..BodyShape::default() })),
    }
}

fn read_mjcf(path: &Path) -> Result<HumanoidDesc> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    mjcf::read(&text).with_context(|| format!("loading the humanoid from {}", path.display()))
}

fn stand(a: StandArgs) -> Result<()> {
    let pd = PdMode::parse(&a.pd)?;
    let h = match &a.mjcf {
        Some(p) => read_mjcf(p)?,
        None => HumanoidDesc::from_skeleton(&skeleton(&a.body)?),
    };
    let r = runs::stand(Arc::new(h), pd, a.seconds)?;
    if a.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    println!("| time (s) | root height (m) |\n|---|---|");
    for (t, h) in &r.samples {
        println!("| {t:.1} | {h:.3} |");
    }
    println!(
        "rest {:.3} m, min {:.3} m, max {:.3} m, fell: {}{}, {:.1} us per physics step (wall), {} (CPU)",
        r.rest_root_height_m,
        r.min_root_height_m,
        r.max_root_height_m,
        r.fell,
        if r.exploded { " (simulation exploded)" } else { "" },
        r.us_per_physics_step,
        r.cpu_us_per_physics_step.map_or("n/a".to_string(), |c| format!("{c:.1} us"))
    );
    Ok(())
}

fn replay(a: ReplayArgs) -> Result<()> {
    let pd = PdMode::parse(&a.pd)?;
    let mode = match a.rules.as_str() {
        "evaluation" => Mode::Evaluation,
        "training" => Mode::Training,
        other => anyhow::bail!("--rules {other:?} is not `evaluation` or `training`"),
    };
    let ds = Dataset::open(&a.data)?;
    let (split, i) = ds.find(&a.sequence)?;
    let split = ds.split(split);
    let meta = &split.sequences[i];
    let frames = decode_frames(split.sequence_frames(i)).with_context(|| format!("decoding sequence {}", meta.name))?;
    let task = TaskConfig::default();
    let reference = runs::reference_from_sequence(meta, &frames, &task)?;
    let r = runs::replay(&reference, pd, &task, mode)?;
    if let Some(out) = &a.out {
        let catalogue = objects::object(&meta.object)?;
        let view = SequenceView {
            name: &meta.name,
            text: &meta.text,
            object: &meta.object,
            fps: meta.fps,
            frames: &r.simulated,
            mesh: MeshRef { vertices: &catalogue.mesh.vertices, triangles: &catalogue.mesh.triangles },
            waypoints: Vec::new(),
        };
        let info = RecordingInfo { generator: format!("hoi-gpu sim replay (pd {})", a.pd), sequence: Some(meta.name.clone()), object: Some(meta.object.clone()), ..RecordingInfo::default() };
        write_sequence(out, &info, &view).with_context(|| format!("writing {}", out.display()))?;
    }
    let term = r.termination.clone().unwrap_or_else(|| "none (reached the end)".into());
    if a.json {
        let j = serde_json::json!({
            "sequence": meta.name, "frames_total": r.frames_total, "frames_survived": r.frames_survived,
            "seconds_survived": r.seconds_survived, "survived_fraction": r.frames_survived as f32 / r.frames_total as f32,
            "termination": r.termination, "pd": a.pd, "rules": a.rules,
        });
        println!("{j}");
    } else {
        println!("{}: survived {} of {} frames ({:.2} s); termination: {term}", meta.name, r.frames_survived, r.frames_total, r.seconds_survived);
    }
    Ok(())
}

pub fn bench_physics(a: BenchPhysicsArgs) -> Result<()> {
    anyhow::ensure!(a.envs > 0, "--envs must be positive");
    let all = a.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let smallbox = objects::object("smallbox")?;
    let mut thread_counts = vec![1];
    if all > 1 {
        thread_counts.push(all);
    }
    if !a.json {
        println!("| envs | envs per world | threads | object | wall us per physics step x threads | CPU us per physics step | env steps/s | policy steps/s |\n|---|---|---|---|---|---|---|---|");
    }
    for object in [None, Some(&smallbox)] {
        for &threads in &thread_counts {
            let r = runs::bench_physics(a.envs, a.envs_per_world, a.steps, threads, object)?;
            if a.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                let cpu = r.cpu_us_per_physics_step.map_or("n/a".to_string(), |c| format!("{c:.1}"));
                println!("| {} | {} | {} | {} | {:.1} | {cpu} | {:.0} | {:.0} |", r.envs, r.envs_per_world, r.threads, r.object, r.us_per_physics_step, r.env_steps_per_s, r.policy_steps_per_s);
            }
        }
    }
    Ok(())
}
