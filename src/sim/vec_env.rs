//! N environments stepped in parallel on a rayon pool of their own, with flat f32 buffers for the
//! policy: observations [N × obs_dim], rewards [N], dones [N], terminated [N].
//!
//! One policy step (30 Hz) = PD targets from the action, 4 physics steps (120 Hz), then reward,
//! termination and the next observation (`sim::obs`, `sim::reward`, `sim::termination`). An ended
//! episode resets at once (reference state initialisation at a random frame of a random
//! reference, or failure-weighted with `sim::start_sampler`), so the observation row is already
//! the new episode's first one; the observation of the state the episode ended in is kept in
//! `final_observations` (PPO bootstraps the value of an episode cut by the time limit from it).
//! With auto-reset off (`hoi-gpu track`) an ended environment stays where it ended until
//! `reset_to` starts it again.
//!
//! Determinism: every environment has a random stream seeded from (seed, index). With
//! `envs_per_world` 1 (the default) every environment owns its world and environments never
//! share state. With K > 1, consecutive groups of K environments share one rapier world
//! (`World::shared`: ~60 % of the physics cost per humanoid, but an environment's motion then
//! depends on its group). Groups are stepped in parallel, each on one thread, so either way the
//! buffers are bit-identical for any thread count.

use super::config::TaskConfig;
use super::humanoid::HumanoidDesc;
use super::obs::{write_obs, Contacts, ObsInput, ObsLayout};
use super::pd::PdMode;
use super::reward::reward;
use super::start_sampler::{HardStartConfig, StartSampler};
use super::termination::{box_corners, Mode, Termination, TerminationState};
use super::world::{ObjectDesc, StepOutcome, World, MAX_SLOTS};
use crate::motion::kinematics::SimState;
use crate::motion::skeleton::{joint, BodyShape, NUM_JOINTS};
use crate::rng::Rng;
use anyhow::{ensure, Context, Result};
use glam::{Quat, Vec3};
use rayon::prelude::*;
use std::sync::Arc;

/// Physics steps per policy step: 120 Hz physics, 30 Hz policy.
pub const PHYSICS_STEPS_PER_POLICY_STEP: usize = 4;
/// Action floats per environment: an axis-angle offset (3) for each of the 23 joints.
pub const ACTION_DIM: usize = (NUM_JOINTS - 1) * 3;

/// One reference motion with the models it is simulated with.
pub struct Reference {
    pub name: String,
    /// R2G states at 30 fps; at least 2.
    pub states: Vec<SimState>,
    pub humanoid: Arc<HumanoidDesc>,
    pub body_shape: BodyShape,
    pub object: Option<Arc<ObjectDesc>>,
    /// The object's geometry code Ĝ (`task.obs.geometry_code_dim` floats).
    pub geometry_code: Vec<f32>,
}

impl Reference {
    /// Moves slot `slot`'s kinematic humanoid ([`PdMode::Kinematic`]) to where the reference is
    /// at the end of physics step `k` (0-based) of the policy step from frame `t` (the last frame
    /// holds): body positions interpolated linearly, rotations spherically.
    pub fn drive_kinematic(&self, world: &mut World, slot: usize, t: usize, k: usize) {
        let f = (k + 1) as f32 / PHYSICS_STEPS_PER_POLICY_STEP as f32;
        let last = self.states.len() - 1;
        let (a, b) = (&self.states[t.min(last)], &self.states[(t + 1).min(last)]);
        let poses: Vec<(Vec3, Quat)> = a.bodies.iter().zip(&b.bodies).map(|(x, y)| (x.pos.lerp(y.pos, f), x.rot.slerp(y.rot, f))).collect();
        world.set_slot_kinematic_poses(slot, &poses);
    }

    /// Local rotation targets that hold reference frame `t` (index 0 unused).
    fn local_targets(&self, t: usize) -> Vec<Quat> {
        let global: Vec<Quat> = self.states[t].bodies.iter().map(|b| b.rot).collect();
        self.humanoid.local_rotations(&global)
    }
}

