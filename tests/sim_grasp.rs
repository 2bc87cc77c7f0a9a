//! A box squeezed between the two palms is held against gravity; with the arms open it falls.
//! The measured hand forces obey Coulomb friction: holding takes a squeeze.

use glam::{Quat, Vec3};
use hoi_gpu::geometry::objects::{Primitive, Shape};
use hoi_gpu::motion::fk::{forward, rotation_joint};
use hoi_gpu::motion::kinematics::{BodyState, SimState};
use hoi_gpu::motion::skeleton::{joint, Skeleton, NUM_JOINTS, NUM_ROT_JOINTS};
use hoi_gpu::sim::humanoid::HumanoidDesc;
use hoi_gpu::sim::mjcf::FRICTION;
use hoi_gpu::sim::obs::Contacts;
use hoi_gpu::sim::pd::PdMode;
use hoi_gpu::sim::world::{ObjectDesc, StepOutcome, World};
use std::f32::consts::FRAC_PI_2;
use std::sync::Arc;

/// Local rotations with both arms reaching forward, turned `inward_rad` towards the midline, palms
/// facing each other (the palm normal, −z of the hand block at rest, turned onto the midline).
fn arms_forward(inward_rad: f32) -> [Quat; NUM_ROT_JOINTS] {
    let mut local = [Quat::IDENTITY; NUM_ROT_JOINTS];
    let roll = Quat::from_rotation_y(-FRAC_PI_2);
    local[joint::LEFT_SHOULDER] = Quat::from_rotation_z(-(FRAC_PI_2 + inward_rad)) * roll;
    local[joint::RIGHT_SHOULDER] = Quat::from_rotation_z(FRAC_PI_2 + inward_rad) * roll;
    local
}

/// Body states of a pose with zero velocities (palms take their wrist's rotation).
fn posed(skel: &Skeleton, local: &[Quat; NUM_ROT_JOINTS]) -> [BodyState; NUM_JOINTS] {
    let pose = forward(skel, Vec3::Z * skel.pelvis_rest_height(), local);
    std::array::from_fn(|j| BodyState { pos: pose.positions[j], rot: pose.rotations[rotation_joint(j)], ..BodyState::REST })
}

const BOX_KG: f32 = 1.0;

/// Box drop (m) after 2 s and the contacts measured then, with the shoulders' targets turned
/// `squeeze_rad` further inward than the pose that just touches the box.
fn box_drop_after_2s(squeeze_rad: f32) -> (f32, Contacts) {
    box_drop_after_2s_with_floor_friction(squeeze_rad, FRICTION)
}

fn box_drop_after_2s_with_floor_friction(squeeze_rad: f32, object_floor_friction: f32) -> (f32, Contacts) {
    let skel = Skeleton::neutral();
    let touch = 0.16;
    let bodies = posed(&skel, &arms_forward(touch));
    let (l, r) = (bodies[joint::LEFT_PALM].pos, bodies[joint::RIGHT_PALM].pos);
    let centre = (l + r) * 0.5;
    let half = Vec3::new(0.08, (l.y - r.y) * 0.5 - 0.002, 0.08);
    let object = ObjectDesc { parts: vec![Primitive { shape: Shape::Cuboid { half_extents: half }, center: Vec3::ZERO, rotation: Quat::IDENTITY }], mass_kg: BOX_KG };
    let mut w = World::new(Arc::new(HumanoidDesc::from_skeleton(&skel)), Some(Arc::new(object)), PdMode::SoftLock).expect("world");
    w.set_object_floor_friction(object_floor_friction).expect("friction");
    let state = SimState { bodies, object: BodyState { pos: centre, ..BodyState::REST }, contact: [1.0, 1.0, 1.0, 1.0] };
    w.reset(&state).expect("reset");
    let global: Vec<Quat> = posed(&skel, &arms_forward(touch + squeeze_rad)).iter().map(|b| b.rot).collect();
    let targets = w.humanoid().local_rotations(&global);
    w.set_pd_targets(&targets);
    for _ in 0..240 {
        assert_eq!(w.step(), StepOutcome::Ok);
    }
    let end = w.state();
    assert!((end.bodies[0].pos.z - skel.pelvis_rest_height()).abs() < 0.1, "the humanoid keeps standing");
    (centre.z - end.object.pos.z, w.contacts())
}

#[test]
fn box_between_pressed_palms_is_held_for_two_seconds() {
    let (held, c) = box_drop_after_2s(0.25);
    assert!(held < 0.05, "squeezed box dropped {held} m");
    assert!(c.label(0) && c.label(1), "both hands touch the held box");
    // Friction of at most μ·F per hand carries the weight, so each hand presses with at least
    // m·g / (2μ) (a unit error, such as an impulse divided by the step twice, would give
    // hundreds of kilonewtons; this squeeze gives ~550 N).
    let least = BOX_KG * 9.81 / (2.0 * FRICTION);
    for (hand, f) in c.hand_force_n.iter().enumerate() {
        assert!(*f >= 0.95 * least && *f < 2000.0, "hand {hand} presses {f} N; holding takes at least {least} N");
    }
    let (open, c) = box_drop_after_2s(-0.4);
    assert!(open > 0.3, "with the arms opened the box should fall, dropped only {open} m");
    assert_eq!(c.hand_force_n, [0.0; 2], "open hands press on nothing");
}

#[test]
fn frictionless_object_floor_contacts_leave_the_hands_grip_alone() {
    // The hook that sets the object-floor friction must not touch the hand-object contacts: with
    // it at 0, a squeezed box is still held by the hands' friction.
    let (held, c) = box_drop_after_2s_with_floor_friction(0.25, 0.0);
    assert!(held < 0.05, "squeezed box dropped {held} m with a frictionless floor");
    assert!(c.label(0) && c.label(1));
}
