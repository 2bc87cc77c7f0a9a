//! Environments in a rapier world at 120 Hz: a floor and, per environment ("slot"), the PD
//! humanoid and optionally one object.
//!
//! Collision groups: a slot's humanoid touches the floor and its own object but never itself or
//! another slot; its object touches the floor and its humanoid. Friction 1.0 everywhere. Slots
//! stand 20 m apart along y (so the broad phase never pairs them) and every state they read or
//! take is relative to their own origin.
//!
//! A world of one environment is rebuilt whole at each reset, so an episode never depends on the
//! history of the world it runs in (contact caches, warm starts): seeded runs stay bit-identical
//! whatever happened before. A shared world (several slots, [`World::shared`]) replaces only the
//! reset slot's bodies, and rapier solves all slots together: the joints of several humanoids
//! fill its 4-lane joint solver, which one humanoid's 46 joints never do (its colours need at
//! least 64), at ~60 % of the cost per humanoid. The price: a slot's motion then depends, beyond
//! rounding, on its neighbours (the solver's order), so runs stay deterministic for a given set of
//! environments but not independent of it.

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

/// Collider tags (`user_data`): the slot times `SLOT_TAG_STRIDE` plus the humanoid body index
/// 0..24 or `OBJECT_TAG`; the floor (shared by every slot) is `FLOOR_TAG`.
const FLOOR_TAG: u128 = 100;
const OBJECT_TAG: u128 = 101;
const SLOT_TAG_STRIDE: u128 = 256;
/// Most slots one world holds: each takes two of the 32 collision-group bits, the floor one.
pub const MAX_SLOTS: usize = 15;
/// Distance between neighbouring slots' origins (m, along y).
const SLOT_SPACING_M: f32 = 20.0;
/// Half extents of the floor box around one slot (m); it grows along y with the slots.
const FLOOR_HALF_EXTENTS_M: Vec3 = Vec3::new(100.0, 100.0, 1.0);
const FLOOR: Group = Group::GROUP_32;

/// Collision-group membership of slot `slot`'s humanoid and of its object.
fn slot_groups(slot: usize) -> (Group, Group) {
    (Group::from_bits_retain(1 << (2 * slot)), Group::from_bits_retain(1 << (2 * slot + 1)))
}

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

/// The models of one slot: its humanoid and, optionally, its object.
pub type SlotModels = (Arc<HumanoidDesc>, Option<Arc<ObjectDesc>>);

/// One environment of a world: its models, where it stands, and its rapier handles.
struct Slot {
    humanoid: Arc<HumanoidDesc>,
    object: Option<Arc<ObjectDesc>>,
    /// The slot's origin in the rapier world.
    origin: Vec3,
    bodies: Vec<RigidBodyHandle>,
    /// The joint of body j that carries its PD target (None for the root).
    joints: Vec<Option<ImpulseJointHandle>>,
    object_body: Option<RigidBodyHandle>,
    object_collider: Option<ColliderHandle>,
    /// Local PD target of body j relative to its parent (index 0 unused).
    targets: Vec<Quat>,
    /// The grip weld of each hand (contact labels 0 and 1) and the body it holds by, while one
    /// holds the object.
    grips: [Option<(ImpulseJointHandle, usize)>; 2],
    /// Hands whose weld pulled too hard while the reference still held (see `set_slot_grips`).
    grip_slipped: [bool; 2],
}

/// One rapier world holding one environment ([`World::new`]) or several ([`World::shared`]).
/// The methods without a slot argument address slot 0.
pub struct World {
    pd: PdMode,
    /// Friction of the object-floor contacts ([`World::set_object_floor_friction`]).
    object_floor_friction: f32,
    physics: PhysicsWorld,
    floor_collider: ColliderHandle,
    slots: Vec<Slot>,
}

impl World {
    /// A world with the humanoid standing in its rest pose and the object (if any) resting on the
    /// floor 1 m in front of it.
    pub fn new(humanoid: Arc<HumanoidDesc>, object: Option<Arc<ObjectDesc>>, pd: PdMode) -> Result<World> {
        World::shared(vec![(humanoid, object)], pd)
    }

