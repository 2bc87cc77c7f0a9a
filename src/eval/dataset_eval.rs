//! Dataset-level evaluation (the METRICS.md test protocol): sequences of a prediction folder and a
//! ground-truth folder are matched by name; each pair is evaluated on one window from frame 0 (120
//! frames by default) with the ground truth's object mesh and subject skeleton; results are averaged
//! over sequences.

use super::metrics::generation::WINDOW_FRAMES;
use super::metrics::{generation_metrics, mean_of, physical_metrics, summarize_tracking, tracking_metrics, EvalObject, GenerationMetrics, PhysicalMetrics, TrackingMetrics, TrackingSummary};
use super::metrics::tracking::hand_contacts_from_labels;
use crate::data::dataset::{Dataset, SplitName};
use crate::geometry::mesh::load_obj;
use crate::motion::features::{Frame, FRAME_DIM};
use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::HashMap;

/// How many frames of each sequence to evaluate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Window {
    /// The first `n` frames (the test protocol uses 120).
    First(usize),
    /// Whole sequences (T_xy then uses every 120-frame chunk).
    Whole,
}

impl Default for Window {
    fn default() -> Self {
        Window::First(WINDOW_FRAMES)
    }
}

/// Sequences present in both folders, and those present in only one.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Matching {
    /// (index in the first folder's split, index in the second's), in the first folder's order.
    #[serde(skip)]
    pub pairs: Vec<(usize, usize)>,
    /// Names only the first folder has.
    pub only_in_first: Vec<String>,
    /// Names only the second folder has.
    pub only_in_second: Vec<String>,
}

/// Metrics of one matched sequence.
#[derive(Clone, Debug, Serialize)]
pub struct SequenceResult {
    pub name: String,
    pub object: String,
    /// Frames evaluated.
    pub frames: usize,
    pub metrics: GenerationMetrics,
    /// The ground truth's own physical metrics on the same frames.
    pub gt_physical: PhysicalMetrics,
}

/// Result of `hoi-gpu eval motion`.
#[derive(Clone, Debug, Serialize)]
pub struct MotionEvaluation {
    pub split: &'static str,
    pub window: Window,
    /// Means over sequences.
    pub mean: GenerationMetrics,
    pub gt_mean: PhysicalMetrics,
    pub sequences: Vec<SequenceResult>,
    /// Prediction names without a ground truth, and ground-truth names without a prediction.
    pub unmatched: Matching,
    /// Anything the user should know (short windows, open meshes, unmatched names).
    pub warnings: Vec<String>,
    /// Where we deviate from CHOIS's evaluation.
    pub notes: Vec<&'static str>,
}

/// Deviations from CHOIS's evaluation code, printed with every report.
pub const DEVIATION_NOTES: [&str; 3] = [
    "contact: palm (joints 22/23) within 0.05 m of the nearest object surface point or inside the object (CHOIS: nearest mesh vertex)",
    "P_hand: 218 points per hand on the surface of the simulator's hand block posed by the wrist (CHOIS: 1,535 SMPL-X hand vertices)",
    "H_feet: DBSCAN noise is not a cluster when a real cluster exists (CHOIS's code also considers the noise label)",
];

/// Matches the sequences of `split` in two datasets by name.
pub fn match_sequences(first: &Dataset, second: &Dataset, split: SplitName) -> Matching {
    let (a, b) = (first.split(split), second.split(split));
    let mut m = Matching::default();
    for (i, meta) in a.sequences.iter().enumerate() {
        match b.find(&meta.name) {
            Some(j) => m.pairs.push((i, j)),
            None => m.only_in_first.push(meta.name.clone()),
        }
    }
    m.only_in_second = b.sequences.iter().filter(|s| a.find(&s.name).is_none()).map(|s| s.name.clone()).collect();
    m
}

/// Decodes `[n, 220]` floats into frames.
pub fn decode_frames(flat: &[f32]) -> Result<Vec<Frame>> {
    flat.chunks_exact(FRAME_DIM).map(Frame::from_vector).collect()
}

