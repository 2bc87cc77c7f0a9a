// The gated residual and its gate's gradient of norm.wgsl for CPU adapters: every operand from
// flat textures (flat_texture.wgsl, appended; llvmpipe loads a texel as one vector where it loads
// a storage buffer one value at a time); same arithmetic, so the same values. norm_common.wgsl
// (appended) has the parameters and index helpers.

@group(0) @binding(1) var in0: texture_storage_2d<rgba32float, read>;
@group(0) @binding(2) var in1: texture_storage_2d<rgba32float, read>;
// The gated residual's per-item gate.
@group(0) @binding(3) var gate_tex: texture_storage_2d<rgba32float, read>;
// Texels, as vec4s (llvmpipe stores a vec4 ~1.7x as fast as four scalars; a tensor's
// buffer is a whole number of texels, so the last texel's spare values land in its padding).
@group(0) @binding(8) var<storage, read_write> out0: array<vec4<f32>>;

fn texel(t: texture_storage_2d<rgba32float, read>, q: u32) -> vec4<f32> {
    return flat_texel(t, q, p.texels_per_row);
}

// out0 = base + v * gate[c] (base = in0 when with_base, else 0), v = in1; with dy as v and no
// base, the input gradient dv = dy * gate[c].
@compute @workgroup_size(64)
fn gated_residual(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let q = index(gid, groups);
    let first = 4u * q;
    if first >= p.rows * p.dim {
        return;
    }
    let base = select(vec4<f32>(0.0), texel(in0, q), p.with_base == 1u);
    let v = texel(in1, q);
    if shares_row(first) {
        out0[q] = base + v * texel(gate_tex, channel(first) / 4u);
        return;
    }
    var y = vec4<f32>(0.0);
    for (var k = 0u; k < 4u && first + k < p.rows * p.dim; k++) {
        let c = channel(first + k);
        y[k] = base[k] + v[k] * texel(gate_tex, c / 4u)[c % 4u];
    }
    out0[q] = y;
}

// One invocation per (batch item, texel of 4 features) c of dgate [B, D] (D a multiple of 4):
// out0[c] = sum_t dy * v over the item's tokens. v = in0, dy = in1.
@compute @workgroup_size(64)
fn gate_grad(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let c = index(gid, groups);
    if c >= item_texel_count() {
        return;
    }
    var dg = vec4<f32>(0.0);
    for (var t = 0u; t < p.tokens; t++) {
        let q = item_token_texel(c, t);
        dg += texel(in1, q) * texel(in0, q);
    }
    out0[c] = dg;
}
