//! `hoi-gpu demo`: the most complete pipeline the project has, end to end on the embedded default
//! data. Stages, in order: the compute adapter (first, so a machine without one fails fast), the
//! procedural dataset, its quality check, key-action statistics, the Lin baseline with its
//! generation table, a filmstrip and an MCAP of one test sequence, and open-loop PD replay of the
//! test sequences in physics (with the same views of one), and the shipped models: the generator
//! on the test split, the tracker on ground-truth and generated motions, and the built-in specs
//! through `infer` (`demo_models`). Every number lands in `OUT/report.md` and `OUT/report.json`.
//!
//! Re-running with an existing `OUT/data` reuses it (resume) unless `fresh` is set; the other
//! stages are cheap and always rerun. A failing stage's error names the stage.

use super::baseline::{check_output_folder, split_label, write_lin, LinOptions, CONDITION_FRAMES};
use super::demo_models::models_stage;
use super::physics::replay_sequences;
use super::report::{DataSummary, DemoReport, KeyActionRow, LinRun, PhysicsStage, QualitySummary, StageTiming, ViewFiles};
use crate::data::dataset::{Dataset, Split, SplitName, WINDOW_LEN};
use crate::eval::dataset_quality::measure_dataset;
use crate::data::synth::{write_dataset, DEFAULT_SEQUENCES};
use crate::eval::dataset_eval::{evaluate_motion, Window};
use crate::gpu::{list_adapters, Gpu};
use crate::io::mcap::{write_sequence, RecordingInfo};
use crate::io::render::{filmstrip, FilmstripOptions};
use crate::io::view::{waypoints, LoadedSequence, SequenceView};
use crate::motion::keyactions::{ExtractOptions, KeyActionSummary};
use anyhow::{ensure, Context, Result};
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Sequences of `--quick`: the first 34 of the default plan, 30 train and 4 test sequences
/// (push, lift-carry and one-hand carry among them).
pub const QUICK_SEQUENCES: usize = 34;
/// Fewest sequences that give the generator's plan a test sequence (subjects 16-17).
pub const MIN_SEQUENCES_WITH_TEST: usize = 16;

/// What the demo runs.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoOptions {
    /// Output folder: `data/`, `lin/`, `lin_conditions/`, `viz/`, `report.md`, `report.json`.
    pub out: PathBuf,
    /// Sequences to generate; `None` = the default dataset ([`QUICK_SEQUENCES`] with `quick`).
    pub sequences: Option<usize>,
    pub seed: u64,
    /// A small dataset, for tests and a first look.
    pub quick: bool,
    /// Regenerate `out/data` even when it already holds a dataset.
    pub fresh: bool,
    /// Folder with the models of the learned stage (`generator/`, `tracker/`).
    pub models: PathBuf,
}

impl DemoOptions {
    pub fn sequence_count(&self) -> usize {
        self.sequences.unwrap_or(if self.quick { QUICK_SEQUENCES } else { DEFAULT_SEQUENCES })
    }

    pub fn data_dir(&self) -> PathBuf {
        self.out.join("data")
    }
}

/// Subfolder of the demo folder with the pictures and logs.
pub const VIZ_FOLDER: &str = "viz";

/// Names of the stages, in the order they run.
pub const STAGES: [&str; 8] = ["gpu", "data", "check", "keyactions", "baseline", "views", "physics", "models"];

/// Runs one stage: announces it, times it, and names it in any error.
struct StageRunner {
    timings: Vec<StageTiming>,
}

impl StageRunner {
    fn run<T>(&mut self, name: &'static str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let index = self.timings.len() + 1;
        eprintln!("[{index}/{}] {name} ...", STAGES.len());
        let started = Instant::now();
        let value = f().with_context(|| format!("demo stage `{name}` failed"))?;
        let seconds = started.elapsed().as_secs_f64();
        eprintln!("[{index}/{}] {name} done in {seconds:.1} s", STAGES.len());
        self.timings.push(StageTiming { stage: name, seconds });
        Ok(value)
    }
}

