//! The "Lin" baseline of METRICS.md: ground-truth key actions, linearly interpolated.
//!
//! For every sequence of a split, the test-protocol window (the first 120 frames) is reduced to key
//! actions with `motion::keyactions::extract`, the condition frames 0, 29, 59, 89, 119 forced as
//! keys, and interpolated back to dense frames (positions lerped, rotations slerped). The result
//! is a prediction dataset folder (same format and sequence names, objects copied), so
//! `hoi-gpu eval motion --pred OUT --gt DATA` scores it like any model's output. It shows what a
//! perfect key-action predictor would score, and how much of the error is interpolation alone.

use crate::data::dataset::{Dataset, DatasetInfo, Split, SplitName, WINDOW_LEN};
use crate::motion::features::FRAME_DIM;
use crate::motion::keyactions::{extract, interpolate, key_frames, ExtractOptions, KeyActionSummary, DEFAULT_THRESHOLD_M};
use anyhow::{ensure, Context, Result};
use serde::Serialize;
use std::path::Path;

/// Frames of the protocol window that carry conditions; they are always keys.
pub use crate::diffusion::tokens::CONDITION_FRAMES;

/// Written to the prediction folder's `dataset.json`.
pub const LIN_GENERATOR: &str = concat!("hoi-gpu baseline lin ", env!("CARGO_PKG_VERSION"));

/// Options of the Lin baseline.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LinOptions {
    /// Key-action extraction threshold on the weighted joint error (m).
    pub threshold_m: f32,
    /// Upper bound on keys per window, condition frames included.
    pub max_keys: Option<usize>,
    /// The split to predict (the other split of the output folder stays empty).
    #[serde(serialize_with = "serialize_split")]
    pub split: SplitName,
}

impl Default for LinOptions {
    fn default() -> Self {
        LinOptions { threshold_m: DEFAULT_THRESHOLD_M, max_keys: None, split: SplitName::Test }
    }
}

fn serialize_split<S: serde::Serializer>(s: &SplitName, ser: S) -> Result<S::Ok, S::Error> {
    ser.serialize_str(split_label(*s))
}

/// `train` or `test`.
pub fn split_label(s: SplitName) -> &'static str {
    match s {
        SplitName::Train => "train",
        SplitName::Test => "test",
    }
}

/// The key frames chosen for one sequence's window.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SequenceKeys {
    pub name: String,
    /// Frames in the window (120 unless the sequence is shorter).
    pub frames: usize,
    /// Key frame indices, sorted; the condition frames inside the window are among them.
    pub keys: Vec<usize>,
}

/// Key-count statistics over the predicted sequences.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KeyCountStats {
    pub sequences: usize,
    pub min_keys: usize,
    pub max_keys: usize,
    pub mean_keys: f32,
    pub median_keys: f32,
    /// Sequences shorter than the 120-frame window (predicted over their whole length).
    pub short_sequences: usize,
    /// Sequences whose key budget ran out before the threshold was met.
    pub budget_limited: usize,
    /// Key counts, reconstruction errors and contact agreement pooled over all windows.
    pub pooled: KeyActionSummary,
}

impl KeyCountStats {
    fn of(sequences: &[SequenceKeys], summaries: &[KeyActionSummary], threshold_m: f32) -> Result<KeyCountStats> {
        let pooled = KeyActionSummary::combine(summaries).context("no sequence to take key statistics of")?;
        let mut counts: Vec<usize> = sequences.iter().map(|s| s.keys.len()).collect();
        counts.sort_unstable();
        let mid = counts.len() / 2;
        let median_keys = if counts.len() % 2 == 1 { counts[mid] as f32 } else { (counts[mid - 1] + counts[mid]) as f32 / 2.0 };
        Ok(KeyCountStats {
            sequences: sequences.len(),
            min_keys: counts[0],
            max_keys: counts[counts.len() - 1],
            mean_keys: pooled.keys_per_window(),
            median_keys,
            short_sequences: sequences.iter().filter(|s| s.frames < WINDOW_LEN).count(),
            budget_limited: summaries.iter().filter(|s| s.max_weighted_error_m >= threshold_m).count(),
            pooled,
        })
    }
}

/// Markdown table of key-count statistics, one row per (label, statistics).
pub fn key_count_table(rows: &[(&str, &KeyCountStats)]) -> String {
    let mut s = String::from(
        "| | sequences | keys/window mean (median, min-max) | frames per key | max joint err (mm) | mean joint err (mm) | max weighted err (mm) | max object err (mm) | contact agreement | budget-limited | shorter than 120 |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (label, k) in rows {
        let p = &k.pooled;
        s.push_str(&format!(
            "| {label} | {} | {:.2} ({:.1}, {}-{}) | {:.2} | {:.1} | {:.2} | {:.1} | {:.1} | {:.3} | {} | {} |\n",
            k.sequences, k.mean_keys, k.median_keys, k.min_keys, k.max_keys, p.compression_ratio(),
            p.max_joint_error_m * 1e3, p.mean_joint_error_m * 1e3, p.max_weighted_error_m * 1e3, p.max_object_error_m * 1e3,
            p.contact_agreement, k.budget_limited, k.short_sequences,
        ));
    }
    s
}

