//! The 15-object catalogue of DATA.md (OMOMO's object names, sizes and masses chosen by us), each
//! built from boxes and z-axis cylinders. An object comes with its closed triangle mesh (the
//! concatenation of its parts' closed meshes, no boolean union), its collision primitives for the
//! simulator's compound collider, its mass, and grasp hints for the data generator.
//!
//! Rest frame: metres, z up, x the object's front, centred at the mesh's vertex centroid (the object
//! position of the frame vector). An upright object rests on the floor when its centroid is at
//! [`CatalogueObject::rest_height`] above z = 0.

use super::mesh::TriMesh;
use anyhow::{bail, Result};
use glam::{Mat3, Quat, Vec3};

/// The object names, in OMOMO's order.
pub const OBJECT_NAMES: [&str; 15] = [
    "largebox", "smallbox", "plasticbox", "suitcase", "trashcan", "monitor", "largetable",
    "smalltable", "woodchair", "whitechair", "floorlamp", "clothesstand", "tripod", "mop", "vacuum",
];

/// Sides of the polygon approximating a cylinder in meshes (the collider is the exact cylinder).
pub const CYLINDER_SEGMENTS: u32 = 24;

/// The geometric shape of a collision part, in its own frame (centred at the origin).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Axis-aligned box with these half extents (m).
    Cuboid { half_extents: Vec3 },
    /// Cylinder along the local z axis: radius (m) and half height (m).
    Cylinder { radius: f32, half_height: f32 },
}

/// One collision part: a shape placed at `center` with `rotation` in the object's rest frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Primitive {
    pub shape: Shape,
    /// Centre of the shape in the rest frame (m).
    pub center: Vec3,
    /// Rotation of the shape's local frame into the rest frame (identity for most parts).
    pub rotation: Quat,
}

impl Primitive {
    /// Closed mesh of the part in the rest frame (cylinders as [`CYLINDER_SEGMENTS`]-gon prisms).
    pub fn mesh(&self) -> TriMesh {
        let local = match self.shape {
            Shape::Cuboid { half_extents } => TriMesh::cuboid(half_extents),
            Shape::Cylinder { radius, half_height } => TriMesh::cylinder(radius, half_height, CYLINDER_SEGMENTS),
        };
        local.transformed(Mat3::from_quat(self.rotation), self.center)
    }

    /// Exact volume of the shape (m³).
    pub fn volume(&self) -> f32 {
        match self.shape {
            Shape::Cuboid { half_extents: h } => 8.0 * h.x * h.y * h.z,
            Shape::Cylinder { radius, half_height } => std::f32::consts::PI * radius * radius * 2.0 * half_height,
        }
    }
}

/// Where a palm goes on the object: a point on its surface and the outward surface normal there
/// (the palm faces along −normal), both in the rest frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandSite {
    /// m, rest frame.
    pub point: Vec3,
    /// Unit outward normal, rest frame.
    pub normal: Vec3,
}

/// One way to hold the object: where the person stands and where each hand goes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grip {
    /// Horizontal unit vector (rest frame) from the object's centroid toward the person, who faces
    /// along −approach; "left" and "right" are the person's.
    pub approach: Vec3,
    /// Left palm site, `None` when the left hand stays free.
    pub left: Option<HandSite>,
    /// Right palm site, `None` when the right hand stays free.
    pub right: Option<HandSite>,
}

/// How an object is handled in the synthetic interactions of DATA.md.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Handling {
    /// Squeezed between two palms on opposite sides and lifted.
    TwoHandLift,
    /// Held by one hand at a handle or pole and carried.
    OneHandCarry,
    /// Pushed or pulled along the floor with both palms on one side (it may also be lifted).
    PushPull,
}

/// Grasp hints for the data generator.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspHint {
    pub handling: Handling,
    /// Range of palm heights above the floor (m) suitable for hands while the object rests.
    pub height_range_m: (f32, f32),
    /// The ways to hold it; every site lies on the object's surface.
    pub grips: Vec<Grip>,
}

