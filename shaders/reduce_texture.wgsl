// Column sums for CPU adapters (a linear layer's bias gradient): y[c] = sum over the rows r of
// x[r, c], read from x's operand texture (texel (q, r): columns 4q .. 4q + 3 of row r, the
// texture the weight-gradient product reads), which llvmpipe loads as whole vectors. One
// invocation per texel column, rows added in order as reduce.wgsl's sum_to adds them, so the same
// sums.

struct Params {
    rows: u32,
    cols: u32,
    _pad: vec2<u32>,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var x: texture_storage_2d<rgba32float, read>;
@group(0) @binding(8) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn sum_rows_texture(@builtin(global_invocation_id) gid: vec3<u32>) {
    let q = gid.x;
    let first = 4u * q;
    if first >= p.cols {
        return;
    }
    var acc = vec4<f32>(0.0);
    for (var r = 0u; r < p.rows; r++) {
        acc += textureLoad(x, vec2<i32>(i32(q), i32(r)));
    }
    for (var k = 0u; k < 4u && first + k < p.cols; k++) {
        y[first + k] = acc[k];
    }
}
