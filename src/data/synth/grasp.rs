//! Where the palms go on an object, in the object's rest frame: the subject approaches from -x and
//! faces +x, so +y is the subject's left. Points are found by ray casts against the mesh, so they
//! lie exactly on the surface whatever the object's shape; the wrist is turned so the palm (the
//! lower face of the hand block, DATA.md) faces into the surface.

use super::object::ObjectModel;
use crate::motion::skeleton::joint as J;
use anyhow::{bail, Result};
use glam::{Mat3, Quat, Vec3};

/// The palm joint is placed this far outside the surface along its normal (m).
pub const PALM_CLEARANCE_M: f32 = 0.003;

/// How the hands hold an object.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraspStyle {
    /// Both palms on the left and right side faces (lift, rotate).
    Sides,
    /// Both palms on the near face (push, pull).
    Front,
    /// Right palm on the top (a suitcase handle).
    Top,
    /// Right palm on the near side of a tall object at about hip height (lamp, mop, ...).
    Pole,
}

/// One hand's contact: palm joint position and wrist rotation, both in the object's rest frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandGrasp {
    pub palm: Vec3,
    pub wrist_rot: Quat,
}

/// Left and right hand contacts (`None`: that hand stays free).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grasp {
    pub hands: [Option<HandGrasp>; 2],
}

impl Grasp {
    /// Mean palm position of the holding hands (object frame).
    pub fn mean_palm(&self) -> Vec3 {
        let palms: Vec<Vec3> = self.hands.iter().flatten().map(|h| h.palm).collect();
        palms.iter().copied().sum::<Vec3>() / palms.len().max(1) as f32
    }
}

/// Palm joint index of hand `side` (0 left, 1 right).
pub fn palm_joint(side: usize) -> usize {
    if side == 0 { J::LEFT_PALM } else { J::RIGHT_PALM }
}

/// Wrist rotation whose palm (wrist -z) faces into a surface of outward normal `normal`, with the
/// fingers (left hand +y, right hand -y of the wrist frame) along `fingers` made orthogonal.
pub fn wrist_rotation(side: usize, normal: Vec3, fingers: Vec3) -> Quat {
    let z = normal.normalize();
    let f = (fingers - fingers.dot(z) * z).normalize_or(z.any_orthonormal_vector());
    let y = if side == 0 { f } else { -f };
    Quat::from_mat3(&Mat3::from_cols(y.cross(z), y, z)).normalize()
}

