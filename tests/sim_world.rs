//! Physics world behaviour: MJCF-built humanoid, passive drop, exact reset, determinism.

use hoi_gpu::motion::kinematics::SimState;
use hoi_gpu::motion::skeleton::Skeleton;
use hoi_gpu::sim::humanoid::HumanoidDesc;
use hoi_gpu::sim::mjcf;
use hoi_gpu::sim::pd::PdMode;
use hoi_gpu::geometry::objects;
use hoi_gpu::sim::world::{ObjectDesc, StepOutcome, World};
use glam::{Quat, Vec3};
use std::sync::Arc;

/// The humanoid as the simulator really gets it: written to MJCF and read back.
fn humanoid() -> Arc<HumanoidDesc> {
    let text = mjcf::write(&HumanoidDesc::from_skeleton(&Skeleton::neutral()));
    Arc::new(mjcf::read(&text).expect("our MJCF reads back"))
}

fn run(world: &mut World, steps: usize) -> Vec<SimState> {
    (0..steps)
        .map(|t| {
            let bend = Quat::from_rotation_y(0.3 * (t as f32 * 0.05).sin());
            let mut targets = vec![Quat::IDENTITY; 24];
            targets[16] = bend;
            targets[4] = bend;
            world.set_pd_targets(&targets);
            assert_eq!(world.step(), StepOutcome::Ok);
            world.state()
        })
        .collect()
}

#[test]
fn pd_humanoid_stands_upright_for_ten_seconds() {
    let mut w = World::new(humanoid(), None, PdMode::SoftLock).expect("world");
    let rest = w.root_height();
    let (mut lo, mut hi) = (rest, rest);
    for _ in 0..1200 {
        assert_eq!(w.step(), StepOutcome::Ok);
        lo = lo.min(w.root_height());
        hi = hi.max(w.root_height());
    }
    assert!(rest - lo < 0.05 && hi - rest < 0.05, "root height in [{lo}, {hi}] m, rest {rest} m");
    let c = w.contacts();
    assert!(c.touches_floor(7) && c.touches_floor(8) && !c.touches_floor(0), "both feet on the floor: {c:?}");
}

#[test]
fn passive_drop_comes_to_rest_on_the_floor_without_sinking() {
    let mut w = World::new(humanoid(), None, PdMode::SoftLock).expect("world");
    let mut s = w.rest_state().expect("rest");
    for b in &mut s.bodies {
        b.pos.z += 0.3;
    }
    w.reset(&s).expect("reset");
    let mut lowest = f32::MAX;
    for _ in 0..360 {
        assert_eq!(w.step(), StepOutcome::Ok);
        lowest = lowest.min(w.root_height());
    }
    let end = w.state();
    // The trunk rests; the PD limbs may still twitch against the floor.
    for j in [0, 3, 6, 9] {
        let v = end.bodies[j].lin_vel.length();
        assert!(v < 0.1, "trunk body {j} still moving at {v} m/s after 3 s");
    }
    // The pelvis sphere (radius 0.12 m) is the lowest the root can get without sinking.
    assert!(lowest > 0.11, "root sank to {lowest} m");
    assert!(end.bodies.iter().all(|b| b.pos.z > 0.0), "a body frame below the floor");
    assert_ne!(w.contacts().floor, 0, "lying on the floor");
}

#[test]
fn reset_reproduces_a_reference_state_exactly() {
    let h = humanoid();
    let mut a = World::new(h.clone(), None, PdMode::SoftLock).expect("world");
    let reference = run(&mut a, 40).pop().expect("states");
    assert!(reference.bodies.iter().any(|b| b.ang_vel.length() > 0.1), "a moving reference");
    let mut b = World::new(h, None, PdMode::SoftLock).expect("world");
    b.reset(&reference).expect("reset");
    let got = b.state();
    for (j, (g, r)) in got.bodies.iter().zip(&reference.bodies).enumerate() {
        assert_eq!((g.pos, g.rot), (r.pos, r.rot), "body {j} pose");
        assert!((g.ang_vel - r.ang_vel).length() < 1e-6, "body {j} angular velocity");
        assert!((g.lin_vel - r.lin_vel).length() < 1e-5, "body {j} velocity {} vs {}", g.lin_vel, r.lin_vel);
    }
}

#[test]
fn same_inputs_give_bit_identical_trajectories_on_1_and_2_threads() {
    let h = humanoid();
    let simulate = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        pool.install(|| {
            use rayon::prelude::*;
            (0..4)
                .into_par_iter()
                .map(|k| {
                    let mut w = World::new(h.clone(), None, PdMode::SoftLock).expect("world");
                    let mut s = w.rest_state().expect("rest");
                    s.bodies[0].ang_vel = Vec3::new(0.0, 0.2 * k as f32, 0.0);
                    w.reset(&s).expect("reset");
                    run(&mut w, 60)
                })
                .collect::<Vec<_>>()
        })
    };
    assert_eq!(simulate(1), simulate(2));
}

