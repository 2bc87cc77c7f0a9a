//! GPU compute engine on wgpu: device and adapter choice, buffer pool, pipeline cache, tensors,
//! WGSL ops with CPU references and backwards, the autodiff tape, optimisers and checkpoints.

mod device;
pub mod host;
pub mod ops;
mod pool;
mod recorder;
mod shaders;
mod tensor;

pub use device::{AdapterSummary, Gpu, KernelFlavor, ADAPTER_ENV};
pub use host::{max_rel_err, HostTensor};
pub use tensor::{numel, Tensor};
