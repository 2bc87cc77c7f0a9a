//! DDPM schedule invariants and hand-computed values.

use hoi_gpu::diffusion::schedule::{BetaKind, NoiseSchedule};

#[test]
fn alphas_cumprod_decrease_strictly_inside_zero_one() {
    for kind in [BetaKind::Linear, BetaKind::Cosine] {
        for steps in [200, 1000] {
            let s = NoiseSchedule::new(kind, steps).unwrap();
            assert_eq!(s.steps(), steps);
            let a = &s.alphas_cumprod;
            assert!(a.iter().all(|&v| v > 0.0 && v < 1.0), "{kind:?} {steps}: ᾱ outside (0,1)");
            assert!(a.windows(2).all(|w| w[1] < w[0]), "{kind:?} {steps}: ᾱ not decreasing");
            assert!(a[steps - 1] < 0.01, "{kind:?} {steps}: last ᾱ {} is not close to pure noise", a[steps - 1]);
            assert_eq!(s.alphas_cumprod_prev[0], 1.0);
            assert_eq!(&s.alphas_cumprod_prev[1..], &a[..steps - 1]);
            assert_eq!(s.posterior_variance[0], 0.0, "no noise is added on the last sampling step");
        }
    }
}

#[test]
fn linear_schedule_matches_hand_computed_values() {
    let s = NoiseSchedule::new(BetaKind::Linear, 1000).unwrap();
    // β_1 = 1e-4 + (0.02 − 1e-4)/999; ᾱ_0 = 0.9999; ᾱ_1 = ᾱ_0 (1 − β_1);
    // β̃_1 = β_1 (1 − ᾱ_0) / (1 − ᾱ_1), evaluated by hand in f64.
    assert!((s.betas[0] - 1e-4).abs() < 1e-9);
    assert!((s.betas[999] - 0.02).abs() < 1e-8);
    assert!((s.betas[1] - 1.199_199_2e-4).abs() < 1e-10);
    assert!((s.alphas_cumprod[1] - 0.999_780_09).abs() < 1e-7);
    assert!((s.posterior_variance[1] - 5.453_187_7e-5).abs() < 1e-9);
    // 200 steps scale both ends by 1000/200.
    let short = NoiseSchedule::new(BetaKind::Linear, 200).unwrap();
    assert!((short.betas[0] - 5e-4).abs() < 1e-9 && (short.betas[199] - 0.1).abs() < 1e-7);
}

#[test]
fn cosine_schedule_matches_hand_computed_first_beta() {
    let s = NoiseSchedule::new(BetaKind::Cosine, 200).unwrap();
    // β_0 = 1 − cos²((1/200 + s)/(1+s)·π/2) / cos²(s/(1+s)·π/2) with s = 0.008.
    assert!((s.betas[0] - 2.549_726_4e-4).abs() < 1e-9);
    assert!(s.betas.iter().all(|&b| b > 0.0 && b <= 0.999));
}

#[test]
fn posterior_mean_of_exact_x0_is_consistent_with_forward_process() {
    // If x_t is noised from x_0 without noise (ε = 0), then x_t = √ᾱ_t x_0 and the posterior mean
    // must be √ᾱ_{t−1} x_0: c_x0 + c_xt √ᾱ_t = √ᾱ_{t−1}.
    for kind in [BetaKind::Linear, BetaKind::Cosine] {
        let s = NoiseSchedule::new(kind, 200).unwrap();
        for t in 0..200 {
            let (sqrt_a, _) = s.noising_weights(t);
            let lhs = s.posterior_coef_x0[t] + s.posterior_coef_xt[t] * sqrt_a;
            let rhs = s.alphas_cumprod_prev[t].sqrt();
            assert!((lhs - rhs).abs() < 1e-5, "{kind:?} t={t}: {lhs} vs {rhs}");
        }
    }
}

#[test]
fn too_few_steps_and_unknown_kinds_are_rejected() {
    let err = NoiseSchedule::new(BetaKind::Linear, 1).unwrap_err().to_string();
    assert!(err.contains("at least 2 steps"), "{err}");
    let err = "quadratic".parse::<BetaKind>().unwrap_err().to_string();
    assert!(err.contains("linear") && err.contains("cosine"), "{err}");
    assert_eq!("cosine".parse::<BetaKind>().unwrap(), BetaKind::Cosine);
}
