//! An independent f64 reference of the DiT block (adaLN-Zero), forward and hand-written backward,
//! written straight from issue 2 item 8. Tests compare the GPU block, the parity command and
//! finite differences against it.

use hoi_gpu::gpu::{check_close, Tolerance};
use std::collections::BTreeMap;

/// Sizes of a block and its input.
#[derive(Clone, Copy, Debug)]
pub struct Dims {
    pub batch: usize,
    pub tokens: usize,
    pub d: usize,
    pub hidden: usize,
    pub heads: usize,
}

impl Dims {
    /// (name, shape) of every weight in the parity file format.
    pub fn weight_shapes(&self) -> Vec<(&'static str, Vec<usize>)> {
        let (d, h) = (self.d, self.hidden);
        vec![
            ("qkv.weight", vec![3 * d, d]),
            ("qkv.bias", vec![3 * d]),
            ("proj.weight", vec![d, d]),
            ("proj.bias", vec![d]),
            ("fc1.weight", vec![h, d]),
            ("fc1.bias", vec![h]),
            ("fc2.weight", vec![d, h]),
            ("fc2.bias", vec![d]),
            ("ada.weight", vec![6 * d, d]),
            ("ada.bias", vec![6 * d]),
        ]
    }
}

pub type Named = BTreeMap<String, Vec<f64>>;

/// Deterministic pseudo-random values in [-scale, scale) (splitmix64), so tests need no RNG crate.
pub fn random_values(seed: u64, n: usize, scale: f64) -> Vec<f64> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(1);
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            ((z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * scale
        })
        .collect()
}

/// Random weights with the magnitudes of a trained block (ada non-zero, so gates matter).
pub fn random_weights(dims: &Dims, seed: u64) -> Named {
    dims.weight_shapes()
        .into_iter()
        .enumerate()
        .map(|(i, (name, shape))| {
            let fan_in = *shape.last().expect("non-empty shape") as f64;
            let scale = if shape.len() == 2 { 1.5 / fan_in.sqrt() } else { 0.1 };
            (name.to_string(), random_values(seed + i as u64 * 101, shape.iter().product(), scale))
        })
        .collect()
}

/// y = x·Wᵀ + b for `rows` rows.
fn linear(x: &[f64], w: &[f64], b: &[f64], rows: usize, n_in: usize, n_out: usize) -> Vec<f64> {
    let mut y = vec![0.0; rows * n_out];
    for r in 0..rows {
        for o in 0..n_out {
            y[r * n_out + o] = b[o] + (0..n_in).map(|i| x[r * n_in + i] * w[o * n_in + i]).sum::<f64>();
        }
    }
    y
}

/// Gradients of a linear layer: (dx, dW, db).
fn linear_back(x: &[f64], w: &[f64], dy: &[f64], rows: usize, n_in: usize, n_out: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut dx = vec![0.0; rows * n_in];
    let mut dw = vec![0.0; n_out * n_in];
    let mut db = vec![0.0; n_out];
    for r in 0..rows {
        for o in 0..n_out {
            let g = dy[r * n_out + o];
            db[o] += g;
            for i in 0..n_in {
                dx[r * n_in + i] += g * w[o * n_in + i];
                dw[o * n_in + i] += g * x[r * n_in + i];
            }
        }
    }
    (dx, dw, db)
}

const LN_EPS: f64 = 1e-6;

/// Layer norm without affine over the last `d` features; returns (normalised, 1/σ per row).
fn layer_norm(x: &[f64], d: usize) -> (Vec<f64>, Vec<f64>) {
    let mut n = vec![0.0; x.len()];
    let mut inv = Vec::new();
    for (row, out) in x.chunks(d).zip(n.chunks_mut(d)) {
        let mean = row.iter().sum::<f64>() / d as f64;
        let var = row.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / d as f64;
        let r = 1.0 / (var + LN_EPS).sqrt();
        for (o, v) in out.iter_mut().zip(row) {
            *o = (v - mean) * r;
        }
        inv.push(r);
    }
    (n, inv)
}

fn layer_norm_back(n: &[f64], inv: &[f64], dn: &[f64], d: usize) -> Vec<f64> {
    let mut dx = vec![0.0; n.len()];
    for (row, ((nr, dnr), out)) in n.chunks(d).zip(dn.chunks(d)).zip(dx.chunks_mut(d)).enumerate() {
        let mean_dn = dnr.iter().sum::<f64>() / d as f64;
        let mean_dn_n = dnr.iter().zip(nr).map(|(a, b)| a * b).sum::<f64>() / d as f64;
        for i in 0..d {
            out[i] = inv[row] * (dnr[i] - mean_dn - nr[i] * mean_dn_n);
        }
    }
    dx
}

