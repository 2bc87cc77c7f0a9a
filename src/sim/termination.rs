//! Early termination (PHYSICS.md, "Early termination"; METRICS.md, tracking success), with the
//! reason an episode ended.
//!
//! Training rules, checked in this order:
//! - a non-finite simulated state (explosion): always;
//! - standard: a key joint farther than `train_body_dist_m` from its reference, or a floor contact
//!   of a body outside `floor_contact_bodies` (the feet);
//! - interaction: the mean distance of the object keypoints, posed by the simulated and by the
//!   reference object state, above `object_keypoint_dist_m`; or an expected contact of a guided
//!   label absent for more than `max_contact_absent_frames` consecutive checks.
//!
//! Evaluation rules (the tracking-success definition of METRICS.md): the MEAN key-joint distance
//! above `eval_mean_body_dist_m`, or the object centroid farther than `eval_object_dist_m`.
//!
//! Every threshold is strict: a distance equal to it does not terminate.

use super::config::TaskConfig;
use super::obs::{expects_contact, Contacts};
use crate::motion::kinematics::{BodyState, SimState};
use glam::Vec3;
use std::fmt;

/// Which rule set applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    Training,
    Evaluation,
}

/// Why an episode ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Termination {
    /// A position, rotation or velocity of the simulated state is NaN or infinite.
    NonFinite,
    /// Training: key joint `body` is `dist_m` from its reference.
    BodyTooFar { body: usize, dist_m: f32 },
    /// Training: `body` (not a foot) touches the floor.
    FloorContact { body: usize },
    /// Training: the object keypoints are `mean_dist_m` from their reference on average.
    ObjectKeypointsTooFar { mean_dist_m: f32 },
    /// Training: contact label `label` was expected but absent for `frames` consecutive checks.
    ContactLost { label: usize, frames: u32 },
    /// Evaluation: the key joints are `mean_dist_m` from their references on average.
    MeanBodyTooFar { mean_dist_m: f32 },
    /// Evaluation: the object centroid is `dist_m` from its reference.
    ObjectTooFar { dist_m: f32 },
}

impl Termination {
    /// Short snake_case name for logs and JSON.
    pub fn name(&self) -> &'static str {
        match self {
            Termination::NonFinite => "non_finite",
            Termination::BodyTooFar { .. } => "body_too_far",
            Termination::FloorContact { .. } => "floor_contact",
            Termination::ObjectKeypointsTooFar { .. } => "object_keypoints_too_far",
            Termination::ContactLost { .. } => "contact_lost",
            Termination::MeanBodyTooFar { .. } => "mean_body_too_far",
            Termination::ObjectTooFar { .. } => "object_too_far",
        }
    }
}

impl fmt::Display for Termination {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use crate::motion::features::CONTACT_NAMES;
        use crate::motion::skeleton::JOINT_NAMES;
        match *self {
            Termination::NonFinite => write!(f, "the simulated state is not finite"),
            Termination::BodyTooFar { body, dist_m } => write!(f, "{} is {dist_m:.3} m from its reference", JOINT_NAMES[body]),
            Termination::FloorContact { body } => write!(f, "{} touches the floor", JOINT_NAMES[body]),
            Termination::ObjectKeypointsTooFar { mean_dist_m } => write!(f, "object keypoints are {mean_dist_m:.3} m from their reference"),
            Termination::ContactLost { label, frames } => write!(f, "{} contact absent for {frames} frames", CONTACT_NAMES[label]),
            Termination::MeanBodyTooFar { mean_dist_m } => write!(f, "bodies are {mean_dist_m:.3} m from their reference on average"),
            Termination::ObjectTooFar { dist_m } => write!(f, "object is {dist_m:.3} m from its reference"),
        }
    }
}

/// The 8 corners of an axis-aligned box in the object's rest frame (keypoints for the interaction
/// rule), from its minimum and maximum corner (m).
pub fn box_corners(min: Vec3, max: Vec3) -> [Vec3; 8] {
    std::array::from_fn(|i| {
        Vec3::new(
            if i & 1 == 0 { min.x } else { max.x },
            if i & 2 == 0 { min.y } else { max.y },
            if i & 4 == 0 { min.z } else { max.z },
        )
    })
}

