//! Batched matrix product `C = op(A) · op(B)` with either operand transposed.
//! Shapes: A is `[..., M, K]` (or `[..., K, M]` when transposed), B is `[..., K, N]` (or
//! `[..., N, K]`); leading dimensions are batch dimensions, equal on both sides or absent on one
//! side (that operand is shared by every batch, as a weight matrix is).

use crate::gpu::device::{Cost, Gpu, KernelFlavor};
use crate::gpu::host::HostTensor;
use crate::gpu::shaders::{Io, Kernel, Shader, MATMUL, MATMUL_TEXTURE, MATMUL_TEXTURE_SUBGROUP, MATMUL_VEC4};
use crate::gpu::tensor::{numel, Tensor};
use crate::gpu::texture::stored_texture;
use anyhow::{bail, ensure};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    m: u32,
    n: u32,
    k: u32,
    batch: u32,
    a_batch_stride: u32,
    b_batch_stride: u32,
    c_batch_stride: u32,
    /// The `_bias_gated` texture kernels: rows of C per row of the gate (0 elsewhere).
    gate_rows: u32,
}

/// Operand layout of a matmul: shapes resolved into batch, M, N, K and batch strides.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MatmulShape {
    pub batch: usize,
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub a_batched: bool,
    pub b_batched: bool,
    /// Shape of the result: the batch dimensions of the batched operand, then `[M, N]`.
    pub out_shape: Vec<usize>,
}

/// Resolves and checks the shapes of `op(A) · op(B)`.
pub fn matmul_shape(a: &[usize], b: &[usize], trans_a: bool, trans_b: bool) -> anyhow::Result<MatmulShape> {
    ensure!(a.len() >= 2 && b.len() >= 2, "matmul needs matrices (rank >= 2), got shapes {a:?} and {b:?}");
    let (a_lead, a_mat) = a.split_at(a.len() - 2);
    let (b_lead, b_mat) = b.split_at(b.len() - 2);
    let (m, ka) = if trans_a { (a_mat[1], a_mat[0]) } else { (a_mat[0], a_mat[1]) };
    let (kb, n) = if trans_b { (b_mat[1], b_mat[0]) } else { (b_mat[0], b_mat[1]) };
    ensure!(ka == kb, "matmul inner dimensions differ: op(A) is {m}x{ka}, op(B) is {kb}x{n} (shapes {a:?}{}, {b:?}{})",
        if trans_a { "ᵀ" } else { "" }, if trans_b { "ᵀ" } else { "" });
    let (ba, bb) = (numel(a_lead), numel(b_lead));
    let lead = if a_lead.is_empty() || ba == 1 && !b_lead.is_empty() { b_lead } else { a_lead };
    let batch = numel(lead);
    if !(ba == bb || ba == 1 || bb == 1) {
        bail!("matmul batch dimensions {a_lead:?} and {b_lead:?} are neither equal nor one of them absent");
    }
    let mut out_shape = lead.to_vec();
    out_shape.extend([m, n]);
    Ok(MatmulShape { batch, m, n, k: ka, a_batched: ba == batch && batch > 1, b_batched: bb == batch && batch > 1, out_shape })
}

const VEC4: [Kernel; 4] = kernels(&MATMUL_VEC4, "matmul_vec4");
const VEC4_ROWS4: [Kernel; 4] = kernels(&MATMUL_VEC4, "matmul_vec4_rows4");
const BLOCKED: [Kernel; 4] = kernels(&MATMUL, "matmul_blocked");
const TILED: [Kernel; 4] = kernels(&MATMUL, "matmul_tiled");

/// The four transpose specialisations of one entry point (index: 2·trans_a + trans_b).
const fn kernels(shader: &'static crate::gpu::shaders::Shader, entry: &'static str) -> [Kernel; 4] {
    const FF: &[(&str, f64)] = &[("TRANS_A", 0.0), ("TRANS_B", 0.0)];
    const FT: &[(&str, f64)] = &[("TRANS_A", 0.0), ("TRANS_B", 1.0)];
    const TF: &[(&str, f64)] = &[("TRANS_A", 1.0), ("TRANS_B", 0.0)];
    const TT: &[(&str, f64)] = &[("TRANS_A", 1.0), ("TRANS_B", 1.0)];
    [
        Kernel { shader, entry, reads: 2, writes: 1, constants: FF, io: Io::Buffers },
        Kernel { shader, entry, reads: 2, writes: 1, constants: FT, io: Io::Buffers },
        Kernel { shader, entry, reads: 2, writes: 1, constants: TF, io: Io::Buffers },
        Kernel { shader, entry, reads: 2, writes: 1, constants: TT, io: Io::Buffers },
    ]
}

