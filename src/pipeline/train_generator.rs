//! `hoi-gpu train generator`: trains the key-action generator on a dataset's train split.
//!
//! DDPM (1000 cosine steps), x0-prediction, L1; AdamW with a linear warm-up, global-norm gradient
//! clipping and an EMA of the weights (what sampling uses). Every random draw of step k (which
//! windows, which timesteps, the noise, which goals hide their height) comes from (seed, k)
//! alone, so a resumed run repeats exactly what an uninterrupted one does.
//!
//! The run folder holds `checkpoint.safetensors` (weights, EMA, AdamW moments, step, spec with
//! the normaliser and text encoder, training options), `model.safetensors` (EMA weights + spec:
//! what `generate` loads), `curves.json` / `curves.mcap` (`/curves/train_loss`,
//! `/curves/test_loss`) / `curves.png`, and `train.json` (options and summary). All are written
//! atomically; a NaN or infinite loss stops the run and leaves the last good checkpoint.

use crate::data::dataset::{Dataset, Window};
use crate::diffusion::condition::canonical_window;
use crate::motion::features::FRAME_DIM;
use crate::diffusion::generator::{duplicate_store, ConditionBatch, Generator, GeneratorSpec};
use crate::pipeline::generate::load_model;
use crate::diffusion::samples::{fit_normalizer, training_windows, ObjectGeometry, Sample, SampleSource, TextTable};
use crate::diffusion::schedule::NoiseSchedule;
use crate::diffusion::tokens::{loss_weights, TokenLayout, TOKEN_DIM};
use crate::gpu::optim::{ema_update, AdamW, AdamWConfig};
use crate::gpu::{Checkpoint, Gpu, RngStream, Tensor};
use crate::io::mcap::{RecordingInfo, SceneWriter};
use crate::io::render::line_plot;
use crate::nn::params::{Graph, ParamStore};
use crate::rng::Rng;
use crate::text::{check_same_encoder, open_encoder};
use anyhow::{bail, ensure, Context, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Checkpoint file of a run (full training state).
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
/// Model file of a run (EMA weights + spec).
pub const MODEL_FILE: &str = "model.safetensors";
/// Fraction of training windows whose goal height is hidden.
const HIDE_GOAL_Z: f64 = 0.25;
/// Test windows the test loss is measured on (fixed timesteps and noise).
const TEST_WINDOWS: usize = 48;
/// Steps of the linear learning-rate warm-up.
const WARMUP_STEPS: usize = 100;
/// Highest EMA decay (reached after ~1000 steps: decay = min(MAX, (1 + k) / (10 + k))).
const EMA_MAX_DECAY: f32 = 0.999;

/// What `train generator` does.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrainOptions {
    pub data: PathBuf,
    pub out: PathBuf,
    /// DiT size (`d512`, `d256`, `d128`).
    pub config: String,
    /// Stop after this many steps in all (None: only the time budget).
    pub steps: Option<usize>,
    /// Stop after this many minutes of this invocation (None: only the step count).
    pub minutes: Option<f64>,
    pub batch: usize,
    pub seed: u64,
    pub layout: TokenLayout,
    /// Frames between training windows.
    pub stride: usize,
    pub lr: f32,
    pub max_grad_norm: f32,
    pub checkpoint_every: usize,
    pub eval_every: usize,
    pub text_encoder: String,
    /// Start from this model's weights (its normaliser and text encoder too) with a fresh
    /// optimiser, instead of drawing new weights: fine-tuning a trained generator.
    #[serde(default)]
    pub init: Option<PathBuf>,
    /// Weight of the object position's 3 floats in the L1 loss against 1 for every other float
    /// (the weights rescaled to mean 1; [`loss_weights`]). 1 = the plain L1.
    #[serde(default = "plain_l1_object_weight")]
    pub object_weight: f32,
}

/// The object weight of the paper's plain L1 (every float weighs the same).
pub const PLAIN_L1_OBJECT_WEIGHT: f32 = 1.0;

