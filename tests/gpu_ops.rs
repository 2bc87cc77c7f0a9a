//! Every op on the GPU against its CPU reference on random inputs (|gpu − cpu| ≤ 1e-4 + 1e-4·|cpu|,
//! every value finite), and proof that a broken kernel's output fails that check.

mod gpu_common;
use gpu_common::{assert_close, assert_close_tol, gpu, Rng};
use hoi_gpu::gpu::ops::elementwise::{self as ew, Binary, Unary};
use hoi_gpu::gpu::ops::matmul::{linear_gated_residual, linear_gelu, matmul, matmul_bias, matmul_cpu, matmul_using, matmul_with, MatmulKernel};
use hoi_gpu::gpu::ops::norm::gated_residual;
use hoi_gpu::gpu::optim::ema_update;
use hoi_gpu::gpu::{AdamW, AdamWConfig, Gpu, HostTensor, KernelFlavor, Tolerance};
use hoi_gpu::nn::dit::DitConfig;

#[test]
fn matmul_all_transposes_both_variants_batched_and_shared() {
    let g = gpu();
    let mut rng = Rng::new(1);
    // Unaligned sizes take the CPU fallback kernel; multiples of 4 (not of the 16x16 block) the
    // vec4 kernel, with 4-row blocks for M <= 8.
    for (m, n, k) in [(13, 19, 7), (20, 36, 12), (4, 20, 8)] {
        for flavor in [KernelFlavor::Cpu, KernelFlavor::Gpu] {
            for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
                let a_mat = if ta { [k, m] } else { [m, k] };
                let b_mat = if tb { [n, k] } else { [k, n] };
                let cases: [(Vec<usize>, Vec<usize>); 3] = [
                    (vec![3, a_mat[0], a_mat[1]], vec![3, b_mat[0], b_mat[1]]),
                    (vec![2, a_mat[0], a_mat[1]], b_mat.to_vec()),
                    (a_mat.to_vec(), vec![2, b_mat[0], b_mat[1]]),
                ];
                for (sa, sb) in cases {
                    let (a, b) = (rng.host(&sa), rng.host(&sb));
                    let want = matmul_cpu(&a, &b, ta, tb).unwrap();
                    let got = matmul_with(&a.to_gpu(g).unwrap(), &b.to_gpu(g).unwrap(), ta, tb, flavor).unwrap();
                    assert_eq!(got.shape(), &want.shape[..]);
                    assert_close(&format!("{flavor:?} ta={ta} tb={tb} {sa:?}x{sb:?}"), &got.to_vec().unwrap(), &want.data);
                }
            }
        }
    }
}

/// The values' bit patterns (so that NaN and signed zeros compare too).
fn bits(values: &[f32]) -> Vec<u32> {
    values.iter().map(|v| v.to_bits()).collect()
}

#[test]
fn texture_matmul_at_every_transpose_and_ragged_shape() {
    // The texture kernel takes any shape of one product: K, M and N neither multiples of 4 nor
    // of the 32 (or 28) x 256 workgroup block (so the last block row and column are partial, and
    // the zero padding along K matters), and a batched A times a shared B folded into one
    // product. M = 70, 33 and 1 take the 28-row block, 64 and 128 the 32-row one (see
    // `texture_row_blocks_give_the_cpu_product`).
    // Operands whose rows are multiples of 64 floats are copied into their textures instead of
    // packed, into textures one texel wider and taller than that (no power-of-two sides):
    // (64, 128, 64) copies every operand at every transpose; with (128, 64, 70) the operands
    // stored with K as their row axis still need the packing kernel for their zero rows. Rows of
    // whole texels that are not whole 256-byte texture rows (516 and 300 floats) go in a copy per
    // row.
    // Both texture kernels where the adapter has subgroups (A's texels broadcast between lanes,
    // rows and row groups past M clamped in the lane that loads them): the same values bit for
    // bit.
    let g = gpu();
    let mut rng = Rng::new(11);
    for (m, n, k) in [(70, 261, 221), (33, 5, 3), (1, 1, 1), (64, 300, 516), (64, 128, 64), (128, 64, 70)] {
        for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
            let a = rng.host(&if ta { [k, m] } else { [m, k] });
            let b = rng.host(&if tb { [n, k] } else { [k, n] });
            let want = matmul_cpu(&a, &b, ta, tb).unwrap();
            let got = matmul_using(&a.to_gpu(g).unwrap(), &b.to_gpu(g).unwrap(), ta, tb, MatmulKernel::Texture).unwrap();
            assert_eq!(got.shape(), &want.shape[..]);
            let got = got.to_vec().unwrap();
            assert_close(&format!("texture {m}x{n}x{k} ta={ta} tb={tb}"), &got, &want.data);
            if g.subgroup_broadcast() {
                let broadcast = matmul_using(&a.to_gpu(g).unwrap(), &b.to_gpu(g).unwrap(), ta, tb, MatmulKernel::TextureSubgroup).unwrap().to_vec().unwrap();
                assert!(bits(&broadcast) == bits(&got), "texture {m}x{n}x{k} ta={ta} tb={tb}: the subgroup kernel differs");
            }
        }
    }
    let (a, b) = (rng.host(&[3, 25, 221]), rng.host(&[512, 221]));
    let want = matmul_cpu(&a, &b, false, true).unwrap();
    let got = matmul_using(&a.to_gpu(g).unwrap(), &b.to_gpu(g).unwrap(), false, true, MatmulKernel::Texture).unwrap();
    assert_eq!(got.shape(), &[3, 25, 512]);
    assert_close("texture, batch folded into M", &got.to_vec().unwrap(), &want.data);
    // A batched B cannot be folded: the texture kernel refuses it, naming itself.
    let err = matmul_using(&a.to_gpu(g).unwrap(), &rng.host(&[3, 221, 8]).to_gpu(g).unwrap(), false, false, MatmulKernel::Texture).unwrap_err();
    assert!(err.to_string().contains("Texture matmul kernel cannot take"), "{err}");
}

#[test]
fn texture_row_blocks_give_the_cpu_product() {
    // One window's 25 tokens (batch-1 sampling) and 50 take the 28-row entry points; 800 rows (a
    // batch of 32 windows), 64 and 225 (9 workgroup rows of 28 against 8 of 32) the 32-row ones.
    // Both blocks give the CPU's product, the 28-row one with its last workgroup row partial
    // (M = 50, transposed A included).
    // Both kernels of the adapter (the subgroup one broadcasts from lanes 0-6 of 28 rows or 7
    // row groups).
    let g = &Gpu::new().unwrap();
    let mut rng = Rng::new(14);
    let kernels: &[MatmulKernel] = if g.subgroup_broadcast() { &[MatmulKernel::Texture, MatmulKernel::TextureSubgroup] } else { &[MatmulKernel::Texture] };
    for (m, suffix) in [(25, "_r28"), (50, "_r28"), (64, ""), (225, ""), (800, "")] {
        for (ta, tb) in [(false, true), (true, false)] {
            let (k, n) = (36, 72);
            let a = rng.host(&if ta { [k, m] } else { [m, k] });
            let b = rng.host(&if tb { [n, k] } else { [k, n] });
            for &kernel in kernels {
                g.start_profile().unwrap();
                let got = matmul_using(&a.to_gpu(g).unwrap(), &b.to_gpu(g).unwrap(), ta, tb, kernel).unwrap().to_vec().unwrap();
                let records = g.finish_profile().unwrap();
                let entry = format!("matmul_texture_{}{}{suffix}", if ta { 't' } else { 'n' }, if tb { 't' } else { 'n' });
                assert!(records.iter().any(|r| r.kernel == entry), "M = {m}: {entry} expected, ran {:?}", records.iter().map(|r| &r.kernel).collect::<Vec<_>>());
                assert_close(&format!("{kernel:?} {entry} M = {m}"), &got, &matmul_cpu(&a, &b, ta, tb).unwrap().data);
            }
        }
    }
}

