//! Generation and tracking metrics on cases with known answers (issue 3, "Done when").

mod eval_support;

use eval_support::{interaction, shifted, smallbox, standing_pose, CONTACT_FRAMES};
use glam::{Mat3, Vec3};
use hoi_gpu::eval::metrics::hands::{contact_labels, hand_points_local, hand_points_world, penetration_mm, HAND_POINT_LATTICE};
use hoi_gpu::eval::metrics::tracking::hand_contacts_from_labels;
use hoi_gpu::eval::metrics::{floor_height_m, foot_sliding, generation_metrics, hand_penetration_mm, mean_of, tracking_metrics, EvalObject, GenerationMetrics};
use hoi_gpu::geometry::mesh::TriMesh;
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::skeleton::{joint, Skeleton, NUM_ROT_JOINTS};

fn setup() -> (Skeleton, EvalObject, Vec<Frame>) {
    let skel = Skeleton::neutral();
    let frames = interaction(&skel);
    (skel, EvalObject::new(&smallbox().mesh), frames)
}

#[test]
fn prediction_equal_to_ground_truth_has_zero_error_and_f1_one() {
    let (skel, obj, gt) = setup();
    let m = generation_metrics(&gt, &gt, &obj, &skel).expect("metrics");
    for (name, v) in [("T_s", m.t_s_mm), ("T_e", m.t_e_mm), ("T_xy", m.t_xy_mm), ("MPJPE", m.mpjpe_mm), ("T_root", m.t_root_mm), ("T_obj", m.t_obj_mm)] {
        assert_eq!(v, 0.0, "{name}");
    }
    assert!(m.o_obj < 1e-6, "O_obj {}", m.o_obj);
    assert_eq!((m.c_prec, m.c_rec, m.c_f1), (1.0, 1.0, 1.0));
    // The box is held in 40 of 120 frames.
    assert!((m.c_percent - 40.0 / 120.0).abs() < 1e-6, "C_% {}", m.c_percent);
    assert_eq!(m.p_hand_mm, 0.0, "the palm hovers 2 cm above the box");
    // The body stands still: the floor is the toe joint height, no sliding.
    let toe_z = standing_pose(&skel)[joint::LEFT_FOOT].z;
    assert!((m.h_feet_mm - toe_z * 1000.0).abs() < 1e-3, "H_feet {} vs {}", m.h_feet_mm, toe_z * 1000.0);
    assert_eq!(m.fs_mm, 0.0);
}

#[test]
fn contact_labels_follow_the_palm_distance() {
    let (_, obj, gt) = setup();
    let labels = contact_labels(&gt, &obj);
    for (t, l) in labels.iter().enumerate() {
        assert_eq!(*l, CONTACT_FRAMES.contains(&t), "frame {t}");
    }
}

#[test]
fn shifted_prediction_gives_exactly_the_shift() {
    let (skel, obj, gt) = setup();
    let v = Vec3::new(0.03, -0.04, 0.012);
    let pred = shifted(&gt, v);
    let m = generation_metrics(&pred, &gt, &obj, &skel).expect("metrics");
    let want = v.length() * 1000.0;
    let want_xy = v.truncate().length() * 1000.0;
    for (name, got, w) in [("T_obj", m.t_obj_mm, want), ("T_root", m.t_root_mm, want), ("T_s", m.t_s_mm, want), ("T_e", m.t_e_mm, want), ("T_xy", m.t_xy_mm, want_xy)] {
        assert!((got - w).abs() < 1e-3, "{name}: {got} mm vs {w} mm");
    }
    assert!(m.mpjpe_mm < 1e-3, "root-relative error is unchanged by a shift: {}", m.mpjpe_mm);
    assert!(m.o_obj < 1e-6);
    assert_eq!(m.c_f1, 1.0, "the hand-object relation is unchanged");
    let gt_m = generation_metrics(&gt, &gt, &obj, &skel).expect("metrics");
    assert!((m.h_feet_mm - gt_m.h_feet_mm - v.z * 1000.0).abs() < 1e-2, "floor moves with the body");
}

