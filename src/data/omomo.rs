//! Import of the public OMOMO (FullBodyManipulation) data, converted to one `.npz` per sequence by
//! `tools/omomo_to_npz.py`, into a hoi-gpu dataset folder (DATA.md).
//!
//! Conventions and transforms:
//! - OMOMO's world is already z up (floor at z = 0), metres, 30 fps; positions are kept as they are.
//! - SMPL-X's rest offsets live in the body model's own frame (y up, facing +z, +x = the body's
//!   left); hoi-gpu's body frame is x forward, y left, z up. With `C` the rotation taking SMPL body
//!   coordinates to ours (ours = (z, x, y) of SMPL, [`smpl_to_body`]): offsets become `C·o`, the
//!   root's local rotation `R_root·Cᵀ`, every other local rotation `C·R·Cᵀ`. World joint positions
//!   are unchanged by this; the global rotations become `G·Cᵀ`, so identity means "standing upright
//!   facing +x" like every other hoi-gpu motion.
//! - The pelvis joint is `trans − trans2joint` (OMOMO and CHOIS write `trans = pelvis + trans2joint`).
//! - Object: a world vertex is `s·R·v + t` (`obj_scale`, `obj_rot`, `obj_trans`) for a vertex `v` of
//!   the captured mesh. The dataset's mesh is `s·(v − c̄)` (scaled to metres and re-centred at its
//!   vertex centroid `c̄`), so the frame's object position is the world centroid `s·R·c̄ + t` and its
//!   rotation is `R`.
//! - Contacts: a hand is in contact when its palm joint is within [`HAND_CONTACT_M`] of the object's
//!   surface (CHOIS's rule; we use the nearest surface point, CHOIS the nearest vertex); a foot when
//!   its toe or ankle is near the floor and nearly still ([`FOOT_TOE_HEIGHT_M`],
//!   [`FOOT_ANKLE_HEIGHT_M`], [`FOOT_SPEED_M_S`]).
//! - Split by subject: sub1-sub15 train, sub16-sub17 test.
//! - Mop and vacuum are articulated in OMOMO (`obj_bottom_*`); we pose their whole mesh with the
//!   top part's transform.

use crate::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split, SplitName};
use crate::geometry::mesh::{load_obj, TriMesh};
use crate::geometry::objects::OBJECT_NAMES;
use crate::geometry::query::MeshQuery;
use crate::motion::features::{Frame, FRAME_DIM};
use crate::motion::fk::forward;
use crate::motion::rotation::mat3_from_rows;
use crate::motion::skeleton::{joint, Skeleton, NUM_JOINTS, NUM_ROT_JOINTS};
use anyhow::{bail, ensure, Context, Result};
use glam::{Mat3, Quat, Vec3};
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

/// OMOMO's frame rate.
pub const OMOMO_FPS: f32 = 30.0;
/// Palm-to-surface distance below which a hand is in contact (m).
pub const HAND_CONTACT_M: f32 = 0.05;
/// Toe joint height above the floor below which a still foot is planted (m).
pub const FOOT_TOE_HEIGHT_M: f32 = 0.06;
/// Ankle joint height above the floor below which a still foot is planted (m).
pub const FOOT_ANKLE_HEIGHT_M: f32 = 0.11;
/// Speed below which a low foot joint counts as still (m/s).
pub const FOOT_SPEED_M_S: f32 = 0.3;
/// Largest relative spread of `obj_scale` tolerated: within a sequence, and between a sequence
/// and the object's reference scale before a warning.
pub const SCALE_TOLERANCE: f32 = 0.02;

/// Rotation taking SMPL body-frame coordinates (y up, facing +z, +x left) to hoi-gpu's
/// (x forward, y left, z up): ours = (z, x, y).
pub fn smpl_to_body() -> Mat3 {
    Mat3::from_cols(Vec3::Y, Vec3::Z, Vec3::X)
}