/// Runs every stage and writes `out/report.md` and `out/report.json`.
pub fn run_demo(opts: &DemoOptions) -> Result<DemoReport> {
    ensure!(opts.sequence_count() >= 1, "--sequences must be at least 1");
    std::fs::create_dir_all(&opts.out).with_context(|| format!("cannot create the demo folder {}", opts.out.display()))?;
    let started = Instant::now();
    let mut stages = StageRunner { timings: Vec::new() };
    let adapter = stages.run("gpu", || Ok(Gpu::new()?.summary()))?;
    let (ds, data) = stages.run("data", || data_stage(opts))?;
    let quality = stages.run("check", || quality_stage(&ds))?;
    let keyactions = stages.run("keyactions", || keyaction_stage(&ds))?;
    let baseline = stages.run("baseline", || baseline_stage(&ds, &opts.out))?;
    let views = stages.run("views", || views_stage(&ds, &opts.out))?;
    let physics = stages.run("physics", || physics_stage(&ds, &opts.out))?;
    let models = stages.run("models", || models_stage(&ds, &opts.out, &opts.models))?;
    let report = DemoReport {
        version: env!("CARGO_PKG_VERSION"),
        out: opts.out.display().to_string(),
        adapter,
        adapters_found: list_adapters(),
        data,
        quality,
        keyactions,
        baseline,
        views,
        physics,
        models,
        timings: stages.timings,
        total_seconds: started.elapsed().as_secs_f64(),
    };
    report.write(&opts.out)?;
    Ok(report)
}

/// Reuses `out/data` when it holds a dataset (unless `fresh`), else generates it.
fn data_stage(opts: &DemoOptions) -> Result<(Dataset, DataSummary)> {
    let dir = opts.data_dir();
    let requested = opts.sequence_count();
    let existing = dir.join("dataset.json").is_file();
    let mut warnings = Vec::new();
    let ds = if existing && !opts.fresh {
        let ds = Dataset::open(&dir).with_context(|| format!("{} holds a broken dataset; rerun with --fresh to regenerate it", dir.display()))?;
        let found = ds.train.len() + ds.test.len();
        if found != requested || ds.info.seed != Some(opts.seed) {
            warnings.push(format!(
                "reused {} ({found} sequences, seed {}) although {requested} sequences with seed {} were asked for; pass --fresh to regenerate",
                dir.display(), ds.info.seed.map_or("none".to_string(), |s| s.to_string()), opts.seed,
            ));
        }
        ds
    } else {
        generate(&dir, opts.seed, requested)?
    };
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    ensure!(!ds.test.is_empty(), "{} has no test sequences (subjects 16-17); generate at least {MIN_SEQUENCES_WITH_TEST} sequences", dir.display());
    let summary = DataSummary::of(&ds, existing && !opts.fresh, warnings);
    Ok((ds, summary))
}

/// Generates the procedural dataset with a progress bar.
fn generate(dir: &Path, seed: u64, sequences: usize) -> Result<Dataset> {
    let bar = indicatif::ProgressBar::new(sequences as u64);
    bar.set_style(indicatif::ProgressStyle::with_template("      {bar:40} {pos}/{len} sequences, eta {eta}").context("progress bar template")?);
    let ds = write_dataset(dir, seed, sequences, &|| bar.inc(1));
    bar.finish_and_clear();
    ds
}

/// The ground-truth quality of the test split, measured by `hoi-gpu data check`'s own code:
/// palms on the surface, object above the floor, joint speeds, stance slide, bone lengths, and the
/// physical metrics.
fn quality_stage(ds: &Dataset) -> Result<QualitySummary> {
    Ok(QualitySummary { split: "test", measured: measure_dataset(ds, &[&ds.test])? })
}

/// Key actions of every consecutive 120-frame window of each split at the default threshold, no
/// forced frames (as `hoi-gpu keyactions` reports them).
fn keyaction_stage(ds: &Dataset) -> Result<Vec<KeyActionRow>> {
    let opts = ExtractOptions::default();
    let mut rows = Vec::new();
    for split in [SplitName::Train, SplitName::Test] {
        if let Some(summary) = split_keyactions(ds.split(split), &opts)? {
            rows.push(KeyActionRow { split: split_label(split), threshold_m: opts.threshold_m, summary });
        }
    }
    Ok(rows)
}

fn split_keyactions(split: &Split, opts: &ExtractOptions) -> Result<Option<KeyActionSummary>> {
    let parts: Vec<Option<KeyActionSummary>> = (0..split.len())
        .into_par_iter()
        .map(|i| KeyActionSummary::of_motion(split.sequence_frames(i), WINDOW_LEN, opts).with_context(|| format!("sequence {}", split.sequences[i].name)))
        .collect::<Result<_>>()?;
    Ok(KeyActionSummary::combine(&parts.into_iter().flatten().collect::<Vec<_>>()))
}

/// The Lin baseline at the default threshold, and with the condition frames as the only keys
/// (how much the extra keys buy), each written to its own folder and scored on the test split.
fn baseline_stage(ds: &Dataset, out: &Path) -> Result<Vec<LinRun>> {
    let variants = [
        ("Lin (GT keys, threshold 0.05 m)", "lin", LinOptions::default()),
        ("Lin, condition frames only (5 keys)", "lin_conditions", LinOptions { max_keys: Some(CONDITION_FRAMES.len()), ..LinOptions::default() }),
    ];
    variants
        .into_iter()
        .map(|(label, folder, options)| {
            let dir = out.join(folder);
            check_output_folder(&dir, &ds.root, true)?;
            let (pred, lin) = write_lin(ds, &dir, &options)?;
            let evaluation = evaluate_motion(&pred, ds, options.split, Window::First(WINDOW_LEN))?;
            Ok(LinRun { label: label.to_string(), folder: folder.to_string(), options, keys: lin.stats, evaluation })
        })
        .collect()
}