/// Serde default of the object weight fields (here and in the method config).
pub fn plain_l1_object_weight() -> f32 {
    PLAIN_L1_OBJECT_WEIGHT
}

impl TrainOptions {
    fn validate(&self) -> Result<()> {
        ensure!(self.steps.is_some() || self.minutes.is_some(), "give --steps N or --minutes M (or both)");
        ensure!(self.steps != Some(0), "--steps must be at least 1");
        ensure!(self.minutes.is_none_or(|m| m > 0.0 && m.is_finite()), "--minutes must be a positive number");
        ensure!(self.batch > 0, "--batch must be at least 1");
        ensure!(self.stride > 0, "--stride must be at least 1 frame");
        ensure!(self.lr > 0.0 && self.lr.is_finite(), "--lr must be a positive number");
        ensure!(self.object_weight > 0.0 && self.object_weight.is_finite(), "--object-weight must be a positive number, got {}", self.object_weight);
        ensure!(self.checkpoint_every > 0 && self.eval_every > 0, "checkpoint and evaluation intervals must be at least 1 step");
        self.layout.validate()
    }

    /// The options a resumed run must share with the run it continues.
    fn same_run(&self, other: &TrainOptions) -> Result<()> {
        let pairs = [
            ("--config", self.config.clone(), other.config.clone()),
            ("--batch", self.batch.to_string(), other.batch.to_string()),
            ("--seed", self.seed.to_string(), other.seed.to_string()),
            ("--stride", self.stride.to_string(), other.stride.to_string()),
            ("layout (--dense / --unweighted-keys)", format!("{:?}", self.layout), format!("{:?}", other.layout)),
            ("--object-weight", self.object_weight.to_string(), other.object_weight.to_string()),
        ];
        for (flag, now, then) in pairs {
            ensure!(now == then, "--resume with {flag} {now}, but the run was started with {then}; use the same options");
        }
        Ok(())
    }
}

/// One point of the loss curves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    pub step: usize,
    /// Mean training loss over the steps since the previous point.
    pub train_loss: f32,
    /// Test-split loss (EMA weights), where measured.
    pub test_loss: Option<f32>,
    /// Training seconds so far (over every invocation).
    pub elapsed_s: f64,
}

/// Where a run ended.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainSummary {
    pub options: TrainOptions,
    pub step: usize,
    pub windows_seen: usize,
    pub training_s: f64,
    pub windows_per_s: f64,
    pub final_train_loss: Option<f32>,
    pub final_test_loss: Option<f32>,
    pub parameters: usize,
    pub training_windows: usize,
    pub adapter: String,
}

/// Saved with every checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct TrainState {
    options: TrainOptions,
    step: usize,
    training_s: f64,
}

/// The model and everything that changes while training.
struct Run {
    model: Generator,
    ema: ParamStore,
    optimizer: AdamW,
    step: usize,
    training_s: f64,
    curves: Vec<CurvePoint>,
}

