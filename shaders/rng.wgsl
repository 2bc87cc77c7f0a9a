// Counter-based random numbers: element i of a draw is a pure function of (seed, counter + i),
// so the same seed gives the same numbers on every adapter and in the CPU reference.
// Hash: four rounds of the PCG output permutation (Jarzynski & Olano, "Hash Functions for GPU
// Rendering", 2020) over the 128-bit key (seed, counter). Uniform values take the top 24 bits
// (exact in f32); normal values use Box-Muller with our own polynomial log and cosine instead of
// the built-ins, whose accuracy differs between adapters, so every adapter and the CPU
// reference (src/gpu/rng.rs, same operations in the same order) agree to rounding.

struct Params {
    n: u32,
    seed_lo: u32,
    seed_hi: u32,
    counter_lo: u32,
    counter_hi: u32,
    normal: u32,   // 1: standard normal, 0: uniform in [0, 1)
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;

const INV_2_24: f32 = 5.9604644775390625e-8;
const LN2: f32 = 0.6931471805599453;
const SQRT2: f32 = 1.4142135623730951;
const HALF_PI: f32 = 1.5707963267948966;

fn pcg(v: u32) -> u32 {
    let state = v * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

fn hash(lo: u32, hi: u32) -> u32 {
    return pcg(pcg(pcg(pcg(lo) ^ hi) ^ p.seed_hi) ^ p.seed_lo);
}

// ln(u) for normal positive u: u = m * 2^e with m in [sqrt(1/2), sqrt(2)), then the atanh
// series ln m = 2 (s + s^3/3 + ... + s^9/9), s = (m - 1) / (m + 1), |s| < 0.172.
fn ln_poly(u: f32) -> f32 {
    let bits = bitcast<u32>(u);
    var e = i32((bits >> 23u) & 0xffu) - 127;
    var m = bitcast<f32>((bits & 0x007fffffu) | 0x3f800000u);
    if m > SQRT2 {
        m = m * 0.5;
        e = e + 1;
    }
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let series = s * (2.0 + s2 * (0.6666666666666666 + s2 * (0.4 + s2 * (0.2857142857142857 + s2 * 0.2222222222222222))));
    return series + f32(e) * LN2;
}

// cos(2 pi t) for t in [0, 1): quadrant k = floor(4 t), angle a = (4 t - k) pi / 2 in [0, pi/2),
// Taylor polynomials of cos a and sin a to degrees 14 and 15 (truncation < 1e-8).
fn cos_turns(t: f32) -> f32 {
    let q = t * 4.0;
    let k = floor(q);
    let a = (q - k) * HALF_PI;
    let a2 = a * a;
    let c = 1.0 + a2 * (-0.5 + a2 * (4.1666666666666664e-2 + a2 * (-1.3888888888888889e-3 + a2 * (2.48015873015873e-5
        + a2 * (-2.755731922398589e-7 + a2 * (2.08767569878681e-9 + a2 * -1.1470745597729725e-11))))));
    let sn = a * (1.0 + a2 * (-0.16666666666666666 + a2 * (8.333333333333333e-3 + a2 * (-1.984126984126984e-4
        + a2 * (2.7557319223985893e-6 + a2 * (-2.505210838544172e-8 + a2 * (1.6059043836821613e-10 + a2 * -7.647163731819816e-13)))))));
    switch u32(k) {
        case 0u: { return c; }
        case 1u: { return -sn; }
        case 2u: { return -c; }
        default: { return sn; }
    }
}

@compute @workgroup_size(256)
fn random(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = gid.x + gid.y * groups.x * 256u;
    if i >= p.n {
        return;
    }
    let lo = p.counter_lo + i;
    let hi = p.counter_hi + select(0u, 1u, lo < p.counter_lo);
    let h1 = hash(lo, hi);
    if p.normal == 0u {
        out0[i] = f32(h1 >> 8u) * INV_2_24;
        return;
    }
    let h2 = pcg(h1 ^ 0x9E3779B9u);
    let u1 = (f32(h1 >> 8u) + 1.0) * INV_2_24; // (0, 1]
    let u2 = f32(h2 >> 8u) * INV_2_24;         // [0, 1)
    out0[i] = sqrt(-2.0 * ln_poly(u1)) * cos_turns(u2);
}
