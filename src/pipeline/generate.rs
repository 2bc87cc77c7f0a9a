//! `hoi-gpu generate`: a trained generator's motions as a dataset folder (its test split), from
//! the conditions of a dataset split or from a task a user writes (SPEC.json).
//!
//! SPEC fields (metres, radians, world axes, z up): `text`; `object` (catalogue name, or a path to
//! an .obj in metres, which then needs `mass` in kg); `object_position` [x, y] (centroid at frame
//! 0, resting on the floor); `object_yaw` (default 0); `human_position` [x, y] (pelvis at frame 0);
//! `human_yaw` (default 0 = facing +x); `height` (default 1.75); `waypoints` [[x, y], ...] (object
//! centroid at frames 29, 59, 89, ...: at least 3); `goal` [x, y, z] (centroid at the last frame);
//! `frames` (= 30 × (waypoints + 1)). Optional: `name` (of the output sequence, default `spec`).
//! Unknown fields are an error (a misspelt optional field would otherwise be ignored).

use super::baseline::object_files;
use crate::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split, SplitName, WINDOW_LEN};
use crate::diffusion::generate::{generate, GenerateOptions, Task};
use crate::diffusion::generator::Generator;
use crate::diffusion::samples::{ObjectGeometry, TextTable};
use crate::geometry::mesh::{load_obj, TriMesh};
use crate::geometry::objects::object;
use crate::gpu::Gpu;
use crate::motion::features::{CanonicalFrame, JOINT_POS, OBJ_POS, OBJ_ROT};
use crate::motion::rotation::mat3_to_rows;
use crate::motion::skeleton::{BodyShape, Skeleton};
use anyhow::{bail, ensure, Context, Result};
use glam::{Mat3, Vec3};
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};

/// Written to the output's `dataset.json`.
pub const GENERATE_GENERATOR: &str = concat!("hoi-gpu generate ", env!("CARGO_PKG_VERSION"));
/// The shipped model's folder.
pub fn default_model_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/models/generator")
}

/// Loads a model from a run folder (its `model.safetensors`) or a model file.
pub fn load_model(gpu: &Gpu, path: &Path) -> Result<Generator> {
    let file = if path.is_dir() { path.join(crate::pipeline::train_generator::MODEL_FILE) } else { path.to_path_buf() };
    ensure!(file.is_file(), "no generator model at {} (train one with `hoi-gpu train generator`, or leave out --model for the shipped one)", file.display());
    Generator::load(gpu, &file)
}

/// Which frames of each sequence of a split to generate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Span {
    /// The first 120 frames (the test protocol).
    Window,
    /// Whole sequences, window by window.
    Whole,
}

/// Generates every sequence of `split` of `gt` from its conditions; same names and records.
pub fn generate_from_dataset(gpu: &Gpu, model: &Generator, gt: &Dataset, split: SplitName, span: Span, opts: GenerateOptions) -> Result<Split> {
    let source = gt.split(split);
    ensure!(!source.is_empty(), "the split has no sequences to generate from");
    let tasks: Vec<Task> = source.sequences.iter().enumerate()
        .map(|(i, m)| {
            let len = match span { Span::Window => m.len.min(WINDOW_LEN), Span::Whole => m.len };
            Task::from_ground_truth(source.sequence_frames(i), len, &m.text, &m.object).with_context(|| format!("sequence {}", m.name))
        })
        .collect::<Result<_>>()?;
    let geometry = ObjectGeometry::of_dataset(gt, &[source])?;
    let frames = run_tasks(gpu, model, &geometry, &tasks, opts)?;
    let mut out = Split::default();
    for (m, f) in source.sequences.iter().zip(frames) {
        out.push(m.clone(), &f)?;
    }
    Ok(out)
}

/// Generates `tasks` with `model` (its text encoder embeds their prompts): dense world frames per task.
pub fn run_tasks(gpu: &Gpu, model: &Generator, geometry: &ObjectGeometry, tasks: &[Task], opts: GenerateOptions) -> Result<Vec<Vec<f32>>> {
    let mut encoder = model.spec.text_encoder()?;
    let prompts: Vec<String> = tasks.iter().map(|t| t.text.clone()).collect();
    let text = TextTable::new(gpu, encoder.as_mut(), &prompts)?;
    generate(model, model.params(), geometry, &text, tasks, opts)
}