/// Trains (or resumes) a generator; `progress` draws a progress bar on stderr.
pub fn train_generator(gpu: &Gpu, opts: &TrainOptions, resume: bool, progress: bool) -> Result<TrainSummary> {
    opts.validate()?;
    let ds = Dataset::open(&opts.data)?;
    let windows = training_windows(&ds.train, opts.stride);
    ensure!(!windows.is_empty(), "the train split of {} has no {}-frame window", opts.data.display(), crate::data::dataset::WINDOW_LEN);
    std::fs::create_dir_all(&opts.out).with_context(|| format!("cannot create the run folder {}", opts.out.display()))?;
    let mut run = if resume { resume_run(gpu, opts)? } else { new_run(gpu, opts, &ds, &windows)? };
    let geometry = ObjectGeometry::of_dataset(&ds, &[&ds.train, &ds.test])?;
    let prompts: Vec<String> = ds.train.sequences.iter().chain(&ds.test.sequences).map(|m| m.text.clone()).collect();
    let mut encoder = run.model.spec.text_encoder()?;
    let text = TextTable::new(gpu, encoder.as_mut(), &prompts)?;
    let spec = run.model.spec.clone();
    let train = SampleSource { split: &ds.train, layout: spec.layout, normalizer: &spec.normalizer, geometry: &geometry, text: &text };
    let test = SampleSource { split: &ds.test, layout: spec.layout, normalizer: &spec.normalizer, geometry: &geometry, text: &text };
    let test_batch = test_batch(gpu, &test, opts.seed)?;
    let schedule = spec.schedule()?;
    let weights = loss_weight_tensor(gpu, opts.object_weight)?;
    let loop_state = Loop::new(opts, &run, windows.len(), progress);
    let mut pending: Vec<f32> = Vec::new();
    while loop_state.keep_going(run.step).is_ok() {
        let started = Instant::now();
        let batch = training_batch(gpu, &train, &windows, opts, run.step)?;
        let loss = train_step(gpu, &mut run, &schedule, weights.as_ref(), &batch, opts)?;
        if !loss.is_finite() {
            bail!(
                "the training loss became {loss} at step {}; stopped without saving. The last good checkpoint is {} (resume with --resume, perhaps with a lower --lr)",
                run.step + 1, opts.out.join(CHECKPOINT_FILE).display()
            );
        }
        run.step += 1;
        run.training_s += started.elapsed().as_secs_f64();
        pending.push(loss);
        let eval_now = run.step % opts.eval_every == 0;
        if run.step % 10 == 0 || eval_now {
            let test_loss = if eval_now { Some(evaluate(gpu, &run, &schedule, weights.as_ref(), &test_batch)?) } else { None };
            run.curves.push(CurvePoint { step: run.step, train_loss: mean(&pending), test_loss, elapsed_s: run.training_s });
            pending.clear();
        }
        loop_state.report(&run, loss, opts.batch);
        if run.step % opts.checkpoint_every == 0 {
            save_run(&run, opts)?;
        }
    }
    if !pending.is_empty() {
        run.curves.push(CurvePoint { step: run.step, train_loss: mean(&pending), test_loss: None, elapsed_s: run.training_s });
    }
    if run.curves.last().is_none_or(|c| c.test_loss.is_none()) {
        let test_loss = evaluate(gpu, &run, &schedule, weights.as_ref(), &test_batch)?;
        match run.curves.last_mut() {
            Some(last) if last.step == run.step => last.test_loss = Some(test_loss),
            _ => run.curves.push(CurvePoint { step: run.step, train_loss: f32::NAN, test_loss: Some(test_loss), elapsed_s: run.training_s }),
        }
    }
    save_run(&run, opts)?;
    loop_state.finish();
    let summary = summary(gpu, &run, opts, windows.len());
    crate::atomic_file::write_atomic(&opts.out.join("train.json"), serde_json::to_string_pretty(&summary)?.as_bytes())?;
    Ok(summary)
}

fn mean(v: &[f32]) -> f32 {
    v.iter().sum::<f32>() / v.len().max(1) as f32
}

fn summary(gpu: &Gpu, run: &Run, opts: &TrainOptions, training_windows: usize) -> TrainSummary {
    let windows_seen = run.step * opts.batch;
    TrainSummary {
        options: opts.clone(),
        step: run.step,
        windows_seen,
        training_s: run.training_s,
        windows_per_s: windows_seen as f64 / run.training_s.max(1e-9),
        final_train_loss: run.curves.iter().rev().map(|c| c.train_loss).find(|l| l.is_finite()),
        final_test_loss: run.curves.iter().rev().find_map(|c| c.test_loss),
        parameters: run.model.params().numel(),
        training_windows,
        adapter: gpu.adapter_info().name.clone(),
    }
}

