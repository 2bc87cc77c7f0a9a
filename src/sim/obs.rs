//! The policy's observation (PHYSICS.md, "Observation"), written into a caller's `&mut [f32]`, and
//! the running mean/std normaliser.
//!
//! Everything is in the humanoid's HEADING frame: origin at the simulated root (pelvis), rotated by
//! the root's yaw only (the yaw of the root's +x axis projected on the floor), z up. Rotating or
//! shifting the whole scene about z therefore leaves the observation unchanged. Rotations are 6D
//! (`motion::rotation`, first two rows). A rotation difference q̂ ⊖ q is the world-frame rotation
//! q̂·q⁻¹ taking the current body to its reference, conjugated into the heading frame.
//!
//! Layout (K = key joints, G = guided contact labels, n = future object frames, D = geometry code
//! length; all blocks key-joint- or frame-major, in this order; exact offsets from [`ObsLayout`],
//! printed by `hoi-gpu task layout`):
//!
//! | block | floats | content |
//! |---|---|---|
//! | root_height | 1 | pelvis z (m) |
//! | body_pos | 23·3 | bodies 1..24 relative to the root (m) |
//! | body_rot | 24·6 | every body's rotation |
//! | body_vel, body_ang_vel | 24·3 each | m/s, rad/s |
//! | body_shape | 4 or 0 | height (m), leg, arm, width factors |
//! | ref_rot_diff, ref_pos_diff | K·6, K·3 | next reference frame minus current, per key joint |
//! | ref_vel_diff, ref_ang_vel_diff | K·3 each | |
//! | ref_rot, ref_pos | K·6, K·3 | next reference itself (position relative to the current root) |
//! | obj_pos, obj_vel | 3 each | current object centroid (relative to the root), velocity |
//! | obj_rot_diff, obj_pos_diff, obj_vel_diff, obj_ang_vel_diff | 6, 3, 3, 3 | reference minus current |
//! | contact_xnor | G | ĉ_{t+1} XNOR c_t: 1 where the measured contact matches the next reference |
//! | obj_ref_rot, obj_ref_pos | 6, 3 | next object reference |
//! | ref_contact | G | ĉ_{t+1} in {0, 1} |
//! | obj_future | n·9 | q̂_{t+1..t+n}: position (3) then rotation (6) per frame |
//! | geometry_code | D | object geometry code Ĝ, copied as given |

use super::config::TaskConfig;
use crate::motion::kinematics::{BodyState, SimState};
use crate::motion::rotation::quat_to_6d;
use crate::motion::skeleton::{joint, BodyShape, NUM_JOINTS};
use anyhow::ensure;
use glam::{Quat, Vec3};
use std::ops::Range;

/// Bodies whose measured contact stands for each contact label (DATA.md order): a hand label is
/// the wrist or palm body touching the object, a foot label the ankle or toe touching the floor.
pub const CONTACT_LABEL_BODIES: [[usize; 2]; 4] = [
    [joint::LEFT_WRIST, joint::LEFT_PALM],
    [joint::RIGHT_WRIST, joint::RIGHT_PALM],
    [joint::LEFT_ANKLE, joint::LEFT_FOOT],
    [joint::RIGHT_ANKLE, joint::RIGHT_FOOT],
];

/// What the simulator measured this step: which bodies touch the object, which touch the floor
/// (bit j = body j), whether the object touches the floor, and how hard the hands press on it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Contacts {
    pub object: u32,
    pub floor: u32,
    pub object_floor: bool,
    /// Normal force (N) with which each hand label's bodies (labels 0 and 1) press on the object.
    pub hand_force_n: [f32; 2],
}

impl Contacts {
    /// No body touches anything.
    pub const NONE: Contacts = Contacts { object: 0, floor: 0, object_floor: false, hand_force_n: [0.0; 2] };

    /// Whether body `b` touches the object.
    pub fn touches_object(&self, b: usize) -> bool {
        self.object & (1 << b) != 0
    }

    /// Whether body `b` touches the floor.
    pub fn touches_floor(&self, b: usize) -> bool {
        self.floor & (1 << b) != 0
    }