#[test]
fn texture_operands_are_copied_once_and_follow_every_write_to_their_buffer() {
    // The texture kernel keeps each operand's texture until the operand's buffer is written
    // again: a second product of the same operands copies (A: 256-float rows) and packs (W: 221
    // floats) nothing, and after each kind of write into a buffer (a copy, a clear, a kernel
    // writing it in place, as AdamW and the EMA do) the product reads the new values. Its own
    // context, so that no other test's dispatches land in the profile.
    let g = &Gpu::new().unwrap();
    let mut rng = Rng::new(13);
    let (a, w) = (rng.host(&[70, 256]).to_gpu(g).unwrap(), rng.host(&[96, 256]).to_gpu(g).unwrap());
    let check = |what: &str| {
        let (ha, hw) = (HostTensor::new(&[70, 256], a.to_vec().unwrap()).unwrap(), HostTensor::new(&[96, 256], w.to_vec().unwrap()).unwrap());
        let want = matmul_cpu(&ha, &hw, false, true).unwrap();
        let got = matmul_using(&a, &w, false, true, MatmulKernel::Texture).unwrap();
        assert_close(what, &got.to_vec().unwrap(), &want.data);
    };
    g.start_profile().unwrap();
    check("first product");
    check("second product");
    let records = g.finish_profile().unwrap();
    let count = |kernel: &str| records.iter().filter(|r| r.kernel.starts_with(kernel)).count();
    assert_eq!((count("matmul_texture_nt"), count("copy_to_texture")), (2, 2), "two products, each operand copied once");
    let w221 = rng.host(&[96, 221]).to_gpu(g).unwrap();
    let x = rng.host(&[70, 221]).to_gpu(g).unwrap();
    g.start_profile().unwrap();
    for _ in 0..2 {
        let want = matmul_cpu(&HostTensor::new(&[70, 221], x.to_vec().unwrap()).unwrap(), &HostTensor::new(&[96, 221], w221.to_vec().unwrap()).unwrap(), false, true).unwrap();
        assert_close("packed operands", &matmul_using(&x, &w221, false, true, MatmulKernel::Texture).unwrap().to_vec().unwrap(), &want.data);
    }
    assert_eq!(g.finish_profile().unwrap().iter().filter(|r| r.kernel == "matmul_pack").count(), 2, "each packed operand packed once");

    w.copy_from(&rng.host(&[96, 256]).to_gpu(g).unwrap()).unwrap();
    check("after a copy into W");
    a.copy_from(&rng.host(&[70, 256]).to_gpu(g).unwrap()).unwrap();
    check("after a copy into A");
    let mut opt = AdamW::new(AdamWConfig { lr: 0.5, ..AdamWConfig::default() }, &[&w]).unwrap();
    opt.step(&[&w], &[&rng.host(&[96, 256]).to_gpu(g).unwrap()], None).unwrap();
    check("after an AdamW step on W");
    ema_update(&[&a], &[&rng.host(&[70, 256]).to_gpu(g).unwrap()], 0.5).unwrap();
    check("after an EMA update of A");
    w.fill_zero();
    check("after clearing W");
}

#[test]
fn matmul_bias_equals_the_product_plus_a_separate_add() {
    // Fused into the texture kernel's store (x · Wᵀ + b with >= 64 rows on lavapipe) or added
    // afterwards (other transposes, few rows): bit for bit the product followed by an add, and
    // within tolerance of the CPU reference.
    let g = gpu();
    let mut rng = Rng::new(12);
    for (sa, sb, ta, tb) in [
        (vec![100, 221], vec![512, 221], false, true),
        (vec![4, 25, 64], vec![70, 64], false, true),
        (vec![5, 64], vec![70, 64], false, true),
        (vec![64, 100], vec![64, 70], true, false),
    ] {
        let (a, b) = (rng.host(&sa), rng.host(&sb));
        let n = if tb { sb[0] } else { sb[1] };
        let bias = rng.host(&[n]);
        let (ag, bg, biasg) = (a.to_gpu(g).unwrap(), b.to_gpu(g).unwrap(), bias.to_gpu(g).unwrap());
        let got = matmul_bias(&ag, &bg, ta, tb, &biasg).unwrap().to_vec().unwrap();
        let separate = ew::add(&matmul(&ag, &bg, ta, tb).unwrap(), &biasg).unwrap().to_vec().unwrap();
        assert!(got == separate, "{sa:?} x {sb:?} ta={ta} tb={tb}: fused bias differs from product + add");
        let mut want = matmul_cpu(&a, &b, ta, tb).unwrap();
        want.data.iter_mut().enumerate().for_each(|(i, v)| *v += bias.data[i % n]);
        assert_close(&format!("matmul_bias {sa:?} x {sb:?}"), &got, &want.data);
    }
    let (a, b) = (rng.host(&[3, 4]).to_gpu(g).unwrap(), rng.host(&[5, 4]).to_gpu(g).unwrap());
    let err = matmul_bias(&a, &b, false, true, &rng.host(&[4]).to_gpu(g).unwrap()).unwrap_err();
    assert!(err.to_string().contains("bias must have shape [5]"), "{err}");
}

#[test]
fn linear_gelu_equals_the_layer_followed_by_gelu() {
    // Fused into the texture kernel's store (>= 25 rows on lavapipe) or run after the product:
    // bit for bit x · Wᵀ + b followed by the element-wise GELU, and close to the CPU's.
    let g = gpu();
    let mut rng = Rng::new(13);
    for (sa, sb) in [(vec![100, 221], vec![512, 221]), (vec![4, 25, 64], vec![70, 64]), (vec![25, 512], vec![2048, 512]), (vec![5, 64], vec![70, 64])] {
        let (a, b, bias) = (rng.host(&sa), rng.host(&sb), rng.host(&[sb[0]]));
        let (ag, bg, biasg) = (a.to_gpu(g).unwrap(), b.to_gpu(g).unwrap(), bias.to_gpu(g).unwrap());
        let got = linear_gelu(&ag, &bg, &biasg).unwrap().to_vec().unwrap();
        let separate = ew::unary(&matmul_bias(&ag, &bg, false, true, &biasg).unwrap(), Unary::Gelu).unwrap().to_vec().unwrap();
        assert!(got == separate, "{sa:?} x {sb:?}: fused GELU differs from layer + GELU");
        let mut want = matmul_cpu(&a, &b, false, true).unwrap();
        let n = sb[0];
        want.data.iter_mut().enumerate().for_each(|(i, v)| {
            let x = (*v + bias.data[i % n]) as f64;
            *v = (0.5 * x * (1.0 + (0.7978845608028654 * (x + 0.044715 * x * x * x)).tanh())) as f32;
        });
        assert_close(&format!("linear_gelu {sa:?} x {sb:?}"), &got, &want.data);
    }
    let (a, b) = (rng.host(&[3, 4]).to_gpu(g).unwrap(), rng.host(&[5, 4]).to_gpu(g).unwrap());
    let err = linear_gelu(&a, &b, &rng.host(&[4]).to_gpu(g).unwrap()).unwrap_err();
    assert!(err.to_string().contains("bias must have shape [5]"), "{err}");
}