fn new_run(gpu: &Gpu, opts: &TrainOptions, ds: &Dataset, windows: &[Window]) -> Result<Run> {
    let checkpoint = opts.out.join(CHECKPOINT_FILE);
    ensure!(!checkpoint.exists(), "{} already holds a training run; pass --resume to continue it or choose another --out", opts.out.display());
    let model = match &opts.init {
        Some(path) => initial_model(gpu, path, opts)?,
        None => Generator::new(gpu, fresh_spec(ds, windows, opts)?)?,
    };
    let ema = duplicate_store(model.params())?;
    let optimizer = AdamW::new(adamw_config(opts), &model.params().tensors().iter().collect::<Vec<_>>())?;
    Ok(Run { model, ema, optimizer, step: 0, training_s: 0.0, curves: Vec::new() })
}

/// The spec of a new model: normaliser, text encoder and default pose from the train split.
fn fresh_spec(ds: &Dataset, windows: &[Window], opts: &TrainOptions) -> Result<GeneratorSpec> {
    let prompts: Vec<String> = ds.train.sequences.iter().map(|m| m.text.clone()).collect();
    let encoder = open_encoder(&opts.text_encoder, &prompts)?;
    let normalizer = fit_normalizer(&ds.train, windows)?;
    let first = windows[0];
    let (pose, _) = canonical_window(&ds.train.window_frames(first)[..FRAME_DIM])?;
    let height = ds.train.sequences[first.sequence].skeleton().shape.height_m;
    GeneratorSpec::new(&opts.config, opts.layout, encoder.as_ref(), normalizer, opts.seed, (pose, height))
}

/// The model `--init` names, checked against the options it is trained further with.
fn initial_model(gpu: &Gpu, path: &Path, opts: &TrainOptions) -> Result<Generator> {
    let mut model = load_model(gpu, path).with_context(|| format!("--init {}", path.display()))?;
    let spec = &model.spec;
    ensure!(spec.config == opts.config, "--init {} is a {} model, but --config is {}; use the same config", path.display(), spec.config, opts.config);
    ensure!(
        spec.layout.tokens() == opts.layout.tokens() && spec.layout.times_known() == opts.layout.times_known(),
        "--init {} has token layout {:?}, but the options ask for {:?} (--dense / --tokens); only the key selection (--unweighted-keys) may change",
        path.display(), spec.layout, opts.layout
    );
    check_same_encoder(&spec.text_encoder, &opts.text_encoder)?;
    // Same tokens, perhaps another key-selection rule: the fine-tuned model records the new one.
    model.spec.layout = opts.layout;
    Ok(model)
}

fn adamw_config(opts: &TrainOptions) -> AdamWConfig {
    AdamWConfig { lr: opts.lr, weight_decay: 0.0, ..AdamWConfig::default() }
}

/// Tensor names of the training checkpoint.
fn state_names(store: &ParamStore) -> Vec<[String; 4]> {
    store.named().map(|(n, _)| [format!("param.{n}"), format!("ema.{n}"), format!("adam_m.{n}"), format!("adam_v.{n}")]).collect()
}

/// (name, tensor) of every parameter, its EMA and its two AdamW moments.
fn state_tensors<'a>(names: &'a [[String; 4]], params: &'a ParamStore, ema: &'a ParamStore, moments: &'a [(Tensor, Tensor)]) -> Vec<(&'a str, &'a Tensor)> {
    let mut named = Vec::with_capacity(4 * names.len());
    for (((n, p), e), (m, v)) in names.iter().zip(params.tensors()).zip(ema.tensors()).zip(moments) {
        named.extend([(n[0].as_str(), p), (n[1].as_str(), e), (n[2].as_str(), m), (n[3].as_str(), v)]);
    }
    named
}

