//! Counter-based RNG: GPU equals the CPU reference, streams advance, moments are right.

mod gpu_common;
use gpu_common::gpu;
use hoi_gpu::gpu::{RngStream, Tolerance};

#[test]
fn uniform_is_bit_identical_to_the_cpu_reference() {
    let g = gpu();
    let (mut a, mut b) = (RngStream::new(0xDEAD_BEEF_1234), RngStream::new(0xDEAD_BEEF_1234));
    for shape in [vec![1000], vec![3, 77]] {
        assert_eq!(a.uniform(g, &shape).unwrap().to_vec().unwrap(), b.uniform_cpu(&shape).data);
    }
    assert_eq!(a, b, "both streams advanced by the same count");
}

#[test]
fn normal_matches_the_cpu_reference_and_has_unit_moments() {
    let g = gpu();
    let (mut a, mut b) = (RngStream::new(7), RngStream::new(7));
    b.counter = u32::MAX as u64 - 100; // crosses the 32-bit counter boundary mid-draw
    a.counter = b.counter;
    let n = 20_000;
    let got = a.normal(g, &[n]).unwrap().to_vec().unwrap();
    let want = b.normal_cpu(&[n]).data;
    // 1e-6 absolute + relative: the adapter's log/cos differ from the CPU's by a few ulps.
    hoi_gpu::gpu::check_close("GPU vs CPU normals", &got, &want, Tolerance::new(1e-6, 1e-6)).unwrap();
    let mean = want.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let var = want.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
    assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.04, "mean {mean} var {var}");
}

#[test]
fn different_seeds_and_positions_give_different_numbers() {
    let (mut a, mut b) = (RngStream::new(1), RngStream::new(2));
    let (x, y) = (a.uniform_cpu(&[64]).data, b.uniform_cpu(&[64]).data);
    assert!(x.iter().zip(&y).filter(|(p, q)| p == q).count() < 2);
    let z = a.uniform_cpu(&[64]).data;
    assert_ne!(x, z, "the stream moves on");
    let mean = x.iter().chain(&z).sum::<f32>() / 128.0;
    assert!((mean - 0.5).abs() < 0.1 && x.iter().all(|v| (0.0..1.0).contains(v)));
}
