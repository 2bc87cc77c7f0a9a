// The element-wise kernels of elementwise.wgsl for CPU adapters, reading flat textures
// (flat_texture.wgsl, appended) and writing a storage buffer: one texel, 4 elements, per
// invocation, stored as one vec4 (llvmpipe stores a vec4 ~1.7x as fast as four scalars; a
// tensor's buffer is a whole number of texels, so the last texel's spare lanes land in its
// padding). Binary ops only for operands of the output's shape. elementwise_common.wgsl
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
