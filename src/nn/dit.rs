//! The DiT denoiser: adaLN-Zero transformer blocks over a window of motion frames.
//!
//! Block (issue 2 item 8, as in the DiT reference implementation):
//! `shift1, scale1, gate1, shift2, scale2, gate2 = split6(ada(silu(c)))`;
//! `h = x + gate1 · proj(attn(LN(x)·(1+scale1) + shift1))`;
//! `y = h + gate2 · fc2(gelu_tanh(fc1(LN(h)·(1+scale2) + shift2)))`; LN without affine, eps 1e-6.
//!
//! Model: `in_proj` (features → D) + learned `pos_emb` [T, D]; conditioning vector
//! `c = t_embed(t)` (sinusoid + MLP; further conditioning, e.g. text, is added to `c` by the
//! caller of [`DitModel::forward`]); `depth` blocks; final adaLN (`final.ada`, shift and scale),
//! LN, `final.linear` back to the features. Predicts x0. Every `ada` layer starts at zero, so each
//! block starts as the identity.

use super::init::Init;
use super::attention::MultiHeadAttention;
use super::embeddings::TimestepEmbedding;
use super::linear::Linear;
use super::mlp::Mlp;
use super::params::{join, Builder, Graph, ParamId, ParamStore};
use crate::gpu::ops::elementwise::Unary;
use crate::gpu::{Gpu, Tensor, Var};
use anyhow::{bail, ensure, Result};

/// LayerNorm epsilon of every adaLN norm.
pub const ADALN_EPS: f32 = 1e-6;

/// One adaLN-Zero transformer block.
#[derive(Clone, Debug)]
pub struct DitBlock {
    pub attn: MultiHeadAttention,
    pub mlp: Mlp,
    /// silu(c) [B, D] → the six modulation vectors [B, 6D].
    pub ada: Linear,
    pub d_model: usize,
}

impl DitBlock {
    /// Registers `<name>.qkv`, `<name>.proj`, `<name>.fc1`, `<name>.fc2` (Xavier weights, zero
    /// biases) and `<name>.ada` (all zeros) — the names of the parity file format.
    pub fn new(b: &mut Builder, name: &str, d_model: usize, n_heads: usize, mlp_hidden: usize) -> Result<DitBlock> {
        let attn = MultiHeadAttention::new(b, name, d_model, n_heads, Init::XavierUniform)?;
        let mlp = Mlp::new(b, name, d_model, mlp_hidden, d_model, Unary::Gelu, Init::XavierUniform)?;
        let ada = Linear::new(b, &join(name, "ada"), d_model, 6 * d_model, true, Init::Zeros)?;
        Ok(DitBlock { attn, mlp, ada, d_model })
    }

    /// x [B, T, D] and `c_silu` = silu(c) [B, D] (computed once and shared by all blocks) →
    /// [B, T, D]. `key_valid` [B, T] masks padded tokens out of attention.
    pub fn forward(&self, g: &mut Graph, x: &Var, c_silu: &Var, key_valid: Option<&Tensor>) -> Result<Var> {
        let ada = self.ada.forward(g, c_silu)?;
        self.forward_modulated(g, x, &ada, key_valid)
    }

    /// [`DitBlock::forward`] with the six modulation vectors `ada` [B, 6D] given (computed
    /// beforehand, e.g. for every step of a sampling loop at once).
    pub fn forward_modulated(&self, g: &mut Graph, x: &Var, ada: &Var, key_valid: Option<&Tensor>) -> Result<Var> {
        let d = self.d_model;
        ensure!(x.shape().len() == 3 && x.shape()[2] == d, "DiT block of width {d} got x of shape {:?}", x.shape());
        ensure!(ada.shape() == [x.shape()[0], 6 * d], "DiT block modulation must be [{}, {}], got {:?}", x.shape()[0], 6 * d, ada.shape());
        let [shift1, scale1, gate1, shift2, scale2, gate2]: [Var; 6] =
            g.tape.split(ada, 1, 6)?.try_into().expect("split into 6 gives 6 parts");
        let m1 = g.tape.layer_norm_modulate(x, &scale1, &shift1, ADALN_EPS)?;
        let h = self.attn.forward_gated_residual(g, &m1, key_valid, x, &gate1)?;

        let m2 = g.tape.layer_norm_modulate(&h, &scale2, &shift2, ADALN_EPS)?;
        self.mlp.forward_gated_residual(g, &m2, &h, &gate2)
    }
}


/// Sizes of a DiT denoiser.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DitConfig {
    /// Floats per token (frame).
    pub features: usize,
    /// Tokens (frames or key actions) per window.
    pub tokens: usize,
    pub d_model: usize,
    pub depth: usize,
    pub n_heads: usize,
    pub mlp_hidden: usize,
}

