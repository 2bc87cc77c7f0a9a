//! Optimisers as GPU kernels: AdamW (bias correction, decoupled weight decay as in PyTorch),
//! global-norm gradient clipping fused into the AdamW step (the clip factor stays on the GPU),
//! and an exponential moving average of weights. On CPU adapters the kernels read their tensors
//! from flat textures (`optim_texture.wgsl`), which lavapipe loads about twice as fast as
//! storage buffers; on GPUs from the buffers (`optim.wgsl`). Both compute the same values.

use super::device::{Cost, Gpu, KernelFlavor};
use super::host::HostTensor;
use super::shaders::{Io, Kernel, OPTIM, OPTIM_TEXTURE};
use super::tensor::Tensor;
use super::texture::{flat_textures_for, ScratchTexture, FLAT_TEXELS_PER_ROW};
use anyhow::{ensure, Context};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    slot: u32,
    use_clip: u32,
    texels_per_row: u32,
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    decay: f32,
    bias_corr1: f32,
    bias_corr2: f32,
    max_norm: f32,
}

const SUM_SQUARES: Kernel = Kernel::new(&OPTIM, "sum_squares", 1, 1);
const CLIP_FACTOR: Kernel = Kernel::new(&OPTIM, "clip_factor", 1, 1);
const ADAMW: Kernel = Kernel::new(&OPTIM, "adamw", 2, 3);
const EMA: Kernel = Kernel::new(&OPTIM, "ema", 1, 1);
const SUM_SQUARES_TEXTURE: Kernel = Kernel { shader: &OPTIM_TEXTURE, entry: "sum_squares", reads: 1, writes: 1, constants: &[], io: Io::TexturesIn(1) };
const ADAMW_TEXTURE: Kernel = Kernel { shader: &OPTIM_TEXTURE, entry: "adamw", reads: 5, writes: 3, constants: &[], io: Io::TexturesIn(4) };
const EMA_TEXTURE: Kernel = Kernel { shader: &OPTIM_TEXTURE, entry: "ema", reads: 2, writes: 1, constants: &[], io: Io::TexturesIn(2) };
/// Texels one workgroup of the texture `sum_squares` adds up (256 invocations, 16 texels each).
const SUM_TEXELS_PER_WORKGROUP: usize = 256 * 16;

/// AdamW hyper-parameters (PyTorch defaults except the learning rate).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamWConfig {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
}

impl Default for AdamWConfig {
    fn default() -> Self {
        AdamWConfig { lr: 1e-3, beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 1e-2 }
    }
}

/// `[global norm, clip factor]` of a set of gradients, computed on the GPU:
/// factor = min(1, max_norm / (norm + 1e-6)).
pub fn grad_norm_clip(grads: &[&Tensor], max_norm: f32) -> anyhow::Result<Tensor> {
    let first = grads.first().context("gradient clipping of an empty gradient list")?;
    grad_norm_clip_for(grads, &flat_textures(first.gpu(), first.gpu().flavor(), grads), max_norm)
}

/// Each tensor's flat texture where the kernels of `flavor` read one (see [`flat_textures_for`]).
fn flat_textures(gpu: &Gpu, flavor: KernelFlavor, tensors: &[&Tensor]) -> Vec<Option<ScratchTexture>> {
    tensors.iter().map(|t| flat_textures_for(gpu, flavor, &[t]).and_then(|mut one| one.pop())).collect()
}

/// [`grad_norm_clip`] reading each gradient from its texture where it has one: per tensor one
/// partial sum of squares per workgroup (from a texture) or a single one (from a buffer).
fn grad_norm_clip_for(grads: &[&Tensor], textures: &[Option<ScratchTexture>], max_norm: f32) -> anyhow::Result<Tensor> {
    let first = grads.first().context("gradient clipping of an empty gradient list")?;
    let gpu = first.gpu();
    let slots: Vec<usize> = grads.iter().zip(textures).map(|(g, t)| if t.is_some() { g.numel().div_ceil(4).div_ceil(SUM_TEXELS_PER_WORKGROUP).max(1) } else { 1 }).collect();
    let sums = Tensor::uninit(gpu, &[slots.iter().sum()])?;
    let mut slot = 0;
    for ((g, texture), n_slots) in grads.iter().zip(textures).zip(&slots) {
        let p = Params { n: g.numel() as u32, slot: slot as u32, texels_per_row: FLAT_TEXELS_PER_ROW, ..bytemuck::Zeroable::zeroed() };
        match texture {
            Some(t) => {
                let cost = Cost { flops: None, bytes: t.bytes() };
                gpu.launch_bound(&SUM_SQUARES_TEXTURE, &p, &[t.binding()], &[sums.buffer().as_entire_binding()], [*n_slots as u32, 1, 1], cost);
            }
            None => gpu.launch(&SUM_SQUARES, &p, &[g.buffer()], &[sums.buffer()], [1, 1, 1]),
        }
        slot += n_slots;
    }
    let out = Tensor::uninit(gpu, &[2])?;
    let p = Params { n: slot as u32, max_norm, ..bytemuck::Zeroable::zeroed() };
    gpu.launch(&CLIP_FACTOR, &p, &[sums.buffer()], &[out.buffer()], [1, 1, 1]);
    Ok(out)
}

