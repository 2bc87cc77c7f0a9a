//! Generation metrics of METRICS.md (CHOIS layout): condition matching, human motion, interaction,
//! difference from the ground truth. One sequence (window) at a time; average with
//! [`super::mean_of`].

use super::feet::{floor_height_m, foot_sliding};
use super::hands::{contact_labels, hand_penetration_mm, precision_recall_f1, EvalObject};
use crate::motion::features::Frame;
use crate::motion::skeleton::{joint, Skeleton, NUM_JOINTS};
use anyhow::{ensure, Result};
use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

/// Millimetres per metre.
pub const MM_PER_M: f32 = 1000.0;
/// Length of a generation window (frames); T_xy is read at [`WAYPOINT_FRAMES`] of every window.
pub const WINDOW_FRAMES: usize = 120;
/// Frames of a window whose object x, y are conditioned (T_xy).
pub const WAYPOINT_FRAMES: [usize; 3] = [29, 59, 89];
/// Extra waypoint of every window but the last in a long sequence (its end frame, conditioned in xyz).
pub const CHUNK_END_FRAME: usize = 119;

/// Physical plausibility of one motion on its own (no ground truth needed).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PhysicalMetrics {
    /// Floor height from the toes (mm).
    pub h_feet_mm: f32,
    /// Foot sliding above that floor (mm per frame, height-weighted).
    pub fs_mm: f32,
    /// Hand penetration into the object (mm).
    pub p_hand_mm: f32,
    /// Fraction of frames with hand contact (0..1).
    pub c_percent: f32,
}

/// Every generation metric of one predicted window against its ground truth.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GenerationMetrics {
    /// Object centroid error at the first frame (mm).
    pub t_s_mm: f32,
    /// Object centroid error at the last frame (mm).
    pub t_e_mm: f32,
    /// Mean xy-only centroid error at the waypoint frames (mm).
    pub t_xy_mm: f32,
    /// Floor height of the prediction (mm).
    pub h_feet_mm: f32,
    /// Foot sliding of the prediction (mm per frame, height-weighted).
    pub fs_mm: f32,
    /// Contact precision (0..1).
    pub c_prec: f32,
    /// Contact recall (0..1).
    pub c_rec: f32,
    /// Contact F1 (0..1).
    pub c_f1: f32,
    /// Fraction of predicted frames in contact (0..1).
    pub c_percent: f32,
    /// Hand penetration of the prediction (mm).
    pub p_hand_mm: f32,
    /// Root-relative mean per-joint position error (mm).
    pub mpjpe_mm: f32,
    /// Mean pelvis position error (mm).
    pub t_root_mm: f32,
    /// Mean object centroid error (mm).
    pub t_obj_mm: f32,
    /// Mean ‖I − R_pred R_gtᵀ‖_F of the object rotation (unitless).
    pub o_obj: f32,
}

/// Physical metrics of a motion with its object and the subject's skeleton (hand block size).
pub fn physical_metrics(frames: &[Frame], object: &EvalObject, skel: &Skeleton) -> PhysicalMetrics {
    let floor = floor_height_m(frames);
    let contact = contact_labels(frames, object);
    PhysicalMetrics {
        h_feet_mm: floor * MM_PER_M,
        fs_mm: foot_sliding(frames, floor),
        p_hand_mm: hand_penetration_mm(frames, object, skel),
        c_percent: fraction_true(&contact),
    }
}

/// All generation metrics of `pred` against `gt` (same length, at least one frame), the object
/// mesh both move, and the subject's skeleton.
pub fn generation_metrics(pred: &[Frame], gt: &[Frame], object: &EvalObject, skel: &Skeleton) -> Result<GenerationMetrics> {
    ensure!(!pred.is_empty(), "cannot evaluate an empty prediction");
    ensure!(pred.len() == gt.len(), "prediction has {} frames but the ground truth has {}; evaluate equal windows", pred.len(), gt.len());
    let last = pred.len() - 1;
    let physical = physical_metrics(pred, object, skel);
    let (c_prec, c_rec, c_f1) = precision_recall_f1(&contact_labels(pred, object), &contact_labels(gt, object));
    Ok(GenerationMetrics {
        t_s_mm: object_error_mm(&pred[0], &gt[0]),
        t_e_mm: object_error_mm(&pred[last], &gt[last]),
        t_xy_mm: waypoint_xy_error_mm(pred, gt),
        h_feet_mm: physical.h_feet_mm,
        fs_mm: physical.fs_mm,
        c_prec,
        c_rec,
        c_f1,
        c_percent: physical.c_percent,
        p_hand_mm: physical.p_hand_mm,
        mpjpe_mm: mean(pred.iter().zip(gt).map(|(p, g)| root_relative_error_mm(p, g))),
        t_root_mm: mean(pred.iter().zip(gt).map(|(p, g)| (p.joint_pos[joint::PELVIS] - g.joint_pos[joint::PELVIS]).length() * MM_PER_M)),
        t_obj_mm: mean(pred.iter().zip(gt).map(|(p, g)| object_error_mm(p, g))),
        o_obj: mean(pred.iter().zip(gt).map(|(p, g)| rotation_frobenius_error(p.obj_rot, g.obj_rot))),
    })
}