    /// Measured state of contact label `label` (0..4, see [`CONTACT_LABEL_BODIES`]).
    pub fn label(&self, label: usize) -> bool {
        let mask = if label < 2 { self.object } else { self.floor };
        CONTACT_LABEL_BODIES[label].iter().any(|&b| mask & (1 << b) != 0)
    }

    /// The four labels as the frame vector stores them (0 or 1).
    pub fn labels(&self) -> [f32; 4] {
        std::array::from_fn(|l| f32::from(u8::from(self.label(l))))
    }
}

/// Whether the reference expects contact label `label` (labels are 0/1; network outputs in
/// between are read with a 0.5 threshold).
pub fn expects_contact(reference: &SimState, label: usize) -> bool {
    reference.contact[label] > 0.5
}

/// The heading frame of a simulated root: origin at the root, rotated by its yaw.
#[derive(Clone, Copy, Debug)]
pub struct HeadingFrame {
    origin: Vec3,
    /// World -> heading frame (rotation about z by −yaw).
    inv: Quat,
}

impl HeadingFrame {
    /// Heading of `root`: yaw of its +x axis on the floor; a root pointing straight up or down
    /// (no horizontal forward) gets yaw 0.
    pub fn of(root: &BodyState) -> HeadingFrame {
        let forward = root.rot * Vec3::X;
        let yaw = if forward.truncate().length_squared() > 1e-12 { forward.y.atan2(forward.x) } else { 0.0 };
        HeadingFrame { origin: root.pos, inv: Quat::from_rotation_z(-yaw) }
    }

    /// A world point relative to the root, in heading axes.
    pub fn point(&self, p: Vec3) -> [f32; 3] {
        (self.inv * (p - self.origin)).to_array()
    }

    /// A world vector (difference, velocity) in heading axes.
    pub fn vector(&self, v: Vec3) -> [f32; 3] {
        (self.inv * v).to_array()
    }

    /// A world orientation in heading axes, as 6D.
    pub fn orientation(&self, q: Quat) -> [f32; 6] {
        quat_to_6d(self.inv * q)
    }

    /// The rotation difference `target ⊖ current` (world frame: target·current⁻¹, the convention
    /// of `motion::rotation::rotation_difference`) conjugated into heading axes, as 6D.
    pub fn rotation_change(&self, target: Quat, current: Quat) -> [f32; 6] {
        quat_to_6d(self.inv * target * current.conjugate() * self.inv.conjugate())
    }
}

/// Offsets of every observation block (see the module table).
#[derive(Clone, Debug, PartialEq)]
pub struct ObsLayout {
    pub root_height: Range<usize>,
    pub body_pos: Range<usize>,
    pub body_rot: Range<usize>,
    pub body_vel: Range<usize>,
    pub body_ang_vel: Range<usize>,
    pub body_shape: Range<usize>,
    pub ref_rot_diff: Range<usize>,
    pub ref_pos_diff: Range<usize>,
    pub ref_vel_diff: Range<usize>,
    pub ref_ang_vel_diff: Range<usize>,
    pub ref_rot: Range<usize>,
    pub ref_pos: Range<usize>,
    pub obj_pos: Range<usize>,
    pub obj_vel: Range<usize>,
    pub obj_rot_diff: Range<usize>,
    pub obj_pos_diff: Range<usize>,
    pub obj_vel_diff: Range<usize>,
    pub obj_ang_vel_diff: Range<usize>,
    pub contact_xnor: Range<usize>,
    pub obj_ref_rot: Range<usize>,
    pub obj_ref_pos: Range<usize>,
    pub ref_contact: Range<usize>,
    pub obj_future: Range<usize>,
    pub geometry_code: Range<usize>,
    /// Total length: `obs_dim`.
    pub dim: usize,
}

/// Floats of the body-shape vector ([`BodyShape`] fields).
pub const BODY_SHAPE_DIM: usize = 4;
/// Floats per future object frame: position then 6D rotation.
pub const FUTURE_FRAME_DIM: usize = 9;