/// The texture kernel's entry points for one row block.
struct TextureKernels {
    /// By transposes (index: 2·trans_a + trans_b).
    plain: [Kernel; 4],
    /// x · Wᵀ + b (inputs: A's, B's and the bias's textures), then GELU, or the gated residual
    /// (two more textures: the residual and the gate).
    bias: Kernel,
    bias_gelu: Kernel,
    bias_gated: Kernel,
}

/// Entry points per row block of [`TEXTURE_ROW_BLOCKS`], in that order (both texture shaders
/// have the same ones).
const TEXTURE_ENTRIES: [[&str; 7]; 2] = [
    ["matmul_texture_nn", "matmul_texture_nt", "matmul_texture_tn", "matmul_texture_tt", "matmul_texture_nt_bias", "matmul_texture_nt_bias_gelu", "matmul_texture_nt_bias_gated"],
    [
        "matmul_texture_nn_r28",
        "matmul_texture_nt_r28",
        "matmul_texture_tn_r28",
        "matmul_texture_tt_r28",
        "matmul_texture_nt_bias_r28",
        "matmul_texture_nt_bias_gelu_r28",
        "matmul_texture_nt_bias_gated_r28",
    ],
];

/// [`MatmulKernel::Texture`]'s kernels per row block, then [`MatmulKernel::TextureSubgroup`]'s.
const TEXTURE: [[TextureKernels; 2]; 2] = [
    [texture_kernels(&MATMUL_TEXTURE, TEXTURE_ENTRIES[0]), texture_kernels(&MATMUL_TEXTURE, TEXTURE_ENTRIES[1])],
    [texture_kernels(&MATMUL_TEXTURE_SUBGROUP, TEXTURE_ENTRIES[0]), texture_kernels(&MATMUL_TEXTURE_SUBGROUP, TEXTURE_ENTRIES[1])],
];

const fn texture_kernels(shader: &'static Shader, [nn, nt, tn, tt, bias, bias_gelu, bias_gated]: [&'static str; 7]) -> TextureKernels {
    const fn kernel(shader: &'static Shader, entry: &'static str, reads: u32) -> Kernel {
        Kernel { shader, entry, reads, writes: 1, constants: &[], io: Io::TexturesIn(reads) }
    }
    TextureKernels {
        plain: [kernel(shader, nn, 2), kernel(shader, nt, 2), kernel(shader, tn, 2), kernel(shader, tt, 2)],
        bias: kernel(shader, bias, 3),
        bias_gelu: kernel(shader, bias_gelu, 3),
        bias_gated: kernel(shader, bias_gated, 5),
    }
}

/// Rows of C per invocation of the texture kernel's entry points (matmul_codegen.rs writes one
/// set per block); the row block is the same for the whole workgroup, so llvmpipe loads A once
/// for all its lanes. Each row of workgroups reads all of B: 32 rows read it least often; 28 pad
/// fewer rows for some M (one window's 25 tokens: 28 rows of work instead of 32, 12 % less;
/// batch-1 sampling's products).
pub(crate) const TEXTURE_ROW_BLOCKS: [usize; 2] = [32, 28];

