//! AdamW, gradient clipping and EMA against hand-computed values and the CPU reference, and a
//! 3-layer MLP trained with AdamW giving the same losses on the GPU and on the CPU.

mod gpu_common;
use gpu_common::{assert_close, gpu, Rng};
use hoi_gpu::gpu::ops::elementwise::{binary_cpu, scale, unary_backward_cpu, unary_cpu, Binary, Unary};
use hoi_gpu::gpu::ops::matmul::matmul_cpu;
use hoi_gpu::gpu::ops::reduce::sum_to_cpu;
use hoi_gpu::gpu::optim::{adamw_step_cpu, ema_update, ema_update_for, grad_norm_clip, grad_norm_clip_cpu};
use hoi_gpu::gpu::{AdamW, AdamWConfig, HostTensor, KernelFlavor, Tape, Tensor};

/// Both kernel families: the texture kernels (CPU adapters) and the buffer kernels (GPUs).
const FLAVORS: [KernelFlavor; 2] = [KernelFlavor::Cpu, KernelFlavor::Gpu];

/// Shapes with a tail of 1-3 elements after the kernels' groups of 4, one spanning several
/// workgroups, and two large enough for the texture kernels: one ending mid-texel after 4 rows
/// of the flat texture, one of 13 rows and 4 workgroups of the texture sum of squares.
const SHAPES: [&[usize]; 5] = [&[3, 5], &[7], &[2, 1029], &[16387], &[3, 17000]];

#[test]
fn first_adamw_step_matches_the_hand_computed_value() {
    let g = gpu();
    // Step 1 from zero moments: m̂ = g, v̂ = g², so the update is g / (|g| + eps) ≈ ±1.
    let p = Tensor::from_slice(g, &[2], &[1.0, -2.0]).unwrap();
    let grad = Tensor::from_slice(g, &[2], &[0.5, -4.0]).unwrap();
    let cfg = AdamWConfig { lr: 0.1, weight_decay: 0.01, ..AdamWConfig::default() };
    let mut opt = AdamW::new(cfg, &[&p]).unwrap();
    opt.step(&[&p], &[&grad], None).unwrap();
    let got = p.to_vec().unwrap();
    // 1·(1 − 0.1·0.01) − 0.1 = 0.899 ; −2·0.999 + 0.1 = −1.898
    assert!((got[0] - 0.899).abs() < 1e-6 && (got[1] + 1.898).abs() < 1e-6, "{got:?}");
    assert_eq!(opt.steps(), 1);
}

/// AdamW with clipping, both kernel families, against the CPU reference; without weight decay
/// on one parameter.
#[test]
fn adamw_steps_with_clipping_match_the_cpu_reference() {
    let g = gpu();
    for flavor in FLAVORS {
        let mut rng = Rng::new(20);
        let cfg = AdamWConfig { lr: 0.05, weight_decay: 0.1, ..AdamWConfig::default() };
        let mut hp: Vec<HostTensor> = SHAPES.iter().map(|s| rng.host(s)).collect();
        let mut hm: Vec<HostTensor> = SHAPES.iter().map(|s| HostTensor::zeros(s)).collect();
        let mut hv = hm.clone();
        let params: Vec<Tensor> = hp.iter().map(|h| h.to_gpu(g).unwrap()).collect();
        let refs: Vec<&Tensor> = params.iter().collect();
        let mut opt = AdamW::new(cfg, &refs).unwrap().with_kernel_flavor(flavor);
        opt.exclude_from_weight_decay(1);
        for step in 1..=4 {
            let grads: Vec<HostTensor> = SHAPES.iter().map(|s| rng.host(s).map(|v| v * 3.0)).collect();
            let gg: Vec<Tensor> = grads.iter().map(|h| h.to_gpu(g).unwrap()).collect();
            let stats = opt.step(&refs, &gg.iter().collect::<Vec<_>>(), Some(1.0)).unwrap().unwrap().to_vec().unwrap();
            let (norm, factor) = grad_norm_clip_cpu(&grads.iter().collect::<Vec<_>>(), 1.0);
            assert!((stats[0] - norm).abs() < 1e-4 * norm && (stats[1] - factor).abs() < 1e-5, "{flavor:?}: {stats:?} vs {norm} {factor}");
            for i in 0..SHAPES.len() {
                adamw_step_cpu(&cfg, step, &mut hp[i], &grads[i], &mut hm[i], &mut hv[i], factor, i != 1);
            }
        }
        for i in 0..SHAPES.len() {
            assert_close(&format!("{flavor:?} param {i}"), &params[i].to_vec().unwrap(), &hp[i].data);
        }
    }
}

