//! `hoi-gpu eval generator`: Table 1 (METRICS.md protocol, test split), the long-horizon table
//! and the sampling speed, as markdown and JSON.
//!
//! Rows: the model with DDPM 1000, DDPM 200 (respaced) and DDIM 50; the "w/o w_i" and dense
//! ("w/o key action") models when given; Lin with the ground-truth keys, with the model's key
//! tokens taken from the ground truth with and without w_i (what the layout itself loses), and
//! with the condition frames only (oracles: they read the ground truth); the no-learning baseline (sees only the
//! model's inputs: the initial pose held, the object moved along the waypoint path); ground truth.
//! Learned rows are mean ± std over sampling seeds.

use super::baseline::{lin_split, LinOptions};
use super::generate::{generate_from_dataset, load_model, Span};
use crate::data::dataset::{Dataset, Split, SplitName, WINDOW_LEN};
use crate::diffusion::generate::{GenerateOptions, Task};
use crate::diffusion::generator::{ConditionBatch, Generator, WindowInputs};
use crate::diffusion::condition::WindowCondition;
use crate::diffusion::sampler::{sample_tokens, Sampler};
use crate::diffusion::tokens::TokenLayout;
use crate::eval::dataset_eval::{evaluate_motion, Window};
use crate::eval::report::generation_table;
use crate::geometry::bps::BPS_DIM;
use crate::gpu::Gpu;
use crate::motion::features::{Frame, FRAME_DIM, OBJ_POS};
use crate::motion::keyactions::{interpolate, key_frames};
use crate::motion::skeleton::NUM_JOINTS;
use anyhow::{ensure, Context, Result};
use glam::{Mat3, Vec3};
use serde_json::{json, Map, Value};
use std::path::PathBuf;
use std::time::Instant;

/// What `eval generator` runs.
#[derive(Clone, Debug)]
pub struct EvalGeneratorOptions {
    pub model: PathBuf,
    pub data: PathBuf,
    /// The "w/o w_i" model (trained with --unweighted-keys), if any.
    pub unweighted: Option<PathBuf>,
    /// The dense "w/o key action" model (trained with --dense), if any.
    pub dense: Option<PathBuf>,
    /// Sampling seeds of the DDPM 200 and DDIM 50 rows, and of the DDPM 1000 row.
    pub seeds: usize,
    pub seeds_1000: usize,
    /// The sampler of the ablation rows and of the long-horizon table.
    pub ablation_sampler: Sampler,
    pub long_sampler: Sampler,
    pub batch: usize,
    /// Also time the samplers.
    pub speed: bool,
    /// Skip the long-horizon table.
    pub skip_long: bool,
}

/// Table 1, the long-horizon table and the speed figures.
pub struct GeneratorEvaluation {
    pub markdown: String,
    pub json: Value,
}

/// A row's metrics: the mean over seeds of the sequence means, plus `<key>_std` over seeds.
fn seeds_row(runs: &[Value]) -> Value {
    let mut out = Map::new();
    let Some(first) = runs.first().and_then(Value::as_object) else { return Value::Object(out) };
    for key in first.keys() {
        let v: Vec<f64> = runs.iter().filter_map(|r| r.get(key).and_then(Value::as_f64)).collect();
        let m = v.iter().sum::<f64>() / v.len() as f64;
        out.insert(key.clone(), json!(m));
        if v.len() > 1 {
            let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64;
            out.insert(format!("{key}_std"), json!(var.sqrt()));
        }
    }
    Value::Object(out)
}

/// Evaluates a prediction split against the ground truth's test split (first 120 frames or whole).
fn score(gt: &Dataset, pred: Split, window: Window) -> Result<crate::eval::dataset_eval::MotionEvaluation> {
    let pred = Dataset { root: gt.root.clone(), info: gt.info.clone(), train: Split::default(), test: pred };
    evaluate_motion(&pred, gt, SplitName::Test, window)
}

/// One learned row: `seeds` sampling runs of `model` with `sampler`.
fn learned_row(gpu: &Gpu, model: &Generator, gt: &Dataset, sampler: Sampler, seeds: usize, batch: usize, label: &str) -> Result<(String, Value, f64)> {
    let started = Instant::now();
    let mut runs = Vec::new();
    for seed in 0..seeds as u64 {
        let t = Instant::now();
        let pred = generate_from_dataset(gpu, model, gt, SplitName::Test, Span::Window, GenerateOptions { sampler, seed, batch })?;
        runs.push(serde_json::to_value(score(gt, pred, Window::default())?.mean)?);
        eprintln!("{label}, seed {seed}: {:.0} s", t.elapsed().as_secs_f64());
    }
    Ok((format!("{label} ({seeds} seed{})", if seeds == 1 { "" } else { "s" }), seeds_row(&runs), started.elapsed().as_secs_f64()))
}

