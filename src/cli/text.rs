//! `hoi-gpu text ...`: text conditioning tools (the CLIP text encoder on a local model folder).

use anyhow::{ensure, Result};
use hoi_gpu::gpu::Gpu;
use hoi_gpu::text::clip::ClipEncoder;

#[derive(clap::Subcommand)]
pub enum TextCommand {
    /// Token ids (start and end tokens included, no padding) and the CLIP text embedding (the
    /// projected features, not normalised: CLIPModel.get_text_features) of each --text.
    Embed(EmbedArgs),
}

#[derive(clap::Args)]
pub struct EmbedArgs {
    /// CLIP model folder (config.json, model.safetensors, vocab.json, merges.txt), e.g. a local
    /// copy of openai/clip-vit-base-patch32.
    #[arg(long)]
    clip: String,
    /// Prompt to embed; repeat for several (one result each, in order).
    #[arg(long, required = true)]
    text: Vec<String>,
    /// One JSON object per prompt and line: {"tokens": [...], "embedding": [...]}.
    #[arg(long)]
    json: bool,
}

pub fn run(cmd: TextCommand) -> Result<()> {
    match cmd {
        TextCommand::Embed(a) => embed(a),
    }
}

fn embed(a: EmbedArgs) -> Result<()> {
    ensure!(!a.text.is_empty(), "give at least one --text");
    let mut encoder = ClipEncoder::open(&a.clip)?;
    let gpu = Gpu::new()?;
    let results = encoder.embed_with_tokens(&gpu, &a.text)?;
    for (text, r) in a.text.iter().zip(&results) {
        if a.json {
            println!("{}", serde_json::to_string(r)?);
        } else {
            let norm = r.embedding.iter().map(|v| v * v).sum::<f32>().sqrt();
            println!("text: {text:?}");
            println!("tokens ({}): {:?}", r.tokens.len(), r.tokens);
            println!("embedding ({} values, L2 norm {norm:.4}): {:?}", r.embedding.len(), r.embedding);
        }
    }
    Ok(())
}
