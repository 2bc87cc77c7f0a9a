//! One environment: a floor, the PD humanoid and optionally one object, in a rapier world at 120 Hz.
//!
//! Collision groups: humanoid (group 1) touches floor (2) and object (3) but never itself; the
//! object touches floor and humanoid. Friction 1.0 everywhere. A reset rebuilds the rapier world
//! from the description and places every body in the given state, so an episode never depends on
//! the history of the world it runs in (contact caches, warm starts): that keeps seeded runs
//! bit-identical whatever happened before.

use super::humanoid::{BodyDesc, Geom, HumanoidDesc};
use super::mjcf::{FRICTION, TIMESTEP_S};
use super::obs::{Contacts, CONTACT_LABEL_BODIES};
use super::pd::{self, PdMode};
use super::termination::state_is_finite;
use crate::geometry::mesh::TriMesh;
use crate::geometry::objects::{CatalogueObject, Primitive, Shape};
use crate::motion::kinematics::{BodyState, SimState};
use crate::motion::skeleton::NUM_JOINTS;
use anyhow::{ensure, Result};
use glam::{Quat, Vec3};
use rapier3d::parry::mass_properties::MassProperties;
use rapier3d::prelude::*;
use std::sync::Arc;

/// Standard gravity (m/s²), along −z.
pub const GRAVITY_M_S2: f32 = 9.81;
/// A body faster than this (m/s) means the simulation exploded.
pub const MAX_LINEAR_SPEED_M_S: f32 = 100.0;
/// A body spinning faster than this (rad/s) means the simulation exploded.
pub const MAX_ANGULAR_SPEED_RAD_S: f32 = 1000.0;
/// A body farther than this from the origin (m) means the simulation exploded.
pub const MAX_DISTANCE_M: f32 = 1000.0;

/// Collider tags (`user_data`); humanoid colliders carry their body index 0..24.
const FLOOR_TAG: u128 = 100;
const OBJECT_TAG: u128 = 101;
/// Colliders of the bystander humanoids of [`World::with_bystanders`]: no contact label.
const BYSTANDER_TAG: u128 = 102;
/// How far apart (m, along y) a world's bystanders stand from its humanoid and from each other.
const BYSTANDER_SPACING_M: f32 = 5.0;
const HUMAN: Group = Group::GROUP_1;
const FLOOR: Group = Group::GROUP_2;
const OBJECT: Group = Group::GROUP_3;

/// A rigid object as the simulator sees it: a compound of primitives (in the object's rest frame,
/// centred at its mesh's vertex centroid) and its total mass.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectDesc {
    pub parts: Vec<Primitive>,
    pub mass_kg: f32,
}

impl From<&CatalogueObject> for ObjectDesc {
    fn from(o: &CatalogueObject) -> ObjectDesc {
        ObjectDesc { parts: o.parts.clone(), mass_kg: o.mass_kg }
    }
}

impl ObjectDesc {
    /// One box over the axis-aligned bounds of `mesh` (rest frame) with `mass_kg`: the collision
    /// model of a mesh that is not in the catalogue (no hand-made parts for it).
    pub fn bounding_box(mesh: &TriMesh, mass_kg: f32) -> ObjectDesc {
        let (lo, hi) = mesh.aabb();
        let part = Primitive { shape: Shape::Cuboid { half_extents: (hi - lo) * 0.5 }, center: (lo + hi) * 0.5, rotation: Quat::IDENTITY };
        ObjectDesc { parts: vec![part], mass_kg }
    }

    /// Every part as a parry shape placed in the rest frame.
    pub fn parts_shapes(&self) -> Result<Vec<(Pose, SharedShape)>> {
        ensure!(!self.parts.is_empty(), "object has no primitives to collide with");
        ensure!(self.mass_kg.is_finite() && self.mass_kg > 0.0, "object mass {} kg must be positive", self.mass_kg);
        Ok(self
            .parts
            .iter()
            .map(|p| {
                let (shape, turn) = match p.shape {
                    Shape::Cuboid { half_extents: h } => (SharedShape::cuboid(h.x, h.y, h.z), Quat::IDENTITY),
                    // parry's cylinders run along y: turn y onto the part's z.
                    Shape::Cylinder { radius, half_height } => {
                        (SharedShape::cylinder(half_height, radius), Quat::from_rotation_x(std::f32::consts::FRAC_PI_2))
                    }
                };
                (Pose::from_parts(p.center, p.rotation * turn), shape)
            })
            .collect())
    }

