// The attention forward of attention_common.wgsl (appended to this file) reading the packed
// qkv [B·T, 3D] from an rgba32float texture (texel (c, row): features 4c .. 4c + 3 of token
// row), which llvmpipe loads as whole vectors where it gathers storage buffers lane by lane.
// Same arithmetic in the same order as the buffer kernel, so the same results.

@group(0) @binding(1) var qkv: texture_2d<f32>;

// Features 4d .. 4d + 3 of head h of part `part` of token t in batch item b.
fn qkv_at(b: u32, t: u32, part: u32, h: u32, d: u32) -> vec4<f32> {
    let column = (part * p.heads + h) * p.head_dim + d;
    return textureLoad(qkv, vec2<i32>(i32(column), i32(b * p.tokens + t)), 0);
}