impl ObsLayout {
    /// Lays the blocks out back to back in the module table's order.
    pub fn new(cfg: &TaskConfig) -> ObsLayout {
        let k = cfg.key_joints.len();
        let g = cfg.guided_contacts.len();
        let mut at = 0;
        let mut block = |size: usize| {
            let r = at..at + size;
            at += size;
            r
        };
        let mut layout = ObsLayout {
            root_height: block(1),
            body_pos: block((NUM_JOINTS - 1) * 3),
            body_rot: block(NUM_JOINTS * 6),
            body_vel: block(NUM_JOINTS * 3),
            body_ang_vel: block(NUM_JOINTS * 3),
            body_shape: block(if cfg.obs.body_shape { BODY_SHAPE_DIM } else { 0 }),
            ref_rot_diff: block(k * 6),
            ref_pos_diff: block(k * 3),
            ref_vel_diff: block(k * 3),
            ref_ang_vel_diff: block(k * 3),
            ref_rot: block(k * 6),
            ref_pos: block(k * 3),
            obj_pos: block(3),
            obj_vel: block(3),
            obj_rot_diff: block(6),
            obj_pos_diff: block(3),
            obj_vel_diff: block(3),
            obj_ang_vel_diff: block(3),
            contact_xnor: block(g),
            obj_ref_rot: block(6),
            obj_ref_pos: block(3),
            ref_contact: block(g),
            obj_future: block(cfg.obs.future_object_frames * FUTURE_FRAME_DIM),
            geometry_code: block(cfg.obs.geometry_code_dim),
            dim: 0,
        };
        layout.dim = layout.geometry_code.end;
        layout
    }

    /// Every block with its name, in order (for printing and logging).
    pub fn blocks(&self) -> [(&'static str, Range<usize>); 24] {
        [
            ("root_height", self.root_height.clone()),
            ("body_pos", self.body_pos.clone()),
            ("body_rot", self.body_rot.clone()),
            ("body_vel", self.body_vel.clone()),
            ("body_ang_vel", self.body_ang_vel.clone()),
            ("body_shape", self.body_shape.clone()),
            ("ref_rot_diff", self.ref_rot_diff.clone()),
            ("ref_pos_diff", self.ref_pos_diff.clone()),
            ("ref_vel_diff", self.ref_vel_diff.clone()),
            ("ref_ang_vel_diff", self.ref_ang_vel_diff.clone()),
            ("ref_rot", self.ref_rot.clone()),
            ("ref_pos", self.ref_pos.clone()),
            ("obj_pos", self.obj_pos.clone()),
            ("obj_vel", self.obj_vel.clone()),
            ("obj_rot_diff", self.obj_rot_diff.clone()),
            ("obj_pos_diff", self.obj_pos_diff.clone()),
            ("obj_vel_diff", self.obj_vel_diff.clone()),
            ("obj_ang_vel_diff", self.obj_ang_vel_diff.clone()),
            ("contact_xnor", self.contact_xnor.clone()),
            ("obj_ref_rot", self.obj_ref_rot.clone()),
            ("obj_ref_pos", self.obj_ref_pos.clone()),
            ("ref_contact", self.ref_contact.clone()),
            ("obj_future", self.obj_future.clone()),
            ("geometry_code", self.geometry_code.clone()),
        ]
    }
}

/// Length of the observation vector for `cfg`.
pub fn obs_dim(cfg: &TaskConfig) -> usize {
    ObsLayout::new(cfg).dim
}

/// Inputs of one observation at policy step t.
#[derive(Clone, Copy, Debug)]
pub struct ObsInput<'a> {
    /// Simulated state at step t.
    pub sim: &'a SimState,
    /// Contacts the simulator measured at step t (c_t).
    pub contacts: &'a Contacts,
    /// The episode's reference states; frames past the end repeat the last one.
    pub reference: &'a [SimState],
    /// Index in `reference` of frame t+1 (the frame the policy tracks next).
    pub next: usize,
    /// The simulated subject's body shape (used when `obs.body_shape` is on).
    pub body_shape: &'a BodyShape,
    /// The object's geometry code Ĝ, `obs.geometry_code_dim` floats.
    pub geometry_code: &'a [f32],
}

impl ObsInput<'_> {
    /// Reference frame `next + ahead`, clamped to the last frame.
    fn reference_at(&self, ahead: usize) -> &SimState {
        let last = self.reference.len() - 1;
        &self.reference[(self.next + ahead).min(last)]
    }
}

