//! `hoi-gpu train`: the whole method in one resumable run. Stages, in order:
//! data (the default procedural dataset unless `--data`) → generator → tracker on ground-truth
//! references → evaluation of that pair ("w/o fine-tune") → R rounds of mutual fine-tuning, each:
//! (a) generate motions for train-split conditions (plus perturbed copies), (b) execute them with
//! the tracker, (c) keep the successful executions, (d) add the simulated motions to the train
//! split, (e) fine-tune the generator on that mix, (f) generate again with it and fine-tune the
//! tracker on those references plus the ground truth, (g) evaluate the round (Table 1 of the
//! generator, Table 3 of the tracker on generated test-split motions, kept counts).
//! `RUN/report.md` and `RUN/report.json` sum it up; `RUN/models/` holds the final pair in the
//! layout `hoi-gpu infer --models` reads.
//!
//! Resume: `RUN/state.json` lists the finished stages with their results. A training stage
//! continues from its own checkpoint (both trainers replay exactly from one), any other stage
//! reruns from the start into a fresh folder, so a run killed anywhere (kill -9 included) and
//! resumed ends with the same models as one never stopped. Budgets are steps and iterations,
//! never wall time, for the same reason.

use super::finetune::{copies_for_share, generate_round, round_tasks, write_mixed, KeepRule, TaskPlan};
use super::generate::{load_model, objects_of, write_generated};
use super::pair::{execute_test_split, fresh_dir, generate_test_split};
use super::train_generator::{checkpointed_steps, plain_l1_object_weight, train_generator, TrainOptions, MODEL_FILE, PLAIN_L1_OBJECT_WEIGHT};
use crate::data::dataset::{Dataset, Split};
use crate::data::synth::{write_dataset, DEFAULT_SEQUENCES};
use crate::diffusion::generate::GenerateOptions;
use crate::diffusion::sampler::Sampler;
use crate::diffusion::tokens::TokenLayout;
use crate::eval::dataset_eval::TrackingEvaluation;
use crate::eval::metrics::{GenerationMetrics, PhysicalMetrics, TrackingSummary};
use crate::eval::report::{generation_table, tracking_table};
use crate::gpu::Gpu;
use crate::rl::policy::PolicyConfig;
use crate::rl::session::{checkpointed_iterations, train_tracker, Budget, SessionOptions};
use crate::rl::track::Controller;
use crate::rl::train::{TrainConfig, TrainedPolicy, CHECKPOINT_FILE as TRACKER_CHECKPOINT, POLICY_FILE};
use anyhow::{bail, ensure, Context, Result};
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The effective config of a run, in `RUN`.
pub const CONFIG_FILE: &str = "config.json";
/// Finished stages and their results, in `RUN`.
pub const STATE_FILE: &str = "state.json";
/// Final models (`generator/`, `tracker/`), in `RUN`.
pub const MODELS_FOLDER: &str = "models";

/// The procedural dataset of a run without `--data`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DataPlan {
    /// Sequences to synthesise (null: the default dataset).
    pub sequences: Option<usize>,
    pub seed: u64,
}

/// The generator's training (`train generator` options).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeneratorPlan {
    /// DiT size: d512, d256, d128, d32.
    pub config: String,
    pub steps: usize,
    pub batch: usize,
    pub lr: f32,
    pub seed: u64,
    pub checkpoint_every: usize,
    pub eval_every: usize,
    /// `builtin` or `clip:DIR`.
    pub text_encoder: String,
    /// Continue this `train generator` run (its folder is copied; its options must match these)
    /// instead of starting from scratch; `steps` counts its steps too.
    #[serde(default)]
    pub init_from: Option<PathBuf>,
    /// Weight of the object position in the L1 loss (`train generator --object-weight`).
    #[serde(default = "plain_l1_object_weight")]
    pub object_weight: f32,
}

