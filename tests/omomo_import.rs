//! OMOMO import on .npz files this test writes itself. The expected joint positions are built
//! independently of the importer's axis conversion: the SMPL-frame offsets are our neutral offsets
//! with axes relabelled by hand (SMPL x = our y (left), SMPL y = our z (up), SMPL z = our x
//! (forward)), and the expected poses come from the rest positions plus plain rotations.

use glam::{Mat3, Quat, Vec3};
use hoi_gpu::data::dataset::Dataset;
use hoi_gpu::data::omomo::{import, OmomoSequence};
use hoi_gpu::geometry::mesh::TriMesh;
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::skeleton::{joint, neutral_rest_offsets, Skeleton};
use npyz::WriterBuilder;
use std::f32::consts::FRAC_PI_2;
use std::path::Path;

const T: usize = 6;
const TRANS2JOINT: Vec3 = Vec3::new(0.01, -0.02, 0.3);
/// Captured (raw) cube: half extent 0.2 around (1, 2, 3), scaled by 0.5 to a 0.1 m half cube.
const RAW_CENTRE: Vec3 = Vec3::new(1.0, 2.0, 3.0);
const SCALE: f32 = 0.5;

fn smpl_from_ours(v: Vec3) -> Vec3 {
    Vec3::new(v.y, v.z, v.x)
}

/// Root rotation of a body standing upright and facing +x: SMPL x -> world y, y -> z, z -> x.
fn upright() -> Mat3 {
    Mat3::from_cols(Vec3::Y, Vec3::Z, Vec3::X)
}

struct Fixture {
    pelvis: Vec<Vec3>,
    yaw: Vec<f32>,
    elbow_bend: Vec<f32>,
    box_centre: Vec<Vec3>,
}

/// Frames 0-2 stand still (box beside the left palm), 3 turns 90° to the left, 4-5 are lifted
/// 0.5 m off the floor (frame 4 with the left elbow bent 90° about the forward axis).
fn fixture() -> Fixture {
    let skel = Skeleton::neutral();
    let h = skel.pelvis_rest_height();
    let left_palm = Vec3::new(0.0, 0.0, h) + skel.rest_positions()[joint::LEFT_PALM];
    let beside_palm = left_palm + Vec3::new(0.0, 0.13, 0.0);
    Fixture {
        pelvis: (0..T).map(|t| Vec3::new(0.0, 0.0, if t >= 4 { h + 0.5 } else { h })).collect(),
        yaw: (0..T).map(|t| if t == 3 { FRAC_PI_2 } else { 0.0 }).collect(),
        elbow_bend: (0..T).map(|t| if t == 4 { FRAC_PI_2 } else { 0.0 }).collect(),
        box_centre: (0..T).map(|t| if t <= 2 { beside_palm } else { Vec3::new(3.0, 3.0, 0.1) }).collect(),
    }
}

fn raw_cube() -> TriMesh {
    let mut m = TriMesh::cuboid(Vec3::splat(0.2));
    m.vertices.iter_mut().for_each(|v| *v += RAW_CENTRE);
    m
}

fn write_array(w: &mut npyz::npz::NpzWriter<std::io::BufWriter<std::fs::File>>, name: &str, shape: &[u64], data: &[f32], f64s: bool) {
    if f64s {
        let mut a = w.array::<f64>(name, Default::default()).expect("entry").default_dtype().shape(shape).begin_nd().expect("begin");
        a.extend(data.iter().map(|v| *v as f64)).expect("data");
        a.finish().expect("finish");
    } else {
        let mut a = w.array::<f32>(name, Default::default()).expect("entry").default_dtype().shape(shape).begin_nd().expect("begin");
        a.extend(data.iter().copied()).expect("data");
        a.finish().expect("finish");
    }
}

