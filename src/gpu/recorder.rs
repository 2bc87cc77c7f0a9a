//! The pending command encoder: every op records a dispatch into one open compute pass; `submit`
//! closes it and sends one command buffer. Per-op parameters live in a uniform arena with a
//! distinct slot per op, uploaded with `write_buffer` just before the submit (write_buffer takes
//! effect before the encoder's commands, so no slot may be rewritten while commands are pending).

use super::shaders::FIRST_OUTPUT_BINDING;
use super::texture::OperandTextures;

/// Bytes per uniform arena chunk.
const ARENA_CHUNK_BYTES: u64 = 64 * 1024;

/// Uniform parameter slots for the ops of one submit.
struct ParamArena {
    align: u64,
    chunks: Vec<wgpu::Buffer>,
    staged: Vec<Vec<u8>>,
    used_chunks: usize,
}

impl ParamArena {
    /// Copies `bytes` into a fresh slot; returns the chunk buffer and the slot's offset.
    fn push(&mut self, device: &wgpu::Device, bytes: &[u8]) -> (wgpu::Buffer, u64) {
        let need = bytes.len() as u64;
        assert!(need <= ARENA_CHUNK_BYTES, "kernel parameter block of {need} bytes exceeds the arena chunk");
        let fits = |s: &Vec<u8>| (s.len() as u64).next_multiple_of(self.align) + need <= ARENA_CHUNK_BYTES;
        if self.used_chunks == 0 || !fits(&self.staged[self.used_chunks - 1]) {
            if self.used_chunks == self.chunks.len() {
                self.chunks.push(device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("hoi-gpu params"),
                    size: ARENA_CHUNK_BYTES,
                    usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                }));
                self.staged.push(Vec::new());
            }
            self.used_chunks += 1;
        }
        let i = self.used_chunks - 1;
        let staged = &mut self.staged[i];
        let offset = (staged.len() as u64).next_multiple_of(self.align);
        staged.resize(offset as usize, 0);
        staged.extend_from_slice(bytes);
        (self.chunks[i].clone(), offset)
    }

    /// Uploads the used slots (they land before the next submit's commands) and resets.
    fn upload(&mut self, queue: &wgpu::Queue) {
        for i in 0..self.used_chunks {
            let data = &mut self.staged[i];
            data.resize(data.len().next_multiple_of(4), 0);
            queue.write_buffer(&self.chunks[i], 0, data);
            data.clear();
        }
        self.used_chunks = 0;
    }
}

/// Encoder, open compute pass and parameter arena of the work not yet submitted.
pub(crate) struct Recorder {
    encoder: Option<wgpu::CommandEncoder>,
    pass: Option<wgpu::ComputePass<'static>>,
    arena: ParamArena,
    dispatches_total: u64,
    submits_total: u64,
    /// Matmul operand textures of buffers not written since (see `texture`).
    pub(crate) operand_textures: OperandTextures,
}

impl Recorder {
    pub(crate) fn new(uniform_align: u64) -> Recorder {
        Recorder {
            encoder: None,
            pass: None,
            arena: ParamArena { align: uniform_align.max(16), chunks: Vec::new(), staged: Vec::new(), used_chunks: 0 },
            dispatches_total: 0,
            submits_total: 0,
            operand_textures: OperandTextures::default(),
        }
    }