/// The tracker's training on ground truth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerPlan {
    pub iterations: u64,
    /// Continue this `train tracker` run (its folder is copied; its own config then applies)
    /// instead of starting from scratch; `iterations` counts its iterations too.
    #[serde(default)]
    pub init_from: Option<PathBuf>,
    /// PPO, network and task config (`threads` is replaced by the machine's core count).
    pub train: TrainConfig,
}

/// The rounds of mutual fine-tuning.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FinetunePlan {
    pub rounds: usize,
    pub tasks: TaskPlan,
    pub keep: KeepRule,
    /// Share of the generator's fine-tuning frames that come from kept executions (0..1).
    pub generated_share: f32,
    /// Generator steps per round (skipped in a round that keeps nothing).
    pub generator_steps: usize,
    /// Tracker PPO iterations per round.
    pub tracker_iterations: u64,
    /// Sampler of the round's generation, e.g. `ddim:50`.
    pub sampler: String,
}

/// How each generator/tracker pair is scored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalPlan {
    pub sampler: String,
    pub seed: u64,
}

/// Everything a `hoi-gpu train` run is configured by (`--print-config` shows the defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodConfig {
    pub data: DataPlan,
    pub generator: GeneratorPlan,
    pub tracker: TrackerPlan,
    pub finetune: FinetunePlan,
    pub eval: EvalPlan,
}

impl Default for MethodConfig {
    /// Sized for a workstation GPU (hours on a 2-core CPU).
    fn default() -> Self {
        MethodConfig {
            data: DataPlan { sequences: None, seed: 0 },
            generator: GeneratorPlan { config: "d128".into(), steps: 3000, batch: 32, lr: 2e-4, seed: 0, checkpoint_every: 100, eval_every: 100, text_encoder: "builtin".into(), init_from: None, object_weight: PLAIN_L1_OBJECT_WEIGHT },
            tracker: TrackerPlan { iterations: 500, init_from: None, train: TrainConfig::default() },
            finetune: FinetunePlan {
                rounds: 2,
                tasks: TaskPlan { max_tasks: None, perturbed_copies: 1, perturb_m: 0.1 },
                keep: KeepRule::default(),
                generated_share: 0.3,
                generator_steps: 500,
                tracker_iterations: 100,
                sampler: "ddim:50".into(),
            },
            eval: EvalPlan { sampler: "ddim:50".into(), seed: 0 },
        }
    }
}

impl MethodConfig {
    /// Every stage at toy size: minutes on a 2-core CPU (CI and a first try).
    pub fn quick() -> MethodConfig {
        let d = MethodConfig::default();
        let train = TrainConfig {
            policy: PolicyConfig { hidden: vec![32, 32], ..PolicyConfig::default() },
            envs: 8,
            horizon: 8,
            epochs: 1,
            minibatch: 32,
            checkpoint_every: 2,
            ..TrainConfig::default()
        };
        MethodConfig {
            data: DataPlan { sequences: Some(super::demo::QUICK_SEQUENCES), seed: 0 },
            generator: GeneratorPlan { config: "d32".into(), steps: 30, batch: 4, checkpoint_every: 10, eval_every: 10, ..d.generator },
            tracker: TrackerPlan { iterations: 4, init_from: None, train },
            finetune: FinetunePlan {
                rounds: 1,
                tasks: TaskPlan { max_tasks: Some(4), perturbed_copies: 1, perturb_m: 0.1 },
                keep: KeepRule { require_succ: false, require_succ_cont: false, require_succ_tgt: true },
                generator_steps: 10,
                tracker_iterations: 2,
                sampler: "ddim:4".into(),
                ..d.finetune
            },
            eval: EvalPlan { sampler: "ddim:4".into(), seed: 0 },
        }
    }

