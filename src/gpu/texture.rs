//! Scratch rgba32float textures: the matmul's operands repacked for `textureLoad`, which
//! lavapipe vectorises where it loads storage buffers one lane and one component at a time, and
//! flat copies of tensors for the optimiser and element-wise kernels of CPU adapters.
//! They come from a pool keyed by size (the DiT's shapes repeat every step) and go back to it
//! when dropped; reuse by a later op in the same encoder is safe (queue order, as for buffers).
//! llvmpipe compiles a separate variant of a shader for every combination of its textures' sizes
//! being powers of two or not (~2.5 s each for the matmul), so no texture is allocated with a
//! power-of-two side: it is made one texel larger, and the extra texels are never read.
//!
//! A buffer's texture is kept ([`OperandTextures`]) until the buffer is next written, so an
//! operand read by several products (a weight in the forward and the backward, or in every step
//! of a rollout or a sampling loop; a minibatch read by two networks) is copied once.

use super::device::{Cost, Gpu, KernelFlavor};
use super::shaders::{Io, Kernel, MATMUL_PACK};
use super::tensor::Tensor;
use std::collections::HashMap;
use std::sync::{Arc, Mutex, Weak};

/// Writes a row-major matrix into a zero-padded texture (`matmul_pack.wgsl`), for rows copies
/// cannot take (a partial last texel, zero rows to add) or narrow ones.
const PACK: Kernel = Kernel { shader: &MATMUL_PACK, entry: "matmul_pack", reads: 1, writes: 1, constants: &[], io: Io::TexturesOut };

/// Narrowest rows (floats) copied into a texture rather than packed by a kernel.
const MIN_COPIED_COLS: usize = 64;

/// Idle textures kept per size; more are released.
const MAX_IDLE_PER_SIZE: usize = 8;

/// Idle scratch textures by (width, height) in texels.
#[derive(Default)]
pub(crate) struct TexturePool {
    idle: HashMap<(u32, u32), Vec<(wgpu::Texture, wgpu::TextureView)>>,
}

impl TexturePool {
    pub(crate) fn clear(&mut self) {
        self.idle.clear();
    }
}

/// A pooled `width` x `height` rgba32float texture a compute kernel writes (as a storage texture)
/// and another reads (with `textureLoad`). It holds its pool weakly: the recorder's
/// [`OperandTextures`] keep textures, and the context owns the recorder.
pub(crate) struct ScratchTexture {
    pool: Weak<Mutex<TexturePool>>,
    size: (u32, u32),
    texture: Option<(wgpu::Texture, wgpu::TextureView)>,
}

impl ScratchTexture {
    /// A texture holding at least `width` x `height` texels (see the module note on the size).
    pub(crate) fn new(gpu: &Gpu, width: u32, height: u32) -> ScratchTexture {
        let size = (width, height);
        let pooled = gpu.textures().idle.get_mut(&size).and_then(Vec::pop);
        let texture = pooled.unwrap_or_else(|| {
            let texture = gpu.inner.device.create_texture(&wgpu::TextureDescriptor {
                label: Some("hoi-gpu scratch texture"),
                size: wgpu::Extent3d { width: not_power_of_two(width), height: not_power_of_two(height), depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format: wgpu::TextureFormat::Rgba32Float,
                usage: wgpu::TextureUsages::STORAGE_BINDING | wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                view_formats: &[],
            });
            let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
            (texture, view)
        });
        ScratchTexture { pool: Arc::downgrade(&gpu.inner.textures), size, texture: Some(texture) }
    }

    pub(crate) fn view(&self) -> &wgpu::TextureView {
        &self.texture.as_ref().expect("a scratch texture holds its texture until dropped").1
    }

    /// The texture as a kernel input.
    pub(crate) fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::TextureView(self.view())
    }

    /// Records the copy of `buffer`, whose rows of 4 · width floats are exactly the texture's
    /// rows, into the texture's `width` x `height` texels: memcpys, where a packing kernel
    /// moves 0.1-1 GB/s on lavapipe. Rows of a multiple of 256 bytes (width a multiple of 16
    /// texels) go in one copy; others, which wgpu cannot stride over, in a copy per row.
    pub(crate) fn copy_from(&self, gpu: &Gpu, buffer: &wgpu::Buffer) {
        let (width, height) = self.size;
        debug_assert!(buffer.size() >= self.bytes(), "copy_from needs a large enough buffer");
        let texture = &self.texture.as_ref().expect("a scratch texture holds its texture until dropped").0;
        let size = wgpu::Extent3d { width, height, depth_or_array_layers: 1 };
        let device = &gpu.inner.device;
        let cost = Cost { flops: None, bytes: 2 * self.bytes() };
        gpu.record_work("copy_to_texture", bytemuck::cast_slice(&[width, height]), [0; 3], cost, |r| {
            if width % 16 == 0 {
                r.copy_to_texture(device, buffer, rows_of(0, Some(16 * width)), texture, 0, size)
            } else {
                r.copy_rows_to_texture(device, buffer, 16 * width, height, texture)
            }
        });
    }

