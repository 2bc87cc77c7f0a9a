// Shared by attention.wgsl (qkv from a storage buffer) and attention_texture.wgsl (qkv from a
// texture): the parameters, the bindings both use, the forward and the backward, which read qkv
// through the `qkv_at` each of them defines. Appended to both sources (shaders.rs).

struct Params {
    batch: u32,
    tokens: u32,
    heads: u32,
    head_dim: u32,  // in vec4 units
    scale: f32,     // softmax scale, 1 / sqrt(head_dim)
    has_mask: u32,
    causal: u32,
    write_probs: u32, // attention_forward_short: whether P goes to out1 (a backward needs it)
}

// Each source also declares `in1` (forward: the mask; backward: P [B, H, T, T]) and `in3`
// (backward, k and v: dS [B, H, T, T]) and defines `qkv_at` and `do_at` (dO [B, T, D]).
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(8) var<storage, read_write> out0: array<vec4<f32>>; // forward: O; backward: dqkv
@group(0) @binding(9) var<storage, read_write> out1: array<f32>; // forward: P; backward (q): dS

fn row_index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * 64u;
}

// (token, head, batch item) of invocation row ((b * H) + h) * T + t.
fn token_head_item(row: u32) -> vec3<u32> {
    return vec3<u32>(row % p.tokens, (row / p.tokens) % p.heads, row / (p.tokens * p.heads));
}

// Offset (vec4 units) of feature 0 of head h of part (0 = q, 1 = k, 2 = v) of token t in batch
// item b.
fn qkv_offset(b: u32, t: u32, part: u32, h: u32) -> u32 {
    let d = p.heads * p.head_dim;
    return (b * p.tokens + t) * 3u * d + part * d + h * p.head_dim;
}

// Offset (vec4 units) of head h of token t in an [B, T, D] tensor.
fn out_offset(b: u32, t: u32, h: u32) -> u32 {
    return (b * p.tokens + t) * p.heads * p.head_dim + h * p.head_dim;
}

// The scaled score q_i . k_j of head h in batch item b, or -3.4e38 (below every real score, so
// it never raises the maximum) where the mask hides key j.
fn score(b: u32, i: u32, h: u32, j: u32) -> f32 {
    let visible = p.causal == 0u || j <= i;
    if !(visible && (p.has_mask == 0u || in1[b * p.tokens + j] > 0.5)) {
        return -3.4e38;
    }
    var acc = vec4<f32>(0.0);
    for (var d = 0u; d < p.head_dim; d++) {
        acc = fma(qkv_at(b, i, 0u, h, d), qkv_at(b, j, 1u, h, d), acc);
    }
    return (acc.x + acc.y + acc.z + acc.w) * p.scale;
}

@compute @workgroup_size(64)
fn attention_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let row = row_index(gid, groups);
    if row >= p.batch * p.heads * p.tokens {
        return;
    }
    let t_h_b = token_head_item(row);
    let i = t_h_b.x;
    let h = t_h_b.y;
    let b = t_h_b.z;
    let prow = row * p.tokens;
    var mx = -3.4e38;
    for (var j = 0u; j < p.tokens; j++) {
        let s = score(b, i, h, j);
        mx = max(mx, s);
        out1[prow + j] = s;
    }
    var total = 0.0;
    for (var j = 0u; j < p.tokens; j++) {
        var e = 0.0;
        if out1[prow + j] > -3.0e38 {
            e = exp(out1[prow + j] - mx);
        }
        out1[prow + j] = e;
        total += e;
    }
    let inv = select(0.0, 1.0 / total, total > 0.0);
    for (var j = 0u; j < p.tokens; j++) {
        out1[prow + j] *= inv;
    }
    let o = out_offset(b, i, h);
    for (var d = 0u; d < p.head_dim; d++) {
        var acc = vec4<f32>(0.0);
        for (var j = 0u; j < p.tokens; j++) {
            acc = fma(vec4<f32>(out1[prow + j]), qkv_at(b, j, 2u, h, d), acc);
        }
        out0[o + d] = acc;
    }
}

