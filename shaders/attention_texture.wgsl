// The attention of attention_common.wgsl (appended to this file) reading the packed qkv
// [B·T, 3D] and, in the backward, dO [B·T, D] from rgba32float textures (texel (c, row):
// features 4c .. 4c + 3 of token row), which llvmpipe loads as whole vectors where it gathers
// storage buffers lane by lane. Same arithmetic in the same order as the buffer kernels, so the
// same results. The forward binds qkv's texture again in dO's place (unused there).

@group(0) @binding(1) var qkv: texture_storage_2d<rgba32float, read>;
@group(0) @binding(2) var d_out: texture_storage_2d<rgba32float, read>;
@group(0) @binding(3) var<storage, read> in1: array<f32>;  // forward: mask; backward: P
@group(0) @binding(4) var<storage, read> in3: array<f32>;  // backward (k, v): dS

// Features 4d .. 4d + 3 of head h of part `part` of token t in batch item b.
fn qkv_at(b: u32, t: u32, part: u32, h: u32, d: u32) -> vec4<f32> {
    let column = (part * p.heads + h) * p.head_dim + d;
    return textureLoad(qkv, vec2<i32>(i32(column), i32(b * p.tokens + t)));
}

// Features 4d .. 4d + 3 of head h of dO's token t in batch item b.
fn do_at(b: u32, t: u32, h: u32, d: u32) -> vec4<f32> {
    return textureLoad(d_out, vec2<i32>(i32(h * p.head_dim + d), i32(b * p.tokens + t)));
}
