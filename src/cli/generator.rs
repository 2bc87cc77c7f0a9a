//! `hoi-gpu train generator`, `hoi-gpu generate` and `hoi-gpu eval generator`.

use super::SplitArg;
use anyhow::Context;
use clap::Args;
use hoi_gpu::data::dataset::{Dataset, Split};
use hoi_gpu::diffusion::generate::GenerateOptions;
use hoi_gpu::diffusion::sampler::Sampler;
use hoi_gpu::diffusion::tokens::{TokenLayout, DEFAULT_KEY_TOKENS};
use hoi_gpu::gpu::Gpu;
use hoi_gpu::io::mcap::{write_sequence, RecordingInfo};
use hoi_gpu::io::render::{filmstrip, FilmstripOptions};
use hoi_gpu::io::view::LoadedSequence;
use hoi_gpu::motion::features::FRAME_DIM;
use hoi_gpu::pipeline::baseline::{check_output_folder, split_label};
use hoi_gpu::pipeline::generate::{
    default_model_dir, generate_from_dataset, generate_spec, load_model, objects_of, parse_spec, spec_meta, spec_waypoints, write_generated, SpecTask, Span,
    GENERATE_GENERATOR,
};
use hoi_gpu::pipeline::eval_generator::{evaluate_generator, EvalGeneratorOptions};
use hoi_gpu::pipeline::train_generator::{train_generator, TrainOptions, PLAIN_L1_OBJECT_WEIGHT};
use std::path::PathBuf;

