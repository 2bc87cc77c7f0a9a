// The gated residual of norm.wgsl for CPU adapters: base and v from flat textures
// (flat_texture.wgsl, appended), the per-item gate from its buffer; same arithmetic, so the same
// values. norm_common.wgsl (appended) has the parameters and index helpers.

@group(0) @binding(1) var in0: texture_storage_2d<rgba32float, read>;
@group(0) @binding(2) var in1: texture_storage_2d<rgba32float, read>;
@group(0) @binding(3) var<storage, read> in2: array<f32>;
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;

// out0 = base + v * gate[c] (base = in0 when with_base, else 0), v = in1, gate = in2; with dy as
// v and no base, the input gradient dv = dy * gate[c].
@compute @workgroup_size(64)
fn gated_residual(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let q = index(gid, groups);
    let first = 4u * q;
    if first >= p.rows * p.dim {
        return;
    }
    let base = select(vec4<f32>(0.0), flat_texel(in0, q, p.texels_per_row), p.with_base == 1u);
    let v = flat_texel(in1, q, p.texels_per_row);
    if shares_row(first) {
        let c = channel(first);
        for (var k = 0u; k < 4u; k++) {
            out0[first + k] = base[k] + v[k] * in2[c + k];
        }
        return;
    }
    for (var k = 0u; k < 4u && first + k < p.rows * p.dim; k++) {
        out0[first + k] = base[k] + v[k] * in2[channel(first + k)];
    }
}
