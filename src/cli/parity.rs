//! `hoi-gpu parity ...`: run one building block on inputs from another framework and write the
//! outputs and gradients back, for tensor-by-tensor comparison (see benches/peers).

use anyhow::{Context, Result};
use hoi_gpu::gpu::Gpu;
use hoi_gpu::nn::parity::{self, DitBlockParityInput};
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum ParityCommand {
    /// DiT block (adaLN-Zero) forward + backward: reads x, c, gy and the block weights, writes y
    /// and the gradients of sum(y·gy) (grad.x, grad.c, grad.<weight>).
    DitBlock(DitBlockArgs),
    /// PPO loss of the actor-critic (clipped surrogate, value, entropy) and its gradients for
    /// every network tensor; see `hoi_gpu::rl::parity` for the file format.
    PpoLoss(IoArgs),
    /// GAE(γ, λ): rewards [T,N], values [T+1,N], dones [T,N], metadata gamma/lambda →
    /// advantages, returns [T,N].
    Gae(IoArgs),
}

#[derive(clap::Args)]
pub struct IoArgs {
    /// Input safetensors.
    #[arg(long)]
    input: PathBuf,
    /// Output safetensors (written atomically).
    #[arg(long)]
    output: PathBuf,
}

#[derive(clap::Args)]
pub struct DitBlockArgs {
    /// safetensors with x [B,T,D], c [B,D], gy [B,T,D], qkv/proj/fc1/fc2/ada .weight/.bias
    /// (PyTorch nn.Linear layout) and metadata n_heads.
    #[arg(long)]
    input: PathBuf,
    /// Where to write y and the gradients (safetensors, written atomically).
    #[arg(long)]
    output: PathBuf,
}

pub fn run(cmd: ParityCommand) -> Result<()> {
    match cmd {
        ParityCommand::DitBlock(a) => dit_block(a),
        ParityCommand::PpoLoss(a) => {
            let gpu = Gpu::new()?;
            let out = hoi_gpu::rl::parity::run_ppo_loss(&gpu, &a.input).with_context(|| format!("PPO loss of {}", a.input.display()))?;
            write(&a, &out)
        }
        ParityCommand::Gae(a) => {
            let out = hoi_gpu::rl::parity::run_gae(&a.input).with_context(|| format!("GAE of {}", a.input.display()))?;
            write(&a, &out)
        }
    }
}

fn write(a: &IoArgs, tensors: &[(String, hoi_gpu::gpu::HostTensor)]) -> Result<()> {
    parity::write_tensors(&a.output, tensors).with_context(|| format!("writing {}", a.output.display()))?;
    println!("wrote {} tensors to {}", tensors.len(), a.output.display());
    Ok(())
}

fn dit_block(a: DitBlockArgs) -> Result<()> {
    let input = DitBlockParityInput::read(&a.input)?;
    let gpu = Gpu::new()?;
    let outputs = parity::run_dit_block(&gpu, &input).context("running the DiT block")?;
    parity::write_tensors(&a.output, &outputs).with_context(|| format!("writing {}", a.output.display()))?;
    println!(
        "dit-block B={} T={} D={} heads={} MLP={} on {}: wrote {} tensors to {}",
        input.batch,
        input.tokens,
        input.d_model,
        input.n_heads,
        input.mlp_hidden,
        gpu.adapter_info().name,
        outputs.len(),
        a.output.display()
    );
    Ok(())
}