/// Mean distance between `keypoints` (object rest frame) posed by `sim` and by `reference` (m);
/// 0 for no keypoints.
pub fn keypoint_deviation(keypoints: &[Vec3], sim: &BodyState, reference: &BodyState) -> f32 {
    if keypoints.is_empty() {
        return 0.0;
    }
    let sum: f32 = keypoints
        .iter()
        .map(|&k| (sim.pos + sim.rot * k).distance(reference.pos + reference.rot * k))
        .sum();
    sum / keypoints.len() as f32
}

/// Per-episode memory of the rules: how long each contact label has been expected but absent.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TerminationState {
    contact_absent_frames: [u32; 4],
}

impl TerminationState {
    /// Fresh state for a new episode.
    pub fn new() -> TerminationState {
        TerminationState::default()
    }

    /// Consecutive checks contact label `label` has been expected but absent.
    pub fn contact_absent_frames(&self, label: usize) -> u32 {
        self.contact_absent_frames[label]
    }

    /// Advances the contact counters by one policy step and applies the rules of `mode` to the
    /// simulated state `sim` (contacts measured there) against `reference` (the same frame).
    /// `object_keypoints` are in the object's rest frame (e.g. [`box_corners`]); none disables the
    /// keypoint rule. Call once per policy step.
    pub fn check(
        &mut self,
        cfg: &TaskConfig,
        mode: Mode,
        sim: &SimState,
        contacts: &Contacts,
        reference: &SimState,
        object_keypoints: &[Vec3],
    ) -> Option<Termination> {
        self.count_absent_contacts(cfg, contacts, reference);
        if !state_is_finite(sim) {
            return Some(Termination::NonFinite);
        }
        match mode {
            Mode::Training => self.training_rules(cfg, sim, contacts, reference, object_keypoints),
            Mode::Evaluation => evaluation_rules(cfg, sim, reference),
        }
    }

    fn count_absent_contacts(&mut self, cfg: &TaskConfig, contacts: &Contacts, reference: &SimState) {
        for &label in &cfg.guided_contacts {
            let missing = expects_contact(reference, label) && !contacts.label(label);
            let n = &mut self.contact_absent_frames[label];
            *n = if missing { *n + 1 } else { 0 };
        }
    }

    fn training_rules(&self, cfg: &TaskConfig, sim: &SimState, contacts: &Contacts, reference: &SimState, keypoints: &[Vec3]) -> Option<Termination> {
        let t = &cfg.termination;
        for &j in &cfg.key_joints {
            let dist_m = sim.bodies[j].pos.distance(reference.bodies[j].pos);
            if dist_m > t.train_body_dist_m {
                return Some(Termination::BodyTooFar { body: j, dist_m });
            }
        }
        if let Some(body) = (0..sim.bodies.len()).find(|&b| contacts.touches_floor(b) && !t.floor_contact_bodies.contains(&b)) {
            return Some(Termination::FloorContact { body });
        }
        let mean_dist_m = keypoint_deviation(keypoints, &sim.object, &reference.object);
        if mean_dist_m > t.object_keypoint_dist_m {
            return Some(Termination::ObjectKeypointsTooFar { mean_dist_m });
        }
        cfg.guided_contacts.iter().find_map(|&label| {
            let frames = self.contact_absent_frames[label];
            (frames > t.max_contact_absent_frames).then_some(Termination::ContactLost { label, frames })
        })
    }
}

fn evaluation_rules(cfg: &TaskConfig, sim: &SimState, reference: &SimState) -> Option<Termination> {
    let t = &cfg.termination;
    let total: f32 = cfg.key_joints.iter().map(|&j| sim.bodies[j].pos.distance(reference.bodies[j].pos)).sum();
    let mean_dist_m = total / cfg.key_joints.len().max(1) as f32;
    if mean_dist_m > t.eval_mean_body_dist_m {
        return Some(Termination::MeanBodyTooFar { mean_dist_m });
    }
    let dist_m = sim.object.pos.distance(reference.object.pos);
    (dist_m > t.eval_object_dist_m).then_some(Termination::ObjectTooFar { dist_m })
}

/// Whether every body and the object have finite positions, rotations and velocities.
pub fn state_is_finite(s: &SimState) -> bool {
    let finite = |b: &BodyState| b.pos.is_finite() && b.rot.is_finite() && b.lin_vel.is_finite() && b.ang_vel.is_finite();
    s.bodies.iter().all(finite) && finite(&s.object)
}
