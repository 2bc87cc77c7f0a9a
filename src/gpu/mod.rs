//! GPU compute engine on wgpu: device and adapter choice, buffer pool, pipeline cache, tensors,
//! WGSL ops with CPU references and backwards, the autodiff tape, optimisers and checkpoints.
//!
//! How to use it:
//! - [`Gpu::new`] opens the adapter (`HOI_GPU_ADAPTER=<name substring>` to pick one; otherwise
//!   the best hardware GPU, else lavapipe). Clone it freely: clones share the device.
//! - [`Tensor::from_slice`] uploads, [`Tensor::to_vec`] reads back (and waits). Ops only record
//!   into one pending command encoder; [`Gpu::submit`] sends it, readbacks submit implicitly. So a
//!   whole training step is one submit: read a loss back only every N steps.
//! - Ops live in [`ops`] (plain functions on tensors: no gradients) and on [`Tape`] (same ops on
//!   [`Var`]s, recorded for `backward`). `Tape::param` marks a leaf whose gradient you want,
//!   `Tape::constant` one you don't; `Tape::inference()` records nothing (sampling loops).
//! - `tape.backward(&loss)` returns [`Grads`]; `grads.get(&var)` is the gradient of a leaf.
//!
//! ```no_run
//! use hoi_gpu::gpu::{Gpu, Tape, Tensor};
//! # fn main() -> anyhow::Result<()> {
//! let gpu = Gpu::new()?;
//! let w = Tensor::from_slice(&gpu, &[2, 3], &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6])?; // [out, in]
//! let x = Tensor::from_slice(&gpu, &[4, 3], &[1.0; 12])?;
//! let target = Tensor::zeros(&gpu, &[4, 2])?;
//! let mut tape = Tape::new();
//! let (wv, xv, tv) = (tape.param(&w), tape.constant(&x), tape.constant(&target));
//! let y = tape.matmul(&xv, &wv, false, true)?; // x · wᵀ, as torch.nn.Linear
//! let h = tape.gelu(&y)?;
//! let loss = tape.mse(&h, &tv)?;
//! let grads = tape.backward(&loss)?;
//! let dw = grads.get(&wv).expect("w is a leaf the loss depends on");
//! println!("loss {} dw {:?}", loss.value().to_scalar()?, dw.to_vec()?);
//! # Ok(()) }
//! ```

pub mod checkpoint;
pub mod compare;
mod device;
pub mod host;
pub mod ops;
pub mod optim;
mod pool;
pub mod profile;
mod recorder;
pub mod rng;
mod shaders;
pub mod tape;
mod tensor;
mod texture;

pub use checkpoint::Checkpoint;
pub use device::{list_adapters, AdapterSummary, Gpu, KernelFlavor, ADAPTER_ENV};
pub use compare::{check_close, compare, max_rel_err, Comparison, Tolerance};
pub use host::HostTensor;
pub use optim::{AdamW, AdamWConfig};
pub use rng::RngStream;
pub use tape::{Grads, Tape, Var};
pub use tensor::{numel, Tensor};