#[test]
fn foot_sliding_at_known_speed_and_height_matches_the_formula() {
    // 30 frames; every joint moves 0.01 m/frame along x; ankles 0.05 m and toes 0.02 m above z = 0.
    let skel = Skeleton::neutral();
    let base = standing_pose(&skel);
    let frames: Vec<Frame> = (0..30)
        .map(|t| {
            let mut joint_pos = base.map(|p| p + Vec3::X * 0.01 * t as f32);
            for (j, h) in [(joint::LEFT_ANKLE, 0.05), (joint::RIGHT_ANKLE, 0.05), (joint::LEFT_FOOT, 0.02), (joint::RIGHT_FOOT, 0.02)] {
                joint_pos[j].z = h;
            }
            Frame { obj_pos: Vec3::new(5.0, 0.0, 0.2), obj_rot: Mat3::IDENTITY, joint_pos, joint_rot: [Mat3::IDENTITY; NUM_ROT_JOINTS], contact: [0.0; 4] }
        })
        .collect();
    // Moving toes give no static frame, so the floor is 0 (CHOIS's fallback).
    assert_eq!(floor_height_m(&frames), 0.0);
    // By hand: 29 steps of 0.01 m, weight 2 − 2^(h/H); 2^(0.05/0.08) = 2^0.625 = 1.542211,
    // 2^(0.02/0.04) = 2^0.5 = 1.414214; per joint sum / 30 frames × 1000.
    let ankle = 29.0 * 0.01 * (2.0 - 1.542_211) / 30.0 * 1000.0;
    let toe = 29.0 * 0.01 * (2.0 - std::f32::consts::SQRT_2) / 30.0 * 1000.0;
    let want = (2.0 * ankle + 2.0 * toe) / 4.0;
    let got = foot_sliding(&frames, 0.0);
    assert!((got - want).abs() < 1e-3, "FS {got} vs {want}");
    assert!((want - 5.0439).abs() < 1e-3);
    // Above the thresholds nothing counts; a raised floor lowers the joints and weighs them more.
    assert_eq!(foot_sliding(&frames, -0.1), 0.0);
    assert!(foot_sliding(&frames, 0.01) > got);
}

#[test]
fn floor_height_is_the_lowest_dense_cluster_of_static_toes() {
    let skel = Skeleton::neutral();
    let base = standing_pose(&skel);
    // Toes rest at 0.034 m for 20 frames, then at 0.080 m for 20 frames (standing on a step), with
    // a single moving frame in between.
    let frames: Vec<Frame> = (0..41)
        .map(|t| {
            let mut p = base;
            let z = if t < 20 { 0.034 } else if t == 20 { 0.06 } else { 0.080 };
            p[joint::LEFT_FOOT].z = z;
            p[joint::RIGHT_FOOT].z = z;
            Frame { obj_pos: Vec3::ZERO, obj_rot: Mat3::IDENTITY, joint_pos: p, joint_rot: [Mat3::IDENTITY; NUM_ROT_JOINTS], contact: [0.0; 4] }
        })
        .collect();
    assert!((floor_height_m(&frames) - 0.034).abs() < 1e-7, "{}", floor_height_m(&frames));
}

#[test]
fn hand_point_one_centimetre_inside_a_box_gives_ten_millimetres() {
    let obj = EvalObject::new(&TriMesh::cuboid(Vec3::new(0.2, 0.15, 0.1)));
    let rot = Mat3::from_rotation_z(0.8) * Mat3::from_rotation_y(0.3);
    let frame = Frame { obj_pos: Vec3::new(1.0, 2.0, 0.5), obj_rot: rot, joint_pos: [Vec3::ZERO; 24], joint_rot: [Mat3::IDENTITY; NUM_ROT_JOINTS], contact: [0.0; 4] };
    // 1 cm under the top face (rest z = 0.1), away from the edges, posed into the world.
    let point = frame.obj_pos + rot * Vec3::new(0.05, -0.02, 0.09);
    let got = penetration_mm(std::slice::from_ref(&frame), &[vec![point]], &obj);
    assert!((got - 10.0).abs() < 1e-3, "P_hand {got} mm");
    // A second point outside halves the mean.
    let outside = frame.obj_pos + rot * Vec3::new(0.0, 0.0, 0.2);
    let got = penetration_mm(&[frame], &[vec![point, outside]], &obj);
    assert!((got - 5.0).abs() < 1e-3);
}

