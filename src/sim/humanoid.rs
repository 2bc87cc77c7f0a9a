//! The simulated humanoid: 24 rigid bodies, one per joint of the DATA.md joint set, sized from a
//! subject's skeleton. This description is the single source of truth: it is written as MJCF
//! (`sim::mjcf`) and the rapier world (`sim::world`) is built from the description read back from
//! that MJCF, so MuJoCo and rapier simulate the same model.
//!
//! Body j has its frame at joint j; its axes are the world axes when the skeleton stands in the rest
//! T-pose (every local rotation identity), so a body's orientation equals joint j's global rotation,
//! exactly as `motion::kinematics::SimState` stores it. Bodies 22/23 (palm joints) carry the finger
//! half of the hand block and hang from the wrists on a ball joint held straight by PD.

use crate::motion::skeleton::{joint, Skeleton, JOINT_NAMES, NUM_JOINTS, PARENTS};
use glam::{Mat3, Quat, Vec3};
use rapier3d::parry::shape::{Ball, Capsule, Cuboid, Shape};

/// Density of every body part (kg/m³): water, close to the human body average.
pub const BODY_DENSITY_KG_M3: f32 = 1000.0;
/// Torque limit of every joint as a multiple of its stiffness: the PD torque saturates beyond
/// this much angular error (rad).
pub const TORQUE_LIMIT_PER_STIFFNESS_RAD: f32 = 0.5;
/// Joint armature (kg·m²) of every ball joint. Without it the toes (0.14 kg) and hands (0.2 kg) are
/// ~100× lighter in rotation than the trunk they are chained to, and the constraint solver jitters
/// them against the floor until the standing humanoid creeps and falls (measured; see pd.rs).
pub const JOINT_ARMATURE_KG_M2: f32 = 0.02;

/// One collision/inertia primitive in its body's frame (metres).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Geom {
    Sphere { center: Vec3, radius: f32 },
    /// Segment `from`..`to` swept by a ball of `radius`.
    Capsule { from: Vec3, to: Vec3, radius: f32 },
    /// Axis-aligned (in the body frame) box.
    Box { center: Vec3, half_extents: Vec3 },
}

impl Geom {
    /// The parry shape and its placement in the body frame.
    pub fn shape(&self) -> (Vec3, Box<dyn Shape>) {
        match *self {
            Geom::Sphere { center, radius } => (center, Box::new(Ball::new(radius))),
            Geom::Capsule { from, to, radius } => (Vec3::ZERO, Box::new(Capsule::new(from, to, radius))),
            Geom::Box { center, half_extents } => (center, Box::new(Cuboid::new(half_extents))),
        }
    }
}

/// Mass, centre of mass and inertia tensor of one body, in its frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertial {
    pub mass_kg: f32,
    /// Centre of mass in the body frame (m).
    pub com: Vec3,
    /// Inertia about the centre of mass, body axes, kg·m², in MJCF `fullinertia` order:
    /// ixx, iyy, izz, ixy, ixz, iyz.
    pub inertia: [f32; 6],
}

impl Inertial {
    /// The symmetric 3×3 inertia matrix.
    pub fn matrix(&self) -> Mat3 {
        let [xx, yy, zz, xy, xz, yz] = self.inertia;
        Mat3::from_cols(Vec3::new(xx, xy, xz), Vec3::new(xy, yy, yz), Vec3::new(xz, yz, zz))
    }
}

/// PD gains, torque limit and armature of one ball joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointGains {
    /// N·m/rad
    pub stiffness: f32,
    /// N·m·s/rad
    pub damping: f32,
    /// N·m per axis
    pub torque_limit: f32,
    /// Rotor inertia added to the joint (kg·m², MJCF `armature`); rapier adds it to the child
    /// body's rotational inertia.
    pub armature: f32,
}

/// One body of the humanoid.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyDesc {
    pub name: String,
    pub parent: Option<usize>,
    /// Position of this body's frame in its parent's frame at rest (m); for the root, its standing
    /// position in the world.
    pub offset: Vec3,
    pub geoms: Vec<Geom>,
    pub inertial: Inertial,
    /// The ball joint to the parent; `None` for the free root.
    pub joint: Option<JointGains>,
}

