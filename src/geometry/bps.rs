//! Basis point set (BPS) features of an object: 1024 fixed basis points uniform in a ball of radius
//! 1 m, centred at the object's vertex centroid; the feature of each basis point is the vector from
//! it to the nearest surface point (1024 × 3, metres, in the frame of the mesh given).
//!
//! The basis points come from a fixed seed and our own SplitMix64 generator, so they never change
//! between versions or platforms (a test pins the first values).

use super::mesh::TriMesh;
use super::query::MeshQuery;
use crate::rng::Rng;
use glam::Vec3;
use std::sync::OnceLock;

/// Number of basis points.
pub const BPS_POINTS: usize = 1024;
/// Radius of the ball the basis points fill (m).
pub const BPS_RADIUS_M: f32 = 1.0;
/// Seed of the basis point generator. Changing it invalidates every trained model.
pub const BPS_SEED: u64 = 0x5EED_0B95_2024_0001;
/// Floats in a flattened feature (`BPS_POINTS` × 3).
pub const BPS_DIM: usize = BPS_POINTS * 3;

/// The 1024 basis points (m), uniform in the ball by rejection sampling from the cube.
pub fn basis_points() -> &'static [Vec3; BPS_POINTS] {
    static POINTS: OnceLock<[Vec3; BPS_POINTS]> = OnceLock::new();
    POINTS.get_or_init(|| {
        let mut rng = Rng::new(BPS_SEED);
        let mut out = [Vec3::ZERO; BPS_POINTS];
        let mut n = 0;
        while n < BPS_POINTS {
            let mut signed = || 2.0 * rng.unit_f64() - 1.0;
            let p = [signed(), signed(), signed()];
            if p[0] * p[0] + p[1] * p[1] + p[2] * p[2] <= 1.0 {
                out[n] = Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32) * BPS_RADIUS_M;
                n += 1;
            }
        }
        out
    })
}

/// BPS feature of a prepared mesh around `centre` (normally the mesh's vertex centroid): for each
/// basis point b, `nearest_surface_point(centre + b) − (centre + b)` (m).
pub fn bps_features(query: &MeshQuery, centre: Vec3) -> Vec<Vec3> {
    basis_points()
        .iter()
        .map(|b| {
            let x = centre + *b;
            query.nearest(x).map_or(Vec3::ZERO, |n| n.point - x)
        })
        .collect()
}

/// BPS feature (flattened, `BPS_DIM` floats) of a mesh given in its rest pose and shown rotated by
/// `rotation` about `centre`: the basis points stay fixed in the rotated frame, so each is taken to
/// the rest frame (Rᵀ b), queried there, and its vector rotated back. No posed copy of the mesh is
/// built, so one prepared query serves every pose.
pub fn bps_of_rotated(query: &MeshQuery, centre: Vec3, rotation: glam::Mat3) -> Vec<f32> {
    let inverse = rotation.transpose();
    basis_points()
        .iter()
        .flat_map(|b| {
            let x = centre + inverse * *b;
            let v = query.nearest(x).map_or(Vec3::ZERO, |n| n.point - x);
            (rotation * v).to_array()
        })
        .collect()
}

/// BPS feature of a mesh around its vertex centroid, flattened to `BPS_DIM` floats (x, y, z per point).
pub fn bps_of_mesh(mesh: &TriMesh) -> Vec<f32> {
    let q = MeshQuery::new(mesh);
    bps_features(&q, mesh.centroid()).iter().flat_map(|v| v.to_array()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_points_fill_the_ball_uniformly() {
        let b = basis_points();
        assert!(b.iter().all(|p| p.length() <= BPS_RADIUS_M));
        // Uniform in a ball: mean radius 3/4 R, fraction inside R/2 is 1/8.
        let mean_r: f32 = b.iter().map(|p| p.length()).sum::<f32>() / BPS_POINTS as f32;
        assert!((mean_r - 0.75).abs() < 0.02, "mean radius {mean_r}");
        let inner = b.iter().filter(|p| p.length() < 0.5).count() as f32 / BPS_POINTS as f32;
        assert!((inner - 0.125).abs() < 0.03, "inner fraction {inner}");
        let mean: Vec3 = b.iter().copied().sum::<Vec3>() / BPS_POINTS as f32;
        assert!(mean.length() < 0.05, "mean {mean}");
    }
}