/// Keys every `.npz` must hold (see `tools/omomo_to_npz.py`).
pub const REQUIRED_KEYS: [&str; 8] = ["trans", "root_orient", "pose_body", "rest_offsets", "trans2joint", "obj_trans", "obj_rot", "obj_scale"];

/// One OMOMO sequence as stored in its `.npz` (OMOMO's axes and units).
#[derive(Clone, Debug, PartialEq)]
pub struct OmomoSequence {
    /// `sub<k>_<object>_<idx>`.
    pub name: String,
    pub subject: u32,
    pub object: String,
    pub trans: Vec<Vec3>,
    /// Pelvis rotation per frame, axis-angle (rad).
    pub root_orient: Vec<Vec3>,
    /// 21 body joint rotations per frame (joints 1..22), axis-angle relative to the parent.
    pub pose_body: Vec<[Vec3; 21]>,
    /// Rest offsets in the SMPL body frame (m).
    pub rest_offsets: [Vec3; NUM_JOINTS],
    pub trans2joint: Vec3,
    pub obj_trans: Vec<Vec3>,
    pub obj_rot: Vec<Mat3>,
    pub obj_scale: Vec<f32>,
}

/// Subject number and object name from `sub<k>_<object>_<idx>`.
pub fn parse_sequence_name(name: &str) -> Result<(u32, String)> {
    let mut parts = name.split('_');
    let (sub, object) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    let subject = sub.strip_prefix("sub").and_then(|k| k.parse::<u32>().ok())
        .with_context(|| format!("sequence name `{name}` does not start with sub<k>_ (expected sub<k>_<object>_<idx>)"))?;
    ensure!(!object.is_empty() && parts.next().is_some(), "sequence name `{name}` is not sub<k>_<object>_<idx>");
    Ok((subject, object.to_string()))
}

/// Split of a subject: 1-15 train, 16-17 test.
pub fn split_of_subject(subject: u32) -> Result<SplitName> {
    match subject {
        1..=15 => Ok(SplitName::Train),
        16..=17 => Ok(SplitName::Test),
        _ => bail!("subject {subject} is outside OMOMO's sub1-sub17"),
    }
}

type Npz = npyz::npz::NpzArchive<BufReader<File>>;

/// Opens array `key`, with errors that say what is missing.
fn open_array<'a>(npz: &'a mut Npz, key: &str) -> Result<npyz::NpyFile<npyz::zip::read::ZipFile<'a>>> {
    npz.by_name(key)
        .with_context(|| format!("array `{key}` cannot be read (corrupt .npz?)"))?
        .with_context(|| format!("array `{key}` is missing (expected {}; convert OMOMO pickles with tools/omomo_to_npz.py)", REQUIRED_KEYS.join(", ")))
}

/// An array of floats (float32 or float64) whose shape is `want` (None = any size).
fn read_floats(npz: &mut Npz, key: &str, want: &[Option<u64>]) -> Result<Vec<f32>> {
    read_floats_of_shapes(npz, key, &[want])
}

/// An array of floats whose shape is one of `wants`.
fn read_floats_of_shapes(npz: &mut Npz, key: &str, wants: &[&[Option<u64>]]) -> Result<Vec<f32>> {
    let npy = open_array(npz, key)?;
    let shape = npy.shape().to_vec();
    let fits = |want: &[Option<u64>]| shape.len() == want.len() && shape.iter().zip(want).all(|(s, w)| w.is_none_or(|w| w == *s));
    let show = |w: &[Option<u64>]| format!("[{}]", w.iter().map(|d| d.map_or("T".to_string(), |d| d.to_string())).collect::<Vec<_>>().join(", "));
    ensure!(wants.iter().any(|w| fits(w)), "array `{key}` has shape {shape:?}, expected {}", wants.iter().map(|w| show(w)).collect::<Vec<_>>().join(" or "));
    ensure!(shape.len() < 2 || npy.order() == npyz::Order::C, "array `{key}` is stored in Fortran order; save it C-contiguous");
    let values: Vec<f32> = match npy.into_vec::<f64>() {
        Ok(v) => v.into_iter().map(|x| x as f32).collect(),
        Err(_) => open_array(npz, key)?.into_vec::<f32>().with_context(|| format!("array `{key}` is not float32 or float64"))?,
    };
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        bail!("array `{key}` has a NaN or infinite value at flat index {i}");
    }
    Ok(values)
}

