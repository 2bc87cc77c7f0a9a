//! Kernel throughput probes, ignored by default (timings are no test):
//! `cargo test --test gpu_perf -- --ignored --nocapture` (kernel speed does not depend on the
//! cargo profile: lavapipe compiles the WGSL itself).

mod gpu_common;
use gpu_common::{gpu, Rng};
use hoi_gpu::gpu::ops::matmul::matmul_with;
use hoi_gpu::gpu::{KernelFlavor, Tensor};
use std::time::Instant;

/// CPU seconds (user + system, all threads) this process has used, from /proc/self/stat.
/// On a loaded CI machine wall time mostly measures the neighbours; CPU time measures the work.
fn process_cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

/// (wall seconds, CPU seconds) per call of `f`, best of 3 timings of `reps` calls in one submit.
fn time_best(reps: usize, mut f: impl FnMut() -> Tensor) -> (f64, f64) {
    let g = gpu();
    drop(f());
    g.sync().unwrap();
    let mut best = (f64::INFINITY, f64::INFINITY);
    for _ in 0..3 {
        let (t0, c0) = (Instant::now(), process_cpu_seconds());
        let outs: Vec<Tensor> = (0..reps).map(|_| f()).collect();
        g.sync().unwrap();
        best.0 = best.0.min(t0.elapsed().as_secs_f64() / reps as f64);
        best.1 = best.1.min((process_cpu_seconds() - c0) / reps as f64);
        drop(outs);
    }
    best
}

#[test]
#[ignore]
fn matmul_gflops() {
    let g = gpu();
    let mut rng = Rng::new(40);
    let flavors: &[KernelFlavor] = if std::env::var("HOI_PERF_BOTH").is_ok() { &[KernelFlavor::Cpu, KernelFlavor::Gpu] } else { &[g.flavor()] };
    let all = [(256, 256, 256), (512, 512, 512), (1024, 1024, 1024), (800, 1536, 512), (800, 512, 2048), (800, 2048, 512)];
    let only_512 = std::env::var("HOI_PERF_QUICK").is_ok();
    for &(m, n, k) in all.iter().filter(|s| !only_512 || s.0 == 512) {
        let a = rng.host(&[m, k]).to_gpu(g).unwrap();
        let b = rng.host(&[k, n]).to_gpu(g).unwrap();
        let bt = rng.host(&[n, k]).to_gpu(g).unwrap();
        for &flavor in flavors {
            for tb in [false, true] {
                let reps = if m * n * k > 300_000_000 { 2 } else { 6 };
                let (wall, cpu) = time_best(reps, || matmul_with(&a, if tb { &bt } else { &b }, false, tb, flavor).unwrap());
                let flop = 2.0 * (m * n * k) as f64;
                println!(
                    "{{\"bench\":\"matmul\",\"m\":{m},\"n\":{n},\"k\":{k},\"trans_b\":{tb},\"flavor\":\"{flavor:?}\",\"gflops\":{:.2},\"gflops_per_cpu_second\":{:.2}}}",
                    flop / wall / 1e9,
                    flop / cpu / 1e9
                );
            }
        }
    }
}

#[test]
#[ignore]
fn pipeline_creation_seconds() {
    let g = gpu();
    for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
        let a = Tensor::zeros(g, &[16, 16]).unwrap();
        let t0 = Instant::now();
        drop(matmul_with(&a, &a, ta, tb, KernelFlavor::Cpu).unwrap());
        g.sync().unwrap();
        println!("vec4 matmul pipeline ta={ta} tb={tb}: {:.2} s", t0.elapsed().as_secs_f64());
    }
}

#[test]
#[ignore]
fn attention_seconds_at_dit_shapes() {
    use hoi_gpu::gpu::ops::attention::{attention, attention_backward};
    let g = gpu();
    let mut rng = Rng::new(41);
    for &(b, t, d, heads) in &[(32, 25, 512, 8), (1, 25, 512, 8), (32, 25, 256, 4)] {
        let qkv = rng.host(&[b, t, 3 * d]).to_gpu(g).unwrap();
        let dy = rng.host(&[b, t, d]).to_gpu(g).unwrap();
        let (fw, fc) = time_best(4, || attention(&qkv, heads, None).unwrap().y);
        let probs = attention(&qkv, heads, None).unwrap().probs;
        let (bw, bc) = time_best(4, || attention_backward(&qkv, &probs, &dy, heads).unwrap());
        println!(
            "{{\"bench\":\"attention\",\"batch\":{b},\"tokens\":{t},\"d_model\":{d},\"heads\":{heads},\"forward_ms\":{:.3},\"forward_cpu_ms\":{:.3},\"backward_ms\":{:.3},\"backward_cpu_ms\":{:.3}}}",
            fw * 1e3, fc * 1e3, bw * 1e3, bc * 1e3
        );
    }
}

#[test]
#[ignore]
fn row_and_elementwise_ops_ms_at_dit_shapes() {
    use hoi_gpu::gpu::ops::{elementwise as ew, norm, reduce};
    let g = gpu();
    let mut rng = Rng::new(42);
    let x = rng.host(&[32, 25, 2048]).to_gpu(g).unwrap();
    let x512 = rng.host(&[32, 25, 512]).to_gpu(g).unwrap();
    let bias = rng.host(&[2048]).to_gpu(g).unwrap();
    let cond = rng.host(&[32, 512]).to_gpu(g).unwrap();
    type Case<'a> = (&'static str, Box<dyn FnMut() -> Tensor + 'a>);
    let cases: Vec<Case> = vec![
        ("gelu [32,25,2048]", Box::new(|| ew::unary(&x, ew::Unary::Gelu).unwrap())),
        ("gelu backward [32,25,2048]", Box::new(|| ew::unary_backward(&x, &x, ew::Unary::Gelu).unwrap())),
        ("bias add [32,25,2048]+[2048]", Box::new(|| ew::add(&x, &bias).unwrap())),
        ("same-shape mul [32,25,2048]", Box::new(|| ew::mul(&x, &x).unwrap())),
        ("bias grad sum_to [32,25,2048]->[2048]", Box::new(|| reduce::sum_to(&x, &[2048]).unwrap())),
        ("layer norm [800,512]", Box::new(|| norm::layer_norm(&x512, None, 1e-6).unwrap().y)),
        ("layer norm + modulate [32,25,512]", Box::new(|| norm::layer_norm_modulate(&x512, &cond, &cond, 1e-6).unwrap().y)),
        ("gated residual [32,25,512]", Box::new(|| norm::gated_residual(&x512, &x512, &cond).unwrap())),
        ("mean_all [32,25,2048]", Box::new(|| reduce::mean_all(&x).unwrap())),
    ];
    for (name, mut f) in cases {
        let (wall, cpu) = time_best(4, &mut *f);
        println!("{{\"bench\":\"op\",\"op\":\"{name}\",\"ms\":{:.3},\"cpu_ms\":{:.3}}}", wall * 1e3, cpu * 1e3);
    }
}