/// How the environments run.
#[derive(Clone, Debug)]
pub struct VecEnvConfig {
    pub num_envs: usize,
    /// Worker threads of the pool (1 = sequential).
    pub threads: usize,
    pub seed: u64,
    pub pd: PdMode,
    pub task: TaskConfig,
    pub mode: Mode,
    /// Environments per rapier world (1 to `world::MAX_SLOTS`; see the module doc).
    pub envs_per_world: usize,
}

/// Why the last episode of an environment ended and how long it ran.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeEnd {
    /// The reference (index into the environments' references) and frame it started at.
    pub reference: usize,
    pub start_frame: usize,
    pub steps: usize,
    /// None: it reached the end of its reference or the episode cap.
    pub termination: Option<Termination>,
}

/// How auto-reset episodes pick their start (`Env::reset`).
#[derive(Default)]
struct Starts {
    /// Failure-weighted starts; None: uniform over each reference's frames.
    sampler: Option<StartSampler>,
    /// Share of the resets at frame 0 of a random reference.
    first_frame_share: f32,
}

struct Env {
    reference: Arc<Reference>,
    /// Index of `reference` among the environments' references, and the frame its episode began.
    reference_index: usize,
    start_frame: usize,
    /// Index of the reference frame the simulation is at.
    t: usize,
    steps: usize,
    rules: TerminationState,
    contacts: Contacts,
    keypoints: Vec<Vec3>,
    rng: Rng,
    last_end: Option<EpisodeEnd>,
    /// Ended with auto-reset off: `step` leaves it alone until `reset_to`.
    finished: bool,
}

/// The parallel environments and their output buffers.
pub struct VecEnv {
    cfg: VecEnvConfig,
    layout: ObsLayout,
    references: Vec<Arc<Reference>>,
    starts: Starts,
    envs: Vec<Env>,
    /// World g holds environments g·K .. (g + 1)·K as its slots (K = `envs_per_world`); None
    /// until the first reset.
    worlds: Vec<Option<World>>,
    pool: rayon::ThreadPool,
    obs: Vec<f32>,
    /// Observation of the last state of the episode that ended in the last step (rows where done).
    final_obs: Vec<f32>,
    auto_reset: bool,
    rewards: Vec<f32>,
    dones: Vec<f32>,
    terminated: Vec<f32>,
}

impl VecEnv {
    /// Builds `num_envs` worlds and resets each into a random reference frame.
    pub fn new(cfg: VecEnvConfig, references: Vec<Arc<Reference>>) -> Result<VecEnv> {
        ensure!(cfg.num_envs > 0, "need at least one environment");
        ensure!(cfg.threads > 0, "need at least one thread");
        ensure!(
            (1..=MAX_SLOTS).contains(&cfg.envs_per_world),
            "envs_per_world = {} must lie in 1..={MAX_SLOTS}",
            cfg.envs_per_world
        );
        ensure!(!references.is_empty(), "need at least one reference motion");
        cfg.task.validate().context("task config")?;
        for r in &references {
            ensure!(r.states.len() >= 2, "reference {} has {} frames; at least 2 are needed", r.name, r.states.len());
            ensure!(
                r.geometry_code.len() == cfg.task.obs.geometry_code_dim,
                "reference {}: geometry code has {} floats, the task expects {}",
                r.name,
                r.geometry_code.len(),
                cfg.task.obs.geometry_code_dim
            );
        }
        let pool = rayon::ThreadPoolBuilder::new().num_threads(cfg.threads).build().context("building the environment thread pool")?;
        let layout = ObsLayout::new(&cfg.task);
        let n = cfg.num_envs;
        let envs = (0..n)
            .map(|i| Env {
                reference: references[0].clone(),
                reference_index: 0,
                start_frame: 0,
                t: 0,
                steps: 0,
                rules: TerminationState::new(),
                contacts: Contacts::NONE,
                keypoints: Vec::new(),
                rng: env_rng(cfg.seed, i),
                last_end: None,
                finished: false,
            })
            .collect();
        let mut v = VecEnv {
            obs: vec![0.0; n * layout.dim],
            final_obs: vec![0.0; n * layout.dim],
            auto_reset: true,
            rewards: vec![0.0; n],
            dones: vec![0.0; n],
            terminated: vec![0.0; n],
            layout,
            references,
            starts: Starts::default(),
            envs,
            worlds: (0..n.div_ceil(cfg.envs_per_world)).map(|_| None).collect(),
            pool,
            cfg,
        };
        v.reset_all()?;
        Ok(v)
    }