#[test]
fn hand_block_pressed_one_centimetre_into_a_large_box() {
    // The right hand's block, flat (identity wrist rotation): its lower face is 1 cm below the top
    // of a large box. Of the 218 points the lowest lattice layer (7 × 13 = 91) is 1 cm deep; the
    // next layer (one half-thickness, 12.5 mm, higher) is already outside. Left hand far away.
    let skel = Skeleton::neutral();
    let (centre, half) = skel.hand_block(false);
    let mut pose = standing_pose(&skel);
    let wrist = pose[joint::RIGHT_WRIST];
    let lower_face_z = wrist.z + centre.z - half.z;
    let box_half = Vec3::new(1.0, 1.0, 0.5);
    let box_centre = Vec3::new(wrist.x + centre.x, wrist.y + centre.y, lower_face_z + 0.01 - box_half.z);
    pose[joint::LEFT_WRIST] += Vec3::new(0.0, 5.0, 0.0);
    let frame = Frame { obj_pos: box_centre, obj_rot: Mat3::IDENTITY, joint_pos: pose, joint_rot: [Mat3::IDENTITY; NUM_ROT_JOINTS], contact: [0.0; 4] };
    let obj = EvalObject::new(&TriMesh::cuboid(box_half));
    let per_hand = hand_points_local(&skel, false).len() as f32;
    let layer = (HAND_POINT_LATTICE[0] * HAND_POINT_LATTICE[1]) as f32;
    let want = 10.0 * layer / (2.0 * per_hand);
    let got = hand_penetration_mm(std::slice::from_ref(&frame), &obj, &skel);
    assert!((got - want).abs() < 1e-2, "P_hand {got} vs {want} mm");
    let pts = hand_points_world(&frame, &hand_points_local(&skel, true), &hand_points_local(&skel, false));
    assert_eq!(pts.len(), 2 * per_hand as usize);
}

#[test]
fn mean_over_sequences_is_field_wise() {
    let a = GenerationMetrics { t_s_mm: 2.0, c_f1: 1.0, ..Default::default() };
    let b = GenerationMetrics { t_s_mm: 4.0, c_f1: 0.0, ..Default::default() };
    let m = mean_of(&[a, b]).expect("mean").expect("non-empty");
    assert_eq!((m.t_s_mm, m.c_f1), (3.0, 0.5));
    assert!(mean_of::<GenerationMetrics>(&[]).expect("empty").is_none());
}