impl DitConfig {
    /// Paper scale: d_model 512, depth 4, 8 heads, MLP 2048, 25 tokens of 221 features.
    pub const D512: DitConfig = DitConfig { features: 221, tokens: 25, d_model: 512, depth: 4, n_heads: 8, mlp_hidden: 2048 };
    /// Half width: d_model 256, depth 4, 4 heads, MLP 1024.
    pub const D256: DitConfig = DitConfig { features: 221, tokens: 25, d_model: 256, depth: 4, n_heads: 4, mlp_hidden: 1024 };
    /// Quarter width: d_model 128, depth 4, 4 heads, MLP 512 (what a 2-core CPU trains in an hour).
    pub const D128: DitConfig = DitConfig { features: 221, tokens: 25, d_model: 128, depth: 4, n_heads: 4, mlp_hidden: 512 };

    /// Smoke-run size: d_model 32, depth 2, 2 heads, MLP 64 (tests, first looks).
    pub const D32: DitConfig = DitConfig { features: 221, tokens: 25, d_model: 32, depth: 2, n_heads: 2, mlp_hidden: 64 };

    /// `d512`, `d256`, `d128` or `d32`.
    pub fn by_name(name: &str) -> Result<DitConfig> {
        match name {
            "d512" => Ok(Self::D512),
            "d256" => Ok(Self::D256),
            "d128" => Ok(Self::D128),
            "d32" => Ok(Self::D32),
            other => bail!("unknown DiT config {other:?}: use d512, d256 or d128 (or d32 for smoke runs)"),
        }
    }

    pub fn validate(&self) -> Result<()> {
        ensure!(
            self.features > 0 && self.tokens > 0 && self.depth > 0 && self.mlp_hidden > 0,
            "DiT config has a zero size: {self:?}"
        );
        ensure!(
            self.n_heads > 0 && self.d_model.is_multiple_of(self.n_heads),
            "d_model {} is not divisible by n_heads {}",
            self.d_model,
            self.n_heads
        );
        Ok(())
    }
}

/// Conditioning rows a sampling loop turns into modulations at once (a chunk of its steps).
pub const MODULATION_ROWS: usize = 512;

/// Sampling steps whose modulations are computed together for `batch` windows.
pub fn steps_per_modulation_chunk(batch: usize) -> usize {
    (MODULATION_ROWS / batch.max(1)).max(1)
}

/// The adaLN modulation vectors of a batch: [N, 6D] per block, [N, 2D] for the final layer.
pub struct Modulations {
    pub blocks: Vec<Var>,
    pub final_layer: Var,
}

impl Modulations {
    /// Rows `start .. start + len` of every vector (one step's windows, out of the modulations
    /// of many steps computed at once).
    pub fn rows(&self, g: &mut Graph, start: usize, len: usize) -> Result<Modulations> {
        let blocks = self.blocks.iter().map(|b| g.tape.slice(b, 0, start, len)).collect::<Result<Vec<_>>>()?;
        Ok(Modulations { blocks, final_layer: g.tape.slice(&self.final_layer, 0, start, len)? })
    }
}

/// The DiT denoiser with its parameters.
pub struct DitModel {
    pub config: DitConfig,
    pub params: ParamStore,
    pub in_proj: Linear,
    pub pos_emb: ParamId,
    pub t_embed: TimestepEmbedding,
    pub blocks: Vec<DitBlock>,
    pub final_ada: Linear,
    pub final_linear: Linear,
}

impl DitModel {
    /// A freshly initialised model (the same seed gives the same weights on every adapter).
    pub fn new(gpu: &Gpu, config: DitConfig, seed: u64) -> Result<DitModel> {
        config.validate()?;
        let DitConfig { features, tokens, d_model: d, depth, n_heads, mlp_hidden } = config;
        let mut b = Builder::new(gpu, seed);
        let in_proj = Linear::new(&mut b, "in_proj", features, d, true, Init::XavierUniform)?;
        let pos_emb = b.param("pos_emb", &[tokens, d], Init::Normal { std: 0.02 })?;
        let t_embed = TimestepEmbedding::new(&mut b, "t_embed", d)?;
        let blocks = (0..depth)
            .map(|i| DitBlock::new(&mut b, &format!("blocks.{i}"), d, n_heads, mlp_hidden))
            .collect::<Result<Vec<_>>>()?;
        let final_ada = Linear::new(&mut b, "final.ada", d, 2 * d, true, Init::Zeros)?;
        let final_linear = Linear::new(&mut b, "final.linear", d, features, true, Init::XavierUniform)?;
        Ok(DitModel { config, params: b.store, in_proj, pos_emb, t_embed, blocks, final_ada, final_linear })
    }