fn sigmoid(v: f64) -> f64 {
    1.0 / (1.0 + (-v).exp())
}

const GELU_K: f64 = 0.797_884_560_802_865_4; // √(2/π)

fn gelu(v: f64) -> f64 {
    0.5 * v * (1.0 + (GELU_K * (v + 0.044715 * v * v * v)).tanh())
}

fn gelu_grad(v: f64) -> f64 {
    let th = (GELU_K * (v + 0.044715 * v * v * v)).tanh();
    0.5 * (1.0 + th) + 0.5 * v * (1.0 - th * th) * GELU_K * (1.0 + 3.0 * 0.044715 * v * v)
}

/// Which of the six adaLN chunks (in split6 order).
#[derive(Clone, Copy)]
enum Ada {
    Shift1 = 0,
    Scale1 = 1,
    Gate1 = 2,
    Shift2 = 3,
    Scale2 = 4,
    Gate2 = 5,
}

/// Everything the backward needs from the forward.
pub struct Cache {
    ada: Vec<f64>,
    n1: Vec<f64>,
    inv1: Vec<f64>,
    m1: Vec<f64>,
    qkv: Vec<f64>,
    probs: Vec<f64>,
    attn: Vec<f64>,
    a: Vec<f64>,
    n2: Vec<f64>,
    inv2: Vec<f64>,
    m2: Vec<f64>,
    f1: Vec<f64>,
    g: Vec<f64>,
    f2: Vec<f64>,
}

fn ada_at(ada: &[f64], dims: &Dims, b: usize, which: Ada, i: usize) -> f64 {
    ada[b * 6 * dims.d + which as usize * dims.d + i]
}

/// out[b,t,i] = v[b,t,i] · (1 + scale[b,i]) + shift[b,i].
fn modulate(v: &[f64], ada: &[f64], dims: &Dims, shift: Ada, scale: Ada) -> Vec<f64> {
    let (t, d) = (dims.tokens, dims.d);
    (0..v.len())
        .map(|k| {
            let (b, i) = (k / (t * d), k % d);
            v[k] * (1.0 + ada_at(ada, dims, b, scale, i)) + ada_at(ada, dims, b, shift, i)
        })
        .collect()
}

/// out[b,t,i] = base[b,t,i] + gate[b,i] · v[b,t,i].
fn gated_residual(base: &[f64], v: &[f64], ada: &[f64], dims: &Dims, gate: Ada) -> Vec<f64> {
    let (t, d) = (dims.tokens, dims.d);
    (0..v.len()).map(|k| base[k] + ada_at(ada, dims, k / (t * d), gate, k % d) * v[k]).collect()
}

/// Multi-head self-attention on qkv [B,T,3D]; returns (softmax probabilities [B,H,T,T], output [B,T,D]).
fn attention(qkv: &[f64], dims: &Dims) -> (Vec<f64>, Vec<f64>) {
    let (bn, t, d, nh) = (dims.batch, dims.tokens, dims.d, dims.heads);
    let hd = d / nh;
    let scale = 1.0 / (hd as f64).sqrt();
    let at = |b: usize, tok: usize, part: usize, h: usize, j: usize| qkv[(b * t + tok) * 3 * d + part * d + h * hd + j];
    let mut probs = vec![0.0; bn * nh * t * t];
    let mut out = vec![0.0; bn * t * d];
    for b in 0..bn {
        for h in 0..nh {
            for i in 0..t {
                let scores: Vec<f64> = (0..t).map(|k| (0..hd).map(|j| at(b, i, 0, h, j) * at(b, k, 1, h, j)).sum::<f64>() * scale).collect();
                let max = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                let e: Vec<f64> = scores.iter().map(|s| (s - max).exp()).collect();
                let sum: f64 = e.iter().sum();
                for k in 0..t {
                    let p = e[k] / sum;
                    probs[((b * nh + h) * t + i) * t + k] = p;
                    for j in 0..hd {
                        out[(b * t + i) * d + h * hd + j] += p * at(b, k, 2, h, j);
                    }
                }
            }
        }
    }
    (probs, out)
}

