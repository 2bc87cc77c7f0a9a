//! Per-sequence quality numbers of generated (or any) interaction data, measured on the stored
//! frames: palms on the object's surface while in contact, the object's lowest point against the
//! floor, joint speeds and jumps, stance-foot slide, bone lengths against the skeleton, and bodies
//! inside the object (in the simulator's collision shapes): those other than the hands at any
//! time, the hand blocks while their contact label is off.

use crate::data::synth::object::ObjectModel;
use crate::data::dataset::{Dataset, Split};
use super::metrics::{mean_of, physical_metrics, EvalObject, PhysicalMetrics};
use crate::geometry::mesh::load_obj;
use crate::geometry::objects::object as catalogue_object;
use crate::motion::features::{Frame, FRAME_DIM};
use crate::motion::kinematics::frames_to_states;
use crate::sim::humanoid::HumanoidDesc;
use crate::sim::overlap::{deepest_non_hand, hand_depths, OverlapProbe};
use crate::sim::world::ObjectDesc;
use crate::motion::skeleton::{Skeleton, ANKLES, NUM_JOINTS, PALMS, PARENTS, TOES};
use anyhow::{Context, Result};
use glam::Quat;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet};

/// A palm counts as on the surface within this distance (m), DATA.md.
pub const PALM_SURFACE_TOLERANCE_M: f32 = 0.02;
/// A body other than the hands counts as inside the object beyond this depth (m).
pub const BODY_OVERLAP_TOLERANCE_M: f32 = 0.01;

/// Quality numbers of one sequence (metres, m/s).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SequenceQuality {
    /// Frames with at least one hand contact label set.
    pub contact_frames: usize,
    /// Of those, frames where every contacting palm is within [`PALM_SURFACE_TOLERANCE_M`].
    pub palm_on_surface_frames: usize,
    /// Largest palm-to-surface distance over contact frames.
    pub max_palm_distance_m: f32,
    /// Lowest z of the posed object mesh over all frames.
    pub min_object_height_m: f32,
    /// Largest joint speed (finite difference at 30 fps).
    pub max_joint_speed_mps: f32,
    /// Largest frame-to-frame displacement of any joint.
    pub max_joint_jump_m: f32,
    /// Joint and frame of that largest displacement.
    pub fastest_joint: usize,
    pub fastest_frame: usize,
    /// Largest frame-to-frame move of the object's centroid.
    pub max_object_jump_m: f32,
    /// Largest frame-to-frame move of an ankle or toe while its foot is labelled in contact.
    pub max_stance_slide_m: f32,
    /// Largest deviation of a bone's length from the skeleton's.
    pub max_bone_error_m: f32,
    /// Sequences whose object has a physics model (catalogue objects), so the overlap below was
    /// measured.
    pub overlap_measured_sequences: usize,
    /// Frames where a body other than the hands reaches more than [`BODY_OVERLAP_TOLERANCE_M`]
    /// into the object's collision parts.
    pub body_overlap_frames: usize,
    /// Sequences with at least one such frame.
    pub body_overlap_sequences: usize,
    /// Deepest such reach over all frames, and the body.
    pub max_body_overlap_m: f32,
    pub deepest_overlap_body: usize,
    /// Per body: frames where it is the one reaching deepest beyond the tolerance.
    pub overlap_frames_by_body: [usize; NUM_JOINTS],
    /// Frames where a hand block whose contact label is off reaches more than
    /// [`BODY_OVERLAP_TOLERANCE_M`] into the object: a reach or a release sweeping through it,
    /// which in physics pushes the object before the grasp (or after it).
    pub free_hand_overlap_frames: usize,
    /// Sequences with at least one such frame.
    pub free_hand_overlap_sequences: usize,
    /// Deepest such reach over all frames.
    pub max_free_hand_overlap_m: f32,
}

