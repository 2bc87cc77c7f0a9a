//! A plain-Rust, f64 forward pass of CLIP's text tower, written from the architecture alone
//! (separate q/k/v, explicit causal softmax): the CPU reference the GPU model is tested against.

use hoi_gpu::gpu::HostTensor;
use hoi_gpu::text::clip::config::ClipTextConfig;
use std::collections::BTreeMap;

type Rows = Vec<Vec<f64>>;

fn tensor<'a>(w: &'a BTreeMap<String, HostTensor>, name: &str) -> &'a HostTensor {
    w.get(name).unwrap_or_else(|| panic!("reference needs tensor {name}"))
}

/// x · Wᵀ (+ b) for W [out, in].
fn linear(x: &Rows, w: &HostTensor, b: Option<&HostTensor>) -> Rows {
    let (out, inp) = (w.shape[0], w.shape[1]);
    x.iter()
        .map(|row| {
            (0..out)
                .map(|o| {
                    let dot: f64 = (0..inp).map(|i| row[i] * w.data[o * inp + i] as f64).sum();
                    dot + b.map_or(0.0, |b| b.data[o] as f64)
                })
                .collect()
        })
        .collect()
}

fn layer_norm(x: &Rows, gamma: &HostTensor, beta: &HostTensor, eps: f64) -> Rows {
    x.iter()
        .map(|row| {
            let n = row.len() as f64;
            let mean = row.iter().sum::<f64>() / n;
            let var = row.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            row.iter().enumerate().map(|(i, v)| (v - mean) / (var + eps).sqrt() * gamma.data[i] as f64 + beta.data[i] as f64).collect()
        })
        .collect()
}

/// erf by its Taylor series below |z| = 4 (f64 rounding error ~e^{z²}·1e-16 < 1e-8) and ±1 from
/// there (1 - erf(4) = 1.5e-8).
fn erf(z: f64) -> f64 {
    if z.abs() >= 4.0 {
        return z.signum();
    }
    let (mut term, mut sum) = (z, z);
    for n in 1..200 {
        term *= -z * z / n as f64;
        sum += term / (2 * n + 1) as f64;
    }
    sum * 2.0 / std::f64::consts::PI.sqrt()
}

fn activation(name: &str, x: f64) -> f64 {
    match name {
        "quick_gelu" => x / (1.0 + (-1.702 * x).exp()),
        "gelu" => 0.5 * x * (1.0 + erf(x / 2f64.sqrt())),
        "gelu_new" | "gelu_pytorch_tanh" => 0.5 * x * (1.0 + ((2.0 / std::f64::consts::PI).sqrt() * (x + 0.044715 * x.powi(3))).tanh()),
        other => panic!("reference has no activation {other}"),
    }
}

/// Causal multi-head attention over rows of q, k, v (heads = consecutive features).
fn causal_attention(q: &Rows, k: &Rows, v: &Rows, heads: usize) -> Rows {
    let (t, d) = (q.len(), q[0].len());
    let dh = d / heads;
    let mut out = vec![vec![0.0; d]; t];
    for h in 0..heads {
        let f = h * dh..(h + 1) * dh;
        for i in 0..t {
            let scores: Vec<f64> = (0..=i).map(|j| f.clone().map(|c| q[i][c] * k[j][c]).sum::<f64>() / (dh as f64).sqrt()).collect();
            let max = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = scores.iter().map(|s| (s - max).exp()).collect();
            let total: f64 = e.iter().sum();
            for c in f.clone() {
                out[i][c] = (0..=i).map(|j| e[j] / total * v[j][c]).sum();
            }
        }
    }
    out
}

fn add(a: &Rows, b: &Rows) -> Rows {
    a.iter().zip(b).map(|(x, y)| x.iter().zip(y).map(|(p, q)| p + q).collect()).collect()
}

/// Projected text features of one token sequence, read at token `pooled`.
pub fn text_features(w: &BTreeMap<String, HostTensor>, c: &ClipTextConfig, ids: &[u32], pooled: usize) -> Vec<f32> {
    let h = c.hidden_size;
    let (tok, pos) = (tensor(w, "text_model.embeddings.token_embedding.weight"), tensor(w, "text_model.embeddings.position_embedding.weight"));
    let mut x: Rows = ids
        .iter()
        .enumerate()
        .map(|(t, &id)| (0..h).map(|d| tok.data[id as usize * h + d] as f64 + pos.data[t * h + d] as f64).collect())
        .collect();
    let eps = c.layer_norm_eps;
    for l in 0..c.num_hidden_layers {
        let p = |n: &str| tensor(w, &format!("text_model.encoder.layers.{l}.{n}"));
        let n1 = layer_norm(&x, p("layer_norm1.weight"), p("layer_norm1.bias"), eps);
        let proj = |name: &str, x: &Rows| linear(x, p(&format!("self_attn.{name}.weight")), Some(p(&format!("self_attn.{name}.bias"))));
        let a = causal_attention(&proj("q_proj", &n1), &proj("k_proj", &n1), &proj("v_proj", &n1), c.num_attention_heads);
        x = add(&x, &proj("out_proj", &a));
        let n2 = layer_norm(&x, p("layer_norm2.weight"), p("layer_norm2.bias"), eps);
        let hidden: Rows = linear(&n2, p("mlp.fc1.weight"), Some(p("mlp.fc1.bias")))
            .into_iter()
            .map(|r| r.into_iter().map(|v| activation(&c.hidden_act, v)).collect())
            .collect();
        x = add(&x, &linear(&hidden, p("mlp.fc2.weight"), Some(p("mlp.fc2.bias"))));
    }
    let x = layer_norm(&x, tensor(w, "text_model.final_layer_norm.weight"), tensor(w, "text_model.final_layer_norm.bias"), eps);
    let out = linear(&vec![x[pooled].clone()], tensor(w, "text_projection.weight"), None);
    out[0].iter().map(|&v| v as f32).collect()
}
