//! GPU compute engine on wgpu: device and adapter choice, buffer pool, pipeline cache, tensors,
//! WGSL ops with CPU references and backwards, the autodiff tape, optimisers and checkpoints.
