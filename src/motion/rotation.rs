//! Rotation representations: matrix (glam `Mat3`), quaternion (`Quat`), axis-angle (`Vec3`,
//! angle = length, radians) and 6D (first two ROWS of the matrix, row-major: pytorch3d
//! `matrix_to_rotation_6d`), with Gram-Schmidt back to a matrix; shortest-path slerp, the
//! rotation difference ⊖ and the geodesic angle.
//!
//! Every rotation maps body-frame vectors to world-frame vectors (world from body), so
//! composition `a * b` applies `b` first.

use glam::{Mat3, Quat, Vec3};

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

/// Quaternion of a rotation matrix, normalised and in the `w >= 0` hemisphere (so the
/// axis-angle read from it has an angle in [0, π]).
pub fn quat_from_mat3(m: Mat3) -> Quat {
    canonical_hemisphere(Quat::from_mat3(&m).normalize())
}

/// Quaternion of a 6D rotation (Gram-Schmidt first, so any 6 floats give a proper rotation).
pub fn quat_from_6d(d: &[f32; 6]) -> Quat {
    quat_from_mat3(mat3_from_6d(d))
}

/// 6D representation of a quaternion.
pub fn quat_to_6d(q: Quat) -> [f32; 6] {
    mat3_to_6d(Mat3::from_quat(q))
}

/// Axis-angle vector (unit axis times the angle in radians, angle in [0, π]) of a quaternion;
/// `q` and `-q` give the same vector.
pub fn axis_angle_from_quat(q: Quat) -> Vec3 {
    let q = canonical_hemisphere(q.normalize());
    let v = Vec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-12 {
        // Small-angle limit of 2·atan2(s, w)/s · v.
        return 2.0 * v;
    }
    v * (2.0 * s.atan2(q.w) / s)
}

/// Quaternion of an axis-angle vector (angle = length in radians; zero gives identity).
pub fn quat_from_axis_angle(v: Vec3) -> Quat {
    Quat::from_scaled_axis(v)
}

/// Axis-angle vector of a rotation matrix (angle in [0, π]).
pub fn axis_angle_from_mat3(m: Mat3) -> Vec3 {
    axis_angle_from_quat(quat_from_mat3(m))
}

/// Rotation matrix of an axis-angle vector.
pub fn mat3_from_axis_angle(v: Vec3) -> Mat3 {
    Mat3::from_quat(quat_from_axis_angle(v))
}

/// Spherical interpolation from `a` (t = 0) to `b` (t = 1) along the shorter arc; the result is
/// normalised.
pub fn slerp(a: Quat, b: Quat, t: f32) -> Quat {
    a.normalize().slerp(b.normalize(), t).normalize()
}

/// Slerp of two rotation matrices (through quaternions), shorter arc.
pub fn slerp_mat3(a: Mat3, b: Mat3, t: f32) -> Mat3 {
    Mat3::from_quat(slerp(quat_from_mat3(a), quat_from_mat3(b), t))
}

/// Rotation difference `reference ⊖ current` as an axis-angle vector in WORLD axes: the rotation
/// `reference · current⁻¹` that, applied on the left, takes the current rotation to the reference
/// (`quat_from_axis_angle(d) * current == reference`). This is the convention of PHC's imitation
/// reward (`quat_mul(ref_rot, quat_conjugate(cur_rot))`); its norm is the geodesic angle.
pub fn rotation_difference(reference: Quat, current: Quat) -> Vec3 {
    axis_angle_from_quat(reference.normalize() * current.normalize().conjugate())
}

/// Geodesic angle (radians, in [0, π]) between two rotations: the angle of `a · b⁻¹`.
/// Symmetric, and insensitive to the sign of either quaternion.
pub fn geodesic_angle(a: Quat, b: Quat) -> f32 {
    let d = a.normalize() * b.normalize().conjugate();
    2.0 * Vec3::new(d.x, d.y, d.z).length().atan2(d.w.abs())
}

/// Geodesic angle (radians) between two rotation matrices.
pub fn geodesic_angle_mat3(a: Mat3, b: Mat3) -> f32 {
    geodesic_angle(quat_from_mat3(a), quat_from_mat3(b))
}

/// `q` or `-q`, whichever has `w >= 0`.
fn canonical_hemisphere(q: Quat) -> Quat {
    if q.w < 0.0 { -q } else { q }
}

#[cfg(test)]
mod tests {
    use crate::motion::test_support::Rng;
    use super::*;

    fn same_rotation(a: Quat, b: Quat, tol: f32) -> bool {
        a.dot(b).abs() > 1.0 - tol
    }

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