fn save_run(run: &Run, opts: &TrainOptions) -> Result<()> {
    let names = state_names(run.model.params());
    let (_, moments) = run.optimizer.state();
    let named = state_tensors(&names, run.model.params(), &run.ema, moments);
    let mut meta = run.model.spec_metadata()?;
    let state = TrainState { options: opts.clone(), step: run.step, training_s: run.training_s };
    meta.insert("train_state".into(), serde_json::to_string(&state)?);
    meta.insert("curves".into(), serde_json::to_string(&run.curves)?);
    Checkpoint::from_gpu(&named, meta)?.save(&opts.out.join(CHECKPOINT_FILE))?;
    run.model.save(&opts.out.join(MODEL_FILE), &run.ema)?;
    write_curves(&opts.out, &run.curves)
}

/// Optimiser steps the run in `run_dir` has checkpointed.
pub fn checkpointed_steps(run_dir: &Path) -> Result<usize> {
    let path = run_dir.join(CHECKPOINT_FILE);
    let ckpt = Checkpoint::load(&path)?;
    let state: TrainState = serde_json::from_str(ckpt.metadata.get("train_state").with_context(|| format!("{} has no training state", path.display()))?)
        .with_context(|| format!("{}: bad training state", path.display()))?;
    Ok(state.step)
}

fn resume_run(gpu: &Gpu, opts: &TrainOptions) -> Result<Run> {
    let path = opts.out.join(CHECKPOINT_FILE);
    ensure!(path.is_file(), "--resume: {} has no {CHECKPOINT_FILE} (start without --resume)", opts.out.display());
    let ckpt = Checkpoint::load(&path)?;
    let origin = path.display().to_string();
    let spec = Generator::read_spec(&ckpt, &origin)?;
    check_same_encoder(&spec.text_encoder, &opts.text_encoder)?;
    let state: TrainState = serde_json::from_str(ckpt.metadata.get("train_state").with_context(|| format!("{origin} has no training state"))?)
        .with_context(|| format!("{origin}: bad training state"))?;
    opts.same_run(&state.options)?;
    let curves: Vec<CurvePoint> = serde_json::from_str(ckpt.metadata.get("curves").map_or("[]", String::as_str)).context("bad curves in the checkpoint")?;
    let model = Generator::new(gpu, spec)?;
    let ema = duplicate_store(model.params())?;
    let mut optimizer = AdamW::new(adamw_config(opts), &model.params().tensors().iter().collect::<Vec<_>>())?;
    let names = state_names(model.params());
    let moments: Vec<(Tensor, Tensor)> = model.params().tensors().iter()
        .map(|p| Ok((Tensor::zeros(gpu, p.shape())?, Tensor::zeros(gpu, p.shape())?)))
        .collect::<Result<_>>()?;
    let named = state_tensors(&names, model.params(), &ema, &moments);
    ckpt.load_into(&named).with_context(|| format!("restoring {origin}"))?;
    optimizer.load_state(state.step as u64, &moments)?;
    Ok(Run { model, ema, optimizer, step: state.step, training_s: state.training_s, curves })
}

/// The windows of training step `step` and their tokens, all drawn from (seed, step).
struct TrainingBatch {
    x0: Tensor,
    cond: ConditionBatch,
    timesteps: Vec<usize>,
    noise: RngStream,
}

fn training_batch(gpu: &Gpu, source: &SampleSource, windows: &[Window], opts: &TrainOptions, step: usize) -> Result<TrainingBatch> {
    let mut rng = Rng::for_sequence(opts.seed, step as u64);
    let picks: Vec<(Window, bool)> = (0..opts.batch).map(|_| (windows[rng.below(windows.len())], rng.unit_f64() >= HIDE_GOAL_Z)).collect();
    let timesteps: Vec<usize> = (0..opts.batch).map(|_| rng.below(crate::diffusion::generator::DIFFUSION_STEPS)).collect();
    let noise = RngStream::new(rng.next_u64());
    let samples: Vec<Sample> = picks.par_iter().map(|&(w, z)| source.sample(w, z)).collect::<Result<_>>()?;
    batch_tensors(gpu, source.layout, samples, timesteps, noise)
}