    pub fn num_envs(&self) -> usize {
        self.cfg.num_envs
    }
    pub fn obs_dim(&self) -> usize {
        self.layout.dim
    }
    /// Observations, `num_envs × obs_dim`, row-major.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }
    /// Where the last step ended an episode (`dones` = 1), the observation of the state it ended
    /// in, before the reset overwrote `observations`; other rows hold stale values. An episode cut
    /// by the time limit or the end of its reference (`terminated` = 0) is not a terminal state:
    /// its value is bootstrapped from this row.
    pub fn final_observations(&self) -> &[f32] {
        &self.final_obs
    }
    /// Rewards of the last step.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }
    /// 1 where the episode ended in the last step (the row now holds the next episode).
    pub fn dones(&self) -> &[f32] {
        &self.dones
    }
    /// 1 where it ended by a termination rule (0 for the end of the reference or the step cap).
    pub fn terminated(&self) -> &[f32] {
        &self.terminated
    }
    /// From the next reset on, episodes start where a failure-weighted sampler over these
    /// references draws, and every ended episode is counted in it.
    pub fn use_hard_starts(&mut self, config: HardStartConfig) -> Result<()> {
        let frames: Vec<usize> = self.references.iter().map(|r| r.states.len()).collect();
        self.starts.sampler = Some(StartSampler::new(config, &frames)?);
        Ok(())
    }

    /// From the next reset on, a share `share` of the episodes starts at frame 0 of a random
    /// reference, where evaluation starts every reference.
    pub fn use_first_frame_starts(&mut self, share: f32) -> Result<()> {
        ensure!((0.0..=1.0).contains(&share), "first-frame share {share} must lie in [0, 1]");
        self.starts.first_frame_share = share;
        Ok(())
    }

    pub fn start_sampler(&self) -> Option<&StartSampler> {
        self.starts.sampler.as_ref()
    }

    pub fn start_sampler_mut(&mut self) -> Option<&mut StartSampler> {
        self.starts.sampler.as_mut()
    }

    /// How each environment's last finished episode ended.
    pub fn last_episode_ends(&self) -> Vec<Option<EpisodeEnd>> {
        self.envs.iter().map(|e| e.last_end).collect()
    }

    /// With `false`, an ended episode is not replaced: the environment keeps its final state and
    /// is skipped by `step` (its action ignored, reward 0, done 1) until [`VecEnv::reset_to`].
    pub fn set_auto_reset(&mut self, on: bool) {
        self.auto_reset = on;
    }

    /// Whether environment `i` ended with auto-reset off and waits for `reset_to`.
    pub fn is_finished(&self, i: usize) -> bool {
        self.envs[i].finished
    }

    /// The simulated state of environment `i` as the rules see it, its contact labels filled in
    /// from the measured contacts.
    pub fn sim_state(&self, i: usize) -> SimState {
        let (env, k) = (&self.envs[i], self.cfg.envs_per_world);
        let mut s = env.sim_state(self.worlds[i / k].as_ref().expect("every world is built by the first reset"), i % k);
        s.contact = env.contacts.labels();
        s
    }

    /// What environment `i` touched in the last step.
    pub fn contacts(&self, i: usize) -> Contacts {
        self.envs[i].contacts
    }

    /// The reference frame environment `i` is at.
    pub fn frame(&self, i: usize) -> usize {
        self.envs[i].t
    }