fn vec3s(v: &[f32]) -> Vec<Vec3> {
    v.chunks_exact(3).map(Vec3::from_slice).collect()
}

impl OmomoSequence {
    /// Reads one converted sequence; the name comes from `seq_name` or else the file name.
    pub fn read_npz(path: &Path) -> Result<OmomoSequence> {
        Self::read_npz_inner(path).with_context(|| format!("cannot import {}", path.display()))
    }

    fn read_npz_inner(path: &Path) -> Result<OmomoSequence> {
        let mut npz = npyz::npz::NpzArchive::open(path).context("not a readable .npz (zip) file")?;
        let name = match npz.by_name("seq_name")? {
            Some(a) => a.into_vec::<String>().ok().and_then(|v| v.into_iter().next()).context("array `seq_name` is not a string")?,
            None => path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        };
        let (subject, object) = parse_sequence_name(&name)?;
        let trans = vec3s(&read_floats(&mut npz, "trans", &[None, Some(3)])?);
        let t = Some(trans.len() as u64);
        ensure!(!trans.is_empty(), "sequence {name} has no frames");
        let root_orient = vec3s(&read_floats(&mut npz, "root_orient", &[t, Some(3)])?);
        let pose_body = read_floats(&mut npz, "pose_body", &[t, Some(63)])?
            .chunks_exact(63)
            .map(|f| std::array::from_fn(|j| Vec3::from_slice(&f[3 * j..])))
            .collect();
        let offsets = vec3s(&read_floats(&mut npz, "rest_offsets", &[Some(24), Some(3)])?);
        let trans2joint = Vec3::from_slice(&read_floats(&mut npz, "trans2joint", &[Some(3)])?);
        let obj_trans = read_floats_of_shapes(&mut npz, "obj_trans", &[&[t, Some(3)], &[t, Some(3), Some(1)]])?;
        let obj_rot = read_floats(&mut npz, "obj_rot", &[t, Some(3), Some(3)])?
            .chunks_exact(9)
            .map(|r| mat3_from_rows(&std::array::from_fn(|i| r[i])))
            .collect();
        let obj_scale = read_floats(&mut npz, "obj_scale", &[t])?;
        ensure!(obj_scale.iter().all(|s| *s > 0.0), "array `obj_scale` has a value that is not positive");
        Ok(OmomoSequence {
            name, subject, object, trans, root_orient, pose_body,
            rest_offsets: std::array::from_fn(|j| offsets[j]),
            trans2joint, obj_trans: vec3s(&obj_trans), obj_rot, obj_scale,
        })
    }

    pub fn len(&self) -> usize {
        self.trans.len()
    }

    pub fn is_empty(&self) -> bool {
        self.trans.is_empty()
    }

    /// The subject's skeleton in hoi-gpu's body frame.
    pub fn skeleton(&self) -> Skeleton {
        let c = smpl_to_body();
        Skeleton::from_offsets(self.rest_offsets.map(|o| c * o))
    }

    /// The sequence's object scale (mean of `obj_scale`); an error if it changes within the sequence.
    pub fn object_scale(&self) -> Result<f32> {
        let mean = self.obj_scale.iter().sum::<f32>() / self.obj_scale.len() as f32;
        let (lo, hi) = self.obj_scale.iter().fold((f32::INFINITY, 0.0f32), |(lo, hi), s| (lo.min(*s), hi.max(*s)));
        ensure!((hi - lo) <= SCALE_TOLERANCE * mean, "sequence {}: obj_scale varies from {lo} to {hi} within the sequence", self.name);
        Ok(mean)
    }

