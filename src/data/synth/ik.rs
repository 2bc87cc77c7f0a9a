//! Analytic two-bone IK (hip-knee-ankle, shoulder-elbow-wrist) on the skeleton's actual rest
//! offsets, which are not collinear: each bone is aimed by the shortest rotation arc from where the
//! parent frame puts it, so the result goes straight into forward kinematics.

use glam::{Quat, Vec3};

/// Fraction of the full limb length a target may ask for; keeps the middle joint off the
/// straight-limb singularity where the bend direction is undefined.
pub const MAX_REACH_FRACTION: f32 = 0.999;

/// A limb chain: root joint (hip/shoulder), middle joint (knee/elbow), end joint (ankle/wrist).
#[derive(Clone, Copy, Debug)]
pub struct Limb {
    /// Rest offset of the middle joint from the root joint (m).
    pub upper: Vec3,
    /// Rest offset of the end joint from the middle joint (m).
    pub lower: Vec3,
}

/// Global rotations of the root and middle joints that put the end joint on a target.
#[derive(Clone, Copy, Debug)]
pub struct LimbSolution {
    pub root_rot: Quat,
    pub mid_rot: Quat,
    /// Where the end joint actually lands (equals the target when reachable).
    pub end: Vec3,
}

impl Limb {
    /// Longest distance root -> end the IK accepts (m).
    pub fn reach(&self) -> f32 {
        MAX_REACH_FRACTION * (self.upper.length() + self.lower.length())
    }

    /// Solves for `target` (end joint, world) from the root joint at `root` whose parent has
    /// global rotation `parent_rot`. The middle joint bends towards `pole` (a world direction).
    /// Targets out of reach are pulled onto the reachable shell along the root->target line.
    pub fn solve(&self, root: Vec3, parent_rot: Quat, target: Vec3, pole: Vec3) -> LimbSolution {
        let (l1, l2) = (self.upper.length(), self.lower.length());
        let to_target = target - root;
        let d_raw = to_target.length();
        let u = to_target.normalize_or(parent_rot * self.upper.normalize());
        let d = d_raw.clamp((l1 - l2).abs() + 1e-4, self.reach());
        let cos_a = ((l1 * l1 + d * d - l2 * l2) / (2.0 * l1 * d)).clamp(-1.0, 1.0);
        let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
        let v = (pole - pole.dot(u) * u).normalize_or(u.any_orthonormal_vector());
        let mid = root + l1 * (cos_a * u + sin_a * v);
        let end = root + d * u;
        let root_rot = aim(parent_rot, self.upper, mid - root);
        let mid_rot = aim(root_rot, self.lower, end - mid);
        LimbSolution { root_rot, mid_rot, end: mid + mid_rot * self.lower }
    }
}

/// The rotation `frame` turned by the shortest arc that points `frame * offset` along `dir`.
pub fn aim(frame: Quat, offset: Vec3, dir: Vec3) -> Quat {
    let from = (frame * offset).normalize();
    (Quat::from_rotation_arc(from, dir.normalize()) * frame).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn leg() -> Limb {
        Limb { upper: Vec3::new(0.01, 0.0, -0.38), lower: Vec3::new(-0.04, 0.0, -0.42) }
    }

    #[test]
    fn reachable_targets_are_hit_exactly_with_bones_kept() {
        let limb = leg();
        let root = Vec3::new(0.1, 0.2, 0.9);
        let parent = Quat::from_rotation_z(0.7);
        for target in [Vec3::new(0.3, 0.25, 0.2), Vec3::new(-0.1, 0.1, 0.3), Vec3::new(0.1, 0.2, 0.35)] {
            let s = limb.solve(root, parent, target, Vec3::X);
            assert!((s.end - target).length() < 1e-5, "{:?} vs {target:?}", s.end);
            let mid = root + s.root_rot * limb.upper;
            assert!(((mid - root).length() - limb.upper.length()).abs() < 1e-5);
            assert!(((s.end - mid).length() - limb.lower.length()).abs() < 1e-5);
            // The knee bends towards the pole (+x).
            let line = (target - root).normalize();
            let off = (mid - root) - (mid - root).dot(line) * line;
            assert!(off.x > 0.0, "knee {off:?}");
        }
    }

    #[test]
    fn unreachable_target_is_clamped_onto_the_line() {
        let limb = leg();
        let s = limb.solve(Vec3::ZERO, Quat::IDENTITY, Vec3::new(0.0, 0.0, -2.0), Vec3::X);
        assert!((s.end - Vec3::new(0.0, 0.0, -limb.reach())).length() < 1e-4, "{:?}", s.end);
    }
}
