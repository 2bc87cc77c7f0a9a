//! DDPM: schedule invariants and hand-computed values; the GPU noising, posterior step and
//! sampling loop against CPU references; training lowers the loss; the DiT model's parameters.

use hoi_gpu::diffusion::ddpm::{self, SampleOptions, TrainOptions, Trainer};
use hoi_gpu::diffusion::schedule::{BetaKind, NoiseSchedule};
use hoi_gpu::gpu::{check_close, AdamWConfig, Gpu, RngStream, Tensor, Tolerance};
use hoi_gpu::nn::dit::{DitBlock, DitConfig, DitModel};
use hoi_gpu::nn::init::{init_values, Init};
use hoi_gpu::rng::Rng;
use hoi_gpu::nn::params::{Builder, Graph};
use std::sync::OnceLock;

fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| Gpu::new().expect("a GPU adapter (install mesa-vulkan-drivers for lavapipe)"))
}

const TINY: DitConfig = DitConfig { features: 5, tokens: 4, d_model: 8, depth: 2, n_heads: 2, mlp_hidden: 16 };

/// A tiny model with every parameter random (ada layers included, so c(t) matters).
fn random_model(seed: u64) -> DitModel {
    let model = DitModel::new(gpu(), TINY, seed).unwrap();
    let mut rng = Rng::new(seed + 1);
    for (name, t) in model.params.named() {
        let values = init_values(&mut rng, t.shape(), Init::Normal { std: 0.3 });
        model.params.set(name, &values).unwrap();
    }
    model
}

/// Asserts `|got − want| ≤ tol·(1 + |want|)` element-wise, every value finite.
fn close(what: &str, got: &[f32], want: &[f32], tol: f64) {
    check_close(what, got, want, Tolerance::new(tol, tol)).unwrap();
}

#[test]
fn alphas_cumprod_decrease_strictly_inside_zero_one() {
    for kind in [BetaKind::Linear, BetaKind::Cosine] {
        for steps in [200, 1000] {
            let s = NoiseSchedule::new(kind, steps).unwrap();
            assert_eq!(s.steps(), steps);
            let a = &s.alphas_cumprod;
            assert!(a.iter().all(|&v| v > 0.0 && v < 1.0), "{kind:?} {steps}: ᾱ outside (0,1)");
            assert!(a.windows(2).all(|w| w[1] < w[0]), "{kind:?} {steps}: ᾱ not decreasing");
            assert!(a[steps - 1] < 0.01, "{kind:?} {steps}: last ᾱ {} is not close to pure noise", a[steps - 1]);
            assert_eq!(s.alphas_cumprod_prev[0], 1.0);
            assert_eq!(&s.alphas_cumprod_prev[1..], &a[..steps - 1]);
            assert_eq!(s.posterior_variance[0], 0.0, "no noise is added on the last sampling step");
        }
    }
}

#[test]
fn linear_schedule_matches_hand_computed_values() {
    let s = NoiseSchedule::new(BetaKind::Linear, 1000).unwrap();
    // β_1 = 1e-4 + (0.02 − 1e-4)/999; ᾱ_0 = 0.9999; ᾱ_1 = ᾱ_0 (1 − β_1);
    // β̃_1 = β_1 (1 − ᾱ_0) / (1 − ᾱ_1), evaluated by hand in f64.
    assert!((s.betas[0] - 1e-4).abs() < 1e-9);
    assert!((s.betas[999] - 0.02).abs() < 1e-8);
    assert!((s.betas[1] - 1.199_199_2e-4).abs() < 1e-10);
    assert!((s.alphas_cumprod[1] - 0.999_780_1).abs() < 1e-7);
    assert!((s.posterior_variance[1] - 5.453_187_7e-5).abs() < 1e-9);
    // 200 steps scale both ends by 1000/200.
    let short = NoiseSchedule::new(BetaKind::Linear, 200).unwrap();
    assert!((short.betas[0] - 5e-4).abs() < 1e-9 && (short.betas[199] - 0.1).abs() < 1e-7);
}

#[test]
fn cosine_schedule_matches_hand_computed_first_beta() {
    let s = NoiseSchedule::new(BetaKind::Cosine, 200).unwrap();
    // β_0 = 1 − cos²((1/200 + s)/(1+s)·π/2) / cos²(s/(1+s)·π/2) with s = 0.008.
    assert!((s.betas[0] - 2.549_726_4e-4).abs() < 1e-9);
    assert!(s.betas.iter().all(|&b| b > 0.0 && b <= 0.999));
}

