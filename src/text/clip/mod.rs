//! The CLIP text encoder (id `clip:<folder>`): a local CLIP model folder in the layout of
//! `openai/clip-vit-base-patch32` (`config.json`, `model.safetensors`, `vocab.json`,
//! `merges.txt`), run on the GPU engine. The embedding of a prompt is what
//! `CLIPModel.get_text_features` returns: the projected features of the end token, not normalised.
//!
//! Opening a folder reads the config and tokenizer and checks the weight file's tensor names and
//! shapes (header only), so a wrong folder fails at once; the weights go to the GPU on the first
//! [`TextEncoder::embed`]. Embeddings are cached per distinct prompt.

pub mod config;
pub mod model;
pub mod tokenizer;
pub mod weights;

use super::TextEncoder;
use crate::gpu::{Gpu, Tensor};
use anyhow::{ensure, Context, Result};
use config::ClipTextConfig;
use model::ClipTextModel;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use tokenizer::ClipTokenizer;

/// Prompts per forward pass.
const BATCH: usize = 32;

/// A CLIP text encoder over one model folder.
pub struct ClipEncoder {
    folder: String,
    dir: PathBuf,
    config: ClipTextConfig,
    tokenizer: ClipTokenizer,
    model: Option<ClipTextModel>,
    cache: HashMap<String, Vec<f32>>,
    /// Total size of the weight files (part of the fingerprint in [`TextEncoder::state`]).
    weight_bytes: u64,
}

/// Token ids and embedding of one prompt (what `hoi-gpu text embed` prints).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TextEmbedding {
    pub tokens: Vec<u32>,
    pub embedding: Vec<f32>,
}

impl ClipEncoder {
    /// Opens the CLIP folder `folder` (kept as given for [`TextEncoder::id`]).
    pub fn open(folder: &str) -> Result<ClipEncoder> {
        let dir = PathBuf::from(folder);
        ensure!(dir.is_dir(), "CLIP folder {folder:?} does not exist (expected config.json, model.safetensors, vocab.json, merges.txt)");
        let config = ClipTextConfig::from_folder(&dir)?;
        let tokenizer = ClipTokenizer::from_folder(&dir, config.max_position_embeddings)?;
        ensure!(
            (tokenizer.max_id() as usize) < config.vocab_size,
            "vocab.json has token ids up to {} but config.json's vocab_size is {}: vocabulary and model do not belong together",
            tokenizer.max_id(),
            config.vocab_size
        );
        let weight_bytes = check_weight_headers(&dir, &config)?;
        Ok(ClipEncoder { folder: folder.to_string(), dir, config, tokenizer, model: None, cache: HashMap::new(), weight_bytes })
    }

    pub fn config(&self) -> &ClipTextConfig {
        &self.config
    }

    /// Token ids of a prompt, start and end tokens included, no padding.
    pub fn tokens(&self, text: &str) -> Vec<u32> {
        self.tokenizer.encode(text)
    }

    /// Token ids and embedding of each prompt, in order.
    pub fn embed_with_tokens(&mut self, gpu: &Gpu, texts: &[String]) -> Result<Vec<TextEmbedding>> {
        let embeddings = self.embed(gpu, texts)?;
        Ok(texts.iter().zip(embeddings).map(|(t, embedding)| TextEmbedding { tokens: self.tokens(t), embedding }).collect())
    }

    fn model(&mut self, gpu: &Gpu) -> Result<&ClipTextModel> {
        if self.model.is_none() {
            let weights = weights::read_text_weights(&self.dir)?;
            let loaded = ClipTextModel::load(gpu, &self.config, &weights).with_context(|| format!("loading the CLIP text model of {}", self.dir.display()))?;
            self.model = Some(loaded);
        }
        Ok(self.model.as_ref().expect("loaded above"))
    }

