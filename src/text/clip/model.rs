//! CLIP's text transformer on the GPU engine, with the weights of a `transformers` CLIP checkpoint.
//!
//! x = token_embedding[ids] + position_embedding[0..T]; per layer (pre-LN)
//! `h = x + out_proj(causal_attn(LN1(x)))`, `x = h + fc2(act(fc1(LN2(h))))`; then the final
//! LayerNorm, the features of the end token, and `text_projection` (no bias). What comes out is
//! `CLIPModel.get_text_features`: projected, not normalised.
//!
//! The token table (49408 × 512 for ViT-B/32, the largest tensor) stays in host memory: only the
//! rows of the batch's tokens are uploaded. q, k and v projections are packed into the fused
//! attention's `qkv` layer ([q | k | v], heads of consecutive features, as in `transformers`).

use super::config::ClipTextConfig;
use super::weights::PROJECTION;
use crate::gpu::{HostTensor, Tensor, Var};
use crate::nn::attention::MultiHeadAttention;
use crate::nn::init::Init;
use crate::nn::linear::Linear;
use crate::nn::mlp::Mlp;
use crate::nn::norm::LayerNorm;
use crate::nn::params::{Builder, Graph, ParamId, ParamStore};
use anyhow::{bail, ensure, Context, Result};
use std::collections::BTreeMap;

const TOKEN_TABLE: &str = "text_model.embeddings.token_embedding.weight";
const POSITIONS: &str = "text_model.embeddings.position_embedding.weight";
const FINAL_NORM: &str = "text_model.final_layer_norm";

/// Checkpoint name prefix of layer `i`.
fn layer_prefix(i: usize) -> String {
    format!("text_model.encoder.layers.{i}")
}

/// One pre-LN residual block.
struct ClipLayer {
    norm1: LayerNorm,
    attn: MultiHeadAttention,
    norm2: LayerNorm,
    mlp: Mlp,
}

/// The text tower of a CLIP model, ready to run.
pub struct ClipTextModel {
    pub config: ClipTextConfig,
    params: ParamStore,
    token_table: HostTensor,
    positions: ParamId,
    layers: Vec<ClipLayer>,
    final_norm: LayerNorm,
    projection: Linear,
}

/// Every tensor a checkpoint must hold for `config`, with its shape.
pub fn expected_shapes(c: &ClipTextConfig) -> BTreeMap<String, Vec<usize>> {
    let (h, m) = (c.hidden_size, c.intermediate_size);
    let mut shapes = BTreeMap::new();
    shapes.insert(TOKEN_TABLE.to_string(), vec![c.vocab_size, h]);
    shapes.insert(POSITIONS.to_string(), vec![c.max_position_embeddings, h]);
    for i in 0..c.num_hidden_layers {
        let p = layer_prefix(i);
        for proj in ["q_proj", "k_proj", "v_proj", "out_proj"] {
            shapes.insert(format!("{p}.self_attn.{proj}.weight"), vec![h, h]);
            shapes.insert(format!("{p}.self_attn.{proj}.bias"), vec![h]);
        }
        for norm in ["layer_norm1", "layer_norm2"] {
            shapes.insert(format!("{p}.{norm}.weight"), vec![h]);
            shapes.insert(format!("{p}.{norm}.bias"), vec![h]);
        }
        shapes.insert(format!("{p}.mlp.fc1.weight"), vec![m, h]);
        shapes.insert(format!("{p}.mlp.fc1.bias"), vec![m]);
        shapes.insert(format!("{p}.mlp.fc2.weight"), vec![h, m]);
        shapes.insert(format!("{p}.mlp.fc2.bias"), vec![h]);
    }
    shapes.insert(format!("{FINAL_NORM}.weight"), vec![h]);
    shapes.insert(format!("{FINAL_NORM}.bias"), vec![h]);
    shapes.insert(PROJECTION.to_string(), vec![c.projection_dim, h]);
    shapes
}

/// Errors listing every missing, misshapen or unexpected tensor of the text tower, given the
/// checkpoint's tensor shapes by name.
pub fn check_weights(config: &ClipTextConfig, shapes: &BTreeMap<String, Vec<usize>>) -> Result<()> {
    let expected = expected_shapes(config);
    let mut problems = Vec::new();
    for (name, shape) in &expected {
        match shapes.get(name) {
            None => problems.push(format!("missing tensor {name} (shape {shape:?})")),
            Some(s) if s != shape => problems.push(format!("tensor {name} has shape {s:?}, config.json implies {shape:?}")),
            Some(_) => {}
        }
    }
    for name in shapes.keys().filter(|n| !expected.contains_key(*n)) {
        problems.push(format!("unexpected tensor {name} (does config.json describe these weights?)"));
    }
    if !problems.is_empty() {
        let shown = problems.len().min(12);
        let more = if problems.len() > shown { format!("\n  … and {} more", problems.len() - shown) } else { String::new() };
        bail!("the CLIP weights do not fit config.json:\n  {}{more}", problems[..shown].join("\n  "));
    }
    Ok(())
}

