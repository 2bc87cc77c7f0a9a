//! The demo's report: one serialisable record of every stage's numbers, written as
//! `report.json` and rendered as `report.md` (markdown tables, units in the headers).

use super::baseline::{key_count_table, KeyCountStats, LinOptions};
use super::demo_models::ModelsStage;
use super::physics::ReplaySummary;
use crate::atomic_file::write_atomic;
use crate::data::dataset::Dataset;
use crate::eval::dataset_quality::DatasetQuality;
use crate::eval::dataset_eval::MotionEvaluation;
use crate::eval::metrics::TrackingSummary;
use crate::eval::report::{generation_table, physical_table, tracking_table};
use crate::gpu::AdapterSummary;
use crate::motion::keyactions::KeyActionSummary;
use crate::motion::skeleton::JOINT_NAMES;
use anyhow::Result;
use serde::Serialize;
use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::Path;

/// Frames per second of the dataset's motion, for hours of data.
const FPS: f64 = 30.0;

/// Everything the demo measured.
#[derive(Clone, Debug, Serialize)]
pub struct DemoReport {
    pub version: &'static str,
    pub out: String,
    /// The adapter the GPU engine picks (`hoi-gpu info`) and every adapter found.
    pub adapter: AdapterSummary,
    pub adapters_found: Vec<String>,
    pub data: DataSummary,
    pub quality: QualitySummary,
    pub keyactions: Vec<KeyActionRow>,
    pub baseline: Vec<LinRun>,
    pub views: ViewFiles,
    pub physics: PhysicsStage,
    pub models: ModelsStage,
    pub timings: Vec<StageTiming>,
    pub total_seconds: f64,
}

/// The dataset the demo ran on.
#[derive(Clone, Debug, Serialize)]
pub struct DataSummary {
    /// Relative to the demo folder.
    pub folder: &'static str,
    pub generator: String,
    pub seed: Option<u64>,
    pub train_sequences: usize,
    pub test_sequences: usize,
    pub frames: usize,
    pub hours: f64,
    pub objects: usize,
    pub kinds: usize,
    /// True when an existing dataset folder was reused instead of generated.
    pub reused: bool,
    pub warnings: Vec<String>,
}

impl DataSummary {
    pub fn of(ds: &Dataset, reused: bool, warnings: Vec<String>) -> DataSummary {
        let all = || ds.train.sequences.iter().chain(&ds.test.sequences);
        let frames = ds.train.total_frames() + ds.test.total_frames();
        DataSummary {
            folder: "data",
            generator: ds.info.generator.clone(),
            seed: ds.info.seed,
            train_sequences: ds.train.len(),
            test_sequences: ds.test.len(),
            frames,
            hours: frames as f64 / FPS / 3600.0,
            objects: all().map(|m| m.object.as_str()).collect::<BTreeSet<_>>().len(),
            kinds: all().filter_map(|m| m.kind.as_deref()).collect::<BTreeSet<_>>().len(),
            reused,
            warnings,
        }
    }
}

/// Ground-truth quality of one split: the `hoi-gpu data check` report, its fields inline in JSON.
#[derive(Clone, Debug, Serialize)]
pub struct QualitySummary {
    pub split: &'static str,
    #[serde(flatten)]
    pub measured: DatasetQuality,
}

/// Key-action statistics of one split.
#[derive(Clone, Debug, Serialize)]
pub struct KeyActionRow {
    pub split: &'static str,
    pub threshold_m: f32,
    pub summary: KeyActionSummary,
}

/// One scored Lin variant.
#[derive(Clone, Debug, Serialize)]
pub struct LinRun {
    pub label: String,
    /// Prediction folder, relative to the demo folder.
    pub folder: String,
    pub options: LinOptions,
    pub keys: KeyCountStats,
    pub evaluation: MotionEvaluation,
}

/// Pictures and logs of one test sequence (paths relative to the demo folder).
#[derive(Clone, Debug, Serialize)]
pub struct ViewFiles {
    pub sequence: String,
    pub text: String,
    pub frames: usize,
    pub gt_png: String,
    pub lin_png: String,
    pub mcap: String,
    pub mcap_scenes: usize,
    pub mcap_bytes: u64,
}

