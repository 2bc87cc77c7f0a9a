//! `hoi-gpu track`: each reference from its first frame under the evaluation termination rules,
//! with the trained policy's deterministic action (the mean) or no policy at all (open-loop PD
//! replay, the baseline, through the same path; or the body moved along the reference exactly,
//! kinematic, with only the object simulated). Up to `envs` references run at once, one
//! batched forward per policy step; a finished environment takes the next reference.
//! The simulated motions are written as a dataset-format folder with the references' names and
//! a `tracking.json` (frames tracked, why each ended, the hand-contact timelines).

use super::train::TrainedPolicy;
use crate::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split, SplitName};
use crate::motion::kinematics::{states_to_frames, SimState};
use crate::sim::config::TaskConfig;
use crate::sim::pd::PdMode;
use crate::sim::termination::Mode;
use crate::sim::vec_env::{Reference, VecEnv, VecEnvConfig, ACTION_DIM};
use anyhow::{ensure, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;

/// Where actions come from.
pub enum Controller<'a> {
    /// The policy's mean action.
    Policy(&'a TrainedPolicy),
    /// Zero actions: PD toward the reference pose (open loop).
    OpenLoop,
    /// No PD: the body's bodies are kinematic and follow the reference exactly
    /// ([`PdMode::Kinematic`]); only the object is simulated.
    KinematicBody,
}

/// Half-open frame ranges [start, end) during which a hand touched the object.
pub type Intervals = Vec<[usize; 2]>;

/// How one reference was tracked.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceTrack {
    pub name: String,
    pub object: String,
    pub frames_total: usize,
    /// Frames simulated before a termination rule fired (all of them when none did).
    pub frames_tracked: usize,
    /// The evaluation rule that ended it; None: tracked to the last frame.
    pub termination: Option<String>,
    /// Simulated hand contacts (left, right).
    pub sim_contacts: [Intervals; 2],
    /// The reference's hand contact labels over the same frames.
    pub ref_contacts: [Intervals; 2],
}

/// `tracking.json` of a SIM folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrackReport {
    pub controller: String,
    pub sequences: Vec<SequenceTrack>,
    /// Sequences tracked to their last frame.
    pub completed: usize,
    /// Mean over sequences of frames tracked / frames.
    pub mean_tracked_fraction: f64,
}

/// One reference's simulation: its states (frame 0 = the initial reference state).
struct Running {
    reference: usize,
    states: Vec<SimState>,
}

/// Tracks every reference; returns the simulated states of each (in order) and their records.
pub fn track_references(controller: &Controller, references: &[Arc<Reference>], task: &TaskConfig, envs: usize, threads: usize) -> Result<Vec<(SequenceTrack, Vec<SimState>)>> {
    ensure!(!references.is_empty(), "no reference to track");
    if let Controller::Policy(p) = controller {
        p.check_task(task)?;
    }
    let mut task = task.clone();
    task.max_episode_steps = references.iter().map(|r| r.states.len()).max().unwrap_or(1);
    let n = envs.clamp(1, references.len());
    let pd = if let Controller::KinematicBody = controller { PdMode::Kinematic } else { PdMode::SoftLock };
    let cfg = VecEnvConfig { num_envs: n, threads, seed: 0, pd, task, mode: Mode::Evaluation, envs_per_world: 1 };
    let mut env = VecEnv::new(cfg, references.to_vec())?;
    env.set_auto_reset(false);
    let mut slots: Vec<Option<Running>> = Vec::with_capacity(n);
    let mut next = 0;
    for slot in 0..n {
        slots.push(Some(start(&mut env, slot, next)?));
        next += 1;
    }
    let mut results: Vec<Option<(SequenceTrack, Vec<SimState>)>> = vec![None; references.len()];
    while slots.iter().any(Option::is_some) {
        let actions = actions(controller, &env, n)?;
        env.step(&actions)?;
        let ends = env.last_episode_ends();
        for slot in 0..n {
            let Some(run) = slots[slot].as_mut() else { continue };
            run.states.push(env.sim_state(slot));
            if env.dones()[slot] < 0.5 {
                continue;
            }
            let run = slots[slot].take().expect("checked above");
            let termination = ends[slot].and_then(|e| e.termination);
            results[run.reference] = Some(finish(&references[run.reference], run.states, termination.map(|t| t.to_string())));
            if next < references.len() {
                slots[slot] = Some(start(&mut env, slot, next)?);
                next += 1;
            }
        }
    }
    results.into_iter().enumerate().map(|(i, r)| r.with_context(|| format!("reference {} was never tracked", references[i].name))).collect()
}

fn start(env: &mut VecEnv, slot: usize, reference: usize) -> Result<Running> {
    env.reset_to(slot, reference, 0)?;
    Ok(Running { reference, states: vec![env.sim_state(slot)] })
}

fn actions(controller: &Controller, env: &VecEnv, n: usize) -> Result<Vec<f32>> {
    match controller {
        Controller::OpenLoop | Controller::KinematicBody => Ok(vec![0.0; n * ACTION_DIM]),
        Controller::Policy(p) => {
            let obs = super::policy::network_input(&p.norm, env.observations())?;
            let mean = p.model.mean(&obs, n)?;
            ensure!(mean.iter().all(|v| v.is_finite()), "the policy produced a non-finite action");
            Ok(mean)
        }
    }
}