    /// The modulations of `timesteps.len()` sampling steps of `batch` windows at once: rows
    /// s·batch .. (s+1)·batch hold step s's, for c = t_embed(timesteps[s]) (+ `extra` [batch, D],
    /// the same at every step, e.g. the projected text). Take a step's rows with
    /// [`Modulations::rows`].
    pub fn step_modulations(&self, g: &mut Graph, gpu: &Gpu, timesteps: &[f32], batch: usize, extra: Option<&Var>) -> Result<Modulations> {
        let d = self.config.d_model;
        let per_row: Vec<f32> = timesteps.iter().flat_map(|&t| std::iter::repeat_n(t, batch)).collect();
        let mut c = self.timestep_condition(g, gpu, &per_row)?;
        if let Some(extra) = extra {
            ensure!(extra.shape() == [batch, d], "the conditioning added at every step must be [{batch}, {d}], got {:?}", extra.shape());
            let steps = g.tape.reshape(&c, &[timesteps.len(), batch, d])?;
            let summed = g.tape.add(&steps, extra)?;
            c = g.tape.reshape(&summed, &[timesteps.len() * batch, d])?;
        }
        self.modulations(g, &c)
    }

    /// The timestep part of the conditioning vector: c [B, D] for one timestep per window.
    pub fn timestep_condition(&self, g: &mut Graph, gpu: &Gpu, timesteps: &[f32]) -> Result<Var> {
        self.t_embed.forward(g, gpu, timesteps)
    }

    /// x_t [B, T, features] and the conditioning vector c [B, D] → predicted x0 [B, T, features].
    pub fn forward(&self, g: &mut Graph, x: &Var, c: &Var) -> Result<Var> {
        self.forward_with_input_bias(g, x, c, None)
    }

    /// [`DitModel::forward`] with `input_bias` ([B, T, D] or [B, 1, D]) added to the projected
    /// tokens: per-token conditions concatenated to the input and projected by one linear layer
    /// are exactly `in_proj(x) + W_c · condition`, which the caller computes once per window.
    pub fn forward_with_input_bias(&self, g: &mut Graph, x: &Var, c: &Var, input_bias: Option<&Var>) -> Result<Var> {
        let (batch, d) = (self.batch_of(x)?, self.config.d_model);
        ensure!(c.shape() == [batch, d], "conditioning vector must be [{batch}, {d}], got {:?}", c.shape());
        let m = self.modulations(g, c)?;
        self.forward_modulated(g, x, &m, input_bias)
    }

    /// The batch size of a DiT input [batch, tokens, features], checked.
    fn batch_of(&self, x: &Var) -> Result<usize> {
        let DitConfig { features, tokens, .. } = self.config;
        let s = x.shape();
        ensure!(s.len() == 3 && s[1] == tokens && s[2] == features, "DiT input must be [batch, {tokens}, {features}], got {s:?}");
        Ok(s[0])
    }

    /// Every adaLN modulation for conditioning vectors c [N, D]: what each block and the final
    /// layer compute from c. A sampling loop knows c for all its steps in advance (its timesteps
    /// are fixed, its conditions too), so it computes them for every step in one batch of
    /// products instead of a few one-row products per step.
    pub fn modulations(&self, g: &mut Graph, c: &Var) -> Result<Modulations> {
        let d = self.config.d_model;
        ensure!(c.shape().len() == 2 && c.shape()[1] == d, "conditioning vectors must be [N, {d}], got {:?}", c.shape());
        let c_silu = g.tape.silu(c)?;
        let blocks = self.blocks.iter().map(|b| b.ada.forward(g, &c_silu)).collect::<Result<Vec<_>>>()?;
        let final_layer = self.final_ada.forward(g, &c_silu)?;
        Ok(Modulations { blocks, final_layer })
    }

    /// [`DitModel::forward_with_input_bias`] with the modulations of the batch's c given.
    pub fn forward_modulated(&self, g: &mut Graph, x: &Var, m: &Modulations, input_bias: Option<&Var>) -> Result<Var> {
        let (batch, d) = (self.batch_of(x)?, self.config.d_model);
        ensure!(m.blocks.len() == self.blocks.len() && m.final_layer.shape() == [batch, 2 * d],
            "modulations of {} blocks with final [{batch}, {}] expected, got {} blocks and {:?}", self.blocks.len(), 2 * d, m.blocks.len(), m.final_layer.shape());
        let mut h = self.in_proj.forward(g, x)?;
        if let Some(bias) = input_bias {
            h = g.tape.add(&h, bias)?;
        }
        let pos = g.param(self.pos_emb);
        let mut h = g.tape.add(&h, &pos)?;
        for (block, ada) in self.blocks.iter().zip(&m.blocks) {
            h = block.forward_modulated(g, &h, ada, None)?;
        }
        let [shift, scale]: [Var; 2] = g.tape.split(&m.final_layer, 1, 2)?.try_into().expect("split into 2 gives 2 parts");
        let m = g.tape.layer_norm_modulate(&h, &scale, &shift, ADALN_EPS)?;
        self.final_linear.forward(g, &m)
    }
}