    fn encoder(&mut self, device: &wgpu::Device) -> &mut wgpu::CommandEncoder {
        self.pass = None;
        self.encoder
            .get_or_insert_with(|| device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("hoi-gpu step") }))
    }

    fn pass(&mut self, device: &wgpu::Device) -> &mut wgpu::ComputePass<'static> {
        if self.pass.is_none() {
            let pass = self
                .encoder(device)
                .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("hoi-gpu ops"), timestamp_writes: None })
                .forget_lifetime();
            self.pass = Some(pass);
        }
        self.pass.as_mut().expect("pass was just opened")
    }

    /// Records `dst[..bytes] = src[..bytes]` (offsets in bytes, multiples of 4).
    pub(crate) fn copy(&mut self, device: &wgpu::Device, src: &wgpu::Buffer, src_off: u64, dst: &wgpu::Buffer, dst_off: u64, bytes: u64) {
        self.operand_textures.written(dst);
        if bytes > 0 {
            self.encoder(device).copy_buffer_to_buffer(src, src_off, dst, dst_off, bytes);
        }
    }

    /// Records the copy of `size.width * size.height` texels of `buffer`, laid out as `layout`
    /// says (offset a multiple of 16; a row stride, a multiple of 256, needed only for several
    /// rows), into `texture` from texel row `first_row`.
    pub(crate) fn copy_to_texture(&mut self, device: &wgpu::Device, buffer: &wgpu::Buffer, layout: wgpu::TexelCopyBufferLayout, texture: &wgpu::Texture, first_row: u32, size: wgpu::Extent3d) {
        self.encoder(device).copy_buffer_to_texture(
            wgpu::TexelCopyBufferInfo { buffer, layout },
            wgpu::TexelCopyTextureInfo { texture, mip_level: 0, origin: wgpu::Origin3d { x: 0, y: first_row, z: 0 }, aspect: wgpu::TextureAspect::All },
            size,
        );
    }

    /// Records the copy of `rows` rows of `row_bytes` bytes (a multiple of 16), one after
    /// another in `buffer`, into the first `rows` texel rows of `texture`: a copy per row, since
    /// wgpu takes a buffer's row stride only in multiples of 256 bytes (a single row needs none).
    pub(crate) fn copy_rows_to_texture(&mut self, device: &wgpu::Device, buffer: &wgpu::Buffer, row_bytes: u32, rows: u32, texture: &wgpu::Texture) {
        let encoder = self.encoder(device);
        let size = wgpu::Extent3d { width: row_bytes / 16, height: 1, depth_or_array_layers: 1 };
        for r in 0..rows {
            let layout = wgpu::TexelCopyBufferLayout { offset: r as u64 * row_bytes as u64, bytes_per_row: None, rows_per_image: None };
            let origin = wgpu::Origin3d { x: 0, y: r, z: 0 };
            encoder.copy_buffer_to_texture(
                wgpu::TexelCopyBufferInfo { buffer, layout },
                wgpu::TexelCopyTextureInfo { texture, mip_level: 0, origin, aspect: wgpu::TextureAspect::All },
                size,
            );
        }
    }

    /// Records zeroing of the first `bytes` (a multiple of 4) of `buffer`.
    pub(crate) fn clear(&mut self, device: &wgpu::Device, buffer: &wgpu::Buffer, bytes: u64) {
        self.operand_textures.written(buffer);
        if bytes > 0 {
            self.encoder(device).clear_buffer(buffer, 0, Some(bytes));
        }
    }

    /// Closes the pass and submits everything recorded (nothing if nothing was recorded).
    pub(crate) fn submit(&mut self, queue: &wgpu::Queue) {
        self.pass = None;
        if let Some(encoder) = self.encoder.take() {
            self.arena.upload(queue);
            queue.submit([encoder.finish()]);
            self.submits_total += 1;
        }
    }

    /// Records one dispatch of `pipeline`: `params` at binding 0 (a fresh arena slot), `reads` at
    /// bindings 1.., `writes` at bindings 8.. (the layout of every kernel, see `shaders`).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn dispatch(
        &mut self,
        device: &wgpu::Device,
        pipeline: &wgpu::ComputePipeline,
        layout: &wgpu::BindGroupLayout,
        params: &[u8],
        reads: &[wgpu::BindingResource],
        writes: &[wgpu::BindingResource],
        workgroups: [u32; 3],
    ) {
        let (arena, offset) = self.arena.push(device, params);
        let size = std::num::NonZeroU64::new((params.len() as u64).next_multiple_of(16));
        let mut entries = Vec::with_capacity(1 + reads.len() + writes.len());
        entries.push(wgpu::BindGroupEntry {
            binding: 0,
            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding { buffer: &arena, offset, size }),
        });
        for (i, r) in reads.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry { binding: 1 + i as u32, resource: r.clone() });
        }
        for (i, w) in writes.iter().enumerate() {
            match w {
                wgpu::BindingResource::Buffer(b) => self.operand_textures.written(b.buffer),
                wgpu::BindingResource::TextureView(_) => {}
                // Any other binding kind: forget every kept texture rather than guess.
                _ => self.operand_textures.clear(),
            }
            entries.push(wgpu::BindGroupEntry { binding: FIRST_OUTPUT_BINDING + i as u32, resource: w.clone() });
        }
        let group = device.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout, entries: &entries });
        let pass = self.pass(device);
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, &group, &[]);
        pass.dispatch_workgroups(workgroups[0], workgroups[1], workgroups[2]);
        self.dispatches_total += 1;
    }

    /// (dispatches recorded, submits made) since the context was created.
    pub(crate) fn counters(&self) -> (u64, u64) {
        (self.dispatches_total, self.submits_total)
    }
}
