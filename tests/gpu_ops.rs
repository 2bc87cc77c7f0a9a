//! Every op on the GPU against its CPU reference on random inputs (relative error <= 1e-4).

mod gpu_common;
use gpu_common::{assert_close, gpu, Rng};
use hoi_gpu::gpu::ops::elementwise::{self as ew, Binary, Unary};
use hoi_gpu::gpu::ops::matmul::{matmul_cpu, matmul_with};
use hoi_gpu::gpu::{HostTensor, KernelFlavor};

#[test]
fn matmul_all_transposes_both_variants_batched_and_shared() {
    let g = gpu();
    let mut rng = Rng::new(1);
    let (m, n, k) = (13, 19, 7);
    for flavor in [KernelFlavor::Cpu, KernelFlavor::Gpu] {
        for (ta, tb) in [(false, false), (false, true), (true, false), (true, true)] {
            let a_mat = if ta { [k, m] } else { [m, k] };
            let b_mat = if tb { [n, k] } else { [k, n] };
            let cases: [(Vec<usize>, Vec<usize>); 3] = [
                (vec![3, a_mat[0], a_mat[1]], vec![3, b_mat[0], b_mat[1]]),
                (vec![2, a_mat[0], a_mat[1]], b_mat.to_vec()),
                (a_mat.to_vec(), vec![2, b_mat[0], b_mat[1]]),
            ];
            for (sa, sb) in cases {
                let (a, b) = (rng.host(&sa), rng.host(&sb));
                let want = matmul_cpu(&a, &b, ta, tb).unwrap();
                let got = matmul_with(&a.to_gpu(g).unwrap(), &b.to_gpu(g).unwrap(), ta, tb, flavor).unwrap();
                assert_eq!(got.shape(), &want.shape[..]);
                assert_close(&format!("{flavor:?} ta={ta} tb={tb} {sa:?}x{sb:?}"), &got.to_vec().unwrap(), &want.data);
            }
        }
    }
}

#[test]
fn matmul_larger_than_one_tile() {
    let g = gpu();
    let mut rng = Rng::new(2);
    let (a, b) = (rng.host(&[70, 150]), rng.host(&[150, 133]));
    let want = matmul_cpu(&a, &b, false, false).unwrap();
    for flavor in [KernelFlavor::Cpu, KernelFlavor::Gpu] {
        let got = matmul_with(&a.to_gpu(g).unwrap(), &b.to_gpu(g).unwrap(), false, false, flavor).unwrap();
        assert_close(&format!("{flavor:?}"), &got.to_vec().unwrap(), &want.data);
    }
}

#[test]
fn unary_ops_and_their_backwards() {
    let g = gpu();
    let mut rng = Rng::new(3);
    let x = rng.host(&[5, 67]).map(|v| v * 6.0);
    let dy = rng.host(&[5, 67]);
    let ops = [Unary::Relu, Unary::Gelu, Unary::Silu, Unary::Abs, Unary::Square, Unary::Affine { alpha: -1.5, beta: 0.25 }, Unary::Tanh];
    let (xg, dyg) = (x.to_gpu(g).unwrap(), dy.to_gpu(g).unwrap());
    for op in ops {
        let got = ew::unary(&xg, op).unwrap().to_vec().unwrap();
        assert_close(&format!("{op:?}"), &got, &ew::unary_cpu(&x, op).data);
        let got = ew::unary_backward(&xg, &dyg, op).unwrap().to_vec().unwrap();
        assert_close(&format!("{op:?} backward"), &got, &ew::unary_backward_cpu(&x, &dy, op).data);
    }
}

#[test]
fn gelu_survives_extreme_inputs() {
    let g = gpu();
    let x = HostTensor::new(&[4], vec![-1e30, -50.0, 50.0, 1e30]).unwrap();
    let got = ew::unary(&x.to_gpu(g).unwrap(), Unary::Gelu).unwrap().to_vec().unwrap();
    assert!(got.iter().all(|v| v.is_finite()), "{got:?}");
    assert_eq!(got[1], 0.0);
    assert_eq!(got[2], 50.0);
}

#[test]
fn broadcasting_binary_ops() {
    let g = gpu();
    let mut rng = Rng::new(4);
    let shapes: [(&[usize], &[usize]); 4] = [(&[4, 5, 6], &[4, 5, 6]), (&[4, 5, 6], &[6]), (&[4, 1, 6], &[5, 1]), (&[1], &[3, 2])];
    for (sa, sb) in shapes {
        let (a, b) = (rng.host(sa), rng.host(sb));
        for op in [Binary::Add, Binary::Sub, Binary::Mul] {
            let got = ew::binary(&a.to_gpu(g).unwrap(), &b.to_gpu(g).unwrap(), op).unwrap();
            let want = ew::binary_cpu(&a, &b, op).unwrap();
            assert_eq!(got.shape(), &want.shape[..]);
            assert_close(&format!("{op:?} {sa:?} {sb:?}"), &got.to_vec().unwrap(), &want.data);
        }
    }
    let x = rng.host(&[3, 1, 2]);
    let got = ew::broadcast_to(&x.to_gpu(g).unwrap(), &[2, 3, 4, 2]).unwrap().to_vec().unwrap();
    assert_close("broadcast_to", &got, &ew::broadcast_to_cpu(&x, &[2, 3, 4, 2]).unwrap().data);
    assert!(ew::binary(&a_gpu(&[2, 3]), &a_gpu(&[4]), Binary::Add).is_err(), "incompatible shapes are an error");
}

fn a_gpu(shape: &[usize]) -> hoi_gpu::gpu::Tensor {
    hoi_gpu::gpu::Tensor::zeros(gpu(), shape).unwrap()
}
