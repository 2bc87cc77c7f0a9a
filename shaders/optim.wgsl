// Optimiser kernels reading storage buffers (GPUs; optim_texture.wgsl has the CPU adapters'
// variants): per-tensor sums of squares and the global-norm clip factor, the AdamW update
// (bias-corrected moments, decoupled weight decay, gradients scaled by the clip factor read from
// the GPU so no readback is needed), and the EMA of weights. The parameters and the arithmetic
// both files share are in optim_common.wgsl (appended).

@group(0) @binding(1) var<storage, read> in0: array<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;
@group(0) @binding(8) var<storage, read_write> out0: array<f32>;
@group(0) @binding(9) var<storage, read_write> out1: array<f32>;
@group(0) @binding(10) var<storage, read_write> out2: array<f32>;

// One workgroup: out0[slot] = sum of in0[i]^2 over the n elements.
@compute @workgroup_size(256)
fn sum_squares(@builtin(local_invocation_id) lid: vec3<u32>) {
    var acc = 0.0;
    for (var i = lid.x; i < p.n; i += 256u) {
        acc += in0[i] * in0[i];
    }
    let total = workgroup_sum(lid.x, acc);
    if lid.x == 0u {
        out0[p.slot] = total;
    }
}

// One invocation: out0 = (global norm, clip factor min(1, max_norm / (norm + 1e-6))) from the
// n per-tensor sums of squares in in0.
@compute @workgroup_size(1)
fn clip_factor() {
    var total = 0.0;
    for (var i = 0u; i < p.n; i++) {
        total += in0[i];
    }
    let norm = sqrt(total);
    out0[0] = norm;
    out0[1] = min(1.0, p.max_norm / (norm + 1e-6));
}

// AdamW step of element i: g = in0 (times the clip factor), param = out0, m = out1, v = out2.
fn adamw_element(i: u32, clip: f32) {
    let s = adamw1(in0[i] * clip, out0[i], out1[i], out2[i]);
    out0[i] = s.x;
    out1[i] = s.y;
    out2[i] = s.z;
}

// AdamW over 4 consecutive elements per invocation (straight-line code that llvmpipe runs
// faster than one element per invocation).
@compute @workgroup_size(256)
fn adamw(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let first = 4u * (gid.x + gid.y * groups.x * 256u);
    if first >= p.n {
        return;
    }
    let clip = select(1.0, in1[1], p.use_clip == 1u);
    if first + 3u < p.n {
        adamw_element(first, clip);
        adamw_element(first + 1u, clip);
        adamw_element(first + 2u, clip);
        adamw_element(first + 3u, clip);
        return;
    }
    for (var i = first; i < p.n; i++) {
        adamw_element(i, clip);
    }
}

// EMA of weights: out0 = decay * out0 + (1 - decay) * in0.
@compute @workgroup_size(256)
fn ema(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let i = gid.x + gid.y * groups.x * 256u;
    if i >= p.n {
        return;
    }
    out0[i] = ema1(out0[i], in0[i]);
}
