//! The `Gpu` context: adapter choice, device and queue, and the shared state (pipeline cache,
//! buffer pool, pending command encoder) that every tensor and op goes through.

use super::pool::BufferPool;
use super::profile::{DispatchRecord, PendingRecord, Profile};
use super::recorder::Recorder;
use super::shaders::{Kernel, PipelineCache, FIRST_OUTPUT_BINDING};
use super::texture::TexturePool;
use anyhow::{bail, Context};
use std::sync::{Arc, Mutex, MutexGuard};

/// Environment variable holding a case-insensitive substring of the adapter name to use.
pub const ADAPTER_ENV: &str = "HOI_GPU_ADAPTER";

/// Which family of kernels suits the adapter: CPU rasterisers (lavapipe) want big per-invocation
/// register blocks and no workgroup memory; real GPUs want workgroup-memory tiling.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum KernelFlavor {
    /// Register-blocked kernels for CPU adapters.
    Cpu,
    /// Workgroup-tiled kernels for hardware GPUs.
    Gpu,
}

/// What `hoi-gpu info` prints: the adapter and the limits and features the engine relies on.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AdapterSummary {
    pub name: String,
    pub device_type: String,
    pub backend: String,
    pub driver: String,
    pub driver_info: String,
    pub kernel_flavor: String,
    pub max_storage_buffer_binding_size: u64,
    pub max_buffer_size: u64,
    pub max_storage_buffers_per_shader_stage: u32,
    pub max_compute_workgroups_per_dimension: u32,
    pub max_compute_invocations_per_workgroup: u32,
    pub max_compute_workgroup_storage_size: u32,
    pub min_uniform_buffer_offset_alignment: u32,
    pub features: Vec<String>,
}

/// Handle to the GPU context; cheap to clone (all clones share one device).
#[derive(Clone)]
pub struct Gpu {
    pub(crate) inner: Arc<GpuInner>,
}

pub(crate) struct GpuInner {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) info: wgpu::AdapterInfo,
    pub(crate) limits: wgpu::Limits,
    pub(crate) flavor: KernelFlavor,
    /// A CPU adapter whose subgroups have at least 8 lanes (lavapipe's have 8), opened with
    /// subgroup operations: the texture matmul broadcasts A's texels instead of loading them in
    /// every lane.
    pub(crate) subgroup_broadcast: bool,
    pub(crate) pipelines: PipelineCache,
    pub(crate) pool: Arc<Mutex<BufferPool>>,
    pub(crate) textures: Arc<Mutex<TexturePool>>,
    pub(crate) recorder: Mutex<Recorder>,
    /// Open while `hoi-gpu bench profile` times dispatches one by one.
    pub(crate) profile: Mutex<Option<Profile>>,
}

impl Gpu {
    /// Opens the adapter named by `HOI_GPU_ADAPTER`, else the best hardware adapter, else the
    /// CPU fallback (lavapipe).
    pub fn new() -> anyhow::Result<Gpu> {
        let wanted = std::env::var(ADAPTER_ENV).ok().filter(|s| !s.trim().is_empty());
        Gpu::with_adapter(wanted.as_deref())
    }

    /// Like [`Gpu::new`] but with the adapter-name substring given explicitly (None: automatic).
    pub fn with_adapter(name_substring: Option<&str>) -> anyhow::Result<Gpu> {
        let adapter = choose_adapter(enumerate(), name_substring)?;
        let info = adapter.get_info();
        let limits = wanted_limits(&adapter.limits());
        let flavor = match info.device_type {
            wgpu::DeviceType::Cpu | wgpu::DeviceType::Other => KernelFlavor::Cpu,
            _ => KernelFlavor::Gpu,
        };
        let subgroup_broadcast = flavor == KernelFlavor::Cpu && adapter.features().contains(wgpu::Features::SUBGROUP) && info.subgroup_min_size >= 8;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("hoi-gpu"),
            required_features: if subgroup_broadcast { wgpu::Features::SUBGROUP } else { wgpu::Features::empty() },
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .with_context(|| format!("cannot open a device on adapter {:?}", info.name))?;
        let recorder = Recorder::new(limits.min_uniform_buffer_offset_alignment as u64);
        Ok(Gpu {
            inner: Arc::new(GpuInner {
                device,
                queue,
                info,
                limits,
                flavor,
                subgroup_broadcast,
                pipelines: PipelineCache::default(),
                pool: Arc::new(Mutex::new(BufferPool::default())),
                textures: Arc::new(Mutex::new(TexturePool::default())),
                recorder: Mutex::new(recorder),
                profile: Mutex::new(None),
            }),
        })
    }