/// Measures one sequence of 220-float frames (`frames.len()` a multiple of 220) whose object has
/// the rest-pose geometry `object` (align identity: the frame vector's rotation is world from rest);
/// `overlap` (the subject's humanoid against the object's physics model) checks the other bodies.
pub fn measure(frames: &[f32], fps: f32, object: &ObjectModel, skel: &Skeleton, overlap: Option<&OverlapProbe>) -> Result<SequenceQuality> {
    let decoded: Vec<Frame> = frames.chunks_exact(FRAME_DIM).map(Frame::from_vector).collect::<Result<_>>()?;
    let mut q = SequenceQuality { min_object_height_m: f32::MAX, ..Default::default() };
    if let Some(probe) = overlap {
        overlap_check(&decoded, fps, probe, &mut q);
    }
    for (t, f) in decoded.iter().enumerate() {
        q.min_object_height_m = q.min_object_height_m.min(object.lowest_z(f.obj_rot, f.obj_pos));
        palm_check(f, object, &mut q);
        for (j, parent) in PARENTS.iter().enumerate().skip(1) {
            let len = f.joint_pos[j].distance(f.joint_pos[parent.unwrap_or(0)]);
            q.max_bone_error_m = q.max_bone_error_m.max((len - skel.bone_length(j)).abs());
        }
        if t == 0 {
            continue;
        }
        let prev = &decoded[t - 1];
        q.max_object_jump_m = q.max_object_jump_m.max(f.obj_pos.distance(prev.obj_pos));
        for j in 0..NUM_JOINTS {
            let jump = f.joint_pos[j].distance(prev.joint_pos[j]);
            if jump > q.max_joint_jump_m {
                (q.max_joint_jump_m, q.fastest_joint, q.fastest_frame) = (jump, j, t);
            }
        }
        for (side, (ankle, toe)) in ANKLES.iter().zip(TOES).enumerate() {
            if f.contact[2 + side] > 0.5 && prev.contact[2 + side] > 0.5 {
                let slide = f.joint_pos[*ankle].distance(prev.joint_pos[*ankle]).max(f.joint_pos[toe].distance(prev.joint_pos[toe]));
                q.max_stance_slide_m = q.max_stance_slide_m.max(slide);
            }
        }
    }
    q.max_joint_speed_mps = q.max_joint_jump_m * fps;
    Ok(q)
}

fn palm_check(f: &Frame, object: &ObjectModel, q: &mut SequenceQuality) {
    let mut any = false;
    let mut all_ok = true;
    for (hand, palm) in PALMS.iter().enumerate() {
        if f.contact[hand] > 0.5 {
            any = true;
            let local = f.obj_rot.transpose() * (f.joint_pos[*palm] - f.obj_pos);
            let d = object.surface_distance(local);
            q.max_palm_distance_m = q.max_palm_distance_m.max(d);
            all_ok &= d <= PALM_SURFACE_TOLERANCE_M;
        }
    }
    if any {
        q.contact_frames += 1;
        q.palm_on_surface_frames += usize::from(all_ok);
    }
}

fn overlap_check(frames: &[Frame], fps: f32, probe: &OverlapProbe, q: &mut SequenceQuality) {
    for (frame, state) in frames.iter().zip(frames_to_states(frames, fps)) {
        let depths = probe.depths(&state);
        let (depth, body) = deepest_non_hand(&depths);
        if depth > BODY_OVERLAP_TOLERANCE_M {
            q.body_overlap_frames += 1;
            q.overlap_frames_by_body[body] += 1;
        }
        if depth > q.max_body_overlap_m {
            (q.max_body_overlap_m, q.deepest_overlap_body) = (depth, body);
        }
        // Contact labels 0 and 1 are the left and right hand, as hand_depths orders them.
        let free_hand = hand_depths(&depths).iter().zip(frame.contact).filter(|(_, label)| *label < 0.5).map(|(d, _)| *d).fold(0.0, f32::max);
        q.free_hand_overlap_frames += usize::from(free_hand > BODY_OVERLAP_TOLERANCE_M);
        q.max_free_hand_overlap_m = q.max_free_hand_overlap_m.max(free_hand);
    }
    q.overlap_measured_sequences = 1;
    q.body_overlap_sequences = usize::from(q.body_overlap_frames > 0);
    q.free_hand_overlap_sequences = usize::from(q.free_hand_overlap_frames > 0);
}