/// Writes the observation of `input` into `out` (exactly `obs_dim(cfg)` floats; no allocation).
/// `layout` must be `ObsLayout::new(cfg)` (computed once by the caller).
pub fn write_obs(cfg: &TaskConfig, layout: &ObsLayout, input: &ObsInput, out: &mut [f32]) -> anyhow::Result<()> {
    ensure!(out.len() == layout.dim, "observation buffer has {} floats, obs_dim is {}", out.len(), layout.dim);
    ensure!(!input.reference.is_empty(), "the reference has no frames");
    ensure!(
        input.geometry_code.len() == cfg.obs.geometry_code_dim,
        "geometry code has {} floats, the task config expects obs.geometry_code_dim = {}",
        input.geometry_code.len(),
        cfg.obs.geometry_code_dim
    );
    let sim = input.sim;
    let heading = HeadingFrame::of(&sim.bodies[0]);
    write_proprioception(layout, &heading, sim, input.body_shape, out);
    let target = input.reference_at(0);
    write_key_joint_targets(cfg, layout, &heading, sim, target, out);
    write_object(layout, &heading, &sim.object, &target.object, out);
    for (i, &label) in cfg.guided_contacts.iter().enumerate() {
        let expected = expects_contact(target, label);
        out[layout.contact_xnor.start + i] = f32::from(u8::from(expected == input.contacts.label(label)));
        out[layout.ref_contact.start + i] = f32::from(u8::from(expected));
    }
    for (k, dst) in out[layout.obj_future.clone()].chunks_exact_mut(FUTURE_FRAME_DIM).enumerate() {
        let o = &input.reference_at(k).object;
        dst[..3].copy_from_slice(&heading.point(o.pos));
        dst[3..].copy_from_slice(&heading.orientation(o.rot));
    }
    out[layout.geometry_code.clone()].copy_from_slice(input.geometry_code);
    Ok(())
}

/// s_p: root height, body positions (root excluded: it is the origin), rotations, velocities, shape.
fn write_proprioception(layout: &ObsLayout, heading: &HeadingFrame, sim: &SimState, shape: &BodyShape, out: &mut [f32]) {
    out[layout.root_height.start] = sim.bodies[0].pos.z;
    for (dst, b) in out[layout.body_pos.clone()].chunks_exact_mut(3).zip(&sim.bodies[1..]) {
        dst.copy_from_slice(&heading.point(b.pos));
    }
    for (dst, b) in out[layout.body_rot.clone()].chunks_exact_mut(6).zip(&sim.bodies) {
        dst.copy_from_slice(&heading.orientation(b.rot));
    }
    for (dst, b) in out[layout.body_vel.clone()].chunks_exact_mut(3).zip(&sim.bodies) {
        dst.copy_from_slice(&heading.vector(b.lin_vel));
    }
    for (dst, b) in out[layout.body_ang_vel.clone()].chunks_exact_mut(3).zip(&sim.bodies) {
        dst.copy_from_slice(&heading.vector(b.ang_vel));
    }
    if !layout.body_shape.is_empty() {
        out[layout.body_shape.clone()].copy_from_slice(&[shape.height_m, shape.leg, shape.arm, shape.width]);
    }
}

/// s_g: per key joint, the differences to the next reference frame and the reference itself.
fn write_key_joint_targets(cfg: &TaskConfig, layout: &ObsLayout, heading: &HeadingFrame, sim: &SimState, target: &SimState, out: &mut [f32]) {
    for (i, &j) in cfg.key_joints.iter().enumerate() {
        let (b, r) = (&sim.bodies[j], &target.bodies[j]);
        let at6 = |range: &Range<usize>| range.start + 6 * i..range.start + 6 * i + 6;
        let at3 = |range: &Range<usize>| range.start + 3 * i..range.start + 3 * i + 3;
        out[at6(&layout.ref_rot_diff)].copy_from_slice(&heading.rotation_change(r.rot, b.rot));
        out[at3(&layout.ref_pos_diff)].copy_from_slice(&heading.vector(r.pos - b.pos));
        out[at3(&layout.ref_vel_diff)].copy_from_slice(&heading.vector(r.lin_vel - b.lin_vel));
        out[at3(&layout.ref_ang_vel_diff)].copy_from_slice(&heading.vector(r.ang_vel - b.ang_vel));
        out[at6(&layout.ref_rot)].copy_from_slice(&heading.orientation(r.rot));
        out[at3(&layout.ref_pos)].copy_from_slice(&heading.point(r.pos));
    }
}

