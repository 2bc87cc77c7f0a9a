//! The tracking task's constants in one place: reward weights and exponent coefficients,
//! observation options, termination thresholds, action scale, episode length.
//!
//! `TaskConfig::default()` holds the values of PHYSICS.md (PHC's weights 0.5 / 0.3 / 0.1 / 0.1 and
//! coefficients 100 / 10 / 0.1 / 0.1, object coefficients 100 / 10 / 5 / 5, 0.5 m mean body
//! distance in evaluation, object keypoints 0.5 m, contact absent > 10 frames), except the
//! training body-distance rule: 0.5 m for any key joint, not PHYSICS.md's 0.25 m (see the field).
//! The method's paper does not print w_jc, the object weights or α; ours are marked "our choice"
//! below. A config file is JSON; missing fields take their defaults, unknown fields are an error.

use crate::motion::skeleton::{joint, NUM_JOINTS};
use anyhow::{bail, ensure, Context};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Weights of the four exp terms of one tracked thing (the humanoid's key joints or the object).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TermWeights {
    pub pos: f32,
    pub rot: f32,
    pub vel: f32,
    pub ang_vel: f32,
}

/// Coefficients k of exp(−k·err) for the same four terms. Units: 1/m² (position), 1/rad²
/// (rotation), s²/m² (velocity), s²/rad² (angular velocity), because every err is a mean SQUARED
/// error (see `sim::reward`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TermCoefficients {
    pub pos: f32,
    pub rot: f32,
    pub vel: f32,
    pub ang_vel: f32,
}

/// r = α·r_g + (1 − α)·r_obj (PHYSICS.md, "Reward").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Share of the humanoid term r_g; the object term gets 1 − α. Our choice: 0.5.
    pub alpha: f32,
    /// w_jp, w_jr, w_jv, w_jω (PHC: 0.5, 0.3, 0.1, 0.1).
    pub human: TermWeights,
    /// k of the humanoid terms (PHC: 100, 10, 0.1, 0.1).
    pub human_k: TermCoefficients,
    /// w_jc of the contact term (ĉ XNOR c). Our choice: 0.2.
    pub contact: f32,
    /// Weight of the grip term (ours, not the method's; 0 = off): for each guided hand the
    /// reference has on the object, its normal force on the object over `grip_force_n`, at most 1.
    pub grip: f32,
    /// Hand normal force (N) that earns the whole grip term.
    pub grip_force_n: f32,
    /// w_op, w_or, w_ov, w_oω. Our choice: PHC's split 0.5, 0.3, 0.1, 0.1.
    pub object: TermWeights,
    /// k of the object terms (PHYSICS.md: 100, 10, 5, 5).
    pub object_k: TermCoefficients,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            alpha: 0.5,
            human: TermWeights { pos: 0.5, rot: 0.3, vel: 0.1, ang_vel: 0.1 },
            human_k: TermCoefficients { pos: 100.0, rot: 10.0, vel: 0.1, ang_vel: 0.1 },
            contact: 0.2,
            grip: 0.0,
            grip_force_n: 30.0,
            object: TermWeights { pos: 0.5, rot: 0.3, vel: 0.1, ang_vel: 0.1 },
            object_k: TermCoefficients { pos: 100.0, rot: 10.0, vel: 5.0, ang_vel: 5.0 },
        }
    }
}

/// What the observation contains beyond the fixed blocks (see `sim::obs` for the layout).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ObsConfig {
    /// Append the subject's body-shape vector (height, leg, arm, width: 4 floats).
    pub body_shape: bool,
    /// n: future object frames q̂_{t+1..t+n} (position + 6D rotation each). Our choice: 10 (1/3 s).
    pub future_object_frames: usize,
    /// Length of the object geometry code Ĝ (a compressed BPS feature computed elsewhere).
    pub geometry_code_dim: usize,
    /// Normalised observations are clipped to ±clip (PHC: 5).
    pub clip: f32,
}

impl Default for ObsConfig {
    fn default() -> Self {
        ObsConfig { body_shape: true, future_object_frames: 10, geometry_code_dim: 64, clip: 5.0 }
    }
}

