//! The tracking reward r = α·r_g + (1 − α)·r_obj (PHYSICS.md, "Reward").
//!
//! r_g  = w_jp·exp(−k_jp·e_p) + w_jr·exp(−k_jr·e_r) + w_jv·exp(−k_jv·e_v) + w_jω·exp(−k_jω·e_ω) + w_jc·x
//! r_obj = w_op·exp(−k_op·e_op) + w_or·exp(−k_or·e_or) + w_ov·exp(−k_ov·e_ov) + w_oω·exp(−k_oω·e_oω)
//!
//! Every error e is a MEAN SQUARED error, as in PHC: for vectors the mean over the tracked bodies
//! and the three axes of the squared difference (so e_p = Σ_k ‖p̂_k − p_k‖² / (3K), m²); for
//! rotations the mean over bodies of the squared geodesic angle of q̂ ⊖ q (rad²). The object is one
//! body (e_op = ‖p̂_o − p_o‖² / 3). With k = 100 a uniform 5 cm body error gives exp(−0.083) ≈ 0.92
//! per term weight; the norm instead would give exp(−5). x is the fraction of guided contact labels
//! where the measured contact equals the reference's (ĉ XNOR c); with no guided labels the contact
//! term is 0. The optional grip term (ours) adds w_grip·g to r_g, g the mean over the guided hand
//! labels the reference has in contact of min(1, F / grip_force_n), F the hand's normal force on
//! the object (0 when the reference has no hand on it): holding a box up takes a squeeze.
//!
//! Inputs are the state reached after the policy step (t+1), the contacts measured there, and the
//! reference frame t+1. A non-finite simulated state (an explosion, which also terminates the
//! episode) earns 0 in every term, so no NaN reaches the returns.

use super::config::{TaskConfig, TermCoefficients, TermWeights};
use super::obs::{expects_contact, Contacts};
use super::termination::state_is_finite;
use crate::motion::kinematics::{BodyState, SimState};
use crate::motion::rotation::geodesic_angle;

/// Every weighted term (each between 0 and its weight) and the sums, for logging.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RewardTerms {
    pub body_pos: f32,
    pub body_rot: f32,
    pub body_vel: f32,
    pub body_ang_vel: f32,
    pub contact: f32,
    pub grip: f32,
    pub obj_pos: f32,
    pub obj_rot: f32,
    pub obj_vel: f32,
    pub obj_ang_vel: f32,
    /// r_g: the six humanoid terms.
    pub human: f32,
    /// r_obj: the four object terms.
    pub object: f32,
    /// α·r_g + (1 − α)·r_obj.
    pub total: f32,
}

impl RewardTerms {
    /// Every field with a snake_case name, terms first then sums (for logs and curves).
    pub fn named(&self) -> [(&'static str, f32); 13] {
        [
            ("body_pos", self.body_pos),
            ("body_rot", self.body_rot),
            ("body_vel", self.body_vel),
            ("body_ang_vel", self.body_ang_vel),
            ("contact", self.contact),
            ("grip", self.grip),
            ("obj_pos", self.obj_pos),
            ("obj_rot", self.obj_rot),
            ("obj_vel", self.obj_vel),
            ("obj_ang_vel", self.obj_ang_vel),
            ("human", self.human),
            ("object", self.object),
            ("total", self.total),
        ]
    }
}

/// Mean squared errors of one tracked group: position (m²), rotation (rad²), velocity (m²/s²),
/// angular velocity (rad²/s²).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TrackingErrors {
    pub pos: f32,
    pub rot: f32,
    pub vel: f32,
    pub ang_vel: f32,
}

impl TrackingErrors {
    /// Mean squared errors of `sim` against `reference`, over the pairs given.
    pub fn of<'a>(pairs: impl ExactSizeIterator<Item = (&'a BodyState, &'a BodyState)>) -> TrackingErrors {
        let n = pairs.len().max(1) as f32;
        let mut e = TrackingErrors::default();
        for (s, r) in pairs {
            e.pos += (r.pos - s.pos).length_squared();
            e.rot += geodesic_angle(r.rot, s.rot).powi(2);
            e.vel += (r.lin_vel - s.lin_vel).length_squared();
            e.ang_vel += (r.ang_vel - s.ang_vel).length_squared();
        }
        TrackingErrors { pos: e.pos / (3.0 * n), rot: e.rot / n, vel: e.vel / (3.0 * n), ang_vel: e.ang_vel / (3.0 * n) }
    }

    /// w·exp(−k·e) for each of the four terms: (pos, rot, vel, ang_vel).
    fn weighted(&self, w: &TermWeights, k: &TermCoefficients) -> [f32; 4] {
        [
            w.pos * (-k.pos * self.pos).exp(),
            w.rot * (-k.rot * self.rot).exp(),
            w.vel * (-k.vel * self.vel).exp(),
            w.ang_vel * (-k.ang_vel * self.ang_vel).exp(),
        ]
    }
}

/// Fraction of guided contact labels whose measured contact matches the reference (0 if none).
pub fn contact_agreement(cfg: &TaskConfig, contacts: &Contacts, reference: &SimState) -> f32 {
    if cfg.guided_contacts.is_empty() {
        return 0.0;
    }
    let matching = cfg.guided_contacts.iter().filter(|&&l| expects_contact(reference, l) == contacts.label(l)).count();
    matching as f32 / cfg.guided_contacts.len() as f32
}

/// Mean over the guided hand labels the reference has on the object of min(1, F / grip_force_n)
/// (0 if it has none there).
pub fn grip_fraction(cfg: &TaskConfig, contacts: &Contacts, reference: &SimState) -> f32 {
    let held = cfg.guided_contacts.iter().copied().filter(|&l| l < 2 && expects_contact(reference, l));
    let (count, pressed) = held.fold((0, 0.0), |(n, sum), l| (n + 1, sum + (contacts.hand_force_n[l] / cfg.reward.grip_force_n).min(1.0)));
    if count == 0 {
        0.0
    } else {
        pressed / count as f32
    }
}

/// The reward of the simulated state `sim` (with measured `contacts`) against `reference`.
pub fn reward(cfg: &TaskConfig, sim: &SimState, contacts: &Contacts, reference: &SimState) -> RewardTerms {
    if !state_is_finite(sim) {
        return RewardTerms::default();
    }
    let r = &cfg.reward;
    let body = TrackingErrors::of(cfg.key_joints.iter().map(|&j| (&sim.bodies[j], &reference.bodies[j])));
    let [body_pos, body_rot, body_vel, body_ang_vel] = body.weighted(&r.human, &r.human_k);
    let contact = r.contact * contact_agreement(cfg, contacts, reference);
    let grip = r.grip * grip_fraction(cfg, contacts, reference);
    let object = TrackingErrors::of(std::iter::once((&sim.object, &reference.object)));
    let [obj_pos, obj_rot, obj_vel, obj_ang_vel] = object.weighted(&r.object, &r.object_k);
    let human = body_pos + body_rot + body_vel + body_ang_vel + contact + grip;
    let object = obj_pos + obj_rot + obj_vel + obj_ang_vel;
    RewardTerms {
        body_pos,
        body_rot,
        body_vel,
        body_ang_vel,
        contact,
        grip,
        obj_pos,
        obj_rot,
        obj_vel,
        obj_ang_vel,
        human,
        object,
        total: r.alpha * human + (1.0 - r.alpha) * object,
    }
}
