//! Physics world behaviour: standing under PD, passive drop, reset, contacts.

use hoi_gpu::motion::kinematics::SimState;
use hoi_gpu::motion::skeleton::{joint, Skeleton};
use hoi_gpu::sim::humanoid::HumanoidDesc;
use hoi_gpu::sim::mjcf;
use hoi_gpu::sim::pd::PdMode;
use hoi_gpu::sim::world::{StepOutcome, World};
use std::sync::Arc;

fn humanoid() -> Arc<HumanoidDesc> {
    let text = mjcf::write(&HumanoidDesc::from_skeleton(&Skeleton::neutral()));
    Arc::new(mjcf::read(&text).expect("our MJCF reads back"))
}

#[test]
fn pd_humanoid_stands_for_ten_seconds() {
    let mut w = World::new(humanoid(), None, PdMode::ImplicitMotor).expect("world");
    let rest = w.root_height();
    let (mut lo, mut hi) = (rest, rest);
    for _ in 0..1200 {
        assert_eq!(w.step(), StepOutcome::Ok);
        lo = lo.min(w.root_height());
        hi = hi.max(w.root_height());
    }
    println!("rest {rest} min {lo} max {hi}");
    assert!(rest - lo < 0.05 && hi - rest < 0.05, "root height in [{lo}, {hi}], rest {rest}");
    let c = w.contacts();
    assert!(c.floor & (1 << joint::LEFT_ANKLE) != 0 && c.floor & (1 << joint::RIGHT_ANKLE) != 0, "feet on the floor: {c:?}");
    assert_eq!(c.floor & (1 << joint::PELVIS), 0);
}