    /// A world of `models.len()` environments (at most [`MAX_SLOTS`]), each as [`World::new`]
    /// sets it up, solved together (see the module doc).
    pub fn shared(models: Vec<SlotModels>, pd: PdMode) -> Result<World> {
        ensure!((1..=MAX_SLOTS).contains(&models.len()), "a world holds 1 to {MAX_SLOTS} environments, not {}", models.len());
        let n = models.len();
        let slots = models
            .into_iter()
            .enumerate()
            .map(|(i, (humanoid, object))| {
                ensure!(humanoid.bodies.len() == NUM_JOINTS, "humanoid has {} bodies, expected {NUM_JOINTS}", humanoid.bodies.len());
                let origin = Vec3::new(0.0, SLOT_SPACING_M * (i as f32 - (n - 1) as f32 / 2.0), 0.0);
                Ok(Slot { humanoid, object, origin, bodies: Vec::new(), joints: Vec::new(), object_body: None, object_collider: None, targets: vec![Quat::IDENTITY; NUM_JOINTS], grips: [None; 2], grip_slipped: [false; 2] })
            })
            .collect::<Result<Vec<_>>>()?;
        let mut w = World { pd, object_floor_friction: FRICTION, physics: PhysicsWorld::new(), floor_collider: ColliderHandle::invalid(), slots };
        w.build()?;
        for slot in 0..n {
            let rest = w.rest_state_of(slot)?;
            w.place(slot, &rest)?;
        }
        Ok(w)
    }

    pub fn num_slots(&self) -> usize {
        self.slots.len()
    }

    /// Sets the friction coefficient of every object-floor contact (default `FRICTION`, that of
    /// every other pair). A physics hook sets it on those contact manifolds only, so the hands'
    /// grip on the object and the feet's on the floor keep theirs.
    pub fn set_object_floor_friction(&mut self, mu: f32) -> Result<()> {
        ensure!(mu.is_finite() && mu >= 0.0, "object-floor friction {mu} must be a finite number >= 0");
        self.object_floor_friction = mu;
        let hooks = self.object_hooks();
        for c in self.slots.iter().filter_map(|s| s.object_collider) {
            self.physics.colliders[c].set_active_hooks(hooks);
        }
        Ok(())
    }

    /// The physics hooks an object collider needs: none while its floor friction is the default.
    fn object_hooks(&self) -> ActiveHooks {
        if self.object_floor_friction == FRICTION {
            ActiveHooks::empty()
        } else {
            ActiveHooks::MODIFY_SOLVER_CONTACTS
        }
    }

    pub fn humanoid(&self) -> &HumanoidDesc {
        &self.slots[0].humanoid
    }

    pub fn has_object(&self) -> bool {
        self.slots[0].object.is_some()
    }

    /// The humanoid standing at rest (root above the origin) with zero velocities and the object
    /// resting on the floor at x = 1 m.
    pub fn rest_state(&self) -> Result<SimState> {
        self.rest_state_of(0)
    }

    fn rest_state_of(&self, slot: usize) -> Result<SimState> {
        let s = &self.slots[slot];
        let p = s.humanoid.rest_positions();
        let bodies = std::array::from_fn(|j| BodyState { pos: p[j], ..BodyState::REST });
        let object_z = match &s.object {
            Some(o) => -o.aabb()?.0.z,
            None => 0.0,
        };
        let object = BodyState { pos: Vec3::new(1.0, 0.0, object_z), ..BodyState::REST };
        Ok(SimState { bodies, object, contact: [0.0; 4] })
    }

    /// Places every body of slot 0 in `state` (poses, velocities at the body frame origins) on a
    /// freshly built world; see [`World::reset_slot`].
    pub fn reset(&mut self, state: &SimState) -> Result<()> {
        let s = &self.slots[0];
        let models = (s.humanoid.clone(), s.object.clone());
        self.reset_slot(0, models, state)
    }