    /// Runs the model on the prompts not cached yet, in batches of similar length.
    fn fill_cache(&mut self, gpu: &Gpu, texts: &[String]) -> Result<()> {
        let mut missing: Vec<&String> = texts.iter().filter(|t| !self.cache.contains_key(*t)).collect();
        missing.sort();
        missing.dedup();
        if missing.is_empty() {
            return Ok(());
        }
        let mut todo: Vec<(&String, Vec<u32>)> = missing.into_iter().map(|t| (t, self.pooled_prefix(t))).collect();
        todo.sort_by_key(|(_, s)| s.len());
        let model = self.model(gpu)?;
        let mut outputs = Vec::with_capacity(todo.len());
        for range in length_batches(&todo.iter().map(|(_, s)| s.len()).collect::<Vec<_>>()) {
            let sequences: Vec<Vec<u32>> = todo[range].iter().map(|(_, s)| s.clone()).collect();
            let features: Tensor = model.forward(&sequences)?;
            outputs.extend(features.to_vec()?.chunks(model.config.projection_dim).map(<[f32]>::to_vec));
        }
        for ((text, _), e) in todo.into_iter().zip(outputs) {
            ensure!(e.iter().all(|v| v.is_finite()), "the CLIP model gave non-finite features for {text:?} (do the weights hold NaN or inf?)");
            self.cache.insert(text.clone(), e);
        }
        Ok(())
    }

    /// The tokens of `text` up to its first end token: the text's features are read there, and
    /// under the causal mask no later token changes them.
    fn pooled_prefix(&self, text: &str) -> Vec<u32> {
        let mut ids = self.tokenizer.encode(text);
        let end = ids.iter().position(|&i| i == self.tokenizer.end_id()).expect("encode ends with the end token");
        ids.truncate(end + 1);
        ids
    }
}

/// Index ranges of `lengths` (sorted ascending) forming batches of at most [`BATCH`] sequences
/// whose longest is at most 1.5 × the shortest + 4 tokens (padding is wasted work).
fn length_batches(lengths: &[usize]) -> Vec<std::ops::Range<usize>> {
    let mut batches = Vec::new();
    let mut start = 0;
    for (i, &len) in lengths.iter().enumerate() {
        if i - start == BATCH || len > lengths[start] * 3 / 2 + 4 {
            batches.push(start..i);
            start = i;
        }
    }
    if start < lengths.len() {
        batches.push(start..lengths.len());
    }
    batches
}

impl TextEncoder for ClipEncoder {
    fn id(&self) -> String {
        format!("clip:{}", self.folder)
    }

    fn dim(&self) -> usize {
        self.config.projection_dim
    }

    fn embed(&mut self, gpu: &Gpu, texts: &[String]) -> Result<Vec<Vec<f32>>> {
        self.fill_cache(gpu, texts)?;
        Ok(texts.iter().map(|t| self.cache[t].clone()).collect())
    }

    /// The folder's fingerprint: its text-tower config and the size of its weight files.
    fn state(&self) -> String {
        serde_json::json!({ "config": self.config, "weight_bytes": self.weight_bytes }).to_string()
    }
}

/// Errors when the CLIP folder behind `id` is not the one a model was trained with.
pub fn check_fingerprint(now: &str, trained: &str, id: &str) -> Result<()> {
    ensure!(
        now == trained,
        "the CLIP folder of `{id}` has changed since the model was trained with it (then: {trained}; now: {now}); \
         point --text-encoder at the CLIP model used in training"
    );
    Ok(())
}

/// Checks the weight files' tensor names and shapes against the config from their headers
/// alone; returns the files' total size.
fn check_weight_headers(dir: &Path, config: &ClipTextConfig) -> Result<u64> {
    let mut shapes = std::collections::BTreeMap::new();
    let mut bytes = 0;
    for file in weights::weight_files(dir)? {
        shapes.extend(weights::header_shapes(&file)?);
        bytes += std::fs::metadata(&file).with_context(|| format!("cannot read {}", file.display()))?.len();
    }
    model::check_weights(config, &shapes)?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    #[test]
    fn batches_bound_their_padding_and_size() {
        use super::{length_batches, BATCH};
        assert_eq!(length_batches(&[]), Vec::<std::ops::Range<usize>>::new());
        assert_eq!(length_batches(&[5, 6, 11, 12, 30, 77]), [0..3, 3..4, 4..5, 5..6]);
        let same = vec![10; BATCH + 3];
        assert_eq!(length_batches(&same), [0..BATCH, BATCH..BATCH + 3]);
    }
}