/// Open-loop replays and the views of one simulated sequence (paths relative to the demo folder).
#[derive(Clone, Debug, Serialize)]
pub struct PhysicsStage {
    pub replays: ReplaySummary,
    pub sequence: String,
    pub sim_png: String,
    pub sim_mcap: String,
}

/// Wall-clock time of one stage.
#[derive(Clone, Debug, Serialize)]
pub struct StageTiming {
    pub stage: &'static str,
    pub seconds: f64,
}

impl DemoReport {
    /// Writes `report.json` and `report.md` into `dir` (atomically).
    pub fn write(&self, dir: &Path) -> Result<()> {
        write_atomic(&dir.join("report.json"), serde_json::to_string_pretty(self)?.as_bytes())?;
        write_atomic(&dir.join("report.md"), self.markdown()?.as_bytes())
    }

    /// The report as markdown: one section per stage.
    pub fn markdown(&self) -> Result<String> {
        let mut s = format!("# hoi-gpu demo report\n\nhoi-gpu {}, folder `{}`, {:.1} s in total.\n\n", self.version, self.out, self.total_seconds);
        self.adapter_section(&mut s)?;
        self.data_section(&mut s)?;
        self.quality_section(&mut s)?;
        self.keyaction_section(&mut s)?;
        self.baseline_section(&mut s)?;
        self.views_section(&mut s)?;
        self.physics_section(&mut s)?;
        self.models_section(&mut s)?;
        writeln!(s, "## Timings\n\n| stage | seconds |\n|---|---|")?;
        for t in &self.timings {
            writeln!(s, "| {} | {:.2} |", t.stage, t.seconds)?;
        }
        Ok(s)
    }

    fn adapter_section(&self, s: &mut String) -> Result<()> {
        let a = &self.adapter;
        writeln!(s, "## 0. Compute adapter (`hoi-gpu info`)\n")?;
        writeln!(s, "| adapter | type | backend | driver | kernel flavour |\n|---|---|---|---|---|")?;
        writeln!(s, "| {} | {} | {} | {} {} | {} |\n", a.name, a.device_type, a.backend, a.driver, a.driver_info, a.kernel_flavor)?;
        writeln!(s, "adapters found: {}\n", self.adapters_found.join("; "))?;
        Ok(())
    }

    fn data_section(&self, s: &mut String) -> Result<()> {
        let d = &self.data;
        writeln!(s, "## 1. Data\n")?;
        writeln!(s, "| folder | generator | seed | train sequences | test sequences | frames | hours | objects | kinds | reused |\n|---|---|---|---|---|---|---|---|---|---|")?;
        writeln!(s, "| `{}` | {} | {} | {} | {} | {} | {:.2} | {} | {} | {} |\n",
            d.folder, d.generator, d.seed.map_or("–".to_string(), |v| v.to_string()), d.train_sequences, d.test_sequences,
            d.frames, d.hours, d.objects, d.kinds, if d.reused { "yes" } else { "no" })?;
        for w in &d.warnings {
            writeln!(s, "warning: {w}\n")?;
        }
        Ok(())
    }

    fn quality_section(&self, s: &mut String) -> Result<()> {
        let m = &self.quality.measured;
        let (q, p) = (&m.quality, &m.physical);
        writeln!(s, "## 2. Ground-truth quality ({} split, {} sequences, whole sequences)\n", self.quality.split, m.sequences)?;
        writeln!(s, "| measure | value |\n|---|---|")?;
        writeln!(s, "| FS, foot sliding (mm/frame, height-weighted; OMOMO mocap ~3) | {:.3} |", p.fs_mm)?;
        writeln!(s, "| H_feet, floor height from the toes (mm) | {:.2} |", p.h_feet_mm)?;
        writeln!(s, "| P_hand, hand penetration (mm) | {:.3} |", p.p_hand_mm)?;
        writeln!(s, "| C_%, frames with a palm within 5 cm of the object | {:.3} |", p.c_percent)?;
        writeln!(s, "| palms within 2 cm of the surface (fraction of {} contact frames) | {:.4} |", q.contact_frames, q.palm_fraction())?;
        writeln!(s, "| max palm-surface distance in contact (mm) | {:.1} |", q.max_palm_distance_m * 1000.0)?;
        writeln!(s, "| min object height above the floor (mm) | {:.2} |", q.min_object_height_m * 1000.0)?;
        writeln!(s, "| max joint speed (m/s) | {:.2} ({}) |", q.max_joint_speed_mps, JOINT_NAMES.get(q.fastest_joint).unwrap_or(&"?"))?;
        writeln!(s, "| max stance-foot slide per frame (mm) | {:.4} |", q.max_stance_slide_m * 1000.0)?;
        writeln!(s, "| max bone length error (mm) | {:.4} |\n", q.max_bone_error_m * 1000.0)?;
        writeln!(s, "objects ({}): {}\n", m.objects.len(), m.objects.join(", "))?;
        writeln!(s, "kinds ({}): {}\n", m.kinds.len(), m.kinds.join(", "))?;
        Ok(())
    }

