//! Autodiff: GPU backward of every op against central finite differences of its CPU reference,
//! gradient accumulation for values used twice, and inference tapes recording nothing.

mod gpu_common;
use gpu_common::{assert_close, assert_close_tol, dot, finite_diff, gpu, Rng};
use hoi_gpu::gpu::ops::elementwise::{self as ew, Binary, Unary};
use hoi_gpu::gpu::ops::matmul::matmul_cpu;
use hoi_gpu::gpu::ops::reduce;
use hoi_gpu::gpu::{HostTensor, Tape, Tensor, Tolerance, Var};

/// Finite-difference tolerance (f32 CPU references, eps 1e-2 or 1e-3).
const FD_TOL: Tolerance = Tolerance::new(2e-3, 2e-3);

/// Checks d sum(f(inputs) · w) / d input[k] from the tape against finite differences of `cpu`.
fn check_grads(
    what: &str,
    inputs: &[HostTensor],
    gpu_fn: impl Fn(&mut Tape, &[Var]) -> Var,
    cpu_fn: impl Fn(&[HostTensor]) -> HostTensor,
) {
    let g = gpu();
    let mut rng = Rng::new(99);
    let w = {
        let y = cpu_fn(inputs);
        rng.host(&y.shape)
    };
    let mut tape = Tape::new();
    let vars: Vec<Var> = inputs.iter().map(|h| tape.param(&h.to_gpu(g).unwrap())).collect();
    let y = gpu_fn(&mut tape, &vars);
    let y_cpu = cpu_fn(inputs);
    assert_eq!(y.shape(), &y_cpu.shape[..], "{what}: output shape");
    assert_close(&format!("{what} forward"), &y.value().to_vec().unwrap(), &y_cpu.data);
    let grads = tape.backward_with(&y, &w.to_gpu(g).unwrap()).unwrap();
    for (k, (v, x)) in vars.iter().zip(inputs).enumerate() {
        let fd = finite_diff(x, 1e-2, |xk| {
            let mut all = inputs.to_vec();
            all[k] = xk.clone();
            dot(&cpu_fn(&all), &w)
        });
        let got = grads.get_or_zeros(v).unwrap().to_vec().unwrap();
        assert_close_tol(&format!("{what}: grad of input {k}"), &got, &fd, FD_TOL);
    }
}

#[test]
fn matmul_backward_all_transposes_and_shared_operands() {
    let mut rng = Rng::new(5);
    let (m, n, k) = (3, 4, 5);
    for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
        let a_mat = if ta { [k, m] } else { [m, k] };
        let b_mat = if tb { [n, k] } else { [k, n] };
        let cases: [(Vec<usize>, Vec<usize>); 3] = [
            (vec![2, a_mat[0], a_mat[1]], vec![2, b_mat[0], b_mat[1]]),
            (vec![2, a_mat[0], a_mat[1]], b_mat.to_vec()),
            (a_mat.to_vec(), vec![2, b_mat[0], b_mat[1]]),
        ];
        for (sa, sb) in cases {
            check_grads(
                &format!("matmul ta={ta} tb={tb} {sa:?} {sb:?}"),
                &[rng.host(&sa), rng.host(&sb)],
                |t, v| t.matmul(&v[0], &v[1], ta, tb).unwrap(),
                |h| matmul_cpu(&h[0], &h[1], ta, tb).unwrap(),
            );
        }
    }
}

#[test]
fn matmul_bias_backward_fused_and_unfused() {
    // A linear layer x · Wᵀ + b: 70 rows (batch 2 x 35, folded into M) takes the texture kernel's
    // fused bias on lavapipe; 3 rows and A transposed take matmul then a broadcasting add. The
    // bias gradient is the column sums of the output gradient.
    let mut rng = Rng::new(6);
    let with_bias = |h: &[HostTensor], ta: bool, tb: bool| {
        let mut y = matmul_cpu(&h[0], &h[1], ta, tb).unwrap();
        let n = h[2].data.len();
        y.data.iter_mut().enumerate().for_each(|(i, v)| *v += h[2].data[i % n]);
        y
    };
    for (sa, sb, ta, tb) in [(vec![2, 35, 6], vec![5, 6], false, true), (vec![3, 6], vec![5, 6], false, true), (vec![6, 3], vec![6, 5], true, false)] {
        check_grads(
            &format!("matmul_bias ta={ta} tb={tb} {sa:?} {sb:?}"),
            &[rng.host(&sa), rng.host(&sb), rng.host(&[5])],
            |t, v| t.matmul_bias(&v[0], &v[1], ta, tb, &v[2]).unwrap(),
            |h| with_bias(h, ta, tb),
        );
    }
}

#[test]
fn binary_backward_with_broadcasting() {
    let mut rng = Rng::new(6);
    for op in [Binary::Add, Binary::Sub, Binary::Mul] {
        for (sa, sb) in [(vec![2, 3, 4], vec![4]), (vec![2, 1, 4], vec![3, 1]), (vec![3, 4], vec![3, 4])] {
            check_grads(
                &format!("{op:?} {sa:?} {sb:?}"),
                &[rng.host(&sa), rng.host(&sb)],
                |t, v| t.binary(&v[0], &v[1], op).unwrap(),
                |h| ew::binary_cpu(&h[0], &h[1], op).unwrap(),
            );
        }
    }
}