    fn compound(&self) -> Result<SharedShape> {
        Ok(SharedShape::compound(self.parts_shapes()?))
    }

    /// Bounding box of the collision parts in the rest frame: minimum and maximum corner (m).
    pub fn aabb(&self) -> Result<(Vec3, Vec3)> {
        let b = self.compound()?.compute_local_aabb();
        Ok((b.mins, b.maxs))
    }
}

/// Result of one physics step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepOutcome {
    Ok,
    /// A body became non-finite, too fast or too far: the episode must end (reset the world).
    Exploded,
}

/// One environment.
pub struct World {
    humanoid: Arc<HumanoidDesc>,
    object: Option<Arc<ObjectDesc>>,
    pd: PdMode,
    physics: PhysicsWorld,
    bodies: Vec<RigidBodyHandle>,
    /// The joint of body j that carries its PD target (None for the root).
    joints: Vec<Option<ImpulseJointHandle>>,
    object_body: Option<RigidBodyHandle>,
    floor_collider: ColliderHandle,
    object_collider: Option<ColliderHandle>,
    /// Local PD target of body j relative to its parent (index 0 unused).
    targets: Vec<Quat>,
    /// Extra humanoids standing in the same rapier world (see [`World::with_bystanders`]).
    bystanders: usize,
}

impl World {
    /// A world with the humanoid standing in its rest pose and the object (if any) resting on the
    /// floor 1 m in front of it.
    pub fn new(humanoid: Arc<HumanoidDesc>, object: Option<Arc<ObjectDesc>>, pd: PdMode) -> Result<World> {
        World::with_bystanders(humanoid, object, pd, 0)
    }

    /// [`World::new`] plus `bystanders` more copies of the humanoid in the same rapier world,
    /// standing under PD in their rest pose 5 m apart, touching only the floor. They measure what
    /// one world solving several humanoids together costs per humanoid (`bench physics
    /// --humanoids-per-world`): rapier's solver gives its 4-lane joint path only to joint colours
    /// of at least 64 joints, which one humanoid's 46 never fill.
    pub fn with_bystanders(humanoid: Arc<HumanoidDesc>, object: Option<Arc<ObjectDesc>>, pd: PdMode, bystanders: usize) -> Result<World> {
        ensure!(humanoid.bodies.len() == NUM_JOINTS, "humanoid has {} bodies, expected {NUM_JOINTS}", humanoid.bodies.len());
        let mut w = World {
            targets: vec![Quat::IDENTITY; NUM_JOINTS],
            humanoid,
            object,
            pd,
            physics: PhysicsWorld::new(),
            bodies: Vec::new(),
            joints: Vec::new(),
            object_body: None,
            floor_collider: ColliderHandle::invalid(),
            object_collider: None,
            bystanders,
        };
        let rest = w.rest_state()?;
        w.reset(&rest)?;
        Ok(w)
    }

    pub fn humanoid(&self) -> &HumanoidDesc {
        &self.humanoid
    }

    pub fn has_object(&self) -> bool {
        self.object.is_some()
    }

    /// The humanoid standing at rest (root above the origin) with zero velocities and the object
    /// resting on the floor at x = 1 m.
    pub fn rest_state(&self) -> Result<SimState> {
        let p = self.humanoid.rest_positions();
        let bodies = std::array::from_fn(|j| BodyState { pos: p[j], ..BodyState::REST });
        let object_z = match &self.object {
            Some(o) => -o.aabb()?.0.z,
            None => 0.0,
        };
        let object = BodyState { pos: Vec3::new(1.0, 0.0, object_z), ..BodyState::REST };
        Ok(SimState { bodies, object, contact: [0.0; 4] })
    }

