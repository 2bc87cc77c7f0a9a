//! The 24-joint body of DATA.md: joint order, parents, rest offsets of a neutral body, per-subject
//! body shapes, and the joint groups the metrics and key-action weights refer to.
//!
//! World convention: z up, x forward, y left, metres. At rest every joint rotation is identity and
//! the body stands in a T-pose (arms along ±y).

use glam::Vec3;

/// Number of joints with a position (0..24).
pub const NUM_JOINTS: usize = 24;
/// Number of joints with a rotation of their own (0..22); the palms 22/23 ride on the wrists.
pub const NUM_ROT_JOINTS: usize = 22;

/// Joint indices by name, in the SMPL-X compatible order of DATA.md.
pub mod joint {
    pub const PELVIS: usize = 0;
    pub const LEFT_HIP: usize = 1;
    pub const RIGHT_HIP: usize = 2;
    pub const SPINE1: usize = 3;
    pub const LEFT_KNEE: usize = 4;
    pub const RIGHT_KNEE: usize = 5;
    pub const SPINE2: usize = 6;
    pub const LEFT_ANKLE: usize = 7;
    pub const RIGHT_ANKLE: usize = 8;
    pub const SPINE3: usize = 9;
    pub const LEFT_FOOT: usize = 10;
    pub const RIGHT_FOOT: usize = 11;
    pub const NECK: usize = 12;
    pub const LEFT_COLLAR: usize = 13;
    pub const RIGHT_COLLAR: usize = 14;
    pub const HEAD: usize = 15;
    pub const LEFT_SHOULDER: usize = 16;
    pub const RIGHT_SHOULDER: usize = 17;
    pub const LEFT_ELBOW: usize = 18;
    pub const RIGHT_ELBOW: usize = 19;
    pub const LEFT_WRIST: usize = 20;
    pub const RIGHT_WRIST: usize = 21;
    pub const LEFT_PALM: usize = 22;
    pub const RIGHT_PALM: usize = 23;
}

/// Joint names, indexed like the frame vector.
pub const JOINT_NAMES: [&str; NUM_JOINTS] = [
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist", "left_palm", "right_palm",
];

/// Parent of every joint; the pelvis (root) has none.
pub const PARENTS: [Option<usize>; NUM_JOINTS] = [
    None, Some(0), Some(0), Some(0), Some(1), Some(2), Some(3), Some(4), Some(5), Some(6),
    Some(7), Some(8), Some(9), Some(9), Some(9), Some(12), Some(13), Some(14), Some(16),
    Some(17), Some(18), Some(19), Some(20), Some(21),
];

/// Palms (hand-object contact, P_hand).
pub const PALMS: [usize; 2] = [joint::LEFT_PALM, joint::RIGHT_PALM];
/// Toes (floor height H_feet).
pub const TOES: [usize; 2] = [joint::LEFT_FOOT, joint::RIGHT_FOOT];
/// Ankles (foot sliding, with the toes).
pub const ANKLES: [usize; 2] = [joint::LEFT_ANKLE, joint::RIGHT_ANKLE];
/// Joints that weigh more in key-action extraction: wrists, palms, ankles, toes.
pub const CRITICAL_JOINTS: [usize; 8] = [
    joint::LEFT_ANKLE, joint::RIGHT_ANKLE, joint::LEFT_FOOT, joint::RIGHT_FOOT,
    joint::LEFT_WRIST, joint::RIGHT_WRIST, joint::LEFT_PALM, joint::RIGHT_PALM,
];

/// Whether a joint is one of [`CRITICAL_JOINTS`].
pub fn is_critical(j: usize) -> bool {
    CRITICAL_JOINTS.contains(&j)
}

/// Mirror partner of every joint (left <-> right; centre joints map to themselves).
pub const MIRROR: [usize; NUM_JOINTS] = [
    0, 2, 1, 3, 5, 4, 6, 8, 7, 9, 11, 10, 12, 14, 13, 15, 17, 16, 19, 18, 21, 20, 23, 22,
];

/// Height of the neutral body the offsets below describe (m).
pub const NEUTRAL_HEIGHT_M: f32 = 1.70;
/// Height of the ankle joint centre above the sole for the neutral body (m).
pub const NEUTRAL_ANKLE_HEIGHT_M: f32 = 0.10;
/// Distance from the head joint to the top of the head for the neutral body (m).
pub const NEUTRAL_HEAD_TOP_M: f32 = 0.11;

