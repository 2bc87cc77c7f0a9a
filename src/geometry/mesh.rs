//! Triangle meshes in metres: OBJ import/export (tobj), rigid transforms, closedness, volume, and
//! closed meshes of the primitives the object catalogue is built from (boxes, z-axis cylinders,
//! spheres).

use anyhow::{bail, ensure, Context, Result};
use glam::{Mat3, Vec3};
use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

/// An indexed triangle mesh. Triangles are counter-clockwise seen from outside (outward normals).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions (m).
    pub vertices: Vec<Vec3>,
    /// Vertex indices of every triangle.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Builds a mesh and checks it: at least one triangle, indices in range, finite vertices.
    pub fn new(vertices: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Result<TriMesh> {
        let m = TriMesh { vertices, triangles };
        m.validate()?;
        Ok(m)
    }

    /// Checks the invariants every geometric query relies on.
    pub fn validate(&self) -> Result<()> {
        ensure!(!self.triangles.is_empty(), "mesh has no triangle faces (an OBJ needs `f` lines)");
        if let Some(i) = self.vertices.iter().position(|v| !v.is_finite()) {
            bail!("vertex {} is not finite: {:?}", i + 1, self.vertices[i]);
        }
        let n = self.vertices.len();
        if let Some((t, tri)) = self.triangles.iter().enumerate().find(|(_, tri)| tri.iter().any(|&i| i as usize >= n)) {
            bail!("triangle {} uses vertex indices {:?} but the mesh has only {n} vertices (indices are 0-based here, 1-based in OBJ)", t + 1, tri);
        }
        Ok(())
    }

    /// Corner positions of triangle `t`.
    pub fn triangle(&self, t: usize) -> [Vec3; 3] {
        self.triangles[t].map(|i| self.vertices[i as usize])
    }

    /// Mean of the vertex positions (the object position of the frame vector, DATA.md).
    pub fn centroid(&self) -> Vec3 {
        if self.vertices.is_empty() {
            return Vec3::ZERO;
        }
        let sum = self.vertices.iter().fold(glam::DVec3::ZERO, |s, v| s + v.as_dvec3());
        (sum / self.vertices.len() as f64).as_vec3()
    }

    /// Axis-aligned bounding box (min, max) of the vertices.
    pub fn aabb(&self) -> (Vec3, Vec3) {
        self.vertices.iter().fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), v| (lo.min(*v), hi.max(*v)))
    }

    /// The mesh after `p -> rot * p + trans` (rot is a rotation matrix).
    pub fn transformed(&self, rot: Mat3, trans: Vec3) -> TriMesh {
        TriMesh { vertices: self.vertices.iter().map(|v| rot * *v + trans).collect(), triangles: self.triangles.clone() }
    }

    /// The mesh moved by `offset` (m).
    pub fn translated(&self, offset: Vec3) -> TriMesh {
        self.transformed(Mat3::IDENTITY, offset)
    }

    /// Appends another mesh's vertices and triangles (no boolean union: overlaps stay overlaps).
    pub fn append(&mut self, other: &TriMesh) {
        let base = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.triangles.extend(other.triangles.iter().map(|t| t.map(|i| i + base)));
    }

    /// Whether every edge is shared by exactly two triangles that traverse it in opposite directions
    /// (a closed, consistently oriented surface; degenerate triangles make a mesh not closed).
    pub fn is_closed(&self) -> bool {
        let mut directed: HashMap<(u32, u32), u32> = HashMap::with_capacity(self.triangles.len() * 3);
        for t in &self.triangles {
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                return false;
            }
            for k in 0..3 {
                *directed.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
            }
        }
        !directed.is_empty() && directed.iter().all(|(&(a, b), &count)| count == 1 && directed.get(&(b, a)) == Some(&1))
    }

    /// Enclosed volume (m³) by the divergence theorem; positive for outward-oriented closed meshes.
    pub fn volume(&self) -> f32 {
        let six_v: f64 = (0..self.triangles.len())
            .map(|t| {
                let [a, b, c] = self.triangle(t).map(|v| v.as_dvec3());
                a.dot(b.cross(c))
            })
            .sum();
        (six_v / 6.0) as f32
    }

    /// Total triangle area (m²).
    pub fn surface_area(&self) -> f32 {
        (0..self.triangles.len())
            .map(|t| {
                let [a, b, c] = self.triangle(t);
                0.5 * (b - a).cross(c - a).length()
            })
            .sum()
    }

    /// Wavefront OBJ text (`v` and `f` lines, 1-based indices), readable by [`TriMesh::from_obj_str`].
    pub fn to_obj_string(&self) -> String {
        let mut s = String::with_capacity(self.vertices.len() * 32 + self.triangles.len() * 20);
        s.push_str("# hoi-gpu mesh, metres, z up\n");
        for v in &self.vertices {
            // `{}` prints the shortest text that reads back to the same f32.
            let _ = writeln!(s, "v {} {} {}", v.x, v.y, v.z);
        }
        for t in &self.triangles {
            let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        s
    }

    /// Parses OBJ text: every object/group is merged into one mesh, polygons are triangulated,
    /// points and lines are ignored, materials are not read.
    pub fn from_obj_str(text: &str) -> Result<TriMesh> {
        let options = tobj::LoadOptions { triangulate: true, ignore_points: true, ignore_lines: true, ..Default::default() };
        let mut reader = std::io::BufReader::new(text.as_bytes());
        let (models, _materials) = tobj::load_obj_buf(&mut reader, &options, |_| Ok(Default::default()))
            .map_err(|e| anyhow::anyhow!("invalid OBJ: {e}"))?;
        let mut mesh = TriMesh::default();
        for model in &models {
            let m = &model.mesh;
            ensure!(m.positions.len() % 3 == 0 && m.indices.len() % 3 == 0, "invalid OBJ: object `{}` has incomplete vertices or faces", model.name);
            let part = TriMesh {
                vertices: m.positions.chunks_exact(3).map(|p| Vec3::new(p[0], p[1], p[2])).collect(),
                triangles: m.indices.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
            };
            part.validate().with_context(|| format!("invalid OBJ object `{}`", model.name))?;
            mesh.append(&part);
        }
        mesh.validate().context("invalid OBJ")?;
        Ok(mesh)
    }

    /// Closed box centred at the origin with the given half extents (m): 8 vertices, 12 triangles.
    pub fn cuboid(half: Vec3) -> TriMesh {
        let vertices = (0..8)
            .map(|i| Vec3::new(
                if i & 1 == 0 { -half.x } else { half.x },
                if i & 2 == 0 { -half.y } else { half.y },
                if i & 4 == 0 { -half.z } else { half.z },
            ))
            .collect();
        // Each face as a quad (counter-clockwise seen from outside), split into two triangles.
        let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        let triangles = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        TriMesh { vertices, triangles }
    }

    /// Closed cylinder along z centred at the origin: a `segments`-gon prism with vertices on the
    /// circle of `radius` (m), caps at ±`half_height` (m) fanned around a centre vertex.
    pub fn cylinder(radius: f32, half_height: f32, segments: u32) -> TriMesh {
        let n = segments.max(3);
        let mut vertices = Vec::with_capacity(2 * n as usize + 2);
        for z in [-half_height, half_height] {
            for k in 0..n {
                let a = std::f32::consts::TAU * k as f32 / n as f32;
                vertices.push(Vec3::new(radius * a.cos(), radius * a.sin(), z));
            }
        }
        let (bottom, top) = (2 * n, 2 * n + 1);
        vertices.push(Vec3::new(0.0, 0.0, -half_height));
        vertices.push(Vec3::new(0.0, 0.0, half_height));
        let mut triangles = Vec::with_capacity(4 * n as usize);
        for k in 0..n {
            let k1 = (k + 1) % n;
            triangles.push([k, k1, n + k1]);
            triangles.push([k, n + k1, n + k]);
            triangles.push([bottom, k1, k]);
            triangles.push([top, n + k, n + k1]);
        }
        TriMesh { vertices, triangles }
    }

    /// Closed sphere of `radius` (m) centred at the origin: an icosahedron subdivided `levels`
    /// times with vertices pushed onto the sphere (20·4^levels triangles).
    pub fn icosphere(radius: f32, levels: u32) -> TriMesh {
        let g = (1.0 + 5f32.sqrt()) / 2.0;
        let mut vertices: Vec<Vec3> = [
            (-1.0, g, 0.0), (1.0, g, 0.0), (-1.0, -g, 0.0), (1.0, -g, 0.0),
            (0.0, -1.0, g), (0.0, 1.0, g), (0.0, -1.0, -g), (0.0, 1.0, -g),
            (g, 0.0, -1.0), (g, 0.0, 1.0), (-g, 0.0, -1.0), (-g, 0.0, 1.0),
        ]
        .iter()
        .map(|&(x, y, z)| Vec3::new(x, y, z).normalize())
        .collect();
        let mut triangles: Vec<[u32; 3]> = vec![
            [0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
            [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
            [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1],
        ];
        for _ in 0..levels {
            let mut midpoints: HashMap<(u32, u32), u32> = HashMap::new();
            let mut midpoint = |a: u32, b: u32, vertices: &mut Vec<Vec3>| -> u32 {
                *midpoints.entry((a.min(b), a.max(b))).or_insert_with(|| {
                    vertices.push(((vertices[a as usize] + vertices[b as usize]) * 0.5).normalize());
                    vertices.len() as u32 - 1
                })
            };
            let mut next = Vec::with_capacity(triangles.len() * 4);
            for [a, b, c] in triangles {
                let ab = midpoint(a, b, &mut vertices);
                let bc = midpoint(b, c, &mut vertices);
                let ca = midpoint(c, a, &mut vertices);
                next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            triangles = next;
        }
        TriMesh { vertices: vertices.into_iter().map(|v| v * radius).collect(), triangles }
    }
}

/// Reads an OBJ file into one mesh (see [`TriMesh::from_obj_str`]).
pub fn load_obj(path: &Path) -> Result<TriMesh> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read mesh file {} (does it exist and is it a text OBJ?)", path.display()))?;
    TriMesh::from_obj_str(&text).with_context(|| format!("cannot load mesh {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_are_closed_with_analytic_volume() {
        let b = TriMesh::cuboid(Vec3::new(0.1, 0.2, 0.3));
        assert!(b.is_closed());
        assert!((b.volume() - 8.0 * 0.1 * 0.2 * 0.3).abs() < 1e-7);
        assert!((b.surface_area() - 8.0 * (0.02 + 0.03 + 0.06)).abs() < 1e-6);
        let c = TriMesh::cylinder(0.5, 1.0, 64);
        assert!(c.is_closed());
        // Inscribed 64-gon prism: area of the polygon (n/2 r² sin(2π/n)) times the height.
        let polygon = 32.0 * 0.25 * (std::f32::consts::TAU / 64.0).sin();
        assert!((c.volume() - polygon * 2.0).abs() < 1e-5, "{}", c.volume());
        let s = TriMesh::icosphere(1.0, 3);
        assert!(s.is_closed());
        assert_eq!(s.triangles.len(), 20 * 64);
        assert!((s.volume() - 4.0 / 3.0 * std::f32::consts::PI).abs() < 0.05);
    }

    #[test]
    fn flipped_or_open_meshes_are_not_closed() {
        let mut b = TriMesh::cuboid(Vec3::ONE);
        b.triangles[3].swap(0, 1);
        assert!(!b.is_closed(), "one flipped triangle breaks orientation");
        let mut open = TriMesh::cuboid(Vec3::ONE);
        open.triangles.pop();
        assert!(!open.is_closed());
        let mut inverted = TriMesh::cuboid(Vec3::ONE);
        inverted.triangles.iter_mut().for_each(|t| t.swap(1, 2));
        assert!(inverted.is_closed() && inverted.volume() < 0.0);
    }

    #[test]
    fn transform_moves_centroid_and_keeps_volume() {
        let b = TriMesh::cuboid(Vec3::new(0.3, 0.2, 0.1));
        let r = Mat3::from_rotation_z(0.7) * Mat3::from_rotation_x(-0.3);
        let t = b.transformed(r, Vec3::new(1.0, -2.0, 0.5));
        assert!((t.centroid() - Vec3::new(1.0, -2.0, 0.5)).length() < 1e-6);
        assert!((t.volume() - b.volume()).abs() < 1e-6);
        let (lo, hi) = b.aabb();
        assert_eq!((lo, hi), (Vec3::new(-0.3, -0.2, -0.1), Vec3::new(0.3, 0.2, 0.1)));
    }
}
