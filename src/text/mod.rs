//! Text conditioning: one [`TextEncoder`] interface for the generator, whatever turns a prompt
//! into numbers.
//!
//! An encoder maps a prompt to a fixed-length vector of `dim()` floats; the generator projects
//! that vector with a learned layer and adds it to the timestep embedding. Two encoders:
//! - [`builtin::BagOfWords`] (id `builtin`, the default): an L2-normalised count vector over the
//!   words of the training prompts. Followed by the generator's learned projection this is an
//!   embedding bag learned with the generator, so it needs no pre-trained weights.
//! - [`clip::ClipEncoder`] (id `clip:<folder>`): the projected text features of a local CLIP
//!   model folder, run on the GPU engine.
//!
//! A trained model stores [`TextEncoder::id`] and [`TextEncoder::state`]; loading it with another
//! encoder is an error ([`check_same_encoder`]).

pub mod builtin;
pub mod clip;

use crate::gpu::Gpu;
use anyhow::{bail, ensure, Result};

/// Turns prompts into fixed-length vectors.
pub trait TextEncoder {
    /// What a model records: `builtin` or `clip:<folder>`.
    fn id(&self) -> String;
    /// Length of every embedding.
    fn dim(&self) -> usize;
    /// One embedding per prompt, each `dim()` floats, in input order. Encoders cache by prompt.
    /// `gpu` runs encoders that are networks (CLIP); the bag of words ignores it.
    fn embed(&mut self, gpu: &Gpu, texts: &[String]) -> Result<Vec<Vec<f32>>>;
    /// What must be saved with a model to rebuild this encoder exactly (the built-in vocabulary;
    /// for CLIP, whose weights stay in the user's folder, a fingerprint of that folder).
    fn state(&self) -> String;
}

/// Errors unless the model was trained with the encoder now in use.
pub fn check_same_encoder(trained_with: &str, in_use: &str) -> Result<()> {
    if trained_with != in_use {
        bail!(
            "this model was trained with the text encoder `{trained_with}` but `{in_use}` is selected; \
             pass --text-encoder {trained_with} (or retrain)"
        );
    }
    Ok(())
}

/// The encoder a user selects with `--text-encoder`: `builtin` (vocabulary of `training_prompts`)
/// or `clip:<folder>`.
pub fn open_encoder(spec: &str, training_prompts: &[String]) -> Result<Box<dyn TextEncoder>> {
    match spec {
        "builtin" => Ok(Box::new(builtin::BagOfWords::from_prompts(training_prompts)?)),
        s if s.starts_with("clip:") => {
            let folder = &s["clip:".len()..];
            ensure!(!folder.is_empty(), "--text-encoder clip: needs a folder, e.g. clip:models/clip-vit-base-patch32");
            Ok(Box::new(clip::ClipEncoder::open(folder)?))
        }
        other => bail!("unknown text encoder {other:?}: use `builtin` or `clip:<folder>`"),
    }
}

/// Rebuilds the encoder a trained model recorded (its [`TextEncoder::id`] and [`TextEncoder::state`]).
pub fn restore_encoder(id: &str, state: &str) -> Result<Box<dyn TextEncoder>> {
    match id {
        "builtin" => Ok(Box::new(builtin::BagOfWords::from_state(state)?)),
        other if other.starts_with("clip:") => {
            let encoder = open_encoder(other, &[])?;
            clip::check_fingerprint(&encoder.state(), state, other)?;
            Ok(encoder)
        }
        other => open_encoder(other, &[]),
    }
}