/// Writes the fixture as `<dir>/<name>.npz`, leaving out `skip` and giving `pose_body` `pose_cols`
/// columns (63 is right).
fn write_fixture(dir: &Path, name: &str, skip: &str, pose_cols: u64) {
    let fx = fixture();
    let rot = Mat3::from_rotation_z(FRAC_PI_2);
    let offsets: Vec<f32> = neutral_rest_offsets().iter().flat_map(|o| smpl_from_ours(*o).to_array()).collect();
    let trans: Vec<f32> = fx.pelvis.iter().flat_map(|p| (*p + TRANS2JOINT).to_array()).collect();
    let root: Vec<f32> = fx.yaw.iter().flat_map(|y| Quat::from_mat3(&(Mat3::from_rotation_z(*y) * upright())).to_scaled_axis().to_array()).collect();
    let mut pose = vec![0.0f32; T * pose_cols as usize];
    for t in 0..T {
        // pose_body holds joints 1..22; the left elbow (18) bends about SMPL z (our forward axis).
        let o = t * pose_cols as usize + 3 * (joint::LEFT_ELBOW - 1);
        pose[o + 2] = fx.elbow_bend[t];
    }
    let obj_trans: Vec<f32> = fx.box_centre.iter().flat_map(|c| (*c - SCALE * (rot * RAW_CENTRE)).to_array()).collect();
    let obj_rot: Vec<f32> = (0..T).flat_map(|_| rot.transpose().to_cols_array()).collect();
    let t = T as u64;
    let mut w = npyz::npz::NpzWriter::create(dir.join(format!("{name}.npz"))).expect("create npz");
    let arrays: [(&str, Vec<u64>, Vec<f32>); 8] = [
        ("trans", vec![t, 3], trans),
        ("root_orient", vec![t, 3], root),
        ("pose_body", vec![t, pose_cols], pose),
        ("rest_offsets", vec![24, 3], offsets),
        ("trans2joint", vec![3], TRANS2JOINT.to_array().to_vec()),
        ("obj_trans", vec![t, 3, 1], obj_trans),
        ("obj_rot", vec![t, 3, 3], obj_rot),
        ("obj_scale", vec![t], vec![SCALE; T]),
    ];
    for (i, (key, shape, data)) in arrays.iter().enumerate() {
        if *key != skip {
            write_array(&mut w, key, shape, data, i % 2 == 0);
        }
    }
}

fn write_mesh(dir: &Path, object: &str) {
    std::fs::write(dir.join(format!("{object}_cleaned_simplified.obj")), raw_cube().to_obj_string()).expect("write mesh");
}

fn close(a: Vec3, b: Vec3, what: &str) {
    assert!((a - b).length() < 1e-4, "{what}: {a} vs {b}");
}