/// The whole humanoid, bodies indexed like the joints of DATA.md.
#[derive(Clone, Debug, PartialEq)]
pub struct HumanoidDesc {
    pub bodies: Vec<BodyDesc>,
}

/// PD gains (stiffness N·m/rad, damping N·m·s/rad) per joint, PHC's range (PHYSICS.md).
pub fn pd_gains(j: usize) -> (f32, f32) {
    use joint::*;
    match j {
        LEFT_HIP | RIGHT_HIP | LEFT_KNEE | RIGHT_KNEE | LEFT_ANKLE | RIGHT_ANKLE => (800.0, 80.0),
        LEFT_FOOT | RIGHT_FOOT => (500.0, 50.0),
        SPINE1 | SPINE2 | SPINE3 => (1000.0, 100.0),
        LEFT_WRIST | RIGHT_WRIST | LEFT_PALM | RIGHT_PALM => (300.0, 30.0),
        _ => (500.0, 50.0),
    }
}

/// Limb capsule radii and trunk sizes of the neutral 1.70 m body (m); scaled by height.
mod neutral_size {
    pub const PELVIS_RADIUS: f32 = 0.12;
    pub const THIGH_RADIUS: f32 = 0.065;
    pub const SHIN_RADIUS: f32 = 0.05;
    /// Trunk segments are lateral capsules: (radius, half width of the segment axis).
    pub const LOWER_SPINE: (f32, f32) = (0.09, 0.07);
    pub const CHEST: (f32, f32) = (0.10, 0.08);
    pub const NECK_RADIUS: f32 = 0.05;
    pub const HEAD_RADIUS: f32 = 0.10;
    pub const COLLAR_RADIUS: f32 = 0.05;
    pub const UPPER_ARM_RADIUS: f32 = 0.045;
    pub const FOREARM_RADIUS: f32 = 0.04;
    /// Foot box: heel behind the ankle, half width, height above the sole.
    pub const HEEL_BEHIND_ANKLE: f32 = 0.06;
    pub const FOOT_HALF_WIDTH: f32 = 0.045;
    pub const FOOT_HEIGHT: f32 = 0.07;
    /// Toe box: length in front of the toe joint, height above the sole.
    pub const TOE_LENGTH: f32 = 0.05;
    pub const TOE_HEIGHT: f32 = 0.03;
}

impl HumanoidDesc {
    /// The humanoid of one subject: shapes from the skeleton's offsets, inertia from the shapes at
    /// [`BODY_DENSITY_KG_M3`], gains from [`pd_gains`]. The root stands with its soles on z = 0.
    pub fn from_skeleton(skel: &Skeleton) -> HumanoidDesc {
        let bodies = (0..NUM_JOINTS)
            .map(|j| {
                let geoms = body_geoms(skel, j);
                let joint = PARENTS[j].map(|_| {
                    let (stiffness, damping) = pd_gains(j);
                    JointGains { stiffness, damping, torque_limit: stiffness * TORQUE_LIMIT_PER_STIFFNESS_RAD, armature: JOINT_ARMATURE_KG_M2 }
                });
                let offset = if j == 0 { Vec3::Z * skel.pelvis_rest_height() } else { skel.offsets[j] };
                BodyDesc { name: JOINT_NAMES[j].to_string(), parent: PARENTS[j], offset, inertial: inertial_of(&geoms), geoms, joint }
            })
            .collect();
        HumanoidDesc { bodies }
    }

    pub fn total_mass_kg(&self) -> f32 {
        self.bodies.iter().map(|b| b.inertial.mass_kg).sum()
    }

    /// Rest position of every body frame in the world (root at its standing position).
    pub fn rest_positions(&self) -> Vec<Vec3> {
        let mut p: Vec<Vec3> = Vec::with_capacity(self.bodies.len());
        for b in &self.bodies {
            let base = b.parent.map_or(Vec3::ZERO, |q| p[q]);
            p.push(base + b.offset);
        }
        p
    }

    /// Local rotation of every body relative to its parent for a pose given as global body
    /// rotations (the root's entry is its global rotation): the PD targets that hold that pose.
    pub fn local_rotations(&self, global: &[Quat]) -> Vec<Quat> {
        self.bodies
            .iter()
            .enumerate()
            .map(|(j, b)| b.parent.map_or(global[j], |p| (global[p].conjugate() * global[j]).normalize()))
            .collect()
    }
}

