//! The conditioned key-action generator: the DiT denoiser plus the layers that bring the
//! conditions C in.
//!
//! - Per-token masked motion S and its mask: concatenated to the noisy token at the input. A
//!   linear layer over `[x_t, S, mask, Ĝ]` equals `in_proj(x_t) + W_c·[S, mask] + W_g·Ĝ`, so the
//!   condition part is projected once per window (`condition_proj`, `geometry_proj`) and added to
//!   the DiT's projected tokens ([`DitModel::forward_with_input_bias`]).
//! - Object geometry: the 1024 × 3 BPS feature through an MLP (`bps_mlp`) to a 256-float code Ĝ.
//! - Text: the encoder's embedding projected (`text_proj`) and added to the timestep embedding.
//!
//! A trained model is one safetensors file: the weights plus a `generator` metadata entry (JSON
//! [`GeneratorSpec`]: sizes, token layout, normaliser, text encoder, schedule).

use super::condition::WindowCondition;
use super::ddpm::noised;
use super::schedule::{BetaKind, NoiseSchedule};
use super::tokens::{TokenLayout, TOKEN_DIM};
use crate::geometry::bps::BPS_DIM;
use crate::gpu::ops::elementwise::Unary;
use crate::gpu::{Checkpoint, Gpu, Tensor, Var};
use crate::motion::features::PositionNormalizer;
use crate::nn::dit::{DitConfig, DitModel};
use crate::nn::init::Init;
use crate::nn::linear::Linear;
use crate::nn::mlp::Mlp;
use crate::nn::params::{Builder, Graph, ParamStore};
use crate::rng::Rng;
use crate::text::{restore_encoder, TextEncoder};
use anyhow::{ensure, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Format tag of [`GeneratorSpec`].
pub const GENERATOR_FORMAT: &str = "hoi-gpu key-action generator v1";
/// Hidden width of the BPS MLP.
pub const BPS_HIDDEN: usize = 512;
/// Width of the geometry code Ĝ.
pub const GEOMETRY_CODE: usize = 256;
/// Diffusion steps of the training schedule (DDPM 1000, cosine betas).
pub const DIFFUSION_STEPS: usize = 1000;
/// Metadata key of the spec in a model file.
const SPEC_KEY: &str = "generator";

/// Everything besides the weights that a trained generator needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneratorSpec {
    pub format: String,
    /// DiT size: `d512`, `d256` or `d128`.
    pub config: String,
    pub layout: TokenLayout,
    /// Text encoder id (`builtin`, `clip:DIR`), its state, and its embedding width.
    pub text_encoder: String,
    pub text_state: String,
    pub text_dim: usize,
    /// Train-split position statistics (canonical axes).
    pub normalizer: PositionNormalizer,
    pub diffusion_steps: usize,
    /// Seed of the initial weights.
    pub seed: u64,
    /// A standing first frame from the training data (canonical axes, metres) and its subject's
    /// height: the default initial pose of a user's task.
    pub initial_pose: Vec<f32>,
    pub initial_pose_height_m: f32,
}

impl GeneratorSpec {
    pub fn new(config: &str, layout: TokenLayout, text: &dyn TextEncoder, normalizer: PositionNormalizer, seed: u64, initial_pose: (Vec<f32>, f32)) -> Result<GeneratorSpec> {
        layout.validate()?;
        DitConfig::by_name(config)?;
        ensure!(initial_pose.0.len() == crate::motion::features::FRAME_DIM, "the initial pose must be one frame");
        Ok(GeneratorSpec {
            format: GENERATOR_FORMAT.into(), config: config.into(), layout, text_encoder: text.id(), text_state: text.state(),
            text_dim: text.dim(), normalizer, diffusion_steps: DIFFUSION_STEPS, seed,
            initial_pose: initial_pose.0, initial_pose_height_m: initial_pose.1,
        })
    }

    /// The DiT's sizes: the named config with this layout's token count.
    pub fn dit_config(&self) -> Result<DitConfig> {
        Ok(DitConfig { features: TOKEN_DIM, tokens: self.layout.tokens(), ..DitConfig::by_name(&self.config)? })
    }

    /// The training (and full-length sampling) schedule.
    pub fn schedule(&self) -> Result<NoiseSchedule> {
        NoiseSchedule::new(BetaKind::Cosine, self.diffusion_steps)
    }

    /// The text encoder this model was trained with.
    pub fn text_encoder(&self) -> Result<Box<dyn TextEncoder>> {
        let enc = restore_encoder(&self.text_encoder, &self.text_state)?;
        ensure!(enc.dim() == self.text_dim, "text encoder `{}` gives {}-float embeddings, the model expects {}", self.text_encoder, enc.dim(), self.text_dim);
        Ok(enc)
    }