/// Object terms: current position and velocity, differences to the next reference, the reference.
fn write_object(layout: &ObsLayout, heading: &HeadingFrame, obj: &BodyState, target: &BodyState, out: &mut [f32]) {
    out[layout.obj_pos.clone()].copy_from_slice(&heading.point(obj.pos));
    out[layout.obj_vel.clone()].copy_from_slice(&heading.vector(obj.lin_vel));
    out[layout.obj_rot_diff.clone()].copy_from_slice(&heading.rotation_change(target.rot, obj.rot));
    out[layout.obj_pos_diff.clone()].copy_from_slice(&heading.vector(target.pos - obj.pos));
    out[layout.obj_vel_diff.clone()].copy_from_slice(&heading.vector(target.lin_vel - obj.lin_vel));
    out[layout.obj_ang_vel_diff.clone()].copy_from_slice(&heading.vector(target.ang_vel - obj.ang_vel));
    out[layout.obj_ref_rot.clone()].copy_from_slice(&heading.orientation(target.rot));
    out[layout.obj_ref_pos.clone()].copy_from_slice(&heading.point(target.pos));
}

/// Running per-dimension mean and variance of observations (Welford per sample, Chan et al.'s
/// merge for batches from other workers), and normalisation (x − mean)/sqrt(var + ε) clipped to
/// ±clip. Variance is the population variance (divide by the count), like PHC's RunningMeanStd.
/// Before any sample it is the identity map (mean 0, variance 1).
#[derive(Clone, Debug, PartialEq)]
pub struct RunningNorm {
    count: f64,
    mean: Vec<f64>,
    /// Sum of squared deviations from the mean.
    m2: Vec<f64>,
    clip: f32,
    /// f32 mean and 1/sqrt(var + ε), refreshed whenever the statistics change, so that
    /// `normalize` is a plain multiply-add per float.
    shift: Vec<f32>,
    scale: Vec<f32>,
}

/// ε added to the variance before the square root, so constant dimensions stay finite.
pub const NORM_EPSILON: f64 = 1e-5;

/// A [`RunningNorm`] as plain vectors, for checkpoints (safetensors tensors `count`, `mean`, `var`).
#[derive(Clone, Debug, PartialEq)]
pub struct NormState {
    pub count: f64,
    pub mean: Vec<f32>,
    pub var: Vec<f32>,
}

/// A [`RunningNorm`]'s statistics at full precision (f64), so a resumed training run normalises
/// exactly as an uninterrupted one.
#[derive(Clone, Debug, PartialEq)]
pub struct ExactNormState {
    pub count: f64,
    pub mean: Vec<f64>,
    /// Sums of squared deviations from the mean.
    pub m2: Vec<f64>,
}

impl RunningNorm {
    /// The statistics exactly as held.
    pub fn to_exact(&self) -> ExactNormState {
        ExactNormState { count: self.count, mean: self.mean.clone(), m2: self.m2.clone() }
    }

    /// Rebuilds a normaliser from [`RunningNorm::to_exact`] (checks lengths and values).
    pub fn from_exact(state: &ExactNormState, clip: f32) -> anyhow::Result<RunningNorm> {
        ensure!(state.mean.len() == state.m2.len(), "normaliser mean has {} entries but m2 has {}", state.mean.len(), state.m2.len());
        ensure!(state.count.is_finite() && state.count >= 0.0, "normaliser count {} must be finite and >= 0", state.count);
        ensure!(state.mean.iter().chain(&state.m2).all(|v| v.is_finite()) && state.m2.iter().all(|&v| v >= 0.0), "normaliser statistics have a negative or non-finite entry");
        let mut n = RunningNorm { count: state.count, mean: state.mean.clone(), m2: state.m2.clone(), clip, shift: Vec::new(), scale: Vec::new() };
        n.refresh();
        Ok(n)
    }

    /// An empty normaliser for `dim`-float observations.
    pub fn new(dim: usize, clip: f32) -> RunningNorm {
        let mut n = RunningNorm { count: 0.0, mean: vec![0.0; dim], m2: vec![0.0; dim], clip, shift: Vec::new(), scale: Vec::new() };
        n.refresh();
        n
    }