    /// Gives slot `slot` these models and places its bodies in `state` (poses, velocities at the
    /// body frame origins, relative to the slot's origin); PD targets hold the state's pose. A
    /// world of one slot is rebuilt whole; in a shared world only the slot's bodies are replaced.
    pub fn reset_slot(&mut self, slot: usize, models: SlotModels, state: &SimState) -> Result<()> {
        ensure!(state_is_finite(state), "reference state holds non-finite numbers");
        ensure!(models.0.bodies.len() == NUM_JOINTS, "humanoid has {} bodies, expected {NUM_JOINTS}", models.0.bodies.len());
        (self.slots[slot].humanoid, self.slots[slot].object) = models;
        if self.slots.len() == 1 {
            self.build()?;
        } else {
            self.remove_slot_bodies(slot);
            self.insert_slot(slot)?;
        }
        self.place(slot, state)
    }

    /// Sets the PD target of every joint of slot 0; see [`World::set_slot_pd_targets`].
    pub fn set_pd_targets(&mut self, local: &[Quat]) {
        self.set_slot_pd_targets(0, local);
    }

    /// Sets the PD target of every joint of slot `slot`: `local[j]` is body j's rotation relative
    /// to its parent (`local[0]` is ignored: the root is free).
    pub fn set_slot_pd_targets(&mut self, slot: usize, local: &[Quat]) {
        assert_eq!(local.len(), NUM_JOINTS, "one PD target per body");
        let s = &mut self.slots[slot];
        for (j, target) in local.iter().enumerate().skip(1) {
            s.targets[j] = target.normalize();
            if let (PdMode::SoftLock | PdMode::Motor, Some(h)) = (self.pd, s.joints[j]) {
                let anchor = s.humanoid.bodies[j].offset;
                if let Some(joint) = self.physics.impulse_joints.get_mut(h, false) {
                    joint.data.set_local_frame1(pd::target_frame(anchor, s.targets[j]));
                }
            }
        }
    }

    /// Where slot `slot`'s kinematic humanoid ([`PdMode::Kinematic`]) is at the end of the next
    /// physics step: each body's (position, rotation), relative to the slot's origin (velocities
    /// follow from the motion). Ignored by dynamic humanoids.
    pub fn set_slot_kinematic_poses(&mut self, slot: usize, poses: &[(Vec3, Quat)]) {
        let s = &self.slots[slot];
        for (h, (pos, rot)) in s.bodies.iter().zip(poses) {
            self.physics.bodies[*h].set_next_kinematic_position(Pose::from_parts(*pos + s.origin, *rot));
        }
    }

    /// Grip welds (`TaskConfig::grip_weld_max_force_n`): a hand whose `hold` is set and which
    /// comes within `reach_m` of the object (the palm, else the wrist: the bodies of its contact
    /// label) is welded to it where it is (a fixed joint keeping their relative pose). The weld
    /// lets go when `hold` clears or when it pulled harder than `max_force_n` (N, the linear
    /// impulse of its last sub-step over the sub-step's length); a hand that slipped so takes
    /// hold again only after `hold` has cleared. The hand blocks have no fingers, so this stands
    /// in for closing a hand around what it reaches, with a hand's strength as the limit.
    /// Returns the hands welded after the call.
    pub fn set_slot_grips(&mut self, slot: usize, hold: [bool; 2], reach_m: f32, max_force_n: f32) -> [bool; 2] {
        for (hand, &holds) in hold.iter().enumerate() {
            self.release_grip_unless(slot, hand, holds, max_force_n);
            if holds {
                self.take_grip(slot, hand, reach_m);
            }
        }
        self.slot_grips(slot)
    }

    /// Removes hand `hand`'s weld unless the reference `holds` and it pulled at most
    /// `max_force_n`; one that slipped while the reference held is marked so, and the mark
    /// clears once the reference lets go.
    fn release_grip_unless(&mut self, slot: usize, hand: usize, holds: bool, max_force_n: f32) {
        let s = &mut self.slots[slot];
        s.grip_slipped[hand] &= holds;
        let Some((h, _)) = s.grips[hand] else { return };
        let pull_n = weld_pull_n(&self.physics, h);
        if !holds || pull_n > max_force_n {
            self.physics.remove_impulse_joint(h);
            s.grips[hand] = None;
            s.grip_slipped[hand] = holds;
        }
    }

