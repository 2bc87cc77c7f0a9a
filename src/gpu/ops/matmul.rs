//! Batched matrix product `C = op(A) · op(B)` with either operand transposed.
//! Shapes: A is `[..., M, K]` (or `[..., K, M]` when transposed), B is `[..., K, N]` (or
//! `[..., N, K]`); leading dimensions are batch dimensions, equal on both sides or absent on one
//! side (that operand is shared by every batch, as a weight matrix is).

use crate::gpu::device::KernelFlavor;
use crate::gpu::host::HostTensor;
use crate::gpu::shaders::{Kernel, MATMUL, MATMUL_VEC4};
use crate::gpu::tensor::{numel, Tensor};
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
    _pad: u32,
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
        Kernel { shader, entry, reads: 2, writes: 1, constants: FF },
        Kernel { shader, entry, reads: 2, writes: 1, constants: FT },
        Kernel { shader, entry, reads: 2, writes: 1, constants: TF },
        Kernel { shader, entry, reads: 2, writes: 1, constants: TT },
    ]
}

/// `op(A) · op(B)` on the GPU with the kernel variant suited to the adapter.
pub fn matmul(a: &Tensor, b: &Tensor, trans_a: bool, trans_b: bool) -> anyhow::Result<Tensor> {
    matmul_with(a, b, trans_a, trans_b, a.gpu().flavor())
}

/// `op(A) · op(B)` with an explicit kernel variant (tests exercise both on any adapter).
pub fn matmul_with(a: &Tensor, b: &Tensor, trans_a: bool, trans_b: bool, flavor: KernelFlavor) -> anyhow::Result<Tensor> {
    let s = matmul_shape(a.shape(), b.shape(), trans_a, trans_b)?;
    let gpu = a.gpu();
    let out = Tensor::uninit(gpu, &s.out_shape)?;
    // A batched, untransposed A times a shared B is one big matrix: fold the batch into M.
    let (batch, m, a_batched) = if s.a_batched && !s.b_batched && !trans_a { (1, s.batch * s.m, false) } else { (s.batch, s.m, s.a_batched) };
    let params = Params {
        m: m as u32,
        n: s.n as u32,
        k: s.k as u32,
        batch: batch as u32,
        a_batch_stride: if a_batched { (s.m * s.k) as u32 } else { 0 },
        b_batch_stride: if s.b_batched { (s.k * s.n) as u32 } else { 0 },
        c_batch_stride: (m * s.n) as u32,
        _pad: 0,
    };
    let which = 2 * trans_a as usize + trans_b as usize;
    // The vec4 kernel loads 4 consecutive values along each operand's contiguous axis.
    let vec4_aligned = s.k % 4 == 0 && (!trans_a || m % 4 == 0) && (trans_b || s.n % 4 == 0);
    let (kernel, groups) = match flavor {
        // Few rows (one window's conditioning vector): 4-row blocks waste less.
        KernelFlavor::Cpu if vec4_aligned && m <= 8 => (&VEC4_ROWS4[which], [s.n.div_ceil(16 * 16) as u32, m.div_ceil(4 * 2) as u32, batch as u32]),
        KernelFlavor::Cpu if vec4_aligned => (&VEC4[which], [s.n.div_ceil(16 * 16) as u32, m.div_ceil(16 * 2) as u32, batch as u32]),
        KernelFlavor::Cpu => (&BLOCKED[which], [s.n.div_ceil(8 * 16) as u32, m.div_ceil(4 * 4) as u32, batch as u32]),
        KernelFlavor::Gpu => (&TILED[which], [s.n.div_ceil(64) as u32, m.div_ceil(64) as u32, batch as u32]),
    };
    ensure!(s.k > 0 || numel(&s.out_shape) == 0, "matmul with an empty inner dimension (K = 0)");
    let flops = 2.0 * (batch * m * s.n * s.k) as f64;
    gpu.launch_counted(kernel, &params, &[a.buffer(), b.buffer()], &[out.buffer()], groups, Some(flops));
    Ok(out)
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
