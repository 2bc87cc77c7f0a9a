//! The WGSL sources (embedded with include_str!), kernel descriptors and the pipeline cache.
//! Every kernel uses the same binding convention: binding 0 is the file's uniform parameter block,
//! bindings 1..=7 the read-only storage inputs, bindings 8.. the read-write outputs (so that
//! entry points of one file never declare one binding with two different access modes); layouts
//! are keyed by the two counts and by [`Io`] (a few kernels read or write textures instead).

use std::collections::HashMap;
use std::sync::Mutex;

/// Binding number of a kernel's first read-write output.
pub(crate) const FIRST_OUTPUT_BINDING: u32 = 8;

/// One WGSL file of `shaders/`.
pub(crate) struct Shader {
    pub name: &'static str,
    pub source: &'static str,
}

macro_rules! shader {
    ($id:ident, $file:literal) => {
        pub(crate) const $id: Shader = Shader { name: $file, source: include_str!(concat!("../../shaders/", $file)) };
    };
    // A file with shared parts appended (WGSL has no includes).
    ($id:ident, $file:literal $(+ $shared:literal)+) => {
        pub(crate) const $id: Shader = Shader {
            name: $file,
            source: concat!(include_str!(concat!("../../shaders/", $file)) $(, "\n", include_str!(concat!("../../shaders/", $shared)))+),
        };
    };
}

shader!(MATMUL, "matmul.wgsl");
shader!(MATMUL_VEC4, "matmul_vec4.wgsl");
shader!(ELEMENTWISE, "elementwise.wgsl" + "elementwise_common.wgsl");
shader!(ELEMENTWISE_TEXTURE, "elementwise_texture.wgsl" + "elementwise_common.wgsl" + "flat_texture.wgsl");
shader!(REDUCE, "reduce.wgsl");
shader!(REDUCE_TEXTURE, "reduce_texture.wgsl");
shader!(NORM, "norm.wgsl" + "norm_common.wgsl");
shader!(NORM_TEXTURE, "norm_texture.wgsl" + "norm_common.wgsl" + "flat_texture.wgsl");
shader!(LAYER_NORM_TEXTURE, "layer_norm_texture.wgsl" + "norm_common.wgsl" + "flat_texture.wgsl");
shader!(SHAPE, "shape.wgsl");
shader!(ATTENTION, "attention.wgsl" + "attention_common.wgsl");
shader!(RNG, "rng.wgsl");
shader!(OPTIM, "optim.wgsl" + "optim_common.wgsl");
shader!(OPTIM_TEXTURE, "optim_texture.wgsl" + "optim_common.wgsl" + "flat_texture.wgsl");
shader!(MATMUL_TEXTURE, "matmul_texture.wgsl");
shader!(MATMUL_TEXTURE_SUBGROUP, "matmul_texture_subgroup.wgsl");
shader!(MATMUL_PACK, "matmul_pack.wgsl");
shader!(PPO_LOSS, "ppo_loss.wgsl");
shader!(ATTENTION_TEXTURE, "attention_texture.wgsl" + "attention_common.wgsl");

/// Every shader file, for validation.
#[cfg(test)]
pub(crate) const ALL: &[&Shader] = &[&MATMUL, &MATMUL_VEC4, &ELEMENTWISE, &ELEMENTWISE_TEXTURE, &REDUCE, &REDUCE_TEXTURE, &NORM, &NORM_TEXTURE, &LAYER_NORM_TEXTURE, &SHAPE, &ATTENTION, &RNG, &OPTIM, &OPTIM_TEXTURE, &MATMUL_TEXTURE, &MATMUL_TEXTURE_SUBGROUP, &MATMUL_PACK, &PPO_LOSS, &ATTENTION_TEXTURE];

/// What a kernel's inputs and outputs are bound as.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Io {
    /// Storage buffers in and out (almost every kernel).
    Buffers,
    /// The first `n` inputs are read-only rgba32float storage textures read with `textureLoad`
    /// (llvmpipe inlines their loads, where a sampled texture's fetch is a call), the others and
    /// the outputs storage buffers.
    TexturesIn(u32),
    /// Inputs are storage buffers, outputs write-only rgba32float storage textures.
    TexturesOut,
}

/// A compute entry point with its binding counts and pipeline-overridable constants.
#[derive(Clone, Copy)]
pub(crate) struct Kernel {
    pub shader: &'static Shader,
    pub entry: &'static str,
    pub reads: u32,
    pub writes: u32,
    pub constants: &'static [(&'static str, f64)],
    pub io: Io,
}

impl Kernel {
    pub(crate) const fn new(shader: &'static Shader, entry: &'static str, reads: u32, writes: u32) -> Kernel {
        Kernel { shader, entry, reads, writes, constants: &[], io: Io::Buffers }
    }

    /// `self` once per entry of `constants`, each its own pipeline: how a kernel gets one
    /// pipeline per value of a WGSL `override` (llvmpipe runs every side of a branch on a uniform
    /// value, so a value fixed when the pipeline is made drops the other sides).
    pub(crate) const fn per_constants<const N: usize>(self, constants: [&'static [(&'static str, f64)]; N]) -> [Kernel; N] {
        let mut kernels = [self; N];
        let mut i = 0;
        while i < N {
            kernels[i].constants = constants[i];
            i += 1;
        }
        kernels
    }
}

/// (inputs, outputs, what they are bound as): what a pipeline layout depends on.
type LayoutKey = (u32, u32, Io);