/// Quality over many sequences: sums of counts, extremes of the rest.
pub fn combine(all: &[SequenceQuality]) -> SequenceQuality {
    let mut total = SequenceQuality { min_object_height_m: f32::MAX, ..Default::default() };
    for q in all {
        total.contact_frames += q.contact_frames;
        total.palm_on_surface_frames += q.palm_on_surface_frames;
        total.max_palm_distance_m = total.max_palm_distance_m.max(q.max_palm_distance_m);
        total.min_object_height_m = total.min_object_height_m.min(q.min_object_height_m);
        total.max_joint_speed_mps = total.max_joint_speed_mps.max(q.max_joint_speed_mps);
        if q.max_joint_jump_m > total.max_joint_jump_m {
            (total.max_joint_jump_m, total.fastest_joint, total.fastest_frame) = (q.max_joint_jump_m, q.fastest_joint, q.fastest_frame);
        }
        total.max_object_jump_m = total.max_object_jump_m.max(q.max_object_jump_m);
        total.max_stance_slide_m = total.max_stance_slide_m.max(q.max_stance_slide_m);
        total.max_bone_error_m = total.max_bone_error_m.max(q.max_bone_error_m);
        total.overlap_measured_sequences += q.overlap_measured_sequences;
        total.body_overlap_frames += q.body_overlap_frames;
        total.body_overlap_sequences += q.body_overlap_sequences;
        for (t, n) in total.overlap_frames_by_body.iter_mut().zip(q.overlap_frames_by_body) {
            *t += n;
        }
        if q.max_body_overlap_m > total.max_body_overlap_m {
            (total.max_body_overlap_m, total.deepest_overlap_body) = (q.max_body_overlap_m, q.deepest_overlap_body);
        }
        total.free_hand_overlap_frames += q.free_hand_overlap_frames;
        total.free_hand_overlap_sequences += q.free_hand_overlap_sequences;
        total.max_free_hand_overlap_m = total.max_free_hand_overlap_m.max(q.max_free_hand_overlap_m);
    }
    total
}

impl SequenceQuality {
    /// Fraction of contact frames with the palms on the surface (1 when there is no contact).
    pub fn palm_fraction(&self) -> f32 {
        if self.contact_frames == 0 { 1.0 } else { self.palm_on_surface_frames as f32 / self.contact_frames as f32 }
    }
}

/// The quality report of `data check` over some splits of a dataset.
#[derive(Clone, Debug, Serialize)]
pub struct DatasetQuality {
    pub sequences: usize,
    /// Counts summed and extremes taken over sequences.
    pub quality: SequenceQuality,
    /// METRICS.md physical metrics (FS, H_feet, P_hand, C_%) of whole sequences, mean over sequences.
    pub physical: PhysicalMetrics,
    pub objects: Vec<String>,
    pub kinds: Vec<String>,
}

/// Measures every sequence of `splits` of `ds` (in parallel) with the dataset's own object meshes.
pub fn measure_dataset(ds: &Dataset, splits: &[&Split]) -> Result<DatasetQuality> {
    let sequences: Vec<(&Split, usize)> = splits.iter().flat_map(|s| (0..s.len()).map(move |i| (*s, i))).collect();
    let mut objects = BTreeMap::new();
    for (split, i) in &sequences {
        let name = &split.sequences[*i].object;
        if !objects.contains_key(name) {
            let mesh = load_obj(&ds.object_path(name))?;
            let model = ObjectModel::new(name, &mesh.vertices, &mesh.triangles, Quat::IDENTITY)?;
            // Only catalogue objects have collision parts that match their mesh.
            let physics = catalogue_object(name).ok().map(|o| ObjectDesc::from(&o));
            objects.insert(name.clone(), (model, EvalObject::new(&mesh), physics));
        }
    }
    let measured: Vec<(SequenceQuality, PhysicalMetrics)> = sequences
        .par_iter()
        .map(|(split, i)| {
            let m = &split.sequences[*i];
            let (model, eval_object, physics) = &objects[&m.object];
            let raw = split.sequence_frames(*i);
            let skel = m.skeleton();
            let probe = physics.as_ref().map(|o| OverlapProbe::new(&HumanoidDesc::from_skeleton(&skel), o)).transpose()?;
            let q = measure(raw, m.fps, model, &skel, probe.as_ref()).with_context(|| format!("measuring sequence {}", m.name))?;
            let frames: Vec<Frame> = raw.chunks_exact(FRAME_DIM).map(Frame::from_vector).collect::<Result<_>>()?;
            Ok((q, physical_metrics(&frames, eval_object, &skel)))
        })
        .collect::<Result<_>>()?;
    let (qualities, physical): (Vec<SequenceQuality>, Vec<PhysicalMetrics>) = measured.into_iter().unzip();
    let metas = || sequences.iter().map(|(s, i)| &s.sequences[*i]);
    Ok(DatasetQuality {
        sequences: sequences.len(),
        quality: combine(&qualities),
        physical: mean_of(&physical)?.unwrap_or_default(),
        objects: metas().map(|m| m.object.clone()).collect::<BTreeSet<_>>().into_iter().collect(),
        kinds: metas().filter_map(|m| m.kind.clone()).collect::<BTreeSet<_>>().into_iter().collect(),
    })
}