    pub fn validate(&self) -> Result<()> {
        ensure!(self.generator.steps > 0 && self.generator.batch > 0, "generator steps and batch must be positive");
        ensure!(self.tracker.iterations > 0, "tracker iterations must be positive");
        self.tracker.train.validate().context("tracker.train")?;
        self.finetune.tasks.validate().context("finetune.tasks")?;
        ensure!((0.0..1.0).contains(&self.finetune.generated_share), "finetune.generated_share {} must lie in [0, 1)", self.finetune.generated_share);
        Sampler::parse_pair(&self.finetune.sampler).context("finetune.sampler")?;
        Sampler::parse_pair(&self.eval.sampler).context("eval.sampler")?;
        ensure!(self.data.sequences != Some(0), "data.sequences must be at least 1 (or null for the default dataset)");
        Ok(())
    }

    /// Reads a config file; unknown fields and bad values are errors that name the file.
    pub fn load(path: &Path) -> Result<MethodConfig> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let mut c: MethodConfig = serde_json::from_str(&text).with_context(|| format!("{} is not a valid `hoi-gpu train` config (see --print-config)", path.display()))?;
        c.tracker.train.threads = machine_threads();
        c.validate().with_context(|| format!("config {}", path.display()))?;
        Ok(c)
    }
}

fn machine_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// What `hoi-gpu train` was asked to do.
pub struct MethodOptions {
    pub out: PathBuf,
    pub config: MethodConfig,
    /// A dataset folder instead of the procedural one.
    pub data: Option<PathBuf>,
    pub resume: bool,
    pub progress: bool,
}

/// `RUN/state.json`: the stages done and what they found.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    pub done: Vec<String>,
    pub results: BTreeMap<String, Value>,
    /// Wall seconds per finished stage.
    pub seconds: BTreeMap<String, f64>,
}

/// A generator/tracker pair scored on the test split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairEvaluation {
    /// Table 1: generated test windows against the ground truth.
    pub generation: GenerationMetrics,
    /// Table 3: the tracker executing those generated motions.
    pub tracking: TrackingSummary,
    /// Physical metrics of the executed motions.
    pub executed_physical: PhysicalMetrics,
}

/// One stage of the run.
struct Stage {
    id: String,
    title: String,
}

/// The stages of a run with `rounds` rounds, in order.
fn stages(rounds: usize) -> Vec<Stage> {
    let s = |id: &str, title: &str| Stage { id: id.into(), title: title.into() };
    let mut v = vec![s("data", "dataset"), s("generator", "train the generator"), s("tracker", "train the tracker on ground truth"), s("eval0", "evaluate (w/o fine-tune)")];
    for r in 1..=rounds {
        for (id, title) in [
            ("generate", "generate from train-split conditions"),
            ("execute", "execute them with the tracker"),
            ("mix", "keep successful executions, mix them with the data"),
            ("generator", "fine-tune the generator"),
            ("regenerate", "generate with the fine-tuned generator"),
            ("tracker", "fine-tune the tracker"),
            ("eval", "evaluate the round"),
        ] {
            v.push(Stage { id: format!("r{r}.{id}"), title: format!("round {r}: {title}") });
        }
    }
    v.push(s("report", "report and final models"));
    v
}

/// Runs (or resumes) the whole method; returns the final state.
pub fn train_method(gpu: &Gpu, opts: &MethodOptions) -> Result<RunState> {
    let config = prepare_run(opts)?;
    let mut state = read_state(&opts.out)?;
    let all = stages(config.finetune.rounds);
    let started = Instant::now();
    let ctx = Ctx { gpu, run: &opts.out, config: &config, data_arg: opts.data.as_deref(), progress: opts.progress };
    for (k, stage) in all.iter().enumerate() {
        if state.done.contains(&stage.id) {
            continue;
        }
        if opts.progress {
            eprintln!("{}", overall_line(k, all.len(), &stage.title, &state, started));
        }
        let t = Instant::now();
        let result = run_stage(&ctx, &stage.id, &state).with_context(|| format!("stage `{}` ({})", stage.id, stage.title))?;
        state.done.push(stage.id.clone());
        state.results.insert(stage.id.clone(), result);
        state.seconds.insert(stage.id.clone(), t.elapsed().as_secs_f64());
        write_json(&opts.out.join(STATE_FILE), &state)?;
    }
    Ok(state)
}

