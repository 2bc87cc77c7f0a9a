// Writes a row-major matrix into an rgba32float texture for matmul_texture.wgsl when copies
// cannot (rows that end in a partial texel, or zero rows to add) or would cost more (rows of
// fewer than 64 floats): texel (cq, r) holds x[r, 4 cq .. 4 cq + 3], zero past the matrix's
// `cols` columns and `rows` rows (the texture has `tex_rows` >= rows), so the matmul needs no
// bounds checks along K.

struct Params {
    rows: u32,
    cols: u32,
    tex_rows: u32,
    tex_cols4: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(8) var t: texture_storage_2d<rgba32float, write>;

// One invocation per texel; x: texel column, y: row.
@compute @workgroup_size(64, 1, 1)
fn matmul_pack(@builtin(global_invocation_id) gid: vec3<u32>) {
    let cq = gid.x;
    let r = gid.y;
    if cq >= p.tex_cols4 || r >= p.tex_rows {
        return;
    }
    var v = vec4<f32>(0.0);
    if r < p.rows {
        let c0 = 4u * cq;
        let base = r * p.cols + c0;
        if c0 < p.cols { v.x = x[base]; }
        if c0 + 1u < p.cols { v.y = x[base + 1u]; }
        if c0 + 2u < p.cols { v.z = x[base + 2u]; }
        if c0 + 3u < p.cols { v.w = x[base + 3u]; }
    }
    textureStore(t, vec2<i32>(i32(cq), i32(r)), v);
}