    /// Starts environment `i` on reference `reference` at `frame` (reference state
    /// initialisation) and writes its observation row.
    pub fn reset_to(&mut self, i: usize, reference: usize, frame: usize) -> Result<()> {
        ensure!(i < self.envs.len(), "environment {i} does not exist ({} environments)", self.envs.len());
        let r = self.references.get(reference).with_context(|| format!("reference {reference} does not exist ({} references)", self.references.len()))?.clone();
        ensure!(frame + 1 < r.states.len(), "reference {} has {} frames: cannot start at frame {frame}", r.name, r.states.len());
        let (dim, k) = (self.layout.dim, self.cfg.envs_per_world);
        let world = self.worlds[i / k].as_mut().expect("every world is built by the first reset");
        let env = &mut self.envs[i];
        env.start(world, i % k, r, reference, frame)?;
        env.observe(&self.cfg, &self.layout, world, i % k, &mut self.obs[i * dim..(i + 1) * dim])
    }

    /// Reseeds every environment's random stream from (`seed`, index) and resets all of them:
    /// the environments are then in exactly the state a fresh `VecEnv` with that seed starts in,
    /// which is how a training run resumes without serialising physics worlds.
    pub fn reseed_and_reset(&mut self, seed: u64) -> Result<()> {
        for (i, env) in self.envs.iter_mut().enumerate() {
            env.rng = env_rng(seed, i);
            env.last_end = None;
        }
        self.reset_all()
    }

    /// Resets every environment into a new random episode and writes its observation. Every
    /// world is built anew, so the environments are then as a fresh `VecEnv` would have them.
    pub fn reset_all(&mut self) -> Result<()> {
        let (cfg, layout, refs, starts) = (&self.cfg, &self.layout, &self.references, &self.starts);
        let k = cfg.envs_per_world;
        let groups = self.worlds.par_iter_mut().zip(self.envs.par_chunks_mut(k)).zip(self.obs.par_chunks_mut(k * layout.dim));
        self.pool.install(|| {
            groups.try_for_each(|((world, envs), obs)| {
                let starts: Vec<(usize, usize)> = envs.iter_mut().map(|env| env.draw_start(refs, starts)).collect();
                let models = starts.iter().map(|&(r, _)| (refs[r].humanoid.clone(), refs[r].object.clone())).collect();
                let world = world.insert(World::shared(models, cfg.pd)?);
                world.set_object_floor_friction(cfg.task.object_floor_friction)?;
                for (slot, ((env, out), &(r, frame))) in envs.iter_mut().zip(obs.chunks_mut(layout.dim)).zip(&starts).enumerate() {
                    env.start(world, slot, refs[r].clone(), r, frame)?;
                    env.observe(cfg, layout, world, slot, out)?;
                }
                Ok::<(), anyhow::Error>(())
            })
        })
    }

