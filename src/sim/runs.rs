//! The runs behind `hoi-gpu sim stand`, `sim replay` and `bench physics`, as library functions so
//! tests and benches call the same code the command line does.

use super::config::TaskConfig;
use super::humanoid::HumanoidDesc;
use super::obs::Contacts;
use super::pd::PdMode;
use super::termination::{box_corners, Mode, TerminationState};
use super::vec_env::{Reference, VecEnv, VecEnvConfig, ACTION_DIM, PHYSICS_STEPS_PER_POLICY_STEP};
use super::world::{ObjectDesc, StepOutcome, World};
use crate::data::dataset::SequenceMeta;
use crate::geometry::objects::{object, CatalogueObject};
use crate::motion::features::Frame;
use crate::motion::fk::forward;
use crate::motion::kinematics::{frames_to_states, states_to_frames, SimState};
use crate::motion::skeleton::{Skeleton, NUM_ROT_JOINTS};
use crate::sim::mjcf::TIMESTEP_S;
use anyhow::{ensure, Context, Result};
use glam::{Mat3, Quat, Vec3};
use std::sync::Arc;
use std::time::Instant;

/// The root dropping this far below its rest height (m) counts as a fall.
pub const FALL_DROP_M: f32 = 0.3;
/// Motion frame rate (fps): references and the policy run at 30 Hz.
pub const MOTION_FPS: f32 = 30.0;

/// Result of holding the rest pose under PD.
#[derive(Clone, Debug, serde::Serialize)]
pub struct StandReport {
    pub seconds: f32,
    pub rest_root_height_m: f32,
    pub min_root_height_m: f32,
    pub max_root_height_m: f32,
    pub fell: bool,
    /// (time s, root height m) every 0.5 s.
    pub samples: Vec<(f32, f32)>,
    pub exploded: bool,
    /// Wall time per 120 Hz physics step, this build and machine (µs).
    pub us_per_physics_step: f64,
    /// Process CPU time per physics step (µs; Linux only): unlike wall time it does not grow when
    /// other programs share the cores.
    pub cpu_us_per_physics_step: Option<f64>,
}

/// Holds the rest pose with PD for `seconds` from a standing start.
pub fn stand(humanoid: Arc<HumanoidDesc>, pd: PdMode, seconds: f32) -> Result<StandReport> {
    ensure!(seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0, "--seconds {seconds} must lie in (0, 3600]");
    ensure!(pd != PdMode::Kinematic, "a kinematic body holds any pose by construction: --pd kinematic is for replaying references");
    let mut w = World::new(humanoid, None, pd)?;
    let rest = w.root_height();
    let steps = (seconds / TIMESTEP_S).round() as usize;
    let sample_every = (0.5 / TIMESTEP_S).round() as usize;
    let (mut lo, mut hi, mut samples, mut exploded) = (rest, rest, vec![(0.0, rest)], false);
    let (start, cpu_start) = (Instant::now(), process_cpu_seconds());
    for k in 1..=steps {
        if w.step() == StepOutcome::Exploded {
            exploded = true;
            break;
        }
        let h = w.root_height();
        lo = lo.min(h);
        hi = hi.max(h);
        if k % sample_every == 0 {
            samples.push((k as f32 * TIMESTEP_S, h));
        }
    }
    let us = start.elapsed().as_secs_f64() * 1e6 / steps as f64;
    let cpu_us = cpu_since(cpu_start).map(|s| s * 1e6 / steps as f64);
    Ok(StandReport {
        seconds,
        rest_root_height_m: rest,
        min_root_height_m: lo,
        max_root_height_m: hi,
        fell: exploded || lo < rest - FALL_DROP_M,
        samples,
        exploded,
        us_per_physics_step: us,
        cpu_us_per_physics_step: cpu_us,
    })
}

/// Result of open-loop PD tracking of a reference (no policy).
#[derive(Clone, Debug)]
pub struct ReplayReport {
    pub frames_total: usize,
    /// Reference frames simulated before the termination rule fired (all of them if it never did).
    pub frames_survived: usize,
    pub seconds_survived: f32,
    pub termination: Option<String>,
    /// The simulated motion at 30 fps, starting with the initial reference state.
    pub simulated: Vec<Frame>,
}

