// Shared by optim.wgsl and optim_texture.wgsl: the parameter block and the per-element
// arithmetic, so both variants compute the same values.

struct Params {
    n: u32,          // elements (or partial sums, for clip_factor)
    slot: u32,       // sum_squares: index of the (first) output slot
    use_clip: u32,   // adamw: 1 to multiply gradients by the clip factor
    texels_per_row: u32, // texture kernels: texel q of a flat tensor is (q % this, q / this)
    lr: f32,
    beta1: f32,
    beta2: f32,
    eps: f32,
    decay: f32,        // adamw: multiplicative weight decay 1 - lr * weight_decay; ema: decay rate
    bias_corr1: f32,   // 1 - beta1^t
    bias_corr2: f32,   // 1 - beta2^t
    max_norm: f32,     // clip_factor
}

@group(0) @binding(0) var<uniform> p: Params;

// One AdamW step of one element from its (clipped) gradient g: (param, m, v) after it.
fn adamw1(g: f32, param: f32, m_old: f32, v_old: f32) -> vec3<f32> {
    let m = p.beta1 * m_old + (1.0 - p.beta1) * g;
    let v = p.beta2 * v_old + (1.0 - p.beta2) * g * g;
    let update = (m / p.bias_corr1) / (sqrt(v / p.bias_corr2) + p.eps);
    return vec3<f32>(param * p.decay - p.lr * update, m, v);
}

// The EMA of one weight after the step towards `param`.
fn ema1(ema: f32, param: f32) -> f32 {
    return p.decay * ema + (1.0 - p.decay) * param;
}

var<workgroup> partial: array<f32, 256>;

// The sum of `value` over the 256 invocations of a workgroup (every invocation gets it).
fn workgroup_sum(lid: u32, value: f32) -> f32 {
    partial[lid] = value;
    workgroupBarrier();
    for (var half = 128u; half > 0u; half /= 2u) {
        if lid < half {
            partial[lid] += partial[lid + half];
        }
        workgroupBarrier();
    }
    return partial[0];
}
