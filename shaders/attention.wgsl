// Fused multi-head self-attention over a packed qkv tensor [B, T, 3D] laid out as [q | k | v],
// each split into H heads of Dh = D / H consecutive features, with an optional key-padding mask
// [B, T] (1 = attend, 0 = padding) and an optional causal mask (query i sees keys j <= i, as in
// CLIP's text transformer). Masked keys get probability 0, so the backward needs no mask: the
// probabilities carry it. The forward saves the attention probabilities P [B, H, T, T]
// for the backward. One invocation per (batch, head, token) row: index ((b * H) + h) * T + i.
// Short sequences (tens of tokens) keep each row's loops small; probabilities go through global
// memory so any T works. Features move as vec4 (Dh % 4 == 0): on CPU adapters each load is a
// per-lane gather, and vec4 loads cut their number.

// The forward is in attention_common.wgsl, appended to this file.

@group(0) @binding(1) var<storage, read> qkv: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> in2: array<vec4<f32>>;  // backward: dO [B, T, D]
@group(0) @binding(4) var<storage, read> in3: array<f32>;  // backward (k, v): dS [B, H, T, T]

// Offset (vec4 units) of feature 0 of head h of part (0 = q, 1 = k, 2 = v) of token t in batch
// item b.
fn qkv_offset(b: u32, t: u32, part: u32, h: u32) -> u32 {
    let d = p.heads * p.head_dim;
    return (b * p.tokens + t) * 3u * d + part * d + h * p.head_dim;
}

// Features 4d .. 4d + 3 of head h of part `part` of token t in batch item b.
fn qkv_at(b: u32, t: u32, part: u32, h: u32, d: u32) -> vec4<f32> {
    return qkv[qkv_offset(b, t, part, h) + d];
}

// Per query row i: dP_ij = dO_i . v_j, dS_ij = P_ij (dP_ij - sum_j P_ij dP_ij) (saved to out1),
// dq_i = scale * sum_j dS_ij k_j (written into the q part of dqkv = out0). P = in1, dO = in2.
@compute @workgroup_size(64)
fn attention_backward_q(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let row = row_index(gid, groups);
    if row >= p.batch * p.heads * p.tokens {
        return;
    }
    let i = row % p.tokens;
    let h = (row / p.tokens) % p.heads;
    let b = row / (p.tokens * p.heads);
    let prow = row * p.tokens;
    let go = out_offset(b, i, h);
    var weighted = 0.0;
    for (var j = 0u; j < p.tokens; j++) {
        let v = qkv_offset(b, j, 2u, h);
        var acc = vec4<f32>(0.0);
        for (var d = 0u; d < p.head_dim; d++) {
            acc = fma(in2[go + d], qkv[v + d], acc);
        }
        let dp = acc.x + acc.y + acc.z + acc.w;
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
            acc = fma(vec4<f32>(out1[prow + j]), qkv[qkv_offset(b, j, 1u, h) + d], acc);
        }
        out0[dq + d] = acc * p.scale;
    }
}

// Per key row j: dk_j = scale * sum_i dS_ij q_i, dv_j = sum_i P_ij dO_i, written into the k and
// v parts of dqkv = out0. P = in1, dO = in2, dS = in3.
@compute @workgroup_size(64)
fn attention_backward_kv(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let row = row_index(gid, groups);
    if row >= p.batch * p.heads * p.tokens {
        return;
    }
    let j = row % p.tokens;
    let h = (row / p.tokens) % p.heads;
    let b = row / (p.tokens * p.heads);
    let head_rows = (b * p.heads + h) * p.tokens;
    let dk = qkv_offset(b, j, 1u, h);
    let dv = qkv_offset(b, j, 2u, h);
    for (var d = 0u; d < p.head_dim; d++) {
        var acc_k = vec4<f32>(0.0);
        var acc_v = vec4<f32>(0.0);
        for (var i = 0u; i < p.tokens; i++) {
            let pij = (head_rows + i) * p.tokens + j;
            acc_k = fma(vec4<f32>(in3[pij]), qkv[qkv_offset(b, i, 0u, h) + d], acc_k);
            acc_v = fma(vec4<f32>(in1[pij]), in2[out_offset(b, i, h) + d], acc_v);
        }
        out0[dk + d] = acc_k * p.scale;
        out0[dv + d] = acc_v;
    }
}