/// Checks the run folder and the config; writes `config.json` on a fresh run.
fn prepare_run(opts: &MethodOptions) -> Result<MethodConfig> {
    let config_path = opts.out.join(CONFIG_FILE);
    let mut config = opts.config.clone();
    config.tracker.train.threads = machine_threads();
    config.validate()?;
    if opts.resume {
        ensure!(config_path.is_file(), "--resume: {} holds no `hoi-gpu train` run ({CONFIG_FILE} is missing)", opts.out.display());
        let mut stored = MethodConfig::load(&config_path)?;
        stored.tracker.train.threads = config.tracker.train.threads;
        ensure!(stored == config, "--resume: the config differs from the one {} was started with ({}); resume with the same --config / --quick", opts.out.display(), config_path.display());
        return Ok(stored);
    }
    if opts.out.exists() {
        let empty = std::fs::read_dir(&opts.out).with_context(|| format!("cannot read {}", opts.out.display()))?.next().is_none();
        ensure!(empty, "{} is not empty; pass --resume to continue the run in it, or choose another --out", opts.out.display());
    }
    std::fs::create_dir_all(&opts.out).with_context(|| format!("cannot create {}", opts.out.display()))?;
    write_json(&config_path, &config)?;
    Ok(config)
}

fn read_state(run: &Path) -> Result<RunState> {
    let path = run.join(STATE_FILE);
    if !path.exists() {
        return Ok(RunState::default());
    }
    let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is corrupt; remove it to rerun every stage", path.display()))
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    crate::atomic_file::write_atomic(path, serde_json::to_string_pretty(value)?.as_bytes())
}

/// `[train k/N] title · elapsed · ETA` (the ETA assumes the remaining stages take as long as the
/// finished ones did on average: rough, and said to be).
fn overall_line(k: usize, n: usize, title: &str, state: &RunState, started: Instant) -> String {
    let done: Vec<f64> = state.seconds.values().copied().collect();
    let elapsed = started.elapsed().as_secs_f64();
    let eta = if done.is_empty() { "ETA unknown".to_string() } else { format!("rough ETA {:.0} s", done.iter().sum::<f64>() / done.len() as f64 * (n - k) as f64) };
    format!("[train {}/{}] {title} · {elapsed:.0} s this session · {eta}", k + 1, n)
}

struct Ctx<'a> {
    gpu: &'a Gpu,
    run: &'a Path,
    config: &'a MethodConfig,
    data_arg: Option<&'a Path>,
    progress: bool,
}

impl Ctx<'_> {
    fn data_dir(&self) -> PathBuf {
        self.data_arg.map_or_else(|| self.run.join("data"), Path::to_path_buf)
    }
    fn dir(&self, name: &str) -> PathBuf {
        self.run.join(name)
    }
    /// Where round `r`'s generator and tracker live (round 0: the ones trained on ground truth).
    fn generator_dir(&self, r: usize) -> PathBuf {
        if r == 0 { self.dir("generator") } else { self.dir(&format!("round{r}/generator")) }
    }
    fn tracker_dir(&self, r: usize) -> PathBuf {
        if r == 0 { self.dir("tracker") } else { self.dir(&format!("round{r}/tracker")) }
    }
    fn sampling(&self, sampler: &str, seed: u64) -> Result<GenerateOptions> {
        Ok(GenerateOptions { sampler: Sampler::parse_pair(sampler)?, seed, batch: 32 })
    }
}

