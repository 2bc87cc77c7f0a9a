//! PD control of the humanoid's 23 ball joints toward target local rotations.
//!
//! Two laws, same gains (N·m/rad, N·m·s/rad) and per-axis torque limits:
//! - [`PdMode::ImplicitMotor`]: rapier's joint motors (`MotorModel::ForceBased`) on the three
//!   angular axes of each spherical impulse joint, solved implicitly with the constraints. The
//!   target is put into the joint's parent-side frame (`local_frame1 = offset · target`), so the
//!   motors drive the relative rotation `target⁻¹ · q_local` to identity on all three axes at once,
//!   exact for any 3-axis target (rapier reads the per-axis error as 2·asin of the error
//!   quaternion's imaginary part).
//! - [`PdMode::ExplicitTorque`]: τ = −kp·log(q_local·target⁻¹) − kd·(ω_child − ω_parent), applied as
//!   external torques every sub-step (physics dt / `substeps`).
//!
//! The default is the implicit motor: it is stable at PHC gains at 120 Hz, where explicit torques
//! need many sub-steps (each a full rapier step); see the measurements in the crate README.

use super::humanoid::JointGains;
use anyhow::{bail, Result};
use glam::{Quat, Vec3};
use rapier3d::prelude::{GenericJoint, JointAxis, MotorModel, Pose, SphericalJointBuilder};

/// How PD torques are produced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PdMode {
    /// rapier joint motors, implicit (default).
    ImplicitMotor,
    /// Explicit torques, recomputed on each of `substeps` physics sub-steps per 120 Hz step.
    ExplicitTorque { substeps: u32 },
}

impl Default for PdMode {
    fn default() -> Self {
        PdMode::ImplicitMotor
    }
}

impl PdMode {
    /// Parses `implicit` or `explicit:N` (N sub-steps per physics step, 1..=64).
    pub fn parse(s: &str) -> Result<PdMode> {
        if s == "implicit" {
            return Ok(PdMode::ImplicitMotor);
        }
        if let Some(n) = s.strip_prefix("explicit:") {
            if let Ok(substeps @ 1..=64) = n.parse::<u32>() {
                return Ok(PdMode::ExplicitTorque { substeps });
            }
        }
        bail!("PD mode {s:?} is not `implicit` or `explicit:N` with N sub-steps in 1..=64")
    }

    /// rapier steps per 120 Hz physics step.
    pub fn substeps(self) -> u32 {
        match self {
            PdMode::ImplicitMotor => 1,
            PdMode::ExplicitTorque { substeps } => substeps,
        }
    }
}

const ANGULAR_AXES: [JointAxis; 3] = [JointAxis::AngX, JointAxis::AngY, JointAxis::AngZ];

/// The spherical joint for a body at `anchor` in its parent's frame, with motors when implicit.
pub fn ball_joint(mode: PdMode, anchor: Vec3, gains: &JointGains) -> GenericJoint {
    let mut b = SphericalJointBuilder::new().local_anchor1(anchor).local_anchor2(Vec3::ZERO).contacts_enabled(false);
    if mode == PdMode::ImplicitMotor {
        for axis in ANGULAR_AXES {
            b = b
                .motor_model(axis, MotorModel::ForceBased)
                .motor_position(axis, 0.0, gains.stiffness, gains.damping)
                .motor_max_force(axis, gains.torque_limit);
        }
    }
    b.build().into()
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

    const G: JointGains = JointGains { stiffness: 800.0, damping: 80.0, torque_limit: 400.0 };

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
    fn parse_modes() {
        assert_eq!(PdMode::parse("implicit").expect("valid"), PdMode::ImplicitMotor);
        assert_eq!(PdMode::parse("explicit:8").expect("valid"), PdMode::ExplicitTorque { substeps: 8 });
        assert!(PdMode::parse("explicit:0").is_err() && PdMode::parse("pd").is_err());
    }
}
