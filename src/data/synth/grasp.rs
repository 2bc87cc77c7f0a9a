//! Where the palms go on an object. The catalogue's grasp hints (geometry::objects) give the grips:
//! an approach side and palm sites with surface normals. The generator turns the object about z so
//! the chosen grip is approached from -x (the subject faces +x, +y is its left), may slide squeeze
//! sites up within the hint's height range (verified by a ray cast that the face is still there),
//! and turns each wrist so the palm (the lower face of the hand block, DATA.md) faces the surface.

use super::object::ObjectModel;
use super::path::heading;
use crate::geometry::objects::{CatalogueObject, Grip, HandSite};
use crate::motion::skeleton::joint as J;
use anyhow::{bail, Result};
use glam::{Mat3, Quat, Vec3};

/// The palm joint is placed this far outside the surface along its normal (m).
pub const PALM_CLEARANCE_M: f32 = 0.003;

/// How the hands hold an object.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GraspStyle {
    /// Both palms squeezing opposite sides (lift, rotate).
    Sides,
    /// Both palms on the face towards the subject (push, pull).
    Front,
    /// One hand on a handle or pole.
    OneHand,
}

/// One hand's contact: palm joint position and wrist rotation, both in the generator's frame.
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
    /// Mean palm position of the holding hands (generator frame).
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

/// Whether a grip fits a style.
fn fits(grip: &Grip, style: GraspStyle) -> bool {
    match (style, grip.left, grip.right) {
        (GraspStyle::Sides, Some(l), Some(r)) => l.normal.dot(r.normal) < -0.5,
        (GraspStyle::Front, Some(l), Some(r)) => l.normal.dot(r.normal) > 0.9,
        (GraspStyle::OneHand, None, Some(_)) => true,
        _ => false,
    }
}

/// The first catalogue grip of `style` (the catalogue lists the -x approach first), falling back
/// from `Sides` to `Front` for objects without squeeze grips.
pub fn choose_grip(obj: &CatalogueObject, style: GraspStyle) -> Result<(Grip, GraspStyle)> {
    let find = |s: GraspStyle| obj.grasp.grips.iter().find(|g| fits(g, s)).map(|g| (*g, s));
    let fallback = if style == GraspStyle::Sides { find(GraspStyle::Front) } else { None };
    match find(style).or(fallback) {
        Some(found) => Ok(found),
        None => bail!("object `{}` has no {style:?} grip in the catalogue's grasp hints", obj.name),
    }
}

/// Rotation about z that takes the grip's approach direction to -x.
pub fn alignment(grip: &Grip) -> Quat {
    Quat::from_rotation_z(std::f32::consts::PI - heading(grip.approach.truncate()))
}

/// The grasp in the generator's frame of `model` (built with [`alignment`] of `grip`).
/// `height_range_m` (above the floor) bounds how far squeeze sites may slide up.
pub fn grasp_from_grip(model: &ObjectModel, grip: &Grip, style: GraspStyle, height_range_m: (f32, f32)) -> Result<Grasp> {
    let turn = |s: HandSite| HandSite { point: model.align * s.point, normal: (model.align * s.normal).normalize() };
    let sites = [grip.left.map(turn), grip.right.map(turn)];
    let lift = if style == GraspStyle::Sides { squeeze_lift(model, &sites, height_range_m.1 - model.rest_height()) } else { 0.0 };
    let hands = std::array::from_fn(|side| {
        sites[side].map(|s| {
            let fingers = match style {
                GraspStyle::Sides => Vec3::X,
                GraspStyle::Front => Vec3::Z,
                GraspStyle::OneHand if s.normal.z.abs() > 0.7 => Vec3::X,
                GraspStyle::OneHand => Vec3::Y,
            };
            HandGrasp { palm: s.point + Vec3::Z * lift + s.normal * PALM_CLEARANCE_M, wrist_rot: wrist_rotation(side, s.normal, fingers) }
        })
    });
    let grasp = Grasp { hands };
    for h in grasp.hands.iter().flatten() {
        let d = model.surface_distance(h.palm);
        anyhow::ensure!(d < 0.01, "grip site of `{}` is {d:.3} m from its surface; the grasp hints do not match the mesh", model.name);
    }
    Ok(grasp)
}

/// How far (m) both squeeze sites can move up, at most to `top_z` (generator frame), with a ray
/// cast along -normal still hitting the same face within 5 mm.
fn squeeze_lift(model: &ObjectModel, sites: &[Option<HandSite>; 2], top_z: f32) -> f32 {
    let z0 = sites.iter().flatten().map(|s| s.point.z).fold(f32::MIN, f32::max);
    let still_on_face = |dz: f32| {
        sites.iter().flatten().all(|s| {
            let p = s.point + Vec3::Z * dz;
            model.cast(p + s.normal * 0.5, -s.normal).is_some_and(|h| h.point.distance(p) < 0.005)
        })
    };
    let steps = ((top_z - 0.03 - z0) / 0.01).floor().max(0.0) as usize;
    (0..=steps).rev().map(|k| 0.01 * k as f32).find(|dz| still_on_face(*dz)).unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::objects::{object, OBJECT_NAMES};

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
    fn catalogue_grips_become_grasps_on_the_surface() {
        for name in OBJECT_NAMES {
            let obj = object(name).expect("catalogue");
            for style in [GraspStyle::Sides, GraspStyle::Front, GraspStyle::OneHand] {
                let Ok((grip, style)) = choose_grip(&obj, style) else { continue };
                let model = ObjectModel::new(name, &obj.mesh.vertices, &obj.mesh.triangles, alignment(&grip)).expect("model");
                assert!((model.align * grip.approach).abs_diff_eq(Vec3::NEG_X, 1e-5));
                let g = grasp_from_grip(&model, &grip, style, obj.grasp.height_range_m).expect("grasp");
                for h in g.hands.iter().flatten() {
                    assert!(model.surface_distance(h.palm) <= PALM_CLEARANCE_M + 1e-4, "{name} {style:?}");
                }
                if style == GraspStyle::Sides {
                    let [Some(l), Some(r)] = g.hands else { panic!("two hands") };
                    assert!(l.palm.y > r.palm.y, "{name}: left palm on the subject's left");
                }
            }
        }
        let small = object("smallbox").expect("catalogue");
        let (grip, _) = choose_grip(&small, GraspStyle::Sides).expect("squeeze");
        let model = ObjectModel::new("smallbox", &small.mesh.vertices, &small.mesh.triangles, alignment(&grip)).expect("model");
        let g = grasp_from_grip(&model, &grip, GraspStyle::Sides, small.grasp.height_range_m).expect("grasp");
        let palm_above_floor = g.mean_palm().z + model.rest_height();
        assert!(palm_above_floor > 0.5 * 0.25 + 0.03, "squeeze slid up the side: {palm_above_floor}");
        assert!(choose_grip(&small, GraspStyle::OneHand).is_err());
    }
}