fn run_stage(ctx: &Ctx, id: &str, state: &RunState) -> Result<Value> {
    match id {
        "data" => stage_data(ctx),
        "generator" => stage_generator(ctx),
        "tracker" => stage_tracker(ctx),
        "eval0" => Ok(serde_json::to_value(evaluate_pair(ctx, 0, &ctx.dir("eval0"))?)?),
        "report" => stage_report(ctx, state),
        _ => {
            let (round, step) = id.strip_prefix('r').and_then(|s| s.split_once('.')).with_context(|| format!("unknown stage {id}"))?;
            let r: usize = round.parse().with_context(|| format!("unknown stage {id}"))?;
            let rdir = ctx.dir(&format!("round{r}"));
            match step {
                "generate" => stage_generate(ctx, r, r - 1, &rdir.join("generated"), 2 * r as u64),
                "execute" => stage_execute(ctx, r, &rdir),
                "mix" => stage_mix(ctx, r, &rdir, state),
                "generator" => stage_finetune_generator(ctx, r, state),
                "regenerate" => stage_generate(ctx, r, r, &rdir.join("regenerated"), 2 * r as u64 + 1),
                "tracker" => stage_finetune_tracker(ctx, r),
                "eval" => Ok(serde_json::to_value(evaluate_pair(ctx, r, &rdir.join("eval"))?)?),
                _ => bail!("unknown stage {id}"),
            }
        }
    }
}

fn stage_data(ctx: &Ctx) -> Result<Value> {
    if let Some(d) = ctx.data_arg {
        let ds = Dataset::open(d)?;
        ensure!(!ds.train.is_empty() && !ds.test.is_empty(), "--data {} needs both a train and a test split", d.display());
        return Ok(json!({"data": d.display().to_string(), "train": ds.train.len(), "test": ds.test.len()}));
    }
    let dir = ctx.data_dir();
    fresh_dir(&dir)?;
    let plan = &ctx.config.data;
    let ds = write_dataset(&dir, plan.seed, plan.sequences.unwrap_or(DEFAULT_SEQUENCES), &|| {})?;
    Ok(json!({"data": dir.display().to_string(), "train": ds.train.len(), "test": ds.test.len()}))
}

fn generator_options(ctx: &Ctx, data: PathBuf, out: PathBuf, steps: usize) -> TrainOptions {
    let g = &ctx.config.generator;
    TrainOptions {
        data,
        out,
        config: g.config.clone(),
        steps: Some(steps),
        minutes: None,
        batch: g.batch,
        seed: g.seed,
        layout: TokenLayout::DEFAULT,
        stride: 10,
        lr: g.lr,
        max_grad_norm: 1.0,
        checkpoint_every: g.checkpoint_every,
        eval_every: g.eval_every,
        text_encoder: g.text_encoder.clone(),
        init: None,
        object_weight: g.object_weight,
    }
}

fn stage_generator(ctx: &Ctx) -> Result<Value> {
    let out = ctx.generator_dir(0);
    let ck = super::train_generator::CHECKPOINT_FILE;
    if let Some(from) = &ctx.config.generator.init_from {
        ensure!(from.join(ck).is_file(), "generator.init_from: {} holds no `train generator` checkpoint ({ck})", from.display());
        seed_run_folder(from, &out, ck)?;
    }
    let resume = out.join(ck).is_file();
    let s = train_generator(ctx.gpu, &generator_options(ctx, ctx.data_dir(), out, ctx.config.generator.steps), resume, ctx.progress)?;
    Ok(serde_json::to_value(s)?)
}

fn tracker_session(ctx: &Ctx, out: PathBuf, refs: Option<PathBuf>, iterations: u64) -> SessionOptions {
    let resume = out.join(TRACKER_CHECKPOINT).is_file();
    let mut config = ctx.config.tracker.train.clone();
    config.threads = machine_threads();
    SessionOptions { data: ctx.data_dir(), refs, out, budget: Budget::Iterations(iterations), resume, config, progress: ctx.progress }
}

