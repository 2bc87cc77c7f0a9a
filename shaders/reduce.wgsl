// Reductions. `sum_to`: each invocation produces one output element by looping over the reduced
// positions (dimensions are merged on the host so the rank here is small). `sum_all_partial`: a
// workgroup tree reduction of a whole tensor into one value per workgroup, run twice for a total.
// Both scale the result by `scale` (1 for a sum, 1/count for a mean).

struct Params {
    n: u32,        // output elements (sum_to) or input elements (sum_all_partial)
    rank: u32,     // merged dimensions (<= 8)
    n_reduced: u32,
    scale: f32,
    red_stride: u32,  // input stride of the one reduced dimension, 0 when several are reduced
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
    out_shape: array<vec4<u32>, 2>,   // extent of each kept dimension (1 where reduced)
    in_strides: array<vec4<u32>, 2>,  // input element stride of each dimension
    red_shape: array<vec4<u32>, 2>,   // extent of each reduced dimension (1 where kept)
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(8) var<storage, read_write> y: array<f32>;

fn at(v: array<vec4<u32>, 2>, d: u32) -> u32 {
    return v[d / 4u][d % 4u];
}

@compute @workgroup_size(256)
fn sum_to(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let o = gid.x + gid.y * groups.x * 256u;
    if o >= p.n {
        return;
    }
    var base = 0u;
    var rest = o;
    for (var d = i32(p.rank) - 1; d >= 0; d--) {
        let e = at(p.out_shape, u32(d));
        base += (rest % e) * at(p.in_strides, u32(d));
        rest /= e;
    }
    var acc = 0.0;
    if p.red_stride != 0u {
        // One reduced dimension (the common case, e.g. a bias gradient): no index arithmetic.
        for (var j = 0u; j < p.n_reduced; j++) {
            acc += x[base + j * p.red_stride];
        }
        y[o] = acc * p.scale;
        return;
    }
    for (var j = 0u; j < p.n_reduced; j++) {
        var off = 0u;
        var r = j;
        for (var d = i32(p.rank) - 1; d >= 0; d--) {
            let e = at(p.red_shape, u32(d));
            off += (r % e) * at(p.in_strides, u32(d));
            r /= e;
        }
        acc += x[base + off];
    }
    y[o] = acc * p.scale;
}

var<workgroup> partial: array<f32, 256>;

// y[workgroup] = scale * sum of x[i] for i = workgroup*256 + local, stepping by 256 * groups.
@compute @workgroup_size(256)
fn sum_all_partial(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    var acc = 0.0;
    for (var i = wid.x * 256u + lid.x; i < p.n; i += groups.x * 256u) {
        acc += x[i];
    }
    partial[lid.x] = acc;
    workgroupBarrier();
    for (var half = 128u; half > 0u; half /= 2u) {
        if lid.x < half {
            partial[lid.x] += partial[lid.x + half];
        }
        workgroupBarrier();
    }
    if lid.x == 0u {
        y[wid.x] = partial[0] * p.scale;
    }
}