/// Index into [`TEXTURE_ROW_BLOCKS`] of the block with the fewest rows of workgroups (each reads
/// all of B), then the fewest padded rows; the first on a tie. So 28 rows only where they take
/// no more workgroups than 32 (M = 25, 50, 75, 100 and the like).
fn texture_row_block(m: usize) -> usize {
    (0..TEXTURE_ROW_BLOCKS.len()).min_by_key(|&i| (m.div_ceil(TEXTURE_ROW_BLOCKS[i]), m.div_ceil(TEXTURE_ROW_BLOCKS[i]) * TEXTURE_ROW_BLOCKS[i])).expect("row blocks exist")
}
/// vec4 column groups of C per invocation, `TEXTURE_GROUP` groups apart so that neighbouring
/// invocations read neighbouring texels of B.
pub(crate) const TEXTURE_COL4: usize = 4;
/// Invocations per workgroup of the texture kernel (along the columns of C). One workgroup covers
/// `4 * TEXTURE_COL4 * TEXTURE_GROUP` = 128 columns: with 16 it covered 256, so N = 128 products
/// (d128, the PPO tracker's hidden layer) computed half clamped columns, N = 384 a quarter, and a
/// batch-1 product of N <= 256 ran as one workgroup on one core. Measured interleaved on the 2-core
/// VM (llvmpipe, 2026-12-25): d128 training step 376 -> 193-267 ms, d256 51-54 -> 59-63 windows/s,
/// d256 batch-1 sampling 2.35-2.79 -> 1.80-2.08 s per window, d512 unchanged within noise; outputs
/// bit-identical (the same products, only scheduled differently).
pub(crate) const TEXTURE_GROUP: usize = 8;

/// Fewest rows of C for which lavapipe takes the texture kernel. Measured on the 2-core VM with
/// weight textures kept between products: a batch-1 DiT sampling step (25 rows) is ~25 % faster
/// on it than on the vec4 kernel; since the storage-texture loads and the broadcast of A, a
/// 16-environment PPO rollout (16 rows) is too (1,126-1,242 -> 1,796-2,129 policy steps/s).
pub(crate) const TEXTURE_MIN_ROWS: usize = 16;

/// The matmul kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MatmulKernel {
    /// CPU adapters: operands read from rgba32float textures (any shape of one matrix product;
    /// batched products only when they fold into one).
    Texture,
    /// As `Texture`, with A's texels loaded once per subgroup and broadcast to its lanes (the
    /// same values; adapters with subgroups of at least 8 lanes, as lavapipe's).
    TextureSubgroup,
    /// CPU adapters: 16x16 register blocks from storage buffers (K % 4 == 0, and M % 4 == 0
    /// when A is transposed, N % 4 == 0 when B is not).
    Vec4,
    /// As `Vec4` with 4x16 blocks, for few rows.
    Vec4Rows4,
    /// CPU adapters: 4x8 blocks, any shape.
    Blocked,
    /// GPUs: 64x64 workgroup-memory tiles, any shape.
    Tiled,
}

/// A product's shape, with a batched, untransposed A times a shared B folded into one product of
/// batch · M rows.
struct Folded {
    s: MatmulShape,
    batch: usize,
    m: usize,
    a_batched: bool,
}

impl Folded {
    fn new(s: MatmulShape, trans_a: bool) -> Folded {
        let (batch, m, a_batched) = if s.a_batched && !s.b_batched && !trans_a { (1, s.batch * s.m, false) } else { (s.batch, s.m, s.a_batched) };
        Folded { s, batch, m, a_batched }
    }

    fn params(&self) -> Params {
        let s = &self.s;
        Params {
            m: self.m as u32,
            n: s.n as u32,
            k: s.k as u32,
            batch: self.batch as u32,
            a_batch_stride: if self.a_batched { (s.m * s.k) as u32 } else { 0 },
            b_batch_stride: if s.b_batched { (s.k * s.n) as u32 } else { 0 },
            c_batch_stride: (self.m * s.n) as u32,
            gate_rows: 0,
        }
    }

    fn flops(&self) -> f64 {
        2.0 * (self.batch * self.m * self.s.n * self.s.k) as f64
    }

    /// Whether `kernel` can compute this product on `gpu`.
    fn fits(&self, kernel: MatmulKernel, trans_a: bool, trans_b: bool, gpu: &Gpu) -> bool {
        let (m, n, k) = (self.m, self.s.n, self.s.k);
        let vec4_aligned = k % 4 == 0 && (!trans_a || m % 4 == 0) && (trans_b || n % 4 == 0);
        let max = gpu.limits().max_texture_dimension_2d as usize;
        match kernel {
            MatmulKernel::Texture => self.batch == 1 && m.max(n).max(4 * k.div_ceil(4)) <= max,
            MatmulKernel::TextureSubgroup => gpu.subgroup_broadcast() && self.fits(MatmulKernel::Texture, trans_a, trans_b, gpu),
            MatmulKernel::Vec4 | MatmulKernel::Vec4Rows4 => vec4_aligned,
            MatmulKernel::Blocked | MatmulKernel::Tiled => true,
        }
    }