/// The Lin prediction of one split.
#[derive(Clone, Debug)]
pub struct LinBaseline {
    pub options: LinOptions,
    /// Predicted windows, one per ground-truth sequence, same names and records.
    pub prediction: Split,
    pub sequences: Vec<SequenceKeys>,
    pub stats: KeyCountStats,
}

/// The extraction options for a window of `frames` frames: the condition frames inside it forced.
fn extract_options(opts: &LinOptions, frames: usize) -> ExtractOptions {
    let forced = CONDITION_FRAMES.iter().copied().filter(|&f| f < frames).collect();
    ExtractOptions { threshold_m: opts.threshold_m, forced, max_keys: opts.max_keys, ..ExtractOptions::default() }
}

/// Predicts every sequence of `gt` (one split) with interpolated ground-truth key actions.
pub fn lin_split(gt: &Split, opts: &LinOptions) -> Result<LinBaseline> {
    ensure!(!gt.is_empty(), "the {} split has no sequences to predict", split_label(opts.split));
    let mut prediction = Split::default();
    let mut sequences = Vec::with_capacity(gt.len());
    let mut summaries = Vec::with_capacity(gt.len());
    for (i, meta) in gt.sequences.iter().enumerate() {
        let frames = meta.len.min(WINDOW_LEN);
        ensure!(frames >= 2, "sequence {} has {} frame(s); key actions need at least 2", meta.name, meta.len);
        let window = &gt.sequence_frames(i)[..frames * FRAME_DIM];
        let extract_opts = extract_options(opts, frames);
        let (keys, summary) = predict_window(window, &extract_opts).with_context(|| format!("sequence {}", meta.name))?;
        let dense = interpolate(&keys, &key_frames(window, &keys)?)?;
        prediction.push(meta.clone(), &dense)?;
        sequences.push(SequenceKeys { name: meta.name.clone(), frames, keys });
        summaries.push(summary);
    }
    let stats = KeyCountStats::of(&sequences, &summaries, opts.threshold_m)?;
    Ok(LinBaseline { options: opts.clone(), prediction, sequences, stats })
}

/// Key frames of one window and the statistics `motion::keyactions` reports for them.
fn predict_window(window: &[f32], opts: &ExtractOptions) -> Result<(Vec<usize>, KeyActionSummary)> {
    let keys = extract(window, opts)?;
    let frames = window.len() / FRAME_DIM;
    let summary = KeyActionSummary::of_motion(window, frames, opts)?
        .context("key statistics of a window taken as one whole window")?;
    Ok((keys, summary))
}

/// Runs the Lin baseline on `gt` and writes the prediction folder `out` (see
/// [`check_output_folder`] for what may already be there).
pub fn write_lin(gt: &Dataset, out: &Path, opts: &LinOptions) -> Result<(Dataset, LinBaseline)> {
    let lin = lin_split(gt.split(opts.split), opts)?;
    let objects = object_files(gt, &lin.prediction)?;
    let info = DatasetInfo {
        generator: LIN_GENERATOR.to_string(),
        seed: gt.info.seed,
        split_rule: format!(
            "Lin baseline of {} ({}): {} split only, first {WINDOW_LEN} frames, threshold {} m, max keys {}",
            gt.root.display(), gt.info.generator, split_label(opts.split), opts.threshold_m,
            opts.max_keys.map_or("none".to_string(), |k| k.to_string()),
        ),
        counts: Default::default(),
    };
    let (train, test) = match opts.split {
        SplitName::Train => (&lin.prediction, &Split::default()),
        SplitName::Test => (&Split::default(), &lin.prediction),
    };
    let written = Dataset::write(out, info, train, test, &objects)
        .with_context(|| format!("cannot write the Lin prediction to {}", out.display()))?;
    Ok((written, lin))
}

/// (name, OBJ text) of every object the predicted sequences use, read from the ground truth.
pub fn object_files(gt: &Dataset, prediction: &Split) -> Result<Vec<(String, String)>> {
    let mut names: Vec<&str> = prediction.sequences.iter().map(|m| m.object.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    names.into_iter()
        .map(|name| {
            let path = gt.object_path(name);
            let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read object mesh {}", path.display()))?;
            Ok((name.to_string(), text))
        })
        .collect()
}

/// An output dataset folder must not be the ground-truth folder `gt_dir`, and must pass
/// [`Dataset::check_output_folder`].
pub fn check_output_folder(out: &Path, gt_dir: &Path, overwrite: bool) -> Result<()> {
    let same = match (out.canonicalize(), gt_dir.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    ensure!(!same, "--out {} is the ground-truth folder itself; choose another folder for the prediction", out.display());
    Dataset::check_output_folder(out, overwrite)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_windows_force_only_the_condition_frames_they_contain() {
        let opts = LinOptions::default();
        assert_eq!(extract_options(&opts, 120).forced, vec![0, 29, 59, 89, 119]);
        assert_eq!(extract_options(&opts, 60).forced, vec![0, 29, 59]);
        assert_eq!(extract_options(&opts, 1).forced, vec![0]);
    }
}