#[test]
fn linear_gated_residual_equals_the_layer_followed_by_the_gated_residual() {
    // Fused into the texture kernel's store (>= 25 rows on lavapipe; 28- and 32-row blocks, a
    // last partial column group) or run after the product: bit for bit x · Wᵀ + b followed by
    // the gated residual kernel, and close to the CPU's base + (x · Wᵀ + b) · gate.
    let g = gpu();
    let mut rng = Rng::new(14);
    for (sa, n) in [(vec![1, 25, 512], 512), (vec![2, 25, 64], 70), (vec![32, 25, 128], 128), (vec![2, 3, 64], 70)] {
        let (b_items, rows) = (sa[0], sa[0] * sa[1]);
        let (x, w, bias) = (rng.host(&sa), rng.host(&[n, sa[2]]), rng.host(&[n]));
        let (base, gate) = (rng.host(&[sa[0], sa[1], n]), rng.host(&[b_items, n]));
        let [xg, wg, biasg, baseg, gateg] = [&x, &w, &bias, &base, &gate].map(|t| t.to_gpu(g).unwrap());
        let got = linear_gated_residual(&xg, &wg, &biasg, &baseg, &gateg).unwrap().to_vec().unwrap();
        let separate = gated_residual(&baseg, &matmul_bias(&xg, &wg, false, true, &biasg).unwrap(), &gateg).unwrap().to_vec().unwrap();
        assert!(got == separate, "{sa:?} x [{n}, ..]: the fused gated residual differs from layer + gated residual");
        let product = matmul_cpu(&x, &w, false, true).unwrap();
        let tokens = rows / b_items;
        let want: Vec<f32> = (0..rows * n).map(|i| {
            let (row, col) = (i / n, i % n);
            base.data[i] + (product.data[i] + bias.data[col]) * gate.data[(row / tokens) * n + col]
        }).collect();
        assert_close(&format!("linear_gated_residual {sa:?} x [{n}, ..]"), &got, &want);
    }
    let (x, w, bias) = (rng.host(&[1, 3, 4]).to_gpu(g).unwrap(), rng.host(&[5, 4]).to_gpu(g).unwrap(), rng.host(&[5]).to_gpu(g).unwrap());
    let err = linear_gated_residual(&x, &w, &bias, &rng.host(&[1, 3, 4]).to_gpu(g).unwrap(), &rng.host(&[1, 5]).to_gpu(g).unwrap()).unwrap_err();
    assert!(err.to_string().contains("base [1, 3, 4] must have the product's shape [1, 3, 5]"), "{err}");
    let err = linear_gated_residual(&x, &w, &bias, &rng.host(&[1, 3, 5]).to_gpu(g).unwrap(), &rng.host(&[2, 5]).to_gpu(g).unwrap()).unwrap_err();
    assert!(err.to_string().contains("the gate [B, 5]"), "{err}");
}

#[test]
fn matmul_larger_than_one_tile() {
    let g = gpu();
    let mut rng = Rng::new(2);
    let (a, b) = (rng.host(&[70, 150]), rng.host(&[150, 133]));
    let want = matmul_cpu(&a, &b, false, false).unwrap();
    for flavor in [KernelFlavor::Cpu, KernelFlavor::Gpu] {
        let got = matmul_with(&a.to_gpu(g).unwrap(), &b.to_gpu(g).unwrap(), false, false, flavor).unwrap();
        assert_close(&format!("{flavor:?}"), &got.to_vec().unwrap(), &want.data);
    }
}

/// GPU `op(a)·op(b)` with the given kernel variant against the CPU reference.
fn check_matmul(what: &str, rng: &mut Rng, (m, n, k): (usize, usize, usize), (ta, tb): (bool, bool), flavor: KernelFlavor) {
    let a = rng.host(&if ta { [k, m] } else { [m, k] });
    let b = rng.host(&if tb { [n, k] } else { [k, n] });
    let want = matmul_cpu(&a, &b, ta, tb).unwrap();
    let got = matmul_with(&a.to_gpu(gpu()).unwrap(), &b.to_gpu(gpu()).unwrap(), ta, tb, flavor).unwrap();
    assert_eq!(got.shape(), &[m, n]);
    assert_close(&format!("{what} {m}x{n}x{k} ta={ta} tb={tb} {flavor:?}"), &got.to_vec().unwrap(), &want.data);
}

#[test]
fn vec4_matmul_at_large_aligned_shapes() {
    // K and N multiples of 4 (the vec4 kernel lavapipe uses), N = 516 not a multiple of the
    // 256-wide block, so the last block column is partial.
    let mut rng = Rng::new(6);
    for transposes in [(false, false), (false, true), (true, false), (true, true)] {
        check_matmul("large aligned", &mut rng, (320, 516, 300), transposes, KernelFlavor::Cpu);
    }
}

#[test]
fn matmul_at_the_dit_d512_shapes() {
    // Four windows of 25 tokens; the products of one training step of DitConfig::D512: input
    // projection (K = 221: the unaligned fallback), qkv, MLP, the adaLN vector of one window
    // (M = 1: the 4-row kernel), and the weight and input gradients of fc1.
    let DitConfig { features, tokens, d_model: d, mlp_hidden: h, .. } = DitConfig::D512;
    let rows = 4 * tokens;
    let mut rng = Rng::new(7);
    let cases = [
        ("input projection", (rows, d, features), (false, true)),
        ("qkv", (rows, 3 * d, d), (false, true)),
        ("fc1", (rows, h, d), (false, true)),
        ("fc2", (rows, d, h), (false, true)),
        ("adaLN of one window", (1, 6 * d, d), (false, true)),
        ("fc1 weight gradient", (h, d, rows), (true, false)),
        ("fc1 input gradient", (rows, d, h), (false, false)),
    ];
    for (what, mnk, transposes) in cases {
        check_matmul(what, &mut rng, mnk, transposes, gpu().flavor());
    }
}

/// True when [`assert_close`] rejects `got` against `want`.
fn check_fails(got: &[f32], want: &[f32]) -> bool {
    std::panic::catch_unwind(|| assert_close("broken kernel", got, want)).is_err()
}

#[test]
fn broken_kernel_output_fails_the_gpu_vs_cpu_check() {
    let g = gpu();
    let mut rng = Rng::new(8);
    let (a, b) = (rng.host(&[20, 12]), rng.host(&[12, 36]));
    let want = matmul_cpu(&a, &b, false, false).unwrap().data;
    let (ag, bg) = (a.to_gpu(g).unwrap(), b.to_gpu(g).unwrap());
    let healthy = hoi_gpu::gpu::ops::matmul::matmul(&ag, &bg, false, false).unwrap();
    assert!(!check_fails(&healthy.to_vec().unwrap(), &want), "the healthy kernel passes");
    // A kernel writing NaN everywhere: the matmul run on a NaN operand, on the GPU.
    let nan_a = HostTensor::new(&[20, 12], vec![f32::NAN; 240]).unwrap().to_gpu(g).unwrap();
    let all_nan = hoi_gpu::gpu::ops::matmul::matmul(&nan_a, &bg, false, false).unwrap().to_vec().unwrap();
    assert!(all_nan.iter().all(|v| v.is_nan()));
    assert!(check_fails(&all_nan, &want), "NaN everywhere must fail");
    // One NaN, one infinity, one element off by 1e-3 relative (ten times the tolerance): the GPU
    // output plus a one-hot error tensor, added on the GPU.
    for (index, error) in [(0, f32::NAN), (371, f32::INFINITY), (719, 1e-3 * (1.0 + want[719].abs()))] {
        let mut one_hot = vec![0.0; 720];
        one_hot[index] = error;
        let delta = HostTensor::new(&[20, 36], one_hot).unwrap().to_gpu(g).unwrap();
        let broken = ew::add(&healthy, &delta).unwrap().to_vec().unwrap();
        assert!(check_fails(&broken, &want), "one wrong element ({error} at {index}) must fail");
    }
}