    /// The fastest kernel of the adapter's family that can compute this product (of the
    /// storage-buffer kernels only, without `textures`).
    fn choose(&self, trans_a: bool, trans_b: bool, gpu: &Gpu, flavor: KernelFlavor, textures: bool) -> MatmulKernel {
        let fits = |k| self.fits(k, trans_a, trans_b, gpu);
        match flavor {
            KernelFlavor::Gpu => MatmulKernel::Tiled,
            KernelFlavor::Cpu if textures && self.m >= TEXTURE_MIN_ROWS && fits(MatmulKernel::Texture) => {
                if gpu.subgroup_broadcast() { MatmulKernel::TextureSubgroup } else { MatmulKernel::Texture }
            }
            // Few rows (one window's conditioning vector): 4-row blocks waste less.
            KernelFlavor::Cpu if self.m <= 8 && fits(MatmulKernel::Vec4Rows4) => MatmulKernel::Vec4Rows4,
            KernelFlavor::Cpu if fits(MatmulKernel::Vec4) => MatmulKernel::Vec4,
            KernelFlavor::Cpu => MatmulKernel::Blocked,
        }
    }
}

/// `op(A) · op(B)` on the GPU with the kernel variant suited to the adapter.
pub fn matmul(a: &Tensor, b: &Tensor, trans_a: bool, trans_b: bool) -> anyhow::Result<Tensor> {
    matmul_with(a, b, trans_a, trans_b, a.gpu().flavor())
}

/// `op(A) · op(B)` with the kernel the given family would choose (tests exercise both families
/// on any adapter).
pub fn matmul_with(a: &Tensor, b: &Tensor, trans_a: bool, trans_b: bool, flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    let f = Folded::new(matmul_shape(a.shape(), b.shape(), trans_a, trans_b)?, trans_a);
    let kernel = f.choose(trans_a, trans_b, a.gpu(), flavor, true);
    run(a, b, trans_a, trans_b, f, kernel, Epilogue::Store)
}

/// `op(A) · op(B) + bias`, `bias` [N] added to every row (a linear layer's forward). The
/// texture kernel adds it as it stores C (`x · Wᵀ + b`); elsewhere it is a broadcasting add.
/// Either way each value is the rounded product plus the bias, as with a separate add.
pub fn matmul_bias(a: &Tensor, b: &Tensor, trans_a: bool, trans_b: bool, bias: &Tensor) -> anyhow::Result<Tensor> {
    let f = Folded::new(matmul_shape(a.shape(), b.shape(), trans_a, trans_b)?, trans_a);
    ensure!(bias.shape() == [f.s.n], "matmul bias must have shape [{}] (the columns of the product), got {:?}", f.s.n, bias.shape());
    let kernel = f.choose(trans_a, trans_b, a.gpu(), a.gpu().flavor(), true);
    run(a, b, trans_a, trans_b, f, kernel, Epilogue::Bias(bias))
}

/// GELU (tanh form) of `x · Wᵀ + bias`, x [.., K], W [N, K], bias [N]: an MLP's first layer
/// where no backward needs the pre-activation. The texture kernel applies both as it stores the
/// product (same formula as the element-wise GELU); other kernels add the bias, then run it.
pub fn linear_gelu(x: &Tensor, w: &Tensor, bias: &Tensor) -> anyhow::Result<Tensor> {
    let f = Folded::new(matmul_shape(x.shape(), w.shape(), false, true)?, false);
    ensure!(bias.shape() == [f.s.n], "linear bias must have shape [{}] (the layer's outputs), got {:?}", f.s.n, bias.shape());
    let kernel = f.choose(false, true, x.gpu(), x.gpu().flavor(), true);
    run(x, w, false, true, f, kernel, Epilogue::BiasGelu(bias))
}

