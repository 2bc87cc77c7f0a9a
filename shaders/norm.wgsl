// Row-wise kernels over the last axis (one invocation per row): softmax and layer norm, plain,
// affine, or followed by the DiT's adaLN modulation y = LN(x) * (1 + scale) + shift with scale
// and shift per batch item; and the DiT's gated residual y = base + v * gate (gate per item,
// broadcast over the tokens); each with its backward. Invocation index = gid.x + gid.y * num_workgroups.x * 64.
// norm_common.wgsl (appended) has the parameters; for CPU adapters norm_texture.wgsl has the
// gated residual and layer_norm_texture.wgsl the layer norm, reading flat textures.

@group(0) @binding(1) var<storage, read> in0: array<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;
@group(0) @binding(3) var<storage, read> in2: array<f32>;
@group(0) @binding(4) var<storage, read> in3: array<f32>;
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;
@group(0) @binding(9) var<storage, read_write> out1: array<f32>;

// out0 = softmax(in0) along rows.
@compute @workgroup_size(64)
fn softmax(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let r = index(gid, groups);
    if r >= p.rows {
        return;
    }
    let base = r * p.dim;
    var mx = -3.4e38;
    for (var j = 0u; j < p.dim; j++) {
        mx = max(mx, in0[base + j]);
    }
    var total = 0.0;
    for (var j = 0u; j < p.dim; j++) {
        let e = exp(in0[base + j] - mx);
        out0[base + j] = e;
        total += e;
    }
    let inv = 1.0 / total;
    for (var j = 0u; j < p.dim; j++) {
        out0[base + j] *= inv;
    }
}

// out0 = dx = y * (dy - sum(dy * y)), with y = in0, dy = in1.
@compute @workgroup_size(64)
fn softmax_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let r = index(gid, groups);
    if r >= p.rows {
        return;
    }
    let base = r * p.dim;
    var s = 0.0;
    for (var j = 0u; j < p.dim; j++) {
        s += in0[base + j] * in1[base + j];
    }
    for (var j = 0u; j < p.dim; j++) {
        out0[base + j] = in0[base + j] * (in1[base + j] - s);
    }
}

// out0 = (x - mean) * rstd, then * gamma + beta (affine 1) or * (1 + scale) + shift of the
// row's batch item (affine 2); out1 = (mean, rstd) per row.
// x = in0, gamma or scale = in1, beta or shift = in2.
@compute @workgroup_size(64)
fn layer_norm(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let r = index(gid, groups);
    if r >= p.rows {
        return;
    }
    let base = r * p.dim;
    var mean = 0.0;
    for (var j = 0u; j < p.dim; j++) {
        mean += in0[base + j];
    }
    mean /= f32(p.dim);
    var var_sum = 0.0;
    for (var j = 0u; j < p.dim; j++) {
        let d = in0[base + j] - mean;
        var_sum += d * d;
    }
    let rstd = inverseSqrt(var_sum / f32(p.dim) + p.eps);
    let item = item_base(r);
    for (var j = 0u; j < p.dim; j++) {
        var y = (in0[base + j] - mean) * rstd;
        if p.affine == 1u {
            y = y * in1[j] + in2[j];
        } else if p.affine == 2u {
            y = y * (1.0 + in1[item + j]) + in2[item + j];
        }
        out0[base + j] = y;
    }
    out1[2u * r] = mean;
    out1[2u * r + 1u] = rstd;
}

// The factor between the normalised value and the output (layer_norm_backward's bindings).
fn output_factor(item: u32, j: u32) -> f32 {
    if p.affine == 1u {
        return in2[j];
    }
    if p.affine == 2u {
        return 1.0 + in2[item + j];
    }
    return 1.0;
}

// out0 = dx. x = in0, stats = in1, gamma or scale = in2 (unused when plain), dy = in3.
@compute @workgroup_size(64)
fn layer_norm_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let r = index(gid, groups);
    if r >= p.rows {
        return;
    }
    let base = r * p.dim;
    let mean = in1[2u * r];
    let rstd = in1[2u * r + 1u];
    let item = item_base(r);
    var sum_g = 0.0;
    var sum_gx = 0.0;
    for (var j = 0u; j < p.dim; j++) {
        let g = in3[base + j] * output_factor(item, j);
        let xh = (in0[base + j] - mean) * rstd;
        sum_g += g;
        sum_gx += g * xh;
    }
    let inv_n = 1.0 / f32(p.dim);
    for (var j = 0u; j < p.dim; j++) {
        let g = in3[base + j] * output_factor(item, j);
        let xh = (in0[base + j] - mean) * rstd;
        out0[base + j] = rstd * (g - sum_g * inv_n - xh * sum_gx * inv_n);
    }
}

// One invocation per (batch item, feature) c: out0[c] = sum_t dy * xhat, out1[c] = sum_t dy over
// the item's tokens; x = in0, stats = in1, dy = in2. The adaLN modulation's dscale and dshift,
// and (one item of all rows) the per-feature affine's dgamma and dbeta.
@compute @workgroup_size(64)
fn layer_norm_param_grads(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let c = index(gid, groups);
    let batch = p.rows / p.tokens;
    if c >= batch * p.dim {
        return;
    }
    let b = c / p.dim;
    let j = c % p.dim;
    var ds = 0.0;
    var dh = 0.0;
    for (var t = 0u; t < p.tokens; t++) {
        let r = b * p.tokens + t;
        let i = r * p.dim + j;
        let xh = (in0[i] - in1[2u * r]) * in1[2u * r + 1u];
        ds += in2[i] * xh;
        dh += in2[i];
    }
    out0[c] = ds;
    out1[c] = dh;
}

// out0 = base + v * gate[c] (base = in0 when with_base, else 0), v = in1, gate = in2: the
// gated residual, and with dy as v and no base its input gradient dv = dy * gate[c].
@compute @workgroup_size(64)
fn gated_residual(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let first = first_of_four(gid, groups);
    if first >= p.rows * p.dim {
        return;
    }
    if shares_row(first) {
        let c = channel(first);
        for (var k = 0u; k < 4u; k++) {
            out0[first + k] = base_of(first + k) + in1[first + k] * in2[c + k];
        }
        return;
    }
    for (var i = first; i < min(first + 4u, p.rows * p.dim); i++) {
        out0[i] = base_of(i) + in1[i] * in2[channel(i)];
    }
}

fn base_of(i: u32) -> f32 {
    if p.with_base == 1u {
        return in0[i];
    }
    return 0.0;
}

// One invocation per (batch item, feature) c: out0[c] = dgate = sum_t dy * v. v = in0, dy = in1.
@compute @workgroup_size(64)
fn gate_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let c = index(gid, groups);
    let batch = p.rows / p.tokens;
    if c >= batch * p.dim {
        return;
    }
    let b = c / p.dim;
    let j = c % p.dim;
    var dg = 0.0;
    for (var t = 0u; t < p.tokens; t++) {
        let i = (b * p.tokens + t) * p.dim + j;
        dg += in1[i] * in0[i];
    }
    out0[c] = dg;
}