/// The no-learning baseline: every frame is the initial frame, with the object centroid moved
/// along the condition path (x, y through the waypoints, z lerped to the goal's) and its rotation held.
pub fn no_learning_split(gt: &Split, len_of: impl Fn(usize) -> usize) -> Result<Split> {
    let mut out = Split::default();
    for (i, m) in gt.sequences.iter().enumerate() {
        let len = len_of(m.len);
        let task = Task::from_ground_truth(gt.sequence_frames(i), len, &m.text, &m.object)?;
        let z0 = task.first[OBJ_POS.start + 2];
        let mut frames = Vec::with_capacity(len * FRAME_DIM);
        for t in 0..len {
            let mut f = task.first.clone();
            let [x, y] = task.object_xy(t);
            let z = z0 + (task.goal[2] - z0) * t as f32 / (len - 1).max(1) as f32;
            f[OBJ_POS].copy_from_slice(&[x, y, z]);
            frames.extend_from_slice(&f);
        }
        out.push(m.clone(), &frames)?;
    }
    Ok(out)
}

/// The oracle of a token layout: the ground-truth frames that the layout makes tokens of (its key
/// selection over the first 120 frames), interpolated back; what the layout could give with
/// perfect predictions. Sequences shorter than a window are an error.
pub fn layout_oracle_split(gt: &Split, layout: TokenLayout) -> Result<Split> {
    let mut out = Split::default();
    for (i, m) in gt.sequences.iter().enumerate() {
        ensure!(m.len >= WINDOW_LEN, "sequence {} has {} frames; a token layout needs {WINDOW_LEN}", m.name, m.len);
        let window = &gt.sequence_frames(i)[..WINDOW_LEN * FRAME_DIM];
        let mut keys = layout.token_frames(window)?;
        keys.sort_unstable();
        out.push(m.clone(), &interpolate(&keys, &key_frames(window, &keys)?)?)?;
    }
    Ok(out)
}

/// Runs everything.
pub fn evaluate_generator(gpu: &Gpu, opts: &EvalGeneratorOptions) -> Result<GeneratorEvaluation> {
    let gt = Dataset::open(&opts.data)?;
    let model = load_model(gpu, &opts.model)?;
    let mut rows: Vec<(String, Value)> = Vec::new();
    let mut timings = Map::new();
    let main = [(Sampler::Ddpm { steps: 1000 }, opts.seeds_1000), (Sampler::Ddpm { steps: 200 }, opts.seeds), (Sampler::Ddim { steps: 50 }, opts.seeds)];
    for (sampler, seeds) in main.into_iter().filter(|(_, s)| *s > 0) {
        let (label, row, secs) = learned_row(gpu, &model, &gt, sampler, seeds, opts.batch, &format!("Ours, {}", sampler.label()))?;
        timings.insert(label.clone(), json!(secs));
        rows.push((label, row));
    }
    for (path, name) in [(&opts.unweighted, "Ours w/o w_i"), (&opts.dense, "Dense (w/o key action)")] {
        if let Some(p) = path {
            let m = load_model(gpu, p).with_context(|| format!("{name} model"))?;
            let (label, row, secs) = learned_row(gpu, &m, &gt, opts.ablation_sampler, opts.seeds, opts.batch, &format!("{name}, {}", opts.ablation_sampler.label()))?;
            timings.insert(label.clone(), json!(secs));
            rows.push((label, row));
        }
    }
    let lin = lin_split(&gt.test, &LinOptions::default())?;
    rows.push(("Lin, GT keys (oracle)".into(), serde_json::to_value(score(&gt, lin.prediction, Window::default())?.mean)?));
    if let TokenLayout::Keys { tokens, .. } = model.spec.layout {
        for weighted in [true, false] {
            let oracle = layout_oracle_split(&gt.test, TokenLayout::Keys { tokens, weighted })?;
            let label = format!("Lin, the {tokens} key tokens{} of GT (oracle)", if weighted { "" } else { " w/o w_i" });
            rows.push((label, serde_json::to_value(score(&gt, oracle, Window::default())?.mean)?));
        }
    }
    let lin5 = lin_split(&gt.test, &LinOptions { max_keys: Some(5), ..LinOptions::default() })?;
    rows.push(("Lin, the 5 condition frames (oracle)".into(), serde_json::to_value(score(&gt, lin5.prediction, Window::default())?.mean)?));
    let hold = no_learning_split(&gt.test, |len| len.min(WINDOW_LEN))?;
    let hold_eval = score(&gt, hold, Window::default())?;
    rows.push(("No learning (pose held, object on the path)".into(), serde_json::to_value(&hold_eval.mean)?));
    rows.push(("Ground truth".into(), serde_json::to_value(&hold_eval.gt_mean)?));
    let mut md = format!(
        "Table 1: generation metrics, METRICS.md protocol ({} test windows of {}, 120 frames from frame 0; model {}, {}; adapter {}):\n\n{}",
        gt.test.len(), opts.data.display(), opts.model.display(), model.spec.config, gpu.adapter_info().name, generation_table(&rows)
    );
    let mut out = json!({ "table1": rows.iter().map(|(l, v)| json!({"row": l, "metrics": v})).collect::<Vec<_>>(), "eval_seconds": timings });
    if !opts.skip_long {
        let (long_md, long_json) = long_horizon(gpu, &model, &gt, opts)?;
        md.push_str(&long_md);
        out["long_horizon"] = long_json;
    }
    if opts.speed {
        let (speed_md, speed_json) = speed_table(gpu, &model, opts)?;
        md.push_str(&speed_md);
        out["speed"] = speed_json;
    }
    Ok(GeneratorEvaluation { markdown: md, json: out })
}