fn attention_back(qkv: &[f64], probs: &[f64], dout: &[f64], dims: &Dims) -> Vec<f64> {
    let (bn, t, d, nh) = (dims.batch, dims.tokens, dims.d, dims.heads);
    let hd = d / nh;
    let scale = 1.0 / (hd as f64).sqrt();
    let idx = |b: usize, tok: usize, part: usize, h: usize, j: usize| (b * t + tok) * 3 * d + part * d + h * hd + j;
    let mut dqkv = vec![0.0; qkv.len()];
    for b in 0..bn {
        for h in 0..nh {
            for i in 0..t {
                let p = |k: usize| probs[((b * nh + h) * t + i) * t + k];
                let dp: Vec<f64> = (0..t).map(|k| (0..hd).map(|j| dout[(b * t + i) * d + h * hd + j] * qkv[idx(b, k, 2, h, j)]).sum()).collect();
                let dot: f64 = (0..t).map(|k| p(k) * dp[k]).sum();
                for k in 0..t {
                    let ds = p(k) * (dp[k] - dot) * scale;
                    for j in 0..hd {
                        dqkv[idx(b, k, 2, h, j)] += p(k) * dout[(b * t + i) * d + h * hd + j];
                        dqkv[idx(b, i, 0, h, j)] += ds * qkv[idx(b, k, 1, h, j)];
                        dqkv[idx(b, k, 1, h, j)] += ds * qkv[idx(b, i, 0, h, j)];
                    }
                }
            }
        }
    }
    dqkv
}

/// Forward pass: y [B,T,D] and the cache for `backward`.
pub fn forward(dims: &Dims, x: &[f64], c: &[f64], w: &Named) -> (Vec<f64>, Cache) {
    let (bn, t, d, hid) = (dims.batch, dims.tokens, dims.d, dims.hidden);
    let rows = bn * t;
    let sc: Vec<f64> = c.iter().map(|&v| v * sigmoid(v)).collect();
    let ada = linear(&sc, &w["ada.weight"], &w["ada.bias"], bn, d, 6 * d);
    let (n1, inv1) = layer_norm(x, d);
    let m1 = modulate(&n1, &ada, dims, Ada::Shift1, Ada::Scale1);
    let qkv = linear(&m1, &w["qkv.weight"], &w["qkv.bias"], rows, d, 3 * d);
    let (probs, attn) = attention(&qkv, dims);
    let a = linear(&attn, &w["proj.weight"], &w["proj.bias"], rows, d, d);
    let h = gated_residual(x, &a, &ada, dims, Ada::Gate1);
    let (n2, inv2) = layer_norm(&h, d);
    let m2 = modulate(&n2, &ada, dims, Ada::Shift2, Ada::Scale2);
    let f1 = linear(&m2, &w["fc1.weight"], &w["fc1.bias"], rows, d, hid);
    let g: Vec<f64> = f1.iter().map(|&v| gelu(v)).collect();
    let f2 = linear(&g, &w["fc2.weight"], &w["fc2.bias"], rows, hid, d);
    let y = gated_residual(&h, &f2, &ada, dims, Ada::Gate2);
    (y, Cache { ada, n1, inv1, m1, qkv, probs, attn, a, n2, inv2, m2, f1, g, f2 })
}

/// Gradients of a modulate: adds d(shift), d(scale) into `dada` and returns d(input).
fn modulate_back(v: &[f64], dout: &[f64], ada: &[f64], dada: &mut [f64], dims: &Dims, shift: Ada, scale: Ada) -> Vec<f64> {
    let (t, d) = (dims.tokens, dims.d);
    (0..v.len())
        .map(|k| {
            let (b, i) = (k / (t * d), k % d);
            dada[b * 6 * d + shift as usize * d + i] += dout[k];
            dada[b * 6 * d + scale as usize * d + i] += dout[k] * v[k];
            dout[k] * (1.0 + ada_at(ada, dims, b, scale, i))
        })
        .collect()
}

/// Gradients of a gated residual: adds d(gate) into `dada` and returns d(v) (d(base) = dout).
fn gated_back(v: &[f64], dout: &[f64], ada: &[f64], dada: &mut [f64], dims: &Dims, gate: Ada) -> Vec<f64> {
    let (t, d) = (dims.tokens, dims.d);
    (0..v.len())
        .map(|k| {
            let (b, i) = (k / (t * d), k % d);
            dada[b * 6 * d + gate as usize * d + i] += dout[k] * v[k];
            dout[k] * ada_at(ada, dims, b, gate, i)
        })
        .collect()
}

