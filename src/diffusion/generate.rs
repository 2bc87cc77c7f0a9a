//! From conditions in world coordinates to dense 30 fps motion, window by window.
//!
//! A [`Task`] is one sequence to generate: its first frame, the object's x, y at waypoint frames,
//! its goal at the last frame, text and object. A task longer than one window is generated
//! autoregressively: window k starts at frame 119·k from the last generated frame of window k − 1
//! (its initial state), except the last window, which starts 120 frames before the end from the
//! frame generated there (the frames after it are generated again), so the goal and its height
//! are always a window's frame 119 and no window runs past the end. A window's conditions at its
//! frames 29, 59, 89, 119 are the object path (the waypoints joined by straight lines) at those
//! frames; frame 119's height is given only where the window reaches the goal. The windows of every task are batched.
//! Decoding: tokens → key frames (times clamped and sorted, collisions merged) → denormalised →
//! world axes → lerp/slerp to 30 fps; frame 0 of each window is the given initial state itself.

use super::condition::WindowCondition;
use super::generator::{ConditionBatch, Generator, WindowInputs};
use super::sampler::{sample_tokens, Sampler};
use super::samples::{ObjectGeometry, TextTable};
use super::tokens::{decode_tokens, CONDITION_FRAMES, TOKEN_DIM};
use crate::data::dataset::WINDOW_LEN;
use crate::motion::features::{CanonicalFrame, PositionNormalizer, FRAME_DIM, OBJ_POS};
use crate::motion::keyactions::interpolate;
use crate::nn::params::ParamStore;
use anyhow::{ensure, Context, Result};
use glam::Vec3;

/// New frames each further window adds (its frame 0 is the previous window's last).
pub const WINDOW_ADVANCE: usize = WINDOW_LEN - 1;

/// One sequence to generate, in world coordinates (metres, z up).
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    /// Frame 0 (220 floats).
    pub first: Vec<f32>,
    /// Object centroid x, y at frames strictly between 0 and `frames − 1`, increasing.
    pub waypoints: Vec<(usize, [f32; 2])>,
    /// Object centroid at frame `frames − 1`.
    pub goal: [f32; 3],
    pub frames: usize,
    pub text: String,
    pub object: String,
}

impl Task {
    /// The test protocol's conditions of a ground-truth sequence (`frames` of 220 floats), over
    /// its first `len` frames: waypoints every 30 frames (29, 59, ...) before the last frame, the
    /// goal at the last frame.
    pub fn from_ground_truth(frames: &[f32], len: usize, text: &str, object: &str) -> Result<Task> {
        ensure!(len >= 2 && frames.len() >= len * FRAME_DIM, "a task needs at least 2 frames of ground truth, got {}", frames.len() / FRAME_DIM);
        let obj = |f: usize| &frames[f * FRAME_DIM + OBJ_POS.start..f * FRAME_DIM + OBJ_POS.end];
        let waypoints = (29..len - 1).step_by(30).map(|f| (f, [obj(f)[0], obj(f)[1]])).collect();
        let g = obj(len - 1);
        Ok(Task { first: frames[..FRAME_DIM].to_vec(), waypoints, goal: [g[0], g[1], g[2]], frames: len, text: text.into(), object: object.into() })
    }

    pub fn validate(&self) -> Result<()> {
        ensure!(self.first.len() == FRAME_DIM, "the first frame has {} floats, expected {FRAME_DIM}", self.first.len());
        ensure!(self.frames >= 2, "a task needs at least 2 frames, got {}", self.frames);
        let mut last = 0;
        for &(f, _) in &self.waypoints {
            ensure!(f > last && f < self.frames - 1, "waypoint frames must increase strictly inside 1..{}, got {f} after {last}", self.frames - 1);
            last = f;
        }
        ensure!(self.first.iter().chain(self.goal.iter()).all(|v| v.is_finite()), "the task has non-finite values");
        Ok(())
    }

    /// Windows needed to cover the task.
    pub fn windows(&self) -> usize {
        (self.frames - 1).div_ceil(WINDOW_ADVANCE).max(1)
    }

    /// First frame of window `k`: 119 new frames per window, but never closer than 120 frames
    /// to the end, so the last window ends exactly on the goal frame.
    pub fn window_start(&self, k: usize) -> usize {
        (k * WINDOW_ADVANCE).min(self.frames.saturating_sub(WINDOW_LEN))
    }

    /// The frames at which windows 1, 2, ... start (where one window joins the next).
    pub fn window_joins(&self) -> Vec<usize> {
        (1..self.windows()).map(|k| self.window_start(k)).collect()
    }

