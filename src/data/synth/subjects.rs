//! The 17 synthetic subjects: body shape, walking speed and step length. Subjects 1-15 are the
//! training split, 16-17 the test split (as in OMOMO). Shapes are fixed per subject (derived from
//! the subject number, not from the dataset seed) so a subject is the same person in every dataset.

use crate::rng::Rng;
use crate::motion::skeleton::{BodyShape, Skeleton};

/// Number of subjects.
pub const NUM_SUBJECTS: u32 = 17;
/// Subjects with a number above this are in the test split.
pub const LAST_TRAIN_SUBJECT: u32 = 15;

/// One subject's body and gait.
#[derive(Clone, Debug, PartialEq)]
pub struct Subject {
    /// 1-17.
    pub number: u32,
    pub shape: BodyShape,
    /// Comfortable walking speed without a load (m/s).
    pub walk_speed_mps: f32,
    /// Step length: distance between consecutive footfalls of opposite feet (m).
    pub step_length_m: f32,
}

impl Subject {
    /// Subject `number` (1-17); shape and gait come from a stream seeded by the number alone.
    pub fn new(number: u32) -> anyhow::Result<Subject> {
        anyhow::ensure!((1..=NUM_SUBJECTS).contains(&number), "subject {number} does not exist (valid: 1-{NUM_SUBJECTS})");
        let mut rng = Rng::for_sequence(0x5EB_1EC7, number as u64);
        // Heights spread evenly over 1.55-1.90 m in a shuffled order, so both splits see a range.
        let slot = (number * 7) % NUM_SUBJECTS;
        let height_m = 1.55 + 0.35 * slot as f32 / (NUM_SUBJECTS - 1) as f32;
        let shape = BodyShape {
            height_m,
            leg: rng.range(0.95, 1.05),
            arm: rng.range(0.95, 1.05),
            width: rng.range(0.92, 1.08),
        };
        let scale = height_m / 1.70;
        Ok(Subject {
            number,
            shape,
            walk_speed_mps: rng.range(0.65, 0.85) * scale.sqrt(),
            step_length_m: rng.range(0.36, 0.44) * scale * shape.leg,
        })
    }

    pub fn skeleton(&self) -> Skeleton {
        Skeleton::from_shape(self.shape)
    }

    pub fn is_test(&self) -> bool {
        self.number > LAST_TRAIN_SUBJECT
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subjects_cover_the_height_range_and_split() {
        let all: Vec<Subject> = (1..=NUM_SUBJECTS).map(|n| Subject::new(n).expect("valid")).collect();
        let hmin = all.iter().map(|s| s.shape.height_m).fold(f32::MAX, f32::min);
        let hmax = all.iter().map(|s| s.shape.height_m).fold(f32::MIN, f32::max);
        assert!((hmin - 1.55).abs() < 1e-5 && (hmax - 1.90).abs() < 1e-5, "{hmin} {hmax}");
        assert_eq!(all.iter().filter(|s| s.is_test()).count(), 2);
        assert_eq!(Subject::new(4).expect("valid"), all[3]);
        assert!(Subject::new(0).is_err() && Subject::new(18).is_err());
    }
}