/// `base + (x · Wᵀ + bias) · gate`, x [B, T, K], W [N, K], bias [N], base [B, T, N], gate
/// [B, N] broadcast over the T tokens: a DiT block's output projection (of attention or MLP) with
/// its gated residual, where no backward needs the projection. The texture kernel does both as
/// it stores the product, with the gated residual kernel's formula; other kernels add the bias,
/// then run that kernel.
pub fn linear_gated_residual(x: &Tensor, w: &Tensor, bias: &Tensor, base: &Tensor, gate: &Tensor) -> anyhow::Result<Tensor> {
    let f = Folded::new(matmul_shape(x.shape(), w.shape(), false, true)?, false);
    ensure!(bias.shape() == [f.s.n], "linear bias must have shape [{}] (the layer's outputs), got {:?}", f.s.n, bias.shape());
    ensure!(base.shape() == f.s.out_shape.as_slice(), "gated residual: base {:?} must have the product's shape {:?}", base.shape(), f.s.out_shape);
    ensure!(
        x.shape().len() == 3 && gate.shape() == [x.shape()[0], f.s.n],
        "gated residual: x must be [B, T, K] and the gate [B, {}], got x {:?}, gate {:?}",
        f.s.n,
        x.shape(),
        gate.shape()
    );
    let kernel = f.choose(false, true, x.gpu(), x.gpu().flavor(), true);
    let gate_rows = f.m / x.shape()[0].max(1);
    run(x, w, false, true, f, kernel, Epilogue::BiasGated { bias, base, gate, gate_rows })
}

/// The kernel [`matmul`] runs for operands of these shapes on `gpu`, and the storage-buffer
/// kernel it would run without the texture path (the two are the same on GPUs), for benchmarks.
pub fn kernel_choice(gpu: &Gpu, a: &[usize], b: &[usize], trans_a: bool, trans_b: bool) -> anyhow::Result<(MatmulKernel, MatmulKernel)> {
    let f = Folded::new(matmul_shape(a, b, trans_a, trans_b)?, trans_a);
    let choose = |textures| f.choose(trans_a, trans_b, gpu, gpu.flavor(), textures);
    Ok((choose(true), choose(false)))
}

/// `op(A) · op(B)` with one named kernel (for tests and benchmarks); an error when that kernel
/// cannot take the shapes.
pub fn matmul_using(a: &Tensor, b: &Tensor, trans_a: bool, trans_b: bool, kernel: MatmulKernel) -> anyhow::Result<Tensor> {
    let f = Folded::new(matmul_shape(a.shape(), b.shape(), trans_a, trans_b)?, trans_a);
    ensure!(f.fits(kernel, trans_a, trans_b, a.gpu()), "the {kernel:?} matmul kernel cannot take {:?}{} x {:?}{}",
        a.shape(), if trans_a { "ᵀ" } else { "" }, b.shape(), if trans_b { "ᵀ" } else { "" });
    run(a, b, trans_a, trans_b, f, kernel, Epilogue::Store)
}