    /// The kernel family chosen for this adapter.
    pub fn flavor(&self) -> KernelFlavor {
        self.inner.flavor
    }

    /// Whether the texture matmul can hand A's texels between lanes with subgroup broadcasts
    /// ([`crate::gpu::ops::matmul::MatmulKernel::TextureSubgroup`]).
    pub fn subgroup_broadcast(&self) -> bool {
        self.inner.subgroup_broadcast
    }

    /// wgpu's description of the adapter in use.
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.inner.info
    }

    /// The device limits the engine runs under.
    pub fn limits(&self) -> &wgpu::Limits {
        &self.inner.limits
    }

    /// Adapter, limits and features, for `hoi-gpu info`.
    pub fn summary(&self) -> AdapterSummary {
        let i = &self.inner.info;
        let l = &self.inner.limits;
        AdapterSummary {
            name: i.name.clone(),
            device_type: format!("{:?}", i.device_type),
            backend: format!("{:?}", i.backend),
            driver: i.driver.clone(),
            driver_info: i.driver_info.clone(),
            kernel_flavor: format!("{:?}", self.inner.flavor),
            max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
            max_buffer_size: l.max_buffer_size,
            max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
            max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
            max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
            max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
            min_uniform_buffer_offset_alignment: l.min_uniform_buffer_offset_alignment,
            features: self.inner.device.features().iter_names().map(|(n, _)| n.to_string()).collect(),
        }
    }

    /// Submits every op recorded so far (one command buffer); does not wait.
    pub fn submit(&self) {
        self.recorder().submit(&self.inner.queue);
    }

    /// Submits pending work and blocks until the device has finished it.
    pub fn sync(&self) -> anyhow::Result<()> {
        self.submit();
        self.wait()
    }

    /// Number of buffers currently idle in the pool and their total bytes (for tests and logs).
    pub fn pool_stats(&self) -> (usize, u64) {
        self.pool().stats()
    }

    /// Number of compute pipelines created so far (each costs ~0.15 s on lavapipe).
    pub fn pipelines_created(&self) -> usize {
        self.inner.pipelines.len()
    }

    /// Frees every idle pooled buffer and texture (e.g. between training and sampling phases).
    pub fn trim_pool(&self) {
        self.pool().clear();
        self.recorder().operand_textures.clear();
        self.textures().clear();
    }

    pub(crate) fn wait(&self) -> anyhow::Result<()> {
        self.inner
            .device
            .poll(wgpu::PollType::Wait { submission_index: None, timeout: None })
            .map(|_| ())
            .context("waiting for the GPU failed (device lost?)")
    }

    /// Records one dispatch of `kernel` with `params` (a Pod struct matching the shader's uniform,
    /// padded to 16 bytes) bound at binding 0, `reads` (read-only storage) at bindings 1.. and
    /// `writes` (read-write storage) at bindings 8...
    pub(crate) fn launch<P: bytemuck::Pod>(&self, kernel: &Kernel, params: &P, reads: &[&wgpu::Buffer], writes: &[&wgpu::Buffer], workgroups: [u32; 3]) {
        self.launch_counted(kernel, params, reads, writes, workgroups, None);
    }

    /// [`Gpu::launch`] for an op that knows its floating-point operation count (for profiles).
    pub(crate) fn launch_counted<P: bytemuck::Pod>(
        &self,
        kernel: &Kernel,
        params: &P,
        reads: &[&wgpu::Buffer],
        writes: &[&wgpu::Buffer],
        workgroups: [u32; 3],
        flops: Option<f64>,
    ) {
        let bytes = reads.iter().chain(writes).map(|b| b.size()).sum();
        let reads: Vec<_> = reads.iter().map(|b| b.as_entire_binding()).collect();
        let writes: Vec<_> = writes.iter().map(|b| b.as_entire_binding()).collect();
        self.launch_bound(kernel, params, &reads, &writes, workgroups, Cost { flops, bytes });
    }

    /// Records one dispatch with any bindings (buffers or texture views, as `kernel.io` says);
    /// `cost` is what a profile reports for it.
    pub(crate) fn launch_bound<P: bytemuck::Pod>(
        &self,
        kernel: &Kernel,
        params: &P,
        reads: &[wgpu::BindingResource],
        writes: &[wgpu::BindingResource],
        workgroups: [u32; 3],
        cost: Cost,
    ) {
        debug_assert!(reads.len() < FIRST_OUTPUT_BINDING as usize, "at most 7 inputs per kernel");
        assert_eq!(reads.len(), kernel.reads as usize, "{}: wrong number of inputs", kernel.entry);
        assert_eq!(writes.len(), kernel.writes as usize, "{}: wrong number of outputs", kernel.entry);
        if workgroups.contains(&0) {
            return;
        }
        let max = self.inner.limits.max_compute_workgroups_per_dimension;
        assert!(workgroups.iter().all(|&g| g <= max), "{}: dispatch {workgroups:?} exceeds {max} per dimension", kernel.entry);
        let device = &self.inner.device;
        let (pipeline, layout) = self.inner.pipelines.get(device, kernel);
        let params = bytemuck::bytes_of(params);
        self.record_work(kernel.entry, params, workgroups, cost, |r| r.dispatch(device, &pipeline, &layout, params, reads, writes, workgroups));
    }

    /// Records work with `record`; while a profile is open, first flushes earlier work untimed,
    /// then submits this work alone and adds its wall time to the profile as `name`.
    pub(crate) fn record_work(&self, name: &'static str, params: &[u8], workgroups: [u32; 3], cost: Cost, record: impl FnOnce(&mut Recorder)) {
        if self.profile().is_none() {
            record(&mut self.recorder());
            return;
        }
        self.sync().expect("the device failed while profiling");
        let pending = PendingRecord::new(name, params, workgroups, cost.bytes, cost.flops);
        record(&mut self.recorder());
        self.sync().expect("the device failed while profiling");
        let finished = pending.finish();
        if let Some(p) = self.profile().as_mut() {
            p.records.push(finished);
        }
    }

    /// Starts timing every dispatch one by one (slow: each is submitted and waited for alone).
    pub fn start_profile(&self) -> anyhow::Result<()> {
        self.sync()?;
        *self.profile() = Some(Profile::default());
        Ok(())
    }

    /// Ends the profile; the dispatches timed since [`Gpu::start_profile`] (none if none is open).
    pub fn finish_profile(&self) -> anyhow::Result<Vec<DispatchRecord>> {
        self.sync()?;
        Ok(self.profile().take().map(|p| p.records).unwrap_or_default())
    }

    fn profile(&self) -> MutexGuard<'_, Option<Profile>> {
        self.inner.profile.lock().expect("GPU profile mutex poisoned by an earlier panic")
    }

    /// Workgroup counts for `threads` invocations in groups of `group_size`, split over x and y
    /// when x alone would exceed the per-dimension limit. Shaders rebuild the linear index as
    /// `gid.x + gid.y * num_workgroups.x * group_size`.
    pub(crate) fn groups_1d(&self, threads: usize, group_size: u32) -> [u32; 3] {
        let groups = (threads as u64).div_ceil(group_size as u64);
        let max = self.inner.limits.max_compute_workgroups_per_dimension as u64;
        if groups <= max {
            [groups as u32, 1, 1]
        } else {
            [max as u32, groups.div_ceil(max) as u32, 1]
        }
    }

    /// (dispatches recorded, submits made) since the context was created.
    pub fn counters(&self) -> (u64, u64) {
        self.recorder().counters()
    }

    pub(crate) fn recorder(&self) -> MutexGuard<'_, Recorder> {
        self.inner.recorder.lock().expect("GPU recorder mutex poisoned by an earlier panic")
    }

    pub(crate) fn textures(&self) -> MutexGuard<'_, TexturePool> {
        self.inner.textures.lock().expect("GPU texture pool mutex poisoned by an earlier panic")
    }

    pub(crate) fn pool(&self) -> MutexGuard<'_, BufferPool> {
        self.inner.pool.lock().expect("GPU buffer pool mutex poisoned by an earlier panic")
    }
}

