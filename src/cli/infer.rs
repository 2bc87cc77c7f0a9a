//! `hoi-gpu infer`: one task from a spec, generated and executed in physics (Algorithm 1).

use anyhow::Result;
use clap::Args;
use hoi_gpu::gpu::Gpu;
use hoi_gpu::pipeline::infer::{default_models_dir, infer, InferOptions, InferReport, REFERENCE_FOLDER, REPORT_FILE};
use std::path::PathBuf;

#[derive(Args)]
pub struct InferArgs {
    /// The task (fields: see README, "Generating a task"); an .obj object collides as one box over
    /// its bounds (catalogue objects have their own collision parts).
    #[arg(long)]
    spec: PathBuf,
    /// Folder with `generator/` and `tracker/` (run folders or the shipped models); default:
    /// assets/models.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Output dataset folder: the executed motion (test split), `reference/` (the generated
    /// motion), `infer.json` (the figures).
    #[arg(long)]
    out: PathBuf,
    /// Foxglove MCAP: the simulated motion, the generated reference as the ghost.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// PNG: the generated reference's filmstrip above the simulated motion's.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Print the figures as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    sampling: super::generator::SamplingArgs,
    /// Physics worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Overwrite an existing dataset folder at --out.
    #[arg(long)]
    force: bool,
}

pub fn run(a: InferArgs) -> Result<()> {
    let gpu = Gpu::new()?;
    let opts = InferOptions {
        spec: a.spec,
        models: a.models.unwrap_or_else(default_models_dir),
        out: a.out,
        sampling: a.sampling.options(1)?,
        threads: a.threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        mcap: a.mcap,
        png: a.png,
        force: a.force,
    };
    let report = infer(&gpu, &opts)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_summary(&report);
        println!("wrote {} (executed motion, {REPORT_FILE}) and {}", opts.out.display(), opts.out.join(REFERENCE_FOLDER).display());
    }
    for p in [&opts.mcap, &opts.png].into_iter().flatten() {
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

fn print_summary(r: &InferReport) {
    let mm = |v: Option<f32>| v.map_or("-".to_string(), |m| format!("{:.0} mm", m * 1000.0));
    println!("`{}`: {} frames asked, {} executed ({}); generation {:.1} s, physics {:.1} s", r.name, r.frames, r.simulated.frames,
        r.termination.as_deref().unwrap_or("to the end"), r.generation_seconds, r.tracking_seconds);
    println!("{:<10} {:>14} {:>10} {:>8} {:>8} {:>8} {:>9}", "", "waypoint err", "goal err", "Succ_tgt", "FS mm", "P_hand", "H_feet");
    for (label, f) in [("generated", &r.generated), ("simulated", &r.simulated)] {
        println!("{label:<10} {:>14} {:>10} {:>8} {:>8.2} {:>8.2} {:>9.1}", mm(f.mean_waypoint_error_m), mm(Some(f.goal_error_m)), f.succ_tgt,
            f.physical.fs_mm, f.physical.p_hand_mm, f.physical.h_feet_mm);
    }
    println!("tracking the reference: Succ_cont {}, TTR {:.1} %, E_pos {:.0} mm, E_pos_obj {:.0} mm", r.tracking.succ_cont, 100.0 * r.tracking.ttr, r.tracking.e_pos_mm, r.tracking.e_pos_obj_mm);
}