    /// Recomputes the cached shift and scale from the statistics.
    fn refresh(&mut self) {
        self.shift = self.mean();
        self.scale = (0..self.dim()).map(|i| (1.0 / (self.var_at(i) + NORM_EPSILON).sqrt()) as f32).collect();
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Samples seen so far.
    pub fn count(&self) -> f64 {
        self.count
    }

    pub fn mean(&self) -> Vec<f32> {
        self.mean.iter().map(|&m| m as f32).collect()
    }

    /// Population variance per dimension (1 before any sample).
    pub fn var(&self) -> Vec<f32> {
        (0..self.dim()).map(|i| self.var_at(i) as f32).collect()
    }

    fn var_at(&self, i: usize) -> f64 {
        if self.count > 0.0 { self.m2[i] / self.count } else { 1.0 }
    }

    /// Adds a batch of rows (`batch.len()` a multiple of `dim`), one Welford update per row.
    pub fn update(&mut self, batch: &[f32]) -> anyhow::Result<()> {
        let dim = self.dim();
        ensure!(dim > 0 && batch.len().is_multiple_of(dim), "batch of {} floats is not a whole number of {dim}-float rows", batch.len());
        for row in batch.chunks_exact(dim) {
            self.count += 1.0;
            for (i, &x) in row.iter().enumerate() {
                let delta = f64::from(x) - self.mean[i];
                self.mean[i] += delta / self.count;
                self.m2[i] += delta * (f64::from(x) - self.mean[i]);
            }
        }
        self.refresh();
        Ok(())
    }

    /// Folds in the statistics of another normaliser (e.g. one per rollout worker).
    pub fn merge(&mut self, other: &RunningNorm) -> anyhow::Result<()> {
        ensure!(other.dim() == self.dim(), "cannot merge normalisers of {} and {} dimensions", self.dim(), other.dim());
        let n = self.count + other.count;
        if other.count == 0.0 {
            return Ok(());
        }
        for i in 0..self.dim() {
            let delta = other.mean[i] - self.mean[i];
            self.mean[i] += delta * other.count / n;
            self.m2[i] += other.m2[i] + delta * delta * self.count * other.count / n;
        }
        self.count = n;
        self.refresh();
        Ok(())
    }

    /// Normalises rows in place (`x.len()` a multiple of `dim`; a partial tail row is an error).
    pub fn normalize(&self, x: &mut [f32]) -> anyhow::Result<()> {
        let dim = self.dim();
        ensure!(dim > 0 && x.len().is_multiple_of(dim), "{} floats is not a whole number of {dim}-float observations", x.len());
        for row in x.chunks_exact_mut(dim) {
            for ((v, m), s) in row.iter_mut().zip(&self.shift).zip(&self.scale) {
                *v = ((*v - m) * s).clamp(-self.clip, self.clip);
            }
        }
        Ok(())
    }

    /// The statistics as plain vectors.
    pub fn to_state(&self) -> NormState {
        NormState { count: self.count, mean: self.mean(), var: self.var() }
    }

    /// Rebuilds a normaliser from [`RunningNorm::to_state`] (checks lengths and values).
    pub fn from_state(state: &NormState, clip: f32) -> anyhow::Result<RunningNorm> {
        ensure!(state.mean.len() == state.var.len(), "normaliser mean has {} entries but var has {}", state.mean.len(), state.var.len());
        ensure!(state.count.is_finite() && state.count >= 0.0, "normaliser count {} must be finite and >= 0", state.count);
        ensure!(state.var.iter().all(|v| v.is_finite() && *v >= 0.0), "normaliser variance has a negative or non-finite entry");
        ensure!(state.mean.iter().all(|m| m.is_finite()), "normaliser mean has a non-finite entry");
        let mut n = RunningNorm {
            count: state.count,
            mean: state.mean.iter().map(|&m| f64::from(m)).collect(),
            m2: state.var.iter().map(|&v| f64::from(v) * state.count).collect(),
            clip,
            shift: Vec::new(),
            scale: Vec::new(),
        };
        n.refresh();
        Ok(n)
    }
}
