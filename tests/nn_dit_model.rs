//! The whole DiT denoiser (timestep embedding, input projection, position embedding, blocks,
//! final adaLN) on the GPU against an independent f64 reference, and known values of the
//! timestep sinusoid.

mod common;

use common::dit_reference::{model_forward, ModelDims, Named};
use hoi_gpu::gpu::{check_close, Gpu, Tensor, Tolerance};
use hoi_gpu::nn::dit::{DitConfig, DitModel};
use hoi_gpu::nn::embeddings::timestep_sinusoid;
use hoi_gpu::nn::init::{init_values, Init};
use hoi_gpu::nn::params::Graph;
use hoi_gpu::rng::Rng;
use std::sync::OnceLock;

fn gpu() -> &'static Gpu {
    static GPU: OnceLock<Gpu> = OnceLock::new();
    GPU.get_or_init(|| Gpu::new().expect("a GPU adapter (install mesa-vulkan-drivers for lavapipe)"))
}

/// f32 GPU model vs the f64 reference: |got − want| ≤ 1e-5 + 1e-4·|want|. Measured on lavapipe:
/// the worst element uses 0.076 of this bound (ten layers deep, with f32-rounded sinusoids);
/// a missing position embedding or swapped final shift/scale is off by O(0.1-1).
const MODEL_TOL: Tolerance = Tolerance::new(1e-5, 1e-4);

/// Small but complete: 7 features (not a multiple of 4), 4 heads of 4, two blocks.
const CONFIG: DitConfig = DitConfig { features: 7, tokens: 5, d_model: 16, depth: 2, n_heads: 4, mlp_hidden: 24 };

/// A model with every parameter random (zero-initialised ada layers and pos_emb included, so
/// every part of the forward matters), and its weights as the reference reads them.
fn random_model(seed: u64) -> (DitModel, Named) {
    let model = DitModel::new(gpu(), CONFIG, seed).unwrap();
    let mut rng = Rng::new(seed + 1);
    let mut weights = Named::new();
    for (name, t) in model.params.named() {
        let values = init_values(&mut rng, t.shape(), Init::Normal { std: 0.3 });
        model.params.set(name, &values).unwrap();
        weights.insert(name.to_string(), values.iter().map(|&v| v as f64).collect());
    }
    (model, weights)
}

#[test]
fn gpu_model_forward_matches_the_f64_reference() {
    let (model, weights) = random_model(40);
    let batch = 3;
    let dims = ModelDims {
        batch,
        tokens: CONFIG.tokens,
        features: CONFIG.features,
        d: CONFIG.d_model,
        depth: CONFIG.depth,
        heads: CONFIG.n_heads,
        hidden: CONFIG.mlp_hidden,
    };
    let x: Vec<f32> = init_values(&mut Rng::new(41), &[batch * CONFIG.tokens * CONFIG.features], Init::Normal { std: 1.0 });
    let timesteps = [0.0f32, 17.5, 999.0];

    let mut g = Graph::inference(&model.params);
    let c = model.timestep_condition(&mut g, gpu(), &timesteps).unwrap();
    let xt = Tensor::from_slice(gpu(), &[batch, CONFIG.tokens, CONFIG.features], &x).unwrap();
    let xv = g.constant(&xt);
    let got = model.forward(&mut g, &xv, &c).unwrap().value().to_vec().unwrap();

    let as_f64 = |v: &[f32]| v.iter().map(|&a| a as f64).collect::<Vec<_>>();
    let want = model_forward(&dims, &as_f64(&x), &as_f64(&timesteps), &weights);
    let spread = want.iter().map(|v| v.abs()).sum::<f64>() / want.len() as f64;
    assert!(spread > 0.1, "a degenerate output (mean |y| {spread}) would test little");
    check_close("DitModel::forward vs the f64 reference", &as_f64(&got), &want, MODEL_TOL).unwrap();
}

#[test]
fn timestep_sinusoid_has_known_values() {
    // dim 8: frequencies 10000^(−i/4) = 1, 0.1, 0.01, 0.001; cos block, then sin block.
    let got = timestep_sinusoid(&[0.0, 1.0, 10.0], 8);
    #[rustfmt::skip]
    let want: [f32; 24] = [
        1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0,
        0.540_302_3, 0.995_004_2, 0.999_95, 0.999_999_5, 0.841_470_9, 0.099_833_42, 0.009_999_833, 0.001,
        -0.839_071_5, 0.540_302_3, 0.995_004_2, 0.999_95, -0.544_021_1, 0.841_470_9, 0.099_833_42, 0.009_999_833,
    ];
    check_close("sinusoid dim 8", &got, &want, Tolerance::new(1e-7, 1e-6)).unwrap();
    // The model's width 256: frequency 64 is 10000^(−1/2) = 0.01, so t = 100 gives cos 1, sin 1.
    let row = timestep_sinusoid(&[100.0], 256);
    assert_eq!(row.len(), 256);
    assert!((row[64] - 0.540_302_3).abs() < 1e-6 && (row[128 + 64] - 0.841_470_9).abs() < 1e-6, "{} {}", row[64], row[192]);
    assert!((row[0] - 0.862_318_9).abs() < 1e-6 && (row[128] - (-0.506_365_6)).abs() < 1e-6, "cos/sin(100): {} {}", row[0], row[128]);
}

#[test]
fn modulations_computed_for_many_steps_at_once_give_each_step_its_own_forward() {
    // A sampling loop computes every step's adaLN modulations in one batch (rows s·B .. (s+1)·B
    // for step s, with the same extra conditioning added at every step); each step's forward from
    // its rows equals the forward from that step's c = t_embed(t) + extra.
    let (model, _) = random_model(21);
    let (batch, timesteps) = (2, [999.0f32, 500.0, 3.0]);
    let mut rng = Rng::new(22);
    let mut tensor = |shape: &[usize]| Tensor::from_slice(gpu(), shape, &init_values(&mut rng, shape, Init::Normal { std: 1.0 })).unwrap();
    let (x, extra) = (tensor(&[batch, CONFIG.tokens, CONFIG.features]), tensor(&[batch, CONFIG.d_model]));
    let mut g = Graph::inference(&model.params);
    let (xv, extra) = (g.constant(&x), g.constant(&extra));
    let mods = model.step_modulations(&mut g, gpu(), &timesteps, batch, Some(&extra)).unwrap();
    let mut outputs = Vec::new();
    for (s, &t) in timesteps.iter().enumerate() {
        let c = model.timestep_condition(&mut g, gpu(), &[t; 2]).unwrap();
        let c = g.tape.add(&c, &extra).unwrap();
        let want = model.forward(&mut g, &xv, &c).unwrap().value().to_vec().unwrap();
        let rows = mods.rows(&mut g, s * batch, batch).unwrap();
        let got = model.forward_modulated(&mut g, &xv, &rows, None).unwrap().value().to_vec().unwrap();
        check_close(&format!("step {s} (t = {t})"), &got, &want, Tolerance::new(1e-6, 1e-5)).unwrap();
        outputs.push(got);
    }
    assert!(outputs[0] != outputs[2], "different timesteps give different outputs");
    // A step's rows from another step would not do: the modulations differ between steps.
    let first_rows = mods.rows(&mut g, 0, batch).unwrap();
    let wrong = model.forward_modulated(&mut g, &xv, &first_rows, None).unwrap().value().to_vec().unwrap();
    assert!(check_close("step 2 from step 0's rows", &wrong, &outputs[2], Tolerance::new(1e-6, 1e-5)).is_err());
}