fn stage_tracker(ctx: &Ctx) -> Result<Value> {
    if let Some(from) = &ctx.config.tracker.init_from {
        ensure!(from.join(TRACKER_CHECKPOINT).is_file(), "tracker.init_from: {} holds no `train tracker` checkpoint ({TRACKER_CHECKPOINT})", from.display());
        seed_run_folder(from, &ctx.tracker_dir(0), TRACKER_CHECKPOINT)?;
    }
    let t = train_tracker(ctx.gpu, &tracker_session(ctx, ctx.tracker_dir(0), None, ctx.config.tracker.iterations))?;
    Ok(json!({"iterations": t.iteration, "policy_steps": t.policy_steps, "seconds": t.seconds}))
}

/// Round `r`'s motions for train-split conditions, with the generator of round `source` (`r − 1`
/// for `generate`, `r` for `regenerate`), into the dataset folder `out`.
fn stage_generate(ctx: &Ctx, r: usize, source: usize, out: &Path, salt: u64) -> Result<Value> {
    let gt = Dataset::open(&ctx.data_dir())?;
    let model = load_model(ctx.gpu, &ctx.generator_dir(source))?;
    let seed = ctx.config.eval.seed ^ salt.wrapping_mul(0x9E37_79B9);
    let tasks = round_tasks(&gt.train, &ctx.config.finetune.tasks, seed)?;
    let generated = generate_round(ctx.gpu, &model, &gt, &tasks, ctx.sampling(&ctx.config.finetune.sampler, seed)?)?;
    fresh_dir(out)?;
    write_generated(out, &generated, &objects_of(&gt, &generated)?, format!("round {r}: train-split conditions generated by {}", ctx.generator_dir(source).display()), seed)?;
    Ok(json!({"tasks": tasks.len(), "generator": ctx.generator_dir(source).display().to_string()}))
}

/// Executes `generated` (its test split) with the policy in `tracker_dir` into `out`.
fn execute(ctx: &Ctx, tracker_dir: &Path, generated: &Dataset, out: &Path) -> Result<(Dataset, TrackingEvaluation)> {
    let policy = TrainedPolicy::load(ctx.gpu, tracker_dir)?;
    let label = format!("policy {}", tracker_dir.display());
    execute_test_split(&Controller::Policy(&policy), &label, &policy.config.task.clone(), generated, machine_threads(), out)
}

fn stage_execute(ctx: &Ctx, r: usize, rdir: &Path) -> Result<Value> {
    let generated = Dataset::open(&rdir.join("generated"))?;
    let (_, eval) = execute(ctx, &ctx.tracker_dir(r - 1), &generated, &rdir.join("executed"))?;
    let reference_frames = |name: &str| generated.test.find(name).map_or(0, |i| generated.test.sequences[i].len);
    let kept: Vec<String> = eval.sequences.iter().filter(|s| ctx.config.finetune.keep.keeps(&s.metrics, reference_frames(&s.name))).map(|s| s.name.clone()).collect();
    Ok(json!({"executed": eval.sequences.len(), "kept": kept, "tracking": eval.summary, "executed_physical": eval.sim_physical}))
}

fn stage_mix(ctx: &Ctx, r: usize, rdir: &Path, state: &RunState) -> Result<Value> {
    let execute_result = state.results.get(&format!("r{r}.execute")).with_context(|| format!("stage r{r}.execute has no result"))?;
    let kept_names: Vec<String> = serde_json::from_value(execute_result["kept"].clone()).context("kept names of the execute stage")?;
    let executed = Dataset::open(&rdir.join("executed"))?;
    let mut kept = Split::default();
    for name in &kept_names {
        let i = executed.test.find(name).with_context(|| format!("kept execution {name} is missing from {}", rdir.join("executed").display()))?;
        kept.push(executed.test.sequences[i].clone(), executed.test.sequence_frames(i))?;
    }
    let gt = Dataset::open(&ctx.data_dir())?;
    let copies = copies_for_share(gt.train.total_frames(), kept.total_frames(), ctx.config.finetune.generated_share);
    let out = rdir.join("mixed");
    fresh_dir(&out)?;
    write_mixed(&out, &gt, &kept, copies)?;
    Ok(json!({"kept": kept.len(), "copies": copies, "kept_frames": kept.total_frames(), "original_frames": gt.train.total_frames()}))
}

