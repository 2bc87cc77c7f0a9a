// Shared by attention.wgsl (qkv from a storage buffer) and attention_texture.wgsl (qkv from a
// texture): the parameters, the bindings both use, and the forward, which reads qkv through the
// `qkv_at` each of them defines. Appended to both sources (shaders.rs).

struct Params {
    batch: u32,
    tokens: u32,
    heads: u32,
    head_dim: u32,  // in vec4 units
    scale: f32,     // softmax scale, 1 / sqrt(head_dim)
    has_mask: u32,
    causal: u32,
    _pad0: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(2) var<storage, read> in1: array<f32>;  // forward: mask; backward: P
@group(0) @binding(8) var<storage, read_write> out0: array<vec4<f32>>; // forward: O; backward: dqkv
@group(0) @binding(9) var<storage, read_write> out1: array<f32>; // forward: P; backward (q): dS

fn row_index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * 64u;
}

// Offset (vec4 units) of head h of token t in an [B, T, D] tensor.
fn out_offset(b: u32, t: u32, h: u32) -> u32 {
    return (b * p.tokens + t) * p.heads * p.head_dim + h * p.head_dim;
}

@compute @workgroup_size(64)
fn attention_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let row = row_index(gid, groups);
    if row >= p.batch * p.heads * p.tokens {
        return;
    }
    let i = row % p.tokens;
    let h = (row / p.tokens) % p.heads;
    let b = row / (p.tokens * p.heads);
    let prow = row * p.tokens;
    var mx = -3.4e38;
    for (var j = 0u; j < p.tokens; j++) {
        var s = -3.4e38;
        let visible = p.causal == 0u || j <= i;
        if visible && (p.has_mask == 0u || in1[b * p.tokens + j] > 0.5) {
            var acc = vec4<f32>(0.0);
            for (var d = 0u; d < p.head_dim; d++) {
                acc = fma(qkv_at(b, i, 0u, h, d), qkv_at(b, j, 1u, h, d), acc);
            }
            s = (acc.x + acc.y + acc.z + acc.w) * p.scale;
            mx = max(mx, s);
        }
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