/// What follows the product: nothing, a bias [N] on every row, the bias and then GELU, or the
/// bias and then a gated residual (`base + v · gate`, one gate row per `gate_rows` rows).
#[derive(Clone, Copy)]
enum Epilogue<'a> {
    Store,
    Bias(&'a Tensor),
    BiasGelu(&'a Tensor),
    BiasGated { bias: &'a Tensor, base: &'a Tensor, gate: &'a Tensor, gate_rows: usize },
}

impl<'a> Epilogue<'a> {
    fn bias(self) -> Option<&'a Tensor> {
        match self {
            Epilogue::Store => None,
            Epilogue::Bias(b) | Epilogue::BiasGelu(b) | Epilogue::BiasGated { bias: b, .. } => Some(b),
        }
    }
}

/// The product with `kernel`, then `epilogue` (fused where the texture kernel has an entry for
/// it, else the element-wise ops).
fn run(a: &Tensor, b: &Tensor, trans_a: bool, trans_b: bool, f: Folded, kernel: MatmulKernel, epilogue: Epilogue) -> anyhow::Result<Tensor> {
    let gpu = a.gpu();
    let out = Tensor::uninit(gpu, &f.s.out_shape)?;
    ensure!(f.s.k > 0 || numel(&f.s.out_shape) == 0, "matmul with an empty inner dimension (K = 0)");
    let (m, n, batch) = (f.m, f.s.n, f.batch as u32);
    let which = 2 * trans_a as usize + trans_b as usize;
    let (kernel, groups) = match kernel {
        MatmulKernel::Texture | MatmulKernel::TextureSubgroup => {
            let fused = texture_matmul(a, b, trans_a, trans_b, &f, &out, epilogue, kernel == MatmulKernel::TextureSubgroup);
            return if fused { Ok(out) } else { finish(out, epilogue) };
        }
        MatmulKernel::Vec4Rows4 => (&VEC4_ROWS4[which], [n.div_ceil(16 * 16) as u32, m.div_ceil(4 * 2) as u32, batch]),
        MatmulKernel::Vec4 => (&VEC4[which], [n.div_ceil(16 * 16) as u32, m.div_ceil(16 * 2) as u32, batch]),
        MatmulKernel::Blocked => (&BLOCKED[which], [n.div_ceil(8 * 16) as u32, m.div_ceil(4 * 4) as u32, batch]),
        MatmulKernel::Tiled => (&TILED[which], [n.div_ceil(64) as u32, m.div_ceil(64) as u32, batch]),
    };
    gpu.launch_counted(kernel, &f.params(), &[a.buffer(), b.buffer()], &[out.buffer()], groups, Some(f.flops()));
    finish(out, epilogue)
}

/// `epilogue` as element-wise ops on a stored product.
fn finish(out: Tensor, epilogue: Epilogue) -> anyhow::Result<Tensor> {
    use crate::gpu::ops::elementwise::{add, unary, Unary};
    match epilogue {
        Epilogue::Store => Ok(out),
        Epilogue::Bias(bias) => add(&out, bias),
        Epilogue::BiasGelu(bias) => unary(&add(&out, bias)?, Unary::Gelu),
        Epilogue::BiasGated { bias, base, gate, .. } => crate::gpu::ops::norm::gated_residual(base, &add(&out, bias)?, gate),
    }
}

/// [`MatmulKernel::Texture`]: A and B as stored, in textures (copies where their rows allow),
/// then one product; the kernel reads whichever texel holds each op(A), op(B) value. The
/// `epilogue` (bias, then GELU or the gated residual) is applied as C is stored when A is as is
/// and B transposed (the biased entry points); the return value says whether it was. A's texels
/// come through subgroup broadcasts with `subgroup`.
#[allow(clippy::too_many_arguments)]
fn texture_matmul(a: &Tensor, b: &Tensor, trans_a: bool, trans_b: bool, f: &Folded, out: &Tensor, epilogue: Epilogue, subgroup: bool) -> bool {
    let gpu = a.gpu();
    let bias = epilogue.bias().filter(|_| !trans_a && trans_b);
    let (m, n, k) = (f.m, f.s.n, f.s.k);
    // Along K the textures run to a multiple of 4, zero-padded.
    let k_rows = 4 * k.div_ceil(4);
    let a_tex = if trans_a { stored_texture(gpu, a, (k, m), k_rows) } else { stored_texture(gpu, a, (m, k), m) };
    let b_tex = if trans_b { stored_texture(gpu, b, (n, k), n) } else { stored_texture(gpu, b, (k, n), k_rows) };
    let block = texture_row_block(m);
    let groups = [n.div_ceil(4 * TEXTURE_COL4 * TEXTURE_GROUP) as u32, m.div_ceil(TEXTURE_ROW_BLOCKS[block]) as u32, 1];
    let kernels = &TEXTURE[subgroup as usize][block];
    let mut reads = vec![wgpu::BindingResource::TextureView(a_tex.view()), wgpu::BindingResource::TextureView(b_tex.view())];
    let mut cost = Cost { flops: Some(f.flops()), bytes: a_tex.bytes() + b_tex.bytes() + out.buffer().size() };
    let mut params = f.params();
    // The epilogue's operands, as rows of texels like B's (kept: a bias until its layer is
    // updated, across a whole sampling loop).
    let mut epilogue_textures = Vec::new();
    let kernel = match bias {
        Some(bias) => {
            epilogue_textures.push(stored_texture(gpu, bias, (1, n), 1));
            match epilogue {
                Epilogue::BiasGelu(_) => &kernels.bias_gelu,
                Epilogue::BiasGated { base, gate, gate_rows, .. } => {
                    epilogue_textures.push(stored_texture(gpu, base, (m, n), m));
                    epilogue_textures.push(stored_texture(gpu, gate, (m / gate_rows, n), m / gate_rows));
                    params.gate_rows = gate_rows as u32;
                    &kernels.bias_gated
                }
                _ => &kernels.bias,
            }
        }
        None => &kernels.plain[2 * trans_a as usize + trans_b as usize],
    };
    reads.extend(epilogue_textures.iter().map(|t| wgpu::BindingResource::TextureView(t.view())));
    cost.bytes += epilogue_textures.iter().map(|t| t.bytes()).sum::<u64>();
    gpu.launch_bound(kernel, &params, &reads, &[out.buffer().as_entire_binding()], groups, cost);
    bias.is_some()
}

/// CPU reference of [`matmul`] (f64 accumulation).
pub fn matmul_cpu(a: &HostTensor, b: &HostTensor, trans_a: bool, trans_b: bool) -> anyhow::Result<HostTensor> {
    let s = matmul_shape(&a.shape, &b.shape, trans_a, trans_b)?;
    let mut out = HostTensor::zeros(&s.out_shape);
    for z in 0..s.batch {
        let ab = if s.a_batched { z * s.m * s.k } else { 0 };
        let bb = if s.b_batched { z * s.k * s.n } else { 0 };
        for i in 0..s.m {
            for j in 0..s.n {
                let mut acc = 0.0f64;
                for kk in 0..s.k {
                    let av = if trans_a { a.data[ab + kk * s.m + i] } else { a.data[ab + i * s.k + kk] };
                    let bv = if trans_b { b.data[bb + j * s.k + kk] } else { b.data[bb + kk * s.n + j] };
                    acc += av as f64 * bv as f64;
                }
                out.data[z * s.m * s.n + i * s.n + j] = acc as f32;
            }
        }
    }
    Ok(out)
}

/// The operand pairs whose products give the gradients of `C = op(A)·op(B)` from `dC`:
/// `dA = lhs · rhs` with the returned transposes (and likewise for dB), before summing over the
/// batch for a shared operand.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum GradOperand {
    A,
    B,
    DC,
}