    /// Records the copy of the first `texels` texels of `buffer` (4 floats each; the buffer holds
    /// whole texels) into rows of the texture's `width` texels: the full rows in one copy, the
    /// last, shorter one in another.
    pub(crate) fn copy_flat_from(&self, gpu: &Gpu, buffer: &wgpu::Buffer, texels: u32) {
        let width = self.size.0;
        let (full_rows, rest) = (texels / width, texels % width);
        debug_assert!(buffer.size() >= 16 * texels as u64 && full_rows + (rest > 0) as u32 <= self.size.1, "copy_flat_from: buffer or texture too small");
        let texture = &self.texture.as_ref().expect("a scratch texture holds its texture until dropped").0;
        let device = &gpu.inner.device;
        let cost = Cost { flops: None, bytes: 32 * texels as u64 };
        gpu.record_work("copy_to_texture", bytemuck::cast_slice(&[width, full_rows]), [0; 3], cost, |r| {
            if full_rows > 0 {
                let size = wgpu::Extent3d { width, height: full_rows, depth_or_array_layers: 1 };
                r.copy_to_texture(device, buffer, rows_of(0, (full_rows > 1).then_some(16 * width)), texture, 0, size);
            }
            if rest > 0 {
                let size = wgpu::Extent3d { width: rest, height: 1, depth_or_array_layers: 1 };
                r.copy_to_texture(device, buffer, rows_of(16 * (full_rows * width) as u64, None), texture, full_rows, size);
            }
        });
    }

    /// Bytes of its `width` x `height` texels (16 each), for profiles.
    pub(crate) fn bytes(&self) -> u64 {
        16 * self.size.0 as u64 * self.size.1 as u64
    }
}

impl Drop for ScratchTexture {
    fn drop(&mut self) {
        let (Some(texture), Some(pool)) = (self.texture.take(), self.pool.upgrade()) else { return };
        // A poisoned pool only loses this texture.
        let Ok(mut pool) = pool.lock() else { return };
        let idle = pool.idle.entry(self.size).or_default();
        if idle.len() < MAX_IDLE_PER_SIZE {
            idle.push(texture);
        }
    }
}

/// How a buffer's values sit in an operand texture: `rows` x `cols` row-major values in
/// `tex_rows` (>= rows) rows of ceil(cols / 4) texels, zero past the matrix.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct OperandLayout {
    pub rows: usize,
    pub cols: usize,
    pub tex_rows: usize,
}

/// Most bytes of textures kept; past it every kept texture is let go (they are rebuilt on use).
/// A kept entry also keeps its buffer alive, so this bounds about twice as many bytes.
const MAX_KEPT_BYTES: u64 = 1 << 30;

/// Operand textures made from buffers, kept until the buffer is written again. The recorder
/// owns it and drops a buffer's textures whenever it records a write to that buffer (a dispatch
/// binding it for writing, a copy into it, a clear), so a kept texture always holds what the
/// buffer holds at that point of the queue.
#[derive(Default)]
pub(crate) struct OperandTextures {
    by_buffer: HashMap<wgpu::Buffer, Vec<(OperandLayout, Arc<ScratchTexture>)>>,
    bytes: u64,
}

impl OperandTextures {
    /// The texture kept for `buffer` in `layout`, if any.
    pub(crate) fn get(&self, buffer: &wgpu::Buffer, layout: OperandLayout) -> Option<Arc<ScratchTexture>> {
        self.by_buffer.get(buffer)?.iter().find(|(l, _)| *l == layout).map(|(_, t)| t.clone())
    }

    /// Keeps `texture`, whose copy or pack of `buffer` has just been recorded.
    pub(crate) fn keep(&mut self, buffer: &wgpu::Buffer, layout: OperandLayout, texture: Arc<ScratchTexture>) {
        if self.bytes + texture.bytes() > MAX_KEPT_BYTES {
            self.clear();
        }
        self.bytes += texture.bytes();
        self.by_buffer.entry(buffer.clone()).or_default().push((layout, texture));
    }

    /// `buffer` is about to be written: its textures no longer hold its values.
    pub(crate) fn written(&mut self, buffer: &wgpu::Buffer) {
        if let Some(kept) = self.by_buffer.remove(buffer) {
            self.bytes -= kept.iter().map(|(_, t)| t.bytes()).sum::<u64>();
        }
    }

    pub(crate) fn clear(&mut self) {
        self.by_buffer.clear();
        self.bytes = 0;
    }
}

/// A buffer's texel rows for a copy: from byte `offset`, `bytes_per_row` apart.
fn rows_of(offset: u64, bytes_per_row: Option<u32>) -> wgpu::TexelCopyBufferLayout {
    wgpu::TexelCopyBufferLayout { offset, bytes_per_row, rows_per_image: None }
}

/// `n`, or the next integer above it that is not a power of two.
fn not_power_of_two(n: u32) -> u32 {
    let mut n = n;
    while n.is_power_of_two() {
        n += 1;
    }
    n
}

