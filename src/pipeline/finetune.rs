//! The data steps of mutual fine-tuning (SimGenHOI, Sec. 3.4): the conditions a round generates
//! from (train-split windows, plus copies with perturbed waypoints and goals), which executions
//! are kept, and the mixed training set the generator is fine-tuned on (the kept simulated motions
//! added to the original train split; the generator's own window sampler then extracts their key
//! actions like any other sequence's).

use super::baseline::object_files;
use super::generate::run_tasks;
use crate::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split, WINDOW_LEN};
use crate::diffusion::generate::{GenerateOptions, Task};
use crate::diffusion::generator::Generator;
use crate::diffusion::samples::ObjectGeometry;
use crate::eval::metrics::TrackingMetrics;
use crate::gpu::Gpu;
use crate::rng::Rng;
use anyhow::{ensure, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which executions of generated motions count as successful (PHYSICS.md / METRICS.md rules);
/// only executions that reached the reference's last frame are ever kept.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeepRule {
    /// No termination, mean body error never above 0.5 m, object never 0.25 m off (`succ`).
    pub require_succ: bool,
    pub require_succ_cont: bool,
    pub require_succ_tgt: bool,
}

impl Default for KeepRule {
    fn default() -> Self {
        KeepRule { require_succ: true, require_succ_cont: true, require_succ_tgt: true }
    }
}

impl KeepRule {
    /// Whether an execution of `reference_frames` frames is kept. It must always have reached the
    /// last frame: a shorter motion gives the generator no full training window.
    pub fn keeps(&self, m: &TrackingMetrics, reference_frames: usize) -> bool {
        m.frames == reference_frames && (!self.require_succ || m.succ) && (!self.require_succ_cont || m.succ_cont) && (!self.require_succ_tgt || m.succ_tgt)
    }
}

/// Conditions of a round: the first window of every train-split sequence (at most `max_tasks`
/// sequences, evenly spread), and `perturbed_copies` copies of each with every waypoint and the
/// goal moved by up to `perturb_m` in x and y (uniform, drawn from `seed`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskPlan {
    pub max_tasks: Option<usize>,
    pub perturbed_copies: usize,
    pub perturb_m: f32,
}

impl TaskPlan {
    pub fn validate(&self) -> Result<()> {
        ensure!(self.max_tasks != Some(0), "max_tasks must be at least 1 (or null for every sequence)");
        ensure!(self.perturb_m.is_finite() && (0.0..=1.0).contains(&self.perturb_m), "perturb_m {} must lie in [0, 1] m", self.perturb_m);
        Ok(())
    }
}

/// The sequences picked from `split`: every one, or `max` spread evenly over it.
fn picked(len: usize, max: Option<usize>) -> Vec<usize> {
    match max {
        Some(m) if m < len => (0..m).map(|i| i * len / m).collect(),
        _ => (0..len).collect(),
    }
}

/// The round's tasks with the records their generated motions are stored under.
pub fn round_tasks(split: &Split, plan: &TaskPlan, seed: u64) -> Result<Vec<(SequenceMeta, Task)>> {
    let mut out = Vec::new();
    for i in picked(split.len(), plan.max_tasks) {
        let meta = &split.sequences[i];
        if meta.len < WINDOW_LEN {
            continue;
        }
        let task = Task::from_ground_truth(split.sequence_frames(i), WINDOW_LEN, &meta.text, &meta.object).with_context(|| format!("sequence {}", meta.name))?;
        let mut rng = Rng::for_sequence(seed, i as u64);
        for copy in 1..=plan.perturbed_copies {
            let mut t = task.clone();
            let mut jitter = || [rng.range(-plan.perturb_m, plan.perturb_m), rng.range(-plan.perturb_m, plan.perturb_m)];
            for (_, xy) in &mut t.waypoints {
                let d = jitter();
                *xy = [xy[0] + d[0], xy[1] + d[1]];
            }
            let d = jitter();
            t.goal = [t.goal[0] + d[0], t.goal[1] + d[1], t.goal[2]];
            out.push((SequenceMeta { name: format!("{}_p{copy}", meta.name), ..meta.clone() }, t));
        }
        out.push((meta.clone(), task));
    }
    ensure!(!out.is_empty(), "no train-split sequence has a {WINDOW_LEN}-frame window to generate from");
    Ok(out)
}

/// Generates every task; the motions in a split under the tasks' records.
pub fn generate_round(gpu: &Gpu, model: &Generator, gt: &Dataset, tasks: &[(SequenceMeta, Task)], opts: GenerateOptions) -> Result<Split> {
    let geometry = ObjectGeometry::of_dataset(gt, &[&gt.train])?;
    let plain: Vec<Task> = tasks.iter().map(|(_, t)| t.clone()).collect();
    let frames = run_tasks(gpu, model, &geometry, &plain, opts)?;
    let mut out = Split::default();
    for ((meta, _), f) in tasks.iter().zip(frames) {
        out.push(meta.clone(), &f)?;
    }
    Ok(out)
}

/// Copies of each kept sequence so that they make up about `share` of the mixed train split's
/// frames (at least one copy, at most 64).
pub fn copies_for_share(original_frames: usize, kept_frames: usize, share: f32) -> usize {
    if kept_frames == 0 || share <= 0.0 {
        return 0;
    }
    let wanted = share as f64 / (1.0 - share as f64).max(1e-6) * original_frames as f64;
    ((wanted / kept_frames as f64).round() as usize).clamp(1, 64)
}

/// Writes the mixed dataset: `gt`'s train split plus `copies` copies of every `kept` sequence
/// (named `<name>_k<copy>`), `gt`'s test split unchanged.
pub fn write_mixed(out: &Path, gt: &Dataset, kept: &Split, copies: usize) -> Result<Dataset> {
    let mut train = gt.train.clone();
    for c in 1..=copies {
        for (i, meta) in kept.sequences.iter().enumerate() {
            train.push(SequenceMeta { name: format!("{}_k{c}", meta.name), ..meta.clone() }, kept.sequence_frames(i))?;
        }
    }
    let mut objects = object_files(gt, &gt.train)?;
    objects.extend(object_files(gt, &gt.test)?);
    objects.sort();
    objects.dedup();
    let info = DatasetInfo {
        generator: format!("hoi-gpu train {} (mutual fine-tuning)", env!("CARGO_PKG_VERSION")),
        seed: gt.info.seed,
        split_rule: format!("train: the train split of {} plus {copies} × {} kept executions; test: its test split", gt.root.display(), kept.len()),
        counts: Default::default(),
    };
    Dataset::write(out, info, &train, &gt.test, &objects)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn copies_reach_the_share() {
        assert_eq!(copies_for_share(1000, 100, 0.5), 10);
        assert_eq!(copies_for_share(1000, 100, 0.2), 3);
        assert_eq!(copies_for_share(1000, 0, 0.5), 0);
        assert_eq!(copies_for_share(10, 1000, 0.5), 1);
        assert_eq!(copies_for_share(1_000_000, 1, 0.9), 64);
    }

    #[test]
    fn picks_spread_over_the_split() {
        assert_eq!(picked(10, Some(3)), vec![0, 3, 6]);
        assert_eq!(picked(3, Some(5)), vec![0, 1, 2]);
        assert_eq!(picked(4, None), vec![0, 1, 2, 3]);
    }
}