#[test]
fn unary_ops_and_their_backwards() {
    let g = gpu();
    let mut rng = Rng::new(3);
    let x = rng.host(&[5, 67]).map(|v| v * 6.0);
    let dy = rng.host(&[5, 67]);
    let ops = [Unary::Relu, Unary::Gelu, Unary::Silu, Unary::Abs, Unary::Square, Unary::Affine { alpha: -1.5, beta: 0.25 }, Unary::Tanh, Unary::QuickGelu, Unary::GeluErf, Unary::Exp];
    let (xg, dyg) = (x.to_gpu(g).unwrap(), dy.to_gpu(g).unwrap());
    for op in ops {
        let got = ew::unary(&xg, op).unwrap().to_vec().unwrap();
        assert_close(&format!("{op:?}"), &got, &ew::unary_cpu(&x, op).data);
        let got = ew::unary_backward(&xg, &dyg, op).unwrap().to_vec().unwrap();
        assert_close(&format!("{op:?} backward"), &got, &ew::unary_backward_cpu(&x, &dy, op).data);
    }
}

/// The flat-texture kernels (CPU adapters, a unary pipeline per op) and the buffer kernels (GPUs)
/// give the same values, bit for bit, and the CPU reference's, on tensors large enough for the texture kernels: one
/// ending mid-texel, one over several texture rows and dispatch groups.
#[test]
fn elementwise_texture_and_buffer_kernels_agree() {
    let g = gpu();
    let mut rng = Rng::new(31);
    let bits = |t: hoi_gpu::gpu::Tensor| t.to_vec().unwrap().iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    for shape in [&[16387][..], &[5, 13001]] {
        let (x, dy) = (rng.host(shape).map(|v| v * 6.0), rng.host(shape));
        let (xg, dyg) = (x.to_gpu(g).unwrap(), dy.to_gpu(g).unwrap());
        // Every op: each has its own texture pipeline.
        for op in [Unary::Relu, Unary::Gelu, Unary::Silu, Unary::Abs, Unary::Square, Unary::Affine { alpha: -1.5, beta: 0.25 }, Unary::Tanh, Unary::QuickGelu, Unary::GeluErf, Unary::Exp] {
            let [tex, buf] = [KernelFlavor::Cpu, KernelFlavor::Gpu].map(|f| ew::unary_for(&xg, op, f).unwrap());
            assert_close(&format!("{op:?} {shape:?}"), &tex.to_vec().unwrap(), &ew::unary_cpu(&x, op).data);
            assert_eq!(bits(tex), bits(buf), "{op:?} {shape:?}: the kernel families differ");
            let [tex, buf] = [KernelFlavor::Cpu, KernelFlavor::Gpu].map(|f| ew::unary_backward_for(&xg, &dyg, op, f).unwrap());
            assert_close(&format!("{op:?} backward {shape:?}"), &tex.to_vec().unwrap(), &ew::unary_backward_cpu(&x, &dy, op).data);
            assert_eq!(bits(tex), bits(buf), "{op:?} backward {shape:?}: the kernel families differ");
        }
        for op in [Binary::Add, Binary::Sub, Binary::Mul] {
            let [tex, buf] = [KernelFlavor::Cpu, KernelFlavor::Gpu].map(|f| ew::binary_for(&xg, &dyg, op, f).unwrap());
            assert_close(&format!("{op:?} {shape:?}"), &tex.to_vec().unwrap(), &ew::binary_cpu(&x, &dy, op).unwrap().data);
            assert_eq!(bits(tex), bits(buf), "{op:?} {shape:?}: the kernel families differ");
        }
    }
}

/// Operands whose sizes other than 1 are one run of the output's dimensions (the loss weights
/// [F] and the per-window noise factors [B, 1, 1] over [B, T, F], a scalar's gradient spread
/// over a tensor) take the repeating flat-texture kernel on CPU adapters, with the buffer
/// kernel's values bit for bit and the CPU reference's; other broadcasts do not take it. Its
/// own context, so that no other test's dispatches land in the profile.
#[test]
fn repeating_broadcasts_take_the_texture_kernel_with_the_buffer_kernels_values() {
    let g = &Gpu::new().unwrap();
    let mut rng = Rng::new(37);
    let ran_repeating = |run: &dyn Fn(KernelFlavor) -> hoi_gpu::gpu::Tensor| {
        g.start_profile().unwrap();
        let tex = run(KernelFlavor::Cpu);
        let repeating = g.finish_profile().unwrap().iter().any(|r| r.kernel == "binary_repeating");
        (tex, run(KernelFlavor::Gpu), repeating)
    };
    let cases: [(&[usize], &[usize], bool); 7] = [
        (&[32, 25, 221], &[221], true), (&[221], &[8, 10, 221], true), (&[1, 1], &[90, 221], true), (&[90, 1, 221], &[1, 221], true),
        (&[32, 25, 221], &[32, 1, 1], true), (&[3, 50, 11, 13], &[1, 50, 1, 1], true), (&[90, 1, 221], &[90, 2, 1], false),
    ];
    for (sa, sb, repeating) in cases {
        let (a, b) = (rng.host(sa), rng.host(sb));
        let (ag, bg) = (a.to_gpu(g).unwrap(), b.to_gpu(g).unwrap());
        for op in [Binary::Add, Binary::Sub, Binary::Mul] {
            let (tex, buf, took) = ran_repeating(&|f| ew::binary_for(&ag, &bg, op, f).unwrap());
            assert_eq!(took, repeating, "{op:?} {sa:?} {sb:?}: repeating kernel taken");
            assert_close(&format!("{op:?} {sa:?} {sb:?}"), &tex.to_vec().unwrap(), &ew::binary_cpu(&a, &b, op).unwrap().data);
            assert_eq!(bits(&tex.to_vec().unwrap()), bits(&buf.to_vec().unwrap()), "{op:?} {sa:?} {sb:?}: the kernel families differ");
        }
    }
    for (sx, shape, repeating) in [(&[1][..], &[32, 25, 221][..], true), (&[1, 1, 221], &[32, 25, 221], true), (&[32, 1, 1], &[32, 25, 221], true), (&[90, 1, 221], &[90, 3, 221], false)] {
        let x = rng.host(sx);
        let xg = x.to_gpu(g).unwrap();
        let (tex, buf, took) = ran_repeating(&|f| ew::broadcast_to_for(&xg, shape, f).unwrap());
        assert_eq!(took, repeating, "broadcast_to {sx:?} -> {shape:?}: repeating kernel taken");
        assert_close(&format!("broadcast_to {sx:?} -> {shape:?}"), &tex.to_vec().unwrap(), &ew::broadcast_to_cpu(&x, shape).unwrap().data);
        assert_eq!(bits(&tex.to_vec().unwrap()), bits(&buf.to_vec().unwrap()), "broadcast_to {sx:?} -> {shape:?}: the kernel families differ");
    }
}

#[test]
fn gelu_survives_extreme_inputs() {
    let g = gpu();
    let x = HostTensor::new(&[4], vec![-1e30, -50.0, 50.0, 1e30]).unwrap();
    let got = ew::unary(&x.to_gpu(g).unwrap(), Unary::Gelu).unwrap().to_vec().unwrap();
    assert!(got.iter().all(|v| v.is_finite()), "{got:?}");
    assert_eq!(got[1], 0.0);
    assert_eq!(got[2], 50.0);
}

#[test]
fn quick_gelu_and_exact_gelu_golden_values() {
    // x / (1 + exp(-1.702 x)) and x (1 + erf(x / √2)) / 2, computed in Python (math.exp, math.erf).
    let x = HostTensor::new(&[4], vec![-3.0, -1.0, 0.5, 2.0]).unwrap();
    let quick = [-0.018_071_31, -0.154_204_23, 0.350_388_44, 1.935_658_6];
    let exact = [-0.004_049_694, -0.158_655_25, 0.345_731_23, 1.954_499_7];
    for (op, want) in [(Unary::QuickGelu, quick), (Unary::GeluErf, exact)] {
        let got = ew::unary(&x.to_gpu(gpu()).unwrap(), op).unwrap().to_vec().unwrap();
        let tol = Tolerance::new(1e-6, 1e-6);
        assert_close_tol(&format!("{op:?} gpu"), &got, &want, tol);
        assert_close_tol(&format!("{op:?} cpu"), &ew::unary_cpu(&x, op).data, &want, tol);
    }
}

