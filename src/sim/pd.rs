//! PD control of the humanoid's 23 ball joints toward target local rotations.
//!
//! Every joint is a rigid spherical impulse joint (the anchor never stretches) plus the PD law,
//! one of three kinds, all from the same gains (N·m/rad, N·m·s/rad):
//! - [`PdMode::SoftLock`] (default): a second joint between the same bodies that locks the three
//!   angular axes with rapier's constraint softness (natural frequency, damping ratio), which the
//!   solver treats per row as a mass-normalised spring. ω and ζ are chosen from kp, kd and the
//!   joint's reduced rest inertia ([`soft_lock_spring`]) so that the static stiffness is near kp.
//!   Solved implicitly with the contacts: no torque limit (locked rows have no force bound).
//! - [`PdMode::Motor`]: rapier's joint motors (`MotorModel::ForceBased`) on the three angular axes,
//!   with the per-axis torque limits.
//! - [`PdMode::ExplicitTorque`]: τ = −kp·log(q_local·target⁻¹) − kd·(ω_child − ω_parent), clamped to
//!   the torque limits, as external torques every sub-step (physics dt / `substeps`).
//!
//! Why SoftLock (measured with rapier 0.36, 120 Hz, 4 solver sub-steps; tests/sim_pd.rs):
//! - static sag of a pendulum (0.2 m lever, kp 800, kd 80) relative to τ/kp, for link masses
//!   0.135 / 0.3 / 1 / 3 / 10 / 60 kg: SoftLock 2.6 / 1.2 / 0.55 / 0.7 / 1.2 / 2.4 ×, Motor 70 / 32 /
//!   10 / 3.9 / 1.7 / 1.0 ×: motors are far too soft on light links (feet, toes, hands), so the
//!   standing humanoid folds at the ankles and falls within 2 s; with SoftLock it stands 10 s.
//! - explicit torques need kd·h/I < 2 on the 0.14 kg toes and 0.2 kg hands: the humanoid falls with
//!   1, 4 and 16 sub-steps and stands only with 64 (7.7 kHz), at ~35× the cost per 120 Hz step.
//!
//! In all three the target enters through the parent-side joint frame (`local_frame1 = offset ·
//! target`), so the law drives `target⁻¹ · q_local` to identity on all three axes at once.

use super::humanoid::JointGains;
use anyhow::{bail, Result};
use glam::{Mat3, Quat, Vec3};
use rapier3d::prelude::{GenericJoint, GenericJointBuilder, JointAxesMask, JointAxis, MotorModel, Pose, SphericalJointBuilder, SpringCoefficients};

/// How PD torques are produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum PdMode {
    /// Soft locked angular constraints (default).
    #[default]
    SoftLock,
    /// rapier joint motors, ForceBased.
    Motor,
    /// Explicit torques, recomputed on each of `substeps` physics sub-steps per 120 Hz step.
    ExplicitTorque { substeps: u32 },
    /// No PD: the humanoid's bodies are kinematic and move along the reference exactly, and the
    /// object alone is simulated. A perfect tracker of the body, to see what the reference's own
    /// hand placements do to the object in physics (`track --kinematic-body`).
    Kinematic,
}

impl PdMode {
    /// Parses `soft`, `motor`, `explicit:N` (N sub-steps per physics step, 1..=64) or
    /// `kinematic`.
    pub fn parse(s: &str) -> Result<PdMode> {
        match s {
            "soft" => return Ok(PdMode::SoftLock),
            "motor" => return Ok(PdMode::Motor),
            "kinematic" => return Ok(PdMode::Kinematic),
            _ => {}
        }
        if let Some(n) = s.strip_prefix("explicit:") {
            if let Ok(substeps @ 1..=64) = n.parse::<u32>() {
                return Ok(PdMode::ExplicitTorque { substeps });
            }
        }
        bail!("PD mode {s:?} is not `soft`, `motor`, `explicit:N` with N sub-steps in 1..=64 or `kinematic`")
    }