/// Pipelines are created on first use (about 0.15 s each on lavapipe) and kept.
#[derive(Default)]
pub(crate) struct PipelineCache {
    modules: Mutex<HashMap<&'static str, wgpu::ShaderModule>>,
    layouts: Mutex<HashMap<LayoutKey, (wgpu::BindGroupLayout, wgpu::PipelineLayout)>>,
    pipelines: Mutex<HashMap<String, (wgpu::ComputePipeline, wgpu::BindGroupLayout)>>,
}

impl PipelineCache {
    /// The pipeline of `kernel` and its bind group layout, created if needed.
    pub(crate) fn get(&self, device: &wgpu::Device, kernel: &Kernel) -> (wgpu::ComputePipeline, wgpu::BindGroupLayout) {
        let key = format!("{}:{}:{:?}", kernel.shader.name, kernel.entry, kernel.constants);
        let mut pipelines = self.pipelines.lock().expect("pipeline cache mutex poisoned");
        if let Some(p) = pipelines.get(&key) {
            return p.clone();
        }
        let module = self.module(device, kernel.shader);
        let (group_layout, layout) = self.layout(device, kernel.reads, kernel.writes, kernel.io);
        let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(kernel.entry),
            layout: Some(&layout),
            module: &module,
            entry_point: Some(kernel.entry),
            compilation_options: wgpu::PipelineCompilationOptions { constants: kernel.constants, zero_initialize_workgroup_memory: false },
            cache: None,
        });
        pipelines.insert(key, (pipeline.clone(), group_layout.clone()));
        (pipeline, group_layout)
    }

    /// Number of pipelines created so far.
    pub(crate) fn len(&self) -> usize {
        self.pipelines.lock().expect("pipeline cache mutex poisoned").len()
    }

    fn module(&self, device: &wgpu::Device, shader: &'static Shader) -> wgpu::ShaderModule {
        let mut modules = self.modules.lock().expect("shader module cache mutex poisoned");
        modules
            .entry(shader.name)
            .or_insert_with(|| {
                device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(shader.name),
                    source: wgpu::ShaderSource::Wgsl(shader.source.into()),
                })
            })
            .clone()
    }

    fn layout(&self, device: &wgpu::Device, reads: u32, writes: u32, io: Io) -> (wgpu::BindGroupLayout, wgpu::PipelineLayout) {
        let mut layouts = self.layouts.lock().expect("layout cache mutex poisoned");
        layouts
            .entry((reads, writes, io))
            .or_insert_with(|| {
                let entry = |binding: u32, ty: wgpu::BindingType| wgpu::BindGroupLayoutEntry { binding, visibility: wgpu::ShaderStages::COMPUTE, ty, count: None };
                let buffer = |ty| wgpu::BindingType::Buffer { ty, has_dynamic_offset: false, min_binding_size: None };
                let texture = wgpu::BindingType::StorageTexture {
                    access: wgpu::StorageTextureAccess::ReadOnly,
                    format: wgpu::TextureFormat::Rgba32Float,
                    view_dimension: wgpu::TextureViewDimension::D2,
                };
                let read = |i: u32| match io {
                    Io::TexturesIn(n) if i < n => texture,
                    _ => buffer(wgpu::BufferBindingType::Storage { read_only: true }),
                };
                let write = match io {
                    Io::TexturesOut => wgpu::BindingType::StorageTexture {
                        access: wgpu::StorageTextureAccess::WriteOnly,
                        format: wgpu::TextureFormat::Rgba32Float,
                        view_dimension: wgpu::TextureViewDimension::D2,
                    },
                    Io::Buffers | Io::TexturesIn(_) => buffer(wgpu::BufferBindingType::Storage { read_only: false }),
                };
                let mut entries = vec![entry(0, buffer(wgpu::BufferBindingType::Uniform))];
                entries.extend((0..reads).map(|i| entry(1 + i, read(i))));
                entries.extend((0..writes).map(|i| entry(FIRST_OUTPUT_BINDING + i, write)));
                let group = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: None, entries: &entries });
                let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                    label: None,
                    bind_group_layouts: &[Some(&group)],
                    immediate_size: 0,
                });
                (group, layout)
            })
            .clone()
    }
}

#[cfg(test)]
mod tests {
    use super::{ALL, MATMUL_TEXTURE_SUBGROUP};

    /// Parses and validates every WGSL file with naga (no device), naming file and line on error;
    /// subgroup operations are allowed only in the shader that needs them.
    #[test]
    fn every_shader_parses_and_validates() {
        let mut failures = Vec::new();
        for shader in ALL {
            let module = match naga::front::wgsl::parse_str(shader.source) {
                Ok(m) => m,
                Err(e) => {
                    failures.push(format!("{}: {}", shader.name, e.emit_to_string_with_path(shader.source, shader.name)));
                    continue;
                }
            };
            let subgroups = std::ptr::eq(*shader, &MATMUL_TEXTURE_SUBGROUP);
            let capabilities = if subgroups { naga::valid::Capabilities::default() | naga::valid::Capabilities::SUBGROUP } else { naga::valid::Capabilities::default() };
            let mut validator = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), capabilities);
            if subgroups {
                validator.subgroup_stages(naga::valid::ShaderStages::COMPUTE).subgroup_operations(naga::valid::SubgroupOperationSet::all());
            }
            if let Err(e) = validator.validate(&module) {
                failures.push(format!("{}: {}", shader.name, e.emit_to_string_with_path(shader.source, shader.name)));
            }
        }
        assert!(failures.is_empty(), "invalid shaders:\n{}", failures.join("\n"));
    }
}
