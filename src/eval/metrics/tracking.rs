//! Tracking metrics of METRICS.md (OmniGrasp/PHC layout): how closely the motion the physics
//! simulation produced follows its reference, per sequence, and their summary over sequences.

use super::generation::{mean, MM_PER_M};
use crate::motion::features::Frame;
use crate::motion::skeleton::{NUM_JOINTS, NUM_ROT_JOINTS};
use anyhow::{ensure, Result};
use crate::motion::rotation::geodesic_angle_mat3 as geodesic_angle;
use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Succ_tgt: the object must end within this distance of its reference final position (m).
pub const TARGET_RADIUS_M: f32 = 0.5;
/// TTR: a frame counts when the object is within this distance of its reference (m).
pub const TTR_RADIUS_M: f32 = 0.12;
/// Succ: the mean body position error must never exceed this (m).
pub const SUCC_MEAN_BODY_ERROR_M: f32 = 0.5;
/// Succ: the object must never be farther than this from its reference (m).
pub const SUCC_OBJECT_ERROR_M: f32 = 0.25;
/// Succ_cont: longest run of reference-contact frames a hand may go without touching (frames), the
/// interaction termination rule of PHYSICS.md.
pub const CONTACT_ABSENCE_LIMIT_FRAMES: usize = 10;

/// Tracking metrics of one simulated sequence against its reference.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackingMetrics {
    /// Frames the simulation produced (fewer than the reference when it terminated early).
    pub frames: usize,
    /// Mean global body (joint) position error (mm).
    pub e_pos_mm: f32,
    /// Mean global body rotation error, geodesic (rad).
    pub e_rot_rad: f32,
    /// Mean object position error (mm).
    pub e_pos_obj_mm: f32,
    /// Mean object rotation error, geodesic (rad).
    pub e_rot_obj_rad: f32,
    /// Mean object acceleration difference, second finite differences (mm/frame²).
    pub e_acc_obj_mm_per_frame2: f32,
    /// Mean object velocity difference, first finite differences (mm/frame).
    pub e_vel_obj_mm_per_frame: f32,
    /// Every hand the reference puts in contact touched the object during its contact phase, never
    /// missing more than [`CONTACT_ABSENCE_LIMIT_FRAMES`] contact frames in a row.
    pub succ_cont: bool,
    /// The object ended within [`TARGET_RADIUS_M`] of the reference's final position.
    pub succ_tgt: bool,
    /// No termination: all reference frames simulated, mean body error never above
    /// [`SUCC_MEAN_BODY_ERROR_M`], object error never above [`SUCC_OBJECT_ERROR_M`].
    pub succ: bool,
    /// Fraction of reference frames whose object error is under [`TTR_RADIUS_M`] (0..1); the summary
    /// averages it over successful (`succ`) sequences only.
    pub ttr: f32,
}

/// Summary of tracking over sequences: success counts and mean errors.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackingSummary {
    pub sequences: usize,
    pub succ_cont_count: usize,
    pub succ_tgt_count: usize,
    pub succ_count: usize,
    /// Mean TTR over successful sequences (0..1); `None` when none succeeded.
    pub ttr: Option<f32>,
    pub e_pos_mm: f32,
    pub e_rot_rad: f32,
    pub e_pos_obj_mm: f32,
    pub e_rot_obj_rad: f32,
    pub e_acc_obj_mm_per_frame2: f32,
    pub e_vel_obj_mm_per_frame: f32,
}

/// Hand contact (left, right) read from frames' contact labels (floats 216, 217; ≥ 0.5 is contact).
pub fn hand_contacts_from_labels(frames: &[Frame]) -> Vec<[bool; 2]> {
    frames.iter().map(|f| [f.contact[0] >= 0.5, f.contact[1] >= 0.5]).collect()
}

