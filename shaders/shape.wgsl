// Data movement: block copies along one axis (slice, concat and their backwards, split into up
// to six parts at once) and row gathers (embedding lookup) with a deterministic scatter-add
// backward.
// Invocation index = gid.x + gid.y * num_workgroups.x * 256.

struct Params {
    n: u32,         // invocations that do work
    inner: u32,     // copy_block, split_parts: product of the dimensions after the axis; gather: row length
    len: u32,       // copy_block, split_parts: extent of the copied range (a part) along the axis
    src_axis: u32,  // copy_block, split_parts: extent of the axis in the source
    dst_axis: u32,  // copy_block: extent of the axis in the destination
    src_off: u32,   // copy_block, split_parts: first copied index along the source axis
    dst_off: u32,   // copy_block: first written index along the destination axis
    parts: u32,     // split_parts: parts written (the outputs past them are not)
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> in0: array<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;
@group(0) @binding(3) var<storage, read> in2: array<f32>;
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;
@group(0) @binding(9) var<storage, read_write> out1: array<f32>;
@group(0) @binding(10) var<storage, read_write> out2: array<f32>;
@group(0) @binding(11) var<storage, read_write> out3: array<f32>;
@group(0) @binding(12) var<storage, read_write> out4: array<f32>;
@group(0) @binding(13) var<storage, read_write> out5: array<f32>;

fn index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * 256u;
}

// Element e of a block of `len` entries along the axis as (o, j, i): its index before the axis,
// along it and after it.
fn block_position(e: u32) -> vec3<u32> {
    return vec3<u32>(e / (p.inner * p.len), (e / p.inner) % p.len, e % p.inner);
}

// dst[o, dst_off + j, i] = src[o, src_off + j, i] for j < len; src = in0, dst = out0.
@compute @workgroup_size(256)
fn copy_block(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let e = index(gid, groups);
    if e >= p.n {
        return;
    }
    let b = block_position(e);
    out0[(b.x * p.dst_axis + p.dst_off + b.y) * p.inner + b.z] = in0[(b.x * p.src_axis + p.src_off + b.y) * p.inner + b.z];
}

// Up to 6 equal parts of src along an axis in one dispatch: part k (out_k) holds
// src[o, src_off + k * len + j, i] for j < len; one invocation per element of a part; src = in0.
@compute @workgroup_size(256)
fn split_parts(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let e = index(gid, groups);
    if e >= p.n {
        return;
    }
    let b = block_position(e);
    let first = (b.x * p.src_axis + p.src_off + b.y) * p.inner + b.z;
    let part = p.len * p.inner;
    out0[e] = in0[first];
    if p.parts > 1u { out1[e] = in0[first + part]; }
    if p.parts > 2u { out2[e] = in0[first + 2u * part]; }
    if p.parts > 3u { out3[e] = in0[first + 3u * part]; }
    if p.parts > 4u { out4[e] = in0[first + 4u * part]; }
    if p.parts > 5u { out5[e] = in0[first + 5u * part]; }
}

// out0[r, :] = table[index[r], :]; table = in0, index = in1 (row numbers stored as f32).
@compute @workgroup_size(256)
fn gather_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let e = index(gid, groups);
    if e >= p.n {
        return;
    }
    let r = e / p.inner;
    let c = e % p.inner;
    out0[e] = in0[u32(in1[r]) * p.inner + c];
}

// Backward of gather_rows, one invocation per table element (v, c): the sum of dy over the
// output rows that read table row v, listed as positions[starts[v] .. starts[v + 1]].
// dy = in0, starts = in1, positions = in2 (all as f32); out0 = dtable.
@compute @workgroup_size(256)
fn scatter_add_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let e = index(gid, groups);
    if e >= p.n {
        return;
    }
    let v = e / p.inner;
    let c = e % p.inner;
    var acc = 0.0;
    for (var k = u32(in1[v]); k < u32(in1[v + 1u]); k++) {
        acc += in0[u32(in2[k]) * p.inner + c];
    }
    out0[e] = acc;
}
