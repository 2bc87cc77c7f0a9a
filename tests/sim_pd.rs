//! The PD laws on a single pendulum: the soft-lock PD's static stiffness stays in the documented
//! window around kp across 2.6 decades of link mass (rapier's raw soft rows and motors are 10-20× softer, see `sim::pd`).

use glam::{Mat3, Vec3};
use hoi_gpu::sim::humanoid::JointGains;
use hoi_gpu::sim::pd::{self, PdMode};
use rapier3d::prelude::*;

/// Static sag (rad) of a point-ish mass `mass_kg` on a 0.2 m lever under gravity, hanging from a
/// fixed base by a ball joint with PD at kp, kd.
fn sag(mode: PdMode, kp: f32, kd: f32, mass_kg: f32) -> f32 {
    let mut w = PhysicsWorld::new();
    w.gravity = Vec3::new(0.0, 0.0, -9.81);
    w.integration_parameters.dt = 1.0 / 120.0;
    let base = w.insert_body(RigidBodyBuilder::fixed());
    let i = mass_kg * 0.01;
    let props = MassProperties::new(Vec3::new(0.2, 0.0, 0.0), mass_kg, Vec3::splat(i));
    let child = w.insert_body(RigidBodyBuilder::dynamic().additional_mass_properties(props));
    let gains = JointGains { stiffness: kp, damping: kd, torque_limit: 1e6, armature: 0.0 };
    let pivot = Mat3::from_diagonal(Vec3::new(i, i + mass_kg * 0.04, i + mass_kg * 0.04));
    let inertia = pd::reduced_inertia(Mat3::from_diagonal(Vec3::splat(1e6)), pivot);
    let (dt, substeps) = (w.integration_parameters.dt, w.integration_parameters.num_solver_iterations);
    for joint in pd::joints(mode, Vec3::ZERO, &gains, inertia, dt, substeps) {
        w.insert_impulse_joint(base, child, joint);
    }
    for _ in 0..360 {
        w.step();
    }
    w.bodies[child].rotation().to_scaled_axis().length()
}

#[test]
fn soft_lock_static_stiffness_is_near_kp_from_light_to_heavy_links() {
    // README and sim::pd document sag / (τ/kp) of 0.55-2.6 over these link masses (toes to trunk);
    // measured 2.58 / 1.16 / 0.553 / 0.720 / 1.15 / 2.43. The window allows 5 % beyond that.
    let mut ratios = Vec::new();
    for mass in [0.135, 0.3, 1.0, 3.0, 10.0, 60.0] {
        let ideal = mass * 9.81 * 0.2 / 800.0;
        ratios.push((mass, sag(PdMode::SoftLock, 800.0, 80.0, mass) / ideal));
    }
    for (mass, ratio) in ratios {
        assert!((0.53..=2.7).contains(&ratio), "{mass} kg: sag is {ratio}× the kp-only sag, outside the documented 0.55-2.6×");
    }
}

#[test]
fn rapier_motors_are_much_softer_than_kp() {
    let ideal = 9.81 * 0.2 / 800.0;
    let got = sag(PdMode::Motor, 800.0, 80.0, 1.0);
    assert!(got > 5.0 * ideal, "motor sag {got} rad vs kp's {ideal}: if rapier fixed its motors, revisit the PD choice");
}
