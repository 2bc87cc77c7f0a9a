//! A `hoi-gpu train tracker` session: references from dataset folders, a fresh or resumed
//! [`Trainer`], iterations until the iteration or time budget is spent, checkpoints every
//! `checkpoint_every` iterations (and at the end), and the curves written next to them:
//! `policy.safetensors` (inference only), `curves.json`, `curves.mcap` (`/curves/<name>`) and
//! `curves.png`.

use super::train::{IterationStats, TrainConfig, Trainer, CHECKPOINT_FILE, POLICY_FILE};
use crate::data::dataset::{Dataset, SplitName};
use crate::eval::dataset_eval::decode_frames;
use crate::gpu::Gpu;
use crate::io::mcap::{RecordingInfo, SceneWriter};
use crate::io::plot::{plot_curves, Curve};
use crate::sim::config::TaskConfig;
use crate::sim::runs::reference_from_sequence;
use crate::sim::vec_env::Reference;
use anyhow::{ensure, Context, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// How long to train.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Budget {
    /// Until the run has done this many iterations in all (a resumed run continues to it).
    Iterations(u64),
    /// This many minutes of wall time in this session (stops at the next checkpoint boundary).
    Minutes(f64),
}

/// What `hoi-gpu train tracker` was asked to do.
pub struct SessionOptions {
    pub data: PathBuf,
    /// Extra references: the test split of a prediction folder (generated motions).
    pub refs: Option<PathBuf>,
    pub out: PathBuf,
    pub budget: Budget,
    pub resume: bool,
    /// The configuration of a fresh run (ignored on resume, except `threads`).
    pub config: TrainConfig,
    /// Print a progress line per iteration.
    pub progress: bool,
}

/// The references a run trains on: every train-split sequence of `data`, plus the test split of
/// `refs` when given.
pub fn training_references(data: &Path, refs: Option<&Path>, task: &TaskConfig) -> Result<Vec<Arc<Reference>>> {
    let ds = Dataset::open(data)?;
    let mut out = split_references(&ds, SplitName::Train, task)?;
    ensure!(!out.is_empty(), "{} has no train-split sequences to train on", data.display());
    if let Some(p) = refs {
        let pred = Dataset::open(p).with_context(|| format!("--refs {}", p.display()))?;
        let extra = split_references(&pred, SplitName::Test, task)?;
        ensure!(!extra.is_empty(), "--refs {} has no test-split sequences", p.display());
        out.extend(extra);
    }
    Ok(out)
}

/// The simulator's references of every sequence of one split, in order.
pub fn split_references(ds: &Dataset, split: SplitName, task: &TaskConfig) -> Result<Vec<Arc<Reference>>> {
    let s = ds.split(split);
    (0..s.len())
        .map(|i| {
            let meta = &s.sequences[i];
            let frames = decode_frames(s.sequence_frames(i)).with_context(|| format!("sequence {}", meta.name))?;
            Ok(Arc::new(reference_from_sequence(meta, &frames, task)?))
        })
        .collect()
}

/// Runs a training session; returns the trainer as it ended (its checkpoint is written).
pub fn train_tracker(gpu: &Gpu, opts: &SessionOptions) -> Result<Trainer> {
    let ck_path = opts.out.join(CHECKPOINT_FILE);
    let mut trainer = if opts.resume {
        ensure!(ck_path.is_file(), "--resume: {} does not exist (start the run without --resume)", ck_path.display());
        let ck_task = peek_task(&ck_path)?;
        let refs = training_references(&opts.data, opts.refs.as_deref(), &ck_task)?;
        Trainer::resume(gpu, &ck_path, refs, opts.config.threads)?
    } else {
        ensure!(!ck_path.exists(), "{} already holds a run ({}); pass --resume to continue it or choose another --out", opts.out.display(), ck_path.display());
        std::fs::create_dir_all(&opts.out).with_context(|| format!("cannot create {}", opts.out.display()))?;
        let refs = training_references(&opts.data, opts.refs.as_deref(), &opts.config.task)?;
        Trainer::new(gpu, opts.config.clone(), refs)?
    };
    let started = Instant::now();
    let start_iteration = trainer.iteration;
    let progress = Progress::new(opts.progress, opts.budget, start_iteration);
    loop {
        let at_boundary = trainer.iteration.is_multiple_of(trainer.config.checkpoint_every);
        let done = match opts.budget {
            Budget::Iterations(n) => trainer.iteration >= n,
            Budget::Minutes(m) => at_boundary && started.elapsed().as_secs_f64() >= m * 60.0,
        };
        if done {
            break;
        }
        let stats = trainer.iterate()?;
        progress.report(&stats, &trainer, opts.budget, start_iteration, started);
        if trainer.iteration.is_multiple_of(trainer.config.checkpoint_every) {
            write_run(&trainer, &opts.out)?;
        }
    }
    write_run(&trainer, &opts.out)?;
    progress.finish();
    Ok(trainer)
}

/// Per-iteration progress: an indicatif bar (iterations, with the stats as its message) when
/// stderr is a terminal, one line per iteration otherwise, so a redirected log keeps every
/// iteration.
enum Progress {
    Off,
    Lines,
    Bar(indicatif::ProgressBar),
}

