//! Generated sequences meet DATA.md's requirements: planted stance feet, palms on the surface,
//! the object never below the floor, no pops, frames consistent with FK, 4-20 s.

use hoi_gpu::data::synth::plan::{plan, COMBOS};
use hoi_gpu::data::synth::quality::{combine, measure};
use hoi_gpu::data::synth::{generate_sequence, ObjectLibrary};

#[test]
fn one_sequence_of_every_pair_meets_the_quality_bar() {
    let lib = ObjectLibrary::build().expect("library");
    let mut all = Vec::new();
    for index in 0..COMBOS.len() {
        let s = generate_sequence(&lib, 11, index).expect("sequence");
        let p = plan(index);
        let q = measure(&s.frames, s.meta.fps, lib.rest_model(p.object).expect("model"), &s.meta.skeleton()).expect("measure");
        println!("{index:2} {:>13} {:>14} len {:3} palm {:.3} ({}/{}) maxd {:.4} minz {:.5} v {:.2} (j{} f{}) slide {:.2e} bone {:.1e} | {}",
            p.object, p.kind.name(), s.meta.len, q.palm_fraction(), q.palm_on_surface_frames, q.contact_frames, q.max_palm_distance_m,
            q.min_object_height_m, q.max_joint_speed_mps, q.fastest_joint, q.fastest_frame, q.max_stance_slide_m, q.max_bone_error_m, s.meta.text);
        assert!((120..=600).contains(&s.meta.len), "4-20 s: {}", s.meta.len);
        all.push(q);
    }
    let q = combine(&all);
    assert!(q.palm_fraction() >= 0.95, "palms on the surface in {:.3} of contact frames", q.palm_fraction());
    assert!(q.min_object_height_m >= 0.0, "object below the floor: {}", q.min_object_height_m);
    assert!(q.max_joint_speed_mps < 4.0 && q.max_joint_jump_m < 0.15, "pop: {} m/s", q.max_joint_speed_mps);
    assert!(q.max_stance_slide_m < 1e-4, "stance foot slid {} m", q.max_stance_slide_m);
    assert!(q.max_bone_error_m < 1e-4, "bone length off by {} m", q.max_bone_error_m);
}