/// Sum of the shapes' mass properties at the body density.
fn inertial_of(geoms: &[Geom]) -> Inertial {
    use rapier3d::parry::mass_properties::MassProperties;
    let total = geoms.iter().fold(MassProperties::default(), |acc, g| {
        let (at, shape) = g.shape();
        acc + shape.mass_properties(BODY_DENSITY_KG_M3).transform_by(&rapier3d::math::Pose::from_translation(at))
    });
    let m = total.reconstruct_inertia_matrix();
    Inertial {
        mass_kg: total.mass(),
        com: total.local_com,
        inertia: [m.x_axis.x, m.y_axis.y, m.z_axis.z, m.y_axis.x, m.z_axis.x, m.z_axis.y],
    }
}

/// The geoms of body `j` (frame at joint j, rest axes).
fn body_geoms(skel: &Skeleton, j: usize) -> Vec<Geom> {
    use joint::*;
    use neutral_size::*;
    let s = skel.shape.height_m / crate::motion::skeleton::NEUTRAL_HEIGHT_M;
    let o = &skel.offsets;
    let capsule_to = |child: usize, radius: f32| Geom::Capsule { from: Vec3::ZERO, to: o[child], radius: radius * s };
    let lateral = |up_to: Vec3, (radius, half_width): (f32, f32)| {
        let c = up_to * 0.5;
        Geom::Capsule { from: c - Vec3::Y * half_width * s, to: c + Vec3::Y * half_width * s, radius: radius * s }
    };
    match j {
        PELVIS => vec![Geom::Sphere { center: Vec3::ZERO, radius: PELVIS_RADIUS * s }],
        LEFT_HIP | RIGHT_HIP => vec![capsule_to(j + 3, THIGH_RADIUS)],
        LEFT_KNEE | RIGHT_KNEE => vec![capsule_to(j + 3, SHIN_RADIUS)],
        LEFT_ANKLE | RIGHT_ANKLE => {
            let toe = o[j + 3];
            let sole = -skel.ankle_height;
            let heel = -HEEL_BEHIND_ANKLE * s;
            let top = sole + FOOT_HEIGHT * s;
            vec![Geom::Box {
                center: Vec3::new((heel + toe.x) * 0.5, toe.y, (sole + top) * 0.5),
                half_extents: Vec3::new((toe.x - heel) * 0.5, FOOT_HALF_WIDTH * s, (top - sole) * 0.5),
            }]
        }
        LEFT_FOOT | RIGHT_FOOT => {
            let sole = -(skel.ankle_height + o[j].z);
            let (len, height) = (TOE_LENGTH * s, TOE_HEIGHT * s);
            vec![Geom::Box {
                center: Vec3::new(len * 0.5, 0.0, sole + height * 0.5),
                half_extents: Vec3::new(len * 0.5, FOOT_HALF_WIDTH * s, height * 0.5),
            }]
        }
        SPINE1 => vec![lateral(o[SPINE2], LOWER_SPINE)],
        SPINE2 => vec![lateral(o[SPINE3], LOWER_SPINE)],
        SPINE3 => vec![lateral(o[NECK], CHEST)],
        NECK => vec![capsule_to(HEAD, NECK_RADIUS)],
        HEAD => vec![Geom::Sphere { center: Vec3::Z * 0.01 * s, radius: HEAD_RADIUS * s }],
        LEFT_COLLAR | RIGHT_COLLAR => vec![capsule_to(j + 3, COLLAR_RADIUS)],
        LEFT_SHOULDER | RIGHT_SHOULDER => vec![capsule_to(j + 2, UPPER_ARM_RADIUS)],
        LEFT_ELBOW | RIGHT_ELBOW => vec![capsule_to(j + 2, FOREARM_RADIUS)],
        LEFT_WRIST | RIGHT_WRIST => vec![hand_half(skel, j == LEFT_WRIST, false)],
        _ => vec![hand_half(skel, j == LEFT_PALM, true)],
    }
}