// Most tokens attention_forward_short keeps one query row's scores for.
const SHORT_TOKENS: u32 = 32u;

// attention_forward for at most SHORT_TOKENS tokens: the row's scores and probabilities stay in
// the invocation's own array instead of going through out1 (on llvmpipe every storage access is
// a per-lane gather or scatter), and P is written only where a backward needs it. The same
// arithmetic in the same order, so the same values.
@compute @workgroup_size(64)
fn attention_forward_short(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let row = row_index(gid, groups);
    if row >= p.batch * p.heads * p.tokens {
        return;
    }
    let t_h_b = token_head_item(row);
    let i = t_h_b.x;
    let h = t_h_b.y;
    let b = t_h_b.z;
    var e: array<f32, SHORT_TOKENS>;
    var mx = -3.4e38;
    for (var j = 0u; j < p.tokens; j++) {
        let s = score(b, i, h, j);
        mx = max(mx, s);
        e[j] = s;
    }
    var total = 0.0;
    for (var j = 0u; j < p.tokens; j++) {
        var x = 0.0;
        if e[j] > -3.0e38 {
            x = exp(e[j] - mx);
        }
        e[j] = x;
        total += x;
    }
    let inv = select(0.0, 1.0 / total, total > 0.0);
    let prow = row * p.tokens;
    for (var j = 0u; j < p.tokens; j++) {
        e[j] *= inv;
        if p.write_probs != 0u {
            out1[prow + j] = e[j];
        }
    }
    let o = out_offset(b, i, h);
    for (var d = 0u; d < p.head_dim; d++) {
        var acc = vec4<f32>(0.0);
        for (var j = 0u; j < p.tokens; j++) {
            acc = fma(vec4<f32>(e[j]), qkv_at(b, j, 2u, h, d), acc);
        }
        out0[o + d] = acc;
    }
}

// dP_ij = dO_i . v_j of head h in batch item b (both backward_q kernels).
fn d_prob(b: u32, i: u32, h: u32, j: u32) -> f32 {
    var acc = vec4<f32>(0.0);
    for (var d = 0u; d < p.head_dim; d++) {
        acc = fma(do_at(b, i, h, d), qkv_at(b, j, 2u, h, d), acc);
    }
    return acc.x + acc.y + acc.z + acc.w;
}

// Per query row i: dP_ij = dO_i . v_j, dS_ij = P_ij (dP_ij - sum_j P_ij dP_ij) (saved to out1),
// dq_i = scale * sum_j dS_ij k_j (written into the q part of dqkv = out0). P = in1, dO = do_at.
@compute @workgroup_size(64)
fn attention_backward_q(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let row = row_index(gid, groups);
    if row >= p.batch * p.heads * p.tokens {
        return;
    }
    let t_h_b = token_head_item(row);
    let i = t_h_b.x;
    let h = t_h_b.y;
    let b = t_h_b.z;
    let prow = row * p.tokens;
    var weighted = 0.0;
    for (var j = 0u; j < p.tokens; j++) {
        let dp = d_prob(b, i, h, j);
        out1[prow + j] = dp;
        weighted += in1[prow + j] * dp;
    }
    for (var j = 0u; j < p.tokens; j++) {
        out1[prow + j] = in1[prow + j] * (out1[prow + j] - weighted);
    }
    let dq = qkv_offset(b, i, 0u, h);
    for (var d = 0u; d < p.head_dim; d++) {
        var acc = vec4<f32>(0.0);
        for (var j = 0u; j < p.tokens; j++) {
            acc = fma(vec4<f32>(out1[prow + j]), qkv_at(b, j, 1u, h, d), acc);
        }
        out0[dq + d] = acc * p.scale;
    }
}