/// Frames at which T_xy is measured for a motion of `len` frames: 29, 59, 89 of a single window;
/// for longer motions 29, 59, 89, 119 of every 120-frame chunk; a motion shorter than 30 frames uses
/// its last frame.
pub fn waypoint_frames(len: usize) -> Vec<usize> {
    let per_chunk: &[usize] = if len <= WINDOW_FRAMES { &WAYPOINT_FRAMES } else { &[29, 59, 89, CHUNK_END_FRAME] };
    let frames: Vec<usize> = (0..len.div_ceil(WINDOW_FRAMES))
        .flat_map(|c| per_chunk.iter().map(move |f| c * WINDOW_FRAMES + f))
        .filter(|&f| f < len)
        .collect();
    if frames.is_empty() && len > 0 { vec![len - 1] } else { frames }
}

/// T_xy (mm): mean xy-only object centroid error over [`waypoint_frames`].
pub fn waypoint_xy_error_mm(pred: &[Frame], gt: &[Frame]) -> f32 {
    mean(waypoint_frames(pred.len().min(gt.len())).into_iter().map(|t| (pred[t].obj_pos - gt[t].obj_pos).truncate().length() * MM_PER_M))
}

/// Object centroid distance of two frames (mm).
pub fn object_error_mm(a: &Frame, b: &Frame) -> f32 {
    (a.obj_pos - b.obj_pos).length() * MM_PER_M
}

/// Mean over the 24 joints of the pelvis-relative position error (mm).
pub fn root_relative_error_mm(a: &Frame, b: &Frame) -> f32 {
    let (ra, rb) = (a.joint_pos[joint::PELVIS], b.joint_pos[joint::PELVIS]);
    mean((0..NUM_JOINTS).map(|j| ((a.joint_pos[j] - ra) - (b.joint_pos[j] - rb)).length() * MM_PER_M))
}

/// ‖I − A Bᵀ‖_F (0 for equal rotations, 2√2 for a half turn).
pub fn rotation_frobenius_error(a: Mat3, b: Mat3) -> f32 {
    let d = Mat3::IDENTITY - a * b.transpose();
    [d.x_axis, d.y_axis, d.z_axis].into_iter().map(Vec3::length_squared).sum::<f32>().sqrt()
}

/// Mean of the values (0 when there are none).
pub fn mean(values: impl Iterator<Item = f32>) -> f32 {
    let (sum, n) = values.fold((0.0f64, 0usize), |(s, n), v| (s + v as f64, n + 1));
    if n == 0 { 0.0 } else { (sum / n as f64) as f32 }
}

fn fraction_true(labels: &[bool]) -> f32 {
    mean(labels.iter().map(|&b| if b { 1.0 } else { 0.0 }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn waypoints_of_one_window_and_of_long_sequences() {
        assert_eq!(waypoint_frames(120), vec![29, 59, 89]);
        assert_eq!(waypoint_frames(60), vec![29, 59]);
        assert_eq!(waypoint_frames(10), vec![9]);
        assert_eq!(waypoint_frames(250), vec![29, 59, 89, 119, 149, 179, 209, 239]);
    }

    #[test]
    fn frobenius_error_of_a_half_turn() {
        let e = rotation_frobenius_error(Mat3::from_rotation_z(std::f32::consts::PI), Mat3::IDENTITY);
        assert!((e - 8f32.sqrt()).abs() < 1e-5);
        assert!(rotation_frobenius_error(Mat3::from_rotation_x(0.4), Mat3::from_rotation_x(0.4)) < 1e-6);
    }
}
