//! Engine mechanics: one submit per step, buffer reuse through the pool, large dispatches split
//! in 2D, and clear adapter errors. Its own test binary with one sequential test, so the
//! counters it reads are not disturbed by other tests.

use hoi_gpu::gpu::ops::elementwise::{self as ew, Unary};
use hoi_gpu::gpu::{Gpu, Tape, Tensor};

#[test]
fn engine_mechanics() {
    let g = Gpu::new().expect("a GPU adapter (install mesa-vulkan-drivers for lavapipe)");

    // Ops only record; the readback is the one submit of this "step".
    let x = Tensor::from_slice(&g, &[4, 8], &[0.5; 32]).unwrap();
    let w = Tensor::from_slice(&g, &[8, 8], &[0.25; 64]).unwrap();
    let (_, submits_before) = g.counters();
    let mut tape = Tape::new();
    let (xv, wv) = (tape.constant(&x), tape.param(&w));
    let mut h = xv;
    for _ in 0..3 {
        h = tape.matmul(&h, &wv, false, true).unwrap();
        h = tape.gelu(&h).unwrap();
    }
    let loss = tape.mean_all(&h).unwrap();
    let grads = tape.backward(&loss).unwrap();
    let (dispatches, submits) = g.counters();
    assert_eq!(submits, submits_before, "recording a forward and backward submits nothing");
    let _ = grads.get(&wv).unwrap().to_vec().unwrap();
    assert_eq!(g.counters().1, submits + 1, "one submit for the whole step");
    assert!(dispatches > 10);

    // A dropped tensor's buffer goes back to the pool and is reused by the next allocation.
    g.trim_pool();
    let t = Tensor::zeros(&g, &[1000]).unwrap();
    drop(t);
    assert_eq!(g.pool_stats().0, 1);
    let reused = Tensor::zeros(&g, &[990]).unwrap(); // same size class
    assert_eq!(g.pool_stats().0, 0, "the idle buffer was taken");
    assert_eq!(reused.to_vec().unwrap(), vec![0.0; 990], "zeros really are zeros on a reused buffer");

    // More than 65535 workgroups of 256: the dispatch is split over x and y.
    let n = 65_535 * 256 + 1000;
    let big = Tensor::full(&g, &[n], -2.0).unwrap();
    let y = ew::unary(&big, Unary::Affine { alpha: 3.0, beta: 1.0 }).unwrap().to_vec().unwrap();
    assert!(y[0] == -5.0 && y[n - 1] == -5.0 && y.iter().all(|&v| v == -5.0), "every element of a 2D-split dispatch");

    // Unknown adapter names list what exists.
    let err = format!("{:#}", Gpu::with_adapter(Some("no-such-adapter-xyz")).err().expect("no such adapter"));
    assert!(err.contains("no-such-adapter-xyz") && err.contains("found:"), "{err}");
}