/// Early-termination thresholds (PHYSICS.md, "Early termination"; METRICS.md, tracking success).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TerminationConfig {
    /// Training: any key joint farther than this from its reference ends the episode (m).
    /// PHYSICS.md (PHC) has 0.25; ours is 0.5, the evaluation rule's distance: with 0.25 the
    /// rollouts stopped long before the states that end an evaluation from frame 0, and a
    /// tracker trained so held fewer test frames than its own zero action (11.2 % against
    /// open loop's 16.3 %; with 0.5 and the lower fixed noise of `PolicyConfig`: 18.7 %).
    pub train_body_dist_m: f32,
    /// Evaluation: the MEAN key-joint distance above this ends the episode (m).
    pub eval_mean_body_dist_m: f32,
    /// Evaluation: the object centroid farther than this from its reference ends it (m).
    pub eval_object_dist_m: f32,
    /// Mean distance of the posed object keypoints from their reference (m).
    pub object_keypoint_dist_m: f32,
    /// An expected body-object contact absent for MORE than this many consecutive policy frames.
    pub max_contact_absent_frames: u32,
    /// Bodies allowed to touch the floor (the feet: ankles and toes).
    pub floor_contact_bodies: Vec<usize>,
}

impl Default for TerminationConfig {
    fn default() -> Self {
        TerminationConfig {
            train_body_dist_m: 0.5,
            eval_mean_body_dist_m: 0.5,
            eval_object_dist_m: 0.25,
            object_keypoint_dist_m: 0.5,
            max_contact_absent_frames: 10,
            floor_contact_bodies: vec![joint::LEFT_ANKLE, joint::RIGHT_ANKLE, joint::LEFT_FOOT, joint::RIGHT_FOOT],
        }
    }
}

/// Everything the observation, reward and termination rules need.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TaskConfig {
    /// Bodies tracked by s_g, r_g and the body-distance termination. Default: all 24, because the
    /// generator's frame vector predicts every joint position (and the 22 rotations; the palms
    /// take their wrist's rotation).
    pub key_joints: Vec<usize>,
    /// Contact labels (DATA.md order: 0 left hand, 1 right hand, 2 left foot, 3 right foot) used for
    /// contact guidance (observation XNOR, reward w_jc, contact-loss termination). Default: the
    /// hands, the method's body-object contacts. Empty = the "without contact guidance" ablation.
    pub guided_contacts: Vec<usize>,
    pub reward: RewardConfig,
    pub obs: ObsConfig,
    pub termination: TerminationConfig,
    /// Policy action a ∈ [−1, 1] maps to a PD-target offset of a·scale from the reference (rad).
    pub action_scale_rad: f32,
    /// Episode length cap in policy steps (30 Hz).
    pub max_episode_steps: usize,
    /// PD targets lead the reference by this many frames: the policy's offsets apply to reference
    /// frame t + 1 + lead instead of t + 1 (clamped to the last frame). A PD law with zero target
    /// velocity lags a moving target by about kd/kp (0.1 s, 3 frames at PHC's gains), so the body
    /// falls behind a walking reference; leading by that much cancels most of the lag before any
    /// learning. Configs written before this field read as 0 (no lead), whatever the default.
    #[serde(default)]
    pub pd_target_lead_frames: usize,
    /// Grip reflex (ours, not the method's; 0 = off): while the reference holds the object with
    /// a hand, that hand's finger half (the palm joint) gets this much extra flexion toward the
    /// palm in its PD target, on top of the policy's offset. A flat hand block cannot lift a pole
    /// or a handle by friction on one face; curled, its two halves close around it.
    #[serde(default)]
    pub grip_curl_rad: f32,
    /// Friction coefficient between the object and the floor (physics of the task; every other
    /// pair keeps `mjcf::FRICTION`, 1.0). Furniture on a hard floor slides at about 0.2-0.5;
    /// with 1.0 a pushed 20 kg table needs ~200 N. Configs written before it read as 1.0.
    #[serde(default = "default_object_floor_friction")]
    pub object_floor_friction: f32,
    /// Grip welds (ours, not the method's; 0 = off): while the reference holds the object with
    /// a hand, that hand is welded to the object once it touches it, and lets go when the
    /// reference lets go or the weld pulls harder than this many newtons (`World::set_slot_grips`).
    /// The hand blocks have no fingers to close around what they hold. Configs written before
    /// this field read as 0 (off).
    #[serde(default)]
    pub grip_weld_max_force_n: f32,
    /// How near the object (m) a holding hand must come to be welded: a hand closes around
    /// what is within its fingers' reach, a flat block only touches faces.
    #[serde(default)]
    pub grip_weld_reach_m: f32,
}