#[test]
fn unary_backward_matches_finite_differences() {
    let mut rng = Rng::new(7);
    // Keep inputs away from the kinks of relu and abs, where finite differences are meaningless.
    let x = rng.host(&[3, 7]).map(|v| if v.abs() < 0.05 { v + 0.1 } else { v } * 2.5);
    for op in [Unary::Relu, Unary::Gelu, Unary::Silu, Unary::Abs, Unary::Square, Unary::Affine { alpha: 0.7, beta: -2.0 }, Unary::Tanh, Unary::QuickGelu, Unary::GeluErf, Unary::Exp] {
        check_grads(&format!("{op:?}"), std::slice::from_ref(&x), |t, v| t.unary(&v[0], op).unwrap(), |h| ew::unary_cpu(&h[0], op));
    }
}

#[test]
fn reductions_and_shape_ops_backward() {
    let mut rng = Rng::new(8);
    let x = rng.host(&[2, 3, 4]);
    for axis in 0..3 {
        for keepdim in [false, true] {
            check_grads(&format!("sum axis {axis} keepdim {keepdim}"), std::slice::from_ref(&x), |t, v| t.sum(&v[0], axis, keepdim).unwrap(), |h| {
                reduce::reduce_axis_cpu(&h[0], axis, keepdim, false).unwrap()
            });
            check_grads(&format!("mean axis {axis} keepdim {keepdim}"), std::slice::from_ref(&x), |t, v| t.mean(&v[0], axis, keepdim).unwrap(), |h| {
                reduce::reduce_axis_cpu(&h[0], axis, keepdim, true).unwrap()
            });
        }
    }
    check_grads("sum_to [3,1]", std::slice::from_ref(&x), |t, v| t.sum_to(&v[0], &[3, 1]).unwrap(), |h| reduce::sum_to_cpu(&h[0], &[3, 1]).unwrap());
    check_grads("sum_all", std::slice::from_ref(&x), |t, v| t.sum_all(&v[0]).unwrap(), |h| reduce::sum_to_cpu(&h[0], &[1]).unwrap());
    check_grads("broadcast_to", &[rng.host(&[3, 1])], |t, v| t.broadcast_to(&v[0], &[2, 3, 5]).unwrap(), |h| {
        ew::broadcast_to_cpu(&h[0], &[2, 3, 5]).unwrap()
    });
    check_grads("reshape", std::slice::from_ref(&x), |t, v| t.reshape(&v[0], &[4, 6]).unwrap(), |h| h[0].reshape(&[4, 6]).unwrap());
}

#[test]
fn losses_backward() {
    let mut rng = Rng::new(9);
    let (a, b) = (rng.host(&[4, 5]), rng.host(&[4, 5]));
    let mse_cpu = |h: &[HostTensor]| {
        let d = ew::binary_cpu(&h[0], &h[1], Binary::Sub).unwrap();
        let s: f64 = d.data.iter().map(|v| (*v as f64).powi(2)).sum();
        HostTensor::new(&[1], vec![(s / d.numel() as f64) as f32]).unwrap()
    };
    let l1_cpu = |h: &[HostTensor]| {
        let d = ew::binary_cpu(&h[0], &h[1], Binary::Sub).unwrap();
        let s: f64 = d.data.iter().map(|v| (*v as f64).abs()).sum();
        HostTensor::new(&[1], vec![(s / d.numel() as f64) as f32]).unwrap()
    };
    check_grads("mse", &[a.clone(), b.clone()], |t, v| t.mse(&v[0], &v[1]).unwrap(), mse_cpu);
    check_grads("l1", &[a, b], |t, v| t.l1(&v[0], &v[1]).unwrap(), l1_cpu);
}

#[test]
fn a_value_used_twice_gets_the_sum_of_its_gradients() {
    let g = gpu();
    let x = Tensor::from_slice(g, &[3], &[1.0, -2.0, 0.5]).unwrap();
    let mut tape = Tape::new();
    let xv = tape.param(&x);
    let sq = tape.mul(&xv, &xv).unwrap();
    let y = tape.add(&sq, &xv).unwrap();
    let loss = tape.sum_all(&y).unwrap();
    let grads = tape.backward(&loss).unwrap();
    assert_eq!(grads.get(&xv).unwrap().to_vec().unwrap(), vec![3.0, -3.0, 2.0], "d(x²+x)/dx = 2x+1");
}

