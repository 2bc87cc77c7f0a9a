// Batched matrix product C[b] = op(A[b]) · op(B[b]), op = identity or transpose (pipeline
// constants TRANS_A / TRANS_B), all row-major. A batch stride of 0 broadcasts an operand.
// Two variants: `matmul_blocked` (each invocation computes a 4x8 block in registers, no
// workgroup memory: the CPU-adapter fallback for shapes that matmul_vec4.wgsl, the fast CPU
// kernel, cannot take) and `matmul_tiled` (64x64 workgroup tiles staged through workgroup
// memory: fast on GPUs).

struct Params {
    m: u32,
    n: u32,
    k: u32,
    batch: u32,
    a_batch_stride: u32,
    b_batch_stride: u32,
    c_batch_stride: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(8) var<storage, read_write> c: array<f32>;

override TRANS_A: bool = false;
override TRANS_B: bool = false;

// Element (row, kk) of op(A) for batch offset `base`.
fn load_a(base: u32, row: u32, kk: u32) -> f32 {
    if TRANS_A {
        return a[base + kk * p.m + row];
    }
    return a[base + row * p.k + kk];
}

// Element (kk, col) of op(B) for batch offset `base`.
fn load_b(base: u32, kk: u32, col: u32) -> f32 {
    if TRANS_B {
        return b[base + col * p.k + kk];
    }
    return b[base + kk * p.n + col];
}

fn store_c(base: u32, row: u32, col: u32, value: f32) {
    if row < p.m && col < p.n {
        c[base + row * p.n + col] = value;
    }
}

fn store_row(base: u32, row: u32, col0: u32, lo: vec4<f32>, hi: vec4<f32>) {
    store_c(base, row, col0, lo.x);
    store_c(base, row, col0 + 1u, lo.y);
    store_c(base, row, col0 + 2u, lo.z);
    store_c(base, row, col0 + 3u, lo.w);
    store_c(base, row, col0 + 4u, hi.x);
    store_c(base, row, col0 + 5u, hi.y);
    store_c(base, row, col0 + 6u, hi.z);
    store_c(base, row, col0 + 7u, hi.w);
}

// One invocation: rows 4*gid.y .. +4, columns 8*gid.x .. +8 of batch gid.z. Loads outside the
// matrix are clamped to its last row/column (their results are never stored), so the inner loop
// has no branches.
@compute @workgroup_size(16, 4, 1)
fn matmul_blocked(@builtin(global_invocation_id) gid: vec3<u32>) {
    let row0 = gid.y * 4u;
    let col0 = gid.x * 8u;
    if row0 >= p.m || col0 >= p.n || gid.z >= p.batch {
        return;
    }
    let a_base = gid.z * p.a_batch_stride;
    let b_base = gid.z * p.b_batch_stride;
    let r0 = row0;
    let r1 = min(row0 + 1u, p.m - 1u);
    let r2 = min(row0 + 2u, p.m - 1u);
    let r3 = min(row0 + 3u, p.m - 1u);
    var cols: array<u32, 8>;
    for (var j = 0u; j < 8u; j++) {
        cols[j] = min(col0 + j, p.n - 1u);
    }
    var c0l = vec4<f32>(0.0);
    var c0h = vec4<f32>(0.0);
    var c1l = vec4<f32>(0.0);
    var c1h = vec4<f32>(0.0);
    var c2l = vec4<f32>(0.0);
    var c2h = vec4<f32>(0.0);
    var c3l = vec4<f32>(0.0);
    var c3h = vec4<f32>(0.0);
    for (var kk = 0u; kk < p.k; kk++) {
        let bl = vec4<f32>(load_b(b_base, kk, cols[0]), load_b(b_base, kk, cols[1]), load_b(b_base, kk, cols[2]), load_b(b_base, kk, cols[3]));
        let bh = vec4<f32>(load_b(b_base, kk, cols[4]), load_b(b_base, kk, cols[5]), load_b(b_base, kk, cols[6]), load_b(b_base, kk, cols[7]));
        let a0 = load_a(a_base, r0, kk);
        let a1 = load_a(a_base, r1, kk);
        let a2 = load_a(a_base, r2, kk);
        let a3 = load_a(a_base, r3, kk);
        c0l += a0 * bl;
        c0h += a0 * bh;
        c1l += a1 * bl;
        c1h += a1 * bh;
        c2l += a2 * bl;
        c2h += a2 * bh;
        c3l += a3 * bl;
        c3h += a3 * bh;
    }
    let c_base = gid.z * p.c_batch_stride;
    store_row(c_base, row0, col0, c0l, c0h);
    store_row(c_base, row0 + 1u, col0, c1l, c1h);
    store_row(c_base, row0 + 2u, col0, c2l, c2h);
    store_row(c_base, row0 + 3u, col0, c3l, c3h);
}

const TILE: u32 = 64u;
const TILE_K: u32 = 16u;
var<workgroup> tile_a: array<f32, 1024>; // [TILE_K][TILE] : op(A) rows along the fast axis
var<workgroup> tile_b: array<f32, 1024>; // [TILE_K][TILE] : op(B) columns along the fast axis

// One workgroup of 16x16 invocations computes a 64x64 tile of C; each invocation a 4x4 block
// (rows ty + 16*i, columns tx + 16*j, so workgroup-memory reads are conflict-free).
@compute @workgroup_size(16, 16, 1)
fn matmul_tiled(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let row_tile = wid.y * TILE;
    let col_tile = wid.x * TILE;
    let z = wid.z;
    let a_base = z * p.a_batch_stride;
    let b_base = z * p.b_batch_stride;
    let flat = lid.y * 16u + lid.x;
    var acc: array<f32, 16>;
    for (var i = 0u; i < 16u; i++) {
        acc[i] = 0.0;
    }
    for (var k0 = 0u; k0 < p.k; k0 += TILE_K) {
        // 256 invocations stage 1024 values of each tile, 4 apiece.
        for (var s = 0u; s < 4u; s++) {
            let e = flat + s * 256u;
            let kk = e / TILE;
            let x = e % TILE;
            let gk = k0 + kk;
            let gr = row_tile + x;
            let gc = col_tile + x;
            var va = 0.0;
            if gk < p.k && gr < p.m {
                va = load_a(a_base, gr, gk);
            }
            var vb = 0.0;
            if gk < p.k && gc < p.n {
                vb = load_b(b_base, gk, gc);
            }
            tile_a[kk * TILE + x] = va;
            tile_b[kk * TILE + x] = vb;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < TILE_K; kk++) {
            var av: array<f32, 4>;
            var bv: array<f32, 4>;
            for (var i = 0u; i < 4u; i++) {
                av[i] = tile_a[kk * TILE + lid.y + 16u * i];
                bv[i] = tile_b[kk * TILE + lid.x + 16u * i];
            }
            for (var i = 0u; i < 4u; i++) {
                for (var j = 0u; j < 4u; j++) {
                    acc[i * 4u + j] = fma(av[i], bv[j], acc[i * 4u + j]);
                }
            }
        }
        workgroupBarrier();
    }
    let c_base = z * p.c_batch_stride;
    for (var i = 0u; i < 4u; i++) {
        for (var j = 0u; j < 4u; j++) {
            store_c(c_base, row_tile + lid.y + 16u * i, col_tile + lid.x + 16u * j, acc[i * 4u + j]);
        }
    }
}
