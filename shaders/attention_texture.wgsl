// attention_forward of attention.wgsl reading the packed qkv [B·T, 3D] from an rgba32float
// texture (texel (c, row): features 4c .. 4c + 3 of token row), which llvmpipe loads as whole
// vectors where it gathers storage buffers lane by lane. Same arithmetic in the same order,
// so the same results; the mask, P and the output stay storage buffers.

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
@group(0) @binding(1) var qkv: texture_2d<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;  // mask
@group(0) @binding(8) var<storage, read_write> out0: array<vec4<f32>>; // O
@group(0) @binding(9) var<storage, read_write> out1: array<f32>; // P

fn row_index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * 64u;
}

// Texel column of feature 0 of head h of part (0 = q, 1 = k, 2 = v).
fn texel_column(part: u32, h: u32) -> i32 {
    return i32((part * p.heads + h) * p.head_dim);
}

// Offset (vec4 units) of head h of token t in an [B, T, D] tensor.
fn out_offset(b: u32, t: u32, h: u32) -> u32 {
    return (b * p.tokens + t) * p.heads * p.head_dim + h * p.head_dim;
}

@compute @workgroup_size(64)
fn attention_forward_texture(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let row = row_index(gid, groups);
    if row >= p.batch * p.heads * p.tokens {
        return;
    }
    let i = row % p.tokens;
    let h = (row / p.tokens) % p.heads;
    let b = row / (p.tokens * p.heads);
    let prow = row * p.tokens;
    let q = texel_column(0u, h);
    let qrow = i32(b * p.tokens + i);
    var mx = -3.4e38;
    for (var j = 0u; j < p.tokens; j++) {
        var s = -3.4e38;
        let visible = p.causal == 0u || j <= i;
        if visible && (p.has_mask == 0u || in1[b * p.tokens + j] > 0.5) {
            let k = texel_column(1u, h);
            let krow = i32(b * p.tokens + j);
            var acc = vec4<f32>(0.0);
            for (var d = 0u; d < p.head_dim; d++) {
                acc = fma(textureLoad(qkv, vec2<i32>(q + i32(d), qrow), 0), textureLoad(qkv, vec2<i32>(k + i32(d), krow), 0), acc);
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
            acc = fma(vec4<f32>(out1[prow + j]), textureLoad(qkv, vec2<i32>(texel_column(2u, h) + i32(d), i32(b * p.tokens + j)), 0), acc);
        }
        out0[o + d] = acc;
    }
}
