// The optimiser kernels of optim.wgsl for CPU adapters: they read their tensors from flat
// textures (flat_texture.wgsl, appended) and write storage buffers, a texel's 4 values as one
// vec4 (llvmpipe stores a vec4 ~1.7x as fast as four scalars; a tensor's buffer is a whole
// number of texels, so the last texel's values past the tensor's n elements land in its padding).
// optim_common.wgsl (appended) has the shared arithmetic. Values past n are never summed.

@group(0) @binding(1) var in0: texture_storage_2d<rgba32float, read>;
@group(0) @binding(2) var in1: texture_storage_2d<rgba32float, read>;
@group(0) @binding(3) var in2: texture_storage_2d<rgba32float, read>;
@group(0) @binding(4) var in3: texture_storage_2d<rgba32float, read>;
@group(0) @binding(5) var<storage, read> clip: array<f32>;
// sum_squares' partial sums; the other kernels write texels to the same binding.
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;
@group(0) @binding(8) var<storage, read_write> texels0: array<vec4<f32>>;
@group(0) @binding(9) var<storage, read_write> texels1: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read_write> texels2: array<vec4<f32>>;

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

// AdamW of texel q: g = in0 (times the clip factor clip[1]), param = in1 -> texels0,
// m = in2 -> texels1, v = in3 -> texels2.
@compute @workgroup_size(256)
fn adamw(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let q = invocation(gid, groups);
    if 4u * q >= p.n {
        return;
    }
    let factor = select(1.0, clip[1], p.use_clip == 1u);
    let g = texel(in0, q) * factor;
    let param = texel(in1, q);
    let m = texel(in2, q);
    let v = texel(in3, q);
    let s0 = adamw1(g.x, param.x, m.x, v.x);
    let s1 = adamw1(g.y, param.y, m.y, v.y);
    let s2 = adamw1(g.z, param.z, m.z, v.z);
    let s3 = adamw1(g.w, param.w, m.w, v.w);
    texels0[q] = vec4<f32>(s0.x, s1.x, s2.x, s3.x);
    texels1[q] = vec4<f32>(s0.y, s1.y, s2.y, s3.y);
    texels2[q] = vec4<f32>(s0.z, s1.z, s2.z, s3.z);
}

// EMA of texel q: texels0 = ema (in1) moved towards the parameters (in0).
@compute @workgroup_size(256)
fn ema(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let q = invocation(gid, groups);
    if 4u * q >= p.n {
        return;
    }
    let param = texel(in0, q);
    let ema = texel(in1, q);
    texels0[q] = vec4<f32>(ema1(ema.x, param.x), ema1(ema.y, param.y), ema1(ema.z, param.z), ema1(ema.w, param.w));
}