/// Loads every object mesh the ground truth's matched sequences use, once each.
fn load_objects(gt: &Dataset, split: SplitName, pairs: &[(usize, usize)], warnings: &mut Vec<String>) -> Result<HashMap<String, EvalObject>> {
    let mut out = HashMap::new();
    for &(_, j) in pairs {
        let name = &gt.split(split).sequences[j].object;
        if out.contains_key(name) {
            continue;
        }
        let path = gt.object_path(name);
        let mesh = load_obj(&path).with_context(|| format!("object `{name}` of the ground truth"))?;
        if !mesh.is_closed() {
            warnings.push(format!("object mesh {} is not closed: inside/outside (P_hand, contact) may be wrong", path.display()));
        }
        out.insert(name.clone(), EvalObject::new(&mesh));
    }
    Ok(out)
}

/// Frames of one sequence to evaluate: the window, or less when a folder has fewer (with a warning).
fn window_len(name: &str, pred_len: usize, gt_len: usize, window: Window, warnings: &mut Vec<String>) -> usize {
    let common = pred_len.min(gt_len);
    match window {
        Window::First(w) => {
            if common < w {
                warnings.push(format!("{name}: prediction has {pred_len} frames, ground truth {gt_len}: shorter than the {w}-frame window, evaluating {common}"));
            }
            common.min(w)
        }
        Window::Whole => {
            if pred_len != gt_len {
                warnings.push(format!("{name}: prediction has {pred_len} frames, ground truth {gt_len}: evaluating the first {common}"));
            }
            common
        }
    }
}

/// Evaluates the prediction folder against the ground-truth folder (generation metrics).
pub fn evaluate_motion(pred: &Dataset, gt: &Dataset, split: SplitName, window: Window) -> Result<MotionEvaluation> {
    if let Window::First(0) = window {
        bail!("the evaluation window must have at least one frame");
    }
    let matching = match_sequences(pred, gt, split);
    let split_name = split_label(split);
    if matching.pairs.is_empty() {
        bail!(
            "no sequence of the {split_name} split of {} has a namesake in {} ({} vs {} sequences; e.g. `{}` vs `{}`): evaluate a prediction made from this ground truth",
            pred.root.display(), gt.root.display(), pred.split(split).len(), gt.split(split).len(),
            pred.split(split).sequences.first().map_or("none", |s| s.name.as_str()),
            gt.split(split).sequences.first().map_or("none", |s| s.name.as_str()),
        );
    }
    let mut warnings = Vec::new();
    if !matching.only_in_first.is_empty() {
        warnings.push(format!("{} predicted sequences have no ground truth and are skipped: {}", matching.only_in_first.len(), preview(&matching.only_in_first)));
    }
    if !matching.only_in_second.is_empty() {
        warnings.push(format!("{} ground-truth sequences have no prediction: {}", matching.only_in_second.len(), preview(&matching.only_in_second)));
    }
    let objects = load_objects(gt, split, &matching.pairs, &mut warnings)?;
    let (ps, gs) = (pred.split(split), gt.split(split));
    let lens: Vec<usize> = matching.pairs.iter()
        .map(|&(i, j)| window_len(&gs.sequences[j].name, ps.sequences[i].len, gs.sequences[j].len, window, &mut warnings))
        .collect();
    let sequences = matching.pairs.par_iter().zip(&lens)
        .map(|(&(i, j), &n)| {
            let meta = &gs.sequences[j];
            let object = &objects[&meta.object];
            let skel = meta.skeleton();
            let p = decode_frames(&ps.sequence_frames(i)[..n * FRAME_DIM])?;
            let g = decode_frames(&gs.sequence_frames(j)[..n * FRAME_DIM])?;
            let metrics = generation_metrics(&p, &g, object, &skel).with_context(|| format!("sequence {}", meta.name))?;
            Ok(SequenceResult { name: meta.name.clone(), object: meta.object.clone(), frames: n, metrics, gt_physical: physical_metrics(&g, object, &skel) })
        })
        .collect::<Result<Vec<_>>>()?;
    let all: Vec<GenerationMetrics> = sequences.iter().map(|s| s.metrics.clone()).collect();
    let gt_all: Vec<PhysicalMetrics> = sequences.iter().map(|s| s.gt_physical.clone()).collect();
    Ok(MotionEvaluation {
        split: split_name,
        window,
        mean: mean_of(&all)?.unwrap_or_default(),
        gt_mean: mean_of(&gt_all)?.unwrap_or_default(),
        sequences,
        unmatched: matching,
        warnings,
        notes: DEVIATION_NOTES.to_vec(),
    })
}