    fn to_metadata(&self) -> Result<BTreeMap<String, String>> {
        Ok(BTreeMap::from([(SPEC_KEY.to_string(), serde_json::to_string(self)?)]))
    }

    fn from_metadata(meta: &BTreeMap<String, String>, origin: &str) -> Result<GeneratorSpec> {
        let json = meta.get(SPEC_KEY).with_context(|| format!("{origin} is not a generator model (no `{SPEC_KEY}` metadata)"))?;
        let spec: GeneratorSpec = serde_json::from_str(json).with_context(|| format!("{origin}: the `{SPEC_KEY}` metadata is not a generator spec"))?;
        ensure!(spec.format == GENERATOR_FORMAT, "{origin} has format `{}`, this build reads `{GENERATOR_FORMAT}`", spec.format);
        spec.layout.validate()?;
        Ok(spec)
    }
}

/// The conditions of a batch of windows, on the GPU.
pub struct ConditionBatch {
    /// S [B, T, TOKEN_DIM] and its mask (1 = given).
    pub values: Tensor,
    pub mask: Tensor,
    /// BPS features [B, BPS_DIM].
    pub bps: Tensor,
    /// Text embeddings [B, text_dim].
    pub text: Tensor,
}

/// The conditions of one window, on the host.
#[derive(Clone, Debug)]
pub struct WindowInputs {
    pub condition: WindowCondition,
    pub bps: Vec<f32>,
    pub text: Vec<f32>,
}

impl ConditionBatch {
    pub fn new(gpu: &Gpu, layout: TokenLayout, windows: &[WindowInputs]) -> Result<ConditionBatch> {
        ensure!(!windows.is_empty(), "a condition batch needs at least one window");
        let (b, t) = (windows.len(), layout.tokens());
        let text_dim = windows[0].text.len();
        let (mut values, mut mask, mut bps, mut text) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for w in windows {
            ensure!(w.bps.len() == BPS_DIM && w.text.len() == text_dim, "window conditions have {} BPS and {} text floats (expected {BPS_DIM} and {text_dim})", w.bps.len(), w.text.len());
            let (v, m) = w.condition.token_conditions(layout);
            values.extend(v);
            mask.extend(m);
            bps.extend_from_slice(&w.bps);
            text.extend_from_slice(&w.text);
        }
        Ok(ConditionBatch {
            values: Tensor::from_slice(gpu, &[b, t, TOKEN_DIM], &values)?,
            mask: Tensor::from_slice(gpu, &[b, t, TOKEN_DIM], &mask)?,
            bps: Tensor::from_slice(gpu, &[b, BPS_DIM], &bps)?,
            text: Tensor::from_slice(gpu, &[b, text_dim], &text)?,
        })
    }

    pub fn batch(&self) -> usize {
        self.values.shape()[0]
    }
}

/// The per-window condition terms: what is added to the projected tokens, and to c.
pub struct ConditionTerms {
    /// [B, T, D].
    pub input_bias: Var,
    /// [B, D].
    pub text: Var,
}

/// The generator network.
pub struct Generator {
    pub spec: GeneratorSpec,
    pub dit: DitModel,
    pub bps_mlp: Mlp,
    pub geometry_proj: Linear,
    pub condition_proj: Linear,
    pub text_proj: Linear,
}

impl Generator {
    /// Fresh weights from `spec.seed` (the DiT's as `DitModel::new` draws them, then the condition
    /// layers, all in one parameter store).
    pub fn new(gpu: &Gpu, spec: GeneratorSpec) -> Result<Generator> {
        ensure!(spec.text_dim > 0, "the text encoder has a zero-width embedding");
        let cfg = spec.dit_config()?;
        let mut dit = DitModel::new(gpu, cfg, spec.seed)?;
        let d = cfg.d_model;
        let mut b = Builder { gpu: gpu.clone(), store: std::mem::take(&mut dit.params), rng: Rng::for_sequence(spec.seed, 1) };
        let bps_mlp = Mlp::new(&mut b, "bps_mlp", BPS_DIM, BPS_HIDDEN, GEOMETRY_CODE, Unary::Gelu, Init::XavierUniform)?;
        let geometry_proj = Linear::new(&mut b, "geometry_proj", GEOMETRY_CODE, d, true, Init::XavierUniform)?;
        let condition_proj = Linear::new(&mut b, "condition_proj", 2 * TOKEN_DIM, d, true, Init::XavierUniform)?;
        let text_proj = Linear::new(&mut b, "text_proj", spec.text_dim, d, true, Init::XavierUniform)?;
        dit.params = b.store;
        Ok(Generator { spec, dit, bps_mlp, geometry_proj, condition_proj, text_proj })
    }

    pub fn params(&self) -> &ParamStore {
        &self.dit.params
    }

