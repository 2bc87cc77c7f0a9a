// Element-wise kernels: unary activations and their backwards (op code in the parameters, so all
// unary ops share one pipeline), and broadcasting binary ops over up to 8 dimensions.
// Each invocation handles 4 consecutive elements (fewer invocations: cheaper on CPU adapters);
// invocation index = gid.x + gid.y * num_workgroups.x * 256 (dispatches split in 2D when large).
// This file reads storage buffers (GPUs); elementwise_texture.wgsl has the CPU adapters'
// variants. elementwise_common.wgsl (appended) has the op codes and the arithmetic.

@group(0) @binding(1) var<storage, read> in0: array<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;

// Every kernel below takes a straight-line path for an invocation's 4 elements when all 4 exist
// and loops only in the last, partial invocation: llvmpipe runs a loop with a data-dependent
// bound ~3x slower than the same 4 statements (measured on an add of 0.1-1.6 M elements).

// out0 = op(in0).
@compute @workgroup_size(256)
fn unary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let first = 4u * linear_index(gid, groups);
    if first + 3u < p.n {
        out0[first] = unary_forward(p.op, in0[first]);
        out0[first + 1u] = unary_forward(p.op, in0[first + 1u]);
        out0[first + 2u] = unary_forward(p.op, in0[first + 2u]);
        out0[first + 3u] = unary_forward(p.op, in0[first + 3u]);
        return;
    }
    for (var i = first; i < p.n; i++) {
        out0[i] = unary_forward(p.op, in0[i]);
    }
}

// out0 = dx = dy * op'(x), with x = in0 and dy = in1.
@compute @workgroup_size(256)
fn unary_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let first = 4u * linear_index(gid, groups);
    if first + 3u < p.n {
        out0[first] = in1[first] * unary_derivative(p.op, in0[first]);
        out0[first + 1u] = in1[first + 1u] * unary_derivative(p.op, in0[first + 1u]);
        out0[first + 2u] = in1[first + 2u] * unary_derivative(p.op, in0[first + 2u]);
        out0[first + 3u] = in1[first + 3u] * unary_derivative(p.op, in0[first + 3u]);
        return;
    }
    for (var i = first; i < p.n; i++) {
        out0[i] = in1[i] * unary_derivative(p.op, in0[i]);
    }
}

// Flat indices into a and b of output element i.
fn source_indices(i: u32) -> vec2<u32> {
    var ia = 0u;
    var ib = 0u;
    var rest = i;
    for (var d = i32(p.rank) - 1; d >= 0; d--) {
        let q = u32(d) / 4u;
        let r = u32(d) % 4u;
        let extent = p.shape[q][r];
        let coord = rest % extent;
        rest = rest / extent;
        ia += coord * p.a_strides[q][r];
        ib += coord * p.b_strides[q][r];
    }
    return vec2<u32>(ia, ib);
}

fn store4(first: u32, c: vec4<f32>) {
    out0[first] = c.x;
    out0[first + 1u] = c.y;
    out0[first + 2u] = c.z;
    out0[first + 3u] = c.w;
}

// out0 = in0 (op) in1 with numpy broadcasting, expressed by per-dimension strides. Whole
// invocations of same-shaped operands, or of a last dimension that is a multiple of 4 (the 4
// elements then share one row: the index arithmetic runs once and steps by the last strides),
// are straight-line; everything else loops element by element.
@compute @workgroup_size(256)
fn binary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let first = 4u * linear_index(gid, groups);
    if first >= p.n {
        return;
    }
    let whole = first + 3u < p.n;
    if whole && p.same == 1u {
        let a = vec4<f32>(in0[first], in0[first + 1u], in0[first + 2u], in0[first + 3u]);
        let b = vec4<f32>(in1[first], in1[first + 1u], in1[first + 2u], in1[first + 3u]);
        store4(first, combine4(a, b));
        return;
    }
    let last = u32(max(i32(p.rank) - 1, 0));
    let q = last / 4u;
    let r = last % 4u;
    if whole && p.rank > 0u && p.shape[q][r] % 4u == 0u {
        let base = source_indices(first);
        let sa = p.a_strides[q][r];
        let sb = p.b_strides[q][r];
        let a = vec4<f32>(in0[base.x], in0[base.x + sa], in0[base.x + 2u * sa], in0[base.x + 3u * sa]);
        let b = vec4<f32>(in1[base.y], in1[base.y + sb], in1[base.y + 2u * sb], in1[base.y + 3u * sb]);
        store4(first, combine4(a, b));
        return;
    }
    for (var i = first; i < min(first + 4u, p.n); i++) {
        let src = select(source_indices(i), vec2<u32>(i, i), p.same == 1u);
        out0[i] = combine(in0[src.x], in1[src.y]);
    }
}
