// The PPO loss terms of each sample in one kernel, and their gradients in another (one
// invocation per sample; what the loss built from element-wise tape ops took ~50 dispatches of
// tiny vectors for each way). Terms of row i (out0 of ppo_terms, [N, 6]):
//   0: policy + value_coef · value + bound_coef · bound (the per-sample loss but the entropy)
//   1: policy = max(−adv · ratio, −adv · clamp(ratio, 1 − clip, 1 + clip))
//   2: value = (V − return)²
//   3: bound = Σ_A relu(mean − 1)² + relu(−1 − mean)²
//   4: kl = (ratio − 1) − ln ratio
//   5: clipped = 1 when ratio lies outside [1 − clip, 1 + clip]
// with logp = Σ_A log N(action; mean, exp(log_std)²), ratio = exp(logp − old_logp).
// Inputs: in0 mean [N, A], in1 log_std [A], in2 V [N], in3 actions [N, A],
// in4 (old_logp, adv, return) [N, 3]; the backward also reads in5 = dterms [N, 6].

struct Params {
    n: u32,
    a: u32,
    clip: f32,
    value_coef: f32,
    bound_coef: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> mean: array<f32>;
@group(0) @binding(2) var<storage, read> log_std: array<f32>;
@group(0) @binding(3) var<storage, read> value: array<f32>;
@group(0) @binding(4) var<storage, read> actions: array<f32>;
@group(0) @binding(5) var<storage, read> samples: array<f32>;
@group(0) @binding(6) var<storage, read> dterms: array<f32>;
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;
@group(0) @binding(9) var<storage, read_write> out1: array<f32>;
@group(0) @binding(10) var<storage, read_write> out2: array<f32>;

const HALF_LN_2PI: f32 = 0.918938533204672742;

fn index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * 64u;
}

// (logp, bound term) of row i.
fn density(i: u32) -> vec2<f32> {
    var sq = 0.0;
    var sum_log_std = 0.0;
    var bound = 0.0;
    for (var k = 0u; k < p.a; k++) {
        let m = mean[i * p.a + k];
        let z = (actions[i * p.a + k] - m) * exp(-log_std[k]);
        sq += z * z;
        sum_log_std += log_std[k];
        let over = max(m - 1.0, 0.0);
        let under = max(-1.0 - m, 0.0);
        bound += over * over + under * under;
    }
    return vec2<f32>(-0.5 * sq - (sum_log_std + f32(p.a) * HALF_LN_2PI), bound);
}

// What both kernels need of row i: the ratio and both surrogates (clip range [lo, hi]).
struct Ratio {
    log_ratio: f32,
    ratio: f32,
    adv: f32,
    bound: f32,
    lo: f32,
    hi: f32,
    surr_unclipped: f32,
    surr_clipped: f32,
}

fn ratio_of(i: u32) -> Ratio {
    let d = density(i);
    let log_ratio = d.x - samples[3u * i];
    let ratio = exp(log_ratio);
    let adv = samples[3u * i + 1u];
    let lo = 1.0 - p.clip;
    let hi = 1.0 + p.clip;
    return Ratio(log_ratio, ratio, adv, d.y, lo, hi, -adv * ratio, -adv * clamp(ratio, lo, hi));
}

@compute @workgroup_size(64)
fn ppo_terms(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = index(gid, groups);
    if i >= p.n {
        return;
    }
    let r = ratio_of(i);
    let policy = max(r.surr_unclipped, r.surr_clipped);
    let dv = value[i] - samples[3u * i + 2u];
    let o = 6u * i;
    out0[o] = policy + p.value_coef * dv * dv + p.bound_coef * r.bound;
    out0[o + 1u] = policy;
    out0[o + 2u] = dv * dv;
    out0[o + 3u] = r.bound;
    out0[o + 4u] = (r.ratio - 1.0) - r.log_ratio;
    out0[o + 5u] = select(0.0, 1.0, r.ratio < r.lo || r.ratio > r.hi);
}

// out0 = d mean [N, A], out1 = d log_std per row [N, A] (summed over the rows afterwards),
// out2 = d V [N]. The diagnostics (kl, clipped) pass no gradient.
@compute @workgroup_size(64)
fn ppo_terms_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = index(gid, groups);
    if i >= p.n {
        return;
    }
    let o = 6u * i;
    let g_policy = dterms[o] + dterms[o + 1u];
    let g_value = p.value_coef * dterms[o] + dterms[o + 2u];
    let g_bound = p.bound_coef * dterms[o] + dterms[o + 3u];
    let r = ratio_of(i);
    // max(surr1, surr2) takes the slope of the larger one; clamp passes the slope inside (lo, hi).
    let inside = select(0.0, 1.0, r.ratio > r.lo) - select(0.0, 1.0, r.ratio > r.hi);
    let d_policy_d_ratio = select(-r.adv * inside, -r.adv, r.surr_unclipped > r.surr_clipped);
    let d_logp = g_policy * d_policy_d_ratio * r.ratio;
    for (var k = 0u; k < p.a; k++) {
        let j = i * p.a + k;
        let m = mean[j];
        let inv_std = exp(-log_std[k]);
        let z = (actions[j] - m) * inv_std;
        out0[j] = d_logp * z * inv_std + g_bound * 2.0 * (max(m - 1.0, 0.0) - max(-1.0 - m, 0.0));
        out1[j] = d_logp * (z * z - 1.0);
    }
    out2[i] = g_value * 2.0 * (value[i] - samples[3u * i + 2u]);
}
