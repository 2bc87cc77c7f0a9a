//! Benchmarks shared by `hoi-gpu bench ...` and `cargo bench`: each figure is one JSON object
//! (bench name, sizes or config, the figure, the adapter), so runs on different machines and
//! the PyTorch peers in benches/peers can be compared line by line.

pub mod kernels;
pub mod ppo;
pub mod profile;

/// Wall-clock seconds of `f`.
pub fn time_s<T>(f: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<(T, f64)> {
    let start = std::time::Instant::now();
    let out = f()?;
    Ok((out, start.elapsed().as_secs_f64()))
}
