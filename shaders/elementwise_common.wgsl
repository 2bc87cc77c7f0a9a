// Shared by elementwise.wgsl and elementwise_texture.wgsl: op codes, the parameter block and
// the per-element arithmetic, so both variants compute the same values.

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
    texels_per_row: u32, // texture kernels: texel q of a flat tensor is (q % this, q / this)
    a_period: u32, // binary_repeating: output element i reads a[(i / a_repeat) % a_period]
    b_period: u32,
    a_repeat: u32,
    b_repeat: u32,
    _pad1: u32,
    shape: array<vec4<u32>, 2>,     // output shape
    a_strides: array<vec4<u32>, 2>, // element strides of a per output dimension (0 = broadcast)
    b_strides: array<vec4<u32>, 2>,
}

@group(0) @binding(0) var<uniform> p: Params;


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

