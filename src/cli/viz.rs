//! `hoi-gpu viz ...`: look at a dataset sequence in Foxglove (MCAP) or as a PNG filmstrip.

use anyhow::{ensure, Result};
use hoi_gpu::data::dataset::Dataset;
use hoi_gpu::io::mcap::{write_sequence, RecordingInfo};
use hoi_gpu::io::render::{filmstrip, FilmstripOptions};
use hoi_gpu::io::view::LoadedSequence;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(clap::Subcommand)]
pub enum VizCommand {
    /// Write a sequence as an MCAP file for Foxglove: a 3D scene per frame on /scene, the text on /text.
    Mcap(McapArgs),
    /// Render a filmstrip PNG of a sequence: evenly spaced frames, side view above, top view below.
    Png(PngArgs),
}

#[derive(clap::Args)]
pub struct SequenceArgs {
    /// Dataset folder (from `hoi-gpu data synth` or `hoi-gpu data import-omomo`).
    #[arg(long)]
    data: PathBuf,
    /// Sequence name, e.g. sub16_smallbox_003.
    #[arg(long)]
    sequence: String,
}

#[derive(clap::Args)]
pub struct McapArgs {
    #[command(flatten)]
    seq: SequenceArgs,
    /// Output .mcap file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
pub struct PngArgs {
    #[command(flatten)]
    seq: SequenceArgs,
    /// Output .png file.
    #[arg(long)]
    out: PathBuf,
    /// Number of frames shown.
    #[arg(long, default_value_t = 6)]
    frames: usize,
    /// Width and height of each panel (px).
    #[arg(long, default_value_t = 260)]
    panel_px: u32,
}

pub fn run(c: VizCommand) -> Result<()> {
    match c {
        VizCommand::Mcap(a) => mcap(a),
        VizCommand::Png(a) => png(a),
    }
}

fn load(a: &SequenceArgs) -> Result<(Dataset, LoadedSequence)> {
    let ds = Dataset::open(&a.data)?;
    let seq = LoadedSequence::load(&ds, &a.sequence)?;
    Ok((ds, seq))
}

fn check_out_folder(out: &Path) -> Result<()> {
    let dir = out.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    ensure!(dir.is_dir(), "cannot write {}: folder {} does not exist (create it first)", out.display(), dir.display());
    Ok(())
}

fn mcap(a: McapArgs) -> Result<()> {
    check_out_folder(&a.out)?;
    let (ds, seq) = load(&a.seq)?;
    let m = &seq.meta;
    let mut extra = BTreeMap::from([
        ("text".to_string(), m.text.clone()),
        ("subject".to_string(), m.subject.to_string()),
        ("dataset".to_string(), ds.root.display().to_string()),
    ]);
    if let Some(k) = &m.kind {
        extra.insert("kind".to_string(), k.clone());
    }
    let info = RecordingInfo { generator: ds.info.generator.clone(), seed: ds.info.seed, sequence: Some(m.name.clone()), object: Some(m.object.clone()), extra };
    let summary = write_sequence(&a.out, &info, &seq.view())?;
    println!("wrote {} ({} frames, {:.1} MB): open it in Foxglove, add a 3D panel and show /scene", a.out.display(), summary.scenes, summary.bytes as f64 / 1e6);
    Ok(())
}

fn png(a: PngArgs) -> Result<()> {
    check_out_folder(&a.out)?;
    let (_, seq) = load(&a.seq)?;
    let strip = filmstrip(&seq.view(), FilmstripOptions { frames: a.frames, panel_px: a.panel_px })?;
    strip.image.write_png(&a.out)?;
    println!("wrote {} ({}x{} px, frames {:?})", a.out.display(), strip.image.width, strip.image.height,
        strip.panels.iter().step_by(2).map(|p| p.frame).collect::<Vec<_>>());
    Ok(())
}
