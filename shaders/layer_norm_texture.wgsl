// Layer norm (plain, affine, or with the DiT's adaLN modulation) and its input gradient for CPU
// adapters: one row per workgroup of ROW_LANES invocations, which read neighbouring texels of the
// row from flat textures (flat_texture.wgsl, appended; llvmpipe loads them as whole vectors) and
// add their partial sums in lane order. norm.wgsl's kernels take a row per invocation, which
// leaves one core idle at a few rows (25 at batch-1 sampling) and loads one value at a time.
// Rows of a multiple of 4 values only (a row starts on a texel). norm_common.wgsl (appended) has
// the parameters.

@group(0) @binding(1) var x_tex: texture_2d<f32>;
// The backward's dy; the forward binds x here again (unread).
@group(0) @binding(2) var dy_tex: texture_2d<f32>;
// gamma (affine 1) or scale (affine 2); unread when plain.
@group(0) @binding(3) var<storage, read> in3: array<f32>;
// Forward: beta or shift. Backward: the (mean, rstd) statistics per row.
@group(0) @binding(4) var<storage, read> in4: array<f32>;
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;
// Forward: the statistics.
@group(0) @binding(9) var<storage, read_write> out1: array<f32>;

const ROW_LANES: u32 = 8u;

var<workgroup> lane_sums: array<vec2<f32>, ROW_LANES>;

// The sums over the workgroup's lanes of `v`, added in lane order, in every lane.
fn row_totals(lane: u32, v: vec2<f32>) -> vec2<f32> {
    lane_sums[lane] = v;
    workgroupBarrier();
    var s = vec2<f32>(0.0);
    for (var i = 0u; i < ROW_LANES; i++) {
        s += lane_sums[i];
    }
    workgroupBarrier();
    return s;
}

fn row_of(wg: vec3<u32>, groups: vec3<u32>) -> u32 {
    return wg.x + wg.y * groups.x;
}

// Values i .. i + 3 of in3 and of in4.
fn in3_four(i: u32) -> vec4<f32> {
    return vec4<f32>(in3[i], in3[i + 1u], in3[i + 2u], in3[i + 3u]);
}

fn in4_four(i: u32) -> vec4<f32> {
    return vec4<f32>(in4[i], in4[i + 1u], in4[i + 2u], in4[i + 3u]);
}

// The factor between normalised values j .. j + 3 of a row of `item` and the output.
fn output_factor4(item: u32, j: u32) -> vec4<f32> {
    if p.affine == 1u {
        return in3_four(j);
    }
    if p.affine == 2u {
        return 1.0 + in3_four(item + j);
    }
    return vec4<f32>(1.0);
}

// out0 = (x - mean) * rstd, then * gamma + beta (affine 1) or * (1 + scale) + shift of the
// row's batch item (affine 2); out1 = (mean, rstd) per row.
@compute @workgroup_size(8)
fn layer_norm_rows(@builtin(local_invocation_index) lane: u32, @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let r = row_of(wg, groups);
    if r >= p.rows {
        return;
    }
    let texels = p.dim / 4u;
    let first = r * texels;
    var s = 0.0;
    for (var c = lane; c < texels; c += ROW_LANES) {
        let v = flat_texel(x_tex, first + c, p.texels_per_row);
        s += (v.x + v.y) + (v.z + v.w);
    }
    let mean = row_totals(lane, vec2<f32>(s, 0.0)).x / f32(p.dim);
    var ss = 0.0;
    for (var c = lane; c < texels; c += ROW_LANES) {
        let d = flat_texel(x_tex, first + c, p.texels_per_row) - mean;
        ss += dot(d, d);
    }
    let rstd = inverseSqrt(row_totals(lane, vec2<f32>(ss, 0.0)).x / f32(p.dim) + p.eps);
    let item = item_base(r);
    for (var c = lane; c < texels; c += ROW_LANES) {
        let j = 4u * c;
        var y = (flat_texel(x_tex, first + c, p.texels_per_row) - mean) * rstd;
        if p.affine == 1u {
            y = y * in3_four(j) + in4_four(j);
        } else if p.affine == 2u {
            y = y * (1.0 + in3_four(item + j)) + in4_four(item + j);
        }
        let o = 4u * (first + c);
        out0[o] = y.x;
        out0[o + 1u] = y.y;
        out0[o + 2u] = y.z;
        out0[o + 3u] = y.w;
    }
    if lane == 0u {
        out1[2u * r] = mean;
        out1[2u * r + 1u] = rstd;
    }
}

// out0 = dx = rstd * (g - mean(g) - xhat * mean(g * xhat)), g = dy * the output factor.
@compute @workgroup_size(8)
fn layer_norm_backward_rows(@builtin(local_invocation_index) lane: u32, @builtin(workgroup_id) wg: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let r = row_of(wg, groups);
    if r >= p.rows {
        return;
    }
    let texels = p.dim / 4u;
    let first = r * texels;
    let mean = in4[2u * r];
    let rstd = in4[2u * r + 1u];
    let item = item_base(r);
    var sums = vec2<f32>(0.0);
    for (var c = lane; c < texels; c += ROW_LANES) {
        let g = flat_texel(dy_tex, first + c, p.texels_per_row) * output_factor4(item, 4u * c);
        let xh = (flat_texel(x_tex, first + c, p.texels_per_row) - mean) * rstd;
        sums += vec2<f32>((g.x + g.y) + (g.z + g.w), dot(g, xh));
    }
    let t = row_totals(lane, sums) / f32(p.dim);
    for (var c = lane; c < texels; c += ROW_LANES) {
        let g = flat_texel(dy_tex, first + c, p.texels_per_row) * output_factor4(item, 4u * c);
        let xh = (flat_texel(x_tex, first + c, p.texels_per_row) - mean) * rstd;
        let dx = rstd * (g - t.x - xh * t.y);
        let o = 4u * (first + c);
        out0[o] = dx.x;
        out0[o + 1u] = dx.y;
        out0[o + 2u] = dx.z;
        out0[o + 3u] = dx.w;
    }
}