    /// One policy step of every environment. `actions` holds `num_envs × ACTION_DIM` floats in
    /// [−1, 1] (clamped): per joint 1..24, an axis-angle offset of the PD target from the next
    /// reference frame's local rotation, scaled by `task.action_scale_rad`.
    pub fn step(&mut self, actions: &[f32]) -> Result<()> {
        ensure!(actions.len() == self.cfg.num_envs * ACTION_DIM, "got {} action floats, expected {} envs × {ACTION_DIM}", actions.len(), self.cfg.num_envs);
        let (cfg, layout, refs, auto_reset, starts) = (&self.cfg, &self.layout, &self.references, self.auto_reset, &self.starts);
        let (k, dim) = (cfg.envs_per_world, layout.dim);
        let rows = self.obs.par_chunks_mut(k * dim).zip(self.final_obs.par_chunks_mut(k * dim)).zip(self.rewards.par_chunks_mut(k)).zip(self.dones.par_chunks_mut(k)).zip(self.terminated.par_chunks_mut(k));
        let groups = self.worlds.par_iter_mut().zip(self.envs.par_chunks_mut(k)).zip(actions.par_chunks(k * ACTION_DIM)).zip(rows);
        self.pool.install(|| {
            groups.try_for_each(|(((world, envs), actions), ((((obs, final_obs), rewards), dones), terminated))| {
                let world = world.as_mut().expect("every world is built by the first reset");
                let ends = step_group(cfg, world, envs, actions);
                for (slot, (env, end)) in envs.iter_mut().zip(ends).enumerate() {
                    let Some((r, end)) = end else {
                        (rewards[slot], dones[slot]) = (0.0, 1.0);
                        continue;
                    };
                    let (out, final_out) = (&mut obs[slot * dim..(slot + 1) * dim], &mut final_obs[slot * dim..(slot + 1) * dim]);
                    rewards[slot] = r;
                    dones[slot] = if end.is_some() { 1.0 } else { 0.0 };
                    terminated[slot] = if end.is_some_and(|e| e.termination.is_some()) { 1.0 } else { 0.0 };
                    let Some(end) = end else {
                        env.observe(cfg, layout, world, slot, out)?;
                        continue;
                    };
                    env.last_end = Some(end);
                    env.observe(cfg, layout, world, slot, final_out)?;
                    if !auto_reset {
                        env.finished = true;
                        out.copy_from_slice(final_out);
                        continue;
                    }
                    let (r, frame) = env.draw_start(refs, starts);
                    env.start(world, slot, refs[r].clone(), r, frame)?;
                    env.observe(cfg, layout, world, slot, out)?;
                }
                Ok::<(), anyhow::Error>(())
            })
        })?;
        self.count_ended_episodes();
        Ok(())
    }

    /// Counts the episodes the last step ended in the start sampler, in environment order (the
    /// resets of this step drew from the counts as they were before it). Only with auto-reset,
    /// where `done` means "ended in this step" (a finished environment reports done every step).
    fn count_ended_episodes(&mut self) {
        let Some(sampler) = self.starts.sampler.as_mut().filter(|_| self.auto_reset) else { return };
        for (env, &done) in self.envs.iter().zip(&self.dones) {
            if let (true, Some(end)) = (done > 0.5, env.last_end) {
                sampler.record(end.reference, end.start_frame, end.steps, end.termination.is_some());
            }
        }
    }
}

impl Env {
    /// Reference state initialisation: a random frame (not the last) of a random reference, a
    /// start drawn by the failure-weighted sampler, or (with `first_frame_share`) frame 0.
    fn draw_start(&mut self, refs: &[Arc<Reference>], starts: &Starts) -> (usize, usize) {
        let at_first_frame = starts.first_frame_share > 0.0 && self.rng.unit() < starts.first_frame_share;
        match (&starts.sampler, at_first_frame) {
            (_, true) => (self.rng.below(refs.len()), 0),
            (Some(s), false) => s.draw(&mut self.rng),
            (None, false) => {
                let index = self.rng.below(refs.len());
                (index, self.rng.below(refs[index].states.len() - 1))
            }
        }
    }

    /// Places the humanoid and the object of slot `slot` of `world` in `reference`'s state at
    /// `frame` (not the last).
    fn start(&mut self, world: &mut World, slot: usize, reference: Arc<Reference>, reference_index: usize, frame: usize) -> Result<()> {
        self.keypoints = match &reference.object {
            Some(o) => {
                let (lo, hi) = o.aabb()?;
                box_corners(lo, hi).to_vec()
            }
            None => Vec::new(),
        };
        self.t = frame;
        self.start_frame = frame;
        self.reference_index = reference_index;
        let models = (reference.humanoid.clone(), reference.object.clone());
        world.reset_slot(slot, models, &reference.states[frame]).with_context(|| format!("reset into {} frame {frame}", reference.name))?;
        self.reference = reference;
        self.steps = 0;
        self.rules = TerminationState::new();
        self.contacts = Contacts::NONE;
        self.finished = false;
        Ok(())
    }

    /// The simulated state as the rules see it; without an object the object terms see the
    /// reference's object (nothing to track).
    fn sim_state(&self, world: &World, slot: usize) -> SimState {
        let mut s = world.slot_state(slot);
        if self.reference.object.is_none() {
            s.object = self.reference.states[self.t].object;
        }
        s
    }