fn finish(reference: &Reference, states: Vec<SimState>, termination: Option<String>) -> (SequenceTrack, Vec<SimState>) {
    let frames_tracked = if termination.is_some() { states.len() - 1 } else { states.len() };
    let sim_contacts = [0, 1].map(|k| intervals(states.iter().map(|s| s.contact[k] > 0.5)));
    let ref_contacts = [0, 1].map(|k| intervals(reference.states[..states.len()].iter().map(|s| s.contact[k] > 0.5)));
    let track = SequenceTrack {
        name: reference.name.clone(),
        object: String::new(),
        frames_total: reference.states.len(),
        frames_tracked,
        termination,
        sim_contacts,
        ref_contacts,
    };
    (track, states)
}

/// Runs of `true` as [start, end) ranges.
pub fn intervals(flags: impl Iterator<Item = bool>) -> Intervals {
    let mut out = Vec::new();
    let mut open: Option<usize> = None;
    let mut len = 0;
    for (t, on) in flags.enumerate() {
        match (on, open) {
            (true, None) => open = Some(t),
            (false, Some(s)) => {
                out.push([s, t]);
                open = None;
            }
            _ => {}
        }
        len = t + 1;
    }
    if let Some(s) = open {
        out.push([s, len]);
    }
    out
}

/// Writes the simulated motions of `split`'s sequences of `reference_ds` as the dataset folder
/// `out` (same names and metadata, frames from the simulated states and contacts; the
/// references' object meshes), plus `tracking.json`.
pub fn write_tracks(reference_ds: &Dataset, split: SplitName, picked: &[usize], tracks: Vec<(SequenceTrack, Vec<SimState>)>, controller: &str, out: &Path) -> Result<TrackReport> {
    let metas = &reference_ds.split(split).sequences;
    let mut sim = Split::default();
    let mut records = Vec::with_capacity(tracks.len());
    for (&i, (mut track, states)) in picked.iter().zip(tracks) {
        let meta: &SequenceMeta = &metas[i];
        let flat: Vec<f32> = states_to_frames(&states).iter().flat_map(|f| f.to_vector()).collect();
        sim.push(meta.clone(), &flat).with_context(|| format!("simulated motion of {}", meta.name))?;
        track.object = meta.object.clone();
        records.push(track);
    }
    let mut objects: Vec<&str> = records.iter().map(|r| r.object.as_str()).collect();
    objects.sort_unstable();
    objects.dedup();
    let objects = objects
        .into_iter()
        .map(|o| {
            let p = reference_ds.object_path(o);
            Ok((o.to_string(), std::fs::read_to_string(&p).with_context(|| format!("cannot read object mesh {}", p.display()))?))
        })
        .collect::<Result<Vec<_>>>()?;
    let info = DatasetInfo {
        generator: format!("hoi-gpu track {} ({controller})", env!("CARGO_PKG_VERSION")),
        seed: reference_ds.info.seed,
        split_rule: format!("simulated tracking of the {} split of {}", crate::pipeline::baseline::split_label(split), reference_ds.root.display()),
        counts: Default::default(),
    };
    let empty = Split::default();
    let (train, test) = match split {
        SplitName::Train => (&sim, &empty),
        SplitName::Test => (&empty, &sim),
    };
    Dataset::write(out, info, train, test, &objects).with_context(|| format!("cannot write the simulated motions to {}", out.display()))?;
    let n = records.len().max(1) as f64;
    let report = TrackReport {
        controller: controller.to_string(),
        completed: records.iter().filter(|r| r.termination.is_none()).count(),
        mean_tracked_fraction: records.iter().map(|r| r.frames_tracked as f64 / r.frames_total as f64).sum::<f64>() / n,
        sequences: records,
    };
    crate::atomic_file::write_atomic(&out.join("tracking.json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    Ok(report)
}

/// A Foxglove MCAP of one tracked sequence: the simulated motion on `/scene`, its reference as
/// the ghost on `/reference` (toggle either in the 3D panel's topic list).
pub fn write_ghost_mcap(path: &Path, reference_ds: &Dataset, split: SplitName, index: usize, states: &[SimState]) -> Result<()> {
    use crate::io::mcap::{write_sequence_with_ghost, RecordingInfo};
    use crate::io::view::LoadedSequence;
    let name = &reference_ds.split(split).sequences[index].name;
    let reference = LoadedSequence::load(reference_ds, name)?;
    let mut simulated = reference.clone();
    simulated.frames = states_to_frames(states);
    let info = RecordingInfo { generator: format!("hoi-gpu track {}", env!("CARGO_PKG_VERSION")), sequence: Some(name.clone()), object: Some(reference.meta.object.clone()), ..RecordingInfo::default() };
    write_sequence_with_ghost(path, &info, &simulated.view(), Some(&reference.view()))?;
    Ok(())
}
