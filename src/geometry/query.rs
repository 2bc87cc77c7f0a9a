//! Exact point queries on a triangle mesh, on parry's triangle mesh and its bounding-volume
//! hierarchy (the same structure the simulator and the generator use): nearest surface point,
//! inside/outside by signed ray crossings (the winding number, right for unions of overlapping
//! closed parts, where parry's own pseudo-normal inside test is not), and signed distance
//! (negative inside).

use super::mesh::TriMesh;
use glam::Vec3;
use rapier3d::parry::query::PointQuery;
use rapier3d::parry::shape::TriMesh as ParryMesh;

/// Ray directions for the inside test: generic (no axis or diagonal alignment) so a ray almost
/// never grazes an edge of the axis-aligned parts the catalogue is built from; the majority of the
/// three votes.
const RAY_DIRECTIONS: [Vec3; 3] = [
    Vec3::new(0.539_176_6, 0.295_367_3, 0.788_714_5),
    Vec3::new(-0.411_193_3, 0.823_957_4, -0.389_853_1),
    Vec3::new(0.216_439_6, -0.681_301_6, -0.699_264_3),
];

/// Result of a nearest-point query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// Closest point on the surface (m).
    pub point: Vec3,
    /// Distance from the query point to `point` (m).
    pub distance: f32,
}

/// A mesh prepared for point queries. Build once per object, query many times (it is `Sync`).
#[derive(Clone)]
pub struct MeshQuery {
    /// `None` for a mesh without triangles.
    shape: Option<ParryMesh>,
}

impl std::fmt::Debug for MeshQuery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MeshQuery").field("triangles", &self.len()).finish()
    }
}

impl MeshQuery {
    pub fn new(mesh: &TriMesh) -> MeshQuery {
        // parry refuses only an empty index list (no topology flags are asked for).
        MeshQuery { shape: ParryMesh::new(mesh.vertices.clone(), mesh.triangles.clone()).ok() }
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.shape.as_ref().map_or(0, ParryMesh::num_triangles)
    }

    pub fn is_empty(&self) -> bool {
        self.shape.is_none()
    }