    /// Rebuilds the rapier world and places every body in `state` (poses, velocities at the body
    /// frame origins). PD targets are set to hold the state's pose.
    pub fn reset(&mut self, state: &SimState) -> Result<()> {
        ensure!(state_is_finite(state), "reference state holds non-finite numbers");
        self.build()?;
        for (j, b) in state.bodies.iter().enumerate() {
            place(&mut self.physics.bodies[self.bodies[j]], b);
        }
        if let Some(h) = self.object_body {
            place(&mut self.physics.bodies[h], &state.object);
        }
        let global: Vec<Quat> = state.bodies.iter().map(|b| b.rot).collect();
        let local = self.humanoid.local_rotations(&global);
        self.set_pd_targets(&local);
        Ok(())
    }

    /// Sets the PD target of every joint: `local[j]` is body j's rotation relative to its parent
    /// (`local[0]` is ignored: the root is free).
    pub fn set_pd_targets(&mut self, local: &[Quat]) {
        assert_eq!(local.len(), NUM_JOINTS, "one PD target per body");
        for j in 1..NUM_JOINTS {
            self.targets[j] = local[j].normalize();
            if let (PdMode::SoftLock | PdMode::Motor, Some(h)) = (self.pd, self.joints[j]) {
                let anchor = self.humanoid.bodies[j].offset;
                if let Some(joint) = self.physics.impulse_joints.get_mut(h, false) {
                    joint.data.set_local_frame1(pd::target_frame(anchor, self.targets[j]));
                }
            }
        }
    }

    /// Advances one 120 Hz physics step (several sub-steps for explicit PD).
    pub fn step(&mut self) -> StepOutcome {
        for _ in 0..self.pd.substeps() {
            if let PdMode::ExplicitTorque { .. } = self.pd {
                self.apply_explicit_torques();
            }
            self.physics.step();
        }
        if self.exploded() {
            StepOutcome::Exploded
        } else {
            StepOutcome::Ok
        }
    }

    /// Current state of every body and the contact labels.
    pub fn state(&self) -> SimState {
        let bodies = std::array::from_fn(|j| read_body(&self.physics.bodies[self.bodies[j]]));
        let object = self.object_body.map_or(BodyState::REST, |h| read_body(&self.physics.bodies[h]));
        SimState { bodies, object, contact: self.contacts().labels() }
    }

    /// Root (pelvis) height above the floor (m).
    pub fn root_height(&self) -> f32 {
        self.physics.bodies[self.bodies[0]].translation().z
    }

    /// Which bodies touch the object and the floor, whether the object touches the floor, and
    /// the hands' normal forces on the object, from the narrow phase's contact pairs of the last
    /// step.
    pub fn contacts(&self) -> Contacts {
        let floor = self.touching(self.floor_collider);
        let object = self.object_collider.map_or(Touching::default(), |o| self.touching(o));
        Contacts { object: object.bodies, floor: floor.bodies, object_floor: floor.other_prop, hand_force_n: object.hand_force_n }
    }

    /// One pass over collider `with`'s contact pairs: the humanoid bodies in active contact with
    /// it, whether the object or the floor (whichever `with` is not) touches it, and the normal
    /// force (N) of each hand label's bodies on it in the last sub-step (the contact impulses
    /// rapier solved there over the sub-step's length).
    fn touching(&self, with: ColliderHandle) -> Touching {
        let mut t = Touching::default();
        for pair in self.physics.narrow_phase.contact_pairs_with(with) {
            let other = if pair.collider1 == with { pair.collider2 } else { pair.collider1 };
            let tag = self.physics.colliders.get(other).map(|c| c.user_data);
            if let Some(hand) = tag.and_then(|j| CONTACT_LABEL_BODIES[..2].iter().position(|bodies| bodies.iter().any(|&b| b as u128 == j))) {
                t.hand_force_n[hand] += pair.total_impulse_magnitude() / self.physics.integration_parameters.dt;
            }
            if !pair.has_any_active_contact() {
                continue;
            }
            match tag {
                Some(j) if j < NUM_JOINTS as u128 => t.bodies |= 1 << j,
                Some(FLOOR_TAG | OBJECT_TAG) => t.other_prop = true,
                _ => {}
            }
        }
        t
    }

