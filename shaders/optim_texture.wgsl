// The optimiser kernels of optim.wgsl for CPU adapters: they read their tensors from flat
// textures (flat_texture.wgsl, appended) and write storage buffers. optim_common.wgsl (appended)
// has the shared arithmetic. Lanes past a tensor's n elements are never stored or summed.

@group(0) @binding(1) var in0: texture_storage_2d<rgba32float, read>;
@group(0) @binding(2) var in1: texture_storage_2d<rgba32float, read>;
@group(0) @binding(3) var in2: texture_storage_2d<rgba32float, read>;
@group(0) @binding(4) var in3: texture_storage_2d<rgba32float, read>;
@group(0) @binding(5) var<storage, read> clip: array<f32>;
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;
@group(0) @binding(9) var<storage, read_write> out1: array<f32>;
@group(0) @binding(10) var<storage, read_write> out2: array<f32>;

// Texels each invocation of sum_squares adds up (256 apart, so neighbouring lanes read
// neighbouring texels).
const SUM_TEXELS_PER_INVOCATION: u32 = 16u;

fn texel(t: texture_storage_2d<rgba32float, read>, q: u32) -> vec4<f32> {
    return flat_texel(t, q, p.texels_per_row);
}

fn invocation(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * 256u;
}

// Workgroup w: out0[slot + w] = sum of squares of its 256 * SUM_TEXELS_PER_INVOCATION texels of
// in0 (elements past n count 0).
@compute @workgroup_size(256)
fn sum_squares(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wg: vec3<u32>) {
    let first = wg.x * 256u * SUM_TEXELS_PER_INVOCATION + lid.x;
    var acc = vec4<f32>(0.0);
    for (var j = 0u; j < SUM_TEXELS_PER_INVOCATION; j++) {
        let q = first + 256u * j;
        let inside = vec4<u32>(4u * q) + vec4<u32>(0u, 1u, 2u, 3u) < vec4<u32>(p.n);
        let x = select(vec4<f32>(0.0), texel(in0, q), inside);
        acc += x * x;
    }
    let total = workgroup_sum(lid.x, acc.x + acc.y + acc.z + acc.w);
    if lid.x == 0u {
        out0[p.slot + wg.x] = total;
    }
}

// AdamW of texel q: g = in0 (times the clip factor clip[1]), param = in1 -> out0,
// m = in2 -> out1, v = in3 -> out2.
@compute @workgroup_size(256)
fn adamw(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let q = invocation(gid, groups);
    let first = 4u * q;
    if first >= p.n {
        return;
    }
    let factor = select(1.0, clip[1], p.use_clip == 1u);
    let g = texel(in0, q) * factor;
    let param = texel(in1, q);
    let m = texel(in2, q);
    let v = texel(in3, q);
    for (var c = 0u; c < 4u; c++) {
        if first + c < p.n {
            let s = adamw1(g[c], param[c], m[c], v[c]);
            out0[first + c] = s.x;
            out1[first + c] = s.y;
            out2[first + c] = s.z;
        }
    }
}

// EMA of texel q: out0 = ema (in1) moved towards the parameters (in0).
@compute @workgroup_size(256)
fn ema(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let q = invocation(gid, groups);
    let first = 4u * q;
    if first >= p.n {
        return;
    }
    let param = texel(in0, q);
    let ema = texel(in1, q);
    for (var c = 0u; c < 4u; c++) {
        if first + c < p.n {
            out0[first + c] = ema1(ema[c], param[c]);
        }
    }
}
