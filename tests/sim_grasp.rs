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
    let (mut w, start_z) = box_between_palms(squeeze_rad);
    w.set_object_floor_friction(object_floor_friction).expect("friction");
    let drop = drop_over(&mut w, start_z, 240, |_| {});
    (drop, w.contacts())
}

/// A 1 kg box between the palms of the pose that just touches it (2 mm from each), the shoulders'
/// targets turned `squeeze_rad` further inward; and the box's starting height.
fn box_between_palms(squeeze_rad: f32) -> (World, f32) {
    box_between_palms_with_gap(squeeze_rad, 0.002)
}

/// As [`box_between_palms`], the box `gap_m` narrower on each side than the palms' frames.
fn box_between_palms_with_gap(squeeze_rad: f32, gap_m: f32) -> (World, f32) {
    let skel = Skeleton::neutral();
    let (object, state) = box_held_at_touch(gap_m);
    let mut w = World::new(Arc::new(HumanoidDesc::from_skeleton(&skel)), Some(Arc::new(object)), PdMode::SoftLock).expect("world");
    w.reset(&state).expect("reset");
    let global: Vec<Quat> = posed(&skel, &arms_forward(TOUCH_RAD + squeeze_rad)).iter().map(|b| b.rot).collect();
    let targets = w.humanoid().local_rotations(&global);
    w.set_pd_targets(&targets);
    (w, state.object.pos.z)
}

/// How far inward the arms of the pose that touches the box turn (rad).
const TOUCH_RAD: f32 = 0.16;

/// The 1 kg box `gap_m` narrower on each side than the palms' frames of the pose that touches
/// it, and that pose with the box between the palms (every contact label on).
fn box_held_at_touch(gap_m: f32) -> (ObjectDesc, SimState) {
    let bodies = posed(&Skeleton::neutral(), &arms_forward(TOUCH_RAD));
    let (l, r) = (bodies[joint::LEFT_PALM].pos, bodies[joint::RIGHT_PALM].pos);
    let centre = (l + r) * 0.5;
    let half = Vec3::new(0.08, (l.y - r.y) * 0.5 - gap_m, 0.08);
    let object = ObjectDesc { parts: vec![Primitive { shape: Shape::Cuboid { half_extents: half }, center: Vec3::ZERO, rotation: Quat::IDENTITY }], mass_kg: BOX_KG };
    (object, SimState { bodies, object: BodyState { pos: centre, ..BodyState::REST }, contact: [1.0, 1.0, 1.0, 1.0] })
}