#[test]
fn broadcasting_binary_ops() {
    let g = gpu();
    let mut rng = Rng::new(4);
    // Every path of the kernel: same shape (whole invocations and a partial last one), a last
    // dimension that is a multiple of 4 (strided straight-line path, with stride 1 and 0), and
    // the element-by-element loop.
    let shapes: [(&[usize], &[usize]); 8] = [
        (&[4, 5, 6], &[4, 5, 6]), (&[7, 5], &[7, 5]), (&[3, 8], &[8]), (&[2, 4, 8], &[2, 1, 8]), (&[2, 3, 4], &[3, 1]),
        (&[4, 5, 6], &[6]), (&[4, 1, 6], &[5, 1]), (&[1], &[3, 2]),
    ];
    for (sa, sb) in shapes {
        let (a, b) = (rng.host(sa), rng.host(sb));
        for op in [Binary::Add, Binary::Sub, Binary::Mul] {
            let got = ew::binary(&a.to_gpu(g).unwrap(), &b.to_gpu(g).unwrap(), op).unwrap();
            let want = ew::binary_cpu(&a, &b, op).unwrap();
            assert_eq!(got.shape(), &want.shape[..]);
            assert_close(&format!("{op:?} {sa:?} {sb:?}"), &got.to_vec().unwrap(), &want.data);
        }
    }
    let x = rng.host(&[3, 1, 2]);
    let got = ew::broadcast_to(&x.to_gpu(g).unwrap(), &[2, 3, 4, 2]).unwrap().to_vec().unwrap();
    assert_close("broadcast_to", &got, &ew::broadcast_to_cpu(&x, &[2, 3, 4, 2]).unwrap().data);
    assert!(ew::binary(&a_gpu(&[2, 3]), &a_gpu(&[4]), Binary::Add).is_err(), "incompatible shapes are an error");
}

fn a_gpu(shape: &[usize]) -> hoi_gpu::gpu::Tensor {
    hoi_gpu::gpu::Tensor::zeros(gpu(), shape).unwrap()
}

use hoi_gpu::gpu::ops::{attention, norm, reduce, shape};

#[test]
fn reductions_match_cpu() {
    let g = gpu();
    let mut rng = Rng::new(10);
    let x = rng.host(&[3, 4, 5]);
    let xg = x.to_gpu(g).unwrap();
    for axis in 0..3 {
        for keepdim in [false, true] {
            let got = reduce::sum(&xg, axis, keepdim).unwrap();
            let want = reduce::reduce_axis_cpu(&x, axis, keepdim, false).unwrap();
            assert_eq!(got.shape(), &want.shape[..]);
            assert_close(&format!("sum {axis}"), &got.to_vec().unwrap(), &want.data);
            let got = reduce::mean(&xg, axis, keepdim).unwrap().to_vec().unwrap();
            assert_close(&format!("mean {axis}"), &got, &reduce::reduce_axis_cpu(&x, axis, keepdim, true).unwrap().data);
        }
    }
    for target in [vec![3, 1, 5], vec![4, 1], vec![5], vec![1, 1, 1]] {
        let got = reduce::sum_to(&xg, &target).unwrap().to_vec().unwrap();
        assert_close(&format!("sum_to {target:?}"), &got, &reduce::sum_to_cpu(&x, &target).unwrap().data);
    }
    // A full reduction bigger than one workgroup pass, exercising both tree passes.
    let big = rng.host(&[70_001]);
    let want: f64 = big.data.iter().map(|&v| v as f64).sum();
    let got = reduce::sum_all(&big.to_gpu(g).unwrap()).unwrap().to_scalar().unwrap();
    assert!((got as f64 - want).abs() < 1e-4 * want.abs().max(1.0) * 10.0, "sum_all {got} vs {want}");
    let got = reduce::mean_all(&big.to_gpu(g).unwrap()).unwrap().to_scalar().unwrap();
    assert!((got as f64 - want / 70_001.0).abs() < 1e-6, "mean_all");
}

#[test]
fn softmax_and_layer_norm_match_cpu() {
    let g = gpu();
    let mut rng = Rng::new(11);
    let x = rng.host(&[2, 3, 37]).map(|v| v * 4.0);
    let xg = x.to_gpu(g).unwrap();
    assert_close("softmax", &norm::softmax(&xg).unwrap().to_vec().unwrap(), &norm::softmax_cpu(&x).unwrap().data);
    let (gamma, beta) = (rng.host(&[37]), rng.host(&[37]));
    let ln = norm::layer_norm(&xg, None, 1e-6).unwrap();
    assert_close("layer norm", &ln.y.to_vec().unwrap(), &norm::layer_norm_cpu(&x, None, 1e-6).unwrap().data);
    let (gg, bg) = (gamma.to_gpu(g).unwrap(), beta.to_gpu(g).unwrap());
    let ln = norm::layer_norm(&xg, Some((&gg, &bg)), 1e-5).unwrap();
    assert_close("affine layer norm", &ln.y.to_vec().unwrap(), &norm::layer_norm_cpu(&x, Some((&gamma, &beta)), 1e-5).unwrap().data);
    assert!(norm::layer_norm_modulate(&xg, &gg, &bg, 1e-6).is_err(), "scale must be [B, D]");
}

/// The fused adaLN layer norm against the CPU layer norm followed by the CPU modulation; the gated
/// residual's kernels take 4 elements per invocation: rows whose length is a multiple of 4 take
/// the shared-row path, others (and the tail) the element-by-element one.
#[test]
fn layer_norm_modulate_and_gated_residual_match_cpu() {
    let g = gpu();
    let mut rng = Rng::new(12);
    for (b, t, d) in [(2, 3, 37), (3, 5, 8), (1, 1, 3), (2, 25, 64)] {
        let (x, v) = (rng.host(&[b, t, d]).map(|v| v * 3.0 + 0.5), rng.host(&[b, t, d]));
        let (scale, shift) = (rng.host(&[b, d]), rng.host(&[b, d]));
        let got = norm::layer_norm_modulate(&x.to_gpu(g).unwrap(), &scale.to_gpu(g).unwrap(), &shift.to_gpu(g).unwrap(), 1e-6).unwrap().y.to_vec().unwrap();
        let want = norm::modulate_cpu(&norm::layer_norm_cpu(&x, None, 1e-6).unwrap(), &scale, &shift).unwrap();
        assert_close(&format!("layer norm modulate [{b},{t},{d}]"), &got, &want.data);
        let got = norm::gated_residual(&x.to_gpu(g).unwrap(), &v.to_gpu(g).unwrap(), &scale.to_gpu(g).unwrap()).unwrap().to_vec().unwrap();
        assert_close(&format!("gated residual [{b},{t},{d}]"), &got, &norm::gated_residual_cpu(&x, &v, &scale).unwrap().data);
    }
    let (x, gate) = (rng.host(&[2, 3, 8]).to_gpu(g).unwrap(), rng.host(&[2, 8]).to_gpu(g).unwrap());
    assert!(norm::gated_residual(&x, &rng.host(&[2, 4, 8]).to_gpu(g).unwrap(), &gate).is_err(), "base and v must agree");
    assert!(norm::gated_residual(&x, &x, &rng.host(&[3, 8]).to_gpu(g).unwrap()).is_err(), "gate must be [B, D]");
}

