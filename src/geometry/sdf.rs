//! Signed distance to a closed mesh (m, negative inside) with a cached regular grid: trilinear
//! lookup inside the grid, exact query outside it.
//!
//! The signed distance is 1-Lipschitz, so a trilinear value differs from the exact one by at most the
//! cell diagonal ([`SdfGrid::max_interpolation_error_m`]); on a flat face far from edges, where the
//! field is linear, the lookup is exact up to rounding.

use super::mesh::TriMesh;
use super::query::MeshQuery;
use anyhow::{ensure, Result};
use glam::Vec3;
use rayon::prelude::*;

/// Largest grid we build (nodes), about 64 MB of f32.
pub const MAX_GRID_NODES: usize = 16_000_000;

/// A closed mesh's signed distance sampled on a grid covering its bounding box plus a margin.
#[derive(Clone, Debug)]
pub struct SdfGrid {
    query: MeshQuery,
    /// Position of node (0, 0, 0) (m).
    origin: Vec3,
    /// Node spacing (m).
    cell_m: f32,
    /// Nodes along x, y, z.
    dims: [usize; 3],
    /// Signed distances (m), x fastest.
    values: Vec<f32>,
}

impl SdfGrid {
    /// Samples the signed distance of `mesh` (which must be closed) every `cell_m` metres over its
    /// bounding box grown by `margin_m`.
    pub fn new(mesh: &TriMesh, cell_m: f32, margin_m: f32) -> Result<SdfGrid> {
        mesh.validate()?;
        ensure!(mesh.is_closed(), "signed distance needs a closed, consistently oriented mesh (every edge shared by two triangles); this one is open");
        ensure!(cell_m.is_finite() && cell_m > 0.0, "SDF cell size must be positive, got {cell_m} m");
        ensure!(margin_m.is_finite() && margin_m >= 0.0, "SDF margin must be non-negative, got {margin_m} m");
        let (lo, hi) = mesh.aabb();
        let origin = lo - Vec3::splat(margin_m);
        let span = hi - lo + Vec3::splat(2.0 * margin_m);
        let dims = span.to_array().map(|s| (s / cell_m).ceil() as usize + 1);
        let nodes = dims[0] * dims[1] * dims[2];
        ensure!(nodes <= MAX_GRID_NODES, "SDF grid of {dims:?} nodes is too large (limit {MAX_GRID_NODES}); use a larger cell than {cell_m} m");
        let query = MeshQuery::new(mesh);
        let values = (0..nodes)
            .into_par_iter()
            .map(|i| {
                let (x, y, z) = (i % dims[0], (i / dims[0]) % dims[1], i / (dims[0] * dims[1]));
                query.signed_distance(origin + Vec3::new(x as f32, y as f32, z as f32) * cell_m)
            })
            .collect();
        Ok(SdfGrid { query, origin, cell_m, dims, values })
    }

    /// Signed distance at `p` (m): trilinear inside the grid, exact outside.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        let g = (p - self.origin) / self.cell_m;
        let max = Vec3::new(self.dims[0] as f32 - 1.0, self.dims[1] as f32 - 1.0, self.dims[2] as f32 - 1.0);
        if g.cmplt(Vec3::ZERO).any() || g.cmpgt(max).any() {
            return self.query.signed_distance(p);
        }
        // Lower corner of the cell, clamped so points on the upper faces use the last cell.
        let i = g.floor().min(max - Vec3::ONE).max(Vec3::ZERO);
        let f = g - i;
        let (x, y, z) = (i.x as usize, i.y as usize, i.z as usize);
        let v = |dx: usize, dy: usize, dz: usize| self.values[(x + dx) + self.dims[0] * ((y + dy) + self.dims[1] * (z + dz))];
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let c00 = lerp(v(0, 0, 0), v(1, 0, 0), f.x);
        let c10 = lerp(v(0, 1, 0), v(1, 1, 0), f.x);
        let c01 = lerp(v(0, 0, 1), v(1, 0, 1), f.x);
        let c11 = lerp(v(0, 1, 1), v(1, 1, 1), f.x);
        lerp(lerp(c00, c10, f.y), lerp(c01, c11, f.y), f.z)
    }

    /// Exact signed distance at `p` (m), bypassing the grid.
    pub fn exact(&self, p: Vec3) -> f32 {
        self.query.signed_distance(p)
    }

    /// Bound on |lookup − exact| inside the grid (m): the cell diagonal.
    pub fn max_interpolation_error_m(&self) -> f32 {
        self.cell_m * 3f32.sqrt()
    }

    /// Nodes along x, y, z.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// The exact query structure the grid was built from.
    pub fn query(&self) -> &MeshQuery {
        &self.query
    }
}