    /// rapier steps per 120 Hz physics step.
    pub fn substeps(self) -> u32 {
        match self {
            PdMode::ExplicitTorque { substeps } => substeps,
            _ => 1,
        }
    }
}

const ANGULAR_AXES: [JointAxis; 3] = [JointAxis::AngX, JointAxis::AngY, JointAxis::AngZ];

/// The joints between a body at `anchor` (in its parent's frame) and its parent: the rigid ball
/// joint, and for [`PdMode::SoftLock`] the soft angular lock. `reduced_inertia` (kg·m²) is
/// [`reduced_inertia`] of the pair. The joint that carries the PD target is the last one.
pub fn joints(mode: PdMode, anchor: Vec3, gains: &JointGains, reduced_inertia: f32, dt: f32, substeps: usize) -> Vec<GenericJoint> {
    let mut ball = SphericalJointBuilder::new().local_anchor1(anchor).local_anchor2(Vec3::ZERO).contacts_enabled(false);
    match mode {
        PdMode::Motor => {
            for axis in ANGULAR_AXES {
                ball = ball
                    .motor_model(axis, MotorModel::ForceBased)
                    .motor_position(axis, 0.0, gains.stiffness, gains.damping)
                    .motor_max_force(axis, gains.torque_limit);
            }
            vec![ball.build().into()]
        }
        // A kinematic humanoid keeps its joints only as records: rapier skips the joints of
        // two bodies that are not dynamic.
        PdMode::ExplicitTorque { .. } | PdMode::Kinematic => vec![ball.build().into()],
        PdMode::SoftLock => {
            let lock = GenericJointBuilder::new(JointAxesMask::ANG_AXES)
                .local_anchor1(anchor)
                .local_anchor2(Vec3::ZERO)
                .contacts_enabled(false)
                .softness(soft_lock_spring(gains, reduced_inertia, dt, substeps))
                .build();
            vec![ball.build().into(), lock]
        }
    }
}

/// Softness of an angular lock whose static stiffness is kp on a row of projected inertia `inertia`.
///
/// rapier solves a soft row in each of its `substeps` sub-steps (length h) and then removes the
/// bias velocity in a stabilisation pass, so the spring's static stiffness is not m·ω² but, with
/// x = h·ω (measured with pendulums and fitted, within ~30 %):
/// k = m·x² / (h·dt·(x² + 2ζx + 1)). We solve that for ω with the damping ratio ζ derived from
/// the gains, ζ = kd / (2√(kp·m)), clamped to [0.1, 1]; gains beyond what a rigid row gives
/// (k → m/(h·dt)) get a near-rigid row.
pub fn soft_lock_spring(gains: &JointGains, inertia: f32, dt: f32, substeps: usize) -> SpringCoefficients<f32> {
    let h = dt / substeps as f32;
    let zeta = (gains.damping / (2.0 * (gains.stiffness * inertia).sqrt())).clamp(0.1, 1.0);
    let a = gains.stiffness * h * dt / inertia;
    let x = if a < 0.99 { (zeta * a + (zeta * zeta * a * a + a * (1.0 - a)).sqrt()) / (1.0 - a) } else { 1.0e3 };
    SpringCoefficients { natural_frequency: x / h / std::f32::consts::TAU, damping_ratio: zeta }
}

/// Static stiffness (N·m/rad) of a soft angular row in rapier, the model [`soft_lock_spring`] inverts.
pub fn soft_lock_stiffness(spring: &SpringCoefficients<f32>, inertia: f32, dt: f32, substeps: usize) -> f32 {
    let h = dt / substeps as f32;
    let x = h * spring.natural_frequency * std::f32::consts::TAU;
    inertia * x * x / (h * dt * (x * x + 2.0 * spring.damping_ratio * x + 1.0))
}