impl ClipTextModel {
    /// Builds the model for `config` on `gpu` with the given `transformers`-named weights
    /// (checked first with [`check_weights`]).
    pub fn load(gpu: &crate::gpu::Gpu, config: &ClipTextConfig, weights: &BTreeMap<String, HostTensor>) -> Result<ClipTextModel> {
        let shapes = weights.iter().map(|(n, t)| (n.clone(), t.shape.clone())).collect();
        check_weights(config, &shapes)?;
        let act = config.activation()?;
        let (h, eps) = (config.hidden_size, config.layer_norm_eps as f32);
        let mut b = Builder::new(gpu, 0);
        let positions = b.param(POSITIONS, &[config.max_position_embeddings, h], Init::Zeros)?;
        let mut layers = Vec::with_capacity(config.num_hidden_layers);
        for i in 0..config.num_hidden_layers {
            let p = layer_prefix(i);
            layers.push(ClipLayer {
                norm1: LayerNorm::affine(&mut b, &format!("{p}.layer_norm1"), h, eps)?,
                attn: MultiHeadAttention::new(&mut b, &format!("{p}.self_attn"), h, config.num_attention_heads, Init::Zeros)?.causal(),
                norm2: LayerNorm::affine(&mut b, &format!("{p}.layer_norm2"), h, eps)?,
                mlp: Mlp::new(&mut b, &format!("{p}.mlp"), h, config.intermediate_size, h, act, Init::Zeros)?,
            });
        }
        let final_norm = LayerNorm::affine(&mut b, FINAL_NORM, h, eps)?;
        let projection = Linear::new(&mut b, "text_projection", h, config.projection_dim, false, Init::Zeros)?;
        let params = b.store;
        for (name, _) in params.named() {
            params.set(name, &checkpoint_values(name, weights)?).with_context(|| format!("loading {name}"))?;
        }
        let token_table = weights[TOKEN_TABLE].clone();
        Ok(ClipTextModel { config: config.clone(), params, token_table, positions, layers, final_norm, projection })
    }

    /// Projected text features `[B, projection_dim]` of token sequences (each 1 to
    /// `max_position_embeddings` long), read at the last token of each (the end token).
    /// Sequences of different lengths share one batch: the causal mask keeps every token from
    /// seeing the padding after it.
    pub fn forward(&self, sequences: &[Vec<u32>]) -> Result<Tensor> {
        let gpu = self.params.get(self.positions).gpu().clone();
        let t = sequences.iter().map(Vec::len).max().unwrap_or(0);
        let (vocab, h) = (self.config.vocab_size, self.config.hidden_size);
        ensure!(!sequences.is_empty() && sequences.iter().all(|s| !s.is_empty()), "CLIP forward of an empty batch or an empty token sequence");
        ensure!(t <= self.config.max_position_embeddings, "token sequences must hold at most {} tokens, got {t}", self.config.max_position_embeddings);
        let mut embedded = Vec::with_capacity(sequences.len() * t * h);
        for s in sequences {
            let last = s[s.len() - 1];
            for &id in s.iter().chain(std::iter::repeat_n(&last, t - s.len())) {
                ensure!((id as usize) < vocab, "token id {id} is outside the embedding table ({vocab} rows)");
                embedded.extend_from_slice(&self.token_table.data[id as usize * h..(id as usize + 1) * h]);
            }
        }
        let b = sequences.len();
        let mut g = Graph::inference(&self.params);
        let tokens = g.constant(&Tensor::from_slice(&gpu, &[b, t, h], &embedded)?);
        let table = g.param(self.positions);
        let positions = g.tape.slice(&table, 0, 0, t)?;
        let mut x = g.tape.add(&tokens, &positions)?;
        for layer in &self.layers {
            x = layer.forward(&mut g, &x)?;
        }
        let x = self.final_norm.forward(&mut g, &x)?;
        let rows: Vec<usize> = sequences.iter().enumerate().map(|(i, s)| i * t + s.len() - 1).collect();
        let flat = g.tape.reshape(&x, &[b * t, h])?;
        let pooled_features = g.tape.gather_rows(&flat, &rows)?;
        Ok(self.projection.forward(&mut g, &pooled_features)?.value().clone())
    }
}

impl ClipLayer {
    fn forward(&self, g: &mut Graph, x: &Var) -> Result<Var> {
        let n1 = self.norm1.forward(g, x)?;
        let a = self.attn.forward(g, &n1, None)?;
        let h = g.tape.add(x, &a)?;
        let n2 = self.norm2.forward(g, &h)?;
        let f = self.mlp.forward(g, &n2)?;
        g.tape.add(&h, &f)
    }
}

/// The values of our parameter `name` from the checkpoint: the same tensor, except the packed
/// attention input (`qkv` = rows of q_proj, k_proj, v_proj) and its output (`proj` = out_proj).
fn checkpoint_values(name: &str, weights: &BTreeMap<String, HostTensor>) -> Result<Vec<f32>> {
    let get = |n: &str| weights.get(n).map(|t| t.data.as_slice()).with_context(|| format!("missing tensor {n}"));
    if let Some((prefix, kind)) = name.rsplit_once(".qkv.") {
        let parts = ["q_proj", "k_proj", "v_proj"].map(|p| get(&format!("{prefix}.{p}.{kind}")));
        let mut packed = Vec::new();
        for part in parts {
            packed.extend_from_slice(part?);
        }
        return Ok(packed);
    }
    if let Some((prefix, kind)) = name.rsplit_once(".proj.") {
        return Ok(get(&format!("{prefix}.out_proj.{kind}"))?.to_vec());
    }
    Ok(get(name)?.to_vec())
}