/// Texels per row of a flat texture: 16 KiB rows, so all full rows go in one copy.
pub(crate) const FLAT_TEXELS_PER_ROW: u32 = 1024;

/// Smallest tensor the flat-texture kernels take: below it the copies cost more than the buffer
/// kernels' slower loads.
pub(crate) const MIN_FLAT_TEXTURE_ELEMENTS: usize = 16384;

/// Flat textures of all of `tensors` when the kernels of `flavor` read textures (CPU adapters,
/// tensors of at least [`MIN_FLAT_TEXTURE_ELEMENTS`] that fit one); None: read the buffers.
pub(crate) fn flat_textures_for(gpu: &Gpu, flavor: KernelFlavor, tensors: &[&Tensor]) -> Option<Vec<ScratchTexture>> {
    flat_textures_of_at_least(gpu, flavor, tensors, MIN_FLAT_TEXTURE_ELEMENTS)
}

/// [`flat_textures_for`] with another smallest size, for kernels whose texture variant gains
/// more than faster loads.
pub(crate) fn flat_textures_of_at_least(gpu: &Gpu, flavor: KernelFlavor, tensors: &[&Tensor], min_elements: usize) -> Option<Vec<ScratchTexture>> {
    if flavor != KernelFlavor::Cpu || tensors.iter().any(|t| t.numel() < min_elements) {
        return None;
    }
    tensors.iter().map(|t| flat_texture(gpu, t)).collect()
}

/// `x`'s values in a new flat texture, texel q holding elements 4q .. 4q + 3 at
/// (q % [`FLAT_TEXELS_PER_ROW`], q / [`FLAT_TEXELS_PER_ROW`]) and the last texel's elements past
/// the tensor whatever its buffer holds there; None when the adapter's textures are too small
/// (or the buffer does not end on a whole texel).
/// Not kept: the optimiser rewrites the tensors it reads, and an element-wise op's inputs are
/// mostly read once.
fn flat_texture(gpu: &Gpu, x: &Tensor) -> Option<ScratchTexture> {
    let texels = x.numel().div_ceil(4).max(1) as u32;
    let (width, height) = (texels.min(FLAT_TEXELS_PER_ROW), texels.div_ceil(FLAT_TEXELS_PER_ROW));
    let max_side = gpu.limits().max_texture_dimension_2d;
    if not_power_of_two(width) > max_side || not_power_of_two(height) > max_side || x.buffer().size() < 16 * texels as u64 {
        return None;
    }
    let texture = ScratchTexture::new(gpu, width, height);
    texture.copy_flat_from(gpu, x.buffer(), texels);
    Some(texture)
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct PackParams {
    rows: u32,
    cols: u32,
    tex_rows: u32,
    tex_cols4: u32,
}

/// The row-major `rows` x `cols` matrix `x` in a texture of `tex_rows` (>= rows) rows of
/// ceil(cols / 4) texels, zero past the matrix: the one kept since `x`'s buffer was last
/// written, else a new one (then kept).
pub(crate) fn stored_texture(gpu: &Gpu, x: &Tensor, (rows, cols): (usize, usize), tex_rows: usize) -> Arc<ScratchTexture> {
    let layout = OperandLayout { rows, cols, tex_rows };
    if let Some(kept) = gpu.recorder().operand_textures.get(x.buffer(), layout) {
        return kept;
    }
    let tex_cols4 = cols.div_ceil(4);
    let texture = Arc::new(ScratchTexture::new(gpu, tex_cols4 as u32, tex_rows as u32));
    // Whole texels per row and no padding rows: the tensor is the texture. Rows of fewer than
    // 64 floats are packed, where a copy per row would cost more than the kernel.
    if cols % 4 == 0 && cols >= MIN_COPIED_COLS && tex_rows == rows {
        texture.copy_from(gpu, x.buffer());
    } else {
        let params = PackParams { rows: rows as u32, cols: cols as u32, tex_rows: tex_rows as u32, tex_cols4: tex_cols4 as u32 };
        let groups = [tex_cols4.div_ceil(64) as u32, tex_rows as u32, 1];
        let cost = Cost { flops: None, bytes: x.buffer().size() + texture.bytes() };
        gpu.launch_bound(&PACK, &params, &[x.buffer().as_entire_binding()], &[wgpu::BindingResource::TextureView(texture.view())], groups, cost);
    }
    gpu.recorder().operand_textures.keep(x.buffer(), layout, texture.clone());
    texture
}

#[cfg(test)]
mod tests {
    use super::not_power_of_two;

    #[test]
    fn scratch_texture_sides_are_never_powers_of_two() {
        assert_eq!(not_power_of_two(1), 3);
        assert_eq!(not_power_of_two(2), 3);
        assert_eq!(not_power_of_two(128), 129);
        assert_eq!(not_power_of_two(200), 200);
        assert_eq!(not_power_of_two(800), 800);
    }
}