/// Reference state initialisation at frame 0, then PD toward each next frame's local rotations
/// (or, with [`PdMode::Kinematic`], the body moved along the reference) for 4 physics steps per frame, until `mode`'s termination rules fire or the reference ends.
pub fn replay(reference: &Reference, pd: PdMode, task: &TaskConfig, mode: Mode) -> Result<ReplayReport> {
    ensure!(reference.states.len() >= 2, "reference {} has {} frames; at least 2 are needed", reference.name, reference.states.len());
    let mut w = World::new(reference.humanoid.clone(), reference.object.clone(), pd)?;
    w.set_object_floor_friction(task.object_floor_friction)?;
    w.reset(&reference.states[0])?;
    let keypoints = match &reference.object {
        Some(o) => {
            let (lo, hi) = o.aabb()?;
            box_corners(lo, hi).to_vec()
        }
        None => Vec::new(),
    };
    let mut rules = TerminationState::new();
    let mut simulated = vec![with_object(w.state(), reference, 0)];
    let mut termination = None;
    for t in 1..reference.states.len() {
        let global: Vec<Quat> = reference.states[t].bodies.iter().map(|b| b.rot).collect();
        w.set_pd_targets(&reference.humanoid.local_rotations(&global));
        let exploded = (0..PHYSICS_STEPS_PER_POLICY_STEP).any(|k| {
            if pd == PdMode::Kinematic {
                reference.drive_kinematic(&mut w, 0, t - 1, k);
            }
            w.step() == StepOutcome::Exploded
        });
        let contacts: Contacts = w.contacts();
        let sim = with_object(w.state(), reference, t);
        simulated.push(sim.clone());
        let rule = if exploded { Some(super::termination::Termination::NonFinite) } else { rules.check(task, mode, &sim, &contacts, &reference.states[t], &keypoints) };
        if let Some(rule) = rule {
            termination = Some(rule.to_string());
            break;
        }
    }
    let frames_survived = if termination.is_some() { simulated.len() - 1 } else { simulated.len() };
    Ok(ReplayReport {
        frames_total: reference.states.len(),
        frames_survived,
        seconds_survived: frames_survived as f32 / MOTION_FPS,
        termination,
        simulated: states_to_frames(&simulated),
    })
}

/// Without a simulated object, the object follows its reference.
fn with_object(mut s: SimState, reference: &Reference, t: usize) -> SimState {
    if reference.object.is_none() {
        s.object = reference.states[t].object;
    }
    s
}

/// The simulator's view of a dataset sequence (`frames` decoded from it): R2G states, the
/// subject's humanoid, and the catalogue object of the same name (physics needs one).
pub fn reference_from_sequence(meta: &SequenceMeta, frames: &[Frame], task: &TaskConfig) -> Result<Reference> {
    let catalogue = object(&meta.object).with_context(|| format!("object of sequence {} (physics needs a catalogue object)", meta.name))?;
    Ok(reference_with_object(meta, frames, task, ObjectDesc::from(&catalogue)))
}

/// [`reference_from_sequence`] with the object's physics model given (a mesh that is not in the
/// catalogue, e.g. [`ObjectDesc::bounding_box`]).
pub fn reference_with_object(meta: &SequenceMeta, frames: &[Frame], task: &TaskConfig, object: ObjectDesc) -> Reference {
    let skel = meta.skeleton();
    Reference {
        name: meta.name.clone(),
        states: frames_to_states(frames, meta.fps),
        humanoid: Arc::new(HumanoidDesc::from_skeleton(&skel)),
        body_shape: skel.shape,
        object: Some(Arc::new(object)),
        geometry_code: vec![0.0; task.obs.geometry_code_dim],
    }
}