    /// PD targets of the next step: the reference frame (led by `pd_target_lead_frames`) offset
    /// by the action, plus the grip reflex.
    fn pd_targets(&self, cfg: &VecEnvConfig, action: &[f32]) -> Vec<Quat> {
        let led = (self.t + 1 + cfg.task.pd_target_lead_frames).min(self.reference.states.len() - 1);
        let mut targets = self.reference.local_targets(led);
        for j in 1..NUM_JOINTS {
            let a = Vec3::from_slice(&action[(j - 1) * 3..j * 3]).clamp(Vec3::splat(-1.0), Vec3::splat(1.0));
            targets[j] *= Quat::from_scaled_axis(a * cfg.task.action_scale_rad);
        }
        curl_holding_hands(&mut targets, &self.reference.states[led].contact, cfg.task.grip_curl_rad);
        targets
    }

    /// The hands the reference holds the object with at the frame this policy step leads to.
    fn holding_hands(&self) -> [bool; 2] {
        let next = &self.reference.states[(self.t + 1).min(self.reference.states.len() - 1)];
        [next.contact[0] >= 0.5, next.contact[1] >= 0.5]
    }

    /// After the physics of a policy step: the reward and, if the episode ended, how.
    fn finish_step(&mut self, cfg: &VecEnvConfig, world: &World, slot: usize, exploded: bool) -> (f32, Option<EpisodeEnd>) {
        self.t += 1;
        self.steps += 1;
        self.contacts = world.slot_contacts(slot);
        let sim = self.sim_state(world, slot);
        let reference = &self.reference.states[self.t];
        let r = if exploded { 0.0 } else { reward(&cfg.task, &sim, &self.contacts, reference).total };
        let termination = if exploded {
            Some(Termination::NonFinite)
        } else {
            self.rules.check(&cfg.task, cfg.mode, &sim, &self.contacts, reference, &self.keypoints)
        };
        let out_of_time = self.t + 1 >= self.reference.states.len() || self.steps >= cfg.task.max_episode_steps;
        let end = (termination.is_some() || out_of_time).then_some(EpisodeEnd { reference: self.reference_index, start_frame: self.start_frame, steps: self.steps, termination });
        (r, end)
    }

    fn observe(&self, cfg: &VecEnvConfig, layout: &ObsLayout, world: &World, slot: usize, out: &mut [f32]) -> Result<()> {
        let sim = self.sim_state(world, slot);
        let input = ObsInput {
            sim: &sim,
            contacts: &self.contacts,
            reference: &self.reference.states,
            next: self.t + 1,
            body_shape: &self.reference.body_shape,
            geometry_code: &self.reference.geometry_code,
        };
        write_obs(&cfg.task, layout, &input, out)
    }
}

/// One policy step of the environments of one world (its slots, in order): each unfinished one
/// sets its PD targets from its action (a kinematic humanoid is moved along its reference
/// instead, before each physics step), the world advances 4 physics steps (fewer once every
/// unfinished slot has exploded), then each takes its reward and termination. None for a
/// finished environment (auto-reset off), which is not touched.
fn step_group(cfg: &VecEnvConfig, world: &mut World, envs: &mut [Env], actions: &[f32]) -> Vec<Option<(f32, Option<EpisodeEnd>)>> {
    for (slot, (env, action)) in envs.iter().zip(actions.chunks(ACTION_DIM)).enumerate() {
        if !env.finished {
            world.set_slot_pd_targets(slot, &env.pd_targets(cfg, action));
        }
    }
    let mut exploded = vec![false; envs.len()];
    let live = |exploded: &[bool]| envs.iter().zip(exploded).any(|(env, &x)| !env.finished && !x);
    for k in 0..PHYSICS_STEPS_PER_POLICY_STEP {
        if !live(&exploded) {
            break;
        }
        for (slot, env) in envs.iter().enumerate().filter(|(_, env)| !env.finished) {
            if cfg.pd == PdMode::Kinematic {
                env.reference.drive_kinematic(world, slot, env.t, k);
            }
            if cfg.task.grip_weld_max_force_n > 0.0 {
                world.set_slot_grips(slot, env.holding_hands(), cfg.task.grip_weld_reach_m, cfg.task.grip_weld_max_force_n);
            }
        }
        world.advance();
        for (slot, env) in envs.iter().enumerate() {
            exploded[slot] |= !env.finished && world.outcome(slot) == StepOutcome::Exploded;
        }
    }
    envs.iter_mut().enumerate().map(|(slot, env)| (!env.finished).then(|| env.finish_step(cfg, world, slot, exploded[slot]))).collect()
}

