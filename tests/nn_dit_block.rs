//! DiT block: the f64 reference against finite differences.

mod common;

use common::dit_reference::{self as reference, Dims, Named};

fn tiny_dims() -> Dims {
    Dims { batch: 2, tokens: 3, d: 8, hidden: 12, heads: 2 }
}

fn objective(dims: &Dims, x: &[f64], c: &[f64], w: &Named, gy: &[f64]) -> f64 {
    reference::forward(dims, x, c, w).0.iter().zip(gy).map(|(a, b)| a * b).sum()
}

#[test]
fn reference_backward_matches_central_finite_differences() {
    let dims = tiny_dims();
    let n = dims.batch * dims.tokens * dims.d;
    let x = reference::random_values(1, n, 1.0);
    let c = reference::random_values(2, dims.batch * dims.d, 1.0);
    let gy = reference::random_values(3, n, 1.0);
    let w = reference::random_weights(&dims, 10);
    let (_, cache) = reference::forward(&dims, &x, &c, &w);
    let grads = reference::backward(&dims, &c, &w, &cache, &gy);
    let eps = 1e-5;
    let mut inputs: Named = w.clone();
    inputs.insert("x".into(), x.clone());
    inputs.insert("c".into(), c.clone());
    for (name, values) in &inputs {
        let analytic = &grads[name];
        assert_eq!(analytic.len(), values.len(), "{name}");
        let worst = (0..values.len()).step_by(values.len() / 7 + 1).fold(0.0f64, |worst, i| {
            let eval = |delta: f64| {
                let mut all = inputs.clone();
                all.get_mut(name).unwrap()[i] += delta;
                let (xx, cc) = (all.remove("x").unwrap(), all.remove("c").unwrap());
                objective(&dims, &xx, &cc, &all, &gy)
            };
            let numeric = (eval(eps) - eval(-eps)) / (2.0 * eps);
            worst.max((numeric - analytic[i]).abs() / (1.0 + numeric.abs()))
        });
        assert!(worst < 1e-6, "{name}: finite differences disagree by {worst:e}");
    }
}
