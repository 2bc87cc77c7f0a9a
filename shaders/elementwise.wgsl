// Element-wise kernels: unary activations and their backwards (op code in the parameters, so all
// unary ops share one pipeline), and broadcasting binary ops over up to 8 dimensions.
// Each invocation handles 4 consecutive elements (fewer invocations: cheaper on CPU adapters);
// invocation index = gid.x + gid.y * num_workgroups.x * 256 (dispatches split in 2D when large).

const UNARY_RELU: u32 = 0u;
const UNARY_GELU: u32 = 1u;
const UNARY_SILU: u32 = 2u;
const UNARY_ABS: u32 = 3u;
const UNARY_SQUARE: u32 = 4u;
const UNARY_AFFINE: u32 = 5u; // alpha * x + beta
const UNARY_TANH: u32 = 6u;
const UNARY_QUICK_GELU: u32 = 7u; // x * sigmoid(1.702 x), CLIP's MLP activation
const UNARY_GELU_ERF: u32 = 8u;   // x * (1 + erf(x / sqrt(2))) / 2, the exact GELU
const UNARY_EXP: u32 = 9u; // argument clamped to <= EXP_MAX so the result stays finite

const BINARY_ADD: u32 = 0u;
const BINARY_SUB: u32 = 1u;
const BINARY_MUL: u32 = 2u;
const BINARY_COPY_A: u32 = 3u; // broadcast a to the output shape

// sqrt(2 / pi) and the cubic coefficient of the tanh form of GELU.
const GELU_C: f32 = 0.7978845608028654;
const GELU_A: f32 = 0.044715;
// tanh saturates to +-1 in f32 well before this; clamping keeps exp() finite everywhere.
const TANH_CLAMP: f32 = 15.0;
const QUICK_GELU_K: f32 = 1.702;
const FRAC_1_SQRT_2: f32 = 0.7071067811865476;
const INV_SQRT_2PI: f32 = 0.3989422804014327;

// erf by Abramowitz & Stegun 7.1.26 (absolute error below 1.5e-7); WGSL has no erf.
fn erf(x: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.3275911 * abs(x));
    let poly = t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    let y = 1.0 - poly * exp(-x * x);
    return select(y, -y, x < 0.0);
}
// exp(80) ~ 5.5e34 is still finite in f32 (exp(89) is not).
const EXP_MAX: f32 = 80.0;

struct Params {
    n: u32,
    op: u32,
    alpha: f32,
    beta: f32,
    rank: u32,   // binary ops: number of output dimensions (<= 8)
    same: u32,   // binary ops: 1 when a, b and the output all have the same shape
    _pad0: u32,
    _pad1: u32,
    shape: array<vec4<u32>, 2>,     // output shape
    a_strides: array<vec4<u32>, 2>, // element strides of a per output dimension (0 = broadcast)
    b_strides: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> in0: array<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;

fn linear_index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * 256u;
}

fn safe_tanh(u: f32) -> f32 {
    return tanh(clamp(u, -TANH_CLAMP, TANH_CLAMP));
}

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-clamp(x, -80.0, 80.0)));
}

fn unary_forward(op: u32, x: f32) -> f32 {
    switch op {
        case UNARY_RELU: { return max(x, 0.0); }
        case UNARY_GELU: { return 0.5 * x * (1.0 + safe_tanh(GELU_C * (x + GELU_A * x * x * x))); }
        case UNARY_SILU: { return x * sigmoid(x); }
        case UNARY_ABS: { return abs(x); }
        case UNARY_SQUARE: { return x * x; }
        case UNARY_AFFINE: { return p.alpha * x + p.beta; }
        case UNARY_TANH: { return safe_tanh(x); }
        case UNARY_QUICK_GELU: { return x * sigmoid(QUICK_GELU_K * x); }
        case UNARY_GELU_ERF: { return 0.5 * x * (1.0 + erf(x * FRAC_1_SQRT_2)); }
        case UNARY_EXP: { return exp(min(x, EXP_MAX)); }
        default: { return x; }
    }
}

// d op(x) / dx.
fn unary_derivative(op: u32, x: f32) -> f32 {
    switch op {
        case UNARY_RELU: { return select(0.0, 1.0, x > 0.0); }
        case UNARY_GELU: {
            let t = safe_tanh(GELU_C * (x + GELU_A * x * x * x));
            return 0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * GELU_C * (1.0 + 3.0 * GELU_A * x * x);
        }
        case UNARY_SILU: {
            let s = sigmoid(x);
            return s * (1.0 + x * (1.0 - s));
        }
        case UNARY_ABS: { return sign(x); }
        case UNARY_SQUARE: { return 2.0 * x; }
        case UNARY_AFFINE: { return p.alpha; }
        case UNARY_TANH: {
            let t = safe_tanh(x);
            return 1.0 - t * t;
        }
        case UNARY_QUICK_GELU: {
            let s = sigmoid(QUICK_GELU_K * x);
            return s * (1.0 + QUICK_GELU_K * x * (1.0 - s));
        }
        case UNARY_GELU_ERF: {
            return 0.5 * (1.0 + erf(x * FRAC_1_SQRT_2)) + x * INV_SQRT_2PI * exp(-0.5 * x * x);
        }
        case UNARY_EXP: { return exp(min(x, EXP_MAX)); }
        default: { return 1.0; }
    }
}

