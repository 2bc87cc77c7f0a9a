//! Signed distance of a box against the analytic value, inside and outside, exact and from the grid.

use glam::Vec3;
use hoi_gpu::geometry::mesh::TriMesh;
use hoi_gpu::geometry::sdf::SdfGrid;

/// Analytic signed distance of the box |x| ≤ h centred at the origin.
fn box_sdf(p: Vec3, h: Vec3) -> f32 {
    let q = p.abs() - h;
    q.max(Vec3::ZERO).length() + q.max_element().min(0.0)
}

fn probe_points() -> Vec<Vec3> {
    let mut x: u32 = 987_654_321;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        (x as f32 / u32::MAX as f32) * 2.0 - 1.0
    };
    (0..400).map(|_| Vec3::new(next() * 0.5, next() * 0.4, next() * 0.3)).collect()
}

#[test]
fn box_signed_distance_matches_analytic_inside_and_outside() {
    let h = Vec3::new(0.3, 0.2, 0.1);
    let rot = glam::Mat3::from_rotation_z(0.3) * glam::Mat3::from_rotation_x(0.2);
    let centre = Vec3::new(0.5, 0.1, 0.4);
    let mesh = TriMesh::cuboid(h).transformed(rot, centre);
    let grid = SdfGrid::new(&mesh, 0.02, 0.05).expect("closed box");
    let (mut inside, mut outside) = (0, 0);
    for local in probe_points() {
        let p = rot * local + centre;
        let want = box_sdf(local, h);
        let exact = grid.exact(p);
        assert!((exact - want).abs() < 1e-5, "exact {exact} vs analytic {want} at {local}");
        let looked_up = grid.signed_distance(p);
        assert!((looked_up - want).abs() <= grid.max_interpolation_error_m(), "grid {looked_up} vs {want}");
        if want < 0.0 { inside += 1 } else { outside += 1 }
    }
    assert!(inside > 30 && outside > 30, "probes cover both sides: {inside} in, {outside} out");
    // Far outside the grid the exact fallback answers.
    let far = rot * Vec3::new(2.0, 0.0, 0.0) + centre;
    assert!((grid.signed_distance(far) - 1.7).abs() < 1e-5);
}

#[test]
fn grid_is_exact_on_flat_faces_of_an_axis_aligned_box() {
    // On the grid nodes' cells whose nearest feature is one face, the field is linear and the
    // trilinear lookup reproduces it: 1 cm below the top face, away from the edges.
    let h = Vec3::new(0.3, 0.3, 0.2);
    let grid = SdfGrid::new(&TriMesh::cuboid(h), 0.025, 0.05).expect("closed");
    for p in [Vec3::new(0.013, -0.021, 0.19), Vec3::new(-0.1, 0.07, 0.19), Vec3::new(0.0, 0.0, 0.23)] {
        let want = box_sdf(p, h);
        assert!((grid.signed_distance(p) - want).abs() < 1e-5, "{p}: {} vs {want}", grid.signed_distance(p));
    }
}

#[test]
fn bad_grids_are_refused() {
    let mut open = TriMesh::cuboid(Vec3::ONE);
    open.triangles.pop();
    let e = SdfGrid::new(&open, 0.1, 0.0).expect_err("open mesh").to_string();
    assert!(e.contains("closed"), "{e}");
    let e = SdfGrid::new(&TriMesh::cuboid(Vec3::ONE), 0.0, 0.0).expect_err("zero cell").to_string();
    assert!(e.contains("cell size"), "{e}");
    let e = SdfGrid::new(&TriMesh::cuboid(Vec3::splat(10.0)), 0.001, 0.0).expect_err("huge").to_string();
    assert!(e.contains("too large"), "{e}");
}
