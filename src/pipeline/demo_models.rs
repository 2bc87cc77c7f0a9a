//! The demo's learned stage: the shipped models (`assets/models/`) on the demo's test split and on
//! the built-in specs (`assets/specs/`). The generator generates every test window (Table 1); the
//! tracker executes the ground-truth test motions and the generated ones, next to open-loop PD
//! replay through the same path (Tables 2 and 3); each spec goes through `infer` (Algorithm 1).

use super::generate::load_model;
use super::infer::{comparison_filmstrip, infer, InferOptions, InferReport};
use super::pair::{execute_test_split, fresh_dir, generate_test_split};
use crate::data::dataset::Dataset;
use crate::diffusion::generate::GenerateOptions;
use crate::diffusion::sampler::Sampler;
use crate::eval::metrics::{GenerationMetrics, PhysicalMetrics, TrackingSummary};
use crate::gpu::Gpu;
use crate::rl::track::Controller;
use crate::rl::train::TrainedPolicy;
use anyhow::{Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Subfolder of the demo folder with this stage's outputs.
pub const MODELS_FOLDER: &str = "models";
/// The sampler of the demo (fast enough for the ten-minute budget on two cores).
pub const DEMO_SAMPLER: Sampler = Sampler::Ddim { steps: 50 };

/// What the shipped models did (paths relative to the demo folder).
#[derive(Clone, Debug, Serialize)]
pub struct ModelsStage {
    pub models: String,
    pub sampler: String,
    /// Table 1 row of the generator, and the ground truth's physical metrics beside it.
    pub generation: GenerationMetrics,
    pub ground_truth_physical: PhysicalMetrics,
    /// Table 3 rows: (label, summary).
    pub tracking: Vec<(String, TrackingSummary)>,
    /// Table 2 rows: (label, physical metrics of that motion).
    pub physical: Vec<(String, PhysicalMetrics)>,
    /// The first test sequence: ground truth above its execution by the tracker.
    pub tracked_sequence: String,
    pub tracked_png: String,
    pub specs: Vec<SpecRun>,
}

/// One built-in spec through `infer`.
#[derive(Clone, Debug, Serialize)]
pub struct SpecRun {
    pub spec: String,
    pub png: String,
    pub report: InferReport,
}

/// The built-in specs, in name order.
pub fn builtin_specs() -> Result<Vec<PathBuf>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/specs");
    let mut specs: Vec<PathBuf> = std::fs::read_dir(&dir)
        .with_context(|| format!("cannot read {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    specs.sort();
    Ok(specs)
}

/// Runs the shipped models in `models` (with `generator/` and `tracker/`) on `ds` and the specs.
pub fn models_stage(ds: &Dataset, out: &Path, models: &Path) -> Result<ModelsStage> {
    let gpu = Gpu::new()?;
    let dir = out.join(MODELS_FOLDER);
    fresh_dir(&dir)?;
    let generator = load_model(&gpu, &models.join("generator"))?;
    let policy = TrainedPolicy::load(&gpu, &models.join("tracker"))?;
    let task = policy.config.task.clone();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let sampling = GenerateOptions { sampler: DEMO_SAMPLER, seed: 0, batch: 32 };

    let (generated, generation) = generate_test_split(&gpu, &generator, "the shipped generator", ds, sampling, &dir.join("generated"))?;
    let tracker = Controller::Policy(&policy);
    let (tracked, on_gt) = execute_test_split(&tracker, "shipped tracker", &task, ds, threads, &dir.join("tracked_gt"))?;
    let (_, open_loop) = execute_test_split(&Controller::OpenLoop, "open-loop PD replay", &task, ds, threads, &dir.join("open_loop_gt"))?;
    let (_, on_generated) = execute_test_split(&tracker, "shipped tracker", &task, &generated, threads, &dir.join("tracked_generated"))?;

    let first = ds.test.sequences.first().context("no test sequence")?.name.clone();
    let tracked_png = Path::new(MODELS_FOLDER).join(format!("{first}_tracked.png"));
    comparison_filmstrip(ds, &tracked, &first, None)?.write_png(&out.join(&tracked_png))?;

    let mut specs = Vec::new();
    for spec in builtin_specs()? {
        let stem = spec.file_stem().and_then(|s| s.to_str()).unwrap_or("spec").to_string();
        let png = Path::new(MODELS_FOLDER).join(format!("spec_{stem}.png"));
        let opts = InferOptions { spec: spec.clone(), models: models.to_path_buf(), out: dir.join(format!("spec_{stem}")), sampling: GenerateOptions { batch: 1, ..sampling }, threads, mcap: None, png: Some(out.join(&png)), force: true };
        let report = infer(&gpu, &opts).with_context(|| format!("spec {}", spec.display()))?;
        specs.push(SpecRun { spec: format!("assets/specs/{stem}.json"), png: png.display().to_string(), report });
    }
    Ok(ModelsStage {
        models: models.display().to_string(),
        sampler: DEMO_SAMPLER.label(),
        ground_truth_physical: generation.gt_mean.clone(),
        generation: generation.mean,
        tracking: vec![
            ("shipped tracker, ground-truth references".into(), on_gt.summary.clone()),
            ("open-loop PD, ground-truth references".into(), open_loop.summary.clone()),
            ("shipped tracker, generated references".into(), on_generated.summary.clone()),
        ],
        physical: vec![
            ("ground truth (reference)".into(), on_gt.reference_physical.clone()),
            ("shipped tracker executing the ground truth".into(), on_gt.sim_physical.clone()),
            ("open-loop PD executing the ground truth".into(), open_loop.sim_physical.clone()),
            ("generated (reference)".into(), on_generated.reference_physical.clone()),
            ("shipped tracker executing the generated motions".into(), on_generated.sim_physical.clone()),
        ],
        tracked_sequence: first,
        tracked_png: tracked_png.display().to_string(),
        specs,
    })
}