/// Child-relative-to-parent rest offsets of the neutral 1.70 m body (DATA.md), T-pose.
/// The pelvis entry is zero: its position is the root translation.
pub fn neutral_rest_offsets() -> [Vec3; NUM_JOINTS] {
    let v = Vec3::new;
    [
        v(0.0, 0.0, 0.0),        // pelvis
        v(-0.02, 0.06, -0.08),   // left_hip
        v(-0.02, -0.06, -0.08),  // right_hip
        v(-0.03, 0.0, 0.11),     // spine1
        v(0.01, 0.0, -0.38),     // left_knee
        v(0.01, 0.0, -0.38),     // right_knee
        v(0.0, 0.0, 0.135),      // spine2
        v(-0.04, 0.0, -0.42),    // left_ankle
        v(-0.04, 0.0, -0.42),    // right_ankle
        v(0.03, 0.0, 0.055),     // spine3
        v(0.12, 0.0, -0.06),     // left_foot (toe)
        v(0.12, 0.0, -0.06),     // right_foot (toe)
        v(-0.03, 0.0, 0.21),     // neck
        v(-0.02, 0.08, 0.12),    // left_collar
        v(-0.02, -0.08, 0.12),   // right_collar
        v(0.05, 0.0, 0.09),      // head
        v(-0.015, 0.12, 0.045),  // left_shoulder
        v(-0.015, -0.12, 0.045), // right_shoulder
        v(-0.025, 0.26, -0.015), // left_elbow
        v(-0.025, -0.26, -0.015),// right_elbow
        v(-0.005, 0.27, 0.01),   // left_wrist
        v(-0.005, -0.27, 0.01),  // right_wrist
        v(0.0, 0.09, -0.01),     // left_palm
        v(0.0, -0.09, -0.01),    // right_palm
    ]
}

/// A subject's body proportions: overall height and limb factors relative to the neutral body.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BodyShape {
    /// Standing height (m), about 1.55-1.90.
    pub height_m: f32,
    /// Leg length factor (hips, knees, ankles) on top of the height scale.
    pub leg: f32,
    /// Arm length factor (elbows, wrists, palms) on top of the height scale.
    pub arm: f32,
    /// Shoulder and hip width factor on top of the height scale.
    pub width: f32,
}

impl Default for BodyShape {
    fn default() -> Self {
        BodyShape { height_m: NEUTRAL_HEIGHT_M, leg: 1.0, arm: 1.0, width: 1.0 }
    }
}

/// Rest offsets of one subject plus the derived heights the generator and simulator need.
#[derive(Clone, Debug, PartialEq)]
pub struct Skeleton {
    pub shape: BodyShape,
    /// Child-relative-to-parent offsets, T-pose, world axes (m). `offsets[0]` is zero.
    pub offsets: [Vec3; NUM_JOINTS],
    /// Ankle joint centre above the sole (m).
    pub ankle_height: f32,
}

impl Skeleton {
    /// The neutral 1.70 m body.
    pub fn neutral() -> Skeleton {
        Skeleton::from_shape(BodyShape::default())
    }

    /// Scales the neutral offsets by the height ratio, then the legs, arms and widths by their factors.
    pub fn from_shape(shape: BodyShape) -> Skeleton {
        let s = shape.height_m / NEUTRAL_HEIGHT_M;
        let mut offsets = neutral_rest_offsets();
        for (j, o) in offsets.iter_mut().enumerate() {
            *o *= s;
            match j {
                joint::LEFT_KNEE | joint::RIGHT_KNEE | joint::LEFT_ANKLE | joint::RIGHT_ANKLE => *o *= shape.leg,
                joint::LEFT_ELBOW | joint::RIGHT_ELBOW | joint::LEFT_WRIST | joint::RIGHT_WRIST
                | joint::LEFT_PALM | joint::RIGHT_PALM => *o *= shape.arm,
                joint::LEFT_HIP | joint::RIGHT_HIP | joint::LEFT_COLLAR | joint::RIGHT_COLLAR
                | joint::LEFT_SHOULDER | joint::RIGHT_SHOULDER => o.y *= shape.width,
                _ => {}
            }
        }
        Skeleton { shape, offsets, ankle_height: NEUTRAL_ANKLE_HEIGHT_M * s }
    }

    /// Builds a skeleton from measured offsets (e.g. OMOMO's `rest_offsets`), keeping the neutral
    /// ankle height scaled by the leg length.
    pub fn from_offsets(mut offsets: [Vec3; NUM_JOINTS]) -> Skeleton {
        offsets[0] = Vec3::ZERO;
        let neutral_leg = leg_length(&neutral_rest_offsets());
        let s = leg_length(&offsets) / neutral_leg;
        let shape = BodyShape { height_m: NEUTRAL_HEIGHT_M * s, ..BodyShape::default() };
        Skeleton { shape, offsets, ankle_height: NEUTRAL_ANKLE_HEIGHT_M * s }
    }

    /// Rest position of every joint in the T-pose with the pelvis at the origin.
    pub fn rest_positions(&self) -> [Vec3; NUM_JOINTS] {
        let mut p = [Vec3::ZERO; NUM_JOINTS];
        for j in 1..NUM_JOINTS {
            let parent = PARENTS[j].unwrap_or(0);
            p[j] = p[parent] + self.offsets[j];
        }
        p
    }