fn default_object_floor_friction() -> f32 {
    crate::sim::mjcf::FRICTION
}

impl Default for TaskConfig {
    fn default() -> Self {
        TaskConfig {
            key_joints: (0..NUM_JOINTS).collect(),
            guided_contacts: vec![0, 1],
            reward: RewardConfig::default(),
            obs: ObsConfig::default(),
            termination: TerminationConfig::default(),
            action_scale_rad: std::f32::consts::PI,
            max_episode_steps: 300,
            pd_target_lead_frames: 0,
            grip_curl_rad: 0.0,
            object_floor_friction: default_object_floor_friction(),
            grip_weld_max_force_n: 0.0,
            grip_weld_reach_m: 0.0,
        }
    }
}

impl TaskConfig {
    /// Reads a JSON config (missing fields take defaults) and validates it.
    pub fn load(path: &Path) -> anyhow::Result<TaskConfig> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading task config {}", path.display()))?;
        let cfg: TaskConfig = serde_json::from_str(&text)
            .with_context(|| format!("parsing task config {} (JSON; see `hoi-gpu task config` for every field)", path.display()))?;
        cfg.validate().with_context(|| format!("invalid task config {}", path.display()))?;
        Ok(cfg)
    }

    /// Checks ranges and indices so the step functions can index without checks.
    pub fn validate(&self) -> anyhow::Result<()> {
        ensure!(!self.key_joints.is_empty(), "key_joints is empty: list at least one body index 0..{NUM_JOINTS}");
        check_indices("key_joints", &self.key_joints, NUM_JOINTS)?;
        check_indices("guided_contacts", &self.guided_contacts, 4)?;
        check_indices("termination.floor_contact_bodies", &self.termination.floor_contact_bodies, NUM_JOINTS)?;
        let r = &self.reward;
        ensure!((0.0..=1.0).contains(&r.alpha), "reward.alpha = {} must lie in [0, 1]", r.alpha);
        for (name, v) in [
            ("reward.contact", r.contact),
            ("reward.grip", r.grip),
            ("reward.human.pos", r.human.pos), ("reward.human.rot", r.human.rot),
            ("reward.human.vel", r.human.vel), ("reward.human.ang_vel", r.human.ang_vel),
            ("reward.object.pos", r.object.pos), ("reward.object.rot", r.object.rot),
            ("reward.object.vel", r.object.vel), ("reward.object.ang_vel", r.object.ang_vel),
            ("reward.human_k.pos", r.human_k.pos), ("reward.human_k.rot", r.human_k.rot),
            ("reward.human_k.vel", r.human_k.vel), ("reward.human_k.ang_vel", r.human_k.ang_vel),
            ("reward.object_k.pos", r.object_k.pos), ("reward.object_k.rot", r.object_k.rot),
            ("reward.object_k.vel", r.object_k.vel), ("reward.object_k.ang_vel", r.object_k.ang_vel),
        ] {
            ensure!(v.is_finite() && v >= 0.0, "{name} = {v} must be a finite number >= 0");
        }
        ensure!(r.grip_force_n.is_finite() && r.grip_force_n > 0.0, "reward.grip_force_n = {} must be a finite number > 0", r.grip_force_n);
        let t = &self.termination;
        for (name, v) in [
            ("termination.train_body_dist_m", t.train_body_dist_m),
            ("termination.eval_mean_body_dist_m", t.eval_mean_body_dist_m),
            ("termination.eval_object_dist_m", t.eval_object_dist_m),
            ("termination.object_keypoint_dist_m", t.object_keypoint_dist_m),
            ("obs.clip", self.obs.clip),
            ("action_scale_rad", self.action_scale_rad),
        ] {
            ensure!(v.is_finite() && v > 0.0, "{name} = {v} must be a finite number > 0");
        }
        ensure!(
            self.grip_curl_rad.is_finite() && (0.0..=std::f32::consts::FRAC_PI_2).contains(&self.grip_curl_rad),
            "grip_curl_rad = {} must lie in [0, π/2]",
            self.grip_curl_rad
        );
        ensure!(
            self.grip_weld_max_force_n.is_finite() && self.grip_weld_max_force_n >= 0.0,
            "grip_weld_max_force_n = {} must be a finite number >= 0",
            self.grip_weld_max_force_n
        );
        ensure!(
            self.grip_weld_reach_m.is_finite() && (0.0..=0.1).contains(&self.grip_weld_reach_m),
            "grip_weld_reach_m = {} must lie in [0, 0.1] (a hand's reach, m)",
            self.grip_weld_reach_m
        );
        ensure!(
            self.object_floor_friction.is_finite() && (0.0..=2.0).contains(&self.object_floor_friction),
            "object_floor_friction = {} must lie in [0, 2]",
            self.object_floor_friction
        );
        ensure!(self.obs.future_object_frames >= 1, "obs.future_object_frames must be at least 1 (q̂_{{t+1}} is always observed)");
        ensure!(self.max_episode_steps >= 1, "max_episode_steps must be at least 1");
        Ok(())
    }
}

