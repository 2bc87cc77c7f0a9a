//! NaN-aware closeness checks for GPU-vs-reference comparisons.
//!
//! An element passes when both values are finite and `|got − want| ≤ atol + rtol·|want|`. A folded
//! maximum of errors would drop NaN (`f32::max(0, NaN) = 0`), so a kernel that writes NaN
//! everywhere would score perfectly; here every element is tested on its own instead.

use anyhow::{bail, ensure};

/// Explicit tolerance of one comparison: `|got − want| ≤ atol + rtol·|want|`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tolerance {
    pub atol: f64,
    pub rtol: f64,
}

impl Tolerance {
    pub const fn new(atol: f64, rtol: f64) -> Tolerance {
        Tolerance { atol, rtol }
    }

    /// How far an element is from failing: ≤ 1 passes; infinite when either value is not finite.
    fn excess(&self, got: f64, want: f64) -> f64 {
        if !(got.is_finite() && want.is_finite()) {
            return f64::INFINITY;
        }
        let diff = (got - want).abs();
        let allowed = self.atol + self.rtol * want.abs();
        if diff <= allowed {
            diff / allowed.max(f64::MIN_POSITIVE)
        } else if allowed > 0.0 {
            diff / allowed
        } else {
            f64::INFINITY
        }
    }
}

/// Outcome of comparing two equally long slices element by element.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    pub len: usize,
    /// Elements outside the tolerance (non-finite ones included).
    pub failures: usize,
    /// Index of the element closest to (or furthest past) its bound, with its two values.
    pub worst: Option<(usize, f64, f64)>,
    /// `|got − want| / (atol + rtol·|want|)` of the worst element: ≤ 1 passes.
    pub worst_excess: f64,
}

impl Comparison {
    pub fn passed(&self) -> bool {
        self.failures == 0
    }
}

/// Compares `got` with `want` element by element; an error only when the lengths differ.
pub fn compare<T: Copy + Into<f64>>(got: &[T], want: &[T], tol: Tolerance) -> anyhow::Result<Comparison> {
    ensure!(got.len() == want.len(), "compared slices differ in length: {} vs {}", got.len(), want.len());
    ensure!(tol.atol >= 0.0 && tol.rtol >= 0.0, "tolerances must be non-negative: {tol:?}");
    let mut out = Comparison { len: got.len(), failures: 0, worst: None, worst_excess: 0.0 };
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let (g, w) = (g.into(), w.into());
        let excess = tol.excess(g, w);
        if excess > 1.0 {
            out.failures += 1;
        }
        if out.worst.is_none() || excess > out.worst_excess {
            out.worst = Some((i, g, w));
            out.worst_excess = excess;
        }
    }
    Ok(out)
}

/// [`compare`], failing with a message that names `what`, the count and the worst element.
pub fn check_close<T: Copy + Into<f64>>(what: &str, got: &[T], want: &[T], tol: Tolerance) -> anyhow::Result<Comparison> {
    let c = compare(got, want, tol).map_err(|e| e.context(what.to_string()))?;
    if !c.passed() {
        let (i, g, w) = c.worst.expect("a failure has a worst element");
        bail!(
            "{what}: {} of {} elements outside |got − want| ≤ {:e} + {:e}·|want| (or not finite); worst at index {i}: got {g:e}, want {w:e}",
            c.failures,
            c.len,
            tol.atol,
            tol.rtol
        );
    }
    Ok(c)
}