/// The gated residual and its input gradient from flat textures (CPU adapters) equal the buffer
/// kernels' bit for bit and the CPU reference, with rows of a multiple of 4 and not.
#[test]
fn gated_residual_texture_and_buffer_kernels_agree() {
    let g = gpu();
    let mut rng = Rng::new(32);
    let bits = |t: &hoi_gpu::gpu::Tensor| t.to_vec().unwrap().iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    for (b, t, d) in [(2, 25, 512), (3, 25, 223)] {
        let (x, v, dy, gate) = (rng.host(&[b, t, d]), rng.host(&[b, t, d]), rng.host(&[b, t, d]), rng.host(&[b, d]));
        let (xg, vg, dyg, gg) = (x.to_gpu(g).unwrap(), v.to_gpu(g).unwrap(), dy.to_gpu(g).unwrap(), gate.to_gpu(g).unwrap());
        let [tex, buf] = [KernelFlavor::Cpu, KernelFlavor::Gpu].map(|f| norm::gated_residual_for(&xg, &vg, &gg, f).unwrap());
        assert_close(&format!("gated residual [{b},{t},{d}]"), &tex.to_vec().unwrap(), &norm::gated_residual_cpu(&x, &v, &gate).unwrap().data);
        assert_eq!(bits(&tex), bits(&buf), "gated residual [{b},{t},{d}]: the kernel families differ");
        let [(tex, tex_dgate), (buf, buf_dgate)] = [KernelFlavor::Cpu, KernelFlavor::Gpu].map(|f| norm::gated_residual_backward_for(&vg, &gg, &dyg, f).unwrap());
        let zeros = HostTensor::zeros(&[b, t, d]);
        assert_close(&format!("dv [{b},{t},{d}]"), &tex.to_vec().unwrap(), &norm::gated_residual_cpu(&zeros, &dy, &gate).unwrap().data);
        assert_eq!(bits(&tex), bits(&buf), "dv [{b},{t},{d}]: the kernel families differ");
        // dgate = Σ_t dy · v per (item, feature).
        let mut dgate_want = vec![0.0f32; b * d];
        for (i, (&dyi, &vi)) in dy.data.iter().zip(&v.data).enumerate() {
            dgate_want[(i / (t * d)) * d + i % d] += dyi * vi;
        }
        assert_close(&format!("dgate [{b},{t},{d}]"), &tex_dgate.to_vec().unwrap(), &dgate_want);
        assert_eq!(bits(&tex_dgate), bits(&buf_dgate), "dgate [{b},{t},{d}]: the kernel families differ");
    }
}

/// CPU reference of the layer norm's input gradient: rstd · (g − mean(g) − x̂ · mean(g · x̂)) with
/// g = dy · factor (1, gamma, or 1 + scale of the row's item), in f64.
fn layer_norm_dx_cpu(x: &HostTensor, dy: &HostTensor, factor: impl Fn(usize, usize) -> f64, eps: f64) -> Vec<f32> {
    let dim = *x.shape.last().unwrap();
    let mut dx = Vec::with_capacity(x.numel());
    for (r, (xr, dyr)) in x.data.chunks(dim).zip(dy.data.chunks(dim)).enumerate() {
        let mean = xr.iter().map(|&v| v as f64).sum::<f64>() / dim as f64;
        let rstd = 1.0 / (xr.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / dim as f64 + eps).sqrt();
        let xh: Vec<f64> = xr.iter().map(|&v| (v as f64 - mean) * rstd).collect();
        let g: Vec<f64> = dyr.iter().enumerate().map(|(j, &d)| d as f64 * factor(r, j)).collect();
        let mean_g = g.iter().sum::<f64>() / dim as f64;
        let mean_gx = g.iter().zip(&xh).map(|(a, b)| a * b).sum::<f64>() / dim as f64;
        dx.extend(g.iter().zip(&xh).map(|(gj, xj)| (rstd * (gj - mean_g - xj * mean_gx)) as f32));
    }
    dx
}

/// The layer norm's row kernels (CPU adapters: x and dy from flat textures, workgroups of 8
/// rows) equal the per-row buffer kernels bit for bit (same sums in the same order) and the CPU,
/// forward and input gradient in all three forms and the modulation's gradients: one window of 512 features (batch-1
/// sampling: 4 workgroups, the last one partial), rows of 21 texels (rows straddle texture rows),
/// and a row length that is no multiple of 4 and a tensor below the row kernels' size, which
/// keep the buffer kernel.
#[test]
fn layer_norm_row_kernels_match_the_buffer_kernels_and_cpu() {
    let g = &Gpu::new().unwrap();
    let mut rng = Rng::new(33);
    for ((b, t, d), textured) in [((1, 25, 512), true), ((3, 25, 84), true), ((4, 50, 37), false), ((2, 20, 36), false)] {
        let (x, dy) = (rng.host(&[b, t, d]).map(|v| v * 3.0 + 0.5), rng.host(&[b, t, d]));
        let (scale, shift) = (rng.host(&[b, d]), rng.host(&[b, d]));
        let (xg, dyg, sg, hg) = (x.to_gpu(g).unwrap(), dy.to_gpu(g).unwrap(), scale.to_gpu(g).unwrap(), shift.to_gpu(g).unwrap());
        let (gamma, beta) = (rng.host(&[d]), rng.host(&[d]));
        let (gg, bg) = (gamma.to_gpu(g).unwrap(), beta.to_gpu(g).unwrap());
        let rows = HostTensor::new(&[b * t, d], x.data.clone()).unwrap();
        // dscale = Σ_t dy · x̂ and dshift = Σ_t dy per (item, feature), x̂ from the CPU layer norm.
        let xhat = norm::layer_norm_cpu(&x, None, 1e-6).unwrap();
        let (mut dscale_want, mut dshift_want) = (vec![0.0f32; b * d], vec![0.0f32; b * d]);
        for (i, (&g, &xh)) in dy.data.iter().zip(&xhat.data).enumerate() {
            let c = (i / (t * d)) * d + i % d;
            dscale_want[c] += g * xh;
            dshift_want[c] += g;
        }
        let want = [
            norm::modulate_cpu(&norm::layer_norm_cpu(&x, None, 1e-6).unwrap(), &scale, &shift).unwrap().data,
            layer_norm_dx_cpu(&x, &dy, |r, j| 1.0 + scale.data[(r / t) * d + j] as f64, 1e-6),
            dscale_want,
            dshift_want,
            norm::layer_norm_cpu(&rows, Some((&gamma, &beta)), 1e-5).unwrap().data,
            layer_norm_dx_cpu(&x, &dy, |_, j| gamma.data[j] as f64, 1e-5),
            norm::layer_norm_cpu(&rows, None, 1e-5).unwrap().data,
            layer_norm_dx_cpu(&x, &dy, |_, _| 1.0, 1e-5),
        ];
        let forms = ["modulate", "modulate dx", "dscale", "dshift", "affine", "affine dx", "plain", "plain dx"];
        let outputs = |flavor: KernelFlavor| -> Vec<Vec<f32>> {
            g.start_profile().unwrap();
            let modulated = norm::layer_norm_modulate_for(&xg, &sg, &hg, 1e-6, flavor).unwrap();
            let (dx_mod, dscale, dshift) = norm::layer_norm_modulate_backward_for(&xg, &modulated.stats, &sg, &dyg, flavor).unwrap();
            let (x_rows, dy_rows) = (xg.reshape(&[b * t, d]).unwrap(), dyg.reshape(&[b * t, d]).unwrap());
            let affine = norm::layer_norm_for(&x_rows, Some((&gg, &bg)), 1e-5, flavor).unwrap();
            let dx_affine = norm::layer_norm_backward_for(&x_rows, &affine.stats, Some(&gg), &dy_rows, flavor).unwrap();
            let plain = norm::layer_norm_for(&x_rows, None, 1e-5, flavor).unwrap();
            let dx_plain = norm::layer_norm_backward_for(&x_rows, &plain.stats, None, &dy_rows, flavor).unwrap();
            let ran: Vec<&str> = g.finish_profile().unwrap().iter().map(|r| r.kernel).collect();
            // Three forms forward and backward, one modulation gradient: all on the row kernels
            // or none.
            let count = |entry: &str| ran.iter().filter(|k| **k == entry).count();
            let want = if flavor == KernelFlavor::Cpu && textured { [3, 3, 1] } else { [0; 3] };
            assert_eq!(["layer_norm_rows", "layer_norm_backward_rows", "layer_norm_param_grads_rows"].map(count), want, "[{b},{t},{d}] {flavor:?}: ran {ran:?}");
            [&modulated.y, &dx_mod, &dscale, &dshift, &affine.y, &dx_affine, &plain.y, &dx_plain].map(|t| t.to_vec().unwrap()).into()
        };
        let (tex, buf) = (outputs(KernelFlavor::Cpu), outputs(KernelFlavor::Gpu));
        for (i, form) in forms.iter().enumerate() {
            assert_close(&format!("{form} [{b},{t},{d}]"), &tex[i], &want[i]);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
            assert_eq!(bits(&tex[i]), bits(&buf[i]), "{form} [{b},{t},{d}]: the kernel families differ");
        }
    }
}