/// Half of the skeleton's hand block, split at the palm joint: the wrist-side half (on the wrist
/// body, frame at the wrist) or the finger half (on the palm body, frame at the palm joint).
/// Together they cover exactly `Skeleton::hand_block`, the block P_hand samples.
fn hand_half(skel: &Skeleton, left: bool, fingers: bool) -> Geom {
    let (center, half) = skel.hand_block(left);
    let palm = skel.offsets[if left { joint::LEFT_PALM } else { joint::RIGHT_PALM }];
    let outward = center.y.signum() * half.y * 0.5;
    let (center, frame_origin) = if fingers { (center + Vec3::Y * outward, palm) } else { (center - Vec3::Y * outward, Vec3::ZERO) };
    Geom::Box { center: center - frame_origin, half_extents: Vec3::new(half.x, half.y * 0.5, half.z) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neutral_body_mass_is_human() {
        let h = HumanoidDesc::from_skeleton(&Skeleton::neutral());
        let m = h.total_mass_kg();
        assert!((60.0..80.0).contains(&m), "total mass {m} kg");
        assert_eq!(h.bodies.iter().filter(|b| b.joint.is_some()).count(), 23);
        for b in &h.bodies {
            let i = b.inertial.matrix();
            assert!(b.inertial.mass_kg > 0.05, "{} mass {}", b.name, b.inertial.mass_kg);
            assert!(i.determinant() > 0.0 && i.x_axis.x > 0.0, "{} inertia {:?}", b.name, b.inertial.inertia);
        }
    }

    #[test]
    fn sphere_inertia_matches_closed_form() {
        let r = 0.1;
        let inert = inertial_of(&[Geom::Sphere { center: Vec3::new(0.0, 0.0, 0.3), radius: r }]);
        let m = BODY_DENSITY_KG_M3 * 4.0 / 3.0 * std::f32::consts::PI * r * r * r;
        assert!((inert.mass_kg - m).abs() < 1e-4 * m);
        assert!((inert.com.z - 0.3).abs() < 1e-6);
        assert!((inert.inertia[0] - 0.4 * m * r * r).abs() < 1e-4 * m * r * r, "about the com, not the origin");
        assert!(inert.inertia[3].abs() < 1e-9);
    }

    #[test]
    fn soles_are_flat_on_the_floor_under_the_com() {
        let skel = Skeleton::neutral();
        let h = HumanoidDesc::from_skeleton(&skel);
        let p = h.rest_positions();
        let lowest = |j: usize| match h.bodies[j].geoms[0] {
            Geom::Box { center, half_extents } => p[j].z + center.z - half_extents.z,
            other => panic!("foot {j} is {other:?}"),
        };
        for j in [joint::LEFT_ANKLE, joint::RIGHT_ANKLE, joint::LEFT_FOOT, joint::RIGHT_FOOT] {
            assert!(lowest(j).abs() < 1e-5, "sole of body {j} at {}", lowest(j));
        }
        let com_x: f32 = h.bodies.iter().zip(&p).map(|(b, p)| (p.x + b.inertial.com.x) * b.inertial.mass_kg).sum::<f32>() / h.total_mass_kg();
        let heel = p[joint::LEFT_ANKLE].x - neutral_size::HEEL_BEHIND_ANKLE;
        let toe_tip = p[joint::LEFT_FOOT].x + neutral_size::TOE_LENGTH;
        assert!(heel + 0.03 < com_x && com_x < toe_tip - 0.03, "com x {com_x} over the feet [{heel}, {toe_tip}]");
    }

    #[test]
    fn hand_halves_tile_the_hand_block() {
        let skel = Skeleton::neutral();
        let h = HumanoidDesc::from_skeleton(&skel);
        let (center, half) = skel.hand_block(false);
        let palm = skel.offsets[joint::RIGHT_PALM];
        let (Geom::Box { center: a, half_extents: ha }, Geom::Box { center: b, half_extents: hb }) =
            (h.bodies[joint::RIGHT_WRIST].geoms[0], h.bodies[joint::RIGHT_PALM].geoms[0])
        else {
            panic!("hands are boxes")
        };
        let b = b + palm;
        assert!(((a.y - ha.y).min(b.y - hb.y) - (center.y - half.y)).abs() < 1e-6);
        assert!(((a.y + ha.y).max(b.y + hb.y) - (center.y + half.y)).abs() < 1e-6);
        assert!((ha.y + hb.y - half.y).abs() < 1e-6 && ha.x == half.x && (a.z - center.z).abs() < 1e-7);
    }
}