/// Writes `generated` as the test split of a dataset folder, objects copied from `objects`.
pub fn write_generated(out: &Path, generated: &Split, objects: &[(String, String)], split_rule: String, seed: u64) -> Result<Dataset> {
    let info = DatasetInfo { generator: GENERATE_GENERATOR.to_string(), seed: Some(seed), split_rule, counts: Default::default() };
    Dataset::write(out, info, &Split::default(), generated, objects).with_context(|| format!("cannot write the generated motions to {}", out.display()))
}

/// The object files of a generated split, read from the dataset it came from.
pub fn objects_of(gt: &Dataset, generated: &Split) -> Result<Vec<(String, String)>> {
    object_files(gt, generated)
}

/// A task a user wrote, checked.
#[derive(Clone, Debug)]
pub struct SpecTask {
    pub name: String,
    pub task: Task,
    /// Name the object is stored under, and its mesh (rest pose, centred at the vertex centroid).
    pub object_name: String,
    pub mesh: TriMesh,
    pub mass_kg: f32,
    pub height_m: f32,
}

const SPEC_FIELDS: [&str; 12] = ["text", "object", "mass", "object_position", "object_yaw", "human_position", "human_yaw", "height", "waypoints", "goal", "frames", "name"];

/// Parses SPEC.json text into a task; `base_dir` resolves a relative .obj path; `model` gives the
/// default standing pose.
pub fn parse_spec(text: &str, base_dir: &Path, model: &Generator) -> Result<SpecTask> {
    let value: Value = serde_json::from_str(text).context("the spec is not valid JSON")?;
    let Value::Object(map) = value else { bail!("the spec must be a JSON object with the fields {}", SPEC_FIELDS.join(", ")) };
    if let Some(unknown) = map.keys().find(|k| !SPEC_FIELDS.contains(&k.as_str())) {
        bail!("unknown spec field `{unknown}` (known: {})", SPEC_FIELDS.join(", "));
    }
    let text: String = required(&map, "text")?;
    ensure!(!text.trim().is_empty(), "field `text`: the prompt is empty");
    let (object_name, mesh, mass_kg) = spec_object(&map, base_dir)?;
    let object_xy: [f32; 2] = required(&map, "object_position")?;
    let object_yaw: f32 = optional(&map, "object_yaw")?.unwrap_or(0.0);
    let human_xy: [f32; 2] = required(&map, "human_position")?;
    let human_yaw: f32 = optional(&map, "human_yaw")?.unwrap_or(0.0);
    let height_m: f32 = optional(&map, "height")?.unwrap_or(1.75);
    ensure!((1.2..=2.3).contains(&height_m), "field `height`: {height_m} m is not a human height (1.2-2.3 m)");
    let waypoints: Vec<[f32; 2]> = required(&map, "waypoints")?;
    ensure!(waypoints.len() >= 3, "field `waypoints`: {} given, at least 3 are needed (frames 29, 59, 89 of the first window)", waypoints.len());
    let goal: [f32; 3] = required(&map, "goal")?;
    let frames: usize = required(&map, "frames")?;
    ensure!(frames == 30 * (waypoints.len() + 1),
        "field `frames`: {frames} does not match the {} waypoints (one every 30 frames, then the goal: frames = 30 × (waypoints + 1) = {})", waypoints.len(), 30 * (waypoints.len() + 1));
    let name: String = optional(&map, "name")?.unwrap_or_else(|| "spec".to_string());
    ensure!(!name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-'), "field `name`: `{name}` must be letters, digits, `_` or `-`");
    let first = initial_frame(model, height_m, human_xy, human_yaw, &mesh, object_xy, object_yaw)?;
    let task = Task {
        first,
        waypoints: waypoints.iter().enumerate().map(|(i, &xy)| (29 + 30 * i, xy)).collect(),
        goal,
        frames,
        text,
        object: object_name.clone(),
    };
    task.validate()?;
    Ok(SpecTask { name, task, object_name, mesh, mass_kg, height_m })
}

/// A required field, parsed, with an error that names it.
fn required<T: serde::de::DeserializeOwned>(map: &Map<String, Value>, field: &str) -> Result<T> {
    optional(map, field)?.with_context(|| format!("field `{field}` is missing"))
}

fn optional<T: serde::de::DeserializeOwned>(map: &Map<String, Value>, field: &str) -> Result<Option<T>> {
    let Some(v) = map.get(field) else { return Ok(None) };
    let parsed: T = serde_json::from_value(v.clone()).with_context(|| format!("field `{field}` has the wrong type or length: {v}"))?;
    if let Some(bad) = numbers(v).find(|x| !x.is_finite()) {
        bail!("field `{field}` holds a non-finite number {bad}");
    }
    Ok(Some(parsed))
}

fn numbers(v: &Value) -> Box<dyn Iterator<Item = f64> + '_> {
    match v {
        Value::Number(n) => Box::new(n.as_f64().into_iter()),
        Value::Array(a) => Box::new(a.iter().flat_map(numbers)),
        _ => Box::new(std::iter::empty()),
    }
}