#[test]
fn import_builds_a_dataset_with_our_axes_object_pose_contacts_and_split() {
    let input = tempfile::tempdir().expect("tempdir");
    let meshes = tempfile::tempdir().expect("tempdir");
    let out = tempfile::tempdir().expect("tempdir");
    write_fixture(input.path(), "sub3_smallbox_000", "", 63);
    write_fixture(input.path(), "sub16_smallbox_001", "", 63);
    write_mesh(meshes.path(), "smallbox");
    let counted = std::sync::atomic::AtomicUsize::new(0);
    let report = import(input.path(), Some(meshes.path()), out.path(), &|| {
        counted.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .expect("import");
    assert_eq!((report.train_sequences, report.test_sequences, report.frames), (1, 1, 2 * T));
    assert_eq!(counted.into_inner(), 2);
    assert_eq!(report.object_scales["smallbox"], SCALE);
    assert!(report.scale_mismatches.is_empty());

    let ds = Dataset::open(out.path()).expect("open imported dataset");
    assert_eq!(ds.train.sequences[0].name, "sub3_smallbox_000");
    assert_eq!(ds.train.sequences[0].subject, 3);
    assert_eq!(ds.test.sequences[0].name, "sub16_smallbox_001");
    assert!(ds.info.split_rule.contains("sub16"));
    let mesh = hoi_gpu::geometry::mesh::load_obj(&ds.object_path("smallbox")).expect("mesh");
    close(mesh.centroid(), Vec3::ZERO, "rest mesh centred");
    let (lo, hi) = mesh.aabb();
    close(hi - lo, Vec3::splat(0.2), "mesh scaled to metres");

    let skel = Skeleton::neutral();
    let rest = skel.rest_positions();
    let stored: Vec<[f32; 3]> = ds.train.sequences[0].rest_offsets.clone().expect("rest offsets");
    for (j, o) in stored.iter().enumerate() {
        close(Vec3::from_array(*o), skel.offsets[j], "rest offsets in our axes");
    }
    let fx = fixture();
    let frames: Vec<Frame> = (0..T).map(|t| Frame::from_vector(ds.train.frame(0, t)).expect("frame")).collect();
    for t in [0, 5] {
        for (p, r) in frames[t].joint_pos.iter().zip(rest) {
            close(*p, fx.pelvis[t] + r, "upright T-pose");
        }
        assert!(frames[t].joint_rot[joint::SPINE2].abs_diff_eq(Mat3::IDENTITY, 1e-4), "identity = upright facing +x");
    }
    let turn = Mat3::from_rotation_z(FRAC_PI_2);
    close(frames[3].joint_pos[joint::HEAD], fx.pelvis[3] + turn * rest[joint::HEAD], "turned left");
    assert!(frames[3].joint_rot[0].abs_diff_eq(turn, 1e-4));
    let elbow = frames[4].joint_pos[joint::LEFT_ELBOW];
    close(elbow, fx.pelvis[4] + rest[joint::LEFT_ELBOW], "elbow");
    close(frames[4].joint_pos[joint::LEFT_WRIST], elbow + Mat3::from_rotation_x(FRAC_PI_2) * skel.offsets[joint::LEFT_WRIST], "forearm bent about forward");
    for (f, c) in frames.iter().zip(&fx.box_centre) {
        close(f.obj_pos, *c, "object centroid = s R c + t");
        assert!(f.obj_rot.abs_diff_eq(turn, 1e-5));
    }
    let contacts: Vec<[f32; 4]> = frames.iter().map(|f| f.contact).collect();
    let expect: Vec<[f32; 4]> = (0..T)
        .map(|t| [if t <= 2 { 1.0 } else { 0.0 }, 0.0, if t <= 1 { 1.0 } else { 0.0 }, if t <= 1 { 1.0 } else { 0.0 }])
        .collect();
    assert_eq!(contacts, expect, "left palm 3 cm from the box while beside it; feet planted while low and still");
}

/// One OMOMO-like sequence of a body in the SMPL-X rest pose with root_orient = 90° about world x,
/// written with nothing from the importer's axis conversion.
fn write_rotated_about_x(dir: &Path, name: &str, pelvis: Vec3) {
    let t = T as u64;
    let offsets: Vec<f32> = neutral_rest_offsets().iter().flat_map(|o| smpl_from_ours(*o).to_array()).collect();
    let trans: Vec<f32> = (0..T).flat_map(|_| (pelvis + TRANS2JOINT).to_array()).collect();
    let root: Vec<f32> = (0..T).flat_map(|_| [FRAC_PI_2, 0.0, 0.0]).collect();
    let obj_trans: Vec<f32> = (0..T).flat_map(|_| (Vec3::new(3.0, 3.0, 0.1) - SCALE * RAW_CENTRE).to_array()).collect();
    let mut w = npyz::npz::NpzWriter::create(dir.join(format!("{name}.npz"))).expect("create npz");
    write_array(&mut w, "trans", &[t, 3], &trans, false);
    write_array(&mut w, "root_orient", &[t, 3], &root, false);
    write_array(&mut w, "pose_body", &[t, 63], &vec![0.0; T * 63], false);
    write_array(&mut w, "rest_offsets", &[24, 3], &offsets, false);
    write_array(&mut w, "trans2joint", &[3], &TRANS2JOINT.to_array(), false);
    write_array(&mut w, "obj_trans", &[t, 3, 1], &obj_trans, false);
    write_array(&mut w, "obj_rot", &[t, 3, 3], &Mat3::IDENTITY.to_cols_array().repeat(T), false);
    write_array(&mut w, "obj_scale", &[t], &[SCALE; T], false);
}

#[test]
fn smplx_axes_by_hand_a_body_turned_90_degrees_about_world_x() {
    // SMPL-X body frame: +y up, +z the facing direction, +x the body's left. The rotation of
    // 90° about world x takes (x, y, z) to (x, −z, y): up → +z (upright), facing → −y, left → +x.
    let input = tempfile::tempdir().expect("tempdir");
    let meshes = tempfile::tempdir().expect("tempdir");
    let out = tempfile::tempdir().expect("tempdir");
    let pelvis = Vec3::new(1.0, 2.0, Skeleton::neutral().pelvis_rest_height());
    write_rotated_about_x(input.path(), "sub3_smallbox_007", pelvis);
    write_mesh(meshes.path(), "smallbox");
    import(input.path(), Some(meshes.path()), out.path(), &|| {}).expect("import");
    let ds = Dataset::open(out.path()).expect("open");
    let f = Frame::from_vector(ds.train.frame(0, 2)).expect("frame");
    for (j, rest) in Skeleton::neutral().rest_positions().iter().enumerate() {
        let smpl = smpl_from_ours(*rest); // the joint in the SMPL-X body frame, relative to the pelvis
        close(f.joint_pos[j], pelvis + Vec3::new(smpl.x, -smpl.z, smpl.y), &format!("joint {j}"));
    }
    let p = f.joint_pos[joint::PELVIS];
    assert!(f.joint_pos[joint::HEAD].z > p.z + 0.4, "upright: head {} above pelvis {}", f.joint_pos[joint::HEAD], p);
    assert!(f.joint_pos[joint::LEFT_HIP].x > p.x + 0.03 && f.joint_pos[joint::RIGHT_HIP].x < p.x - 0.03, "left is world +x");
    assert!(f.joint_pos[joint::LEFT_FOOT].y < p.y - 0.05, "toes point along the facing direction, world −y");
    // In hoi-gpu's convention identity is "upright, facing +x"; facing −y is a −90° turn about z.
    assert!(f.joint_rot[0].abs_diff_eq(Mat3::from_rotation_z(-FRAC_PI_2), 1e-4), "pelvis rotation {:?}", f.joint_rot[0]);
}

fn import_error(prepare: impl Fn(&Path, &Path)) -> String {
    let input = tempfile::tempdir().expect("tempdir");
    let meshes = tempfile::tempdir().expect("tempdir");
    let out = tempfile::tempdir().expect("tempdir");
    prepare(input.path(), meshes.path());
    let err = import(input.path(), Some(meshes.path()), &out.path().join("ds"), &|| {}).expect_err("import must fail");
    assert!(!out.path().join("ds").exists(), "nothing written on error");
    format!("{err:#}")
}

#[test]
fn malformed_inputs_give_clear_errors() {
    let e = import_error(|i, m| {
        write_fixture(i, "sub2_spaceship_000", "", 63);
        write_mesh(m, "spaceship");
    });
    assert!(e.contains("spaceship") && e.contains("largebox"), "{e}");
    let e = import_error(|i, m| {
        write_fixture(i, "sub2_smallbox_000", "obj_scale", 63);
        write_mesh(m, "smallbox");
    });
    assert!(e.contains("obj_scale") && e.contains("missing") && e.contains("sub2_smallbox_000.npz"), "{e}");
    let e = import_error(|i, m| {
        write_fixture(i, "sub2_smallbox_000", "", 60);
        write_mesh(m, "smallbox");
    });
    assert!(e.contains("pose_body") && e.contains("shape"), "{e}");
    let e = import_error(|i, m| {
        std::fs::write(i.join("sub2_smallbox_000.npz"), b"PK\x03\x04 this is not really a zip").expect("write");
        write_mesh(m, "smallbox");
    });
    assert!(e.contains("sub2_smallbox_000.npz") && e.contains("npz"), "{e}");
    let e = import_error(|i, _| write_fixture(i, "sub2_smallbox_000", "", 63));
    assert!(e.contains("smallbox_cleaned_simplified.obj") && e.contains("--meshes"), "{e}");
    let e = import_error(|i, m| {
        write_fixture(i, "sub20_smallbox_000", "", 63);
        write_mesh(m, "smallbox");
    });
    assert!(e.contains("subject 20"), "{e}");
    let e = import_error(|_, _| {});
    assert!(e.contains("no .npz files"), "{e}");
    let missing = tempfile::tempdir().expect("tempdir");
    let err = import(&missing.path().join("absent"), None, missing.path(), &|| {}).expect_err("no input");
    assert!(format!("{err:#}").contains("does not exist"));
}

#[test]
fn sequence_reader_accepts_both_float_widths() {
    let dir = tempfile::tempdir().expect("tempdir");
    write_fixture(dir.path(), "sub1_mop_004", "", 63);
    let s = OmomoSequence::read_npz(&dir.path().join("sub1_mop_004.npz")).expect("read");
    assert_eq!((s.subject, s.object.as_str(), s.len()), (1, "mop", T));
    assert_eq!(s.obj_scale, vec![SCALE; T]);
    close(s.trans2joint, TRANS2JOINT, "trans2joint");
    assert!((s.object_scale().expect("constant scale") - SCALE).abs() < 1e-6);
}

#[test]
fn import_omomo_command_writes_a_dataset() {
    let input = tempfile::tempdir().expect("tempdir");
    let out = tempfile::tempdir().expect("tempdir");
    write_fixture(input.path(), "sub5_smallbox_002", "", 63);
    std::fs::create_dir_all(input.path().join("captured_objects")).expect("mkdir");
    write_mesh(&input.path().join("captured_objects"), "smallbox");
    let ds = out.path().join("omomo");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_hoi-gpu"))
        .args(["data", "import-omomo", "--input", input.path().to_str().expect("utf-8"), "--out", ds.to_str().expect("utf-8")])
        .output()
        .expect("run hoi-gpu");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(String::from_utf8_lossy(&run.stdout).contains("1 train + 0 test sequences, 6 frames"));
    assert_eq!(Dataset::open(&ds).expect("dataset").train.sequences[0].name, "sub5_smallbox_002");
}