#[test]
fn posterior_mean_of_exact_x0_is_consistent_with_forward_process() {
    // If x_t is noised from x_0 without noise (ε = 0), then x_t = √ᾱ_t x_0 and the posterior mean
    // must be √ᾱ_{t−1} x_0: c_x0 + c_xt √ᾱ_t = √ᾱ_{t−1}.
    for kind in [BetaKind::Linear, BetaKind::Cosine] {
        let s = NoiseSchedule::new(kind, 200).unwrap();
        for t in 0..200 {
            let (sqrt_a, _) = s.noising_weights(t);
            let lhs = s.posterior_coef_x0[t] + s.posterior_coef_xt[t] * sqrt_a;
            let rhs = s.alphas_cumprod_prev[t].sqrt();
            assert!((lhs - rhs).abs() < 1e-5, "{kind:?} t={t}: {lhs} vs {rhs}");
        }
    }
}

#[test]
fn too_few_steps_and_unknown_kinds_are_rejected() {
    let err = NoiseSchedule::new(BetaKind::Linear, 1).unwrap_err().to_string();
    assert!(err.contains("at least 2 steps"), "{err}");
    let err = "quadratic".parse::<BetaKind>().unwrap_err().to_string();
    assert!(err.contains("linear") && err.contains("cosine"), "{err}");
    assert_eq!("cosine".parse::<BetaKind>().unwrap(), BetaKind::Cosine);
}

#[test]
fn noising_and_posterior_step_match_cpu_references() {
    let s = NoiseSchedule::new(BetaKind::Cosine, 50).unwrap();
    let shape = [3, 4, 5];
    let mut rng = RngStream::new(11);
    let (x0, noise, z) = (rng.normal_cpu(&shape), rng.normal_cpu(&shape), rng.normal_cpu(&shape));
    let up = |h: &hoi_gpu::gpu::HostTensor| h.to_gpu(gpu()).unwrap();
    let timesteps = [0, 17, 49];
    let xt = ddpm::noised(&s, &up(&x0), &up(&noise), &timesteps).unwrap().to_vec().unwrap();
    let want: Vec<f32> = (0..x0.data.len())
        .map(|i| {
            let (a, b) = s.noising_weights(timesteps[i / 20]);
            a * x0.data[i] + b * noise.data[i]
        })
        .collect();
    close("noised", &xt, &want, 1e-6);
    for t in [0, 7, 49] {
        let got = ddpm::posterior_step(&s, t, &up(&noise), &up(&x0), Some(&up(&z))).unwrap().to_vec().unwrap();
        let zeros_if_last = if t == 0 { vec![0.0; z.data.len()] } else { z.data.clone() };
        close(&format!("posterior step t={t}"), &got, &ddpm::posterior_step_cpu(&s, t, &noise.data, &x0.data, &zeros_if_last), 1e-5);
    }
    assert!(ddpm::noised(&s, &up(&x0), &up(&noise), &[0, 1, 50]).unwrap_err().to_string().contains("outside"));
}

/// The model's x̂0 for host values x at timestep t (GPU forward, read back).
fn predict(model: &DitModel, x: &[f32], batch: usize, t: usize) -> Vec<f32> {
    let mut g = Graph::inference(&model.params);
    let c = model.timestep_condition(&mut g, gpu(), &vec![t as f32; batch]).unwrap();
    let xv = g.constant(&Tensor::from_slice(gpu(), &[batch, TINY.tokens, TINY.features], x).unwrap());
    model.forward(&mut g, &xv, &c).unwrap().value().to_vec().unwrap()
}

#[test]
fn sampling_loop_matches_a_step_by_step_cpu_replay() {
    let model = random_model(3);
    let s = NoiseSchedule::new(BetaKind::Linear, 20).unwrap();
    let batch = 2;
    let shape = [batch, TINY.tokens, TINY.features];
    let opts = SampleOptions { batch, seed: 8, steps_per_submit: usize::MAX, steps: Some(4) };
    let sampled = ddpm::sample(&model, &s, gpu(), opts).unwrap().to_vec().unwrap();

    let mut rng = RngStream::new(8);
    let mut x = rng.normal_cpu(&shape).data;
    for t in (0..4).rev() {
        let x0_hat = predict(&model, &x, batch, t);
        let z = if t > 0 { rng.normal_cpu(&shape).data } else { vec![0.0; x.len()] };
        x = ddpm::posterior_step_cpu(&s, t, &x, &x0_hat, &z);
    }
    close("sampled x0", &sampled, &x, 1e-4);

    let one_per_submit = ddpm::sample(&model, &s, gpu(), SampleOptions { steps_per_submit: 1, ..opts }).unwrap().to_vec().unwrap();
    assert_eq!(one_per_submit, sampled, "the number of submits must not change the samples");
    let other_seed = ddpm::sample(&model, &s, gpu(), SampleOptions { seed: 9, ..opts }).unwrap().to_vec().unwrap();
    assert_ne!(other_seed, sampled);
}