fn batch_tensors(gpu: &Gpu, layout: TokenLayout, samples: Vec<Sample>, timesteps: Vec<usize>, noise: RngStream) -> Result<TrainingBatch> {
    let tokens: Vec<f32> = samples.iter().flat_map(|s| s.tokens.iter().copied()).collect();
    let x0 = Tensor::from_slice(gpu, &[samples.len(), layout.tokens(), TOKEN_DIM], &tokens)?;
    let inputs: Vec<_> = samples.into_iter().map(|s| s.inputs).collect();
    Ok(TrainingBatch { x0, cond: ConditionBatch::new(gpu, layout, &inputs)?, timesteps, noise })
}

/// A fixed batch of test windows (spread over the test split) with fixed timesteps and noise.
fn test_batch(gpu: &Gpu, source: &SampleSource, seed: u64) -> Result<TrainingBatch> {
    let all = training_windows(source.split, 30);
    ensure!(!all.is_empty(), "the test split has no 120-frame window to measure the test loss on");
    let n = all.len().min(TEST_WINDOWS);
    let picks: Vec<Window> = (0..n).map(|i| all[i * all.len() / n]).collect();
    let mut rng = Rng::for_sequence(seed ^ 0x7E57, 0);
    let timesteps = (0..n).map(|_| rng.below(crate::diffusion::generator::DIFFUSION_STEPS)).collect();
    let samples: Vec<Sample> = picks.iter().map(|&w| source.sample(w, true)).collect::<Result<_>>()?;
    batch_tensors(gpu, source.layout, samples, timesteps, RngStream::new(rng.next_u64()))
}

/// The per-float loss weights on the GPU; None for the plain L1 (object weight 1).
fn loss_weight_tensor(gpu: &Gpu, object_weight: f32) -> Result<Option<Tensor>> {
    if object_weight == PLAIN_L1_OBJECT_WEIGHT {
        return Ok(None);
    }
    Ok(Some(Tensor::from_slice(gpu, &[TOKEN_DIM], &loss_weights(object_weight))?))
}

/// One optimiser step (one submit); returns the loss.
fn train_step(gpu: &Gpu, run: &mut Run, schedule: &NoiseSchedule, weights: Option<&Tensor>, batch: &TrainingBatch, opts: &TrainOptions) -> Result<f32> {
    let noise = batch.noise.clone().normal(gpu, batch.x0.shape())?;
    let mut g = Graph::training(run.model.params());
    let loss = run.model.training_loss(&mut g, schedule, &batch.x0, &noise, &batch.timesteps, &batch.cond, weights)?;
    let grads = g.backward(&loss)?;
    let params = run.model.params();
    let grads: Vec<Tensor> = params.ids()
        .map(|id| grads.get(id).cloned().map_or_else(|| Tensor::zeros(gpu, params.get(id).shape()), Ok))
        .collect::<Result<_>>()?;
    run.optimizer.config.lr = opts.lr * ((run.step + 1) as f32 / WARMUP_STEPS as f32).min(1.0);
    let tensors: Vec<&Tensor> = params.tensors().iter().collect();
    run.optimizer.step(&tensors, &grads.iter().collect::<Vec<_>>(), Some(opts.max_grad_norm))?;
    let decay = EMA_MAX_DECAY.min((1 + run.step) as f32 / (10 + run.step) as f32);
    ema_update(&run.ema.tensors().iter().collect::<Vec<_>>(), &tensors, decay)?;
    gpu.submit();
    loss.value().to_scalar()
}

/// The test loss of the EMA weights on the fixed test batch.
fn evaluate(gpu: &Gpu, run: &Run, schedule: &NoiseSchedule, weights: Option<&Tensor>, batch: &TrainingBatch) -> Result<f32> {
    let noise = batch.noise.clone().normal(gpu, batch.x0.shape())?;
    let mut g = Graph::inference(&run.ema);
    let loss = run.model.training_loss(&mut g, schedule, &batch.x0, &noise, &batch.timesteps, &batch.cond, weights)?;
    gpu.submit();
    loss.value().to_scalar()
}