#[test]
fn tracking_identical_shifted_truncated_and_missing_contact() {
    let (_, _, reference) = setup();
    let contacts = hand_contacts_from_labels(&reference);
    let same = tracking_metrics(&reference, &contacts, &reference).expect("metrics");
    assert_eq!((same.e_pos_mm, same.e_pos_obj_mm, same.e_vel_obj_mm_per_frame, same.e_acc_obj_mm_per_frame2), (0.0, 0.0, 0.0, 0.0));
    assert!(same.e_rot_rad < 1e-6 && same.e_rot_obj_rad < 1e-6);
    assert!(same.succ && same.succ_cont && same.succ_tgt);
    assert_eq!(same.ttr, 1.0);

    // The object 0.2 m off everywhere: still successful (limit 0.25 m) but never within 0.12 m.
    let off: Vec<Frame> = reference.iter().map(|f| Frame { obj_pos: f.obj_pos + Vec3::new(0.0, 0.2, 0.0), ..f.clone() }).collect();
    let m = tracking_metrics(&off, &contacts, &reference).expect("metrics");
    assert!((m.e_pos_obj_mm - 200.0).abs() < 1e-3 && m.e_vel_obj_mm_per_frame < 1e-3);
    assert!(m.succ && m.succ_tgt && m.ttr == 0.0);
    let far: Vec<Frame> = reference.iter().map(|f| Frame { obj_pos: f.obj_pos + Vec3::new(0.0, 0.3, 0.0), ..f.clone() }).collect();
    assert!(!tracking_metrics(&far, &contacts, &reference).expect("metrics").succ);

    // Terminated after 100 frames: not a success; TTR counts the reference length.
    let m = tracking_metrics(&reference[..100], &contacts[..100], &reference).expect("metrics");
    assert!(!m.succ && (m.ttr - 100.0 / 120.0).abs() < 1e-6);

    // The right hand misses 10 contact frames in a row: tolerated; 11: contact failed.
    let mut missed = contacts.clone();
    for c in &mut missed[50..60] {
        c[1] = false;
    }
    assert!(tracking_metrics(&reference, &missed, &reference).expect("metrics").succ_cont);
    missed[60][1] = false;
    assert!(!tracking_metrics(&reference, &missed, &reference).expect("metrics").succ_cont);
    assert!(tracking_metrics(&reference, &contacts, &reference[..50]).is_err(), "simulation longer than reference");
}

#[test]
fn tracking_errors_of_a_known_body_shift_and_turns() {
    // Every joint 0.1 m off and every joint rotation turned by 0.3 rad; the object turned by 0.2 rad.
    let (_, _, reference) = setup();
    let sim: Vec<Frame> = reference
        .iter()
        .map(|f| Frame {
            joint_pos: f.joint_pos.map(|p| p + Vec3::new(0.06, 0.0, -0.08)),
            joint_rot: f.joint_rot.map(|r| r * Mat3::from_rotation_y(0.3)),
            obj_rot: Mat3::from_rotation_x(0.2) * f.obj_rot,
            ..f.clone()
        })
        .collect();
    let m = tracking_metrics(&sim, &hand_contacts_from_labels(&sim), &reference).expect("metrics");
    assert!((m.e_pos_mm - 100.0).abs() < 1e-3, "E_pos {}", m.e_pos_mm);
    assert!((m.e_rot_rad - 0.3).abs() < 1e-4, "E_rot {}", m.e_rot_rad);
    assert!((m.e_rot_obj_rad - 0.2).abs() < 1e-4, "E_rot_obj {}", m.e_rot_obj_rad);
    assert_eq!(m.e_pos_obj_mm, 0.0);
    assert!(m.succ, "0.1 m mean body error is within the 0.5 m limit");
}

#[test]
fn tracking_velocity_and_acceleration_errors_by_hand() {
    // Reference object at rest; simulated object accelerates: x_t = 0.001·t² m.
    let (_, _, reference) = setup();
    let still: Vec<Frame> = reference.iter().map(|f| Frame { obj_pos: Vec3::ZERO, ..f.clone() }).collect();
    let sim: Vec<Frame> = still.iter().enumerate().map(|(t, f)| Frame { obj_pos: Vec3::X * 0.001 * (t * t) as f32, ..f.clone() }).collect();
    let contacts = hand_contacts_from_labels(&sim);
    let m = tracking_metrics(&sim, &contacts, &still).expect("metrics");
    // Second difference is 0.002 m everywhere = 2 mm/frame²; velocity (2t+1)·0.001 m averages to
    // 0.001·(2·59 + 1) m over t = 0..118 (mean t = 59) = 119 mm/frame.
    assert!((m.e_acc_obj_mm_per_frame2 - 2.0).abs() < 1e-2, "{}", m.e_acc_obj_mm_per_frame2);
    assert!((m.e_vel_obj_mm_per_frame - 119.0).abs() < 1e-2, "{}", m.e_vel_obj_mm_per_frame);
}