/// What a profile records of a dispatch: its floating-point operations, where the op knows them,
/// and the bytes of the resources it binds.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Cost {
    pub(crate) flops: Option<f64>,
    pub(crate) bytes: u64,
}

/// Limits we ask for: everything the adapter offers (big batches need big storage bindings).
fn wanted_limits(adapter: &wgpu::Limits) -> wgpu::Limits {
    adapter.clone()
}

/// Adapters of the primary backends (Vulkan, Metal, DX12); the GL backend only when those
/// offer none (probing GL without a display prints EGL noise and is slower).
fn enumerate() -> Vec<wgpu::Adapter> {
    let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle());
    let primary = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::PRIMARY));
    if !primary.is_empty() {
        return primary;
    }
    pollster::block_on(instance.enumerate_adapters(wgpu::Backends::SECONDARY))
}

/// Every adapter the engine would choose from, as "name (type, backend)" lines.
pub fn list_adapters() -> Vec<String> {
    enumerate().iter().map(describe).collect()
}

fn describe(a: &wgpu::Adapter) -> String {
    let i = a.get_info();
    format!("{} ({:?}, {:?})", i.name, i.device_type, i.backend)
}

/// Ranking of device types when no name is given: discrete > integrated > virtual > CPU.
fn type_rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 4,
        wgpu::DeviceType::IntegratedGpu => 3,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 1,
        wgpu::DeviceType::Other => 0,
    }
}