    fn keyaction_section(&self, s: &mut String) -> Result<()> {
        let threshold = self.keyactions.first().map_or(0.0, |r| r.threshold_m);
        writeln!(s, "## 3. Key actions (consecutive 120-frame windows, weighted threshold {threshold} m, no forced frames)\n")?;
        writeln!(s, "| split | windows | keys/window (min-max) | frames per key | max joint err (mm) | mean joint err (mm) | max object err (mm) | contact agreement |\n|---|---|---|---|---|---|---|---|")?;
        for r in &self.keyactions {
            let k = &r.summary;
            writeln!(s, "| {} | {} | {:.2} ({}-{}) | {:.2} | {:.1} | {:.2} | {:.1} | {:.3} |",
                r.split, k.windows, k.keys_per_window(), k.min_keys_per_window, k.max_keys_per_window, k.compression_ratio(),
                k.max_joint_error_m * 1e3, k.mean_joint_error_m * 1e3, k.max_object_error_m * 1e3, k.contact_agreement)?;
        }
        writeln!(s)?;
        Ok(())
    }

    fn baseline_section(&self, s: &mut String) -> Result<()> {
        let Some(first) = self.baseline.first() else { return Ok(()) };
        writeln!(s, "## 4. Lin baseline ({} split, first 120 frames, condition frames 0, 29, 59, 89, 119 forced as keys)\n", first.evaluation.split)?;
        writeln!(s, "Key actions per window:\n")?;
        let keys: Vec<(&str, &KeyCountStats)> = self.baseline.iter().map(|r| (r.label.as_str(), &r.keys)).collect();
        writeln!(s, "{}", key_count_table(&keys))?;
        writeln!(s, "Generation metrics (METRICS.md; {} sequences; `hoi-gpu eval motion --pred {}/{} --gt {}/data` prints the same):\n",
            first.evaluation.sequences.len(), self.out, first.folder, self.out)?;
        let mut rows = Vec::new();
        for r in &self.baseline {
            rows.push((r.label.clone(), serde_json::to_value(&r.evaluation.mean)?));
        }
        rows.push(("ground truth".to_string(), serde_json::to_value(&first.evaluation.gt_mean)?));
        writeln!(s, "{}", generation_table(&rows))?;
        for w in self.baseline.iter().flat_map(|r| &r.evaluation.warnings) {
            writeln!(s, "warning: {w}\n")?;
        }
        for n in &first.evaluation.notes {
            writeln!(s, "note: {n}\n")?;
        }
        Ok(())
    }

    fn views_section(&self, s: &mut String) -> Result<()> {
        let v = &self.views;
        writeln!(s, "## 5. Views of {} ({} frames): \"{}\"\n", v.sequence, v.frames, v.text)?;
        writeln!(s, "Ground truth:\n\n![ground truth]({})\n", v.gt_png)?;
        writeln!(s, "Lin baseline (first 120 frames):\n\n![Lin baseline]({})\n", v.lin_png)?;
        writeln!(s, "MCAP for Foxglove: `{}` ({} scenes on /scene, {:.1} MB); open it in Foxglove (Open local file) and add a 3D panel.\n",
            v.mcap, v.mcap_scenes, v.mcap_bytes as f64 / 1e6)?;
        Ok(())
    }

