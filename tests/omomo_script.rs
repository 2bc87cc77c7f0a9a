//! `tools/omomo_to_npz.py` on a tiny pickle shaped like OMOMO's, then the Rust importer on its
//! output. Needs a Python with numpy and joblib (`HOI_GPU_PYTHON`, default `python3`; `.ci/run`
//! installs them); without them the tests fail and say so, rather than pass unchecked.

use glam::Vec3;
use hoi_gpu::data::dataset::Dataset;
use hoi_gpu::data::omomo::import;
use hoi_gpu::geometry::mesh::TriMesh;
use hoi_gpu::motion::features::Frame;
use hoi_gpu::motion::skeleton::{neutral_rest_offsets, Skeleton};
use std::path::Path;
use std::process::Command;

const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/omomo_to_npz.py");

fn python() -> String {
    std::env::var("HOI_GPU_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

fn require_python() {
    let ok = Command::new(python()).args(["-c", "import numpy, joblib"]).output().is_ok_and(|o| o.status.success());
    assert!(
        ok,
        "{} cannot import numpy and joblib: `{0} -m pip install numpy joblib` (bash .ci/run does), or set HOI_GPU_PYTHON to a Python that has them",
        python()
    );
}

/// Writes an OMOMO-shaped pickle with two sequences (one with `obj_bottom_*` like the mop), or one
/// whose record lacks `obj_rot` when `broken`. The body stands upright facing +x.
fn write_pickle(dir: &Path, broken: bool) -> std::path::PathBuf {
    let offsets: Vec<[f32; 3]> = neutral_rest_offsets().iter().map(|o| [o.y, o.z, o.x]).collect();
    let pelvis_z = Skeleton::neutral().pelvis_rest_height();
    let spec = serde_json::json!({"offsets": offsets, "pelvis_z": pelvis_z, "broken": broken});
    let pickle = dir.join("test_diffusion_manip_seq_joints24.p");
    let code = r#"
import json, sys, joblib, numpy as np
spec = json.loads(sys.argv[1]); T = 5
aa = np.full(3, 2 * np.pi / 3 / np.sqrt(3))
def record(name, extra):
    r = {"seq_name": name, "betas": np.zeros((1, 16)), "gender": "male",
         "trans": np.tile([0.0, 0.0, spec["pelvis_z"]], (T, 1)) + np.arange(T)[:, None] * [0.02, 0, 0],
         "root_orient": np.tile(aa, (T, 1)), "pose_body": np.zeros((T, 63)),
         "rest_offsets": np.array(spec["offsets"]), "trans2joint": np.zeros(3),
         "obj_trans": np.tile([[2.0], [0.0], [0.1]], (T, 1, 1)), "obj_rot": np.tile(np.eye(3), (T, 1, 1)),
         "obj_scale": np.ones(T), "obj_com_pos": np.tile([2.0, 0.0, 0.1], (T, 1))}
    r.update(extra)
    return r
data = {0: record("sub16_mop_000", {"obj_bottom_trans": np.zeros((T, 3, 1)), "obj_bottom_rot": np.tile(np.eye(3), (T, 1, 1)), "obj_bottom_scale": np.ones(T)}),
        1: record("sub4_mop_001", {})}
if spec["broken"]:
    del data[1]["obj_rot"]
joblib.dump(data, sys.argv[2])
"#;
    let out = Command::new(python()).args(["-c", code, &spec.to_string(), pickle.to_str().expect("utf-8 path")]).output().expect("run python");
    assert!(out.status.success(), "fixture pickle: {}", String::from_utf8_lossy(&out.stderr));
    pickle
}

fn convert(pickle: &Path, out: &Path) -> std::process::Output {
    Command::new(python()).args([SCRIPT, pickle.to_str().expect("utf-8"), "--out", out.to_str().expect("utf-8")]).output().expect("run script")
}

#[test]
fn script_converts_pickles_that_the_importer_reads() {
    require_python();
    let dir = tempfile::tempdir().expect("tempdir");
    let npz = dir.path().join("npz");
    let run = convert(&write_pickle(dir.path(), false), &npz);
    assert!(run.status.success(), "script failed: {}", String::from_utf8_lossy(&run.stderr));
    assert!(npz.join("sub16_mop_000.npz").is_file() && npz.join("sub4_mop_001.npz").is_file());
    let mut mop = TriMesh::cuboid(Vec3::new(0.02, 0.02, 0.7));
    mop.vertices.iter_mut().for_each(|v| *v += Vec3::new(0.0, 0.0, 0.7));
    std::fs::create_dir_all(npz.join("captured_objects")).expect("mkdir");
    std::fs::write(npz.join("captured_objects/mop_cleaned_simplified.obj"), mop.to_obj_string()).expect("mesh");

    let ds_dir = dir.path().join("ds");
    let report = import(&npz, None, &ds_dir, &|| {}).expect("import converted npz");
    assert_eq!((report.train_sequences, report.test_sequences, report.frames), (1, 1, 10));
    let ds = Dataset::open(&ds_dir).expect("open");
    assert_eq!(ds.test.sequences[0].name, "sub16_mop_000");
    let rest = Skeleton::neutral().rest_positions();
    let f = Frame::from_vector(ds.train.frame(0, 4)).expect("frame");
    let pelvis = Vec3::new(0.08, 0.0, Skeleton::neutral().pelvis_rest_height());
    for (j, (got, offset)) in f.joint_pos.iter().zip(&rest).enumerate() {
        assert!((*got - (pelvis + *offset)).length() < 1e-4, "joint {j}: {got}");
    }
    assert!((f.obj_pos - Vec3::new(2.0, 0.0, 0.8)).length() < 1e-4, "centroid of the mesh at obj_trans: {}", f.obj_pos);
}

#[test]
fn script_names_the_missing_field() {
    require_python();
    let dir = tempfile::tempdir().expect("tempdir");
    let run = convert(&write_pickle(dir.path(), true), &dir.path().join("npz"));
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("sub4_mop_001") && err.contains("obj_rot"), "{err}");
}
