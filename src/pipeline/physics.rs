//! Open-loop PD replay of dataset sequences in physics (`hoi-gpu sim replay`'s run): reference
//! state initialisation at frame 0, then PD toward each frame's local rotations with no policy,
//! until the evaluation termination rules fire. How long that survives is the baseline a learned
//! tracking policy must beat.

use crate::data::dataset::Split;
use crate::eval::dataset_eval::decode_frames;
use crate::motion::features::Frame;
use crate::sim::config::TaskConfig;
use crate::sim::pd::PdMode;
use crate::sim::runs::{reference_from_sequence, replay};
use crate::sim::termination::Mode;
use anyhow::{Context, Result};
use rayon::prelude::*;
use serde::Serialize;

/// How one sequence fared.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayRow {
    pub name: String,
    pub object: String,
    pub kind: Option<String>,
    pub frames_total: usize,
    pub frames_survived: usize,
    pub seconds_survived: f32,
    /// The rule that ended the replay; `None` when it reached the end of the sequence.
    pub termination: Option<String>,
}

/// Replays of several sequences.
#[derive(Clone, Debug, Serialize)]
pub struct ReplaySummary {
    /// PD law (`hoi-gpu sim replay --pd`).
    pub pd: &'static str,
    /// Termination rules (`--rules`).
    pub rules: &'static str,
    pub rows: Vec<ReplayRow>,
    pub mean_seconds_survived: f32,
    /// Mean over sequences of survived / total frames.
    pub mean_survived_fraction: f32,
    /// Sequences replayed to their last frame.
    pub completed: usize,
}

/// Replays the first `count` sequences of `split` in parallel (soft-lock PD, evaluation rules);
/// returns the summary and the simulated motion of each, in order.
pub fn replay_sequences(split: &Split, count: usize) -> Result<(ReplaySummary, Vec<Vec<Frame>>)> {
    let task = TaskConfig::default();
    let runs: Vec<(ReplayRow, Vec<Frame>)> = (0..count.min(split.len()))
        .into_par_iter()
        .map(|i| {
            let meta = &split.sequences[i];
            let reference = reference_from_sequence(meta, &decode_frames(split.sequence_frames(i))?, &task)?;
            let r = replay(&reference, PdMode::SoftLock, &task, Mode::Evaluation).with_context(|| format!("replaying sequence {}", meta.name))?;
            let row = ReplayRow {
                name: meta.name.clone(),
                object: meta.object.clone(),
                kind: meta.kind.clone(),
                frames_total: r.frames_total,
                frames_survived: r.frames_survived,
                seconds_survived: r.seconds_survived,
                termination: r.termination,
            };
            Ok((row, r.simulated))
        })
        .collect::<Result<_>>()?;
    let (rows, simulated): (Vec<ReplayRow>, Vec<Vec<Frame>>) = runs.into_iter().unzip();
    let n = rows.len().max(1) as f32;
    let summary = ReplaySummary {
        pd: "soft",
        rules: "evaluation",
        mean_seconds_survived: rows.iter().map(|r| r.seconds_survived).sum::<f32>() / n,
        mean_survived_fraction: rows.iter().map(|r| r.frames_survived as f32 / r.frames_total as f32).sum::<f32>() / n,
        completed: rows.iter().filter(|r| r.termination.is_none()).count(),
        rows,
    };
    Ok((summary, simulated))
}