impl Progress {
    fn new(on: bool, budget: Budget, start_iteration: u64) -> Progress {
        use std::io::IsTerminal;
        if !on {
            return Progress::Off;
        }
        if !std::io::stderr().is_terminal() {
            return Progress::Lines;
        }
        let length = match budget {
            Budget::Iterations(n) => n,
            Budget::Minutes(_) => start_iteration,
        };
        let bar = indicatif::ProgressBar::new(length);
        bar.set_style(indicatif::ProgressStyle::with_template("train tracker [{bar:30}] {pos}/{len} {msg}").expect("valid template").progress_chars("=> "));
        bar.set_position(start_iteration);
        Progress::Bar(bar)
    }

    fn report(&self, s: &IterationStats, t: &Trainer, budget: Budget, start_iteration: u64, started: Instant) {
        let (line, eta_iterations) = progress_line(s, t, budget, start_iteration, started);
        match self {
            Progress::Off => {}
            Progress::Lines => eprintln!("{line}"),
            Progress::Bar(bar) => {
                if let Budget::Minutes(_) = budget {
                    bar.set_length(s.iteration + eta_iterations);
                }
                bar.set_position(s.iteration);
                bar.set_message(line);
            }
        }
    }

    fn finish(&self) {
        if let Progress::Bar(bar) = self {
            bar.finish();
        }
    }
}

/// Iterations the run in `run_dir` has checkpointed.
pub fn checkpointed_iterations(run_dir: &Path) -> Result<u64> {
    let path = run_dir.join(CHECKPOINT_FILE);
    let ck = crate::gpu::Checkpoint::load(&path)?;
    let it = ck.metadata.get("iteration").with_context(|| format!("{} has no iteration count", path.display()))?;
    it.parse().with_context(|| format!("{}: iteration {it:?} is not a number", path.display()))
}

/// The task a checkpoint was trained with (its references must be built with it).
fn peek_task(path: &Path) -> Result<TaskConfig> {
    let ck = crate::gpu::Checkpoint::load(path)?;
    let config: TrainConfig = serde_json::from_str(ck.metadata.get("config").context("checkpoint has no config")?).context("checkpoint config")?;
    Ok(config.task)
}

/// Checkpoint and curves of the run so far.
fn write_run(trainer: &Trainer, out: &Path) -> Result<()> {
    trainer.save(&out.join(CHECKPOINT_FILE), true)?;
    trainer.save(&out.join(POLICY_FILE), false)?;
    crate::atomic_file::write_atomic(&out.join("curves.json"), serde_json::to_string_pretty(&trainer.history)?.as_bytes())?;
    write_curves_mcap(&trainer.history, &out.join("curves.mcap"), trainer.config.seed)?;
    plot_curves(&curve_series(&trainer.history), "policy steps")?.write_png(&out.join("curves.png"))
}

/// (title, value) of each curve of an iteration.
fn curve_values(s: &IterationStats) -> [(&'static str, f64); 8] {
    [
        ("mean_reward", s.mean_reward),
        ("episode_length", s.episode_length),
        ("tracked_fraction", s.tracked_fraction),
        ("policy_loss", s.policy_loss),
        ("value_loss", s.value_loss),
        ("approx_kl", s.approx_kl),
        ("lr", s.lr),
        ("policy_steps_per_s", s.policy_steps as f64 / s.seconds.max(1e-9)),
    ]
}

fn curve_series(history: &[IterationStats]) -> Vec<Curve<'static>> {
    (0..4)
        .map(|k| Curve { title: curve_values(&IterationStats::default())[k].0, points: history.iter().map(|s| (s.policy_steps as f64, curve_values(s)[k].1)).collect() })
        .collect()
}

/// Every curve on `/curves/<name>`, stamped with the training wall time.
fn write_curves_mcap(history: &[IterationStats], path: &Path, seed: u64) -> Result<()> {
    let info = RecordingInfo { generator: format!("hoi-gpu train tracker {}", env!("CARGO_PKG_VERSION")), seed: Some(seed), ..RecordingInfo::default() };
    let mut w = SceneWriter::create(path, &info)?;
    for s in history {
        let t_ns = (s.seconds * 1e9) as u64;
        for (name, v) in curve_values(s) {
            if v.is_finite() {
                w.write_scalar(name, t_ns, v)?;
            }
        }
    }
    w.finish()?;
    Ok(())
}

/// The progress line of an iteration, and the iterations its ETA amounts to.
fn progress_line(s: &IterationStats, t: &Trainer, budget: Budget, start_iteration: u64, started: Instant) -> (String, u64) {
    let elapsed = started.elapsed().as_secs_f64();
    let per_iter = elapsed / (s.iteration - start_iteration).max(1) as f64;
    let eta = match budget {
        Budget::Iterations(n) => per_iter * n.saturating_sub(s.iteration) as f64,
        Budget::Minutes(m) => (m * 60.0 - elapsed).max(0.0),
    };
    let line = format!(
        "iter {:>5}  reward {:.4}  ep len {:>6.1}  tracked {:>5.1} %  {:>6.0} steps/s (rollout {:.1} s, update {:.1} s)  kl {:.4}  lr {:.1e}  eta {:.0} s  [{} policy steps]",
        s.iteration, s.mean_reward, s.episode_length, 100.0 * s.tracked_fraction,
        t.config.batch() as f64 / (s.rollout_s + s.update_s).max(1e-9), s.rollout_s, s.update_s, s.approx_kl, s.lr, eta, s.policy_steps
    );
    (line, (eta / per_iter.max(1e-9)) as u64)
}