/// Adds `curl_rad` of flexion to the palm joint of each hand whose reference contact label is on
/// (`TaskConfig::grip_curl_rad`). In a palm body's frame the fingers point along +y (left) or −y
/// (right) and the palm faces −z, so flexion is a rotation about −x (left) or +x (right).
fn curl_holding_hands(targets: &mut [Quat], reference_contact: &[f32; 4], curl_rad: f32) {
    if curl_rad == 0.0 {
        return;
    }
    for (hand, (palm, sign)) in [(joint::LEFT_PALM, -1.0), (joint::RIGHT_PALM, 1.0)].into_iter().enumerate() {
        if reference_contact[hand] >= 0.5 {
            targets[palm] *= Quat::from_rotation_x(sign * curl_rad);
        }
    }
}

/// The random stream of environment `i` under `seed`.
fn env_rng(seed: u64, i: usize) -> Rng {
    Rng::new(seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::skeleton::Skeleton;
    use crate::sim::humanoid::Geom;

    /// The finger half's box centre in its palm body's frame.
    fn finger_centre(h: &HumanoidDesc, palm: usize) -> Vec3 {
        match h.bodies[palm].geoms[0] {
            Geom::Box { center, .. } => center,
            _ => panic!("the finger half is a box"),
        }
    }

    #[test]
    fn grip_curl_turns_the_fingers_of_held_hands_toward_the_palm() {
        let h = HumanoidDesc::from_skeleton(&Skeleton::neutral());
        let curl = 0.8;
        let mut targets = vec![Quat::IDENTITY; NUM_JOINTS];
        curl_holding_hands(&mut targets, &[1.0, 1.0, 0.0, 0.0], curl);
        for palm in [joint::LEFT_PALM, joint::RIGHT_PALM] {
            let c = finger_centre(&h, palm);
            let moved = targets[palm] * c;
            // Flexion keeps the distance to the palm joint and moves the fingers toward −z (the
            // palm side) by the curl angle about the hand's lateral axis.
            assert!((moved.length() - c.length()).abs() < 1e-6);
            let along = Vec3::new(0.0, c.y, c.z);
            let angle = along.angle_between(Vec3::new(0.0, moved.y, moved.z));
            assert!((angle - curl).abs() < 1e-4, "palm {palm}: turned {angle} rad");
            assert!(moved.z < c.z - 0.5 * along.length() * curl.sin(), "palm {palm}: fingers went from {c} to {moved}, not toward −z");
        }
        for j in (0..NUM_JOINTS).filter(|&j| j != joint::LEFT_PALM && j != joint::RIGHT_PALM) {
            assert_eq!(targets[j], Quat::IDENTITY, "body {j} is not a finger half");
        }
        // Only hands the reference holds with, and nothing at curl 0.
        let mut only_right = vec![Quat::IDENTITY; NUM_JOINTS];
        curl_holding_hands(&mut only_right, &[0.0, 1.0, 1.0, 1.0], curl);
        assert_eq!(only_right[joint::LEFT_PALM], Quat::IDENTITY);
        assert_ne!(only_right[joint::RIGHT_PALM], Quat::IDENTITY);
        let mut off = vec![Quat::IDENTITY; NUM_JOINTS];
        curl_holding_hands(&mut off, &[1.0; 4], 0.0);
        assert!(off.iter().all(|q| *q == Quat::IDENTITY));
    }
}