/// Every index below `bound`, none twice.
fn check_indices(name: &str, indices: &[usize], bound: usize) -> anyhow::Result<()> {
    for (i, &j) in indices.iter().enumerate() {
        if j >= bound {
            bail!("{name}[{i}] = {j} is out of range: indices must be below {bound}");
        }
        if indices[..i].contains(&j) {
            bail!("{name} lists {j} twice");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_has_the_physics_md_values() {
        let c = TaskConfig::default();
        c.validate().expect("default config validates");
        assert_eq!(c.reward.human_k.pos, 100.0);
        assert_eq!(c.reward.object_k.vel, 5.0);
        assert_eq!(c.termination.max_contact_absent_frames, 10);
        assert_eq!(c.key_joints.len(), NUM_JOINTS);
    }

    #[test]
    fn partial_json_takes_defaults_and_unknown_fields_are_rejected() {
        let c: TaskConfig = serde_json::from_str(r#"{"reward": {"alpha": 0.7}, "guided_contacts": []}"#).expect("parses");
        assert_eq!(c.reward.alpha, 0.7);
        assert_eq!(c.reward.human.pos, 0.5);
        assert!(c.guided_contacts.is_empty());
        assert_eq!((c.grip_weld_max_force_n, c.grip_weld_reach_m), (0.0, 0.0), "configs from before grip welds have them off");
        assert!(serde_json::from_str::<TaskConfig>(r#"{"rewards": {}}"#).is_err());
    }

    #[test]
    fn validation_names_the_bad_field() {
        let c = TaskConfig { key_joints: vec![3, 24], ..TaskConfig::default() };
        let e = c.validate().expect_err("24 is out of range");
        assert!(format!("{e}").contains("key_joints[1] = 24"), "{e}");
        let c = TaskConfig { guided_contacts: vec![1, 1], ..TaskConfig::default() };
        assert!(format!("{}", c.validate().expect_err("duplicate")).contains("twice"));
        let mut c = TaskConfig::default();
        c.reward.alpha = 1.5;
        assert!(format!("{}", c.validate().expect_err("alpha")).contains("alpha"));
        for curl in [-0.1, 2.0, f32::NAN] {
            let c = TaskConfig { grip_curl_rad: curl, ..TaskConfig::default() };
            assert!(format!("{}", c.validate().expect_err("curl")).contains("grip_curl_rad"), "{curl}");
        }
        for force in [-1.0, f32::INFINITY, f32::NAN] {
            let c = TaskConfig { grip_weld_max_force_n: force, ..TaskConfig::default() };
            assert!(format!("{}", c.validate().expect_err("force")).contains("grip_weld_max_force_n"), "{force}");
        }
        for reach in [-0.01, 0.5, f32::NAN] {
            let c = TaskConfig { grip_weld_reach_m: reach, ..TaskConfig::default() };
            assert!(format!("{}", c.validate().expect_err("reach")).contains("grip_weld_reach_m"), "{reach}");
        }
    }
}