/// AdamW state for a fixed list of parameter tensors (updated in place).
pub struct AdamW {
    pub config: AdamWConfig,
    step: u64,
    moments: Vec<(Tensor, Tensor)>,
    decays: Vec<bool>,
    flavor: KernelFlavor,
}

impl AdamW {
    /// Zero moments for `params`; every parameter gets weight decay unless excluded.
    pub fn new(config: AdamWConfig, params: &[&Tensor]) -> anyhow::Result<AdamW> {
        let moments = params
            .iter()
            .map(|p| Ok((Tensor::zeros(p.gpu(), p.shape())?, Tensor::zeros(p.gpu(), p.shape())?)))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let flavor = params.first().map_or(KernelFlavor::Gpu, |p| p.gpu().flavor());
        Ok(AdamW { config, step: 0, moments, decays: vec![true; params.len()], flavor })
    }

    /// Uses the kernels of adapter family `flavor` (tests run both on any adapter; the default is
    /// the parameters' adapter's).
    pub fn with_kernel_flavor(mut self, flavor: KernelFlavor) -> AdamW {
        self.flavor = flavor;
        self
    }

    /// Turns weight decay off for parameter `index` (biases, norm gains, embeddings).
    pub fn exclude_from_weight_decay(&mut self, index: usize) {
        if let Some(d) = self.decays.get_mut(index) {
            *d = false;
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One update. With `max_grad_norm`, gradients are first scaled so their global norm is at
    /// most that; returns `[norm, clip factor]` (on the GPU: read it only when logging).
    pub fn step(&mut self, params: &[&Tensor], grads: &[&Tensor], max_grad_norm: Option<f32>) -> anyhow::Result<Option<Tensor>> {
        ensure!(params.len() == self.moments.len() && grads.len() == params.len(),
            "AdamW was built for {} parameters, got {} parameters and {} gradients", self.moments.len(), params.len(), grads.len());
        for (i, ((p, g), (m, _))) in params.iter().zip(grads).zip(&self.moments).enumerate() {
            ensure!(p.shape() == g.shape() && p.shape() == m.shape(), "AdamW parameter {i}: parameter {:?}, gradient {:?}, state {:?} differ", p.shape(), g.shape(), m.shape());
        }
        let grad_textures = match params.first() {
            Some(first) => flat_textures(first.gpu(), self.flavor, grads),
            None => Vec::new(),
        };
        let clip = max_grad_norm.map(|max| grad_norm_clip_for(grads, &grad_textures, max)).transpose()?;
        self.step += 1;
        let c = self.config;
        let t = self.step as i32;
        for ((((p, g), (m, v)), &decays), g_texture) in params.iter().zip(grads).zip(&self.moments).zip(&self.decays).zip(&grad_textures) {
            let wd = if decays { c.weight_decay } else { 0.0 };
            let params = Params {
                n: p.numel() as u32,
                slot: 0,
                use_clip: clip.is_some() as u32,
                texels_per_row: FLAT_TEXELS_PER_ROW,
                lr: c.lr,
                beta1: c.beta1,
                beta2: c.beta2,
                eps: c.eps,
                decay: 1.0 - c.lr * wd,
                bias_corr1: 1.0 - (c.beta1 as f64).powi(t) as f32,
                bias_corr2: 1.0 - (c.beta2 as f64).powi(t) as f32,
                max_norm: 0.0,
            };
            let clip_buf = clip.as_ref().map(Tensor::buffer).unwrap_or(g.buffer());
            let writes = [p.buffer(), m.buffer(), v.buffer()];
            let gpu = p.gpu();
            let textures = g_texture.as_ref().and_then(|g| Some((g, flat_textures_for(gpu, self.flavor, &[p, m, v])?)));
            match textures {
                Some((g, pmv)) => {
                    let reads = [g.binding(), pmv[0].binding(), pmv[1].binding(), pmv[2].binding(), clip_buf.as_entire_binding()];
                    let cost = Cost { flops: None, bytes: 4 * g.bytes() + writes.iter().map(|b| b.size()).sum::<u64>() };
                    gpu.launch_bound(&ADAMW_TEXTURE, &params, &reads, &writes.map(|b| b.as_entire_binding()), gpu.groups_1d(p.numel().div_ceil(4), 256), cost);
                }
                None => gpu.launch(&ADAMW, &params, &[g.buffer(), clip_buf], &writes, gpu.groups_1d(p.numel().div_ceil(4), 256)),
            }
        }
        Ok(clip)
    }

    /// The optimiser state for checkpoints: `(step, [(first moment, second moment)])`.
    pub fn state(&self) -> (u64, &[(Tensor, Tensor)]) {
        (self.step, &self.moments)
    }

    /// Restores the step count and moments (copied into the existing state tensors).
    pub fn load_state(&mut self, step: u64, moments: &[(Tensor, Tensor)]) -> anyhow::Result<()> {
        ensure!(moments.len() == self.moments.len(), "optimiser state has {} parameters, this optimiser {}", moments.len(), self.moments.len());
        for (i, ((m, v), (dm, dv))) in moments.iter().zip(&self.moments).enumerate() {
            ensure!(m.shape() == dm.shape() && v.shape() == dv.shape(), "optimiser state {i}: shape {:?} where {:?} is expected", m.shape(), dm.shape());
            dm.copy_from(m)?;
            dv.copy_from(v)?;
        }
        self.step = step;
        Ok(())
    }
}

/// `ema = decay · ema + (1 − decay) · param` in place, for each pair.
pub fn ema_update(ema: &[&Tensor], params: &[&Tensor], decay: f32) -> anyhow::Result<()> {
    let Some(first) = params.first() else { return Ok(()) };
    ema_update_for(ema, params, decay, first.gpu().flavor())
}

/// [`ema_update`] with the kernels of adapter family `flavor` (tests run both on any adapter).
pub fn ema_update_for(ema: &[&Tensor], params: &[&Tensor], decay: f32, flavor: KernelFlavor) -> anyhow::Result<()> {
    ensure!(ema.len() == params.len(), "EMA of {} tensors from {} parameters", ema.len(), params.len());
    for (e, p) in ema.iter().zip(params) {
        ensure!(e.shape() == p.shape(), "EMA tensor {:?} vs parameter {:?}", e.shape(), p.shape());
        let gpu = p.gpu();
        let params = Params { n: p.numel() as u32, decay, texels_per_row: FLAT_TEXELS_PER_ROW, ..bytemuck::Zeroable::zeroed() };
        match flat_textures_for(gpu, flavor, &[p, e]) {
            Some(pe) => {
                let cost = Cost { flops: None, bytes: pe[0].bytes() + pe[1].bytes() + e.buffer().size() };
                gpu.launch_bound(&EMA_TEXTURE, &params, &[pe[0].binding(), pe[1].binding()], &[e.buffer().as_entire_binding()], gpu.groups_1d(p.numel().div_ceil(4), 256), cost);
            }
            None => gpu.launch(&EMA, &params, &[p.buffer()], &[e.buffer()], gpu.groups_1d(p.numel(), 256)),
        }
    }
    Ok(())
}

/// CPU reference of one AdamW step on one tensor (f64 inside), `clip` = gradient scale factor.
/// (Public API used by other test suites: its argument list is kept as is.)
#[allow(clippy::too_many_arguments)]
pub fn adamw_step_cpu(c: &AdamWConfig, step: u64, p: &mut HostTensor, g: &HostTensor, m: &mut HostTensor, v: &mut HostTensor, clip: f32, decays: bool) {
    let t = step as i32;
    let (b1, b2) = (c.beta1 as f64, c.beta2 as f64);
    let (bc1, bc2) = (1.0 - b1.powi(t), 1.0 - b2.powi(t));
    let wd = if decays { c.weight_decay as f64 } else { 0.0 };
    for i in 0..p.data.len() {
        let gi = g.data[i] as f64 * clip as f64;
        let mi = b1 * m.data[i] as f64 + (1.0 - b1) * gi;
        let vi = b2 * v.data[i] as f64 + (1.0 - b2) * gi * gi;
        m.data[i] = mi as f32;
        v.data[i] = vi as f32;
        let update = (mi / bc1) / ((vi / bc2).sqrt() + c.eps as f64);
        p.data[i] = (p.data[i] as f64 * (1.0 - c.lr as f64 * wd) - c.lr as f64 * update) as f32;
    }
}

/// CPU reference of [`grad_norm_clip`]: (norm, factor).
pub fn grad_norm_clip_cpu(grads: &[&HostTensor], max_norm: f32) -> (f32, f32) {
    let total: f64 = grads.iter().flat_map(|g| g.data.iter()).map(|&x| x as f64 * x as f64).sum();
    let norm = total.sqrt();
    (norm as f32, (max_norm as f64 / (norm + 1e-6)).min(1.0) as f32)
}
