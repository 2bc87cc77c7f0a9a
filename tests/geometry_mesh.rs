//! OBJ round trip and OBJ error messages.

use glam::Vec3;
use hoi_gpu::geometry::mesh::{load_obj, TriMesh};
use hoi_gpu::geometry::objects::object;

fn load_err(text: &str) -> String {
    format!("{:#}", TriMesh::from_obj_str(text).expect_err("invalid OBJ must fail"))
}

#[test]
fn obj_round_trip_is_exact() {
    let chair = object("woodchair").expect("catalogue").mesh;
    let text = chair.to_obj_string();
    let back = TriMesh::from_obj_str(&text).expect("own OBJ parses");
    assert_same_triangles(&back, &chair);
    assert!(back.is_closed());

    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("chair.obj");
    std::fs::write(&path, &text).expect("write");
    assert_same_triangles(&load_obj(&path).expect("load file"), &chair);
}

/// tobj renumbers vertices in order of first use, so compare triangle corner positions (bit exact).
fn assert_same_triangles(a: &TriMesh, b: &TriMesh) {
    assert_eq!(a.vertices.len(), b.vertices.len());
    assert_eq!(a.triangles.len(), b.triangles.len());
    for t in 0..a.triangles.len() {
        assert_eq!(a.triangle(t), b.triangle(t), "triangle {t}");
    }
}

#[test]
fn quads_are_triangulated_and_groups_merged() {
    let text = "o a\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\no b\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf 5 6 7\n";
    let m = TriMesh::from_obj_str(text).expect("valid");
    assert_eq!(m.vertices.len(), 7);
    assert_eq!(m.triangles.len(), 3);
    assert_eq!(m.vertices[m.triangles[2][0] as usize], Vec3::new(0.0, 0.0, 1.0));
}

#[test]
fn obj_errors_say_what_is_wrong() {
    let dir = tempfile::tempdir().expect("tempdir");
    let missing = dir.path().join("nope.obj");
    let e = format!("{:#}", load_obj(&missing).expect_err("missing file"));
    assert!(e.contains("nope.obj") && e.contains("cannot read"), "{e}");

    let e = load_err("v 0 0 0\nv 1 0 0\nv 0 1 0\n");
    assert!(e.contains("no triangle faces"), "{e}");

    let e = load_err("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n");
    assert!(e.contains("out of bounds") || e.contains("indices"), "{e}");

    let e = load_err("v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n");
    assert!(e.contains("not finite") && e.contains("vertex 2"), "{e}");

    let e = load_err("v 0 0 0\nv 1 x 0\nv 0 1 0\nf 1 2 3\n");
    assert!(e.contains("invalid OBJ"), "{e}");
}