/// The stopping rule and the progress bar.
struct Loop {
    target_steps: Option<usize>,
    deadline: Option<Instant>,
    started: Instant,
    start_step: usize,
    bar: Option<indicatif::ProgressBar>,
    budget_s: Option<f64>,
}

impl Loop {
    fn new(opts: &TrainOptions, run: &Run, windows: usize, progress: bool) -> Loop {
        let started = Instant::now();
        let budget_s = opts.minutes.map(|m| m * 60.0);
        let bar = progress.then(|| {
            let bar = indicatif::ProgressBar::new(opts.steps.unwrap_or(0) as u64);
            bar.set_style(indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}").expect("valid template").progress_chars("=> "));
            bar.set_prefix(format!("train generator ({} windows)", windows));
            bar.set_position(run.step as u64);
            bar
        });
        Loop { target_steps: opts.steps, deadline: budget_s.map(|s| started + std::time::Duration::from_secs_f64(s)), started, start_step: run.step, bar, budget_s }
    }

    /// Ok while there is work left; Err(reason) when the run is done.
    fn keep_going(&self, step: usize) -> std::result::Result<(), &'static str> {
        if self.target_steps.is_some_and(|t| step >= t) {
            return Err("steps");
        }
        if self.deadline.is_some_and(|d| Instant::now() >= d) {
            return Err("minutes");
        }
        Ok(())
    }

    fn report(&self, run: &Run, loss: f32, batch: usize) {
        let Some(bar) = &self.bar else { return };
        let elapsed = self.started.elapsed().as_secs_f64();
        let done = run.step - self.start_step;
        let per_step = elapsed / done.max(1) as f64;
        let by_steps = self.target_steps.map(|t| t.saturating_sub(run.step) as f64 * per_step);
        let by_time = self.budget_s.map(|b| (b - elapsed).max(0.0));
        let eta = match (by_steps, by_time) {
            (Some(a), Some(b)) => a.min(b),
            (Some(a), None) | (None, Some(a)) => a,
            (None, None) => 0.0,
        };
        if self.target_steps.is_none() {
            bar.set_length(run.step as u64 + (eta / per_step) as u64);
        }
        bar.set_position(run.step as u64);
        bar.set_message(format!("loss {loss:.4}  {:.1} windows/s  ETA {:.0} s", (done * batch) as f64 / elapsed.max(1e-9), eta));
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

/// Writes `curves.json`, `curves.mcap` (`/curves/train_loss`, `/curves/test_loss`, stamped by
/// training time) and `curves.png` into the run folder.
pub fn write_curves(out: &Path, curves: &[CurvePoint]) -> Result<()> {
    crate::atomic_file::write_atomic(&out.join("curves.json"), serde_json::to_string_pretty(curves)?.as_bytes())?;
    let info = RecordingInfo { generator: format!("hoi-gpu train generator {}", env!("CARGO_PKG_VERSION")), ..Default::default() };
    let mut w = SceneWriter::create(&out.join("curves.mcap"), &info)?;
    for c in curves {
        let t_ns = (c.elapsed_s * 1e9) as u64;
        if c.train_loss.is_finite() {
            w.write_scalar("train_loss", t_ns, c.train_loss as f64)?;
        }
        if let Some(t) = c.test_loss {
            w.write_scalar("test_loss", t_ns, t as f64)?;
        }
    }
    w.finish()?;
    let train: Vec<(f32, f32)> = curves.iter().filter(|c| c.train_loss.is_finite()).map(|c| (c.step as f32, c.train_loss)).collect();
    let test: Vec<(f32, f32)> = curves.iter().filter_map(|c| c.test_loss.map(|t| (c.step as f32, t))).collect();
    line_plot(&[("train loss", [0.2, 0.4, 0.9, 1.0], &train), ("test loss", [0.9, 0.4, 0.1, 1.0], &test)], "step", 720, 360)?
        .write_png(&out.join("curves.png"))
}