    /// Welds hand `hand` to the object where it is if it has no weld, has not slipped, and its
    /// palm (else its wrist) is within `reach_m` of the object.
    fn take_grip(&mut self, slot: usize, hand: usize, reach_m: f32) {
        let s = &self.slots[slot];
        let (Some(object), Some(object_collider), None, false) = (s.object_body, s.object_collider, s.grips[hand], s.grip_slipped[hand]) else { return };
        let Some(&body) = CONTACT_LABEL_BODIES[hand].iter().rev().find(|&&b| self.within(s.bodies[b], object_collider, reach_m)) else { return };
        let hand_body = s.bodies[body];
        let relative = self.physics.bodies[object].position().inverse() * *self.physics.bodies[hand_body].position();
        // Contacts between the welded pair would fight the weld (the palm's contact margin
        // pushes while the weld pulls); the contact labels count a welded hand as touching.
        let weld = FixedJointBuilder::new().local_frame1(Pose::IDENTITY).local_frame2(relative).contacts_enabled(false);
        let handle = self.physics.insert_impulse_joint(hand_body, object, weld);
        self.slots[slot].grips[hand] = Some((handle, body));
    }

    /// Whether a collider of `body` is at most `reach_m` from collider `other`, where their
    /// bodies are now (a collider's own pose is only brought up to date by the next step).
    fn within(&self, body: RigidBodyHandle, other: ColliderHandle, reach_m: f32) -> bool {
        let pose = |c: &Collider| match (c.parent(), c.position_wrt_parent()) {
            (Some(b), Some(local)) => *self.physics.bodies[b].position() * *local,
            _ => *c.position(),
        };
        let other = &self.physics.colliders[other];
        let other_pose = pose(other);
        self.physics.bodies[body].colliders().iter().any(|&c| {
            let c = &self.physics.colliders[c];
            // Every pair of our primitives (and compounds of them) is supported by parry.
            rapier3d::parry::query::distance(&pose(c), c.shape(), &other_pose, other.shape()).is_ok_and(|d| d.distance <= reach_m)
        })
    }

    /// Which hands of slot `slot` are welded to its object ([`World::set_slot_grips`]).
    pub fn slot_grips(&self, slot: usize) -> [bool; 2] {
        self.slots[slot].grips.map(|g| g.is_some())
    }

    /// Advances one 120 Hz physics step (several sub-steps for explicit PD) and tells whether
    /// slot 0 exploded.
    pub fn step(&mut self) -> StepOutcome {
        self.advance();
        self.outcome(0)
    }

    /// Advances every slot by one 120 Hz physics step (several sub-steps for explicit PD).
    pub fn advance(&mut self) {
        for _ in 0..self.pd.substeps() {
            if let PdMode::ExplicitTorque { .. } = self.pd {
                for slot in 0..self.slots.len() {
                    self.apply_explicit_torques(slot);
                }
            }
            if self.object_floor_friction == FRICTION {
                self.physics.step();
            } else {
                self.physics.step_with_events(&ObjectFloorFriction(self.object_floor_friction), &());
            }
        }
    }

    /// Whether a body of slot `slot` is non-finite, too fast or too far from the slot's origin.
    pub fn outcome(&self, slot: usize) -> StepOutcome {
        let s = &self.slots[slot];
        let bad = |b: &RigidBody| {
            let p = b.translation();
            !(p.is_finite() && b.rotation().is_finite() && b.linvel().is_finite() && b.angvel().is_finite())
                || (p - s.origin).length() > MAX_DISTANCE_M
                || b.linvel().length() > MAX_LINEAR_SPEED_M_S
                || b.angvel().length() > MAX_ANGULAR_SPEED_RAD_S
        };
        if s.bodies.iter().chain(s.object_body.iter()).any(|h| bad(&self.physics.bodies[*h])) {
            StepOutcome::Exploded
        } else {
            StepOutcome::Ok
        }
    }

    /// Current state of every body of slot 0 and the contact labels.
    pub fn state(&self) -> SimState {
        self.slot_state(0)
    }

    /// Current state of every body of slot `slot` (relative to its origin) and its contact labels.
    pub fn slot_state(&self, slot: usize) -> SimState {
        let s = &self.slots[slot];
        let bodies = std::array::from_fn(|j| read_body(&self.physics.bodies[s.bodies[j]], s.origin));
        let object = s.object_body.map_or(BodyState::REST, |h| read_body(&self.physics.bodies[h], s.origin));
        SimState { bodies, object, contact: self.slot_contacts(slot).labels() }
    }