/// Without clipping the texture and buffer kernels do the same arithmetic: the same parameters
/// and moments, bit for bit.
#[test]
fn adamw_texture_and_buffer_kernels_agree_bit_for_bit() {
    let g = gpu();
    let run = |flavor: KernelFlavor| -> Vec<Vec<f32>> {
        let mut rng = Rng::new(22);
        let params: Vec<Tensor> = SHAPES.iter().map(|s| rng.host(s).to_gpu(g).unwrap()).collect();
        let refs: Vec<&Tensor> = params.iter().collect();
        let mut opt = AdamW::new(AdamWConfig { lr: 0.01, ..AdamWConfig::default() }, &refs).unwrap().with_kernel_flavor(flavor);
        for _ in 0..3 {
            let grads: Vec<Tensor> = SHAPES.iter().map(|s| rng.host(s).to_gpu(g).unwrap()).collect();
            assert!(opt.step(&refs, &grads.iter().collect::<Vec<_>>(), None).unwrap().is_none());
        }
        let (_, moments) = opt.state();
        params.iter().chain(moments.iter().flat_map(|(m, v)| [m, v])).map(|t| t.to_vec().unwrap()).collect()
    };
    let (textures, buffers) = (run(KernelFlavor::Cpu), run(KernelFlavor::Gpu));
    for (i, (t, b)) in textures.iter().zip(&buffers).enumerate() {
        assert!(t.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()), "tensor {i} differs between the kernel families");
    }
}

/// The texture sum of squares counts only the tensor's elements, whatever the buffer holds past
/// them: here a pooled buffer that last held a larger tensor of 7s.
#[test]
fn gradient_norm_ignores_what_a_buffer_holds_past_its_tensor() {
    let g = gpu();
    // Both sizes are in the buffer pool's class of 114,688 bytes, which no other test uses.
    let sevens = scale(&Tensor::from_slice(g, &[28672], &[7.0; 28672]).unwrap(), 1.0).unwrap();
    drop(sevens);
    let ones = scale(&Tensor::from_slice(g, &[24579], &[1.0; 24579]).unwrap(), 1.0).unwrap();
    for flavor in FLAVORS {
        let p = ones.duplicate().unwrap();
        let mut opt = AdamW::new(AdamWConfig::default(), &[&p]).unwrap().with_kernel_flavor(flavor);
        let stats = opt.step(&[&p], &[&ones], Some(1.0)).unwrap().unwrap().to_vec().unwrap();
        assert!((stats[0] - 24579f32.sqrt()).abs() < 1e-3, "{flavor:?}: norm {} of 24579 ones", stats[0]);
    }
}

#[test]
fn gradient_clipping_norm_and_factor() {
    let g = gpu();
    let a = Tensor::from_slice(g, &[1], &[3.0]).unwrap();
    let b = Tensor::from_slice(g, &[300], &[&[4.0f32][..], &[0.0; 299][..]].concat()).unwrap();
    let clipped = grad_norm_clip(&[&a, &b], 1.0).unwrap().to_vec().unwrap();
    assert!((clipped[0] - 5.0).abs() < 1e-6, "norm of (3, 4) is 5, got {}", clipped[0]);
    assert!((clipped[1] - 0.2).abs() < 1e-6, "factor 1/5, got {}", clipped[1]);
    let unclipped = grad_norm_clip(&[&a, &b], 10.0).unwrap().to_vec().unwrap();
    assert_eq!(unclipped[1], 1.0, "no clipping below the threshold");
}

#[test]
fn ema_moves_towards_the_parameters() {
    let g = gpu();
    let ema = Tensor::from_slice(g, &[2], &[1.0, 0.0]).unwrap();
    let p = Tensor::from_slice(g, &[2], &[3.0, -1.0]).unwrap();
    ema_update(&[&ema], &[&p], 0.9).unwrap();
    let got = ema.to_vec().unwrap();
    assert!((got[0] - 1.2).abs() < 1e-6 && (got[1] + 0.1).abs() < 1e-6, "{got:?}");
}

/// The texture and buffer EMA kernels agree bit for bit and with the formula, on a tensor large
/// enough for the texture kernel, ending mid-texel.
#[test]
fn ema_texture_and_buffer_kernels_agree() {
    let g = gpu();
    let mut rng = Rng::new(23);
    let (start, target) = (rng.host(&[16387]), rng.host(&[16387]));
    let expected: Vec<f32> = start.data.iter().zip(&target.data).map(|(e, p)| 0.9 * e + (1.0 - 0.9) * p).collect();
    let mut results = Vec::new();
    for flavor in FLAVORS {
        let ema = start.to_gpu(g).unwrap();
        ema_update_for(&[&ema], &[&target.to_gpu(g).unwrap()], 0.9, flavor).unwrap();
        let got = ema.to_vec().unwrap();
        assert_close(&format!("{flavor:?} EMA"), &got, &expected);
        results.push(got);
    }
    assert!(results[0].iter().zip(&results[1]).all(|(a, b)| a.to_bits() == b.to_bits()), "the kernel families differ");
}

/// Weights of a 3-layer MLP, PyTorch Linear convention (w: [out, in]).
struct Mlp {
    layers: Vec<(HostTensor, HostTensor)>,
}

