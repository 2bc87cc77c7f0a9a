//! `cargo bench --bench kernels`: criterion timings of the same work as `hoi-gpu bench kernels`
//! (matmul, fused attention, a DiT training step, DDPM sampling steps) for d512 and d256.
//! Each iteration waits for the GPU, so the times are wall-clock GPU work. Run with
//! `HOI_GPU_ADAPTER=llvmpipe` to pin the software adapter.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use hoi_gpu::bench::kernels::{dit_matmul_shapes, TRAIN_BATCH};
use hoi_gpu::diffusion::ddpm::{self, SampleOptions, TrainOptions, Trainer};
use hoi_gpu::diffusion::schedule::{BetaKind, NoiseSchedule};
use hoi_gpu::gpu::ops::{attention, matmul};
use hoi_gpu::gpu::{Gpu, RngStream};
use hoi_gpu::nn::dit::{DitConfig, DitModel};
use std::time::Duration;

const CONFIGS: [(&str, DitConfig); 2] = [("d512", DitConfig::D512), ("d256", DitConfig::D256)];
/// Sampling steps per criterion iteration (a 200-step loop is 200 / SAMPLE_CHUNK iterations).
const SAMPLE_CHUNK: usize = 5;

fn gpu() -> Gpu {
    Gpu::new().expect("a GPU adapter (install mesa-vulkan-drivers for lavapipe)")
}

fn matmuls(c: &mut Criterion) {
    let gpu = gpu();
    let mut group = c.benchmark_group("matmul");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(3));
    let mut shapes: Vec<(usize, usize, usize, bool, String)> = [256, 512, 1024].iter().map(|&n| (n, n, n, false, format!("{n}^3"))).collect();
    for (name, cfg) in &CONFIGS {
        shapes.extend(dit_matmul_shapes(name, cfg).into_iter().map(|(m, n, k, l)| (m, n, k, true, l)));
    }
    let mut rng = RngStream::new(1);
    for (m, n, k, trans_b, label) in shapes {
        let a = rng.normal(&gpu, &[m, k]).expect("upload");
        let b = rng.normal(&gpu, &if trans_b { [n, k] } else { [k, n] }).expect("upload");
        group.throughput(Throughput::Elements((2 * m * n * k) as u64));
        group.bench_function(label, |bench| {
            bench.iter(|| {
                matmul::matmul(&a, &b, false, trans_b).expect("matmul");
                gpu.sync().expect("gpu")
            })
        });
    }
    group.finish();
}

fn attention_fwd_bwd(c: &mut Criterion) {
    let gpu = gpu();
    let mut group = c.benchmark_group("attention_fwd_bwd");
    group.sample_size(10).warm_up_time(Duration::from_millis(500)).measurement_time(Duration::from_secs(3));
    let mut rng = RngStream::new(2);
    for (name, cfg) in &CONFIGS {
        let qkv = rng.normal(&gpu, &[TRAIN_BATCH, cfg.tokens, 3 * cfg.d_model]).expect("upload");
        let dy = rng.normal(&gpu, &[TRAIN_BATCH, cfg.tokens, cfg.d_model]).expect("upload");
        group.bench_function(*name, |bench| {
            bench.iter(|| {
                let out = attention::attention(&qkv, cfg.n_heads, None).expect("attention");
                attention::attention_backward(&qkv, &out.probs, &dy, cfg.n_heads).expect("backward");
                gpu.sync().expect("gpu")
            })
        });
    }
    group.finish();
}

fn dit(c: &mut Criterion) {
    let gpu = gpu();
    let mut group = c.benchmark_group("dit");
    group.sample_size(10).warm_up_time(Duration::from_millis(100)).measurement_time(Duration::from_secs(5));
    for (name, cfg) in CONFIGS {
        let model = DitModel::new(&gpu, cfg, 7).expect("model");
        let schedule = NoiseSchedule::new(BetaKind::Cosine, 200).expect("schedule");
        let mut trainer = Trainer::new(&model, schedule.clone(), TrainOptions::default()).expect("trainer");
        let x0 = RngStream::new(3).normal(&gpu, &[TRAIN_BATCH, cfg.tokens, cfg.features]).expect("upload");
        group.throughput(Throughput::Elements(TRAIN_BATCH as u64));
        group.bench_function(format!("train_step_{name}_b{TRAIN_BATCH}"), |bench| {
            bench.iter(|| trainer.step(&model, &x0).expect("step").to_scalar().expect("loss"))
        });
        for batch in [1, TRAIN_BATCH] {
            let opts = SampleOptions { batch, seed: 5, steps_per_submit: usize::MAX, steps: Some(SAMPLE_CHUNK) };
            group.throughput(Throughput::Elements(batch as u64));
            group.bench_function(format!("sample_{SAMPLE_CHUNK}_steps_{name}_b{batch}"), |bench| {
                bench.iter(|| ddpm::sample(&model, &schedule, &gpu, opts).expect("sample").to_vec().expect("readback"))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, matmuls, attention_fwd_bwd, dit);
criterion_main!(benches);