    /// Root (pelvis) height above the floor (m) of slot 0.
    pub fn root_height(&self) -> f32 {
        self.physics.bodies[self.slots[0].bodies[0]].translation().z
    }

    /// Contacts of slot 0; see [`World::slot_contacts`].
    pub fn contacts(&self) -> Contacts {
        self.slot_contacts(0)
    }

    /// Which bodies of slot `slot` touch its object and the floor, whether its object touches the
    /// floor, and the hands' normal forces on the object, from the narrow phase's contact pairs
    /// of the last step; a welded hand ([`World::set_slot_grips`]) touches by the body it holds
    /// with and adds its weld's pull to its force.
    pub fn slot_contacts(&self, slot: usize) -> Contacts {
        let floor = self.touching(self.floor_collider, slot);
        let mut object = self.slots[slot].object_collider.map_or(Touching::default(), |o| self.touching(o, slot));
        for (hand, grip) in self.slots[slot].grips.iter().enumerate() {
            if let Some((h, body)) = *grip {
                object.bodies |= 1 << body;
                object.hand_force_n[hand] += weld_pull_n(&self.physics, h);
            }
        }
        Contacts { object: object.bodies, floor: floor.bodies, object_floor: floor.other_prop, hand_force_n: object.hand_force_n }
    }

    /// One pass over collider `with`'s contact pairs with slot `slot`'s colliders: the humanoid
    /// bodies in active contact with it, whether the object or the floor (whichever `with` is
    /// not) touches it, and the normal force (N) of each hand label's bodies on it in the last
    /// sub-step (the contact impulses rapier solved there over the sub-step's length).
    fn touching(&self, with: ColliderHandle, slot: usize) -> Touching {
        let mut t = Touching::default();
        for pair in self.physics.narrow_phase.contact_pairs_with(with) {
            let other = if pair.collider1 == with { pair.collider2 } else { pair.collider1 };
            let Some(tag) = self.physics.colliders.get(other).map(|c| c.user_data) else { continue };
            if tag == FLOOR_TAG {
                t.other_prop |= pair.has_any_active_contact();
                continue;
            }
            if tag / SLOT_TAG_STRIDE != slot as u128 {
                continue;
            }
            let local = tag % SLOT_TAG_STRIDE;
            if let Some(hand) = CONTACT_LABEL_BODIES[..2].iter().position(|bodies| bodies.iter().any(|&b| b as u128 == local)) {
                t.hand_force_n[hand] += pair.total_impulse_magnitude() / self.physics.integration_parameters.dt;
            }
            if !pair.has_any_active_contact() {
                continue;
            }
            match local {
                j if j < NUM_JOINTS as u128 => t.bodies |= 1 << j,
                OBJECT_TAG => t.other_prop = true,
                _ => {}
            }
        }
        t
    }

    /// A new rapier world: the floor, then every slot's bodies (not yet placed).
    fn build(&mut self) -> Result<()> {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vec3::new(0.0, 0.0, -GRAVITY_M_S2);
        physics.integration_parameters.dt = TIMESTEP_S / self.pd.substeps() as f32;
        let floor = physics.insert_body(RigidBodyBuilder::fixed().translation(Vec3::new(0.0, 0.0, -1.0)));
        let half = FLOOR_HALF_EXTENTS_M + Vec3::Y * SLOT_SPACING_M * (self.slots.len() - 1) as f32 / 2.0;
        self.floor_collider = physics.insert_collider(
            ColliderBuilder::cuboid(half.x, half.y, half.z).friction(FRICTION).collision_groups(InteractionGroups::new(FLOOR, Group::ALL, InteractionTestMode::And)).user_data(FLOOR_TAG),
            Some(floor),
        );
        self.physics = physics;
        for slot in 0..self.slots.len() {
            self.insert_slot(slot)?;
        }
        Ok(())
    }

