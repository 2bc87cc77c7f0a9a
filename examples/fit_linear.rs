//! The GPU engine in a few lines: fit y = gelu(x·wᵀ) to a target with AdamW, one submit per step.
//! Run: `cargo run --example fit_linear` (uses `HOI_GPU_ADAPTER` or the best adapter).

use hoi_gpu::gpu::{AdamW, AdamWConfig, Gpu, Tape, Tensor};

fn main() -> anyhow::Result<()> {
    let gpu = Gpu::new()?;
    let w = Tensor::from_slice(&gpu, &[2, 3], &[0.1, -0.2, 0.3, 0.0, 0.2, -0.1])?; // [out, in]
    let x = Tensor::from_slice(&gpu, &[4, 3], &[1.0, 0.5, -0.5, 0.0, 1.0, 2.0, -1.0, 0.3, 0.7, 0.2, 0.2, 0.2])?;
    let target = Tensor::from_slice(&gpu, &[4, 2], &[0.5, 0.0, 1.0, 0.2, 0.0, 0.3, 0.4, 0.1])?;
    let mut opt = AdamW::new(AdamWConfig { lr: 0.05, ..AdamWConfig::default() }, &[&w])?;
    for step in 0..20 {
        let mut tape = Tape::new(); // Tape::inference() records nothing (sampling)
        let (wv, xv, tv) = (tape.param(&w), tape.constant(&x), tape.constant(&target));
        let xw = tape.matmul(&xv, &wv, false, true)?; // x·wᵀ, as torch.nn.Linear
        let y = tape.gelu(&xw)?;
        let loss = tape.mse(&y, &tv)?;
        let loss_value = loss.value().clone();
        let grads = tape.backward(&loss)?;
        let gw = grads.get(&wv).ok_or_else(|| anyhow::anyhow!("no gradient for w"))?;
        opt.step(&[&w], &[gw], Some(1.0))?; // clip to global norm 1
        if step % 5 == 0 || step == 19 {
            println!("step {step:2}  loss {:.5}", loss_value.to_scalar()?); // the step's only readback
        }
    }
    println!("adapter: {}", gpu.summary().name);
    Ok(())
}
