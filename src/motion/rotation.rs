//! Rotation representations: matrix (glam `Mat3`), quaternion (`Quat`), axis-angle (`Vec3`,
//! angle = length) and 6D (first two ROWS of the matrix, row-major: pytorch3d
//! `matrix_to_rotation_6d`), with Gram-Schmidt back to a matrix.

use glam::{Mat3, Vec3};

/// The 6D representation: first two rows of `m`, row-major `[r00, r01, r02, r10, r11, r12]`.
pub fn mat3_to_6d(m: Mat3) -> [f32; 6] {
    let r0 = m.row(0);
    let r1 = m.row(1);
    [r0.x, r0.y, r0.z, r1.x, r1.y, r1.z]
}

/// Gram-Schmidt from 6D back to a proper rotation matrix (pytorch3d `rotation_6d_to_matrix`):
/// b1 = a1/|a1|, b2 = normalise(a2 − (b1·a2) b1), b3 = b1 × b2, stacked as rows.
pub fn mat3_from_6d(d: &[f32; 6]) -> Mat3 {
    let a1 = Vec3::new(d[0], d[1], d[2]);
    let a2 = Vec3::new(d[3], d[4], d[5]);
    let b1 = a1.normalize_or(Vec3::X);
    let b2 = (a2 - b1.dot(a2) * b1).normalize_or(b1.any_orthonormal_vector());
    let b3 = b1.cross(b2);
    Mat3::from_cols(b1, b2, b3).transpose()
}

/// Row-major 9 floats of a matrix (the frame vector's object rotation layout).
pub fn mat3_to_rows(m: Mat3) -> [f32; 9] {
    m.transpose().to_cols_array()
}

/// Matrix from 9 row-major floats.
pub fn mat3_from_rows(r: &[f32; 9]) -> Mat3 {
    Mat3::from_cols_array(r).transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Quat;

    #[test]
    fn six_d_round_trip_is_exact() {
        let q = Quat::from_euler(glam::EulerRot::ZYX, 0.7, -1.1, 2.3);
        let m = Mat3::from_quat(q);
        let back = mat3_from_6d(&mat3_to_6d(m));
        assert!((back - m).abs().to_cols_array().iter().all(|e| *e < 1e-5));
    }

    #[test]
    fn six_d_takes_rows() {
        // Rotation of 90° about z maps x to y: first row of the matrix is (0, -1, 0).
        let m = Mat3::from_rotation_z(std::f32::consts::FRAC_PI_2);
        let d = mat3_to_6d(m);
        assert!((d[1] + 1.0).abs() < 1e-6 && d[0].abs() < 1e-6);
    }

    #[test]
    fn rows_round_trip() {
        let m = Mat3::from_rotation_x(0.3) * Mat3::from_rotation_y(0.4);
        assert_eq!(mat3_from_rows(&mat3_to_rows(m)), m);
        assert_eq!(mat3_to_rows(m)[1], m.row(0).y);
    }
}