/// Reduced rotational inertia of two bodies about a joint (kg·m²): the inverse of the mean over
/// axes of I_parent⁻¹ + I_child⁻¹, i.e. what rapier's angular rows see at rest.
pub fn reduced_inertia(parent: Mat3, child: Mat3) -> f32 {
    let inv = parent.inverse() + child.inverse();
    3.0 / (inv.x_axis.x + inv.y_axis.y + inv.z_axis.z)
}

/// Parent-side joint frame that makes `target` (local rotation, parent → child) the motors' zero.
pub fn target_frame(anchor: Vec3, target: Quat) -> Pose {
    Pose::from_parts(anchor, target.normalize())
}

/// Explicit PD torque on the child (world frame; the parent receives the opposite), clamped per
/// axis of the parent's frame to the torque limit.
pub fn explicit_torque(g: &JointGains, parent_rot: Quat, child_rot: Quat, parent_angvel: Vec3, child_angvel: Vec3, target: Quat) -> Vec3 {
    let local = parent_rot.conjugate() * child_rot;
    let mut err = local * target.conjugate();
    if err.w < 0.0 {
        err = -err;
    }
    let rel_angvel = parent_rot.conjugate() * (child_angvel - parent_angvel);
    let tau_parent = -g.stiffness * err.to_scaled_axis() - g.damping * rel_angvel;
    parent_rot * tau_parent.clamp(Vec3::splat(-g.torque_limit), Vec3::splat(g.torque_limit))
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: JointGains = JointGains { stiffness: 800.0, damping: 80.0, torque_limit: 400.0, armature: 0.0 };

    #[test]
    fn explicit_torque_is_a_spring_toward_the_target() {
        let parent = Quat::from_rotation_z(0.7);
        let target = Quat::from_rotation_x(0.3);
        // Child 0.1 rad past the target about the parent's x axis: restoring torque -kp·0.1 about it.
        let child = parent * Quat::from_rotation_x(0.4);
        let tau = explicit_torque(&G, parent, child, Vec3::ZERO, Vec3::ZERO, target);
        let expected = parent * Vec3::new(-80.0, 0.0, 0.0);
        assert!((tau - expected).length() < 1e-2, "{tau} vs {expected}");
        // Relative spin only: pure damping.
        let w = Vec3::new(0.0, 1.0, 0.0);
        let damp = explicit_torque(&G, parent, parent * target, w, w * 3.0, target);
        assert!((damp + G.damping * 2.0 * w).length() < 1e-3);
        // Saturation.
        let big = explicit_torque(&G, Quat::IDENTITY, Quat::from_rotation_y(1.5), Vec3::ZERO, Vec3::ZERO, Quat::IDENTITY);
        assert!((big.y + G.torque_limit).abs() < 1e-3);
    }

    #[test]
    fn soft_lock_spring_reproduces_the_gains() {
        let (i, g) = (0.05, JointGains { stiffness: 800.0, damping: 80.0, torque_limit: 400.0, armature: 0.0 });
        let s = soft_lock_spring(&g, i, 1.0 / 120.0, 4);
        assert!((soft_lock_stiffness(&s, i, 1.0 / 120.0, 4) - g.stiffness).abs() < 1e-2 * g.stiffness);
        let r = reduced_inertia(Mat3::from_diagonal(Vec3::splat(0.1)), Mat3::from_diagonal(Vec3::splat(0.1)));
        assert!((r - 0.05).abs() < 1e-7, "two equal bodies halve the inertia: {r}");
    }

    #[test]
    fn parse_modes() {
        assert_eq!(PdMode::parse("soft").expect("valid"), PdMode::SoftLock);
        assert_eq!(PdMode::parse("motor").expect("valid"), PdMode::Motor);
        assert_eq!(PdMode::parse("explicit:8").expect("valid"), PdMode::ExplicitTorque { substeps: 8 });
        assert_eq!(PdMode::parse("kinematic").expect("valid"), PdMode::Kinematic);
        assert!(PdMode::parse("explicit:0").is_err() && PdMode::parse("pd").is_err());
    }
}