// Per key row j: dk_j = scale * sum_i dS_ij q_i, dv_j = sum_i P_ij dO_i, written into the k and
// v parts of dqkv = out0. P = in1, dO = do_at, dS = in3.
@compute @workgroup_size(64)
fn attention_backward_kv(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let row = row_index(gid, groups);
    if row >= p.batch * p.heads * p.tokens {
        return;
    }
    let t_h_b = token_head_item(row);
    let j = t_h_b.x;
    let h = t_h_b.y;
    let b = t_h_b.z;
    let head_rows = (b * p.heads + h) * p.tokens;
    let dk = qkv_offset(b, j, 1u, h);
    let dv = qkv_offset(b, j, 2u, h);
    for (var d = 0u; d < p.head_dim; d++) {
        var acc_k = vec4<f32>(0.0);
        var acc_v = vec4<f32>(0.0);
        for (var i = 0u; i < p.tokens; i++) {
            let pij = (head_rows + i) * p.tokens + j;
            acc_k = fma(vec4<f32>(in3[pij]), qkv_at(b, i, 0u, h, d), acc_k);
            acc_v = fma(vec4<f32>(in1[pij]), do_at(b, i, h, d), acc_v);
        }
        out0[dk + d] = acc_k * p.scale;
        out0[dv + d] = acc_v;
    }
}

// attention_backward_q for at most SHORT_TOKENS tokens: the row of P and of dP stay in the
// invocation's own arrays, dS is written once. Same arithmetic in the same order.
@compute @workgroup_size(64)
fn attention_backward_q_short(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let row = row_index(gid, groups);
    if row >= p.batch * p.heads * p.tokens {
        return;
    }
    let t_h_b = token_head_item(row);
    let i = t_h_b.x;
    let h = t_h_b.y;
    let b = t_h_b.z;
    let prow = row * p.tokens;
    var probs: array<f32, SHORT_TOKENS>;
    var ds: array<f32, SHORT_TOKENS>;
    var weighted = 0.0;
    for (var j = 0u; j < p.tokens; j++) {
        let dp = d_prob(b, i, h, j);
        probs[j] = in1[prow + j];
        ds[j] = dp;
        weighted += probs[j] * dp;
    }
    for (var j = 0u; j < p.tokens; j++) {
        ds[j] = probs[j] * (ds[j] - weighted);
        out1[prow + j] = ds[j];
    }
    let dq = qkv_offset(b, i, 0u, h);
    for (var d = 0u; d < p.head_dim; d++) {
        var acc = vec4<f32>(0.0);
        for (var j = 0u; j < p.tokens; j++) {
            acc = fma(vec4<f32>(ds[j]), qkv_at(b, j, 1u, h, d), acc);
        }
        out0[dq + d] = acc * p.scale;
    }
}

// attention_backward_kv for at most SHORT_TOKENS tokens: column j of P and of dS is gathered
// once into the invocation's own arrays instead of once per feature group. Same arithmetic in
// the same order.
@compute @workgroup_size(64)
fn attention_backward_kv_short(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let row = row_index(gid, groups);
    if row >= p.batch * p.heads * p.tokens {
        return;
    }
    let t_h_b = token_head_item(row);
    let j = t_h_b.x;
    let h = t_h_b.y;
    let b = t_h_b.z;
    let head_rows = (b * p.heads + h) * p.tokens;
    var probs: array<f32, SHORT_TOKENS>;
    var ds: array<f32, SHORT_TOKENS>;
    for (var i = 0u; i < p.tokens; i++) {
        let pij = (head_rows + i) * p.tokens + j;
        probs[i] = in1[pij];
        ds[i] = in3[pij];
    }
    let dk = qkv_offset(b, j, 1u, h);
    let dv = qkv_offset(b, j, 2u, h);
    for (var d = 0u; d < p.head_dim; d++) {
        var acc_k = vec4<f32>(0.0);
        var acc_v = vec4<f32>(0.0);
        for (var i = 0u; i < p.tokens; i++) {
            acc_k = fma(vec4<f32>(ds[i]), qkv_at(b, i, 0u, h, d), acc_k);
            acc_v = fma(vec4<f32>(probs[i]), do_at(b, i, h, d), acc_v);
        }
        out0[dk + d] = acc_k * p.scale;
        out0[dv + d] = acc_v;
    }
}