#[derive(Args)]
pub struct TrainGeneratorArgs {
    /// Dataset folder (DATA.md layout), e.g. from `hoi-gpu data synth`.
    #[arg(long)]
    data: PathBuf,
    /// Run folder: checkpoint.safetensors, model.safetensors, curves.{json,mcap,png}, train.json.
    #[arg(long)]
    out: PathBuf,
    /// DiT size: d512 (paper), d256, d128.
    #[arg(long, default_value = "d256")]
    config: String,
    /// Total optimiser steps (with --resume: including those already done).
    #[arg(long)]
    steps: Option<usize>,
    /// Wall-clock budget of this invocation in minutes (a final checkpoint is written at the end).
    #[arg(long)]
    minutes: Option<f64>,
    /// Windows per step.
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Seed of the weights and of every random draw.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue the run in --out from its last checkpoint (same options).
    #[arg(long)]
    resume: bool,
    /// Ablation "w/o key action": all 120 frames as tokens.
    #[arg(long, conflicts_with_all = ["unweighted_keys", "tokens"])]
    dense: bool,
    /// Ablation "w/o w_i": key actions chosen with every joint weighing 1.0.
    #[arg(long)]
    unweighted_keys: bool,
    /// Key-action tokens per window (the 5 condition frames included).
    #[arg(long, default_value_t = DEFAULT_KEY_TOKENS)]
    tokens: usize,
    /// Frames between consecutive training windows.
    #[arg(long, default_value_t = 10)]
    stride: usize,
    /// Peak AdamW learning rate (after a 100-step linear warm-up).
    #[arg(long, default_value_t = 2e-4)]
    lr: f32,
    /// Global gradient-norm clip.
    #[arg(long, default_value_t = 1.0)]
    max_grad_norm: f32,
    /// Steps between checkpoints.
    #[arg(long, default_value_t = 100)]
    checkpoint_every: usize,
    /// Steps between test-loss measurements.
    #[arg(long, default_value_t = 50)]
    eval_every: usize,
    /// Text encoder: builtin (bag of words over the training prompts) or clip:DIR.
    #[arg(long, default_value = "builtin")]
    text_encoder: String,
    /// Fine-tune: start from this model (a run folder or model file, e.g. assets/models/generator)
    /// with a fresh optimiser; its normaliser and text encoder are kept.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Weight of the object position's 3 floats in the L1 loss against 1 for each other float
    /// (the weights are rescaled to mean 1).
    #[arg(long, default_value_t = PLAIN_L1_OBJECT_WEIGHT)]
    object_weight: f32,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

pub fn train_generator_cli(a: TrainGeneratorArgs) -> anyhow::Result<()> {
    let layout = if a.dense { TokenLayout::Dense } else { TokenLayout::Keys { tokens: a.tokens, weighted: !a.unweighted_keys } };
    let opts = TrainOptions {
        data: a.data, out: a.out, config: a.config, steps: a.steps, minutes: a.minutes, batch: a.batch, seed: a.seed, layout,
        stride: a.stride, lr: a.lr, max_grad_norm: a.max_grad_norm, checkpoint_every: a.checkpoint_every, eval_every: a.eval_every,
        text_encoder: a.text_encoder, init: a.init, object_weight: a.object_weight,
    };
    let gpu = Gpu::new()?;
    let s = train_generator(&gpu, &opts, a.resume, !a.quiet)?;
    println!(
        "trained {} steps ({} windows, {:.0} s, {:.1} windows/s) on {}; final train loss {}, test loss {}; model: {}",
        s.step, s.windows_seen, s.training_s, s.windows_per_s, s.adapter,
        s.final_train_loss.map_or("-".into(), |l| format!("{l:.4}")), s.final_test_loss.map_or("-".into(), |l| format!("{l:.4}")),
        opts.out.join(hoi_gpu::pipeline::train_generator::MODEL_FILE).display()
    );
    Ok(())
}

/// How generated motions are sampled (`generate`, `infer`).
#[derive(Args)]
pub struct SamplingArgs {
    /// Sampler: ddpm (ancestral; fewer steps than 1000 = respaced) or ddim.
    #[arg(long, default_value = "ddpm")]
    sampler: String,
    /// Denoising steps.
    #[arg(long, default_value_t = 200)]
    steps: usize,
    /// Seed of the sampling noise (same seed and batch: same motions).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

impl SamplingArgs {
    pub fn options(&self, batch: usize) -> anyhow::Result<GenerateOptions> {
        Ok(GenerateOptions { sampler: Sampler::parse(&self.sampler, self.steps)?, seed: self.seed, batch })
    }
}

#[derive(Args)]
pub struct GenerateArgs {
    /// A run folder (its model.safetensors) or a model file; default: the shipped model in
    /// assets/models/generator.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Generate from the conditions of every sequence of this dataset's --split.
    #[arg(long, conflicts_with = "spec", required_unless_present = "spec")]
    data: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
    /// With --data: whole sequences, window by window (default: the first 120 frames).
    #[arg(long)]
    whole: bool,
    /// Generate the task in this JSON file (fields: see README, "Generating a task").
    #[arg(long)]
    spec: Option<PathBuf>,
    /// Output dataset folder; its test split holds the generated sequences.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    sampling: SamplingArgs,
    /// Windows per sampling batch.
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// With --spec: also write a Foxglove MCAP of the result.
    #[arg(long, requires = "spec")]
    mcap: Option<PathBuf>,
    /// With --spec: also write a PNG filmstrip of the result with its conditions.
    #[arg(long, requires = "spec")]
    png: Option<PathBuf>,
    /// Overwrite an existing dataset folder at --out.
    #[arg(long)]
    force: bool,
}

pub fn generate(a: GenerateArgs) -> anyhow::Result<()> {
    let gpu = Gpu::new()?;
    let model_path = a.model.clone().unwrap_or_else(default_model_dir);
    let model = load_model(&gpu, &model_path)?;
    let opts = a.sampling.options(a.batch)?;
    let started = std::time::Instant::now();
    match (&a.data, &a.spec) {
        (Some(data), _) => {
            let gt = Dataset::open(data)?;
            check_output_folder(&a.out, data, a.force)?;
            let span = if a.whole { Span::Whole } else { Span::Window };
            let generated = generate_from_dataset(&gpu, &model, &gt, a.split.into(), span, opts)?;
            let rule = format!("generated by {} ({}, seed {}) from the {} split of {}", model_path.display(), opts.sampler.label(), opts.seed, split_label(a.split.into()), data.display());
            write_generated(&a.out, &generated, &objects_of(&gt, &generated)?, rule, opts.seed)?;
            println!("generated {} sequences ({} frames) in {:.1} s with {}; wrote {}\nscore them with: hoi-gpu eval motion --pred {} --gt {}{}",
                generated.len(), generated.total_frames(), started.elapsed().as_secs_f64(), opts.sampler.label(), a.out.display(), a.out.display(), data.display(),
                if a.whole { " --frames 0" } else { "" });
        }
        (None, Some(spec_path)) => {
            Dataset::check_output_folder(&a.out, a.force)?;
            let text = std::fs::read_to_string(spec_path).with_context(|| format!("cannot read the spec {}", spec_path.display()))?;
            let base = spec_path.parent().unwrap_or(std::path::Path::new("."));
            let spec = parse_spec(&text, base, &model).with_context(|| format!("spec {}", spec_path.display()))?;
            let frames = generate_spec(&gpu, &model, &spec, opts)?;
            let mut split = Split::default();
            split.push(spec_meta(&spec), &frames)?;
            let rule = format!("generated by {} ({}, seed {}) from {}", model_path.display(), opts.sampler.label(), opts.seed, spec_path.display());
            let ds = write_generated(&a.out, &split, &[(spec.object_name.clone(), spec.mesh.to_obj_string())], rule, opts.seed)?;
            println!("generated `{}` ({} frames) in {:.1} s with {}; wrote {}", spec.name, frames.len() / FRAME_DIM, started.elapsed().as_secs_f64(), opts.sampler.label(), a.out.display());
            write_views(&ds, &spec, a.mcap.as_deref(), a.png.as_deref())?;
        }
        (None, None) => anyhow::bail!("give --data DIR or --spec SPEC.json"),
    }
    Ok(())
}

/// The optional MCAP and PNG of a generated spec, with the spec's own waypoints and goal drawn.
fn write_views(ds: &Dataset, spec: &SpecTask, mcap: Option<&std::path::Path>, png: Option<&std::path::Path>) -> anyhow::Result<()> {
    let seq = LoadedSequence::load(ds, &spec.name)?;
    let mut view = seq.view();
    view.waypoints = spec_waypoints(spec);
    if let Some(path) = mcap {
        let info = RecordingInfo { generator: GENERATE_GENERATOR.into(), sequence: Some(spec.name.clone()), object: Some(spec.object_name.clone()), ..Default::default() };
        write_sequence(path, &info, &view)?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = png {
        filmstrip(&view, FilmstripOptions::default())?.image.write_png(path)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

#[derive(Args)]
pub struct EvalGeneratorArgs {
    /// The model (run folder or model file); default: the shipped model.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Dataset folder whose test split is scored.
    #[arg(long)]
    data: PathBuf,
    /// A "w/o w_i" model (trained with --unweighted-keys) for its row.
    #[arg(long)]
    unweighted: Option<PathBuf>,
    /// A dense "w/o key action" model (trained with --dense) for its row and speed.
    #[arg(long)]
    dense: Option<PathBuf>,
    /// Sampling seeds of the DDPM 200 and DDIM 50 rows (and of the ablation rows).
    #[arg(long, default_value_t = 3)]
    seeds: usize,
    /// Sampling seeds of the DDPM 1000 row (0 skips it).
    #[arg(long, default_value_t = 1)]
    seeds_1000: usize,
    /// Sampler and steps of the ablation rows, e.g. ddpm:200 or ddim:50.
    #[arg(long, default_value = "ddpm:200")]
    ablation_sampler: String,
    /// Sampler and steps of the long-horizon table.
    #[arg(long, default_value = "ddim:50")]
    long_sampler: String,
    /// Windows per sampling batch.
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Skip the sampling-speed table.
    #[arg(long)]
    no_speed: bool,
    /// Skip the long-horizon table.
    #[arg(long)]
    no_long: bool,
    /// Also write the markdown to FILE.md and the JSON to FILE.json.
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn eval_generator(a: EvalGeneratorArgs) -> anyhow::Result<()> {
    let gpu = Gpu::new()?;
    let opts = EvalGeneratorOptions {
        model: a.model.unwrap_or_else(default_model_dir), data: a.data, unweighted: a.unweighted, dense: a.dense, seeds: a.seeds,
        seeds_1000: a.seeds_1000, ablation_sampler: Sampler::parse_pair(&a.ablation_sampler)?, long_sampler: Sampler::parse_pair(&a.long_sampler)?,
        batch: a.batch, speed: !a.no_speed, skip_long: a.no_long,
    };
    let e = evaluate_generator(&gpu, &opts)?;
    print!("{}", e.markdown);
    if let Some(out) = a.out {
        hoi_gpu::atomic_file::write_atomic(&out.with_extension("md"), e.markdown.as_bytes())?;
        hoi_gpu::atomic_file::write_atomic(&out.with_extension("json"), serde_json::to_string_pretty(&e.json)?.as_bytes())?;
        eprintln!("wrote {} and {}", out.with_extension("md").display(), out.with_extension("json").display());
    }
    Ok(())
}
