// The element-wise kernels of elementwise.wgsl for CPU adapters, reading flat textures
// (flat_texture.wgsl, appended) and writing a storage buffer: one texel, 4 elements, per
// invocation, stored as one vec4 (llvmpipe stores a vec4 ~1.7x as fast as four scalars; a
// tensor's buffer is a whole number of texels, so the last texel's spare lanes land in its
// padding). Binary ops for operands of the output's shape, and for operands that repeat along it
// (binary_repeating). elementwise_common.wgsl
// (appended) has the arithmetic, so the values are those of the buffer kernels.

@group(0) @binding(1) var in0: texture_storage_2d<rgba32float, read>;
@group(0) @binding(2) var in1: texture_storage_2d<rgba32float, read>;
@group(0) @binding(8) var<storage, read_write> out0: array<vec4<f32>>;

// The unary kernels' op, fixed per pipeline (elementwise.rs builds one per op): llvmpipe runs
// every case of a switch on a uniform value, masked, so with p.op a GELU also paid for the nine
// other ops. Resolved when the pipeline is made, the switch keeps only its case.
override UNARY_OP: u32 = 0u;

// Elements 4q .. 4q + 3 of the output (those past n are padding).
fn store_texel(q: u32, v: vec4<f32>) {
    out0[q] = v;
}

// out0 = op(in0).
@compute @workgroup_size(256)
fn unary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let q = linear_index(gid, groups);
    if 4u * q >= p.n {
        return;
    }
    let x = flat_texel(in0, q, p.texels_per_row);
    store_texel(q, vec4<f32>(unary_forward(UNARY_OP, x.x), unary_forward(UNARY_OP, x.y), unary_forward(UNARY_OP, x.z), unary_forward(UNARY_OP, x.w)));
}

// out0 = dx = dy * op'(x), with x = in0 and dy = in1.
@compute @workgroup_size(256)
fn unary_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let q = linear_index(gid, groups);
    if 4u * q >= p.n {
        return;
    }
    let x = flat_texel(in0, q, p.texels_per_row);
    let dy = flat_texel(in1, q, p.texels_per_row);
    let d = vec4<f32>(unary_derivative(UNARY_OP, x.x), unary_derivative(UNARY_OP, x.y), unary_derivative(UNARY_OP, x.z), unary_derivative(UNARY_OP, x.w));
    store_texel(q, dy * d);
}

// out0 = in0 (op) in1, both of the output's shape.
@compute @workgroup_size(256)
fn binary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let q = linear_index(gid, groups);
    if 4u * q >= p.n {
        return;
    }
    store_texel(q, combine4(flat_texel(in0, q, p.texels_per_row), flat_texel(in1, q, p.texels_per_row)));
}

// Element (i / repeat) % period of a flat operand: the one output element i reads.
fn repeating_element(t: texture_storage_2d<rgba32float, read>, i: u32, repeat: u32, period: u32) -> f32 {
    let j = (i / repeat) % period;
    return flat_texel(t, j / 4u, p.texels_per_row)[j % 4u];
}

// out0 = in0 (op) in1 where each operand's sizes other than 1 are one run of the output's
// dimensions, so that it repeats along the flat output (elementwise.rs, `repetition`): an operand
// of the output's shape, a bias [F] over [B, T, F], per-window factors [B, 1, 1], a scalar. The
// generic broadcast of elementwise.wgsl walks every dimension per element (a [B, T, 221] product
// ran at 0.4 GB/s); this takes a quotient and a remainder.
@compute @workgroup_size(256)
fn binary_repeating(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let q = linear_index(gid, groups);
    if 4u * q >= p.n {
        return;
    }
    let i = 4u * q;
    let a = vec4<f32>(repeating_element(in0, i, p.a_repeat, p.a_period), repeating_element(in0, i + 1u, p.a_repeat, p.a_period),
        repeating_element(in0, i + 2u, p.a_repeat, p.a_period), repeating_element(in0, i + 3u, p.a_repeat, p.a_period));
    let b = vec4<f32>(repeating_element(in1, i, p.b_repeat, p.b_period), repeating_element(in1, i + 1u, p.b_repeat, p.b_period),
        repeating_element(in1, i + 2u, p.b_repeat, p.b_period), repeating_element(in1, i + 3u, p.b_repeat, p.b_period));
    store_texel(q, combine4(a, b));
}