    /// Projects a batch's conditions (once per batch; sampling reuses them for every step).
    pub fn condition_terms(&self, g: &mut Graph, c: &ConditionBatch) -> Result<ConditionTerms> {
        let (values, mask) = (g.constant(&c.values), g.constant(&c.mask));
        let s = g.tape.concat(&[&values, &mask], 2)?;
        let per_token = self.condition_proj.forward(g, &s)?;
        let bps = g.constant(&c.bps);
        let code = self.bps_mlp.forward(g, &bps)?;
        let geometry = self.geometry_proj.forward(g, &code)?;
        let d = geometry.shape()[1];
        let geometry = g.tape.reshape(&geometry, &[c.batch(), 1, d])?;
        let input_bias = g.tape.add(&per_token, &geometry)?;
        let text = g.constant(&c.text);
        let text = self.text_proj.forward(g, &text)?;
        Ok(ConditionTerms { input_bias, text })
    }

    /// x̂0 [B, T, TOKEN_DIM] from x_t at one diffusion step per window.
    pub fn denoise(&self, g: &mut Graph, x: &Var, timesteps: &[f32], terms: &ConditionTerms) -> Result<Var> {
        let t = self.dit.timestep_condition(g, x.value().gpu(), timesteps)?;
        let c = g.tape.add(&t, &terms.text)?;
        self.dit.forward_with_input_bias(g, x, &c, Some(&terms.input_bias))
    }

    /// The x0-prediction L1 loss on clean tokens x0 [B, T, TOKEN_DIM] noised by `noise` at
    /// `timesteps`; each float of a token weighted by `weights` [TOKEN_DIM] if given.
    #[allow(clippy::too_many_arguments)]
    pub fn training_loss(&self, g: &mut Graph, schedule: &NoiseSchedule, x0: &Tensor, noise: &Tensor, timesteps: &[usize], c: &ConditionBatch, weights: Option<&Tensor>) -> Result<Var> {
        let xt = noised(schedule, x0, noise, timesteps)?;
        let terms = self.condition_terms(g, c)?;
        let t: Vec<f32> = timesteps.iter().map(|&t| t as f32).collect();
        let xt = g.constant(&xt);
        let pred = self.denoise(g, &xt, &t, &terms)?;
        let target = g.constant(x0);
        match weights {
            Some(w) => weighted_l1(g, &pred, &target, w),
            None => g.tape.l1(&pred, &target),
        }
    }

    /// Writes `weights` (this model's store or its EMA copy) with the spec, atomically.
    pub fn save(&self, path: &Path, weights: &ParamStore) -> Result<()> {
        let named: Vec<(&str, &Tensor)> = weights.named().collect();
        Checkpoint::from_gpu(&named, self.spec.to_metadata()?)?.save(path)
    }

    /// Loads a model file written by [`Generator::save`].
    pub fn load(gpu: &Gpu, path: &Path) -> Result<Generator> {
        let ckpt = Checkpoint::load(path)?;
        let spec = GeneratorSpec::from_metadata(&ckpt.metadata, &path.display().to_string())?;
        let model = Generator::new(gpu, spec)?;
        let named: Vec<(&str, &Tensor)> = model.params().named().collect();
        ckpt.load_into(&named).with_context(|| format!("loading the weights of {}", path.display()))?;
        Ok(model)
    }

    /// Reads only the spec of a model file.
    pub fn read_spec(ckpt: &Checkpoint, origin: &str) -> Result<GeneratorSpec> {
        GeneratorSpec::from_metadata(&ckpt.metadata, origin)
    }

    /// The spec as checkpoint metadata (for training checkpoints that add their own entries).
    pub fn spec_metadata(&self) -> Result<BTreeMap<String, String>> {
        self.spec.to_metadata()
    }
}

/// mean(w · |pred − target|), `w` broadcast over the last axis: the L1 of `w·pred` and
/// `w·target`, which is the same for positive weights.
pub fn weighted_l1(g: &mut Graph, pred: &Var, target: &Var, w: &Tensor) -> Result<Var> {
    ensure!(w.shape().len() == 1 && pred.shape().last() == Some(&w.shape()[0]), "loss weights {:?} do not match the last axis of {:?}", w.shape(), pred.shape());
    let w = g.constant(w);
    let (p, t) = (g.tape.mul(pred, &w)?, g.tape.mul(target, &w)?);
    g.tape.l1(&p, &t)
}

/// A copy of every tensor of `store`, same names (the EMA weights).
pub fn duplicate_store(store: &ParamStore) -> Result<ParamStore> {
    let mut out = ParamStore::new();
    for (name, t) in store.named() {
        out.add(name, t.duplicate()?)?;
    }
    Ok(out)
}