#[test]
fn dropped_catalogue_object_rests_on_the_floor() {
    let smallbox = hoi_gpu::geometry::objects::object("smallbox").expect("catalogue");
    let object = Arc::new(hoi_gpu::sim::world::ObjectDesc::from(&smallbox));
    let mut w = World::new(humanoid(), Some(object), PdMode::SoftLock).expect("world");
    let mut s = w.rest_state().expect("rest");
    s.object.pos = Vec3::new(1.0, 0.0, smallbox.rest_height() + 0.5);
    s.object.rot = Quat::from_rotation_z(0.3);
    w.reset(&s).expect("reset");
    for _ in 0..240 {
        assert_eq!(w.step(), StepOutcome::Ok);
    }
    let o = w.state().object;
    assert!((o.pos.z - smallbox.rest_height()).abs() < 0.01, "box centre at {} m, rests at {} m", o.pos.z, smallbox.rest_height());
    assert!(o.lin_vel.length() < 0.05, "box still moving at {}", o.lin_vel);
    let c = w.contacts();
    assert_eq!(c.object, 0, "nobody touches the box");
    assert!(c.object_floor, "the box touches the floor");
}

#[test]
fn environments_of_a_shared_world_keep_to_themselves() {
    let object = Some(Arc::new(ObjectDesc::from(&objects::object("smallbox").expect("catalogue"))));
    let mut alone = World::new(humanoid(), object.clone(), PdMode::SoftLock).expect("world");
    let mut shared = World::shared(vec![(humanoid(), object); 8], PdMode::SoftLock).expect("world");
    // Standing under PD. Solved together, rapier batches the joints of all eight humanoids into
    // 4-lane groups in another order than the one-humanoid world, so the two differ by more than
    // rounding (a bending, rocking humanoid drifts apart by centimetres within a second: chaos,
    // as a 1 µm shift of its root does too), but standing they agree to millimetres (2.5 mm over
    // these 2 s when written). Every slot reads its state relative to its own origin.
    let mut worst = 0.0f32;
    for t in 0..240 {
        assert_eq!(alone.step(), StepOutcome::Ok);
        shared.advance();
        let a = alone.state();
        for slot in 0..8 {
            assert_eq!(shared.outcome(slot), StepOutcome::Ok);
            let c = shared.slot_state(slot);
            assert_eq!(a.contact, c.contact, "step {t}, slot {slot}: contact labels");
            for (x, y) in a.bodies.iter().zip(&c.bodies).chain([(&a.object, &c.object)]) {
                worst = worst.max(x.pos.distance(y.pos));
            }
        }
    }
    assert!(worst < 1e-2, "a slot's humanoid or object moved {worst} m away from the one-humanoid world");
    // Slot 3 lifted into the air touches nothing while the others stand on the same floor:
    // their floor contacts must not show up in its labels, nor its absence in theirs.
    let mut lifted = shared.slot_state(3);
    for b in lifted.bodies.iter_mut() {
        b.pos.z += 0.5;
    }
    shared.reset_slot(3, (humanoid(), None), &lifted).expect("reset");
    for t in 0..5 {
        shared.advance();
        assert_eq!(shared.slot_contacts(3).floor, 0, "step {t}: slot 3 is in the air");
        for slot in (0..8).filter(|&s| s != 3) {
            assert_ne!(shared.slot_contacts(slot).floor, 0, "step {t}: slot {slot} stands on the floor");
        }
    }
}

/// How far (m) the small box slides on the floor from 2 m/s along +x, away from the humanoid.
fn slide_distance(object_floor_friction: f32) -> f32 {
    let object = Some(Arc::new(ObjectDesc::from(&objects::object("smallbox").expect("catalogue"))));
    let mut w = World::new(humanoid(), object, PdMode::SoftLock).expect("world");
    w.set_object_floor_friction(object_floor_friction).expect("friction");
    let mut start = w.rest_state().expect("rest");
    start.object.lin_vel = Vec3::new(2.0, 0.0, 0.0);
    w.reset(&start).expect("reset");
    for _ in 0..180 {
        assert_eq!(w.step(), StepOutcome::Ok);
    }
    w.state().object.pos.x - start.object.pos.x
}

#[test]
fn a_sliding_box_stops_where_its_floor_friction_says() {
    // Coulomb: a box sliding at v0 stops after v0² / (2 μ g).
    for mu in [1.0, 0.3] {
        let expected = 4.0 / (2.0 * mu * 9.81);
        let d = slide_distance(mu);
        assert!((d - expected).abs() < 0.25 * expected, "μ {mu}: slid {d} m, Coulomb says {expected} m");
    }
    let mut w = World::new(humanoid(), None, PdMode::SoftLock).expect("world");
    assert!(w.set_object_floor_friction(f32::NAN).is_err() && w.set_object_floor_friction(-0.1).is_err());
}