    /// Inserts slot `slot`'s humanoid (bodies, colliders, PD joints) and object at the origin.
    fn insert_slot(&mut self, slot: usize) -> Result<()> {
        let (human, object_group) = slot_groups(slot);
        let tag_base = slot as u128 * SLOT_TAG_STRIDE;
        let object_hooks = self.object_hooks();
        let physics = &mut self.physics;
        let s = &mut self.slots[slot];
        s.bodies.clear();
        s.joints.clear();
        s.grips = [None; 2];
        s.grip_slipped = [false; 2];
        let kinematic = self.pd == PdMode::Kinematic;
        // Kinematic bodies touch the fixed floor only when asked to: the contact labels need it.
        let collision_types = if kinematic { ActiveCollisionTypes::default() | ActiveCollisionTypes::KINEMATIC_FIXED } else { ActiveCollisionTypes::default() };
        for (j, b) in s.humanoid.bodies.iter().enumerate() {
            let mass = MassProperties::with_inertia_matrix(b.inertial.com, b.inertial.mass_kg, body_inertia(b));
            let builder = if kinematic { RigidBodyBuilder::kinematic_position_based() } else { RigidBodyBuilder::dynamic() };
            let handle = physics.insert_body(builder.additional_mass_properties(mass).can_sleep(false));
            for g in &b.geoms {
                let groups = InteractionGroups::new(human, FLOOR | object_group, InteractionTestMode::And);
                physics.insert_collider(human_collider(g).collision_groups(groups).active_collision_types(collision_types).user_data(tag_base + j as u128), Some(handle));
            }
            let joint = match (b.parent, &b.joint) {
                (Some(p), Some(gains)) => {
                    let inertia = pd::reduced_inertia(body_inertia(&s.humanoid.bodies[p]), body_inertia(b));
                    let (dt, iterations) = (physics.integration_parameters.dt, physics.integration_parameters.num_solver_iterations);
                    pd::joints(self.pd, b.offset, gains, inertia, dt, iterations).into_iter().map(|jt| physics.insert_impulse_joint(s.bodies[p], handle, jt)).last()
                }
                _ => None,
            };
            s.bodies.push(handle);
            s.joints.push(joint);
        }
        (s.object_body, s.object_collider) = match &s.object {
            Some(o) => {
                let h = physics.insert_body(RigidBodyBuilder::dynamic().can_sleep(false));
                let groups = InteractionGroups::new(object_group, FLOOR | human, InteractionTestMode::And);
                let c = physics.insert_collider(
                    ColliderBuilder::new(o.compound()?).mass(o.mass_kg).friction(FRICTION).collision_groups(groups).user_data(tag_base + OBJECT_TAG).active_hooks(object_hooks),
                    Some(h),
                );
                (Some(h), Some(c))
            }
            None => (None, None),
        };
        // Mass properties are otherwise only computed on the first step; placing needs the
        // centres of mass now to convert origin velocities to rapier's centre-of-mass velocities.
        for h in s.bodies.iter().chain(s.object_body.iter()) {
            let colliders = &physics.colliders;
            physics.bodies[*h].recompute_mass_properties_from_colliders(colliders);
        }
        Ok(())
    }

    /// Removes slot `slot`'s bodies with their colliders and joints.
    fn remove_slot_bodies(&mut self, slot: usize) {
        let s = &mut self.slots[slot];
        for h in s.bodies.drain(..).chain(s.object_body.take()) {
            self.physics.remove_body(h);
        }
        s.joints.clear();
        s.grips = [None; 2];
        s.grip_slipped = [false; 2];
        s.object_collider = None;
    }

    /// Puts slot `slot`'s bodies in `state` (relative to the slot's origin); PD targets hold it.
    fn place(&mut self, slot: usize, state: &SimState) -> Result<()> {
        let s = &self.slots[slot];
        for (j, b) in state.bodies.iter().enumerate() {
            place(&mut self.physics.bodies[s.bodies[j]], b, s.origin);
        }
        if let Some(h) = s.object_body {
            place(&mut self.physics.bodies[h], &state.object, s.origin);
        }
        let global: Vec<Quat> = state.bodies.iter().map(|b| b.rot).collect();
        let local = s.humanoid.local_rotations(&global);
        self.set_slot_pd_targets(slot, &local);
        Ok(())
    }

