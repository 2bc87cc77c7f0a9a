//! Generated sequences meet DATA.md's requirements: planted stance feet, palms on the surface,
//! the object never below the floor, no pops, frames consistent with FK, 4-20 s.

use hoi_gpu::data::synth::plan::{plan, COMBOS};
use hoi_gpu::eval::dataset_quality::{combine, measure};
use hoi_gpu::data::synth::{generate_sequence, ObjectLibrary};
use hoi_gpu::motion::features::{Frame, FRAME_DIM};
use hoi_gpu::motion::fk::forward;
use hoi_gpu::motion::skeleton::{NUM_ROT_JOINTS, PARENTS};
use glam::Quat;

/// Positions rebuilt by forward kinematics from the stored global rotations match the stored ones.
fn assert_consistent_with_fk(frames: &[f32], skel: &hoi_gpu::motion::skeleton::Skeleton) {
    for v in frames.chunks_exact(FRAME_DIM).step_by(17) {
        let f = Frame::from_vector(v).expect("frame");
        let global: Vec<Quat> = f.joint_rot.iter().map(|m| Quat::from_mat3(m).normalize()).collect();
        let local: [Quat; NUM_ROT_JOINTS] = std::array::from_fn(|j| match PARENTS[j] {
            None => global[0],
            Some(p) => global[p].inverse() * global[j],
        });
        let pose = forward(skel, f.joint_pos[0], &local);
        for (a, b) in pose.positions.iter().zip(&f.joint_pos) {
            assert!(a.distance(*b) < 1e-4, "FK {a:?} vs stored {b:?}");
        }
    }
}

#[test]
fn one_sequence_of_every_pair_meets_the_quality_bar() {
    let lib = ObjectLibrary::build().expect("library");
    let mut all = Vec::new();
    for index in 0..COMBOS.len() {
        let s = generate_sequence(&lib, 11, index).expect("sequence");
        let p = plan(index);
        let q = measure(&s.frames, s.meta.fps, lib.rest_model(p.object).expect("model"), &s.meta.skeleton(), None).expect("measure");
        println!("{index:2} {:>13} {:>14} len {:3} palm {:.3} ({}/{}) maxd {:.4} minz {:.5} v {:.2} (j{} f{}) obj {:.4} slide {:.2e} bone {:.1e} | {}",
            p.object, p.kind.name(), s.meta.len, q.palm_fraction(), q.palm_on_surface_frames, q.contact_frames, q.max_palm_distance_m,
            q.min_object_height_m, q.max_joint_speed_mps, q.fastest_joint, q.fastest_frame, q.max_object_jump_m, q.max_stance_slide_m, q.max_bone_error_m, s.meta.text);
        assert!((120..=600).contains(&s.meta.len), "4-20 s: {}", s.meta.len);
        assert_consistent_with_fk(&s.frames, &s.meta.skeleton());
        all.push(q);
    }
    let q = combine(&all);
    assert!(q.palm_fraction() >= 0.95, "palms on the surface in {:.3} of contact frames", q.palm_fraction());
    assert!(q.min_object_height_m >= 0.0, "object below the floor: {}", q.min_object_height_m);
    assert!(q.max_joint_speed_mps < 4.0 && q.max_joint_jump_m < 0.15, "pop: {} m/s", q.max_joint_speed_mps);
    assert!(q.max_object_jump_m < 0.05, "object jumped {} m in one frame", q.max_object_jump_m);
    assert!(q.max_stance_slide_m < 1e-4, "stance foot slid {} m", q.max_stance_slide_m);
    assert!(q.max_bone_error_m < 1e-4, "bone length off by {} m", q.max_bone_error_m);
}