/// Tracking metrics of `sim` (the simulated motion, possibly shorter than the reference when it
/// terminated) with its measured hand-object contacts `sim_hand_contact` (left, right per frame)
/// against `reference`.
pub fn tracking_metrics(sim: &[Frame], sim_hand_contact: &[[bool; 2]], reference: &[Frame]) -> Result<TrackingMetrics> {
    ensure!(!sim.is_empty() && !reference.is_empty(), "tracking needs at least one simulated and one reference frame");
    ensure!(sim.len() <= reference.len(), "simulated motion has {} frames, more than the reference's {}", sim.len(), reference.len());
    ensure!(sim_hand_contact.len() == sim.len(), "{} hand-contact entries for {} simulated frames", sim_hand_contact.len(), sim.len());
    let pairs = || sim.iter().zip(reference);
    let obj_err_m: Vec<f32> = pairs().map(|(s, r)| (s.obj_pos - r.obj_pos).length()).collect();
    let body_err_m: Vec<f32> = pairs().map(|(s, r)| mean((0..NUM_JOINTS).map(|j| (s.joint_pos[j] - r.joint_pos[j]).length()))).collect();
    let completed = sim.len() == reference.len();
    let final_error_m = (sim[sim.len() - 1].obj_pos - reference[reference.len() - 1].obj_pos).length();
    let sim_pos: Vec<Vec3> = sim.iter().map(|f| f.obj_pos).collect();
    let ref_pos: Vec<Vec3> = reference[..sim.len()].iter().map(|f| f.obj_pos).collect();
    Ok(TrackingMetrics {
        frames: sim.len(),
        e_pos_mm: mean(body_err_m.iter().copied()) * MM_PER_M,
        e_rot_rad: mean(pairs().flat_map(|(s, r)| (0..NUM_ROT_JOINTS).map(move |j| geodesic_angle(s.joint_rot[j], r.joint_rot[j])))),
        e_pos_obj_mm: mean(obj_err_m.iter().copied()) * MM_PER_M,
        e_rot_obj_rad: mean(pairs().map(|(s, r)| geodesic_angle(s.obj_rot, r.obj_rot))),
        e_acc_obj_mm_per_frame2: mean(sim_pos.windows(3).zip(ref_pos.windows(3)).map(|(s, r)| (second_difference(s) - second_difference(r)).length())) * MM_PER_M,
        e_vel_obj_mm_per_frame: mean(sim_pos.windows(2).zip(ref_pos.windows(2)).map(|(s, r)| ((s[1] - s[0]) - (r[1] - r[0])).length())) * MM_PER_M,
        succ_cont: contact_success(sim_hand_contact, reference),
        succ_tgt: final_error_m < TARGET_RADIUS_M,
        succ: completed
            && body_err_m.iter().all(|&e| e <= SUCC_MEAN_BODY_ERROR_M)
            && obj_err_m.iter().all(|&e| e <= SUCC_OBJECT_ERROR_M),
        ttr: obj_err_m.iter().filter(|&&e| e < TTR_RADIUS_M).count() as f32 / reference.len() as f32,
    })
}

/// Summarises per-sequence tracking metrics (means over sequences; TTR over successful ones).
pub fn summarize_tracking(all: &[TrackingMetrics]) -> TrackingSummary {
    let avg = |f: fn(&TrackingMetrics) -> f32| mean(all.iter().map(f));
    let successful: Vec<f32> = all.iter().filter(|m| m.succ).map(|m| m.ttr).collect();
    TrackingSummary {
        sequences: all.len(),
        succ_cont_count: all.iter().filter(|m| m.succ_cont).count(),
        succ_tgt_count: all.iter().filter(|m| m.succ_tgt).count(),
        succ_count: successful.len(),
        ttr: (!successful.is_empty()).then(|| mean(successful.iter().copied())),
        e_pos_mm: avg(|m| m.e_pos_mm),
        e_rot_rad: avg(|m| m.e_rot_rad),
        e_pos_obj_mm: avg(|m| m.e_pos_obj_mm),
        e_rot_obj_rad: avg(|m| m.e_rot_obj_rad),
        e_acc_obj_mm_per_frame2: avg(|m| m.e_acc_obj_mm_per_frame2),
        e_vel_obj_mm_per_frame: avg(|m| m.e_vel_obj_mm_per_frame),
    }
}

/// Succ_cont: for each hand, over the reference frames labelled in contact (frames the simulation
/// did not reach count as untouched), the simulated hand touches at least once and never misses more
/// than [`CONTACT_ABSENCE_LIMIT_FRAMES`] of them in a row. Vacuously true without reference contact.
fn contact_success(sim_hand_contact: &[[bool; 2]], reference: &[Frame]) -> bool {
    (0..2).all(|hand| {
        let phase: Vec<bool> = reference
            .iter()
            .enumerate()
            .filter(|(_, r)| r.contact[hand] >= 0.5)
            .map(|(t, _)| sim_hand_contact.get(t).is_some_and(|c| c[hand]))
            .collect();
        let mut run = 0;
        let mut longest_miss = 0;
        for &touched in &phase {
            run = if touched { 0 } else { run + 1 };
            longest_miss = longest_miss.max(run);
        }
        phase.is_empty() || (phase.contains(&true) && longest_miss <= CONTACT_ABSENCE_LIMIT_FRAMES)
    })
}

/// p[2] − 2 p[1] + p[0]
fn second_difference(p: &[Vec3]) -> Vec3 {
    p[2] - 2.0 * p[1] + p[0]
}