    #[test]
    fn random_rotations_round_trip_through_every_representation() {
        let mut rng = Rng::new(1);
        for _ in 0..500 {
            let q = rng.rotation();
            let m = Mat3::from_quat(q);
            let from_6d = mat3_from_6d(&mat3_to_6d(m));
            assert!(from_6d.abs_diff_eq(m, 1e-5), "6D -> matrix {m:?} vs {from_6d:?}");
            assert!(same_rotation(quat_from_mat3(m), q, 1e-6), "matrix -> quat");
            assert!(same_rotation(quat_from_6d(&quat_to_6d(q)), q, 1e-6), "quat -> 6D -> quat");
            let aa = axis_angle_from_quat(q);
            assert!(aa.length() <= std::f32::consts::PI + 1e-5);
            assert!(same_rotation(quat_from_axis_angle(aa), q, 1e-6), "axis-angle -> quat");
            assert!(mat3_from_axis_angle(axis_angle_from_mat3(m)).abs_diff_eq(m, 1e-5), "axis-angle <-> matrix");
            assert!((axis_angle_from_quat(-q) - aa).length() < 1e-5, "q and -q give one axis-angle");
        }
    }

    #[test]
    fn axis_angle_matches_hand_values() {
        let q = Quat::from_rotation_y(1.2);
        assert!((axis_angle_from_quat(q) - Vec3::new(0.0, 1.2, 0.0)).length() < 1e-6);
        // 270° about z is 90° about -z on the shortest path.
        let q = Quat::from_rotation_z(1.5 * std::f32::consts::PI);
        assert!((axis_angle_from_quat(q) - Vec3::new(0.0, 0.0, -std::f32::consts::FRAC_PI_2)).length() < 1e-5);
        assert_eq!(axis_angle_from_quat(Quat::IDENTITY), Vec3::ZERO);
        let tiny = Vec3::new(1e-8, -2e-8, 3e-8);
        assert!((axis_angle_from_quat(quat_from_axis_angle(tiny)) - tiny).length() < 1e-12);
    }

    #[test]
    fn slerp_hits_endpoints_and_the_midpoint() {
        let mut rng = Rng::new(2);
        for _ in 0..200 {
            let (a, b) = (rng.rotation(), rng.rotation());
            assert!(same_rotation(slerp(a, b, 0.0), a, 1e-6));
            assert!(same_rotation(slerp(a, b, 1.0), b, 1e-6));
            let mid = slerp(a, b, 0.5);
            let half = geodesic_angle(a, b) / 2.0;
            assert!((geodesic_angle(a, mid) - half).abs() < 1e-3, "midpoint is halfway from a");
            assert!((geodesic_angle(mid, b) - half).abs() < 1e-3, "midpoint is halfway to b");
            // Shortest path: flipping the sign of an endpoint does not change the path.
            assert!(same_rotation(slerp(a, -b, 0.3), slerp(a, b, 0.3), 1e-5));
        }
        let m = slerp_mat3(Mat3::IDENTITY, Mat3::from_rotation_x(1.0), 0.25);
        assert!(m.abs_diff_eq(Mat3::from_rotation_x(0.25), 1e-5));
    }

    #[test]
    fn rotation_difference_takes_current_to_reference() {
        let mut rng = Rng::new(3);
        for _ in 0..200 {
            let (reference, current) = (rng.rotation(), rng.rotation());
            let d = rotation_difference(reference, current);
            assert!(same_rotation(quat_from_axis_angle(d) * current, reference, 1e-5));
            assert!((d.length() - geodesic_angle(reference, current)).abs() < 1e-4, "norm = geodesic");
        }
        // World frame: a body yawed by 0.3 whose reference is yawed by 0.5 needs +0.2 about world z,
        // even when both share a pitch applied in the body frame.
        let pitch = Quat::from_rotation_y(0.7);
        let d = rotation_difference(Quat::from_rotation_z(0.5) * pitch, Quat::from_rotation_z(0.3) * pitch);
        assert!((d - Vec3::new(0.0, 0.0, 0.2)).length() < 1e-5, "{d:?}");
    }

    #[test]
    fn geodesic_angle_is_symmetric_and_sign_blind() {
        let mut rng = Rng::new(4);
        for _ in 0..200 {
            let (a, b) = (rng.rotation(), rng.rotation());
            let g = geodesic_angle(a, b);
            assert!((0.0..=std::f32::consts::PI + 1e-6).contains(&g));
            assert!((g - geodesic_angle(b, a)).abs() < 1e-5);
            assert!((g - geodesic_angle(-a, b)).abs() < 1e-5);
            assert!((g - axis_angle_from_quat(a * b.conjugate()).length()).abs() < 1e-4);
            assert!((g - geodesic_angle_mat3(Mat3::from_quat(a), Mat3::from_quat(b))).abs() < 1e-3);
        }
        assert!((geodesic_angle(Quat::IDENTITY, Quat::from_rotation_x(0.001)) - 0.001).abs() < 1e-6);
    }
}
