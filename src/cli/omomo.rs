//! `hoi-gpu data import-omomo`: build a dataset folder from OMOMO sequences converted to .npz.

use anyhow::Result;
use hoi_gpu::data::omomo;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ImportOmomoArgs {
    /// Folder of .npz files written by `python3 tools/omomo_to_npz.py PICKLES --out DIR`.
    #[arg(long)]
    input: PathBuf,
    /// Dataset folder to write.
    #[arg(long)]
    out: PathBuf,
    /// OMOMO's captured_objects folder (default: <input>/captured_objects, then <input>).
    #[arg(long)]
    meshes: Option<PathBuf>,
}

pub fn import_omomo(a: ImportOmomoArgs) -> Result<()> {
    let bar = ProgressBar::new_spinner();
    bar.set_style(ProgressStyle::with_template("{spinner} importing OMOMO: {pos} sequences ({elapsed})").expect("valid progress template"));
    let report = omomo::import(&a.input, a.meshes.as_deref(), &a.out, &|| bar.inc(1))?;
    bar.finish_and_clear();
    println!("wrote {}: {} train + {} test sequences, {} frames ({:.2} h at 30 fps)", a.out.display(),
        report.train_sequences, report.test_sequences, report.frames, report.frames as f64 / 30.0 / 3600.0);
    for (object, scale) in &report.object_scales {
        println!("  {object}: mesh scaled by {scale}");
    }
    if !report.scale_mismatches.is_empty() {
        println!("warning: {} sequences use an obj_scale more than {:.0}% away from their object's mesh scale (e.g. {})",
            report.scale_mismatches.len(), omomo::SCALE_TOLERANCE * 100.0, report.scale_mismatches.iter().take(3).cloned().collect::<Vec<_>>().join(", "));
    }
    Ok(())
}