// Every kernel below takes a straight-line path for an invocation's 4 elements when all 4 exist
// and loops only in the last, partial invocation: llvmpipe runs a loop with a data-dependent
// bound ~3x slower than the same 4 statements (measured on an add of 0.1-1.6 M elements).

// out0 = op(in0).
@compute @workgroup_size(256)
fn unary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let first = 4u * linear_index(gid, groups);
    if first + 3u < p.n {
        out0[first] = unary_forward(p.op, in0[first]);
        out0[first + 1u] = unary_forward(p.op, in0[first + 1u]);
        out0[first + 2u] = unary_forward(p.op, in0[first + 2u]);
        out0[first + 3u] = unary_forward(p.op, in0[first + 3u]);
        return;
    }
    for (var i = first; i < p.n; i++) {
        out0[i] = unary_forward(p.op, in0[i]);
    }
}

// out0 = dx = dy * op'(x), with x = in0 and dy = in1.
@compute @workgroup_size(256)
fn unary_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let first = 4u * linear_index(gid, groups);
    if first + 3u < p.n {
        out0[first] = in1[first] * unary_derivative(p.op, in0[first]);
        out0[first + 1u] = in1[first + 1u] * unary_derivative(p.op, in0[first + 1u]);
        out0[first + 2u] = in1[first + 2u] * unary_derivative(p.op, in0[first + 2u]);
        out0[first + 3u] = in1[first + 3u] * unary_derivative(p.op, in0[first + 3u]);
        return;
    }
    for (var i = first; i < p.n; i++) {
        out0[i] = in1[i] * unary_derivative(p.op, in0[i]);
    }
}

// Flat indices into a and b of output element i.
fn source_indices(i: u32) -> vec2<u32> {
    var ia = 0u;
    var ib = 0u;
    var rest = i;
    for (var d = i32(p.rank) - 1; d >= 0; d--) {
        let q = u32(d) / 4u;
        let r = u32(d) % 4u;
        let extent = p.shape[q][r];
        let coord = rest % extent;
        rest = rest / extent;
        ia += coord * p.a_strides[q][r];
        ib += coord * p.b_strides[q][r];
    }
    return vec2<u32>(ia, ib);
}

fn combine(a: f32, b: f32) -> f32 {
    switch p.op {
        case BINARY_ADD: { return a + b; }
        case BINARY_SUB: { return a - b; }
        case BINARY_MUL: { return a * b; }
        default: { return a; }
    }
}

fn combine4(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    switch p.op {
        case BINARY_ADD: { return a + b; }
        case BINARY_SUB: { return a - b; }
        case BINARY_MUL: { return a * b; }
        default: { return a; }
    }
}

fn store4(first: u32, c: vec4<f32>) {
    out0[first] = c.x;
    out0[first + 1u] = c.y;
    out0[first + 2u] = c.z;
    out0[first + 3u] = c.w;
}

// out0 = in0 (op) in1 with numpy broadcasting, expressed by per-dimension strides. Whole
// invocations of same-shaped operands, or of a last dimension that is a multiple of 4 (the 4
// elements then share one row: the index arithmetic runs once and steps by the last strides),
// are straight-line; everything else loops element by element.
@compute @workgroup_size(256)
fn binary(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let first = 4u * linear_index(gid, groups);
    if first >= p.n {
        return;
    }
    let whole = first + 3u < p.n;
    if whole && p.same == 1u {
        let a = vec4<f32>(in0[first], in0[first + 1u], in0[first + 2u], in0[first + 3u]);
        let b = vec4<f32>(in1[first], in1[first + 1u], in1[first + 2u], in1[first + 3u]);
        store4(first, combine4(a, b));
        return;
    }
    let last = u32(max(i32(p.rank) - 1, 0));
    let q = last / 4u;
    let r = last % 4u;
    if whole && p.rank > 0u && p.shape[q][r] % 4u == 0u {
        let base = source_indices(first);
        let sa = p.a_strides[q][r];
        let sb = p.b_strides[q][r];
        let a = vec4<f32>(in0[base.x], in0[base.x + sa], in0[base.x + 2u * sa], in0[base.x + 3u * sa]);
        let b = vec4<f32>(in1[base.y], in1[base.y + sb], in1[base.y + 2u * sb], in1[base.y + 3u * sb]);
        store4(first, combine4(a, b));
        return;
    }
    for (var i = first; i < min(first + 4u, p.n); i++) {
        let src = select(source_indices(i), vec2<u32>(i, i), p.same == 1u);
        out0[i] = combine(in0[src.x], in1[src.y]);
    }
}