/// One catalogue object. Its origin is the vertex centroid (the frame vector's object position),
/// which is not its centre of mass: give the parts a uniform [`CatalogueObject::density_kg_m3`] and
/// let the physics engine derive mass properties from them.
#[derive(Clone, Debug, PartialEq)]
pub struct CatalogueObject {
    pub name: &'static str,
    /// Closed mesh, rest frame centred at the vertex centroid (m).
    pub mesh: TriMesh,
    /// Total mass (kg).
    pub mass_kg: f32,
    /// Collision parts in the rest frame; they touch but do not overlap (the tripod's leg ends
    /// overlap the hub by a few millimetres).
    pub parts: Vec<Primitive>,
    pub grasp: GraspHint,
}

impl CatalogueObject {
    /// Height of the centroid above the floor when the object stands upright on it (m).
    pub fn rest_height(&self) -> f32 {
        -self.mesh.aabb().0.z
    }

    /// Extent of the mesh along x, y, z (m).
    pub fn size_m(&self) -> Vec3 {
        let (lo, hi) = self.mesh.aabb();
        hi - lo
    }

    /// Sum of the parts' exact volumes (m³).
    pub fn parts_volume(&self) -> f32 {
        self.parts.iter().map(Primitive::volume).sum()
    }

    /// Uniform density (kg/m³) that gives the parts the object's mass.
    pub fn density_kg_m3(&self) -> f32 {
        self.mass_kg / self.parts_volume()
    }
}

/// The catalogue object called `name` (one of [`OBJECT_NAMES`]).
pub fn object(name: &str) -> Result<CatalogueObject> {
    let Some(spec) = spec(name) else {
        bail!("unknown object `{name}`; the catalogue has: {}", OBJECT_NAMES.join(", "))
    };
    Ok(spec.build())
}

/// Every catalogue object, in [`OBJECT_NAMES`] order.
pub fn all_objects() -> Vec<CatalogueObject> {
    OBJECT_NAMES.iter().filter_map(|n| spec(n)).map(Spec::build).collect()
}

/// An object as designed: parts and grasp sites in a build frame with the floor at z = 0.
struct Spec {
    name: &'static str,
    mass_kg: f32,
    parts: Vec<Primitive>,
    handling: Handling,
    height_range_m: (f32, f32),
    grips: Vec<Grip>,
}

impl Spec {
    /// Concatenates the part meshes and moves everything so the vertex centroid is the origin.
    fn build(self) -> CatalogueObject {
        let mut mesh = TriMesh::default();
        for p in &self.parts {
            mesh.append(&p.mesh());
        }
        let c = mesh.centroid();
        let shift_site = |s: HandSite| HandSite { point: s.point - c, normal: s.normal };
        let grips = self.grips.iter()
            .map(|g| Grip { approach: g.approach, left: g.left.map(shift_site), right: g.right.map(shift_site) })
            .collect();
        CatalogueObject {
            name: self.name,
            mesh: mesh.translated(-c),
            mass_kg: self.mass_kg,
            parts: self.parts.iter().map(|p| Primitive { center: p.center - c, ..*p }).collect(),
            grasp: GraspHint { handling: self.handling, height_range_m: self.height_range_m, grips },
        }
    }
}

/// Axis-aligned box from its min and max corners (m, build frame).
fn cuboid(lo: [f32; 3], hi: [f32; 3]) -> Primitive {
    let (lo, hi) = (Vec3::from_array(lo), Vec3::from_array(hi));
    Primitive { shape: Shape::Cuboid { half_extents: (hi - lo) * 0.5 }, center: (lo + hi) * 0.5, rotation: Quat::IDENTITY }
}

/// Vertical cylinder with its axis at (x, y), spanning z0..z1 (m, build frame).
fn column(x: f32, y: f32, radius: f32, z0: f32, z1: f32) -> Primitive {
    Primitive {
        shape: Shape::Cylinder { radius, half_height: 0.5 * (z1 - z0) },
        center: Vec3::new(x, y, 0.5 * (z0 + z1)),
        rotation: Quat::IDENTITY,
    }
}