/// Largest joint jumps (m per frame) of one sequence: (at window joins, within windows); a
/// join is the step from a window's first frame (`joins`, see [`Task::window_joins`]) to the
/// next.
pub fn joint_jumps(frames: &[f32], joins: &[usize]) -> (f32, f32) {
    let n = frames.len() / FRAME_DIM;
    let (mut join, mut within) = (0.0f32, 0.0f32);
    for t in 0..n.saturating_sub(1) {
        let (a, b) = (&frames[t * FRAME_DIM..(t + 1) * FRAME_DIM], &frames[(t + 1) * FRAME_DIM..(t + 2) * FRAME_DIM]);
        let jump = (0..NUM_JOINTS).map(|j| (Frame::joint_from_vector(a, j) - Frame::joint_from_vector(b, j)).length()).fold(0.0, f32::max);
        if joins.contains(&t) {
            join = join.max(jump);
        } else {
            within = within.max(jump);
        }
    }
    (join, within)
}

/// The long-horizon table: whole test sequences, autoregressive.
fn long_horizon(gpu: &Gpu, model: &Generator, gt: &Dataset, opts: &EvalGeneratorOptions) -> Result<(String, Value)> {
    let started = Instant::now();
    let pred = generate_from_dataset(gpu, model, gt, SplitName::Test, Span::Whole, GenerateOptions { sampler: opts.long_sampler, seed: 0, batch: opts.batch })?;
    let secs = started.elapsed().as_secs_f64();
    let (mut wp, mut goal, mut joins, mut within, mut gt_jump) = (Vec::new(), Vec::new(), 0.0f32, 0.0f32, 0.0f32);
    for (i, m) in gt.test.sequences.iter().enumerate() {
        let g = gt.test.sequence_frames(i);
        let p = pred.sequence_frames(i);
        let task = Task::from_ground_truth(g, m.len, &m.text, &m.object)?;
        let obj = |f: &[f32], t: usize| Vec3::from_slice(&f[t * FRAME_DIM + OBJ_POS.start..t * FRAME_DIM + OBJ_POS.end]);
        wp.extend(task.waypoints.iter().map(|&(t, xy)| (obj(p, t).truncate() - glam::Vec2::from(xy)).length() * 1e3));
        goal.push((obj(p, m.len - 1) - Vec3::from(task.goal)).length() * 1e3);
        let joins_at = task.window_joins();
        let (j, w) = joint_jumps(p, &joins_at);
        joins = joins.max(j);
        within = within.max(w);
        let (gj, gw) = joint_jumps(g, &joins_at);
        gt_jump = gt_jump.max(gj.max(gw));
    }
    let eval = score(gt, pred, Window::Whole)?;
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
    let frames: usize = gt.test.sequences.iter().map(|m| m.len).sum();
    let value = json!({
        "sampler": opts.long_sampler.label(), "sequences": gt.test.len(), "frames": frames, "seconds": secs,
        "waypoint_xy_mm": mean(&wp), "waypoints": wp.len(), "goal_mm": mean(&goal), "mpjpe_mm": eval.mean.mpjpe_mm, "fs_mm": eval.mean.fs_mm,
        "gt_fs_mm": eval.gt_mean.fs_mm, "max_jump_at_joins_m": joins, "max_jump_within_windows_m": within, "gt_max_jump_m": gt_jump,
    });
    let md = format!(
        "\nLong horizon: whole test sequences ({} sequences, {} frames, windows of 120 frames chained from the last generated frame, the last one ending on the goal frame; {}, seed 0, {:.0} s):\n\n\
         | waypoint T_xy (mm, {} waypoints) | goal error (mm) | MPJPE (mm) | FS (GT {:.3}) | largest joint jump at window joins (m/frame) | largest within windows | largest in the GT |\n|---|---|---|---|---|---|---|\n\
         | {:.1} | {:.1} | {:.1} | {:.3} | {:.4} | {:.4} | {:.4} |\n",
        gt.test.len(), frames, opts.long_sampler.label(), secs, wp.len(), eval.gt_mean.fs_mm, mean(&wp), mean(&goal), eval.mean.mpjpe_mm, eval.mean.fs_mm, joins, within, gt_jump
    );
    Ok((md, value))
}

