//! Hand-object metrics: contact labels from palm-surface distance and hand penetration P_hand.
//!
//! Deviation from CHOIS (named in METRICS.md): CHOIS measures contact with the nearest object mesh
//! vertex and penetration with 1,535 SMPL-X hand vertices; we use the nearest surface point, and a
//! fixed lattice of points on the surface of the simulator's hand block
//! ([`Skeleton::hand_block`]), posed by the wrist's global rotation and position.

use crate::geometry::mesh::TriMesh;
use crate::geometry::query::MeshQuery;
use crate::motion::features::Frame;
use crate::motion::skeleton::{joint, Skeleton, PALMS};
use glam::Vec3;

/// A palm closer to the object surface than this (or inside the object) is in contact (m).
pub const CONTACT_DISTANCE_M: f32 = 0.05;
/// Lattice nodes along the hand block's x (width), y (length) and z (thickness); P_hand uses the
/// nodes on the block's surface: 7·13·3 − 5·11·1 = 218 per hand.
pub const HAND_POINT_LATTICE: [usize; 3] = [7, 13, 3];

/// An object mesh in its rest frame (centred at its vertex centroid, as stored in a dataset)
/// prepared for point queries; frames place it with their object rotation and centroid.
#[derive(Clone, Debug)]
pub struct EvalObject {
    query: MeshQuery,
}

impl EvalObject {
    pub fn new(rest_mesh: &TriMesh) -> EvalObject {
        EvalObject { query: MeshQuery::new(rest_mesh) }
    }

    /// World point `p` in the object's rest frame of `frame`: Rᵀ(p − c).
    pub fn to_rest(frame: &Frame, p: Vec3) -> Vec3 {
        frame.obj_rot.transpose() * (p - frame.obj_pos)
    }

    /// Signed distance (m, negative inside) of world point `p` to the object posed as in `frame`.
    pub fn signed_distance(&self, frame: &Frame, p: Vec3) -> f32 {
        self.query.signed_distance(Self::to_rest(frame, p))
    }

    /// Penetration depth (m) of world point `p`: max(−sd, 0). Points outside the object's bounding
    /// box skip the distance query.
    pub fn penetration(&self, frame: &Frame, p: Vec3) -> f32 {
        let q = Self::to_rest(frame, p);
        if self.query.contains(q) { self.query.distance(q) } else { 0.0 }
    }
}

/// Hand sample points of one hand in its wrist's frame (m): the lattice nodes on the surface of the
/// hand block (see [`HAND_POINT_LATTICE`]).
pub fn hand_points_local(skel: &Skeleton, left: bool) -> Vec<Vec3> {
    let (centre, half) = skel.hand_block(left);
    let [nx, ny, nz] = HAND_POINT_LATTICE;
    let coord = |i: usize, n: usize, h: f32| -h + 2.0 * h * i as f32 / (n - 1) as f32;
    let mut out = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let on_surface = i == 0 || i == nx - 1 || j == 0 || j == ny - 1 || k == 0 || k == nz - 1;
                if on_surface {
                    out.push(centre + Vec3::new(coord(i, nx, half.x), coord(j, ny, half.y), coord(k, nz, half.z)));
                }
            }
        }
    }
    out
}

/// Both hands' sample points in the world for one frame (left hand first).
pub fn hand_points_world(frame: &Frame, local_left: &[Vec3], local_right: &[Vec3]) -> Vec<Vec3> {
    let pose = |wrist: usize, pts: &[Vec3]| {
        let (r, p) = (frame.joint_rot[wrist], frame.joint_pos[wrist]);
        pts.iter().map(move |q| p + r * *q).collect::<Vec<_>>()
    };
    [pose(joint::LEFT_WRIST, local_left), pose(joint::RIGHT_WRIST, local_right)].concat()
}

/// Per-frame hand contact label: either palm (22, 23) within [`CONTACT_DISTANCE_M`] of the surface or
/// inside the object.
pub fn contact_labels(frames: &[Frame], object: &EvalObject) -> Vec<bool> {
    frames.iter().map(|f| PALMS.iter().any(|&j| object.signed_distance(f, f.joint_pos[j]) < CONTACT_DISTANCE_M)).collect()
}

/// P_hand (mm): mean over frames and world hand points of the penetration depth max(−sd, 0).
/// `points_per_frame[t]` are frame t's world points.
pub fn penetration_mm(frames: &[Frame], points_per_frame: &[Vec<Vec3>], object: &EvalObject) -> f32 {
    let (mut sum, mut count) = (0.0f64, 0usize);
    for (f, pts) in frames.iter().zip(points_per_frame) {
        for p in pts {
            sum += object.penetration(f, *p) as f64;
            count += 1;
        }
    }
    if count == 0 { 0.0 } else { (sum / count as f64 * 1000.0) as f32 }
}

/// P_hand (mm) of a motion with the hand-block points of `skel`.
pub fn hand_penetration_mm(frames: &[Frame], object: &EvalObject, skel: &Skeleton) -> f32 {
    let (l, r) = (hand_points_local(skel, true), hand_points_local(skel, false));
    let pts: Vec<Vec<Vec3>> = frames.iter().map(|f| hand_points_world(f, &l, &r)).collect();
    penetration_mm(frames, &pts, object)
}

/// Frame-level precision, recall and F1 of predicted vs ground-truth labels; each 0 where undefined.
pub fn precision_recall_f1(pred: &[bool], gt: &[bool]) -> (f32, f32, f32) {
    let tp = pred.iter().zip(gt).filter(|(p, g)| **p && **g).count() as f32;
    let predicted = pred.iter().filter(|p| **p).count() as f32;
    let actual = gt.iter().filter(|g| **g).count() as f32;
    let precision = if predicted > 0.0 { tp / predicted } else { 0.0 };
    let recall = if actual > 0.0 { tp / actual } else { 0.0 };
    let f1 = if precision + recall > 0.0 { 2.0 * precision * recall / (precision + recall) } else { 0.0 };
    (precision, recall, f1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_points_cover_the_block_surface() {
        let s = Skeleton::neutral();
        let pts = hand_points_local(&s, false);
        assert_eq!(pts.len(), 7 * 13 * 3 - 5 * 11);
        let (c, h) = s.hand_block(false);
        for p in &pts {
            let q = (*p - c).abs();
            assert!(q.cmple(h + 1e-6).all(), "inside the block");
            assert!(((q - h).abs().min_element()) < 1e-6, "on a face");
        }
    }

    #[test]
    fn precision_recall_by_hand() {
        let pred = [true, true, false, true, false];
        let gt = [true, false, false, true, true];
        let (p, r, f) = precision_recall_f1(&pred, &gt);
        assert!((p - 2.0 / 3.0).abs() < 1e-6 && (r - 2.0 / 3.0).abs() < 1e-6 && (f - 2.0 / 3.0).abs() < 1e-6);
        assert_eq!(precision_recall_f1(&[false; 3], &[false; 3]), (0.0, 0.0, 0.0));
    }
}