/// A reference standing still in the rest pose for `frames` frames, with the object (if any)
/// resting on the floor 0.7 m in front: the load of the physics benchmark.
pub fn standing_reference(skel: &Skeleton, object: Option<&CatalogueObject>, frames: usize, task: &TaskConfig) -> Reference {
    let pose = forward(skel, Vec3::Z * skel.pelvis_rest_height(), &[Quat::IDENTITY; NUM_ROT_JOINTS]);
    let obj_pos = Vec3::new(0.7, 0.0, object.map_or(0.0, |o| o.rest_height()));
    let frame = Frame {
        obj_pos,
        obj_rot: Mat3::IDENTITY,
        joint_pos: pose.positions,
        joint_rot: std::array::from_fn(|j| Mat3::from_quat(pose.rotations[j])),
        contact: [0.0, 0.0, 1.0, 1.0],
    };
    Reference {
        name: "standing".into(),
        states: frames_to_states(&vec![frame; frames.max(2)], MOTION_FPS),
        humanoid: Arc::new(HumanoidDesc::from_skeleton(skel)),
        body_shape: skel.shape,
        object: object.map(|o| Arc::new(ObjectDesc::from(o))),
        geometry_code: vec![0.0; task.obs.geometry_code_dim],
    }
}

/// One physics benchmark measurement.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchRow {
    pub envs: usize,
    pub envs_per_world: usize,
    pub threads: usize,
    pub object: bool,
    pub policy_steps: usize,
    pub seconds: f64,
    /// CPU time per 120 Hz physics step of one world (wall × threads / physics steps), including
    /// the amortised observation/reward work (µs).
    pub us_per_physics_step: f64,
    /// Physics steps of all worlds per wall second.
    pub env_steps_per_s: f64,
    /// Policy steps (4 physics steps each) of all worlds per wall second.
    pub policy_steps_per_s: f64,
    /// Process CPU time per physics step of one world (µs; Linux only), insensitive to other load.
    pub cpu_us_per_physics_step: Option<f64>,
}

/// Steps `envs` environments standing in place (zero actions, PD on, auto-reset) for
/// `policy_steps` policy steps on `threads` threads.
pub fn bench_physics(envs: usize, envs_per_world: usize, policy_steps: usize, threads: usize, object: Option<&CatalogueObject>) -> Result<BenchRow> {
    ensure!(policy_steps > 0, "--steps must be positive");
    let task = TaskConfig::default();
    let reference = Arc::new(standing_reference(&Skeleton::neutral(), object, task.max_episode_steps + 1, &task));
    let cfg = VecEnvConfig { num_envs: envs, threads, seed: 1, pd: PdMode::SoftLock, task, mode: Mode::Training, envs_per_world };
    let mut env = VecEnv::new(cfg, vec![reference])?;
    let actions = vec![0.0; envs * ACTION_DIM];
    let (start, cpu_start) = (Instant::now(), process_cpu_seconds());
    for _ in 0..policy_steps {
        env.step(&actions)?;
    }
    let seconds = start.elapsed().as_secs_f64();
    let cpu = cpu_since(cpu_start);
    let physics_steps = (envs * policy_steps * PHYSICS_STEPS_PER_POLICY_STEP) as f64;
    Ok(BenchRow {
        envs,
        envs_per_world,
        threads,
        object: object.is_some(),
        policy_steps,
        seconds,
        us_per_physics_step: seconds * 1e6 * threads as f64 / physics_steps,
        env_steps_per_s: physics_steps / seconds,
        policy_steps_per_s: (envs * policy_steps) as f64 / seconds,
        cpu_us_per_physics_step: cpu.map(|c| c * 1e6 / physics_steps),
    })
}

/// CPU time of this process so far, all threads, user + system (s), from `/proc/self/stat`
/// (Linux reports it in 1/100 s ticks); None where that file does not exist.
pub fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 1..];
    let mut fields = rest.split_whitespace().skip(11);
    let utime: f64 = fields.next()?.parse().ok()?;
    let stime: f64 = fields.next()?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

fn cpu_since(start: Option<f64>) -> Option<f64> {
    Some(process_cpu_seconds()? - start?)
}
