//! Training and evaluation samples: a dataset window → clean tokens and the inputs the model
//! sees (conditions S, BPS feature, text embedding). Windows are prepared on demand (key
//! extraction and 1024 BVH queries take about a millisecond), so no epoch of tokens is held.

use super::condition::{canonical_window, object_bps, rotation_of, WindowCondition};
use super::generator::WindowInputs;
use super::tokens::{encode_tokens, TokenLayout};
use crate::data::dataset::{Dataset, Split, Window, WINDOW_LEN};
use crate::geometry::mesh::load_obj;
use crate::geometry::query::MeshQuery;
use crate::gpu::Gpu;
use crate::motion::features::{PositionNormalizer, FRAME_DIM};
use crate::text::TextEncoder;
use anyhow::{Context, Result};
use glam::Vec3;
use std::collections::HashMap;

/// Prepared rest meshes of a dataset's objects (for BPS features in any pose).
pub struct ObjectGeometry {
    objects: HashMap<String, (MeshQuery, Vec3)>,
}

impl ObjectGeometry {
    /// Loads `objects/NAME.obj` of every object `splits` use.
    pub fn of_dataset(ds: &Dataset, splits: &[&Split]) -> Result<ObjectGeometry> {
        let mut objects = HashMap::new();
        for m in splits.iter().flat_map(|s| &s.sequences) {
            if !objects.contains_key(&m.object) {
                let mesh = load_obj(&ds.object_path(&m.object)).with_context(|| format!("object `{}`", m.object))?;
                objects.insert(m.object.clone(), (MeshQuery::new(&mesh), mesh.centroid()));
            }
        }
        Ok(ObjectGeometry { objects })
    }

    /// One prepared mesh under `name`.
    pub fn single(name: &str, mesh: &crate::geometry::mesh::TriMesh) -> ObjectGeometry {
        ObjectGeometry { objects: HashMap::from([(name.to_string(), (MeshQuery::new(mesh), mesh.centroid()))]) }
    }

    /// The BPS condition of `object` posed as in `cond`.
    pub fn bps(&self, object: &str, cond: &WindowCondition) -> Result<Vec<f32>> {
        let (q, centre) = self.objects.get(object).with_context(|| format!("no mesh for object `{object}`"))?;
        Ok(object_bps(q, *centre, cond))
    }
}

/// Text embeddings of every prompt of some splits, computed once.
pub struct TextTable {
    embeddings: HashMap<String, Vec<f32>>,
}

impl TextTable {
    pub fn new(gpu: &Gpu, encoder: &mut dyn TextEncoder, prompts: &[String]) -> Result<TextTable> {
        let mut unique = prompts.to_vec();
        unique.sort();
        unique.dedup();
        let vectors = encoder.embed(gpu, &unique)?;
        Ok(TextTable { embeddings: unique.into_iter().zip(vectors).collect() })
    }

    pub fn get(&self, text: &str) -> Result<&[f32]> {
        self.embeddings.get(text).map(Vec::as_slice).with_context(|| format!("prompt {text:?} was not embedded"))
    }
}

/// One window, prepared: clean tokens [T, TOKEN_DIM] and the model's inputs.
#[derive(Clone, Debug)]
pub struct Sample {
    pub tokens: Vec<f32>,
    pub inputs: WindowInputs,
}

/// Everything needed to turn dataset windows into samples.
pub struct SampleSource<'a> {
    pub split: &'a Split,
    pub layout: TokenLayout,
    pub normalizer: &'a PositionNormalizer,
    pub geometry: &'a ObjectGeometry,
    pub text: &'a TextTable,
}

impl SampleSource<'_> {
    /// The sample of window `w`; `goal_z_known = false` hides the goal height (training teaches
    /// the model the long-horizon case where only a waypoint's x, y is given at frame 119).
    pub fn sample(&self, w: Window, goal_z_known: bool) -> Result<Sample> {
        let meta = &self.split.sequences[w.sequence];
        let (mut window, _) = canonical_window(self.split.window_frames(w)).with_context(|| format!("window of {} at {}", meta.name, w.start))?;
        let frames = self.layout.token_frames(&window)?;
        let object_rotation = rotation_of(&window[..FRAME_DIM]);
        self.normalizer.normalize(&mut window)?;
        let tokens = encode_tokens(&window, &frames)?;
        let mut condition = WindowCondition::from_window(&window, object_rotation)?;
        condition.goal_z_known = goal_z_known;
        let bps = self.geometry.bps(&meta.object, &condition)?;
        let text = self.text.get(&meta.text)?.to_vec();
        Ok(Sample { tokens, inputs: WindowInputs { condition, bps, text } })
    }
}

/// Fits the position statistics on every training window, in canonical axes.
pub fn fit_normalizer(split: &Split, windows: &[Window]) -> Result<PositionNormalizer> {
    let canon: Vec<Vec<f32>> = windows.iter().map(|&w| canonical_window(split.window_frames(w)).map(|(c, _)| c)).collect::<Result<_>>()?;
    PositionNormalizer::fit(canon.iter().map(Vec::as_slice))
}

/// Training windows of a split: every 120-frame window at `stride`.
pub fn training_windows(split: &Split, stride: usize) -> Vec<Window> {
    split.windows(WINDOW_LEN, stride)
}