    fn apply_explicit_torques(&mut self, slot: usize) {
        let s = &self.slots[slot];
        for body in s.bodies.iter() {
            self.physics.bodies[*body].reset_torques(false);
        }
        for j in 1..NUM_JOINTS {
            let (Some(p), Some(gains)) = (s.humanoid.bodies[j].parent, s.humanoid.bodies[j].joint) else { continue };
            let (parent, child) = (&self.physics.bodies[s.bodies[p]], &self.physics.bodies[s.bodies[j]]);
            let tau = pd::explicit_torque(&gains, *parent.rotation(), *child.rotation(), parent.angvel(), child.angvel(), s.targets[j]);
            self.physics.bodies[s.bodies[j]].add_torque(tau, false);
            self.physics.bodies[s.bodies[p]].add_torque(-tau, false);
        }
    }
}

/// The physics hook of [`World::set_object_floor_friction`]: this friction coefficient on every
/// contact manifold between an object and the floor.
struct ObjectFloorFriction(f32);

impl PhysicsHooks for ObjectFloorFriction {
    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        let tag = |h: ColliderHandle| context.colliders.get(h).map(|c| c.user_data);
        let is_object = |t: Option<u128>| t.is_some_and(|t| t != FLOOR_TAG && t % SLOT_TAG_STRIDE == OBJECT_TAG);
        let (a, b) = (tag(context.collider1), tag(context.collider2));
        let object_on_floor = (a == Some(FLOOR_TAG) && is_object(b)) || (is_object(a) && b == Some(FLOOR_TAG));
        if let (true, Some(manifold)) = (object_on_floor, context.rigid_mut()) {
            *manifold.friction = self.0;
        }
    }
}

/// What one collider's contact pairs show (see `World::touching`).
#[derive(Default)]
struct Touching {
    bodies: u32,
    other_prop: bool,
    hand_force_n: [f32; 2],
}

/// The force (N) weld `h` pulled with in the last sub-step: its linear impulse over the
/// sub-step's length.
fn weld_pull_n(physics: &PhysicsWorld, h: ImpulseJointHandle) -> f32 {
    physics.impulse_joints.get(h).map_or(0.0, |j| Vec3::from_slice(&j.impulses[..3]).length() / physics.integration_parameters.dt)
}

/// A body's inertia tensor about its centre of mass with its joint's armature added (kg·m²).
fn body_inertia(b: &BodyDesc) -> glam::Mat3 {
    b.inertial.matrix() + glam::Mat3::from_diagonal(Vec3::splat(b.joint.map_or(0.0, |g| g.armature)))
}

/// A humanoid geometry's collider (groups and tag are the slot's, set by the caller).
fn human_collider(g: &Geom) -> ColliderBuilder {
    let (at, builder) = match *g {
        Geom::Sphere { center, radius } => (center, ColliderBuilder::ball(radius)),
        Geom::Capsule { from, to, radius } => (Vec3::ZERO, ColliderBuilder::capsule_from_endpoints(from, to, radius)),
        Geom::Box { center, half_extents } => (center, ColliderBuilder::cuboid(half_extents.x, half_extents.y, half_extents.z)),
    };
    // Mass comes from the body's inertial (the MJCF's), not from the colliders.
    builder.translation(at).density(0.0).friction(FRICTION)
}

/// Puts a rapier body at a state (relative to `origin`) whose velocity is that of the body
/// frame's origin.
fn place(rb: &mut RigidBody, s: &BodyState, origin: Vec3) {
    let pos = s.pos + origin;
    rb.set_position(Pose::from_parts(pos, s.rot), true);
    let com = pos + s.rot * rb.local_center_of_mass();
    rb.set_angvel(s.ang_vel, true);
    rb.set_linvel(s.lin_vel + s.ang_vel.cross(com - pos), true);
}

/// A rapier body's state relative to `origin`, with the velocity of its frame origin (rapier's
/// linvel is the COM's).
fn read_body(rb: &RigidBody, origin: Vec3) -> BodyState {
    let pose = rb.position();
    let com = pose.translation + pose.rotation * rb.local_center_of_mass();
    let ang_vel = rb.angvel();
    BodyState { pos: pose.translation - origin, rot: pose.rotation, lin_vel: rb.linvel() + ang_vel.cross(pose.translation - com), ang_vel }
}
