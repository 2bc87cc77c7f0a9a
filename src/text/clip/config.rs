//! The text tower's sizes from a CLIP folder's `config.json`.
//!
//! Two layouts are read: a `CLIPModel` config (the text tower under `text_config`,
//! `projection_dim` at the top, as in `openai/clip-vit-base-patch32`) and a
//! `CLIPTextModelWithProjection` config (the text fields at the top). A field that is absent
//! takes the `transformers` default of `CLIPTextConfig`, as `transformers` itself does.

use crate::gpu::ops::elementwise::Unary;
use anyhow::{bail, ensure, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Architecture of a CLIP text transformer.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(default)]
pub struct ClipTextConfig {
    pub vocab_size: usize,
    pub hidden_size: usize,
    pub intermediate_size: usize,
    pub num_hidden_layers: usize,
    pub num_attention_heads: usize,
    pub max_position_embeddings: usize,
    pub hidden_act: String,
    pub layer_norm_eps: f64,
    /// Width of the projected text features (the embedding).
    pub projection_dim: usize,
}

impl Default for ClipTextConfig {
    /// `transformers`' `CLIPTextConfig` defaults (the ViT-B/32 text tower).
    fn default() -> Self {
        ClipTextConfig {
            vocab_size: 49408,
            hidden_size: 512,
            intermediate_size: 2048,
            num_hidden_layers: 12,
            num_attention_heads: 8,
            max_position_embeddings: 77,
            hidden_act: "quick_gelu".into(),
            layer_norm_eps: 1e-5,
            projection_dim: 512,
        }
    }
}

impl ClipTextConfig {
    /// Reads and checks `config.json` of a CLIP folder.
    pub fn from_folder(dir: &Path) -> Result<ClipTextConfig> {
        let path = dir.join("config.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("cannot read {} (a CLIP model folder has config.json)", path.display()))?;
        ClipTextConfig::from_json(&text).with_context(|| format!("in {}", path.display()))
    }

    /// Parses either config layout (see the module docs) and checks the sizes.
    pub fn from_json(text: &str) -> Result<ClipTextConfig> {
        let root: serde_json::Value = serde_json::from_str(text).context("not valid JSON")?;
        ensure!(root.is_object(), "the config is not a JSON object");
        let config = match root.get("text_config") {
            Some(text_config) => {
                let mut c = ClipTextConfig::deserialize(text_config).context("bad `text_config`")?;
                c.projection_dim = match root.get("projection_dim") {
                    Some(v) => usize::deserialize(v).context("bad `projection_dim`")?,
                    None => ClipTextConfig::default().projection_dim,
                };
                c
            }
            None => ClipTextConfig::deserialize(&root).context("bad text model config")?,
        };
        config.check()?;
        Ok(config)
    }

    fn check(&self) -> Result<()> {
        let sizes = [
            ("vocab_size", self.vocab_size),
            ("hidden_size", self.hidden_size),
            ("intermediate_size", self.intermediate_size),
            ("num_hidden_layers", self.num_hidden_layers),
            ("num_attention_heads", self.num_attention_heads),
            ("max_position_embeddings", self.max_position_embeddings),
            ("projection_dim", self.projection_dim),
        ];
        for (name, v) in sizes {
            ensure!(v > 0, "{name} must be positive");
        }
        ensure!(
            self.hidden_size.is_multiple_of(self.num_attention_heads),
            "hidden_size {} does not divide into {} attention heads",
            self.hidden_size,
            self.num_attention_heads
        );
        ensure!(
            self.head_dim().is_multiple_of(4),
            "attention head size {} is not a multiple of 4, which hoi-gpu's attention kernel needs",
            self.head_dim()
        );
        ensure!(self.max_position_embeddings >= 2, "max_position_embeddings must leave room for the start and end tokens");
        ensure!(self.layer_norm_eps > 0.0, "layer_norm_eps must be positive");
        self.activation()?;
        Ok(())
    }

    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_attention_heads
    }

    /// The MLP activation named by `hidden_act`.
    pub fn activation(&self) -> Result<Unary> {
        match self.hidden_act.as_str() {
            "quick_gelu" => Ok(Unary::QuickGelu),
            "gelu" => Ok(Unary::GeluErf),
            "gelu_new" | "gelu_pytorch_tanh" => Ok(Unary::Gelu),
            other => bail!("hidden_act {other:?} is not supported (supported: quick_gelu, gelu, gelu_new, gelu_pytorch_tanh)"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_both_layouts_with_defaults() {
        let clip_model = r#"{"projection_dim": 8, "text_config": {"hidden_size": 16, "num_attention_heads": 2, "vocab_size": 600}, "vision_config": {}}"#;
        let c = ClipTextConfig::from_json(clip_model).unwrap();
        assert_eq!((c.hidden_size, c.num_attention_heads, c.vocab_size, c.projection_dim), (16, 2, 600, 8));
        assert_eq!((c.num_hidden_layers, c.max_position_embeddings, c.intermediate_size), (12, 77, 2048), "defaults");
        assert_eq!(c.activation().unwrap(), Unary::QuickGelu);
        let text_only = r#"{"model_type": "clip_text_model", "hidden_size": 32, "num_attention_heads": 4, "projection_dim": 12, "hidden_act": "gelu_new"}"#;
        let c = ClipTextConfig::from_json(text_only).unwrap();
        assert_eq!((c.hidden_size, c.projection_dim, c.activation().unwrap()), (32, 12, Unary::Gelu));
        assert_eq!(ClipTextConfig::from_json("{}").unwrap(), ClipTextConfig::default());
    }

    #[test]
    fn bad_configs_are_clear_errors() {
        let err = |json: &str| format!("{:#}", ClipTextConfig::from_json(json).unwrap_err());
        assert!(err(r#"{"hidden_size": 30, "num_attention_heads": 4}"#).contains("does not divide"));
        assert!(err(r#"{"hidden_size": 12, "num_attention_heads": 2}"#).contains("multiple of 4"));
        assert!(err(r#"{"hidden_act": "relu"}"#).contains("not supported"));
        assert!(err(r#"{"hidden_size": "big"}"#).contains("bad text model config"));
        assert!(err("[1]").contains("not a JSON object"));
        assert!(err(r#"{"num_hidden_layers": 0}"#).contains("num_hidden_layers must be positive"));
    }
}