    /// Bounding box (min, max) of the surface; empty meshes give an inverted box.
    pub fn aabb(&self) -> (Vec3, Vec3) {
        self.shape.as_ref().map_or((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |s| {
            let b = s.local_aabb();
            (b.mins, b.maxs)
        })
    }

    /// The surface point nearest to `p` (inside or outside); `None` only for a mesh without triangles.
    pub fn nearest(&self, p: Vec3) -> Option<Nearest> {
        let point = self.shape.as_ref()?.project_local_point(p, false).point;
        Some(Nearest { point, distance: point.distance(p) })
    }

    /// Distance from `p` to the surface (m); infinite for an empty mesh.
    pub fn distance(&self, p: Vec3) -> f32 {
        self.nearest(p).map_or(f32::INFINITY, |n| n.distance)
    }

    /// Winding number of the surface around `p` along one ray: exits through outward-facing
    /// triangles count +1, entries −1. For a closed, outward-oriented mesh it is the number of
    /// parts containing `p` (0 outside). `dir` must have no zero component (the slab test divides by it).
    pub fn ray_winding(&self, p: Vec3, dir: Vec3) -> i32 {
        let Some(shape) = &self.shape else { return 0 };
        let inv = dir.recip();
        shape
            .bvh()
            .leaves(|node| ray_hits_box(p, inv, node.mins(), node.maxs()))
            .map(|t| {
                let tri = shape.triangle(t);
                ray_crossing(p, dir, [tri.a, tri.b, tri.c])
            })
            .sum()
    }

    /// Whether `p` is inside a closed mesh: majority vote of three ray windings.
    pub fn contains(&self, p: Vec3) -> bool {
        let (lo, hi) = self.aabb();
        if p.cmplt(lo).any() || p.cmpgt(hi).any() {
            return false;
        }
        RAY_DIRECTIONS.iter().filter(|&&d| self.ray_winding(p, d) != 0).count() >= 2
    }

    /// Signed distance to a closed mesh (m): negative inside, positive outside.
    pub fn signed_distance(&self, p: Vec3) -> f32 {
        let d = self.distance(p);
        if self.contains(p) { -d } else { d }
    }
}

/// Slab test: whether the ray `p + s·dir`, s ≥ 0, meets the box (`inv` = 1/dir per axis).
fn ray_hits_box(p: Vec3, inv: Vec3, lo: Vec3, hi: Vec3) -> bool {
    let t0 = (lo - p) * inv;
    let t1 = (hi - p) * inv;
    let enter = t0.min(t1).max_element().max(0.0);
    let exit = t0.max(t1).min_element();
    enter <= exit
}

/// +1 if the ray from `p` along `dir` leaves through the front of triangle (a, b, c), −1 if it
/// enters through it, 0 if it misses (Möller-Trumbore).
fn ray_crossing(p: Vec3, dir: Vec3, [a, b, c]: [Vec3; 3]) -> i32 {
    let e1 = b - a;
    let e2 = c - a;
    let h = dir.cross(e2);
    let det = e1.dot(h);
    if det.abs() < 1e-12 {
        return 0;
    }
    let s = p - a;
    let u = s.dot(h) / det;
    if !(0.0..=1.0).contains(&u) {
        return 0;
    }
    let q = s.cross(e1);
    let v = dir.dot(q) / det;
    if v < 0.0 || u + v > 1.0 {
        return 0;
    }
    let t = e2.dot(q) / det;
    if t <= 0.0 {
        return 0;
    }
    // det = dir · (e2 × e1) = −dir · n: negative when the ray runs along the outward normal.
    if det < 0.0 { 1 } else { -1 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Brute-force reference of the nearest-point search.
    /// Closest point to `p` on triangle (a, b, c), by the Voronoi region of `p` (vertex, edge or face).
    fn closest_point_on_triangle(p: Vec3, a: Vec3, b: Vec3, c: Vec3) -> Vec3 {
        let ab = b - a;
        let ac = c - a;
        let ap = p - a;
        let d1 = ab.dot(ap);
        let d2 = ac.dot(ap);
        if d1 <= 0.0 && d2 <= 0.0 {
            return a;
        }
        let bp = p - b;
        let d3 = ab.dot(bp);
        let d4 = ac.dot(bp);
        if d3 >= 0.0 && d4 <= d3 {
            return b;
        }
        let vc = d1 * d4 - d3 * d2;
        if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
            return a + ab * (d1 / (d1 - d3));
        }
        let cp = p - c;
        let d5 = ab.dot(cp);
        let d6 = ac.dot(cp);
        if d6 >= 0.0 && d5 <= d6 {
            return c;
        }
        let vb = d5 * d2 - d1 * d6;
        if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
            return a + ac * (d2 / (d2 - d6));
        }
        let va = d3 * d6 - d5 * d4;
        if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
            return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
        }
        let denom = 1.0 / (va + vb + vc);
        a + ab * (vb * denom) + ac * (vc * denom)
    }

    /// Deterministic pseudo-random points in [-s, s]³.
    fn points(n: usize, s: f32) -> Vec<Vec3> {
        let mut x: u32 = 12345;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            (x as f32 / u32::MAX as f32) * 2.0 - 1.0
        };
        (0..n).map(|_| Vec3::new(next(), next(), next()) * s).collect()
    }

    #[test]
    fn triangle_regions() {
        let (a, b, c) = (Vec3::ZERO, Vec3::X, Vec3::Y);
        let face = closest_point_on_triangle(Vec3::new(0.2, 0.2, 1.0), a, b, c);
        assert!((face - Vec3::new(0.2, 0.2, 0.0)).length() < 1e-6, "{face}");
        assert_eq!(closest_point_on_triangle(Vec3::new(-1.0, -1.0, 0.5), a, b, c), a);
        assert_eq!(closest_point_on_triangle(Vec3::new(2.0, -0.5, 0.0), a, b, c), b);
        assert_eq!(closest_point_on_triangle(Vec3::new(0.5, -2.0, 0.0), a, b, c), Vec3::new(0.5, 0.0, 0.0));
        let q = closest_point_on_triangle(Vec3::new(1.0, 1.0, 0.0), a, b, c);
        assert!((q - Vec3::new(0.5, 0.5, 0.0)).length() < 1e-6);
    }

    #[test]
    fn bvh_nearest_matches_brute_force() {
        let mesh = TriMesh::icosphere(0.5, 2).translated(Vec3::new(0.1, 0.0, -0.2));
        let q = MeshQuery::new(&mesh);
        for p in points(200, 1.0) {
            let brute = (0..mesh.triangles.len())
                .map(|t| {
                    let [a, b, c] = mesh.triangle(t);
                    (closest_point_on_triangle(p, a, b, c) - p).length()
                })
                .fold(f32::INFINITY, f32::min);
            let n = q.nearest(p).expect("non-empty");
            assert!((n.distance - brute).abs() < 1e-6, "{p}: {} vs {brute}", n.distance);
            assert!(((n.point - p).length() - n.distance).abs() < 1e-6);
        }
    }

    #[test]
    fn inside_test_on_box_and_overlapping_parts() {
        let mut m = TriMesh::cuboid(Vec3::new(0.3, 0.2, 0.1));
        m.append(&TriMesh::cuboid(Vec3::new(0.1, 0.1, 0.3)));
        let q = MeshQuery::new(&m);
        for p in points(500, 0.4) {
            let inside_a = p.abs().cmplt(Vec3::new(0.3, 0.2, 0.1)).all();
            let inside_b = p.abs().cmplt(Vec3::new(0.1, 0.1, 0.3)).all();
            assert_eq!(q.contains(p), inside_a || inside_b, "{p}");
        }
        assert_eq!(q.ray_winding(Vec3::ZERO, RAY_DIRECTIONS[0]), 2, "inside both parts");
    }
}