/// How far the box is below `start_z` after `steps` physics steps, calling `before_step` (the
/// step's index) before each; the humanoid must keep standing.
fn drop_over(w: &mut World, start_z: f32, steps: usize, mut before_step: impl FnMut(&mut World)) -> f32 {
    for _ in 0..steps {
        before_step(w);
        assert_eq!(w.step(), StepOutcome::Ok);
    }
    let end = w.state();
    assert!((end.bodies[0].pos.z - Skeleton::neutral().pelvis_rest_height()).abs() < 0.1, "the humanoid keeps standing");
    start_z - end.object.pos.z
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

/// Grip welds (`TaskConfig::grip_weld_max_force_n`): palms 2 mm from a box, their arms opening a
/// little, hold it once welded, and drop it when they let go or when holding takes more than
/// the limit.
#[test]
fn welded_palms_hold_a_box_they_do_not_squeeze_until_they_let_go() {
    let open = -0.02;
    let (mut w, z0) = box_between_palms(open);
    assert!(drop_over(&mut w, z0, 240, |_| {}) > 0.3, "without a weld the box falls");

    let (mut w, _) = box_between_palms_with_gap(open, 0.06);
    assert_eq!(w.set_slot_grips(0, [true, true], 0.02, 300.0), [false, false], "a box 6 cm narrower is beyond a 2 cm reach");
    assert_eq!(w.set_slot_grips(0, [true, true], 0.1, 300.0), [true, true], "and within a 10 cm one");
    let (mut w, z0) = box_between_palms(open);
    assert_eq!(w.set_slot_grips(0, [false, true], 0.02, 300.0), [false, true], "only a holding hand is welded");
    assert_eq!(w.set_slot_grips(0, [true, true], 0.02, 300.0), [true, true]);
    let held = drop_over(&mut w, z0, 240, |w| assert_eq!(w.set_slot_grips(0, [true, true], 0.02, 300.0), [true, true], "a 1 kg box pulls far less than 300 N"));
    assert!(held < 0.05, "the welded box dropped {held} m (the arms sag under it by ~3 cm)");
    let c = w.contacts();
    assert!(c.label(0) && c.label(1), "welded hands count as touching the box");
    assert!(c.hand_force_n.iter().all(|&f| f > 0.0 && f < 300.0), "hand forces {:?}: the welds' pull", c.hand_force_n);
    let z1 = w.state().object.pos.z;
    let released = drop_over(&mut w, z1, 120, |w| assert_eq!(w.set_slot_grips(0, [false, false], 0.02, 300.0), [false, false]));
    assert!(released > 0.3, "the released box dropped only {released} m");
}

#[test]
fn a_weld_lets_go_when_holding_takes_more_than_its_limit() {
    // The box weighs 9.8 N, so two hands of at most 2 N each cannot hold it.
    let (mut w, z0) = box_between_palms(-0.02);
    assert_eq!(w.set_slot_grips(0, [true, true], 0.02, 2.0), [true, true]);
    assert_eq!(w.step(), StepOutcome::Ok);
    assert_eq!(w.set_slot_grips(0, [true, true], 0.02, 2.0), [false, false], "both welds pulled more than 2 N");
    // A slipped hand takes hold again only after the reference lets go.
    let dropped = drop_over(&mut w, z0, 240, |w| assert_eq!(w.set_slot_grips(0, [true, true], 0.02, 2.0), [false, false]));
    assert!(dropped > 0.3, "the box falls once the welds let go, dropped {dropped} m");
    let (mut w, _) = box_between_palms(-0.02);
    w.set_slot_grips(0, [true, true], 0.02, 2.0);
    w.step();
    w.set_slot_grips(0, [true, true], 0.02, 2.0);
    w.set_slot_grips(0, [false, false], 0.02, 2.0);
    assert_eq!(w.set_slot_grips(0, [true, true], 1.0, 2.0), [true, true], "after letting go a hand can take hold again");
}

/// Through the environments: with grip welds on, open-loop PD tracking of a reference that holds
/// a box 1 cm from each palm (hand labels on) keeps the box where the reference has it; with them
/// off it falls and the object rule ends the episode; with the hand labels off nothing is welded.
#[test]
fn tracking_with_grip_welds_keeps_a_held_box_where_the_reference_has_it() {
    use hoi_gpu::rl::track::{track_references, Controller};
    use hoi_gpu::sim::config::TaskConfig;
    use hoi_gpu::sim::vec_env::Reference;
    let (object, state) = box_held_at_touch(0.01);
    let skel = Skeleton::neutral();
    let start_z = state.object.pos.z;
    let reference = move |hands_on: bool| {
        let mut s = state.clone();
        s.contact[..2].fill(if hands_on { 1.0 } else { 0.0 });
        let task = TaskConfig::default();
        Arc::new(Reference {
            name: "held box".into(),
            states: vec![s; 60],
            humanoid: Arc::new(HumanoidDesc::from_skeleton(&skel)),
            body_shape: skel.shape,
            object: Some(Arc::new(object.clone())),
            geometry_code: vec![0.0; task.obs.geometry_code_dim],
        })
    };
    let welded = TaskConfig { grip_weld_max_force_n: 300.0, grip_weld_reach_m: 0.02, ..TaskConfig::default() };
    let runs = |task: &TaskConfig, hands_on: bool| track_references(&Controller::OpenLoop, &[reference(hands_on)], task, 1, 1).expect("track").remove(0);
    let (track, states) = runs(&welded, true);
    assert_eq!(track.termination, None, "the welded box is tracked to the end");
    let drop = start_z - states.last().expect("frames").object.pos.z;
    assert!(drop < 0.05, "the welded box dropped {drop} m");
    assert_eq!(track.sim_contacts.iter().map(|c| c.len()).collect::<Vec<_>>(), [1, 1], "both hands hold it throughout: {:?}", track.sim_contacts);
    for (task, hands_on, why) in [(&TaskConfig::default(), true, "welds off"), (&welded, false, "the reference's hands off the box")] {
        let (track, _) = runs(task, hands_on);
        assert!(track.termination.as_deref().is_some_and(|t| t.contains("object")), "{why}: the box should fall and end the episode, got {:?}", track.termination);
    }
}
