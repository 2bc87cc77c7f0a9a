//! The 220-float frame vector of DATA.md (world coordinates, CHOIS order) and its decoded form.

use super::rotation::{mat3_from_6d, mat3_from_rows, mat3_to_6d, mat3_to_rows};
use super::skeleton::{NUM_JOINTS, NUM_ROT_JOINTS};
use glam::{Mat3, Vec3};
use std::ops::Range;

/// Floats per frame.
pub const FRAME_DIM: usize = 220;
/// Object centroid position (m).
pub const OBJ_POS: Range<usize> = 0..3;
/// Object rotation matrix, row-major (world from the object's rest pose).
pub const OBJ_ROT: Range<usize> = 3..12;
/// 24 joint positions (m).
pub const JOINT_POS: Range<usize> = 12..84;
/// 22 global joint rotations in 6D (first two rows).
pub const JOINT_ROT6D: Range<usize> = 84..216;
/// Contact labels in {0, 1}: left hand, right hand, left foot, right foot.
pub const CONTACT: Range<usize> = 216..220;
/// Contact label order.
pub const CONTACT_NAMES: [&str; 4] = ["left_hand", "right_hand", "left_foot", "right_foot"];

/// One decoded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub obj_pos: Vec3,
    pub obj_rot: Mat3,
    pub joint_pos: [Vec3; NUM_JOINTS],
    pub joint_rot: [Mat3; NUM_ROT_JOINTS],
    pub contact: [f32; 4],
}

impl Frame {
    /// Encodes into the 220-float layout.
    pub fn to_vector(&self) -> [f32; FRAME_DIM] {
        let mut v = [0.0; FRAME_DIM];
        v[OBJ_POS].copy_from_slice(&self.obj_pos.to_array());
        v[OBJ_ROT].copy_from_slice(&mat3_to_rows(self.obj_rot));
        for (j, p) in self.joint_pos.iter().enumerate() {
            let o = JOINT_POS.start + 3 * j;
            v[o..o + 3].copy_from_slice(&p.to_array());
        }
        for (j, r) in self.joint_rot.iter().enumerate() {
            let o = JOINT_ROT6D.start + 6 * j;
            v[o..o + 6].copy_from_slice(&mat3_to_6d(*r));
        }
        v[CONTACT].copy_from_slice(&self.contact);
        v
    }

    /// Decodes a 220-float slice; rotations go through Gram-Schmidt so they are proper even when
    /// the vector came from a network.
    pub fn from_vector(v: &[f32]) -> anyhow::Result<Frame> {
        anyhow::ensure!(v.len() == FRAME_DIM, "frame vector has {} floats, expected {FRAME_DIM}", v.len());
        let vec3 = |o: usize| Vec3::new(v[o], v[o + 1], v[o + 2]);
        let mut rows = [0.0; 9];
        rows.copy_from_slice(&v[OBJ_ROT]);
        let joint_pos = std::array::from_fn(|j| vec3(JOINT_POS.start + 3 * j));
        let joint_rot = std::array::from_fn(|j| {
            let o = JOINT_ROT6D.start + 6 * j;
            let mut d = [0.0; 6];
            d.copy_from_slice(&v[o..o + 6]);
            mat3_from_6d(&d)
        });
        let mut contact = [0.0; 4];
        contact.copy_from_slice(&v[CONTACT]);
        Ok(Frame { obj_pos: vec3(0), obj_rot: mat3_from_rows(&rows), joint_pos, joint_rot, contact })
    }

    /// Position of joint `j` read straight from a frame vector.
    pub fn joint_from_vector(v: &[f32], j: usize) -> Vec3 {
        let o = JOINT_POS.start + 3 * j;
        Vec3::new(v[o], v[o + 1], v[o + 2])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_vector_round_trip() {
        let f = Frame {
            obj_pos: Vec3::new(1.0, 2.0, 0.3),
            obj_rot: Mat3::from_rotation_z(0.4),
            joint_pos: std::array::from_fn(|j| Vec3::splat(j as f32 * 0.1)),
            joint_rot: std::array::from_fn(|j| Mat3::from_rotation_x(j as f32 * 0.05)),
            contact: [1.0, 0.0, 1.0, 1.0],
        };
        let v = f.to_vector();
        let back = Frame::from_vector(&v).expect("220 floats");
        assert_eq!(back.joint_pos, f.joint_pos);
        assert!(back.obj_rot.abs_diff_eq(f.obj_rot, 1e-6));
        for j in 0..NUM_ROT_JOINTS {
            assert!(back.joint_rot[j].abs_diff_eq(f.joint_rot[j], 1e-5));
        }
        assert_eq!(Frame::joint_from_vector(&v, 5), f.joint_pos[5]);
        assert!(Frame::from_vector(&v[..219]).is_err());
    }
}
