//! DiT block: the f64 reference against finite differences; the GPU block (forward and backward)
//! against the reference and against finite differences of its own forward; a few AdamW steps
//! give the same losses on the GPU and on the CPU (the f64 reference plus the engine's CPU AdamW).

mod common;

use common::dit_reference::{self as reference, assert_matches_reference, Dims, Named, Problem};
use hoi_gpu::gpu::optim::adamw_step_cpu;
use hoi_gpu::gpu::{check_close, AdamW, AdamWConfig, Gpu, HostTensor, Tensor, Tolerance};
use hoi_gpu::nn::dit::DitBlock;
use hoi_gpu::nn::params::{Builder, Graph};
use hoi_gpu::nn::parity::{run_dit_block, DitBlockParityInput};
use std::collections::HashMap;
use std::sync::OnceLock;

fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| Gpu::new().expect("a GPU adapter (install mesa-vulkan-drivers for lavapipe)"))
}

fn tiny_dims() -> Dims {
    Dims { batch: 2, tokens: 3, d: 8, hidden: 12, heads: 2 }
}

fn objective(dims: &Dims, x: &[f64], c: &[f64], w: &Named, gy: &[f64]) -> f64 {
    reference::forward(dims, x, c, w).0.iter().zip(gy).map(|(a, b)| a * b).sum()
}

#[test]
fn reference_backward_matches_central_finite_differences() {
    let p = Problem::random(tiny_dims(), 1);
    let (_, cache) = reference::forward(&p.dims, &p.x, &p.c, &p.weights);
    let grads = reference::backward(&p.dims, &p.c, &p.weights, &cache, &p.gy);
    let eps = 1e-5;
    let mut inputs: Named = p.weights.clone();
    inputs.insert("x".into(), p.x.clone());
    inputs.insert("c".into(), p.c.clone());
    for (name, values) in &inputs {
        let analytic = &grads[name];
        assert_eq!(analytic.len(), values.len(), "{name}");
        let probes: Vec<usize> = (0..values.len()).step_by(values.len() / 7 + 1).collect();
        let numeric: Vec<f64> = probes
            .iter()
            .map(|&i| {
                let eval = |delta: f64| {
                    let mut all = inputs.clone();
                    all.get_mut(name).unwrap()[i] += delta;
                    let (xx, cc) = (all.remove("x").unwrap(), all.remove("c").unwrap());
                    objective(&p.dims, &xx, &cc, &all, &p.gy)
                };
                (eval(eps) - eval(-eps)) / (2.0 * eps)
            })
            .collect();
        let analytic: Vec<f64> = probes.iter().map(|&i| analytic[i]).collect();
        check_close(&format!("{name}: hand-written backward vs finite differences"), &analytic, &numeric, Tolerance::new(1e-6, 1e-6)).unwrap();
    }
}

/// The problem in the parity command's in-memory form.
fn parity_input(p: &Problem) -> DitBlockParityInput {
    let mut t: HashMap<String, HostTensor> = p
        .tensors()
        .into_iter()
        .map(|(name, shape, v)| (name, HostTensor::new(&shape, v.iter().map(|&x| x as f32).collect()).unwrap()))
        .collect();
    let Dims { batch, tokens, d, hidden, heads } = p.dims;
    DitBlockParityInput {
        batch,
        tokens,
        d_model: d,
        n_heads: heads,
        mlp_hidden: hidden,
        x: t.remove("x").unwrap(),
        c: t.remove("c").unwrap(),
        gy: t.remove("gy").unwrap(),
        weights: t,
    }
}

fn as_f64(t: &HostTensor) -> Vec<f64> {
    t.data.iter().map(|&v| v as f64).collect()
}

#[test]
fn gpu_block_forward_and_backward_match_the_reference() {
    let p = Problem::random(Dims { batch: 2, tokens: 5, d: 16, hidden: 40, heads: 4 }, 20);
    let expected = p.expected();
    let outputs = run_dit_block(gpu(), &parity_input(&p)).unwrap();
    assert_eq!(outputs.len(), expected.len(), "one output per reference tensor");
    for (name, got) in &outputs {
        let want = expected.get(name).unwrap_or_else(|| panic!("unexpected output {name}"));
        assert_matches_reference(name, &as_f64(got), want);
    }
}

fn tensor_mut<'a>(inp: &'a mut DitBlockParityInput, name: &str) -> &'a mut HostTensor {
    match name {
        "x" => &mut inp.x,
        "c" => &mut inp.c,
        w => inp.weights.get_mut(w).expect("a weight of the block"),
    }
}