/// Tracking metrics of one matched sequence.
#[derive(Clone, Debug, Serialize)]
pub struct TrackedSequence {
    pub name: String,
    pub metrics: TrackingMetrics,
    /// H_feet, FS, P_hand, C_% of the simulated motion.
    pub physical: PhysicalMetrics,
}

/// Result of `hoi-gpu eval track`.
#[derive(Clone, Debug, Serialize)]
pub struct TrackingEvaluation {
    pub split: &'static str,
    pub summary: TrackingSummary,
    /// Physical metrics of the simulated motions and of their references (means over sequences).
    pub sim_physical: PhysicalMetrics,
    pub reference_physical: PhysicalMetrics,
    pub sequences: Vec<TrackedSequence>,
    pub unmatched: Matching,
    pub warnings: Vec<String>,
}

/// Evaluates simulated motions (their contact labels are the contacts the simulator measured)
/// against reference motions, sequences matched by name, whole sequences.
pub fn evaluate_tracking(sim: &Dataset, reference: &Dataset, split: SplitName) -> Result<TrackingEvaluation> {
    let matching = match_sequences(sim, reference, split);
    if matching.pairs.is_empty() {
        bail!("no sequence of the {} split of {} has a namesake in {}", split_label(split), sim.root.display(), reference.root.display());
    }
    let mut warnings = Vec::new();
    if !matching.only_in_second.is_empty() {
        warnings.push(format!("{} reference sequences were not simulated: {}", matching.only_in_second.len(), preview(&matching.only_in_second)));
    }
    let objects = load_objects(reference, split, &matching.pairs, &mut warnings)?;
    let (ss, rs) = (sim.split(split), reference.split(split));
    for &(i, j) in &matching.pairs {
        let (sl, rl) = (ss.sequences[i].len, rs.sequences[j].len);
        if sl > rl {
            warnings.push(format!("{}: simulation has {sl} frames, longer than its reference ({rl}); evaluating the first {rl}", rs.sequences[j].name));
        }
    }
    let sequences = matching.pairs.par_iter()
        .map(|&(i, j)| {
            let meta = &rs.sequences[j];
            let s = decode_frames(ss.sequence_frames(i))?;
            let r = decode_frames(rs.sequence_frames(j))?;
            let s = &s[..s.len().min(r.len())];
            let metrics = tracking_metrics(s, &hand_contacts_from_labels(s), &r).with_context(|| format!("sequence {}", meta.name))?;
            let object = &objects[&meta.object];
            let skel = meta.skeleton();
            Ok((TrackedSequence { name: meta.name.clone(), metrics, physical: physical_metrics(s, object, &skel) }, physical_metrics(&r, object, &skel)))
        })
        .collect::<Result<Vec<_>>>()?;
    let metrics: Vec<TrackingMetrics> = sequences.iter().map(|(t, _)| t.metrics.clone()).collect();
    let sim_phys: Vec<PhysicalMetrics> = sequences.iter().map(|(t, _)| t.physical.clone()).collect();
    let ref_phys: Vec<PhysicalMetrics> = sequences.iter().map(|(_, r)| r.clone()).collect();
    Ok(TrackingEvaluation {
        split: split_label(split),
        summary: summarize_tracking(&metrics),
        sim_physical: mean_of(&sim_phys)?.unwrap_or_default(),
        reference_physical: mean_of(&ref_phys)?.unwrap_or_default(),
        sequences: sequences.into_iter().map(|(t, _)| t).collect(),
        unmatched: matching,
        warnings,
    })
}

fn split_label(split: SplitName) -> &'static str {
    match split {
        SplitName::Train => "train",
        SplitName::Test => "test",
    }
}

/// The first few names of a list, for messages.
fn preview(names: &[String]) -> String {
    let shown: Vec<&str> = names.iter().take(5).map(String::as_str).collect();
    if names.len() > shown.len() { format!("{}, ...", shown.join(", ")) } else { shown.join(", ") }
}
