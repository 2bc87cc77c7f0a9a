//! BPS features: the basis points are pinned, and a sphere's features match the analytic value.

use glam::Vec3;
use hoi_gpu::geometry::bps::{basis_points, bps_features, bps_of_mesh, BPS_DIM, BPS_POINTS};
use hoi_gpu::geometry::mesh::TriMesh;
use hoi_gpu::geometry::query::MeshQuery;

#[test]
fn basis_points_never_change() {
    // Pinned when the generator was written: a change here invalidates every trained model.
    let pinned = [
        (0, [-0.8463645, -0.2588598, -0.2545977]),
        (1, [0.6772557, 0.10394348, -0.6870904]),
        (2, [0.40532583, 0.37070265, -0.42542842]),
        (BPS_POINTS - 1, [0.3423524, -0.15879926, -0.7622968]),
    ];
    for (i, v) in pinned {
        assert_eq!(basis_points()[i].to_array(), v, "basis point {i}");
    }
}

#[test]
fn sphere_features_match_the_analytic_value() {
    // For a sphere of radius R centred at c, the nearest surface point to c + b is c + R·b/|b|,
    // so the feature is b/|b|·(R − |b|): length |R − |b||, along the radial direction.
    let radius = 0.4;
    let centre = Vec3::new(0.3, -1.2, 0.8);
    let sphere = TriMesh::icosphere(radius, 4).translated(centre);
    assert!((sphere.centroid() - centre).length() < 1e-5);
    let features = bps_features(&MeshQuery::new(&sphere), sphere.centroid());
    assert_eq!(features.len(), BPS_POINTS);
    // Level-4 icosphere: faces lie at most ~0.3 mm inside the true sphere (distance tolerance); the
    // nearest point may sit anywhere on the facet around the radial direction (direction tolerance:
    // the longest edge).
    let tessellation_m = 1e-3;
    let longest_edge = (0..sphere.triangles.len())
        .flat_map(|t| {
            let [a, b, c] = sphere.triangle(t);
            [(a - b).length(), (b - c).length(), (c - a).length()]
        })
        .fold(0.0, f32::max);
    for (b, f) in basis_points().iter().zip(&features) {
        let r = b.length();
        assert!((f.length() - (radius - r).abs()).abs() < tessellation_m, "|f| {} vs {}", f.length(), (radius - r).abs());
        if r > 1e-3 {
            let analytic = *b / r * (radius - r);
            assert!((*f - analytic).length() < longest_edge, "{f} vs {analytic} (edge {longest_edge})");
        }
    }
    let flat = bps_of_mesh(&sphere);
    assert_eq!(flat.len(), BPS_DIM);
    assert_eq!(&flat[..3], &features[0].to_array());
}