/// Backward pass of sum(y·gy): gradients keyed `x`, `c` and every weight name.
pub fn backward(dims: &Dims, c: &[f64], w: &Named, cache: &Cache, gy: &[f64]) -> Named {
    let (bn, t, d, hid) = (dims.batch, dims.tokens, dims.d, dims.hidden);
    let rows = bn * t;
    let mut grads = Named::new();
    let mut dada = vec![0.0; bn * 6 * d];
    let df2 = gated_back(&cache.f2, gy, &cache.ada, &mut dada, dims, Ada::Gate2);
    let (dg, dw, db) = linear_back(&cache.g, &w["fc2.weight"], &df2, rows, hid, d);
    grads.insert("fc2.weight".into(), dw);
    grads.insert("fc2.bias".into(), db);
    let df1: Vec<f64> = dg.iter().zip(&cache.f1).map(|(g, &v)| g * gelu_grad(v)).collect();
    let (dm2, dw, db) = linear_back(&cache.m2, &w["fc1.weight"], &df1, rows, d, hid);
    grads.insert("fc1.weight".into(), dw);
    grads.insert("fc1.bias".into(), db);
    let dn2 = modulate_back(&cache.n2, &dm2, &cache.ada, &mut dada, dims, Ada::Shift2, Ada::Scale2);
    let dh: Vec<f64> = gy.iter().zip(layer_norm_back(&cache.n2, &cache.inv2, &dn2, d)).map(|(a, b)| a + b).collect();
    let da = gated_back(&cache.a, &dh, &cache.ada, &mut dada, dims, Ada::Gate1);
    let (dattn, dw, db) = linear_back(&cache.attn, &w["proj.weight"], &da, rows, d, d);
    grads.insert("proj.weight".into(), dw);
    grads.insert("proj.bias".into(), db);
    let dqkv = attention_back(&cache.qkv, &cache.probs, &dattn, dims);
    let (dm1, dw, db) = linear_back(&cache.m1, &w["qkv.weight"], &dqkv, rows, d, 3 * d);
    grads.insert("qkv.weight".into(), dw);
    grads.insert("qkv.bias".into(), db);
    let dn1 = modulate_back(&cache.n1, &dm1, &cache.ada, &mut dada, dims, Ada::Shift1, Ada::Scale1);
    let dx: Vec<f64> = dh.iter().zip(layer_norm_back(&cache.n1, &cache.inv1, &dn1, d)).map(|(a, b)| a + b).collect();
    let sc: Vec<f64> = c.iter().map(|&v| v * sigmoid(v)).collect();
    let (dsc, dw, db) = linear_back(&sc, &w["ada.weight"], &dada, bn, d, 6 * d);
    grads.insert("ada.weight".into(), dw);
    grads.insert("ada.bias".into(), db);
    let dc = dsc.iter().zip(c).map(|(g, &v)| g * sigmoid(v) * (1.0 + v * (1.0 - sigmoid(v)))).collect();
    grads.insert("x".into(), dx);
    grads.insert("c".into(), dc);
    grads
}

/// Tolerance of f32 GPU results against this f64 reference: |got − want| ≤ 1e-6 + 1e-5·|want|
/// element-wise, every value finite. Measured on lavapipe: the worst element of the block test
/// uses 0.28 of this bound (grad.ada.bias), the AdamW losses 0.02.
pub const REFERENCE_TOL: Tolerance = Tolerance::new(1e-6, 1e-5);

/// Panics naming `what` and the worst element unless `got` matches `want` within [`REFERENCE_TOL`].
pub fn assert_matches_reference(what: &str, got: &[f64], want: &[f64]) {
    check_close(what, got, want, REFERENCE_TOL).unwrap();
}

/// A block problem: sizes, inputs x, c, upstream gradient gy and weights, all exactly
/// representable in f32 (so the f32 GPU and this f64 reference see the same numbers).
pub struct Problem {
    pub dims: Dims,
    pub x: Vec<f64>,
    pub c: Vec<f64>,
    pub gy: Vec<f64>,
    pub weights: Named,
}

fn round_f32(v: Vec<f64>) -> Vec<f64> {
    v.into_iter().map(|x| x as f32 as f64).collect()
}

impl Problem {
    pub fn random(dims: Dims, seed: u64) -> Problem {
        let n = dims.batch * dims.tokens * dims.d;
        Problem {
            dims,
            x: round_f32(random_values(seed, n, 1.0)),
            c: round_f32(random_values(seed + 1, dims.batch * dims.d, 1.0)),
            gy: round_f32(random_values(seed + 2, n, 1.0)),
            weights: random_weights(&dims, seed + 3).into_iter().map(|(k, v)| (k, round_f32(v))).collect(),
        }
    }