    /// Local joint rotations of frame `t` in hoi-gpu's body frame (see the module doc).
    fn local_rotations(&self, t: usize) -> [Quat; NUM_ROT_JOINTS] {
        let c = Quat::from_mat3(&smpl_to_body());
        let mut local = [Quat::IDENTITY; NUM_ROT_JOINTS];
        local[0] = Quat::from_scaled_axis(self.root_orient[t]) * c.inverse();
        for (l, aa) in local[1..].iter_mut().zip(&self.pose_body[t]) {
            *l = c * Quat::from_scaled_axis(*aa) * c.inverse();
        }
        local
    }
}

/// An object's mesh prepared for import: the captured mesh's vertex centroid (OMOMO units), the
/// reference scale, and the rest mesh in metres centred at the centroid.
pub struct ObjectModel {
    pub name: String,
    pub raw_centroid: Vec3,
    pub scale: f32,
    pub rest: TriMesh,
    query: MeshQuery,
}

impl ObjectModel {
    /// Scales the captured mesh by `scale` and re-centres it at its vertex centroid.
    pub fn new(name: &str, raw: &TriMesh, scale: f32) -> Result<ObjectModel> {
        raw.validate().with_context(|| format!("mesh of object {name}"))?;
        let raw_centroid = raw.centroid();
        let rest = TriMesh { vertices: raw.vertices.iter().map(|v| (*v - raw_centroid) * scale).collect(), triangles: raw.triangles.clone() };
        let query = MeshQuery::new(&rest);
        Ok(ObjectModel { name: name.to_string(), raw_centroid, scale, rest, query })
    }
}

/// The hoi-gpu frames of a sequence (positions, rotations, object pose, contact labels).
pub fn sequence_frames(seq: &OmomoSequence, object: &ObjectModel) -> Vec<Frame> {
    let skel = seq.skeleton();
    let mut frames: Vec<Frame> = (0..seq.len())
        .map(|t| {
            let pose = forward(&skel, seq.trans[t] - seq.trans2joint, &seq.local_rotations(t));
            let rot = seq.obj_rot[t];
            let obj_pos = seq.obj_scale[t] * (rot * object.raw_centroid) + seq.obj_trans[t];
            Frame { obj_pos, obj_rot: rot, joint_pos: pose.positions, joint_rot: pose.rotations.map(Mat3::from_quat), contact: [0.0; 4] }
        })
        .collect();
    label_contacts(&mut frames, &object.query, OMOMO_FPS);
    frames
}

/// Sets the four contact labels of every frame (rules in the module doc).
pub fn label_contacts(frames: &mut [Frame], object: &MeshQuery, fps: f32) {
    let speed = |j: usize, t: usize, frames: &[Frame]| {
        let (a, b) = (t.saturating_sub(1), (t + 1).min(frames.len() - 1));
        if a == b { 0.0 } else { (frames[b].joint_pos[j] - frames[a].joint_pos[j]).length() * fps / (b - a) as f32 }
    };
    let planted = |ankle: usize, toe: usize, t: usize, frames: &[Frame]| {
        let f = &frames[t];
        let toe_down = f.joint_pos[toe].z < FOOT_TOE_HEIGHT_M && speed(toe, t, frames) < FOOT_SPEED_M_S;
        let ankle_down = f.joint_pos[ankle].z < FOOT_ANKLE_HEIGHT_M && speed(ankle, t, frames) < FOOT_SPEED_M_S;
        toe_down || ankle_down
    };
    let labels: Vec<[f32; 4]> = (0..frames.len())
        .map(|t| {
            let f = &frames[t];
            let near = |palm: usize| object.distance(f.obj_rot.transpose() * (f.joint_pos[palm] - f.obj_pos)) < HAND_CONTACT_M;
            [
                near(joint::LEFT_PALM),
                near(joint::RIGHT_PALM),
                planted(joint::LEFT_ANKLE, joint::LEFT_FOOT, t, frames),
                planted(joint::RIGHT_ANKLE, joint::RIGHT_FOOT, t, frames),
            ]
            .map(|on| if on { 1.0 } else { 0.0 })
        })
        .collect();
    for (f, c) in frames.iter_mut().zip(labels) {
        f.contact = c;
    }
}