#[test]
fn training_lowers_the_loss_on_a_fixed_batch() {
    let model = DitModel::new(gpu(), TINY, 4).unwrap();
    let s = NoiseSchedule::new(BetaKind::Cosine, 20).unwrap();
    let opts = TrainOptions { adamw: AdamWConfig { lr: 3e-3, weight_decay: 0.0, ..AdamWConfig::default() }, max_grad_norm: Some(1.0), seed: 1 };
    let mut trainer = Trainer::new(&model, s, opts).unwrap();
    let x0 = RngStream::new(2).normal(gpu(), &[8, TINY.tokens, TINY.features]).unwrap();
    let losses: Vec<f32> = (0..40).map(|_| trainer.step(&model, &x0).unwrap().to_scalar().unwrap()).collect();
    assert!(losses.iter().all(|l| l.is_finite()), "{losses:?}");
    let first: f32 = losses[..5].iter().sum();
    let last: f32 = losses[35..].iter().sum();
    assert!(last < 0.8 * first, "loss did not fall: first five {first}, last five {last} ({losses:?})");
}

#[test]
fn fresh_blocks_are_the_identity_and_names_are_stable() {
    let mut b = Builder::new(gpu(), 5);
    let block = DitBlock::new(&mut b, "blocks.0", 8, 2, 16).unwrap();
    let params = b.store;
    let mut g = Graph::inference(&params);
    let x = RngStream::new(1).normal(gpu(), &[2, 3, 8]).unwrap();
    let c = RngStream::new(2).normal(gpu(), &[2, 8]).unwrap();
    let (xv, cv) = (g.constant(&x), g.constant(&c));
    let c_silu = g.tape.silu(&cv).unwrap();
    let y = block.forward(&mut g, &xv, &c_silu, None).unwrap();
    assert_eq!(y.value().to_vec().unwrap(), x.to_vec().unwrap(), "zero-initialised gates make the block the identity");
    let names: Vec<&str> = params.named().map(|(n, _)| n).collect();
    assert_eq!(
        names,
        ["qkv", "proj", "fc1", "fc2", "ada"].iter().flat_map(|l| [format!("blocks.0.{l}.weight"), format!("blocks.0.{l}.bias")]).collect::<Vec<_>>()
    );
}

#[test]
fn model_sizes_match_the_pytorch_peer() {
    // torch: sum(p.numel() for p in DitModel(**CONFIGS["d256"]).parameters()) in benches/peers.
    let model = DitModel::new(gpu(), DitConfig::D256, 0).unwrap();
    assert_eq!(model.params.numel(), 5_117_149);
    assert!(model.params.find("t_embed.fc1.weight").is_some() && model.params.find("final.linear.bias").is_some());
    let err = DitConfig::by_name("d1024").unwrap_err().to_string();
    assert!(err.contains("d512, d256 or d128"), "{err}");
    let bad = DitConfig { n_heads: 3, ..TINY };
    assert!(DitModel::new(gpu(), bad, 0).err().unwrap().to_string().contains("not divisible"));
    let mut g = Graph::inference(&model.params);
    let c = model.timestep_condition(&mut g, gpu(), &[1.0]).unwrap();
    let x = g.constant(&Tensor::zeros(gpu(), &[1, 24, 221]).unwrap());
    let err = model.forward(&mut g, &x, &c).unwrap_err().to_string();
    assert!(err.contains("[batch, 25, 221]"), "{err}");
}

/// `bench profile --mode sample` profiles a step of the sampling loop as the loop runs it: its
/// dispatches are those one more (noised) step adds to a loop, whose modulations are computed
/// ahead, once per chunk of steps (a profile that recomputed them per step would count more).
#[test]
fn the_sampling_profile_is_one_step_of_the_loop() {
    use hoi_gpu::bench::profile::{profile, ProfileMode};
    // Its own context, so that no other test's dispatches land in the profile or the counts.
    let g = Gpu::new().unwrap();
    let model = DitModel::new(&g, DitConfig::D32, 7).unwrap();
    let schedule = NoiseSchedule::new(BetaKind::Cosine, 200).unwrap();
    let dispatches = |steps: usize| {
        let before = g.counters().0;
        ddpm::sample(&model, &schedule, &g, SampleOptions { batch: 1, seed: 5, steps_per_submit: usize::MAX, steps: Some(steps) }).unwrap();
        g.sync().unwrap();
        g.counters().0 - before
    };
    dispatches(1); // the first call also packs the weights into the textures it keeps
    let per_step = dispatches(3) - dispatches(2);
    let lines = profile(&g, "d32", ProfileMode::Sample, 1).unwrap();
    // The profile also lists the copies into textures, which are no dispatches.
    let copies: u64 = lines[1..].iter().filter(|l| l.get("params").is_none() && l["op"] == "copy_to_texture").map(|l| l["dispatches"].as_u64().unwrap()).sum();
    assert_eq!(lines[0]["dispatches"].as_u64().map(|d| d - copies), Some(per_step), "profile summary {} against {per_step} per step", lines[0]);
}