/// Finds the grasp of `style` on `obj` resting upright on the floor, searching heights from the top
/// down; `shoulder_width_m` spaces the palms on a front face.
pub fn find_grasp(obj: &ObjectModel, style: GraspStyle, shoulder_width_m: f32) -> Result<Grasp> {
    let floor = -obj.rest_height();
    let heights = |top: f32, bottom: f32| {
        let n = ((top - bottom) / 0.02).floor().max(0.0) as usize;
        (0..=n).map(move |k| top - 0.02 * k as f32)
    };
    let hand = |side: usize, hit: super::object::SurfaceHit, fingers: Vec3| HandGrasp {
        palm: hit.point + hit.normal * PALM_CLEARANCE_M,
        wrist_rot: wrist_rotation(side, hit.normal, fingers),
    };
    let far = 2.0 + obj.size().length();
    match style {
        GraspStyle::Sides => {
            for z in heights(obj.max.z - 0.04, floor + 0.15 + 0.3 * obj.size().z.min(0.5)) {
                for x in [0.25 * obj.min.x, 0.0, 0.5 * obj.min.x, 0.25 * obj.max.x] {
                    let l = obj.cast(Vec3::new(x, far, z), -Vec3::Y);
                    let r = obj.cast(Vec3::new(x, -far, z), Vec3::Y);
                    if let (Some(l), Some(r)) = (l, r) {
                        let span = l.point.y - r.point.y;
                        if l.normal.y > 0.8 && r.normal.y < -0.8 && (0.12..=0.8).contains(&span) {
                            return Ok(Grasp { hands: [Some(hand(0, l, Vec3::X)), Some(hand(1, r, Vec3::X))] });
                        }
                    }
                }
            }
        }
        GraspStyle::Front => {
            let y = (0.5 * shoulder_width_m).min(0.4 * obj.size().y);
            for z in heights(obj.max.z - 0.01, floor + 0.4) {
                let l = obj.cast(Vec3::new(-far, y, z), Vec3::X);
                let r = obj.cast(Vec3::new(-far, -y, z), Vec3::X);
                if let (Some(l), Some(r)) = (l, r) {
                    if l.normal.x < -0.8 && r.normal.x < -0.8 && (l.point.x - r.point.x).abs() < 0.05 {
                        return Ok(Grasp { hands: [Some(hand(0, l, Vec3::Z)), Some(hand(1, r, Vec3::Z))] });
                    }
                }
            }
        }
        GraspStyle::Top => {
            for (x, y) in [(0.0, 0.0), (0.03, 0.0), (-0.03, 0.0), (0.0, 0.03), (0.0, -0.03)] {
                if let Some(h) = obj.cast(Vec3::new(x, y, far), -Vec3::Z) {
                    if h.normal.z > 0.8 {
                        return Ok(Grasp { hands: [None, Some(hand(1, h, Vec3::X))] });
                    }
                }
            }
        }
        GraspStyle::Pole => {
            let top = (floor + 1.0).min(obj.max.z - 0.05);
            for z in heights(top, floor + 0.45) {
                for y in [0.0, 0.01, -0.01, 0.02, -0.02] {
                    if let Some(h) = obj.cast(Vec3::new(-far, y, z), Vec3::X) {
                        if h.normal.z.abs() < 0.5 {
                            return Ok(Grasp { hands: [None, Some(hand(1, h, Vec3::Y))] });
                        }
                    }
                }
            }
        }
    }
    bail!("found no {style:?} grasp on object `{}` (size {:.2} x {:.2} x {:.2} m)", obj.name, obj.size().x, obj.size().y, obj.size().z)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synth::object::tests::box_mesh;

    #[test]
    fn wrist_rotation_turns_the_palm_into_the_surface() {
        for side in [0, 1] {
            let q = wrist_rotation(side, Vec3::Y, Vec3::X);
            assert!((q * Vec3::NEG_Z).abs_diff_eq(-Vec3::Y, 1e-5), "palm faces -normal");
            let fingers = if side == 0 { q * Vec3::Y } else { q * Vec3::NEG_Y };
            assert!(fingers.abs_diff_eq(Vec3::X, 1e-5));
            assert!((Mat3::from_quat(q).determinant() - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn box_grasps_lie_on_the_faces() {
        let (v, t) = box_mesh(Vec3::new(0.2, 0.25, 0.2));
        let obj = ObjectModel::new("box", &v, &t, Quat::IDENTITY).expect("box");
        let sides = find_grasp(&obj, GraspStyle::Sides, 0.36).expect("sides");
        let [Some(l), Some(r)] = sides.hands else { panic!("two hands") };
        assert!((l.palm.y - 0.25 - PALM_CLEARANCE_M).abs() < 1e-5 && (r.palm.y + 0.25 + PALM_CLEARANCE_M).abs() < 1e-5);
        assert!((l.palm.z - 0.16).abs() < 1e-5, "top of the side face");
        let front = find_grasp(&obj, GraspStyle::Front, 0.36).expect("front");
        assert!(front.hands.iter().flatten().all(|h| (h.palm.x + 0.2 + PALM_CLEARANCE_M).abs() < 1e-5));
        let top = find_grasp(&obj, GraspStyle::Top, 0.36).expect("top");
        assert!(top.hands[0].is_none() && (top.hands[1].expect("right").palm.z - 0.2 - PALM_CLEARANCE_M).abs() < 1e-5);
        let thin = ObjectModel::new("plate", &box_mesh(Vec3::new(0.2, 0.25, 0.01)).0, &t, Quat::IDENTITY).expect("plate");
        assert!(find_grasp(&thin, GraspStyle::Pole, 0.36).is_err(), "too low for a pole grasp");
    }
}
