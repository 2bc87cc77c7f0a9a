// Fused multi-head self-attention over a packed qkv tensor [B, T, 3D] laid out as [q | k | v],
// each split into H heads of Dh = D / H consecutive features, with an optional key-padding mask
// [B, T] (1 = attend, 0 = padding) and an optional causal mask (query i sees keys j <= i, as in
// CLIP's text transformer). Masked keys get probability 0, so the backward needs no mask: the
// probabilities carry it. The forward saves the attention probabilities P [B, H, T, T]
// for the backward. One invocation per (batch, head, token) row: index ((b * H) + h) * T + i.
// Short sequences (tens of tokens) keep each row's loops small; probabilities go through global
// memory so any T works. Features move as vec4 (Dh % 4 == 0): on CPU adapters each load is a
// per-lane gather, and vec4 loads cut their number.

// The forward and the backward are in attention_common.wgsl, appended to this file.

@group(0) @binding(1) var<storage, read> qkv: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;  // forward: mask; backward: P
@group(0) @binding(3) var<storage, read> in2: array<vec4<f32>>;  // backward: dO [B, T, D]
@group(0) @binding(4) var<storage, read> in3: array<f32>;  // backward (k, v): dS

// Features 4d .. 4d + 3 of head h of dO's token t in batch item b.
fn do_at(b: u32, t: u32, h: u32, d: u32) -> vec4<f32> {
    return in2[out_offset(b, t, h) + d];
}

// Features 4d .. 4d + 3 of head h of part `part` of token t in batch item b.
fn qkv_at(b: u32, t: u32, part: u32, h: u32, d: u32) -> vec4<f32> {
    return qkv[qkv_offset(b, t, part, h) + d];
}
