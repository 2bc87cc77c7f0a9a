//! `hoi-gpu infer`: the paper's Algorithm 1 on one task a user wrote (SPEC.json, see
//! [`super::generate`]): autoregressive key-action generation window by window, interpolation to
//! 30 fps, R2G and kinematic velocities (the reference), then the tracking policy executes it in
//! physics under the evaluation rules. What comes out is what physics did, not what the generator
//! drew: `OUT` is a dataset folder holding the simulated motion (its test split), `OUT/reference`
//! the generated reference, `OUT/infer.json` the figures ([`InferReport`]), and optionally an MCAP
//! (simulated motion, reference as the ghost) and a PNG (reference filmstrip above the simulated
//! one, the spec's waypoints and goal drawn on both).

use super::generate::{generate_spec, load_model, parse_spec, spec_meta, spec_waypoints, write_generated, SpecTask};
use crate::data::dataset::{Dataset, Split, SplitName};
use crate::diffusion::generate::GenerateOptions;
use crate::eval::dataset_eval::decode_frames;
use crate::eval::metrics::generation::{physical_metrics, PhysicalMetrics};
use crate::eval::metrics::hands::EvalObject;
use crate::eval::metrics::tracking::{hand_contacts_from_labels, tracking_metrics, TrackingMetrics, TARGET_RADIUS_M};
use crate::geometry::objects::object;
use crate::gpu::Gpu;
use crate::io::render::{filmstrip, FilmstripOptions, Image};
use crate::io::view::{LoadedSequence, Waypoint};
use crate::motion::features::Frame;
use crate::sim::runs::{reference_from_sequence, reference_with_object};
use crate::sim::vec_env::Reference;
use crate::sim::world::ObjectDesc;
use crate::rl::track::{track_references, write_ghost_mcap, write_tracks, Controller};
use crate::rl::train::TrainedPolicy;
use anyhow::{Context, Result};
use std::sync::Arc;
use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Subfolder of `OUT` with the generated reference (a dataset folder).
pub const REFERENCE_FOLDER: &str = "reference";
/// The figures of a run, in `OUT`.
pub const REPORT_FILE: &str = "infer.json";

/// The default models folder: `generator/` and `tracker/` as shipped.
pub fn default_models_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models")
}

/// What `hoi-gpu infer` was asked to do.
pub struct InferOptions {
    pub spec: PathBuf,
    /// Folder with `generator/` (a generator run or model) and `tracker/` (a tracker run).
    pub models: PathBuf,
    pub out: PathBuf,
    pub sampling: GenerateOptions,
    /// Physics worker threads.
    pub threads: usize,
    pub mcap: Option<PathBuf>,
    pub png: Option<PathBuf>,
    /// Replace an existing dataset folder at `out`.
    pub force: bool,
}

/// How a motion meets the spec's conditions, and how physical it is.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConditionFigures {
    /// Frames of the motion (the simulated one stops where a termination rule fired).
    pub frames: usize,
    /// Per spec waypoint, the horizontal distance of the object centroid from it at its frame (m);
    /// `None` where the motion ended before that frame.
    pub waypoint_errors_m: Vec<Option<f32>>,
    /// Mean of the waypoint errors the motion reached; `None` when it reached none.
    pub mean_waypoint_error_m: Option<f32>,
    /// Distance of the object centroid at the motion's last frame from the goal (m).
    pub goal_error_m: f32,
    /// The motion reached the spec's last frame.
    pub reached_last_frame: bool,
    /// Succ_tgt against the goal: the motion reached the last frame with the object within
    /// 0.5 m of the goal.
    pub succ_tgt: bool,
    /// H_feet, FS, P_hand, C%.
    pub physical: PhysicalMetrics,
}

/// `OUT/infer.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InferReport {
    pub name: String,
    pub text: String,
    pub object: String,
    /// Frames the spec asks for.
    pub frames: usize,
    pub generator: String,
    pub tracker: String,
    pub sampler: String,
    pub seed: u64,
    /// The evaluation rule that ended the simulation; `None`: executed to the last frame.
    pub termination: Option<String>,
    /// The executed (simulated) motion against the spec.
    pub simulated: ConditionFigures,
    /// The generated reference against the spec (what the generator alone achieves).
    pub generated: ConditionFigures,
    /// The simulated motion against the generated reference (METRICS.md tracking definitions;
    /// Succ_cont, Succ_tgt and TTR of this one sequence).
    pub tracking: TrackingMetrics,
    pub generation_seconds: f64,
    pub tracking_seconds: f64,
}