/// `(lhs, lhs transposed, rhs, rhs transposed)` for dA and for dB.
pub(crate) fn grad_products(trans_a: bool, trans_b: bool) -> [(GradOperand, bool, GradOperand, bool); 2] {
    use GradOperand::*;
    let da = if trans_a { (B, trans_b, DC, true) } else { (DC, false, B, !trans_b) };
    let db = if trans_b { (DC, true, A, trans_a) } else { (A, !trans_a, DC, false) };
    [da, db]
}

#[cfg(test)]
mod tests {
    use super::{texture_row_block, TEXTURE, TEXTURE_ROW_BLOCKS};

    #[test]
    fn texture_row_blocks_take_28_rows_only_without_more_workgroups() {
        let rows = |m| TEXTURE_ROW_BLOCKS[texture_row_block(m)];
        assert_eq!([25, 50, 100, 1].map(rows), [28, 28, 28, 28]);
        // 225 rows: 9 workgroup rows of 28 against 8 of 32; 224 and 800: whole blocks of 32.
        assert_eq!([225, 224, 800, 64].map(rows), [32, 32, 32, 32]);
    }

    #[test]
    fn every_texture_kernel_is_a_generated_entry_point() {
        use super::super::matmul_codegen::{matmul_texture_wgsl, ALoads};
        for (kernels, a_loads) in TEXTURE.iter().zip([ALoads::EveryLane, ALoads::SubgroupBroadcast]) {
            let wgsl = matmul_texture_wgsl(a_loads);
            for kernel in kernels.iter().flat_map(|k| k.plain.iter().chain([&k.bias, &k.bias_gelu, &k.bias_gated])) {
                assert!(wgsl.contains(&format!("fn {}(", kernel.entry)), "{} is not in {}", kernel.entry, kernel.shader.name);
            }
        }
    }
}
