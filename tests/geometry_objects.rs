//! Every catalogue object: closed mesh, positive volume, plausible size and mass, resting on the floor.

use hoi_gpu::geometry::objects::{all_objects, object, OBJECT_NAMES};

#[test]
fn every_object_is_closed_with_positive_volume_and_plausible_size() {
    for name in OBJECT_NAMES {
        let o = object(name).expect("catalogue object");
        assert!(o.mesh.is_closed(), "{name} mesh is closed");
        let v = o.mesh.volume();
        assert!(v > 1e-4, "{name} volume {v} m³");
        assert!((v / o.parts_volume() - 1.0).abs() < 0.02, "{name}: parts do not overlap, mesh volume {v} vs parts {}", o.parts_volume());
        let size = o.size_m();
        let longest = size.max_element();
        assert!((0.2..=2.0).contains(&longest), "{name} longest side {longest} m");
        assert!((0.5..=30.0).contains(&o.mass_kg), "{name} mass {} kg", o.mass_kg);
        // Solid parts with the object's mass: between foam (~20 kg/m³) and solid steel (~8000).
        let rho = o.density_kg_m3();
        assert!((20.0..=8000.0).contains(&rho), "{name} density {rho} kg/m³");
        assert!(o.rest_height() > 0.0 && o.rest_height() < size.z, "{name} rest height {}", o.rest_height());
        assert!(!o.parts.is_empty());
    }
    assert_eq!(all_objects().len(), 15);
}

#[test]
fn sizes_and_masses_match_the_brief() {
    let small = object("smallbox").expect("smallbox");
    assert!((small.size_m().max_element() - 0.3).abs() < 0.05 && (small.mass_kg - 2.0).abs() < 0.5);
    let table = object("largetable").expect("largetable");
    assert!((table.size_m().max_element() - 1.2).abs() < 0.1 && (table.mass_kg - 20.0).abs() < 3.0);
    // Resting: the lowest vertex touches z = 0 when the centroid is at rest_height.
    let lamp = object("floorlamp").expect("floorlamp");
    let lowest = lamp.mesh.vertices.iter().map(|v| v.z + lamp.rest_height()).fold(f32::INFINITY, f32::min);
    assert!(lowest.abs() < 1e-6);
    assert!((lamp.size_m().z - 1.75).abs() < 1e-4);
}