    /// Pelvis height above the floor when standing in the rest pose (soles on z = 0).
    pub fn pelvis_rest_height(&self) -> f32 {
        let p = self.rest_positions();
        -p[joint::LEFT_ANKLE].z + self.ankle_height
    }

    /// Length of a bone (joint to its parent) in metres; zero for the pelvis.
    pub fn bone_length(&self, j: usize) -> f32 {
        self.offsets[j].length()
    }
}

/// Half extents (m) of the flat hand block (palm + fingers as one box) of the neutral body, in the
/// wrist's frame at rest: x forward (hand width), y along the arm (hand length), z up (thickness).
/// The simulator's hand shapes and the P_hand sample points both use this block.
pub const NEUTRAL_HAND_HALF_EXTENTS_M: Vec3 = Vec3::new(0.045, 0.09, 0.0125);

impl Skeleton {
    /// The hand block of the left (`left = true`) or right hand: centre relative to the wrist joint
    /// in the wrist's frame, and half extents, both in metres. The block spans from the wrist to the
    /// fingertips (the palm joint 22/23 lies at its middle) and its lower face touches the palm joint.
    pub fn hand_block(&self, left: bool) -> (Vec3, Vec3) {
        let palm = self.offsets[if left { joint::LEFT_PALM } else { joint::RIGHT_PALM }];
        let half = NEUTRAL_HAND_HALF_EXTENTS_M * (self.shape.height_m / NEUTRAL_HEIGHT_M);
        (Vec3::new(palm.x, palm.y, palm.z + half.z), half)
    }
}

/// Vertical drop from pelvis to left ankle (m).
fn leg_length(offsets: &[Vec3; NUM_JOINTS]) -> f32 {
    -(offsets[joint::LEFT_HIP].z + offsets[joint::LEFT_KNEE].z + offsets[joint::LEFT_ANKLE].z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parents_precede_children() {
        for (j, parent) in PARENTS.iter().enumerate().skip(1) {
            assert!(parent.expect("non-root has parent") < j, "joint {j}");
        }
        assert!(PARENTS[0].is_none());
    }

    #[test]
    fn mirror_is_an_involution_matching_names() {
        for j in 0..NUM_JOINTS {
            assert_eq!(MIRROR[MIRROR[j]], j);
            let swapped = JOINT_NAMES[j].replace("left", "#").replace("right", "left").replace('#', "right");
            assert_eq!(JOINT_NAMES[MIRROR[j]], swapped);
        }
    }

    #[test]
    fn neutral_body_heights_match_data_md() {
        let s = Skeleton::neutral();
        let p = s.rest_positions();
        let pelvis = s.pelvis_rest_height();
        assert!((pelvis - 0.98).abs() < 0.02, "pelvis {pelvis}");
        let toe = pelvis + p[joint::LEFT_FOOT].z;
        assert!((toe - 0.04).abs() < 0.005, "toe {toe}");
        let head_top = pelvis + p[joint::HEAD].z + NEUTRAL_HEAD_TOP_M;
        assert!((head_top - NEUTRAL_HEIGHT_M).abs() < 0.03, "head top {head_top}");
    }

    #[test]
    fn shape_scales_height_and_limbs() {
        let tall = Skeleton::from_shape(BodyShape { height_m: 1.87, ..Default::default() });
        let ratio = tall.pelvis_rest_height() / Skeleton::neutral().pelvis_rest_height();
        assert!((ratio - 1.1).abs() < 1e-4);
        let long_arms = Skeleton::from_shape(BodyShape { arm: 1.1, ..Default::default() });
        let n = Skeleton::neutral();
        assert!((long_arms.bone_length(joint::LEFT_ELBOW) / n.bone_length(joint::LEFT_ELBOW) - 1.1).abs() < 1e-5);
        assert_eq!(long_arms.bone_length(joint::SPINE1), n.bone_length(joint::SPINE1));
    }

    #[test]
    fn hand_block_covers_the_palm_joint() {
        let s = Skeleton::neutral();
        let (c, h) = s.hand_block(false);
        let palm = s.offsets[joint::RIGHT_PALM];
        assert!((c.z - h.z - palm.z).abs() < 1e-6, "lower face at the palm joint");
        assert!((c.y - palm.y).abs() < 1e-6 && c.y < 0.0, "right hand extends along -y");
        assert_eq!(s.hand_block(true).0.y, -c.y);
    }

    #[test]
    fn from_offsets_recovers_scale() {
        let tall = Skeleton::from_shape(BodyShape { height_m: 1.87, ..Default::default() });
        let back = Skeleton::from_offsets(tall.offsets);
        assert!((back.pelvis_rest_height() - tall.pelvis_rest_height()).abs() < 1e-5);
    }
}