/// Cylinder of `radius` whose axis runs from `a` to `b` (m, build frame).
fn rod(a: Vec3, b: Vec3, radius: f32) -> Primitive {
    let axis = b - a;
    Primitive {
        shape: Shape::Cylinder { radius, half_height: 0.5 * axis.length() },
        center: (a + b) * 0.5,
        rotation: Quat::from_rotation_arc(Vec3::Z, axis.normalize()),
    }
}

/// The four horizontal approach directions of the rest frame.
const APPROACHES: [Vec3; 4] = [Vec3::NEG_X, Vec3::X, Vec3::NEG_Y, Vec3::Y];

/// The person's left-hand direction when standing on the `approach` side facing the object.
fn left_of(approach: Vec3) -> Vec3 {
    Vec3::Z.cross(-approach)
}

/// Two-palm squeeze grips on the vertical sides of a box (half sizes `hx`, `hy`) or, with
/// `hx = hy = r`, of a vertical cylinder, centred on the axis (cx, cy), palms at height `z`.
fn squeeze_grips(cx: f32, cy: f32, hx: f32, hy: f32, z: f32) -> Vec<Grip> {
    APPROACHES.iter().map(|&approach| {
        let l = left_of(approach);
        let reach = l.x.abs() * hx + l.y.abs() * hy;
        let site = |dir: Vec3| HandSite { point: Vec3::new(cx, cy, z) + dir * reach, normal: dir };
        Grip { approach, left: Some(site(l)), right: Some(site(-l)) }
    }).collect()
}

/// Push/pull grips: both palms on the face toward the person, `spread` (m) either side of the
/// face centre, for a box-like footprint of half sizes `hx`, `hy` around `center` (palm height in
/// `center.z`), one grip per approach in `approaches`.
fn push_grips(center: Vec3, hx: f32, hy: f32, spread: f32, approaches: &[Vec3]) -> Vec<Grip> {
    approaches.iter().map(|&approach| {
        let l = left_of(approach);
        let face = center + approach * (approach.x.abs() * hx + approach.y.abs() * hy);
        let site = |side: f32| HandSite { point: face + l * side * spread, normal: approach };
        Grip { approach, left: Some(site(1.0)), right: Some(site(-1.0)) }
    }).collect()
}

/// One-hand grips on a handle: the palm on the handle's side toward the person (`surface` gives the
/// site on the handle for a given approach); one grip per hand and approach.
fn one_hand_grips(surface: impl Fn(Vec3) -> HandSite) -> Vec<Grip> {
    APPROACHES.iter().flat_map(|&approach| {
        let s = surface(approach);
        [Grip { approach, left: None, right: Some(s) }, Grip { approach, left: Some(s), right: None }]
    }).collect()
}

/// Site on a vertical pole of `radius` at (x, y), height `z`, on the person's side.
fn pole_site(x: f32, y: f32, radius: f32, z: f32) -> impl Fn(Vec3) -> HandSite {
    move |approach| HandSite { point: Vec3::new(x, y, z) + approach * radius, normal: approach }
}

/// Site on top of a horizontal handle bar whose top face is at height `z` above (x, y).
fn top_site(x: f32, y: f32, z: f32) -> impl Fn(Vec3) -> HandSite {
    move |_| HandSite { point: Vec3::new(x, y, z), normal: Vec3::Z }
}

/// Four vertical legs of `size` × `size` cross-section under corners inset to (±ix, ±iy), z 0..h.
fn legs(ix: f32, iy: f32, size: f32, h: f32) -> Vec<Primitive> {
    let s = size * 0.5;
    [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)]
        .iter()
        .map(|&(sx, sy)| cuboid([sx * ix - s, sy * iy - s, 0.0], [sx * ix + s, sy * iy + s, h]))
        .collect()
}

/// An open crate: a bottom and four walls of `wall` thickness, outer size `sx` × `sy` × `sz`.
fn open_crate(sx: f32, sy: f32, sz: f32, wall: f32) -> Vec<Primitive> {
    let (hx, hy) = (sx * 0.5, sy * 0.5);
    vec![
        cuboid([-hx, -hy, 0.0], [hx, hy, wall]),
        cuboid([hx - wall, -hy, wall], [hx, hy, sz]),
        cuboid([-hx, -hy, wall], [-hx + wall, hy, sz]),
        cuboid([-hx + wall, hy - wall, wall], [hx - wall, hy, sz]),
        cuboid([-hx + wall, -hy, wall], [hx - wall, -hy + wall, sz]),
    ]
}