/// Copies the run folder `from` (its files) to `to` unless `to` already holds a checkpoint (an
/// interrupted fine-tune that resumes); the copy lands atomically (copied beside, then renamed).
fn seed_run_folder(from: &Path, to: &Path, checkpoint: &str) -> Result<()> {
    if to.join(checkpoint).is_file() {
        return Ok(());
    }
    let tmp = to.with_extension("copying");
    fresh_dir(&tmp)?;
    for entry in std::fs::read_dir(from).with_context(|| format!("cannot read {}", from.display()))? {
        let entry = entry?;
        if entry.file_type()?.is_file() {
            std::fs::copy(entry.path(), tmp.join(entry.file_name())).with_context(|| format!("cannot copy {}", entry.path().display()))?;
        }
    }
    if to.exists() {
        std::fs::remove_dir_all(to).with_context(|| format!("cannot clear {}", to.display()))?;
    }
    std::fs::rename(&tmp, to).with_context(|| format!("cannot move {} to {}", tmp.display(), to.display()))
}

fn stage_finetune_generator(ctx: &Ctx, r: usize, state: &RunState) -> Result<Value> {
    let kept = state.results.get(&format!("r{r}.mix")).and_then(|v| v["kept"].as_u64()).unwrap_or(0);
    let out = ctx.generator_dir(r);
    let ck = super::train_generator::CHECKPOINT_FILE;
    seed_run_folder(&ctx.generator_dir(r - 1), &out, ck)?;
    if kept == 0 {
        return Ok(json!({"skipped": "no execution was kept: the generator is unchanged this round"}));
    }
    let steps = checkpointed_steps(&ctx.generator_dir(r - 1))? + ctx.config.finetune.generator_steps;
    let data = ctx.dir(&format!("round{r}/mixed"));
    let s = train_generator(ctx.gpu, &generator_options(ctx, data, out, steps), true, ctx.progress)?;
    Ok(serde_json::to_value(s)?)
}

fn stage_finetune_tracker(ctx: &Ctx, r: usize) -> Result<Value> {
    let out = ctx.tracker_dir(r);
    seed_run_folder(&ctx.tracker_dir(r - 1), &out, TRACKER_CHECKPOINT)?;
    let iterations = checkpointed_iterations(&ctx.tracker_dir(r - 1))? + ctx.config.finetune.tracker_iterations;
    let refs = ctx.dir(&format!("round{r}/regenerated"));
    let t = train_tracker(ctx.gpu, &tracker_session(ctx, out, Some(refs), iterations))?;
    Ok(json!({"iterations": t.iteration, "policy_steps": t.policy_steps, "seconds": t.seconds}))
}

/// Generates the test split with round `r`'s generator, scores it (Table 1), executes it with
/// round `r`'s tracker and scores that (Table 3).
fn evaluate_pair(ctx: &Ctx, r: usize, out: &Path) -> Result<PairEvaluation> {
    let gt = Dataset::open(&ctx.data_dir())?;
    let model = load_model(ctx.gpu, &ctx.generator_dir(r))?;
    let opts = ctx.sampling(&ctx.config.eval.sampler, ctx.config.eval.seed)?;
    fresh_dir(out)?;
    let (generated, generation) = generate_test_split(ctx.gpu, &model, &ctx.generator_dir(r).display().to_string(), &gt, opts, &out.join("generated"))?;
    let (_, tracking) = execute(ctx, &ctx.tracker_dir(r), &generated, &out.join("executed"))?;
    Ok(PairEvaluation { generation: generation.mean, tracking: tracking.summary, executed_physical: tracking.sim_physical })
}

