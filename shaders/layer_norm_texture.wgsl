// Layer norm (plain, affine, or with the DiT's adaLN modulation), its input gradient and the
// modulation's gradients for CPU adapters: norm.wgsl's kernels with the same sums in the same order,
// reading x, dy and the per-feature or per-item vectors from flat textures (flat_texture.wgsl,
// appended; llvmpipe loads a texel as one vector where it loads a storage buffer one value at a
// time, ~14x slower per vec4). The row kernels run one row per invocation in workgroups of
// ROW_GROUP (norm.rs has the same constant) so that a few rows (one window's 25 at batch-1
// sampling) still spread over every core; the modulation's gradients one (batch item, texel of
// 4 features) per invocation in workgroups of 64. Rows of a multiple of 4 values only (a row
// starts on a texel). norm_common.wgsl (appended) has the parameters.

@group(0) @binding(1) var x_tex: texture_storage_2d<rgba32float, read>;
// The backward's dy; the forward binds x here again (unread).
@group(0) @binding(2) var dy_tex: texture_storage_2d<rgba32float, read>;
// gamma (affine 1) or scale (affine 2); x again (unread) when plain or for the modulation's
// gradients.
@group(0) @binding(3) var factor_tex: texture_storage_2d<rgba32float, read>;
// The forward's beta or shift.
@group(0) @binding(4) var shift_tex: texture_storage_2d<rgba32float, read>;
// The backward kernels' (mean, rstd) statistics per row, at the forward's shift binding.
@group(0) @binding(4) var<storage, read> stats: array<f32>;
// Texels, as vec4s (llvmpipe stores a vec4 ~1.7x as fast as four scalars).
@group(0) @binding(8) var<storage, read_write> out0: array<vec4<f32>>;
// Forward: the statistics. Modulation gradients: dshift.
@group(0) @binding(9) var<storage, read_write> out1: array<f32>;

const ROW_GROUP: u32 = 8u;

// The form (0 plain, 1 per feature, 2 per-item modulation: Params.affine), fixed per pipeline
// (norm.rs builds one per form): llvmpipe runs both sides of a branch on a uniform value, masked,
// so reading the form from the uniform made every form load the others' vectors too.
override AFFINE: u32 = 0u;

fn row_of(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * ROW_GROUP;
}

// Values i .. i + 3 (i a multiple of 4) of the factor and of the shift.
fn factor_four(i: u32) -> vec4<f32> {
    return flat_texel(factor_tex, i / 4u, p.texels_per_row);
}

fn shift_four(i: u32) -> vec4<f32> {
    return flat_texel(shift_tex, i / 4u, p.texels_per_row);
}

// The factor between normalised values j .. j + 3 of a row of `item` and the output.
fn output_factor4(item: u32, j: u32) -> vec4<f32> {
    if AFFINE == 1u {
        return factor_four(j);
    }
    if AFFINE == 2u {
        return 1.0 + factor_four(item + j);
    }
    return vec4<f32>(1.0);
}

// Values o .. o + 3 of out0 (o a multiple of 4).
fn store4(o: u32, v: vec4<f32>) {
    out0[o / 4u] = v;
}

// out0 = (x - mean) * rstd, then * gamma + beta (affine 1) or * (1 + scale) + shift of the
// row's batch item (affine 2); out1 = (mean, rstd) per row.
@compute @workgroup_size(ROW_GROUP)
fn layer_norm_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let r = row_of(gid, groups);
    if r >= p.rows {
        return;
    }
    let texels = p.dim / 4u;
    let first = r * texels;
    var mean = 0.0;
    for (var c = 0u; c < texels; c++) {
        let v = flat_texel(x_tex, first + c, p.texels_per_row);
        mean += v.x;
        mean += v.y;
        mean += v.z;
        mean += v.w;
    }
    mean /= f32(p.dim);
    var var_sum = 0.0;
    for (var c = 0u; c < texels; c++) {
        let d = flat_texel(x_tex, first + c, p.texels_per_row) - mean;
        var_sum += d.x * d.x;
        var_sum += d.y * d.y;
        var_sum += d.z * d.z;
        var_sum += d.w * d.w;
    }
    let rstd = inverseSqrt(var_sum / f32(p.dim) + p.eps);
    let item = item_base(r);
    for (var c = 0u; c < texels; c++) {
        let j = 4u * c;
        var y = (flat_texel(x_tex, first + c, p.texels_per_row) - mean) * rstd;
        if AFFINE == 1u {
            y = y * factor_four(j) + shift_four(j);
        } else if AFFINE == 2u {
            y = y * (1.0 + factor_four(item + j)) + shift_four(item + j);
        }
        store4(4u * (first + c), y);
    }
    out1[2u * r] = mean;
    out1[2u * r + 1u] = rstd;
}

// out0 = dx = rstd * (g - mean(g) - xhat * mean(g * xhat)), g = dy * the output factor.
@compute @workgroup_size(ROW_GROUP)
fn layer_norm_backward_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let r = row_of(gid, groups);
    if r >= p.rows {
        return;
    }
    let texels = p.dim / 4u;
    let first = r * texels;
    let mean = stats[2u * r];
    let rstd = stats[2u * r + 1u];
    let item = item_base(r);
    var sum_g = 0.0;
    var sum_gx = 0.0;
    for (var c = 0u; c < texels; c++) {
        let g = flat_texel(dy_tex, first + c, p.texels_per_row) * output_factor4(item, 4u * c);
        let xh = (flat_texel(x_tex, first + c, p.texels_per_row) - mean) * rstd;
        for (var k = 0u; k < 4u; k++) {
            sum_g += g[k];
            sum_gx += g[k] * xh[k];
        }
    }
    let inv_n = 1.0 / f32(p.dim);
    for (var c = 0u; c < texels; c++) {
        let g = flat_texel(dy_tex, first + c, p.texels_per_row) * output_factor4(item, 4u * c);
        let xh = (flat_texel(x_tex, first + c, p.texels_per_row) - mean) * rstd;
        store4(4u * (first + c), rstd * (g - sum_g * inv_n - xh * sum_gx * inv_n));
    }
}

// One invocation per (batch item, texel of 4 features): out0 = dscale = sum_t dy * xhat and
// out1 = dshift = sum_t dy over the item's tokens; x, dy from their textures.
@compute @workgroup_size(64)
fn layer_norm_param_grads_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let c = index(gid, groups);
    if c >= item_texel_count() {
        return;
    }
    var ds = vec4<f32>(0.0);
    var dh = vec4<f32>(0.0);
    for (var t = 0u; t < p.tokens; t++) {
        let r = item_token_row(c, t);
        let q = item_token_texel(c, t);
        let g = flat_texel(dy_tex, q, p.texels_per_row);
        let xh = (flat_texel(x_tex, q, p.texels_per_row) - stats[2u * r]) * stats[2u * r + 1u];
        ds += g * xh;
        dh += g;
    }
    let o = 4u * c;
    store4(o, ds);
    out1[o] = dh.x;
    out1[o + 1u] = dh.y;
    out1[o + 2u] = dh.z;
    out1[o + 3u] = dh.w;
}