/// One forward + backward of `mse(W3 gelu(W2 gelu(W1 x + b1) + b2) + b3, y)` on the CPU:
/// returns the loss and the gradients in parameter order.
fn cpu_loss_and_grads(mlp: &Mlp, x: &HostTensor, y: &HostTensor) -> (f32, Vec<HostTensor>) {
    let mut acts = vec![x.clone()];
    let mut pre = Vec::new();
    for (i, (w, b)) in mlp.layers.iter().enumerate() {
        let z = binary_cpu(&matmul_cpu(acts.last().unwrap(), w, false, true).unwrap(), b, Binary::Add).unwrap();
        let a = if i + 1 < mlp.layers.len() { unary_cpu(&z, Unary::Gelu) } else { z.clone() };
        pre.push(z);
        acts.push(a);
    }
    let out = acts.last().unwrap();
    let n = out.numel() as f64;
    let diff = binary_cpu(out, y, Binary::Sub).unwrap();
    let loss = diff.data.iter().map(|&d| d as f64 * d as f64).sum::<f64>() / n;
    let mut grad = diff.map(|d| (2.0 * d as f64 / n) as f32);
    let mut grads = vec![None; 2 * mlp.layers.len()];
    for i in (0..mlp.layers.len()).rev() {
        if i + 1 < mlp.layers.len() {
            grad = unary_backward_cpu(&pre[i], &grad, Unary::Gelu);
        }
        let (w, b) = &mlp.layers[i];
        grads[2 * i] = Some(matmul_cpu(&grad, &acts[i], true, false).unwrap());
        grads[2 * i + 1] = Some(sum_to_cpu(&grad, &b.shape).unwrap());
        grad = matmul_cpu(&grad, w, false, false).unwrap();
    }
    (loss as f32, grads.into_iter().map(|g| g.expect("every gradient set")).collect())
}

#[test]
fn three_layer_mlp_trains_to_the_same_losses_on_gpu_and_cpu() {
    let g = gpu();
    let mut rng = Rng::new(21);
    let dims = [6, 16, 16, 3];
    let mut mlp = Mlp { layers: (0..3).map(|i| (rng.host(&[dims[i + 1], dims[i]]).map(|v| v * 0.5), rng.host(&[dims[i + 1]]).map(|v| v * 0.1))).collect() };
    let (x, y) = (rng.host(&[10, 6]), rng.host(&[10, 3]));
    let cfg = AdamWConfig { lr: 1e-2, ..AdamWConfig::default() };

    let params: Vec<Tensor> = mlp.layers.iter().flat_map(|(w, b)| [w.to_gpu(g).unwrap(), b.to_gpu(g).unwrap()]).collect();
    let refs: Vec<&Tensor> = params.iter().collect();
    let mut opt = AdamW::new(cfg, &refs).unwrap();
    let (xg, yg) = (x.to_gpu(g).unwrap(), y.to_gpu(g).unwrap());
    let mut gpu_losses = Vec::new();
    for _ in 0..5 {
        let mut tape = Tape::new();
        let vars: Vec<_> = params.iter().map(|p| tape.param(p)).collect();
        let mut h = tape.constant(&xg);
        for l in 0..3 {
            h = tape.matmul(&h, &vars[2 * l], false, true).unwrap();
            h = tape.add(&h, &vars[2 * l + 1]).unwrap();
            if l < 2 {
                h = tape.gelu(&h).unwrap();
            }
        }
        let target = tape.constant(&yg);
        let loss = tape.mse(&h, &target).unwrap();
        let grads = tape.backward(&loss).unwrap();
        let grad_list: Vec<&Tensor> = vars.iter().map(|v| grads.get(v).expect("every parameter has a gradient")).collect();
        opt.step(&refs, &grad_list, Some(1.0)).unwrap();
        gpu_losses.push(loss.value().to_scalar().unwrap());
    }

    let mut moments: Vec<(HostTensor, HostTensor)> = refs.iter().map(|p| (HostTensor::zeros(p.shape()), HostTensor::zeros(p.shape()))).collect();
    let mut cpu_losses = Vec::new();
    for step in 1..=5 {
        let (loss, grads) = cpu_loss_and_grads(&mlp, &x, &y);
        let (_, factor) = grad_norm_clip_cpu(&grads.iter().collect::<Vec<_>>(), 1.0);
        for (k, g) in grads.iter().enumerate() {
            let (m, v) = &mut moments[k];
            let p = if k % 2 == 0 { &mut mlp.layers[k / 2].0 } else { &mut mlp.layers[k / 2].1 };
            adamw_step_cpu(&cfg, step, p, g, m, v, factor, true);
        }
        cpu_losses.push(loss);
    }
    assert_close("losses", &gpu_losses, &cpu_losses);
    assert!(gpu_losses[4] < gpu_losses[0], "training lowers the loss: {gpu_losses:?}");
}