#[test]
fn inference_tape_records_nothing_and_constants_get_no_gradient() {
    let g = gpu();
    let x = Tensor::from_slice(g, &[2], &[1.0, 2.0]).unwrap();
    let mut inf = Tape::inference();
    let v = inf.param(&x);
    let y = inf.gelu(&v).unwrap();
    assert!(!y.requires_grad());
    assert!(inf.backward(&y).is_err(), "nothing to differentiate on an inference tape");
    let mut tape = Tape::new();
    let c = tape.constant(&x);
    let p = tape.param(&x);
    let y = tape.mul(&c, &p).unwrap();
    let loss = tape.sum_all(&y).unwrap();
    let grads = tape.backward(&loss).unwrap();
    assert!(grads.get(&c).is_none());
    assert_eq!(grads.get(&p).unwrap().to_vec().unwrap(), vec![1.0, 2.0]);
}

use hoi_gpu::gpu::ops::{attention, norm, shape};

#[test]
fn softmax_layer_norm_layer_norm_modulate_and_gated_residual_backward() {
    let mut rng = Rng::new(14);
    let x = rng.host(&[2, 3, 6]).map(|v| v * 2.0);
    check_grads("softmax", std::slice::from_ref(&x), |t, v| t.softmax(&v[0]).unwrap(), |h| norm::softmax_cpu(&h[0]).unwrap());
    check_grads("layer norm", std::slice::from_ref(&x), |t, v| t.layer_norm(&v[0], None, 1e-5).unwrap(), |h| norm::layer_norm_cpu(&h[0], None, 1e-5).unwrap());
    check_grads(
        "affine layer norm",
        &[x.clone(), rng.host(&[6]), rng.host(&[6])],
        |t, v| t.layer_norm(&v[0], Some((&v[1], &v[2])), 1e-5).unwrap(),
        |h| norm::layer_norm_cpu(&h[0], Some((&h[1], &h[2])), 1e-5).unwrap(),
    );
    check_grads(
        "layer norm modulate",
        &[x, rng.host(&[2, 6]), rng.host(&[2, 6])],
        |t, v| t.layer_norm_modulate(&v[0], &v[1], &v[2], 1e-5).unwrap(),
        |h| norm::modulate_cpu(&norm::layer_norm_cpu(&h[0], None, 1e-5).unwrap(), &h[1], &h[2]).unwrap(),
    );
    for d in [6, 8] {
        check_grads(
            &format!("gated residual, {d} features"),
            &[rng.host(&[2, 3, d]), rng.host(&[2, 3, d]), rng.host(&[2, d])],
            |t, v| t.gated_residual(&v[0], &v[1], &v[2]).unwrap(),
            |h| norm::gated_residual_cpu(&h[0], &h[1], &h[2]).unwrap(),
        );
    }
}

#[test]
fn attention_backward_with_and_without_mask() {
    let mut rng = Rng::new(15);
    let qkv = rng.host(&[2, 4, 24]);
    check_grads("attention", std::slice::from_ref(&qkv), |t, v| t.attention(&v[0], 2, None).unwrap(), |h| attention::attention_cpu(&h[0], 2, None).unwrap());
    let mask = HostTensor::new(&[2, 4], vec![1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0]).unwrap();
    let mg = mask.to_gpu(gpu()).unwrap();
    check_grads("masked attention", std::slice::from_ref(&qkv), |t, v| t.attention(&v[0], 1, Some(&mg)).unwrap(), |h| {
        attention::attention_cpu(&h[0], 1, Some(&mask)).unwrap()
    });
    check_grads("causal attention", std::slice::from_ref(&qkv), |t, v| t.attention_with(&v[0], 2, None, true).unwrap(), |h| {
        attention::attention_with_cpu(&h[0], 2, None, true).unwrap()
    });
    check_grads("causal masked attention", &[qkv], |t, v| t.attention_with(&v[0], 1, Some(&mg), true).unwrap(), |h| {
        attention::attention_with_cpu(&h[0], 1, Some(&mask), true).unwrap()
    });
}

#[test]
fn slice_split_concat_and_gather_backward() {
    let mut rng = Rng::new(16);
    let x = rng.host(&[2, 6, 3]);
    check_grads("slice", std::slice::from_ref(&x), |t, v| t.slice(&v[0], 1, 2, 3).unwrap(), |h| shape::slice_cpu(&h[0], 1, 2, 3).unwrap());
    check_grads(
        "split then concat reversed",
        std::slice::from_ref(&x),
        |t, v| {
            let parts = t.split(&v[0], 1, 3).unwrap();
            t.concat(&[&parts[2], &parts[0]], 1).unwrap()
        },
        |h| {
            let (a, c) = (shape::slice_cpu(&h[0], 1, 4, 2).unwrap(), shape::slice_cpu(&h[0], 1, 0, 2).unwrap());
            shape::concat_cpu(&[&a, &c], 1).unwrap()
        },
    );
    check_grads("concat", &[x.clone(), rng.host(&[2, 1, 3])], |t, v| t.concat(&[&v[0], &v[1]], 1).unwrap(), |h| {
        shape::concat_cpu(&[&h[0], &h[1]], 1).unwrap()
    });
    let idx = [3, 0, 3, 3, 1];
    check_grads("gather", &[rng.host(&[5, 2])], |t, v| t.gather_rows(&v[0], &idx).unwrap(), |h| shape::gather_rows_cpu(&h[0], &idx).unwrap());
}
