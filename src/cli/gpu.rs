//! `hoi-gpu info`: which adapter the engine picks, its limits and features, and a self-test.

use hoi_gpu::gpu::ops::matmul::{matmul, matmul_cpu};
use hoi_gpu::gpu::{check_close, list_adapters, max_rel_err, Gpu, HostTensor, RngStream, Tolerance, ADAPTER_ENV};

#[derive(clap::Args)]
pub struct InfoArgs {
    /// Adapter name substring (overrides the HOI_GPU_ADAPTER environment variable).
    #[arg(long)]
    adapter: Option<String>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

pub fn info(a: InfoArgs) -> anyhow::Result<()> {
    let wanted = a.adapter.or_else(|| std::env::var(ADAPTER_ENV).ok().filter(|s| !s.trim().is_empty()));
    let gpu = Gpu::with_adapter(wanted.as_deref())?;
    let self_test_err = self_test(&gpu)?;
    let summary = gpu.summary();
    if a.json {
        let mut v = serde_json::to_value(&summary)?;
        v["adapters_found"] = serde_json::json!(list_adapters());
        v["self_test_matmul_max_rel_err"] = serde_json::json!(self_test_err);
        println!("{v}");
        return Ok(());
    }
    println!("adapter:  {}", summary.name);
    println!("type:     {}  (kernel flavour: {})", summary.device_type, summary.kernel_flavor);
    println!("backend:  {}", summary.backend);
    println!("driver:   {} {}", summary.driver, summary.driver_info);
    println!("limits:");
    println!("  max_storage_buffer_binding_size      {}", summary.max_storage_buffer_binding_size);
    println!("  max_buffer_size                      {}", summary.max_buffer_size);
    println!("  max_storage_buffers_per_shader_stage {}", summary.max_storage_buffers_per_shader_stage);
    println!("  max_compute_workgroups_per_dimension {}", summary.max_compute_workgroups_per_dimension);
    println!("  max_compute_invocations_per_workgroup {}", summary.max_compute_invocations_per_workgroup);
    println!("  max_compute_workgroup_storage_size   {}", summary.max_compute_workgroup_storage_size);
    println!("  min_uniform_buffer_offset_alignment  {}", summary.min_uniform_buffer_offset_alignment);
    // The engine requests no optional features: core WebGPU compute is all it uses.
    println!("optional features enabled: {}", if summary.features.is_empty() { "none (core WebGPU compute only)".to_string() } else { summary.features.join(", ") });
    println!("adapters found: {}", list_adapters().join("; "));
    println!("self-test: 96x80x72 matmul vs CPU, max relative error {self_test_err:.2e}");
    Ok(())
}

/// Runs one matmul on the adapter and compares it with the CPU reference (every element finite
/// and within 1e-4 absolute + 1e-4 relative); returns the largest relative error for the report.
fn self_test(gpu: &Gpu) -> anyhow::Result<f32> {
    let mut rng = RngStream::new(1);
    let (a, b) = (rng.normal_cpu(&[96, 72]), rng.normal_cpu(&[72, 80]));
    let got = matmul(&a.to_gpu(gpu)?, &b.to_gpu(gpu)?, false, false)?.to_vec()?;
    let want: HostTensor = matmul_cpu(&a, &b, false, false)?;
    check_close("self-test: GPU matmul vs the CPU reference", &got, &want.data, Tolerance::new(1e-4, 1e-4))
        .map_err(|e| e.context("this adapter's results cannot be trusted"))?;
    Ok(max_rel_err(&got, &want.data))
}