#[test]
fn attention_with_and_without_mask_matches_cpu() {
    let g = gpu();
    let mut rng = Rng::new(12);
    let (b, t, d, heads) = (2, 5, 12, 3);
    let qkv = rng.host(&[b, t, 3 * d]).map(|v| v * 2.0);
    let mask = HostTensor::new(&[b, t], vec![1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0]).unwrap();
    let (qg, mg) = (qkv.to_gpu(g).unwrap(), mask.to_gpu(g).unwrap());
    // Both forward kernels on this adapter: qkv from a texture (CPU adapters) and from its buffer.
    for flavor in [KernelFlavor::Cpu, KernelFlavor::Gpu] {
        let got = attention::attention_for(&qg, heads, None, false, flavor).unwrap();
        assert_close(&format!("{flavor:?} attention"), &got.y.to_vec().unwrap(), &attention::attention_cpu(&qkv, heads, None).unwrap().data);
        let got = attention::attention_for(&qg, heads, Some(&mg), false, flavor).unwrap();
        assert_close(&format!("{flavor:?} masked attention"), &got.y.to_vec().unwrap(), &attention::attention_cpu(&qkv, heads, Some(&mask)).unwrap().data);
    }
    // Without the probabilities (sampling) the same output, bit for bit.
    for flavor in [KernelFlavor::Cpu, KernelFlavor::Gpu] {
        let with = attention::attention_for(&qg, heads, Some(&mg), false, flavor).unwrap().y.to_vec().unwrap();
        assert_eq!(attention::attention_output_for(&qg, heads, Some(&mg), false, flavor).unwrap().to_vec().unwrap(), with, "{flavor:?}");
    }
    // Same arithmetic in the same order: the two kernels agree bit for bit, probabilities too.
    let (tex, buf) = (attention::attention_for(&qg, heads, Some(&mg), false, KernelFlavor::Cpu).unwrap(), attention::attention_for(&qg, heads, Some(&mg), false, KernelFlavor::Gpu).unwrap());
    assert_eq!((tex.y.to_vec().unwrap(), tex.probs.to_vec().unwrap()), (buf.y.to_vec().unwrap(), buf.probs.to_vec().unwrap()));
    // And so do the two backward kernel pairs (the gradients themselves are checked by finite
    // differences in gpu_tape).
    let dy = rng.host(&[b, t, d]).to_gpu(g).unwrap();
    let grads = |flavor| attention::attention_backward_for(&qg, &buf.probs, &dy, heads, flavor).unwrap().to_vec().unwrap();
    let (tex_grad, buf_grad) = (grads(KernelFlavor::Cpu), grads(KernelFlavor::Gpu));
    assert!(tex_grad.iter().any(|v| *v != 0.0), "the backward wrote no gradient");
    assert_eq!(tex_grad, buf_grad, "the texture and buffer backward kernels differ");
    // Beyond 32 tokens the general kernel, with and without the probabilities.
    let long = rng.host(&[1, 40, 3 * d]).map(|v| v * 2.0);
    let long_gpu = long.to_gpu(g).unwrap();
    let want = attention::attention_cpu(&long, heads, None).unwrap().data;
    for flavor in [KernelFlavor::Cpu, KernelFlavor::Gpu] {
        assert_close(&format!("{flavor:?} attention over 40 tokens"), &attention::attention_for(&long_gpu, heads, None, false, flavor).unwrap().y.to_vec().unwrap(), &want);
        assert_close(&format!("{flavor:?} attention output over 40 tokens"), &attention::attention_output_for(&long_gpu, heads, None, false, flavor).unwrap().to_vec().unwrap(), &want);
    }
    assert!(attention::attention(&qg, 5, None).is_err(), "12 features do not split into 5 heads");
    assert!(attention::attention(&qg, 2, None).is_err(), "heads of 6 features are not a multiple of 4");
}

/// dqkv of attention (no mask) in f64: dV = Pᵀ·dO, dP = dO·Vᵀ, dS = P ∘ (dP − rowsum(P ∘ dP)),
/// dQ = scale·dS·K, dK = scale·dSᵀ·Q, per batch item and head.
fn attention_backward_f64(qkv: &HostTensor, dy: &HostTensor, heads: usize) -> Vec<f32> {
    let (b, t, d) = (qkv.shape[0], qkv.shape[1], qkv.shape[2] / 3);
    let hd = d / heads;
    let scale = 1.0 / (hd as f64).sqrt();
    let at = |bi: usize, ti: usize, part: usize, h: usize, c: usize| qkv.data[(bi * t + ti) * 3 * d + part * d + h * hd + c] as f64;
    let mut out = vec![0.0f64; qkv.data.len()];
    for bi in 0..b {
        for h in 0..heads {
            let dot = |i: usize, pa: usize, j: usize, pb: usize| (0..hd).map(|c| at(bi, i, pa, h, c) * at(bi, j, pb, h, c)).sum::<f64>();
            let dout = |i: usize, c: usize| dy.data[(bi * t + i) * d + h * hd + c] as f64;
            for i in 0..t {
                let s: Vec<f64> = (0..t).map(|j| dot(i, 0, j, 1) * scale).collect();
                let mx = s.iter().cloned().fold(f64::MIN, f64::max);
                let e: Vec<f64> = s.iter().map(|x| (x - mx).exp()).collect();
                let total: f64 = e.iter().sum();
                let p: Vec<f64> = e.iter().map(|x| x / total).collect();
                let dp: Vec<f64> = (0..t).map(|j| (0..hd).map(|c| dout(i, c) * at(bi, j, 2, h, c)).sum()).collect();
                let weighted: f64 = p.iter().zip(&dp).map(|(a, b)| a * b).sum();
                for j in 0..t {
                    let ds = p[j] * (dp[j] - weighted);
                    for c in 0..hd {
                        out[(bi * t + i) * 3 * d + h * hd + c] += scale * ds * at(bi, j, 1, h, c);
                        out[(bi * t + j) * 3 * d + d + h * hd + c] += scale * ds * at(bi, i, 0, h, c);
                        out[(bi * t + j) * 3 * d + 2 * d + h * hd + c] += p[j] * dout(i, c);
                    }
                }
            }
        }
    }
    out.into_iter().map(|v| v as f32).collect()
}