/// `report.md`, `report.json` and `models/` (the last round's generator model and tracker policy).
fn stage_report(ctx: &Ctx, state: &RunState) -> Result<Value> {
    let rounds = ctx.config.finetune.rounds;
    let evals: Vec<(String, PairEvaluation)> = (0..=rounds)
        .map(|r| {
            let id = if r == 0 { "eval0".to_string() } else { format!("r{r}.eval") };
            let v = state.results.get(&id).with_context(|| format!("stage {id} has no result"))?;
            Ok((if r == 0 { "w/o fine-tune (round 0)".to_string() } else { format!("round {r}") }, serde_json::from_value(v.clone())?))
        })
        .collect::<Result<_>>()?;
    let models = ctx.dir(MODELS_FOLDER);
    fresh_dir(&models)?;
    for (name, from, file) in [("generator", ctx.generator_dir(rounds), MODEL_FILE), ("tracker", ctx.tracker_dir(rounds), POLICY_FILE)] {
        std::fs::create_dir_all(models.join(name))?;
        std::fs::copy(from.join(file), models.join(name).join(file)).with_context(|| format!("cannot copy {}", from.join(file).display()))?;
    }
    let md = report_markdown(ctx, state, &evals)?;
    crate::atomic_file::write_atomic(&ctx.dir("report.md"), md.as_bytes())?;
    let report = json!({"config": ctx.config, "evaluations": evals.iter().map(|(l, e)| json!({"row": l, "evaluation": e})).collect::<Vec<_>>(), "stages": state.results, "seconds": state.seconds});
    write_json(&ctx.dir("report.json"), &report)?;
    Ok(json!({"models": models.display().to_string()}))
}

fn report_markdown(ctx: &Ctx, state: &RunState, evals: &[(String, PairEvaluation)]) -> Result<String> {
    let mut md = format!("# hoi-gpu train: {}\n\nData: {}. Each row: the test split generated ({}) and executed by that round's tracker.\n\n", ctx.run.display(), ctx.data_dir().display(), ctx.config.eval.sampler);
    md.push_str("## Per round: kept executions\n\n| round | generated | executed | kept | copies in the mix | generator |\n|---|---|---|---|---|---|\n");
    for r in 1..=ctx.config.finetune.rounds {
        let get = |s: &str| state.results.get(&format!("r{r}.{s}")).cloned().unwrap_or(Value::Null);
        let (gen, exe, mix, g) = (get("generate"), get("execute"), get("mix"), get("generator"));
        let finetuned = if g.get("skipped").is_some() { "unchanged (nothing kept)".to_string() } else { format!("fine-tuned to step {}", g["step"]) };
        md.push_str(&format!("| {r} | {} | {} | {} | {} | {finetuned} |\n", gen["tasks"], exe["executed"], mix["kept"], mix["copies"]));
    }
    let gen_rows: Vec<(String, Value)> = evals.iter().map(|(l, e)| Ok((l.clone(), serde_json::to_value(&e.generation)?))).collect::<Result<_>>()?;
    md.push_str(&format!("\n## Table 1 per round (generated test windows vs ground truth)\n\n{}", generation_table(&gen_rows)));
    let track_rows: Vec<(String, &TrackingSummary)> = evals.iter().map(|(l, e)| (l.clone(), &e.tracking)).collect();
    md.push_str(&format!("\n## Table 3 per round (the tracker executing the generated test windows)\n\n{}", tracking_table(&track_rows)));
    md.push_str("\nCurves: `generator/curves.png`, `tracker/curves.png` and each round's `roundN/{generator,tracker}/curves.png`.\n");
    let total: f64 = state.seconds.values().sum();
    md.push_str(&format!("\nStage time in all: {total:.0} s. Final models: `{}/` (`hoi-gpu infer --models {}`).\n", MODELS_FOLDER, ctx.dir(MODELS_FOLDER).display()));
    Ok(md)
}
