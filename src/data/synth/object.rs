//! The object as the generator sees it: its rest-pose mesh (centred at the vertex centroid), how
//! high its centroid sits when it stands on the floor, and exact surface queries (ray casts to
//! find grasp points, nearest-surface distances for the quality check) through parry.

use anyhow::{ensure, Result};
use glam::{Mat3, Quat, Vec3};
use rapier3d::parry::query::{PointQuery, Ray, RayCast};
use rapier3d::parry::shape::TriMesh as ParryMesh;

/// Gap kept between a resting object's lowest point and the floor (m): "on" the floor, never below
/// it, even after f32 rounding of the posed vertices.
pub const FLOOR_GAP_M: f32 = 1e-4;

/// An object's geometry in the generator's frame (the rest pose turned about z by `align`, so the
/// chosen grip is approached from -x), plus query structures.
pub struct ObjectModel {
    pub name: String,
    /// Rotation from the mesh's rest frame into the generator's frame; the frame vector stores
    /// `world_from_generator * align` (world from the rest pose).
    pub align: Quat,
    /// Vertices in the generator's frame, centred at their centroid (m).
    pub vertices: Vec<Vec3>,
    pub triangles: Vec<[u32; 3]>,
    /// Axis-aligned bounds of the rest pose (m).
    pub min: Vec3,
    pub max: Vec3,
    shape: ParryMesh,
}

/// A ray hit on the surface, rest frame: point and unit normal facing the ray's origin.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit {
    pub point: Vec3,
    pub normal: Vec3,
}

impl ObjectModel {
    /// Builds the model from a rest-pose mesh turned by `align`; vertices are re-centred at their
    /// centroid.
    pub fn new(name: &str, vertices: &[Vec3], triangles: &[[u32; 3]], align: Quat) -> Result<ObjectModel> {
        ensure!(!vertices.is_empty() && !triangles.is_empty(), "object `{name}` has an empty mesh");
        let centroid = vertices.iter().copied().sum::<Vec3>() / vertices.len() as f32;
        let vertices: Vec<Vec3> = vertices.iter().map(|v| align * (*v - centroid)).collect();
        let min = vertices.iter().copied().fold(Vec3::splat(f32::MAX), Vec3::min);
        let max = vertices.iter().copied().fold(Vec3::splat(f32::MIN), Vec3::max);
        let shape = ParryMesh::new(vertices.clone(), triangles.to_vec())
            .map_err(|e| anyhow::anyhow!("object `{name}` mesh is not usable for surface queries: {e:?}"))?;
        Ok(ObjectModel { name: name.to_string(), align, vertices, triangles: triangles.to_vec(), min, max, shape })
    }

    /// Centroid height above the floor when the object stands upright on it (m).
    pub fn rest_height(&self) -> f32 {
        -self.min.z + FLOOR_GAP_M
    }

    /// First surface point hit by a ray (rest frame); `None` when it misses.
    pub fn cast(&self, origin: Vec3, direction: Vec3) -> Option<SurfaceHit> {
        let dir = direction.normalize();
        let ray = Ray::new(origin, dir);
        let hit = self.shape.cast_local_ray_and_get_normal(&ray, 100.0, false)?;
        let normal = if hit.normal.dot(dir) > 0.0 { -hit.normal } else { hit.normal };
        Some(SurfaceHit { point: origin + dir * hit.time_of_impact, normal: normal.normalize_or(-dir) })
    }

    /// Distance from a rest-frame point to the nearest surface point (m), inside or outside.
    pub fn surface_distance(&self, p: Vec3) -> f32 {
        self.shape.project_local_point(p, false).point.distance(p)
    }

    /// Lowest world z of the mesh posed with rotation `rot` and centroid `pos`.
    pub fn lowest_z(&self, rot: Mat3, pos: Vec3) -> f32 {
        self.vertices.iter().map(|v| (rot * *v).z).fold(f32::MAX, f32::min) + pos.z
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A closed axis-aligned box mesh centred at the origin (outward-facing triangles).
    pub(crate) fn box_mesh(half: Vec3) -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let v = (0..8)
            .map(|i| Vec3::new(if i & 1 == 0 { -half.x } else { half.x }, if i & 2 == 0 { -half.y } else { half.y }, if i & 4 == 0 { -half.z } else { half.z }))
            .collect();
        let t = vec![
            [0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4],
            [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5],
        ];
        (v, t)
    }

    #[test]
    fn box_queries_match_the_geometry() {
        let (v, t) = box_mesh(Vec3::new(0.2, 0.15, 0.1));
        let shifted: Vec<Vec3> = v.iter().map(|p| *p + Vec3::new(1.0, 2.0, 3.0)).collect();
        let m = ObjectModel::new("box", &shifted, &t, Quat::IDENTITY).expect("box");
        assert!(m.min.abs_diff_eq(Vec3::new(-0.2, -0.15, -0.1), 1e-6));
        assert!((m.rest_height() - 0.1 - FLOOR_GAP_M).abs() < 1e-6);
        let hit = m.cast(Vec3::new(0.05, 1.0, 0.02), -Vec3::Y).expect("hits the +y face");
        assert!((hit.point.y - 0.15).abs() < 1e-5 && hit.normal.abs_diff_eq(Vec3::Y, 1e-5), "{hit:?}");
        assert!(m.cast(Vec3::new(0.5, 1.0, 0.0), -Vec3::Y).is_none());
        assert!((m.surface_distance(Vec3::new(0.0, 0.0, 0.3)) - 0.2).abs() < 1e-5);
        assert!((m.surface_distance(Vec3::new(0.0, 0.0, 0.05)) - 0.05).abs() < 1e-5, "inside");
        assert!((m.lowest_z(Mat3::IDENTITY, Vec3::Z * m.rest_height()) - FLOOR_GAP_M).abs() < 1e-6);
    }
}
