//! The project's one CPU pseudo-random generator (SplitMix64): fully specified, so generated data,
//! basis points, initial weights and environment resets are reproducible from a seed on any
//! platform, and independent streams come from (seed, index) so parallel work can run in any order.
//! (GPU-side random numbers are the counter-based `gpu::rng`.)

/// SplitMix64 (Steele, Lea, Flood 2014): 64-bit state, one multiply-xorshift finaliser per draw.
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
}

const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl Rng {
    /// A generator whose raw state is `state` (the first draw adds the gamma).
    pub fn new(state: u64) -> Rng {
        Rng { state }
    }

    /// Stream `index` of the family `seed`, e.g. sequence `index` of a dataset generated with `seed`.
    pub fn for_sequence(seed: u64, index: u64) -> Rng {
        Rng { state: mix(seed ^ mix(index.wrapping_add(GOLDEN_GAMMA))) }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN_GAMMA);
        mix(self.state)
    }

    /// Uniform in [0, 1), 24 bits of precision.
    pub fn unit(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform in [0, 1), 53 bits of precision, exact on every platform.
    pub fn unit_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller), in f64.
    pub fn normal_f64(&mut self) -> f64 {
        let u1 = 1.0 - self.unit_f64();
        let u2 = self.unit_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// Standard normal (Box-Muller), in f32.
    pub fn normal(&mut self) -> f32 {
        self.normal_f64() as f32
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in 0..n (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    /// +1 or -1 with equal probability.
    pub fn sign(&mut self) -> f32 {
        if self.next_u64() & 1 == 0 { 1.0 } else { -1.0 }
    }

    /// Uniform in the cube [-scale, scale)³.
    pub fn vec3(&mut self, scale: f32) -> glam::Vec3 {
        glam::Vec3::new(self.range(-scale, scale), self.range(-scale, scale), self.range(-scale, scale))
    }

    /// Uniformly distributed rotation (a normalised 4-D Gaussian).
    pub fn rotation(&mut self) -> glam::Quat {
        loop {
            let q = glam::Quat::from_xyzw(self.normal(), self.normal(), self.normal(), self.normal());
            if q.length() > 1e-3 {
                return q.normalize();
            }
        }
    }

    /// Rotation about a uniformly random axis by an angle uniform in [0, max_rad).
    pub fn small_rotation(&mut self, max_rad: f32) -> glam::Quat {
        let axis = loop {
            let v = self.vec3(1.0);
            if v.length() > 1e-2 && v.length() <= 1.0 {
                break v.normalize();
            }
        };
        glam::Quat::from_axis_angle(axis, self.range(0.0, max_rad))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_reference_values() {
        // Reference SplitMix64 output for state 0 (first draw adds the gamma): 0xE220A8397B1DCDAF.
        let mut r = Rng::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
    }

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<u64> = (0..4).map(|_| Rng::for_sequence(7, 3).next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(Rng::for_sequence(7, 3).next_u64(), Rng::for_sequence(7, 4).next_u64());
        assert_ne!(Rng::for_sequence(7, 3).next_u64(), Rng::for_sequence(8, 3).next_u64());
        let mut r = Rng::for_sequence(1, 1);
        for _ in 0..1000 {
            let u = r.unit();
            assert!((0.0..1.0).contains(&u));
            assert!(r.below(5) < 5);
            assert!((0.0..1.0).contains(&r.unit_f64()));
            assert!(r.normal().is_finite());
        }
    }
}