/// The spec's object: a catalogue name, or an .obj path with `mass`.
fn spec_object(map: &Map<String, Value>, base_dir: &Path) -> Result<(String, TriMesh, f32)> {
    let name: String = required(map, "object")?;
    let mass: Option<f32> = optional(map, "mass")?;
    if !name.ends_with(".obj") {
        let o = object(&name).context("field `object`")?;
        ensure!(mass.is_none(), "field `mass`: only an .obj object takes a mass (catalogue object `{name}` weighs {} kg)", o.mass_kg);
        return Ok((name, o.mesh, o.mass_kg));
    }
    let mass = mass.context("field `mass` is missing: an .obj object needs its mass in kg")?;
    ensure!(mass > 0.0, "field `mass`: {mass} kg must be positive");
    let path = base_dir.join(&name);
    let mesh = load_obj(&path).with_context(|| format!("field `object`: cannot load {}", path.display()))?;
    let centre = mesh.centroid();
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("object");
    let stored: String = stem.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' || c == '-' { c } else { '_' }).collect();
    Ok((stored, mesh.translated(-centre), mass))
}

/// Frame 0 of a spec: the model's standing pose scaled to `height_m`, turned to `human_yaw` with
/// the pelvis at `human_xy`; the object resting on the floor at `object_xy`, turned by `object_yaw`.
fn initial_frame(model: &Generator, height_m: f32, human_xy: [f32; 2], human_yaw: f32, mesh: &TriMesh, object_xy: [f32; 2], object_yaw: f32) -> Result<Vec<f32>> {
    let mut f = model.spec.initial_pose.clone();
    let scale = height_m / model.spec.initial_pose_height_m;
    for o in JOINT_POS.step_by(3) {
        for k in 0..3 {
            f[o + k] *= scale;
        }
    }
    let (lo, _) = mesh.aabb();
    let rot = Mat3::from_rotation_z(object_yaw);
    let lowest = mesh.vertices.iter().map(|v| (rot * *v).z).fold(f32::INFINITY, f32::min).min(lo.z);
    let world = CanonicalFrame { yaw_rad: -human_yaw, origin_xy_m: human_xy };
    world.to_world(&mut f)?;
    f[OBJ_POS].copy_from_slice(&[object_xy[0], object_xy[1], -lowest]);
    f[OBJ_ROT].copy_from_slice(&mat3_to_rows(rot));
    Ok(f)
}

/// Generates a spec task: the dense frames.
pub fn generate_spec(gpu: &Gpu, model: &Generator, spec: &SpecTask, opts: GenerateOptions) -> Result<Vec<f32>> {
    let geometry = ObjectGeometry::single(&spec.object_name, &spec.mesh);
    let mut out = run_tasks(gpu, model, &geometry, std::slice::from_ref(&spec.task), opts)?;
    Ok(out.remove(0))
}

/// The record of a generated spec sequence.
pub fn spec_meta(spec: &SpecTask) -> SequenceMeta {
    let skel = Skeleton::from_shape(BodyShape { height_m: spec.height_m, ..BodyShape::default() });
    SequenceMeta {
        name: spec.name.clone(), subject: 0, object: spec.object_name.clone(), text: spec.task.text.clone(), fps: 30.0,
        start: 0, len: 0, kind: None, rest_offsets: Some(skel.offsets.iter().map(|o| o.to_array()).collect()),
    }
}

/// The frames of a spec's result that carry conditions (for views): waypoints and goal.
pub fn spec_waypoints(spec: &SpecTask) -> Vec<crate::io::view::Waypoint> {
    let t = &spec.task;
    let mut w: Vec<_> = t.waypoints.iter().map(|&(f, xy)| crate::io::view::Waypoint { frame: f, pos: Vec3::new(xy[0], xy[1], 0.0), with_height: false }).collect();
    w.push(crate::io::view::Waypoint { frame: t.frames - 1, pos: Vec3::from_array(t.goal), with_height: true });
    w
}