/// Seconds per window of each sampler at batch 1 and 32: the time of a few denoising steps,
/// scaled to the sampler's step count (every step costs the same: one network pass).
fn speed_table(gpu: &Gpu, model: &Generator, opts: &EvalGeneratorOptions) -> Result<(String, Value)> {
    let mut models: Vec<(&str, Generator)> = Vec::new();
    if let Some(p) = &opts.dense {
        models.push(("dense", load_model(gpu, p)?));
    }
    let mut md = String::from("\nSampling time per 120-frame window (s), measured over a few denoising steps and scaled to the step count:\n\n| model | tokens | batch | DDPM 1000 | DDPM 200 | DDIM 50 |\n|---|---|---|---|---|---|\n");
    let mut out = Vec::new();
    for (name, m) in std::iter::once(("keys", model)).chain(models.iter().map(|(n, m)| (*n, m))) {
        for batch in [1usize, 32] {
            let per_step = time_step(gpu, m, batch)?;
            let cells: Vec<f64> = [1000usize, 200, 50].iter().map(|&s| per_step * s as f64 / batch as f64).collect();
            md.push_str(&format!("| {name} ({}) | {} | {batch} | {:.2} | {:.2} | {:.2} |\n", m.spec.config, m.spec.layout.tokens(), cells[0], cells[1], cells[2]));
            out.push(json!({"model": name, "config": m.spec.config, "tokens": m.spec.layout.tokens(), "batch": batch, "s_per_step": per_step, "s_per_window": {"ddpm_1000": cells[0], "ddpm_200": cells[1], "ddim_50": cells[2]}}));
        }
    }
    Ok((md, Value::Array(out)))
}

/// Seconds per denoising step of a batch (after one untimed warm-up run).
fn time_step(gpu: &Gpu, model: &Generator, batch: usize) -> Result<f64> {
    let text = vec![0.0; model.spec.text_dim];
    let condition = WindowCondition { first: model.spec.initial_pose.clone(), waypoints_xy: [[0.0; 2]; 3], goal: [0.0; 3], goal_z_known: true, object_rotation: Mat3::IDENTITY };
    let inputs = vec![WindowInputs { condition, bps: vec![0.1; BPS_DIM], text }; batch];
    let cond = ConditionBatch::new(gpu, model.spec.layout, &inputs)?;
    sample_tokens(model, model.params(), &cond, Sampler::Ddim { steps: 2 }, 0)?.to_vec()?;
    let steps = if batch == 1 { 10 } else { 4 };
    let t = Instant::now();
    sample_tokens(model, model.params(), &cond, Sampler::Ddim { steps }, 0)?.to_vec()?;
    Ok(t.elapsed().as_secs_f64() / steps as f64)
}