/// Largest `|got − want| / max(1, |want|)`, for reports (`hoi-gpu info`); infinite when any
/// value on either side is not finite, so NaN output can never look accurate. Pass/fail checks
/// use [`check_close`].
pub fn max_rel_err(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len(), "compared slices differ in length");
    got.iter().zip(want).fold(0.0, |worst, (&g, &w)| {
        if !(g.is_finite() && w.is_finite()) {
            return f32::INFINITY;
        }
        worst.max((g - w).abs() / w.abs().max(1.0))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOL: Tolerance = Tolerance::new(1e-6, 1e-4);

    fn want() -> Vec<f32> {
        (0..64).map(|i| (i as f32 - 20.0) * 0.37).collect()
    }

    #[test]
    fn identical_and_slightly_perturbed_values_pass() {
        let w = want();
        assert!(check_close("same", &w, &w, TOL).is_ok());
        let nudged: Vec<f32> = w.iter().map(|v| v * (1.0 + 5e-5)).collect();
        let c = check_close("nudged", &nudged, &w, TOL).unwrap();
        assert!(c.worst_excess > 0.3 && c.worst_excess <= 1.0, "{c:?}");
    }

    #[test]
    fn a_single_nan_on_either_side_fails() {
        let w = want();
        let mut g = w.clone();
        g[17] = f32::NAN;
        let err = check_close("nan got", &g, &w, TOL).unwrap_err().to_string();
        assert!(err.contains("1 of 64") && err.contains("index 17"), "{err}");
        assert!(check_close("nan want", &w, &g, TOL).is_err());
    }

    #[test]
    fn nan_everywhere_fails_every_element() {
        let w = want();
        let g = vec![f32::NAN; w.len()];
        let c = compare(&g, &w, TOL).unwrap();
        assert_eq!(c.failures, 64);
        assert!(check_close("all nan", &g, &w, TOL).is_err());
    }

    #[test]
    fn an_infinity_fails_even_against_the_same_infinity() {
        let w = want();
        let mut g = w.clone();
        g[3] = f32::INFINITY;
        assert!(check_close("inf got", &g, &w, TOL).is_err());
        assert!(check_close("inf both", &g, &g, TOL).is_err(), "inf == inf must still fail");
        g[3] = f32::NEG_INFINITY;
        assert!(check_close("-inf got", &g, &w, TOL).is_err());
    }

    #[test]
    fn a_single_wrong_element_fails_and_is_named() {
        let w = want();
        let mut g = w.clone();
        g[40] += 0.01 * (1.0 + g[40].abs()); // 1 % off: far outside rtol 1e-4
        let err = check_close("one wrong", &g, &w, TOL).unwrap_err().to_string();
        assert!(err.contains("1 of 64") && err.contains("index 40"), "{err}");
    }

    #[test]
    fn the_bound_is_atol_plus_rtol_times_want() {
        let tol = Tolerance::new(0.1, 0.5);
        // want 2: allowed 0.1 + 1.0 = 1.1
        assert!(compare(&[3.05f64], &[2.0], tol).unwrap().passed());
        assert!(!compare(&[3.15f64], &[2.0], tol).unwrap().passed());
        // want 0: only atol
        assert!(compare(&[0.09f64], &[0.0], tol).unwrap().passed());
        assert!(!compare(&[0.11f64], &[0.0], tol).unwrap().passed());
        // zero tolerance: exact equality only
        let exact = Tolerance::new(0.0, 0.0);
        assert!(compare(&[1.5f64], &[1.5], exact).unwrap().passed());
        assert!(!compare(&[1.5f64 + 1e-12], &[1.5], exact).unwrap().passed());
    }

    #[test]
    fn the_reported_relative_error_is_infinite_for_non_finite_values() {
        let w = want();
        let mut g = w.clone();
        assert_eq!(max_rel_err(&g, &w), 0.0);
        g[9] = f32::NAN;
        assert_eq!(max_rel_err(&g, &w), f32::INFINITY);
        assert_eq!(max_rel_err(&w, &g), f32::INFINITY);
        let mut g = w.clone();
        g[5] += 2.0; // |want| = 5.55 there: relative 2 / 5.55
        assert!((max_rel_err(&g, &w) - 2.0 / 5.55).abs() < 1e-5);
    }

    #[test]
    fn length_mismatch_and_negative_tolerance_are_errors_not_panics() {
        assert!(compare(&[1.0f32, 2.0], &[1.0], TOL).is_err());
        assert!(compare(&[1.0f32], &[1.0], Tolerance::new(-1.0, 0.0)).is_err());
    }
}