/// A solid box of outer size `s` (m) standing on the floor, lifted with two hands.
fn solid_box(name: &'static str, s: [f32; 3], mass_kg: f32) -> Spec {
    let (hx, hy, h) = (s[0] * 0.5, s[1] * 0.5, s[2]);
    Spec {
        name, mass_kg,
        parts: vec![cuboid([-hx, -hy, 0.0], [hx, hy, h])],
        handling: Handling::TwoHandLift,
        height_range_m: (0.25 * h, 0.75 * h),
        grips: squeeze_grips(0.0, 0.0, hx, hy, 0.5 * h),
    }
}

fn spec(name: &str) -> Option<Spec> {
    Some(match name {
        "largebox" => solid_box("largebox", [0.60, 0.45, 0.45], 5.0),
        "smallbox" => solid_box("smallbox", [0.30, 0.25, 0.25], 2.0),
        "plasticbox" => Spec {
            name: "plasticbox", mass_kg: 3.0,
            parts: open_crate(0.55, 0.40, 0.30, 0.015),
            handling: Handling::TwoHandLift,
            height_range_m: (0.15, 0.28),
            grips: squeeze_grips(0.0, 0.0, 0.275, 0.20, 0.25),
        },
        "suitcase" => Spec {
            name: "suitcase", mass_kg: 7.0,
            parts: vec![
                cuboid([-0.125, -0.225, 0.0], [0.125, 0.225, 0.60]),
                cuboid([-0.01, -0.09, 0.60], [0.01, -0.07, 0.66]),
                cuboid([-0.01, 0.07, 0.60], [0.01, 0.09, 0.66]),
                cuboid([-0.015, -0.10, 0.66], [0.015, 0.10, 0.685]),
            ],
            handling: Handling::OneHandCarry,
            height_range_m: (0.66, 0.685),
            grips: one_hand_grips(top_site(0.0, 0.0, 0.685)),
        },
        "trashcan" => Spec {
            name: "trashcan", mass_kg: 3.0,
            parts: vec![column(0.0, 0.0, 0.17, 0.0, 0.50)],
            handling: Handling::TwoHandLift,
            height_range_m: (0.25, 0.45),
            grips: squeeze_grips(0.0, 0.0, 0.17, 0.17, 0.40),
        },
        "monitor" => Spec {
            name: "monitor", mass_kg: 5.0,
            parts: vec![
                cuboid([-0.11, -0.125, 0.0], [0.11, 0.125, 0.02]),
                cuboid([-0.05, -0.03, 0.02], [-0.01, 0.03, 0.20]),
                cuboid([-0.035, -0.31, 0.20], [0.015, 0.31, 0.58]),
            ],
            handling: Handling::TwoHandLift,
            height_range_m: (0.25, 0.55),
            grips: squeeze_grips(-0.01, 0.0, 0.025, 0.31, 0.39),
        },
        "largetable" => Spec {
            name: "largetable", mass_kg: 20.0,
            parts: [vec![cuboid([-0.60, -0.40, 0.71], [0.60, 0.40, 0.75])], legs(0.54, 0.34, 0.06, 0.71)].concat(),
            handling: Handling::PushPull,
            height_range_m: (0.71, 0.75),
            grips: push_grips(Vec3::new(0.0, 0.0, 0.73), 0.60, 0.40, 0.20, &APPROACHES),
        },
        "smalltable" => Spec {
            name: "smalltable", mass_kg: 6.0,
            parts: [vec![cuboid([-0.30, -0.225, 0.47], [0.30, 0.225, 0.50])], legs(0.27, 0.195, 0.04, 0.47)].concat(),
            handling: Handling::TwoHandLift,
            height_range_m: (0.47, 0.50),
            grips: squeeze_grips(0.0, 0.0, 0.30, 0.225, 0.485),
        },
        "woodchair" => Spec {
            name: "woodchair", mass_kg: 6.0,
            parts: vec![
                cuboid([-0.185, -0.225, 0.42], [0.225, 0.225, 0.46]),
                cuboid([0.185, -0.225, 0.0], [0.225, -0.185, 0.42]),
                cuboid([0.185, 0.185, 0.0], [0.225, 0.225, 0.42]),
                cuboid([-0.225, -0.225, 0.0], [-0.185, -0.185, 0.90]),
                cuboid([-0.225, 0.185, 0.0], [-0.185, 0.225, 0.90]),
                cuboid([-0.225, -0.185, 0.60], [-0.195, 0.185, 0.85]),
            ],
            handling: Handling::PushPull,
            height_range_m: (0.42, 0.90),
            // Lift by the seat sides, or push from behind with the palms on the backrest.
            grips: [squeeze_grips(0.02, 0.0, 0.205, 0.225, 0.44), push_grips(Vec3::new(0.0, 0.0, 0.80), 0.225, 0.225, 0.15, &[Vec3::NEG_X])].concat(),
        },
        "whitechair" => Spec {
            name: "whitechair", mass_kg: 3.0,
            parts: vec![
                cuboid([-0.23, -0.23, 0.42], [0.23, 0.23, 0.46]),
                column(0.20, 0.20, 0.02, 0.0, 0.42),
                column(0.20, -0.20, 0.02, 0.0, 0.42),
                column(-0.20, 0.20, 0.02, 0.0, 0.42),
                column(-0.20, -0.20, 0.02, 0.0, 0.42),
                cuboid([-0.23, -0.23, 0.46], [-0.20, 0.23, 0.88]),
            ],
            handling: Handling::PushPull,
            height_range_m: (0.42, 0.88),
            grips: [squeeze_grips(0.0, 0.0, 0.23, 0.23, 0.44), push_grips(Vec3::new(0.0, 0.0, 0.80), 0.23, 0.23, 0.15, &[Vec3::NEG_X])].concat(),
        },
        "floorlamp" => Spec {
            name: "floorlamp", mass_kg: 5.0,
            parts: vec![
                column(0.0, 0.0, 0.15, 0.0, 0.03),
                column(0.0, 0.0, 0.012, 0.03, 1.50),
                column(0.0, 0.0, 0.20, 1.50, 1.75),
            ],
            handling: Handling::OneHandCarry,
            height_range_m: (0.8, 1.3),
            grips: one_hand_grips(pole_site(0.0, 0.0, 0.012, 1.0)),
        },
        "clothesstand" => Spec {
            name: "clothesstand", mass_kg: 4.0,
            parts: vec![
                column(0.0, 0.0, 0.22, 0.0, 0.03),
                column(0.0, 0.0, 0.02, 0.03, 1.75),
                cuboid([0.02, -0.01, 1.62], [0.16, 0.01, 1.65]),
                cuboid([-0.16, -0.01, 1.62], [-0.02, 0.01, 1.65]),
                cuboid([-0.01, 0.02, 1.62], [0.01, 0.16, 1.65]),
                cuboid([-0.01, -0.16, 1.62], [0.01, -0.02, 1.65]),
            ],
            handling: Handling::OneHandCarry,
            height_range_m: (0.9, 1.4),
            grips: one_hand_grips(pole_site(0.0, 0.0, 0.02, 1.2)),
        },
        "tripod" => Spec {
            name: "tripod", mass_kg: 3.0,
            parts: [
                vec![column(0.0, 0.0, 0.04, 1.20, 1.28), cuboid([-0.05, -0.05, 1.28], [0.05, 0.05, 1.36])],
                (0..3).map(|k| {
                    let dir = Quat::from_rotation_z(std::f32::consts::TAU * k as f32 / 3.0) * Vec3::X;
                    rod(dir * 0.45, dir * 0.03 + Vec3::Z * 1.20, 0.012)
                }).collect(),
            ].concat(),
            handling: Handling::OneHandCarry,
            height_range_m: (1.0, 1.28),
            grips: one_hand_grips(pole_site(0.0, 0.0, 0.04, 1.24)),
        },
        "mop" => Spec {
            name: "mop", mass_kg: 1.2,
            parts: vec![cuboid([-0.16, -0.06, 0.0], [0.16, 0.06, 0.03]), column(0.0, 0.0, 0.012, 0.03, 1.30)],
            handling: Handling::OneHandCarry,
            height_range_m: (0.8, 1.25),
            grips: one_hand_grips(pole_site(0.0, 0.0, 0.012, 1.0)),
        },
        "vacuum" => Spec {
            name: "vacuum", mass_kg: 4.5,
            parts: vec![
                cuboid([-0.10, -0.15, 0.0], [0.15, 0.15, 0.07]),
                cuboid([-0.10, -0.11, 0.07], [0.08, 0.11, 0.52]),
                column(-0.01, 0.0, 0.015, 0.52, 1.05),
                cuboid([-0.035, -0.07, 1.05], [0.015, 0.07, 1.08]),
            ],
            handling: Handling::OneHandCarry,
            height_range_m: (1.05, 1.08),
            grips: one_hand_grips(top_site(-0.01, 0.0, 1.08)),
        },
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_name_lists_the_catalogue() {
        let err = object("sofa").expect_err("not in the catalogue").to_string();
        assert!(err.contains("sofa") && err.contains("largebox") && err.contains("vacuum"), "{err}");
    }

    #[test]
    fn catalogue_is_complete_and_in_order() {
        let all = all_objects();
        assert_eq!(all.len(), OBJECT_NAMES.len());
        for (o, n) in all.iter().zip(OBJECT_NAMES) {
            assert_eq!(o.name, n);
        }
    }

    #[test]
    fn parts_are_closed_and_mesh_volume_matches_parts() {
        for o in all_objects() {
            for (i, p) in o.parts.iter().enumerate() {
                let m = p.mesh();
                assert!(m.is_closed(), "{} part {i}", o.name);
                // Meshes of cylinders are inscribed polygons: a little smaller than the exact shape.
                let ratio = m.volume() / p.volume();
                assert!((0.985..=1.0 + 1e-4).contains(&ratio), "{} part {i}: volume ratio {ratio}", o.name);
            }
            assert!(o.mesh.centroid().length() < 1e-5, "{} centred", o.name);
        }
    }

    #[test]
    fn tripod_legs_reach_the_floor_and_the_hub() {
        let t = object("tripod").expect("tripod");
        let floor = -t.rest_height();
        for leg in &t.parts[2..] {
            let Shape::Cylinder { half_height, .. } = leg.shape else { panic!("legs are cylinders") };
            let bottom = leg.center - leg.rotation * Vec3::Z * half_height;
            let top = leg.center + leg.rotation * Vec3::Z * half_height;
            assert!((bottom.z - floor).abs() < 0.01, "bottom at {}", bottom.z - floor);
            assert!((top.z - bottom.z - 1.20).abs() < 1e-4, "legs span 1.2 m of height");
        }
    }

    #[test]
    fn grip_sites_lie_on_the_surface_and_hands_are_on_the_right_side() {
        for o in all_objects() {
            assert!(!o.grasp.grips.is_empty(), "{}", o.name);
            let surface = crate::geometry::query::MeshQuery::new(&o.mesh);
            for g in &o.grasp.grips {
                for site in [g.left, g.right].into_iter().flatten() {
                    let d = surface.distance(site.point);
                    assert!(d < 1e-4, "{} site {} is {d} m off the surface", o.name, site.point);
                    // Just outside along the normal is outside the object.
                    assert!(surface.signed_distance(site.point + site.normal * 0.005) > 0.0, "{} normal points out", o.name);
                    let h = site.point.z + o.rest_height();
                    let (z0, z1) = o.grasp.height_range_m;
                    assert!(h >= z0 - 1e-4 && h <= z1 + 1e-4, "{} site height {h} outside {z0}..{z1}", o.name);
                }
                if let (Some(l), Some(r)) = (g.left, g.right) {
                    // Facing the object (along -approach), the left palm is further to the left.
                    assert!((l.point - r.point).dot(left_of(g.approach)) > 0.0, "{}", o.name);
                }
            }
        }
    }
}