/// Runs Algorithm 1 on the spec; writes `OUT` and returns the figures.
pub fn infer(gpu: &Gpu, opts: &InferOptions) -> Result<InferReport> {
    Dataset::check_output_folder(&opts.out, opts.force)?;
    let generator_dir = opts.models.join("generator");
    let tracker_dir = opts.models.join("tracker");
    let generator = load_model(gpu, &generator_dir)?;
    let policy = TrainedPolicy::load(gpu, &tracker_dir)?;
    let spec_text = std::fs::read_to_string(&opts.spec).with_context(|| format!("cannot read the spec {}", opts.spec.display()))?;
    let base = opts.spec.parent().unwrap_or(Path::new("."));
    let spec = parse_spec(&spec_text, base, &generator).with_context(|| format!("spec {}", opts.spec.display()))?;

    eprintln!("[1/2] generating `{}` ({} frames, {}) ...", spec.name, spec.task.frames, opts.sampling.sampler.label());
    let started = Instant::now();
    let frames = generate_spec(gpu, &generator, &spec, opts.sampling)?;
    let generation_seconds = started.elapsed().as_secs_f64();
    let mut split = Split::default();
    split.push(spec_meta(&spec), &frames)?;
    let rule = format!("generated by {} ({}, seed {}) from {}", generator_dir.display(), opts.sampling.sampler.label(), opts.sampling.seed, opts.spec.display());
    std::fs::create_dir_all(&opts.out).with_context(|| format!("cannot create {}", opts.out.display()))?;
    let reference_ds = write_generated(&opts.out.join(REFERENCE_FOLDER), &split, &[(spec.object_name.clone(), spec.mesh.to_obj_string())], rule, opts.sampling.seed)?;

    eprintln!("[2/2] executing it in physics with the tracker ...");
    let started = Instant::now();
    let task = policy.config.task.clone();
    let references = vec![Arc::new(spec_reference(&reference_ds, &spec, &task)?)];
    let mut tracks = track_references(&Controller::Policy(&policy), &references, &task, 1, opts.threads)?;
    let tracking_seconds = started.elapsed().as_secs_f64();
    let termination = tracks[0].0.termination.clone();
    if let Some(path) = &opts.mcap {
        write_ghost_mcap(path, &reference_ds, SplitName::Test, 0, &tracks[0].1)?;
    }
    let label = format!("policy {}", tracker_dir.display());
    write_tracks(&reference_ds, SplitName::Test, &[0], std::mem::take(&mut tracks), &label, &opts.out)?;
    let sim_ds = Dataset::open(&opts.out)?;

    let simulated = decode_frames(sim_ds.split(SplitName::Test).sequence_frames(0))?;
    let generated = decode_frames(reference_ds.split(SplitName::Test).sequence_frames(0))?;
    let eval_object = EvalObject::new(&spec.mesh);
    let skel = spec_meta(&spec).skeleton();
    let report = InferReport {
        name: spec.name.clone(),
        text: spec.task.text.clone(),
        object: spec.object_name.clone(),
        frames: spec.task.frames,
        generator: generator_dir.display().to_string(),
        tracker: tracker_dir.display().to_string(),
        sampler: opts.sampling.sampler.label(),
        seed: opts.sampling.seed,
        termination,
        simulated: condition_figures(&spec, &simulated, physical_metrics(&simulated, &eval_object, &skel)),
        generated: condition_figures(&spec, &generated, physical_metrics(&generated, &eval_object, &skel)),
        tracking: tracking_metrics(&simulated, &hand_contacts_from_labels(&simulated), &generated)?,
        generation_seconds,
        tracking_seconds,
    };
    crate::atomic_file::write_atomic(&opts.out.join(REPORT_FILE), serde_json::to_string_pretty(&report)?.as_bytes())?;
    if let Some(path) = &opts.png {
        comparison_filmstrip(&reference_ds, &sim_ds, &spec.name, Some(spec_waypoints(&spec)))?.write_png(path)?;
    }
    Ok(report)
}

/// The simulator's view of the generated spec motion: a catalogue object with its collision
/// parts, or an .obj as one box over its bounds (documented approximation).
fn spec_reference(reference_ds: &Dataset, spec: &SpecTask, task: &crate::sim::config::TaskConfig) -> Result<Reference> {
    let split = reference_ds.split(SplitName::Test);
    let frames = decode_frames(split.sequence_frames(0))?;
    let meta = &split.sequences[0];
    if object(&spec.object_name).is_ok() {
        return reference_from_sequence(meta, &frames, task);
    }
    Ok(reference_with_object(meta, &frames, task, ObjectDesc::bounding_box(&spec.mesh, spec.mass_kg)))
}

/// How `frames` (starting at the spec's frame 0) meet the spec's waypoints and goal.
pub fn condition_figures(spec: &SpecTask, frames: &[Frame], physical: PhysicalMetrics) -> ConditionFigures {
    let task = &spec.task;
    let waypoint_errors_m: Vec<Option<f32>> = task
        .waypoints
        .iter()
        .map(|&(f, xy)| frames.get(f).map(|fr| fr.obj_pos.truncate().distance(Vec2::from_array(xy))))
        .collect();
    let reached: Vec<f32> = waypoint_errors_m.iter().flatten().copied().collect();
    let last = frames.last().map_or(Vec3::splat(f32::INFINITY), |f| f.obj_pos);
    let goal_error_m = last.distance(Vec3::from_array(task.goal));
    let reached_last_frame = frames.len() >= task.frames;
    ConditionFigures {
        frames: frames.len(),
        mean_waypoint_error_m: (!reached.is_empty()).then(|| reached.iter().sum::<f32>() / reached.len() as f32),
        waypoint_errors_m,
        goal_error_m,
        reached_last_frame,
        succ_tgt: reached_last_frame && goal_error_m < TARGET_RADIUS_M,
        physical,
    }
}

/// The reference's filmstrip above the simulated motion's (sequence `name` in both folders),
/// with `waypoints` drawn on both (None: the reference's own condition frames); each strip spans
/// its own motion (the simulated one ends where a rule stopped it).
pub fn comparison_filmstrip(reference: &Dataset, simulated: &Dataset, name: &str, waypoints: Option<Vec<Waypoint>>) -> Result<Image> {
    let reference_seq = LoadedSequence::load(reference, name)?;
    let marks = waypoints.unwrap_or_else(|| crate::io::view::waypoints(&reference_seq.frames));
    let strip = |seq: &LoadedSequence| -> Result<Image> {
        let mut view = seq.view();
        view.waypoints = marks.clone();
        Ok(filmstrip(&view, FilmstripOptions::default())?.image)
    };
    Image::stacked(&[strip(&reference_seq)?, strip(&LoadedSequence::load(simulated, name)?)?])
}