    fn build(&mut self) -> Result<()> {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vec3::new(0.0, 0.0, -GRAVITY_M_S2);
        physics.integration_parameters.dt = TIMESTEP_S / self.pd.substeps() as f32;
        let floor = physics.insert_body(RigidBodyBuilder::fixed().translation(Vec3::new(0.0, 0.0, -1.0)));
        let floor_collider = physics.insert_collider(
            ColliderBuilder::cuboid(100.0, 100.0, 1.0)
                .friction(FRICTION)
                .collision_groups(InteractionGroups::new(FLOOR, HUMAN | OBJECT, InteractionTestMode::And))
                .user_data(FLOOR_TAG),
            Some(floor),
        );
        let (bodies, joints) = insert_humanoid(&mut physics, &self.humanoid, self.pd, false);
        let rest = self.humanoid.rest_positions();
        for k in 1..=self.bystanders {
            let (bystander, _) = insert_humanoid(&mut physics, &self.humanoid, self.pd, true);
            let offset = Vec3::new(0.0, BYSTANDER_SPACING_M * k as f32, 0.0);
            for (h, p) in bystander.iter().zip(&rest) {
                physics.bodies[*h].set_translation(*p + offset, false);
            }
        }
        let (object_body, object_collider) = match &self.object {
            Some(o) => {
                let h = physics.insert_body(RigidBodyBuilder::dynamic().can_sleep(false));
                let c = physics.insert_collider(
                    ColliderBuilder::new(o.compound()?)
                        .mass(o.mass_kg)
                        .friction(FRICTION)
                        .collision_groups(InteractionGroups::new(OBJECT, HUMAN | FLOOR, InteractionTestMode::And))
                        .user_data(OBJECT_TAG),
                    Some(h),
                );
                (Some(h), Some(c))
            }
            None => (None, None),
        };
        // Mass properties are otherwise only computed on the first step; reset needs the centres
        // of mass now to convert origin velocities to rapier's centre-of-mass velocities.
        for h in bodies.iter().chain(object_body.iter()) {
            let colliders = &physics.colliders;
            physics.bodies[*h].recompute_mass_properties_from_colliders(colliders);
        }
        *self = World {
            physics,
            bodies,
            joints,
            object_body,
            floor_collider,
            object_collider,
            humanoid: self.humanoid.clone(),
            object: self.object.clone(),
            pd: self.pd,
            targets: std::mem::take(&mut self.targets),
            bystanders: self.bystanders,
        };
        Ok(())
    }

    fn apply_explicit_torques(&mut self) {
        for body in self.bodies.iter() {
            self.physics.bodies[*body].reset_torques(false);
        }
        for j in 1..NUM_JOINTS {
            let (Some(p), Some(gains)) = (self.humanoid.bodies[j].parent, self.humanoid.bodies[j].joint) else { continue };
            let (parent, child) = (&self.physics.bodies[self.bodies[p]], &self.physics.bodies[self.bodies[j]]);
            let tau = pd::explicit_torque(&gains, *parent.rotation(), *child.rotation(), parent.angvel(), child.angvel(), self.targets[j]);
            self.physics.bodies[self.bodies[j]].add_torque(tau, false);
            self.physics.bodies[self.bodies[p]].add_torque(-tau, false);
        }
    }

    fn exploded(&self) -> bool {
        let bad = |b: &RigidBody| {
            let p = b.translation();
            !(p.is_finite() && b.rotation().is_finite() && b.linvel().is_finite() && b.angvel().is_finite())
                || p.length() > MAX_DISTANCE_M
                || b.linvel().length() > MAX_LINEAR_SPEED_M_S
                || b.angvel().length() > MAX_ANGULAR_SPEED_RAD_S
        };
        self.bodies.iter().chain(self.object_body.iter()).any(|h| bad(&self.physics.bodies[*h]))
    }
}