/// Where the importer looks for an object's mesh: `<obj>_cleaned_simplified.obj` (OMOMO's
/// `captured_objects` naming), then `<obj>.obj`, in each folder.
pub fn mesh_candidates(folders: &[PathBuf], object: &str) -> Vec<PathBuf> {
    folders
        .iter()
        .flat_map(|d| [d.join(format!("{object}_cleaned_simplified.obj")), d.join(format!("{object}.obj"))])
        .collect()
}

/// What an import wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct ImportReport {
    pub train_sequences: usize,
    pub test_sequences: usize,
    pub frames: usize,
    /// Object name -> reference scale used for its mesh.
    pub object_scales: BTreeMap<String, f32>,
    /// Sequences whose own scale differs from their object's reference by more than
    /// [`SCALE_TOLERANCE`] (their centroids are exact; the shared mesh is slightly off for them).
    pub scale_mismatches: Vec<String>,
}

/// The `.npz` files of a folder, sorted by name.
fn npz_files(input: &Path) -> Result<Vec<PathBuf>> {
    ensure!(input.is_dir(), "input folder {} does not exist (convert OMOMO's pickles first: python3 tools/omomo_to_npz.py train_diffusion_manip_seq_joints24.p test_diffusion_manip_seq_joints24.p --out {})", input.display(), input.display());
    let mut files: Vec<PathBuf> = std::fs::read_dir(input)
        .with_context(|| format!("cannot list {}", input.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "npz") && !p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.')))
        .collect();
    files.sort();
    ensure!(!files.is_empty(), "no .npz files in {} (convert OMOMO's pickles with tools/omomo_to_npz.py)", input.display());
    Ok(files)
}

/// Loads and prepares the mesh of every object the sequences use, at the median of their scales.
fn load_objects(seqs: &[OmomoSequence], mesh_dirs: &[PathBuf]) -> Result<(HashMap<String, ObjectModel>, Vec<String>)> {
    let mut scales: BTreeMap<&str, Vec<(f32, &str)>> = BTreeMap::new();
    for s in seqs {
        ensure!(OBJECT_NAMES.contains(&s.object.as_str()), "sequence {} uses object `{}`, which is not one of OMOMO's objects ({})", s.name, s.object, OBJECT_NAMES.join(", "));
        scales.entry(&s.object).or_default().push((s.object_scale()?, &s.name));
    }
    let mut models = HashMap::new();
    let mut mismatches = Vec::new();
    for (object, mut list) in scales {
        list.sort_by(|a, b| a.0.total_cmp(&b.0));
        let reference = list[list.len() / 2].0;
        mismatches.extend(list.iter().filter(|(s, _)| (s - reference).abs() > SCALE_TOLERANCE * reference).map(|(_, n)| n.to_string()));
        let candidates = mesh_candidates(mesh_dirs, object);
        let path = candidates.iter().find(|p| p.is_file()).with_context(|| {
            let tried: Vec<String> = candidates.iter().map(|p| p.display().to_string()).collect();
            format!("no mesh for object `{object}` (tried {}); pass OMOMO's captured_objects folder with --meshes DIR", tried.join(", "))
        })?;
        let raw = load_obj(path)?;
        models.insert(object.to_string(), ObjectModel::new(object, &raw, reference)?);
    }
    Ok((models, mismatches))
}

/// Imports every `.npz` of `input` into a dataset folder at `out`, meshes from `mesh_dir` (default:
/// `<input>/captured_objects`, then `<input>`). `progress` is called once per imported sequence.
pub fn import(input: &Path, mesh_dir: Option<&Path>, out: &Path, progress: &(dyn Fn() + Sync)) -> Result<ImportReport> {
    let files = npz_files(input)?;
    let seqs: Vec<OmomoSequence> = files.par_iter().map(|p| OmomoSequence::read_npz(p)).collect::<Result<_>>()?;
    if let Some(dup) = seqs.windows(2).find(|w| w[0].name == w[1].name) {
        bail!("sequence {} appears twice in {}", dup[0].name, input.display());
    }
    let mesh_dirs = match mesh_dir {
        Some(d) => {
            ensure!(d.is_dir(), "mesh folder {} does not exist (pass OMOMO's captured_objects folder)", d.display());
            vec![d.to_path_buf()]
        }
        None => vec![input.join("captured_objects"), input.to_path_buf()],
    };
    let (objects, scale_mismatches) = load_objects(&seqs, &mesh_dirs)?;
    let converted: Vec<(SplitName, SequenceMeta, Vec<f32>)> = seqs
        .par_iter()
        .map(|s| {
            let frames = sequence_frames(s, &objects[&s.object]);
            progress();
            let meta = SequenceMeta {
                name: s.name.clone(),
                subject: s.subject,
                object: s.object.clone(),
                text: format!("Move the {}.", s.object),
                fps: OMOMO_FPS,
                start: 0,
                len: 0,
                kind: None,
                rest_offsets: Some(s.skeleton().offsets.iter().map(|o| o.to_array()).collect()),
            };
            let flat: Vec<f32> = frames.iter().flat_map(|f| f.to_vector()).collect();
            Ok((split_of_subject(s.subject)?, meta, flat))
        })
        .collect::<Result<_>>()?;
    let (mut train, mut test) = (Split::default(), Split::default());
    for (split, meta, flat) in converted {
        match split {
            SplitName::Train => train.push(meta, &flat)?,
            SplitName::Test => test.push(meta, &flat)?,
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let info = DatasetInfo {
        generator: format!("hoi-gpu import-omomo {}", env!("CARGO_PKG_VERSION")),
        seed: None,
        split_rule: "OMOMO subjects: sub1-sub15 train, sub16-sub17 test".into(),
        counts: HashMap::new(),
    };
    let mut names: Vec<&String> = objects.keys().collect();
    names.sort();
    let meshes: Vec<(String, String)> = names.iter().map(|n| (n.to_string(), objects[*n].rest.to_obj_string())).collect();
    Dataset::write(out, info, &train, &test, &meshes)?;
    Ok(ImportReport {
        train_sequences: train.len(),
        test_sequences: test.len(),
        frames: (train.frames.len() + test.frames.len()) / FRAME_DIM,
        object_scales: names.iter().map(|n| (n.to_string(), objects[*n].scale)).collect(),
        scale_mismatches,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smpl_axes_map_to_ours() {
        let c = smpl_to_body();
        assert_eq!(c * Vec3::Y, Vec3::Z, "SMPL up is our up");
        assert_eq!(c * Vec3::Z, Vec3::X, "SMPL facing direction is our forward");
        assert_eq!(c * Vec3::X, Vec3::Y, "SMPL +x is the body's left");
        assert!((c.determinant() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn names_and_splits() {
        assert_eq!(parse_sequence_name("sub12_largebox_003").expect("valid"), (12, "largebox".to_string()));
        assert!(parse_sequence_name("subX_largebox_003").is_err());
        assert!(parse_sequence_name("sub1_largebox").is_err());
        assert_eq!(split_of_subject(15).expect("train"), SplitName::Train);
        assert_eq!(split_of_subject(16).expect("test"), SplitName::Test);
        assert!(split_of_subject(18).is_err());
    }
}