    /// The object path's x, y at frame `f`: straight lines through frame 0, the waypoints and the
    /// goal; the goal after the last frame.
    pub fn object_xy(&self, f: usize) -> [f32; 2] {
        let start = (0, [self.first[OBJ_POS.start], self.first[OBJ_POS.start + 1]]);
        let end = (self.frames - 1, [self.goal[0], self.goal[1]]);
        let knots: Vec<(usize, [f32; 2])> = std::iter::once(start).chain(self.waypoints.iter().copied()).chain(std::iter::once(end)).collect();
        for w in knots.windows(2) {
            let ((fa, a), (fb, b)) = (w[0], w[1]);
            if f <= fb {
                let s = (f.saturating_sub(fa)) as f32 / (fb - fa).max(1) as f32;
                return [a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s];
            }
        }
        end.1
    }

    /// The object targets of the window starting at frame `start` (window frames 29, 59, 89,
    /// 119), and whether frame 119's height is given (the window reaches the goal).
    pub fn window_targets(&self, start: usize) -> ([Vec3; 4], bool) {
        let reaches_goal = start + WINDOW_LEN >= self.frames;
        let targets = std::array::from_fn(|k| {
            let f = start + CONDITION_FRAMES[k + 1];
            let [x, y] = self.object_xy(f);
            Vec3::new(x, y, if k == 3 && reaches_goal { self.goal[2] } else { 0.0 })
        });
        (targets, reaches_goal)
    }
}

/// How to sample.
#[derive(Clone, Copy, Debug)]
pub struct GenerateOptions {
    pub sampler: Sampler,
    pub seed: u64,
    /// Windows per sampling batch.
    pub batch: usize,
}

/// Generates every task: dense world frames, `task.frames` of them per task.
pub fn generate(model: &Generator, weights: &ParamStore, geometry: &ObjectGeometry, text: &TextTable, tasks: &[Task], opts: GenerateOptions) -> Result<Vec<Vec<f32>>> {
    ensure!(opts.batch > 0, "the sampling batch must hold at least one window");
    for (i, t) in tasks.iter().enumerate() {
        t.validate().with_context(|| format!("task {i}"))?;
    }
    let mut out: Vec<Vec<f32>> = tasks.iter().map(|t| t.first.clone()).collect();
    let rounds = tasks.iter().map(Task::windows).max().unwrap_or(0);
    for k in 0..rounds {
        let active: Vec<usize> = (0..tasks.len()).filter(|&i| k < tasks[i].windows()).collect();
        for (c, chunk) in active.chunks(opts.batch).enumerate() {
            let seed = opts.seed.wrapping_add(((k as u64) << 32) | c as u64);
            let windows = generate_windows(model, weights, geometry, text, tasks, &out, chunk, k, opts.sampler, seed)?;
            for (&i, frames) in chunk.iter().zip(windows) {
                out[i].truncate((tasks[i].window_start(k) + 1) * FRAME_DIM);
                out[i].extend_from_slice(&frames[FRAME_DIM..]);
            }
        }
    }
    for (o, t) in out.iter_mut().zip(tasks) {
        o.truncate(t.frames * FRAME_DIM);
    }
    Ok(out)
}

/// Window `k` of each task in `chunk`, each starting from the frame generated so far at the
/// window's start: [120, 220] world frames per task.
#[allow(clippy::too_many_arguments)]
fn generate_windows(model: &Generator, weights: &ParamStore, geometry: &ObjectGeometry, text: &TextTable, tasks: &[Task], so_far: &[Vec<f32>], chunk: &[usize], k: usize, sampler: Sampler, seed: u64) -> Result<Vec<Vec<f32>>> {
    let normalizer = &model.spec.normalizer;
    let mut inputs = Vec::with_capacity(chunk.len());
    let mut frames = Vec::with_capacity(chunk.len());
    for &i in chunk {
        let t = &tasks[i];
        let start = t.window_start(k);
        let first = &so_far[i][start * FRAME_DIM..(start + 1) * FRAME_DIM];
        let (targets, z_known) = t.window_targets(start);
        let (condition, canonical) = WindowCondition::from_world(first, targets, z_known, normalizer)?;
        let bps = geometry.bps(&t.object, &condition)?;
        inputs.push(WindowInputs { condition, bps, text: text.get(&t.text)?.to_vec() });
        frames.push((first.to_vec(), canonical));
    }
    let cond = ConditionBatch::new(weights.tensors()[0].gpu(), model.spec.layout, &inputs)?;
    let tokens = sample_tokens(model, weights, &cond, sampler, seed)?.to_vec()?;
    let per_window = model.spec.layout.tokens() * TOKEN_DIM;
    tokens.chunks_exact(per_window).zip(frames).map(|(tok, (first, canonical))| decode_window(tok, normalizer, &canonical, &first)).collect()
}

/// Dense world frames [120, 220] of one window's tokens; frame 0 is `first` exactly.
pub fn decode_window(tokens: &[f32], normalizer: &PositionNormalizer, canonical: &CanonicalFrame, first: &[f32]) -> Result<Vec<f32>> {
    let mut keys = decode_tokens(tokens)?;
    normalizer.denormalize(&mut keys.vectors)?;
    canonical.to_world(&mut keys.vectors)?;
    keys.vectors[..FRAME_DIM].copy_from_slice(first);
    interpolate(&keys.frames, &keys.vectors)
}