/// What one collider's contact pairs show (see `World::touching`).
#[derive(Default)]
struct Touching {
    bodies: u32,
    other_prop: bool,
    hand_force_n: [f32; 2],
}

/// Inserts the humanoid's bodies (at the origin), their colliders and the PD joints; returns the
/// body handles and each body's joint that carries its PD target (None for the root). A
/// bystander's colliders touch only the floor and carry no contact label.
fn insert_humanoid(physics: &mut PhysicsWorld, humanoid: &HumanoidDesc, pd: PdMode, bystander: bool) -> (Vec<RigidBodyHandle>, Vec<Option<ImpulseJointHandle>>) {
    let mut bodies = Vec::with_capacity(NUM_JOINTS);
    let mut joints = Vec::with_capacity(NUM_JOINTS);
    for (j, b) in humanoid.bodies.iter().enumerate() {
        let mass = MassProperties::with_inertia_matrix(b.inertial.com, b.inertial.mass_kg, body_inertia(b));
        let handle = physics.insert_body(RigidBodyBuilder::dynamic().additional_mass_properties(mass).can_sleep(false));
        for g in &b.geoms {
            let collider = human_collider(g, j);
            let collider = if bystander { collider.user_data(BYSTANDER_TAG).collision_groups(InteractionGroups::new(HUMAN, FLOOR, InteractionTestMode::And)) } else { collider };
            physics.insert_collider(collider, Some(handle));
        }
        let joint = match (b.parent, &b.joint) {
            (Some(p), Some(gains)) => {
                let inertia = pd::reduced_inertia(body_inertia(&humanoid.bodies[p]), body_inertia(b));
                let (dt, iterations) = (physics.integration_parameters.dt, physics.integration_parameters.num_solver_iterations);
                pd::joints(pd, b.offset, gains, inertia, dt, iterations).into_iter().map(|jt| physics.insert_impulse_joint(bodies[p], handle, jt)).last()
            }
            _ => None,
        };
        bodies.push(handle);
        joints.push(joint);
    }
    (bodies, joints)
}

/// A body's inertia tensor about its centre of mass with its joint's armature added (kg·m²).
fn body_inertia(b: &BodyDesc) -> glam::Mat3 {
    b.inertial.matrix() + glam::Mat3::from_diagonal(Vec3::splat(b.joint.map_or(0.0, |g| g.armature)))
}

fn human_collider(g: &Geom, j: usize) -> ColliderBuilder {
    let (at, builder) = match *g {
        Geom::Sphere { center, radius } => (center, ColliderBuilder::ball(radius)),
        Geom::Capsule { from, to, radius } => (Vec3::ZERO, ColliderBuilder::capsule_from_endpoints(from, to, radius)),
        Geom::Box { center, half_extents } => (center, ColliderBuilder::cuboid(half_extents.x, half_extents.y, half_extents.z)),
    };
    // Mass comes from the body's inertial (the MJCF's), not from the colliders.
    builder
        .translation(at)
        .density(0.0)
        .friction(FRICTION)
        .collision_groups(InteractionGroups::new(HUMAN, FLOOR | OBJECT, InteractionTestMode::And))
        .user_data(j as u128)
}

/// Puts a rapier body at a state whose velocity is that of the body frame's origin.
fn place(rb: &mut RigidBody, s: &BodyState) {
    rb.set_position(Pose::from_parts(s.pos, s.rot), true);
    let com = s.pos + s.rot * rb.local_center_of_mass();
    rb.set_angvel(s.ang_vel, true);
    rb.set_linvel(s.lin_vel + s.ang_vel.cross(com - s.pos), true);
}

/// A rapier body's state with the velocity of its frame origin (rapier's linvel is the COM's).
fn read_body(rb: &RigidBody) -> BodyState {
    let pose = rb.position();
    let com = pose.translation + pose.rotation * rb.local_center_of_mass();
    let ang_vel = rb.angvel();
    BodyState { pos: pose.translation, rot: pose.rotation, lin_vel: rb.linvel() + ang_vel.cross(pose.translation - com), ang_vel }
}