#[test]
fn gpu_block_gradients_match_finite_differences_of_the_gpu_forward() {
    let p = Problem::random(tiny_dims(), 30);
    let input = parity_input(&p);
    let outputs: HashMap<String, HostTensor> = run_dit_block(gpu(), &input).unwrap().into_iter().collect();
    // sum(y·gy) from the GPU forward, in f64 over the f32 outputs.
    let objective = |inp: &DitBlockParityInput| -> f64 {
        let out = run_dit_block(gpu(), inp).unwrap();
        out[0].1.data.iter().zip(&inp.gy.data).map(|(&a, &b)| a as f64 * b as f64).sum()
    };
    let eps = 1e-2f32;
    for name in ["x", "c", "ada.weight", "qkv.weight", "fc1.bias"] {
        for i in [0usize, 5, 11] {
            let mut plus = input.clone();
            let mut minus = input.clone();
            tensor_mut(&mut plus, name).data[i] += eps;
            tensor_mut(&mut minus, name).data[i] -= eps;
            let numeric = (objective(&plus) - objective(&minus)) / (2.0 * eps as f64);
            let analytic = outputs[&format!("grad.{name}")].data[i] as f64;
            assert!(
                (numeric - analytic).abs() <= 1e-2 * (1.0 + numeric.abs()),
                "grad.{name}[{i}]: GPU backward {analytic} vs finite differences {numeric}"
            );
        }
    }
}

const STEPS: usize = 5;

fn config() -> AdamWConfig {
    AdamWConfig { lr: 1e-2, weight_decay: 0.1, ..AdamWConfig::default() }
}

/// MSE(block(x, c), target) per step on the CPU, with AdamW on every weight.
fn cpu_losses(p: &Problem, target: &[f64]) -> Vec<f64> {
    let mut weights = p.weights.clone();
    let shapes = p.dims.weight_shapes();
    let mut moments: Vec<(HostTensor, HostTensor)> = shapes.iter().map(|(_, s)| (HostTensor::zeros(s), HostTensor::zeros(s))).collect();
    let mut losses = Vec::new();
    for step in 1..=STEPS {
        let (y, cache) = reference::forward(&p.dims, &p.x, &p.c, &weights);
        let n = y.len() as f64;
        losses.push(y.iter().zip(target).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / n);
        let gy: Vec<f64> = y.iter().zip(target).map(|(a, b)| 2.0 * (a - b) / n).collect();
        let grads = reference::backward(&p.dims, &p.c, &weights, &cache, &gy);
        for ((name, shape), (m, v)) in shapes.iter().zip(moments.iter_mut()) {
            let to_host = |vals: &[f64]| HostTensor::new(shape, vals.iter().map(|&x| x as f32).collect()).unwrap();
            let mut param = to_host(&weights[*name]);
            adamw_step_cpu(&config(), step as u64, &mut param, &to_host(&grads[*name]), m, v, 1.0, true);
            weights.insert(name.to_string(), param.data.iter().map(|&x| x as f64).collect());
        }
    }
    losses
}

fn gpu_losses(gpu: &Gpu, p: &Problem, target: &[f64]) -> Vec<f64> {
    let Dims { batch, tokens, d, hidden, heads } = p.dims;
    let mut builder = Builder::new(gpu, 0);
    let block = DitBlock::new(&mut builder, "", d, heads, hidden).unwrap();
    let params = builder.store;
    for (name, values) in &p.weights {
        params.set(name, &values.iter().map(|&v| v as f32).collect::<Vec<_>>()).unwrap();
    }
    let upload = |shape: &[usize], v: &[f64]| Tensor::from_slice(gpu, shape, &v.iter().map(|&x| x as f32).collect::<Vec<_>>()).unwrap();
    let x = upload(&[batch, tokens, d], &p.x);
    let c = upload(&[batch, d], &p.c);
    let target = upload(&[batch, tokens, d], target);
    let tensors: Vec<&Tensor> = params.tensors().iter().collect();
    let mut opt = AdamW::new(config(), &tensors).unwrap();
    let mut losses = Vec::new();
    for _ in 0..STEPS {
        let mut g = Graph::training(&params);
        let (xv, cv, tv) = (g.constant(&x), g.constant(&c), g.constant(&target));
        let c_silu = g.tape.silu(&cv).unwrap();
        let y = block.forward(&mut g, &xv, &c_silu, None).unwrap();
        let loss = g.tape.mse(&y, &tv).unwrap();
        let loss_value = loss.value().clone();
        let grads = g.backward(&loss).unwrap();
        let grads: Vec<&Tensor> = params.ids().map(|id| grads.get(id).expect("every weight affects the loss")).collect();
        opt.step(&tensors, &grads, None).unwrap();
        losses.push(loss_value.to_scalar().unwrap() as f64);
    }
    losses
}

#[test]
fn dit_block_adamw_losses_agree_on_gpu_and_cpu() {
    let p = Problem::random(Dims { batch: 2, tokens: 4, d: 8, hidden: 16, heads: 2 }, 50);
    let target = reference::random_values(99, p.x.len(), 1.0);
    let cpu = cpu_losses(&p, &target);
    let gpu = gpu_losses(gpu(), &p, &target);
    assert!(cpu[STEPS - 1] < 0.9 * cpu[0], "training should reduce the loss: {cpu:?}");
    assert_matches_reference("AdamW losses, GPU vs CPU", &gpu, &cpu);
}