    /// (name, shape, values) of every tensor of the parity input format.
    pub fn tensors(&self) -> Vec<(String, Vec<usize>, Vec<f64>)> {
        let Dims { batch: b, tokens: t, d, .. } = self.dims;
        let mut out = vec![
            ("x".to_string(), vec![b, t, d], self.x.clone()),
            ("c".to_string(), vec![b, d], self.c.clone()),
            ("gy".to_string(), vec![b, t, d], self.gy.clone()),
        ];
        for (name, shape) in self.dims.weight_shapes() {
            out.push((name.to_string(), shape, self.weights[name].clone()));
        }
        out
    }

    /// Reference y and gradients, keyed as the parity output (`y`, `grad.x`, `grad.qkv.weight`, ...).
    pub fn expected(&self) -> Named {
        let (y, cache) = forward(&self.dims, &self.x, &self.c, &self.weights);
        let mut out: Named = backward(&self.dims, &self.c, &self.weights, &cache, &self.gy)
            .into_iter()
            .map(|(k, v)| (format!("grad.{k}"), v))
            .collect();
        out.insert("y".into(), y);
        out
    }
}

/// Sizes of a whole DiT denoiser (the reference's view of `DitConfig`).
#[derive(Clone, Copy, Debug)]
pub struct ModelDims {
    pub batch: usize,
    pub tokens: usize,
    pub features: usize,
    pub d: usize,
    pub depth: usize,
    pub heads: usize,
    pub hidden: usize,
}

/// Width and longest period of the timestep sinusoid (DiT's TimestepEmbedder).
const FREQ_DIM: usize = 256;
const MAX_PERIOD: f64 = 10_000.0;

/// [cos(t·f_i) for i < h, sin(t·f_i) for i < h], f_i = 10000^(−i/h), h = dim / 2.
fn sinusoid(t: f64, dim: usize) -> Vec<f64> {
    let h = dim / 2;
    let freqs: Vec<f64> = (0..h).map(|i| MAX_PERIOD.powf(-(i as f64) / h as f64)).collect();
    freqs.iter().map(|f| (t * f).cos()).chain(freqs.iter().map(|f| (t * f).sin())).collect()
}

fn silu(v: &[f64]) -> Vec<f64> {
    v.iter().map(|&x| x * sigmoid(x)).collect()
}

/// The weights of `prefix.*` with the prefix removed (one block's names in the parity format).
fn scoped(w: &Named, prefix: &str) -> Named {
    w.iter().filter_map(|(k, v)| k.strip_prefix(prefix).map(|rest| (rest.to_string(), v.clone()))).collect()
}

/// The whole denoiser: c = t_embed(sinusoid(t)); h = in_proj(x) + pos_emb; `depth` blocks;
/// out = final.linear(LN(h)·(1 + scale) + shift) with shift, scale = split2(final.ada(silu(c))).
/// x [B, T, F], one timestep per window, weights by the model's parameter names → [B, T, F].
pub fn model_forward(m: &ModelDims, x: &[f64], timesteps: &[f64], w: &Named) -> Vec<f64> {
    let (bn, t, f, d) = (m.batch, m.tokens, m.features, m.d);
    let freqs: Vec<f64> = timesteps.iter().flat_map(|&ts| sinusoid(ts, FREQ_DIM)).collect();
    let e1 = silu(&linear(&freqs, &w["t_embed.fc1.weight"], &w["t_embed.fc1.bias"], bn, FREQ_DIM, d));
    let c = linear(&e1, &w["t_embed.fc2.weight"], &w["t_embed.fc2.bias"], bn, d, d);
    let projected = linear(x, &w["in_proj.weight"], &w["in_proj.bias"], bn * t, f, d);
    let mut h: Vec<f64> = projected.iter().enumerate().map(|(k, v)| v + w["pos_emb"][k % (t * d)]).collect();
    let dims = Dims { batch: bn, tokens: t, d, hidden: m.hidden, heads: m.heads };
    for i in 0..m.depth {
        h = forward(&dims, &h, &c, &scoped(w, &format!("blocks.{i}."))).0;
    }
    let ada = linear(&silu(&c), &w["final.ada.weight"], &w["final.ada.bias"], bn, d, 2 * d);
    let (n, _) = layer_norm(&h, d);
    let modulated: Vec<f64> = (0..n.len())
        .map(|k| {
            let (b, i) = (k / (t * d), k % d);
            n[k] * (1.0 + ada[b * 2 * d + d + i]) + ada[b * 2 * d + i]
        })
        .collect();
    linear(&modulated, &w["final.linear.weight"], &w["final.linear.bias"], bn * t, d, f)
}