    fn models_section(&self, s: &mut String) -> Result<()> {
        let m = &self.models;
        writeln!(s, "## 7. The shipped models (`{}`; generator sampled with {})\n", m.models, m.sampler)?;
        writeln!(s, "Table 1, the generator on the test split (first 120 frames; `models/generated`):\n")?;
        let gen_rows = vec![(format!("shipped generator, {}", m.sampler), serde_json::to_value(&m.generation)?), ("ground truth".to_string(), serde_json::to_value(&m.ground_truth_physical)?)];
        writeln!(s, "{}", generation_table(&gen_rows))?;
        writeln!(s, "Table 3, tracking from frame 0 under the evaluation rules (METRICS.md):\n")?;
        let track_rows: Vec<(String, &TrackingSummary)> = m.tracking.iter().map(|(l, t)| (l.clone(), t)).collect();
        writeln!(s, "{}", tracking_table(&track_rows))?;
        writeln!(s, "Table 2, how physical each motion is:\n")?;
        let phys_rows: Vec<(String, serde_json::Value)> = m.physical.iter().map(|(l, p)| Ok((l.clone(), serde_json::to_value(p)?))).collect::<Result<_>>()?;
        writeln!(s, "{}", physical_table(&phys_rows))?;
        writeln!(s, "{}: the ground truth (top) and the shipped tracker executing it (bottom):\n\n![tracked]({})\n", m.tracked_sequence, m.tracked_png)?;
        writeln!(s, "Built-in specs through `hoi-gpu infer` (generated reference on top, its execution in physics below):\n")?;
        writeln!(s, "| spec | frames | executed | ended | waypoint err gen / sim (mm, waypoints reached) | goal err gen / sim (mm) | Succ_tgt sim | Succ_cont | TTR | FS sim (mm) | P_hand sim (mm) |\n|---|---|---|---|---|---|---|---|---|---|---|")?;
        let mm = |v: Option<f32>| v.map_or("–".to_string(), |x| format!("{:.0}", x * 1000.0));
        for r in &m.specs {
            let (g, x) = (&r.report.generated, &r.report.simulated);
            writeln!(s, "| `{}` | {} | {} | {} | {} / {} | {} / {} | {} | {} | {:.1} % | {:.2} | {:.3} |", r.spec, r.report.frames, x.frames,
                r.report.termination.as_deref().unwrap_or("reached the end"), mm(g.mean_waypoint_error_m), mm(x.mean_waypoint_error_m),
                mm(Some(g.goal_error_m)), mm(Some(x.goal_error_m)), x.succ_tgt, r.report.tracking.succ_cont, 100.0 * r.report.tracking.ttr, x.physical.fs_mm, x.physical.p_hand_mm)?;
        }
        writeln!(s)?;
        for r in &m.specs {
            writeln!(s, "`{}`:\n\n![{}]({})\n", r.spec, r.spec, r.png)?;
        }
        Ok(())
    }

    fn physics_section(&self, s: &mut String) -> Result<()> {
        let p = &self.physics;
        let r = &p.replays;
        writeln!(s, "## 6. Physics: open-loop PD replay ({} sequences, PD `{}`, `{}` termination rules, no policy)\n", r.rows.len(), r.pd, r.rules)?;
        writeln!(s, "Reference state initialisation at frame 0, then PD toward each frame's local rotations (`hoi-gpu sim replay`); the learned tracking policy must beat this.\n")?;
        writeln!(s, "| sequence | kind | frames | survived (frames) | survived (s) | survived (fraction) | termination |\n|---|---|---|---|---|---|---|")?;
        for row in &r.rows {
            writeln!(s, "| {} | {} | {} | {} | {:.2} | {:.3} | {} |", row.name, row.kind.as_deref().unwrap_or("–"), row.frames_total, row.frames_survived,
                row.seconds_survived, row.frames_survived as f32 / row.frames_total as f32, row.termination.as_deref().unwrap_or("none (reached the end)"))?;
        }
        writeln!(s, "| **mean** | | | | {:.2} | {:.3} | {}/{} reached the end |\n", r.mean_seconds_survived, r.mean_survived_fraction, r.completed, r.rows.len())?;
        writeln!(s, "Simulated {}:\n\n![simulated]({})\n\nMCAP of the simulation: `{}`\n", p.sequence, p.sim_png, p.sim_mcap)?;
        Ok(())
    }
}