/// Ranking of backends for the same device: Vulkan first (best compute support on Linux).
fn backend_rank(b: wgpu::Backend) -> u8 {
    match b {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 2,
        wgpu::Backend::Gl => 1,
        _ => 0,
    }
}

fn choose_adapter(adapters: Vec<wgpu::Adapter>, name_substring: Option<&str>) -> anyhow::Result<wgpu::Adapter> {
    let found: Vec<String> = adapters.iter().map(describe).collect();
    let install_hint = "on Debian/Ubuntu install the software Vulkan driver (lavapipe) with \
                        `apt-get install mesa-vulkan-drivers`, or install your GPU's Vulkan driver";
    if adapters.is_empty() {
        bail!("no GPU adapter found (wgpu saw no Vulkan/Metal/DX12/GL device); {install_hint}");
    }
    let compute_capable = |a: &wgpu::Adapter| a.get_downlevel_capabilities().flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS);
    let chosen = match name_substring {
        Some(want) => {
            let want_lc = want.to_lowercase();
            adapters.into_iter().filter(|a| a.get_info().name.to_lowercase().contains(&want_lc)).max_by_key(|a| backend_rank(a.get_info().backend))
                .with_context(|| format!("adapter name {want:?} (from --adapter or {ADAPTER_ENV}) matches no adapter; found: {}", found.join("; ")))?
        }
        None => adapters
            .into_iter()
            .filter(compute_capable)
            .max_by_key(|a| {
                let i = a.get_info();
                (type_rank(i.device_type), backend_rank(i.backend))
            })
            .with_context(|| format!("no adapter with compute shaders; found: {}; {install_hint}", found.join("; ")))?,
    };
    if !compute_capable(&chosen) {
        bail!("adapter {:?} has no compute shader support; found: {}", chosen.get_info().name, found.join("; "));
    }
    Ok(chosen)
}