/// Filmstrips of the first test sequence (ground truth and Lin prediction) and its MCAP.
fn views_stage(ds: &Dataset, out: &Path) -> Result<ViewFiles> {
    let name = ds.test.sequences.first().context("no test sequence to show")?.name.clone();
    let viz_rel = Path::new(VIZ_FOLDER);
    let viz = out.join(viz_rel);
    std::fs::create_dir_all(&viz).with_context(|| format!("cannot create {}", viz.display()))?;
    let gt = LoadedSequence::load(ds, &name)?;
    let lin_ds = Dataset::open(&out.join("lin"))?;
    let lin = LoadedSequence::load(&lin_ds, &name)?;
    let (gt_png, lin_png, mcap) = (viz_rel.join(format!("{name}_gt.png")), viz_rel.join(format!("{name}_lin.png")), viz_rel.join(format!("{name}_gt.mcap")));
    filmstrip(&gt.view(), FilmstripOptions::default())?.image.write_png(&out.join(&gt_png))?;
    filmstrip(&lin.view(), FilmstripOptions::default())?.image.write_png(&out.join(&lin_png))?;
    let info = RecordingInfo {
        generator: ds.info.generator.clone(),
        seed: ds.info.seed,
        sequence: Some(name.clone()),
        object: Some(gt.meta.object.clone()),
        extra: BTreeMap::from([("text".to_string(), gt.meta.text.clone()), ("source".to_string(), "hoi-gpu demo".to_string())]),
    };
    let logged = write_sequence(&out.join(&mcap), &info, &gt.view())?;
    Ok(ViewFiles {
        sequence: name,
        text: gt.meta.text.clone(),
        frames: gt.frames.len(),
        gt_png: gt_png.display().to_string(),
        lin_png: lin_png.display().to_string(),
        mcap: mcap.display().to_string(),
        mcap_scenes: logged.scenes,
        mcap_bytes: logged.bytes,
    })
}

/// Open-loop PD replay of every test sequence; filmstrip and MCAP of the first one's simulation.
fn physics_stage(ds: &Dataset, out: &Path) -> Result<PhysicsStage> {
    let (replays, simulated) = replay_sequences(&ds.test, ds.test.len())?;
    let first = replays.rows.first().context("no test sequence to replay")?;
    let mut shown = LoadedSequence::load(ds, &first.name)?;
    let reference_waypoints = waypoints(&shown.frames);
    shown.frames = simulated.into_iter().next().context("the replay returned no simulated motion")?;
    let view = SequenceView { waypoints: reference_waypoints, ..shown.view() };
    let viz_rel = Path::new(VIZ_FOLDER);
    let (png, mcap) = (viz_rel.join(format!("{}_sim.png", first.name)), viz_rel.join(format!("{}_sim.mcap", first.name)));
    filmstrip(&view, FilmstripOptions::default())?.image.write_png(&out.join(&png))?;
    let info = RecordingInfo {
        generator: "hoi-gpu demo: open-loop PD replay (soft PD, evaluation rules)".to_string(),
        seed: ds.info.seed,
        sequence: Some(first.name.clone()),
        object: Some(first.object.clone()),
        extra: BTreeMap::new(),
    };
    write_sequence(&out.join(&mcap), &info, &view)?;
    Ok(PhysicsStage { sequence: first.name.clone(), sim_png: png.display().to_string(), sim_mcap: mcap.display().to_string(), replays })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synth::plan::plan;

    #[test]
    fn sequence_counts_match_the_generator_plan() {
        let is_test = |i: usize| plan(i).subject >= 16;
        assert!((0..MIN_SEQUENCES_WITH_TEST - 1).all(|i| !is_test(i)) && is_test(MIN_SEQUENCES_WITH_TEST - 1));
        assert_eq!((0..QUICK_SEQUENCES).filter(|&i| is_test(i)).count(), 4, "--quick has 4 test sequences");
        let opts = DemoOptions { out: PathBuf::from("x"), sequences: None, seed: 0, quick: true, fresh: false, models: PathBuf::from("m") };
        assert_eq!(opts.sequence_count(), QUICK_SEQUENCES);
        assert_eq!(DemoOptions { quick: false, ..opts.clone() }.sequence_count(), DEFAULT_SEQUENCES);
        assert_eq!(DemoOptions { sequences: Some(5), ..opts }.sequence_count(), 5);
    }
}