#[test]
fn attention_backward_matches_an_f64_reference_short_and_long() {
    // Up to 32 tokens the short kernels (rows of P and dS in the invocation), beyond them the
    // general ones, each in both kernel families.
    let g = gpu();
    let mut rng = Rng::new(15);
    for (b, t, d, heads) in [(2, 5, 16, 2), (1, 40, 16, 2)] {
        let qkv = rng.host(&[b, t, 3 * d]);
        let dy = rng.host(&[b, t, d]);
        let (qg, dyg) = (qkv.to_gpu(g).unwrap(), dy.to_gpu(g).unwrap());
        let want = attention_backward_f64(&qkv, &dy, heads);
        for flavor in [KernelFlavor::Cpu, KernelFlavor::Gpu] {
            let probs = attention::attention_for(&qg, heads, None, false, flavor).unwrap().probs;
            let got = attention::attention_backward_for(&qg, &probs, &dyg, heads, flavor).unwrap().to_vec().unwrap();
            assert_close(&format!("{flavor:?} attention backward, {t} tokens"), &got, &want);
        }
    }
}

#[test]
fn sum_rows_from_the_operand_texture_equals_sum_to() {
    // A bias gradient: from x's operand texture on CPU adapters (the packed one where a row is
    // not whole texels: 221 columns), sum_to elsewhere and below 16 rows; bit for bit the same.
    let g = gpu();
    let mut rng = Rng::new(16);
    for shape in [vec![800, 221], vec![32, 25, 512], vec![5, 12]] {
        let x = rng.host(&shape);
        let n = shape[shape.len() - 1];
        let xg = x.to_gpu(g).unwrap();
        let want = reduce::sum_to_cpu(&x, &[n]).unwrap().data;
        let via_sum_to = reduce::sum_to(&xg, &[n]).unwrap().to_vec().unwrap();
        for flavor in [KernelFlavor::Cpu, KernelFlavor::Gpu] {
            let got = reduce::sum_rows_for(&xg, flavor).unwrap();
            assert_eq!(got.shape(), [n]);
            let got = got.to_vec().unwrap();
            assert_close(&format!("{flavor:?} sum_rows {shape:?}"), &got, &want);
            assert_eq!(got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), via_sum_to.iter().map(|v| v.to_bits()).collect::<Vec<_>>(), "{flavor:?} {shape:?}: sums differ from sum_to");
        }
    }
}

#[test]
fn causal_attention_matches_cpu_and_ignores_later_tokens() {
    let g = gpu();
    let mut rng = Rng::new(14);
    let (b, t, d, heads) = (2, 6, 16, 2);
    let qkv = rng.host(&[b, t, 3 * d]).map(|v| v * 2.0);
    let mask = HostTensor::new(&[b, t], vec![1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0]).unwrap();
    let causal = |x: &HostTensor, m: Option<&HostTensor>| {
        let m = m.map(|m| m.to_gpu(g).unwrap());
        let x = x.to_gpu(g).unwrap();
        let out = attention::attention_with(&x, heads, m.as_ref(), true).unwrap().y.to_vec().unwrap();
        let buffer_kernel = attention::attention_for(&x, heads, m.as_ref(), true, KernelFlavor::Gpu).unwrap().y.to_vec().unwrap();
        assert_eq!(out, buffer_kernel, "the texture and buffer forward kernels differ");
        out
    };
    let got = causal(&qkv, None);
    assert_close("causal attention", &got, &attention::attention_with_cpu(&qkv, heads, None, true).unwrap().data);
    let got_masked = causal(&qkv, Some(&mask));
    assert_close("causal + key mask", &got_masked, &attention::attention_with_cpu(&qkv, heads, Some(&mask), true).unwrap().data);
    // Token 0 sees only itself: its output is its own value vector.
    for bi in 0..b {
        let v0 = &qkv.data[bi * t * 3 * d + 2 * d..bi * t * 3 * d + 3 * d];
        assert_close("token 0 = v0", &got[bi * t * d..bi * t * d + d], v0);
    }
    // Changing the last token changes nothing before it.
    let mut later = qkv.clone();
    for v in &mut later.data[(t - 1) * 3 * d..t * 3 * d] {
        *v += 1.0;
    }
    let changed = causal(&later, None);
    assert_eq!(&changed[..(t - 1) * d], &got[..(t - 1) * d], "outputs before the last token moved");
    assert_ne!(&changed[(t - 1) * d..t * d], &got[(t - 1) * d..t * d]);
    // Without the causal flag the first token sees the last one.
    let full = attention::attention(&later.to_gpu(g).unwrap(), heads, None).unwrap().y.to_vec().unwrap();
    let full0 = attention::attention(&qkv.to_gpu(g).unwrap(), heads, None).unwrap().y.to_vec().unwrap();
    assert_ne!(&full[..d], &full0[..d]);
}

#[test]
fn slice_concat_and_gather_match_cpu() {
    let g = gpu();
    let mut rng = Rng::new(13);
    let x = rng.host(&[2, 6, 3]);
    let xg = x.to_gpu(g).unwrap();
    for axis in 0..3 {
        let (start, len) = (1, x.shape[axis] - 1);
        let got = shape::slice(&xg, axis, start, len).unwrap().to_vec().unwrap();
        assert_close(&format!("slice {axis}"), &got, &shape::slice_cpu(&x, axis, start, len).unwrap().data);
    }
    let y = rng.host(&[2, 2, 3]);
    let got = shape::concat(&[&xg, &y.to_gpu(g).unwrap(), &xg], 1).unwrap();
    assert_eq!(got.shape(), &[2, 14, 3]);
    assert_close("concat", &got.to_vec().unwrap(), &shape::concat_cpu(&[&x, &y, &x], 1).unwrap().data);
    let table = rng.host(&[5, 4]);
    let idx = [4, 0, 4, 2];
    let got = shape::gather_rows(&table.to_gpu(g).unwrap(), &idx).unwrap().to_vec().unwrap();
    assert_close("gather", &got, &shape::gather_rows_cpu(&table, &idx).unwrap().data);
    assert!(shape::gather_rows(&table.to_gpu(g).unwrap(), &[5]).is_err(), "index out of range is an error");
    assert!(shape::slice(&xg, 1, 4, 3).is_err(), "slice past the end is an error");
}

#[test]
fn split_gives_each_part_as_its_slice() {
    // Up to six parts per dispatch: 6 (one dispatch), 2 (four outputs unwritten) and 8 (a second
    // dispatch for the last two), along the first, a middle and the last axis. Its own context,
    // so that the profile holds only its dispatches.
    let g = &Gpu::new().unwrap();
    let mut rng = Rng::new(15);
    for (shape, axis, n) in [(vec![2, 3072], 1, 6), (vec![2, 1024], 1, 2), (vec![3, 16, 5], 1, 8), (vec![12, 2, 3], 0, 6), (vec![2, 3, 24], 2, 8)] {
        let x = rng.host(&shape).to_gpu(g).unwrap();
        g.start_profile().unwrap();
        let parts = shape::split(&x, axis, n).unwrap();
        let kernels: Vec<&str> = g.finish_profile().unwrap().iter().map(|r| r.kernel).collect();
        assert_eq!(kernels, vec!["split_parts"; n.div_ceil(6)], "{shape:?} split {n}: dispatches");
        let x = HostTensor::new(&shape, x.to_vec().unwrap()).unwrap();
        assert_eq!(parts.len(), n);
        let len = shape[axis] / n;
        for (k, part) in parts.iter().enumerate() {
            let want = shape::slice_cpu(&x, axis, k * len, len).unwrap();
            assert_eq!(part.shape(), &want.shape[..]);
            assert_eq!(part.to_vec().unwrap(), want.data, "{shape:?} split {n} along {axis}: part {k}");
        }
    }
    assert!(shape::split(&rng.host(&[2, 10]).to_gpu(g).unwrap(), 1, 3).is_err(), "10 does not split into 3");
}
