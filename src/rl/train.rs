//! PPO training of the tracking policy (`hoi-gpu train tracker`).
//!
//! One iteration: `horizon` policy steps of every environment (one batched forward per step,
//! Gaussian actions sampled on the CPU, white or correlated in time as `rl::noise` says), GAE,
//! then `epochs` passes over the samples in shuffled minibatches (separate AdamW optimisers for
//! actor and critic, each with global-norm clipping, the learning rate adapted to keep the
//! approximate KL near its target, as rl_games/PHC do).
//!
//! Reproducibility and resume: the action noise of iteration k and the environments' random
//! streams at each checkpoint boundary (every `checkpoint_every` iterations, where every
//! environment is reseeded and reset, and its exploration noise restarts) derive from (seed, k).
//! A checkpoint therefore holds the networks, normaliser, optimiser moments, learning rate and
//! iteration; restoring it gives the same run as never stopping (same adapter, same thread
//! count). Physics worlds need no serialising.

use super::gae::gae;
use super::loss::{loss_gradients, ppo_loss, HostBatch, LossCoefs, LossValues};
use super::noise::ExplorationNoise;
use super::policy::{gaussian_log_prob, input_width, network_input, ActorCritic, PolicyConfig};
use crate::gpu::{AdamW, AdamWConfig, Checkpoint, Gpu, HostTensor, Tensor};
use crate::nn::params::{Graph, ParamId};
use crate::rng::Rng;
use crate::sim::config::TaskConfig;
use crate::sim::obs::{ExactNormState, NormState, ObsLayout, RunningNorm, NORM_EPSILON};
use crate::sim::pd::PdMode;
use crate::sim::start_sampler::{HardStartConfig, StartSampler};
use crate::sim::termination::Mode;
use crate::sim::vec_env::{Reference, VecEnv, VecEnvConfig, ACTION_DIM};
use anyhow::{bail, ensure, Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

/// Name of the checkpoint file in a run folder.
pub const CHECKPOINT_FILE: &str = "tracker.safetensors";
/// Name of the inference-only copy (networks and normaliser, no optimiser state) in a run folder:
/// what `hoi-gpu track` loads and what ships in `assets/models/tracker/`.
pub const POLICY_FILE: &str = "policy.safetensors";
/// Checkpoint tensor of the failure-weighted start sampler's counts (with `hard_starts`).
const START_COUNTS: &str = "start_sampler.counts";
/// Format tag stored in every tracker checkpoint.
pub const CHECKPOINT_FORMAT: &str = "hoi-gpu tracker 1";

/// Everything a training run is configured by (stored in its checkpoints).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    pub policy: PolicyConfig,
    pub loss: LossCoefs,
    pub task: TaskConfig,
    pub envs: usize,
    /// Worker threads of the physics pool.
    pub threads: usize,
    /// Policy steps per environment per iteration.
    pub horizon: usize,
    pub epochs: usize,
    /// Samples per minibatch.
    pub minibatch: usize,
    pub gamma: f32,
    pub lambda: f32,
    /// Initial learning rate of both optimisers.
    pub lr: f32,
    /// Bounds of the adapted learning rate.
    pub lr_min: f32,
    pub lr_max: f32,
    /// Approximate-KL target of the learning-rate adaptation (0 = fixed learning rate); an update
    /// also stops early once a minibatch's KL exceeds 4× the target.
    pub kl_target: f32,
    pub max_grad_norm: f32,
    pub weight_decay: f32,
    pub seed: u64,
    /// Iterations between checkpoints (and environment reseeds).
    pub checkpoint_every: u64,
    /// rl_games' value normalisation: the critic predicts returns standardised by running
    /// statistics of every return seen so far, so its targets stay O(1) whatever the reward scale
    /// and episode length. Without it the critic regresses raw returns (~10-30 here) and its MSE
    /// stayed at 4-30 through 1-1.6M-step runs; with it the standardised MSE falls to ~0.3.
    /// Missing in configs written before it existed: off.
    #[serde(default)]
    pub normalize_value: bool,
    /// Fixed learning rate of the critic; 0 = the actor's KL-adapted rate (missing in configs
    /// written before it existed: 0).
    #[serde(default)]
    pub critic_lr: f32,
    /// Adapt the learning rate once per epoch from the epoch's mean KL (rl_games' "standard"
    /// schedule) instead of after every minibatch ("legacy"). With two minibatches per epoch the
    /// per-minibatch rule pins the rate: an update's first minibatch always measures KL 0 (the
    /// policy has not moved yet) and raises it 1.5×, the next one lowers it again, so the rate
    /// stayed at 1.5-2.3e-4 and most updates ended at the 4× KL stop. Per epoch the rate settles
    /// near 4.4e-5 and every epoch runs; on gait 2 the tracker held 20.0 instead of 18.7 % of the
    /// test frames (20.5 instead of 17.7 % of the training ones) at the same 1.62M steps. Missing
    /// in configs written before it existed: off.
    #[serde(default)]
    pub kl_adapt_per_epoch: bool,
    /// Failure-weighted episode starts (`sim::start_sampler`); None: uniform reference state
    /// initialisation (and in configs written before it existed).
    #[serde(default)]
    pub hard_starts: Option<HardStartConfig>,
    /// Share of the episodes that start at frame 0 of a random reference, as every evaluation
    /// episode does (the rest as above). Uniform starts begin only ~5 % of the episodes more than
    /// 1 s before the first hand contact (most frames are the carry and what follows the
    /// release), while 17 of the 48 test episodes of the tracker shipped before ended before that
    /// contact, most after the body had drifted off its walk (0.35 m in 45 frames in one). With
    /// 0.5 (the default) the same budget held 28.0 % of the test frames instead of 20.0 (0.25:
    /// 21.1 %) and 7 test episodes ended before the first contact. Missing in configs written
    /// before it existed: 0.
    #[serde(default)]
    pub first_frame_share: f32,
    /// Environments per rapier world (`VecEnvConfig::envs_per_world`): with 8, rapier solves 8
    /// humanoids together at ~60 % of the physics cost per humanoid, but an environment's motion
    /// then depends on the others of its world. Missing in configs written before it existed: 1
    /// (every environment in its own world, as the shipped tracker was trained).
    #[serde(default = "one_env_per_world")]
    pub envs_per_world: usize,
}

fn one_env_per_world() -> usize {
    1
}

/// PD-target offset of a full action (rad). Our choice: 0.5 rather than π. A uniform offset of
/// 0.1 rad on every joint already moves the hands 0.25 m; with a smaller scale the policy's
/// action-space noise can be e^-3 (0.025 rad per axis) and keep the PPO ratio well conditioned.
pub const TRACKER_ACTION_SCALE_RAD: f32 = 0.5;

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            policy: PolicyConfig::default(),
            loss: LossCoefs::default(),
            task: TaskConfig { action_scale_rad: TRACKER_ACTION_SCALE_RAD, ..TaskConfig::default() },
            envs: 64,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            horizon: 32,
            epochs: 3,
            minibatch: 1024,
            gamma: 0.99,
            lambda: 0.95,
            lr: 1e-4,
            lr_min: 1e-6,
            lr_max: 1e-3,
            kl_target: 0.01,
            max_grad_norm: 1.0,
            weight_decay: 0.0,
            seed: 0,
            checkpoint_every: 10,
            normalize_value: true,
            critic_lr: 3e-4,
            kl_adapt_per_epoch: true,
            hard_starts: None,
            first_frame_share: 0.5,
            envs_per_world: 1,
        }
    }
}

impl TrainConfig {
    pub fn validate(&self) -> Result<()> {
        self.policy.validate()?;
        self.task.validate().context("task config")?;
        ensure!(self.envs > 0 && self.threads > 0 && self.horizon > 0 && self.epochs > 0 && self.minibatch > 0, "envs, threads, horizon, epochs and minibatch must all be positive");
        ensure!(self.checkpoint_every > 0, "checkpoint_every must be positive");
        ensure!(
            (1..=crate::sim::world::MAX_SLOTS).contains(&self.envs_per_world),
            "envs_per_world = {} must lie in 1..={}",
            self.envs_per_world,
            crate::sim::world::MAX_SLOTS
        );
        ensure!(self.lr > 0.0 && self.lr_min > 0.0 && self.lr_min <= self.lr_max, "learning rates must be positive with lr_min <= lr_max");
        ensure!(self.max_grad_norm > 0.0, "max_grad_norm must be positive");
        ensure!(self.critic_lr.is_finite() && self.critic_lr >= 0.0, "critic_lr {} must be >= 0 (0 = the actor's adapted rate)", self.critic_lr);
        if let Some(h) = &self.hard_starts {
            h.validate()?;
        }
        ensure!((0.0..=1.0).contains(&self.first_frame_share), "first_frame_share {} must lie in [0, 1]", self.first_frame_share);
        Ok(())
    }

    /// Samples per iteration.
    pub fn batch(&self) -> usize {
        self.envs * self.horizon
    }
}

/// What one iteration did (the training curves).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IterationStats {
    pub iteration: u64,
    /// Policy steps of all environments so far.
    pub policy_steps: u64,
    /// Wall seconds of training so far (summed over resumed sessions).
    pub seconds: f64,
    pub mean_reward: f64,
    /// Mean length (policy steps) of the episodes that ended in this iteration.
    pub episode_length: f64,
    /// Share of those episodes that reached their reference's end or the step cap.
    pub tracked_fraction: f64,
    pub episodes: u64,
    pub policy_loss: f64,
    /// Critic MSE, in standardised return units when `normalize_value` is on.
    pub value_loss: f64,
    pub bound_loss: f64,
    pub approx_kl: f64,
    pub clip_fraction: f64,
    pub lr: f64,
    pub rollout_s: f64,
    pub update_s: f64,
}

/// Running totals of the current episode of each environment.
#[derive(Clone, Default)]
struct EpisodeTally {
    ended: u64,
    tracked: u64,
    length_sum: u64,
}

/// The samples of one iteration, row-major [T, N, ...].
struct Rollout {
    obs: Vec<f32>,
    actions: Vec<f32>,
    logp: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    dones: Vec<f32>,
}

/// A PPO training run in memory.
pub struct Trainer {
    pub config: TrainConfig,
    pub model: ActorCritic,
    pub norm: RunningNorm,
    /// Statistics of the returns when `normalize_value` is on.
    pub value_norm: Option<RunningNorm>,
    actor_opt: AdamW,
    critic_opt: AdamW,
    actor_ids: Vec<ParamId>,
    critic_ids: Vec<ParamId>,
    env: VecEnv,
    noise: ExplorationNoise,
    pub iteration: u64,
    pub policy_steps: u64,
    pub seconds: f64,
    lr: f32,
    pub history: Vec<IterationStats>,
}

impl Trainer {
    /// A fresh run on `references` (reference state initialisation at random frames of them).
    pub fn new(gpu: &Gpu, config: TrainConfig, references: Vec<Arc<Reference>>) -> Result<Trainer> {
        config.validate()?;
        let env_cfg = VecEnvConfig { num_envs: config.envs, threads: config.threads, seed: config.seed, pd: PdMode::SoftLock, task: config.task.clone(), mode: Mode::Training, envs_per_world: config.envs_per_world };
        let mut env = VecEnv::new(env_cfg, references).context("building the training environments")?;
        if let Some(h) = &config.hard_starts {
            env.use_hard_starts(h.clone())?;
        }
        env.use_first_frame_starts(config.first_frame_share)?;
        let model = ActorCritic::new(gpu, &config.policy, input_width(env.obs_dim()), ACTION_DIM, config.seed ^ 0x5EED)?;
        let opt = |ids: &[ParamId]| -> Result<AdamW> {
            let tensors: Vec<&Tensor> = ids.iter().map(|&id| model.store.get(id)).collect();
            let mut o = AdamW::new(AdamWConfig { lr: config.lr, weight_decay: config.weight_decay, ..AdamWConfig::default() }, &tensors)?;
            for (i, &id) in ids.iter().enumerate() {
                if !model.decays(id) {
                    o.exclude_from_weight_decay(i);
                }
            }
            Ok(o)
        };
        let (actor_ids, critic_ids) = (model.actor_params(), model.critic_params());
        let (actor_opt, critic_opt) = (opt(&actor_ids)?, opt(&critic_ids)?);
        let norm = RunningNorm::new(env.obs_dim(), config.task.obs.clip);
        let value_norm = config.normalize_value.then(|| RunningNorm::new(1, f32::INFINITY));
        let lr = config.lr;
        let noise = ExplorationNoise::new(config.policy.noise_correlation, config.envs, ACTION_DIM)?;
        Ok(Trainer { config, model, norm, value_norm, actor_opt, critic_opt, actor_ids, critic_ids, env, noise, iteration: 0, policy_steps: 0, seconds: 0.0, lr, history: Vec::new() })
    }

    /// One PPO iteration: rollout, GAE, update. Errors on a non-finite action or loss (the run's
    /// last checkpoint stays as it was).
    pub fn iterate(&mut self) -> Result<IterationStats> {
        let started = Instant::now();
        let c = self.config.clone();
        if self.iteration.is_multiple_of(c.checkpoint_every) {
            self.env.reseed_and_reset(mix(c.seed, self.iteration, 1)).context("resetting the environments")?;
            self.noise.restart_all(&mut Rng::new(mix(c.seed, self.iteration, 3)));
        }
        if let Some(s) = self.env.start_sampler_mut() {
            s.decay();
        }
        let mut rng = Rng::new(mix(c.seed, self.iteration, 2));
        let mut tally = EpisodeTally::default();
        let rollout = self.rollout(&mut rng, &mut tally)?;
        let rollout_s = started.elapsed().as_secs_f64();
        let update_started = Instant::now();
        let losses = self.update(&rollout, &mut rng)?;
        let update_s = update_started.elapsed().as_secs_f64();
        self.iteration += 1;
        self.policy_steps += c.batch() as u64;
        self.seconds += started.elapsed().as_secs_f64();
        let ended = tally.ended.max(1) as f64;
        let stats = IterationStats {
            iteration: self.iteration,
            policy_steps: self.policy_steps,
            seconds: self.seconds,
            mean_reward: rollout.rewards.iter().map(|&r| r as f64).sum::<f64>() / rollout.rewards.len() as f64,
            episode_length: tally.length_sum as f64 / ended,
            tracked_fraction: tally.tracked as f64 / ended,
            episodes: tally.ended,
            policy_loss: losses.policy,
            value_loss: losses.value,
            bound_loss: losses.bound,
            approx_kl: losses.approx_kl,
            clip_fraction: losses.clip_fraction,
            lr: self.lr as f64,
            rollout_s,
            update_s,
        };
        self.history.push(stats.clone());
        Ok(stats)
    }

    /// The network input of observation rows (normalised, padded; statistics unchanged).
    fn normalised(&self, rows: &[f32]) -> Result<Vec<f32>> {
        network_input(&self.norm, rows)
    }

    /// `horizon` policy steps of every environment. Acting needs only the actor each step; the
    /// critic then values every observed row at once (the rollout's, the last ones and the final
    /// observations of cut episodes), one large product instead of a small one per step.
    fn rollout(&mut self, rng: &mut Rng, tally: &mut EpisodeTally) -> Result<Rollout> {
        let (n, steps, o) = (self.config.envs, self.config.horizon, self.model.obs_dim);
        let log_std = self.model.log_std_values()?;
        let std: Vec<f32> = log_std.iter().map(|v| v.exp()).collect();
        let mut r = Rollout {
            obs: Vec::with_capacity(steps * n * o),
            actions: Vec::with_capacity(steps * n * ACTION_DIM),
            logp: Vec::with_capacity(steps * n),
            values: Vec::with_capacity((steps + 1) * n),
            rewards: Vec::with_capacity(steps * n),
            dones: Vec::with_capacity(steps * n),
        };
        // (index into rewards, normalised final observation) of every episode the time limit cut.
        let mut cut: Vec<(usize, Vec<f32>)> = Vec::new();
        for step in 0..steps {
            self.norm.update(self.env.observations())?;
            let obs = self.normalised(self.env.observations())?;
            let mean = self.model.mean(&obs, n)?;
            ensure_finite("action mean", &mean)?;
            let noise = self.noise.advance(rng);
            let actions: Vec<f32> = mean.iter().zip(noise).enumerate().map(|(i, (&m, &z))| m + std[i % ACTION_DIM] * z).collect();
            for (a, m) in actions.chunks_exact(ACTION_DIM).zip(mean.chunks_exact(ACTION_DIM)) {
                r.logp.push(gaussian_log_prob(a, m, &log_std));
            }
            self.env.step(&actions)?;
            cut.extend(self.cut_episodes()?.into_iter().map(|(e, row)| (step * n + e, row)));
            // Lengths from the environments: an episode may have started in an earlier iteration.
            for (e, end) in self.env.last_episode_ends().into_iter().enumerate() {
                if self.env.dones()[e] <= 0.5 {
                    continue;
                }
                self.noise.restart(e, rng);
                if let Some(end) = end {
                    tally.ended += 1;
                    tally.length_sum += end.steps as u64;
                    tally.tracked += u64::from(end.termination.is_none());
                }
            }
            r.obs.extend_from_slice(&obs);
            r.actions.extend_from_slice(&actions);
            r.rewards.extend_from_slice(self.env.rewards());
            r.dones.extend_from_slice(self.env.dones());
        }
        let mut rows = r.obs.clone();
        rows.extend(self.normalised(self.env.observations())?);
        rows.extend(cut.iter().flat_map(|(_, row)| row.iter().copied()));
        let mut values = self.values(&rows, (steps + 1) * n + cut.len())?;
        ensure_finite("value", &values)?;
        // An episode cut by the time limit (or the end of its reference) is not terminal: γ·V of
        // its final observation joins its last reward, so GAE can treat every `done` alike.
        for ((at, _), v) in cut.iter().zip(values.split_off((steps + 1) * n)) {
            r.rewards[*at] += self.config.gamma * v;
        }
        r.values = values;
        Ok(r)
    }

    /// Values (in return units) of normalised observation rows.
    fn values(&self, obs: &[f32], n: usize) -> Result<Vec<f32>> {
        let mut value = self.model.values(obs, n)?;
        if let Some(vn) = &self.value_norm {
            let (shift, scale) = value_shift_scale(vn);
            value.iter_mut().for_each(|v| *v = (*v as f64 * scale + shift) as f32);
        }
        Ok(value)
    }

    /// The critic's regression targets: the returns, standardised by the return statistics once
    /// this rollout's returns are in them (as rl_games does), or as they are.
    fn value_targets(&mut self, returns: &[f32]) -> Result<Vec<f32>> {
        let Some(vn) = &mut self.value_norm else { return Ok(returns.to_vec()) };
        vn.update(returns)?;
        let mut t = returns.to_vec();
        vn.normalize(&mut t)?;
        Ok(t)
    }

    /// The environments whose episode the last step ended by the time limit or the end of its
    /// reference, with the normalised observation of the state it ended in.
    fn cut_episodes(&self) -> Result<Vec<(usize, Vec<f32>)>> {
        let o = self.env.obs_dim();
        let finals = self.env.final_observations();
        (0..self.config.envs)
            .filter(|&e| self.env.dones()[e] > 0.5 && self.env.terminated()[e] < 0.5)
            .map(|e| Ok((e, self.normalised(&finals[e * o..(e + 1) * o])?)))
            .collect()
    }

    fn update(&mut self, r: &Rollout, rng: &mut Rng) -> Result<LossValues> {
        let (n, o, a) = (self.config.envs, self.model.obs_dim, ACTION_DIM);
        let g = gae(&r.rewards, &r.values, &r.dones, n, self.config.gamma, self.config.lambda)?;
        let advantages = standardised(&g.advantages);
        let targets = self.value_targets(&g.returns)?;
        let c = &self.config;
        let samples = r.rewards.len();
        let mb = c.minibatch.min(samples);
        let gpu = self.model.store.get(self.model.log_std).gpu().clone();
        let mut sum = LossValues::default();
        let mut count = 0.0;
        let mut order: Vec<usize> = (0..samples).collect();
        let kl_stop = 4.0 * c.kl_target as f64;
        let per_epoch = c.kl_adapt_per_epoch;
        'epochs: for _ in 0..c.epochs {
            shuffle(&mut order, rng);
            let mut epoch_kls = Vec::new();
            for chunk in order.chunks_exact(mb) {
                let batch = HostBatch {
                    obs: HostTensor::new(&[mb, o], chunk.iter().flat_map(|&i| r.obs[i * o..(i + 1) * o].iter().copied()).collect())?,
                    actions: HostTensor::new(&[mb, a], chunk.iter().flat_map(|&i| r.actions[i * a..(i + 1) * a].iter().copied()).collect())?,
                    old_logp: HostTensor::new(&[mb], chunk.iter().map(|&i| r.logp[i]).collect())?,
                    advantages: HostTensor::new(&[mb], chunk.iter().map(|&i| advantages[i]).collect())?,
                    returns: HostTensor::new(&[mb], chunk.iter().map(|&i| targets[i]).collect())?,
                };
                let v = self.minibatch_step(&gpu, &batch)?;
                for (s, x) in [(&mut sum.policy, v.policy), (&mut sum.value, v.value), (&mut sum.bound, v.bound), (&mut sum.approx_kl, v.approx_kl), (&mut sum.clip_fraction, v.clip_fraction), (&mut sum.loss, v.loss)] {
                    *s += x;
                }
                count += 1.0;
                epoch_kls.push(v.approx_kl);
                let stop = kl_stop > 0.0 && v.approx_kl > kl_stop;
                if let Some(kl) = kl_to_adapt_on(per_epoch, &epoch_kls, stop || epoch_kls.len() == samples / mb) {
                    self.adapt_lr(kl);
                }
                if stop {
                    break 'epochs;
                }
            }
        }
        for s in [&mut sum.policy, &mut sum.value, &mut sum.bound, &mut sum.approx_kl, &mut sum.clip_fraction, &mut sum.loss] {
            *s /= count;
        }
        Ok(sum)
    }

    /// Loss, backward and both optimiser steps of one minibatch; the loss terms read back.
    fn minibatch_step(&mut self, gpu: &Gpu, batch: &HostBatch) -> Result<LossValues> {
        let batch = batch.to_gpu(gpu)?;
        let mut graph = Graph::training(&self.model.store);
        let vars = ppo_loss(&mut graph, &self.model, &batch, &self.config.loss)?;
        let values = vars.read()?;
        ensure!(
            [values.loss, values.policy, values.value].iter().all(|v| v.is_finite()),
            "the PPO loss is not finite at iteration {} (policy {}, value {}): training stopped; the last checkpoint is kept",
            self.iteration + 1, values.policy, values.value
        );
        let grads = loss_gradients(&self.model, &graph.backward(&vars.loss)?)?;
        let max_norm = Some(self.config.max_grad_norm);
        let critic_lr = if self.config.critic_lr > 0.0 { self.config.critic_lr } else { self.lr };
        for (opt, ids, lr) in [(&mut self.actor_opt, &self.actor_ids, self.lr), (&mut self.critic_opt, &self.critic_ids, critic_lr)] {
            let params: Vec<&Tensor> = ids.iter().map(|&id| self.model.store.get(id)).collect();
            let g: Vec<&Tensor> = ids.iter().map(|&id| &grads[index_of(id, &self.model)]).collect();
            opt.config.lr = lr;
            opt.step(&params, &g, max_norm)?;
        }
        Ok(values)
    }

    /// rl_games' adaptive schedule: shrink the step when the policy moved too far, grow it when
    /// it barely moved.
    fn adapt_lr(&mut self, kl: f64) {
        self.lr = adapted_lr(self.lr, kl, &self.config);
    }

    /// The failure-weighted start sampler, with `hard_starts`.
    pub fn start_sampler(&self) -> Option<&StartSampler> {
        self.env.start_sampler()
    }

    /// Writes the run's checkpoint atomically; without `optimizer` only what inference needs.
    pub fn save(&self, path: &Path, optimizer: bool) -> Result<()> {
        let mut named: Vec<(String, &Tensor)> = self.model.store.named().map(|(n, t)| (n.to_string(), t)).collect();
        let optimizers = if optimizer { vec![("opt.actor", &self.actor_opt), ("opt.critic", &self.critic_opt)] } else { Vec::new() };
        for (prefix, opt) in optimizers {
            for (i, (m, v)) in opt.state().1.iter().enumerate() {
                named.push((format!("{prefix}.{i}.m"), m));
                named.push((format!("{prefix}.{i}.v"), v));
            }
        }
        let refs: Vec<(&str, &Tensor)> = named.iter().map(|(n, t)| (n.as_str(), *t)).collect();
        let mut ck = Checkpoint::from_gpu(&refs, self.metadata()?)?;
        let state = self.norm.to_state();
        ck.tensors.insert("norm.mean".into(), HostTensor::new(&[state.mean.len()], state.mean)?);
        ck.tensors.insert("norm.var".into(), HostTensor::new(&[state.var.len()], state.var)?);
        if let (true, Some(s)) = (optimizer, self.env.start_sampler()) {
            let counts = s.counts();
            ck.tensors.insert(START_COUNTS.into(), HostTensor::new(&[counts.len()], counts)?);
        }
        ck.save(path)
    }

    fn metadata(&self) -> Result<BTreeMap<String, String>> {
        let mut m = BTreeMap::from([
            ("format".into(), CHECKPOINT_FORMAT.into()),
            ("config".into(), serde_json::to_string(&self.config)?),
            ("obs_dim".into(), self.env.obs_dim().to_string()),
            ("iteration".into(), self.iteration.to_string()),
            ("policy_steps".into(), self.policy_steps.to_string()),
            ("seconds".into(), self.seconds.to_string()),
            ("lr".into(), self.lr.to_string()),
            ("norm_count".into(), self.norm.count().to_string()),
            ("norm_bits".into(), serde_json::to_string(&NormBits::of(&self.norm.to_exact()))?),
            ("actor_opt_steps".into(), self.actor_opt.steps().to_string()),
            ("critic_opt_steps".into(), self.critic_opt.steps().to_string()),
            ("history".into(), serde_json::to_string(&self.history)?),
        ]);
        if let Some(vn) = &self.value_norm {
            m.insert("value_norm_bits".into(), serde_json::to_string(&NormBits::of(&vn.to_exact()))?);
        }
        Ok(m)
    }

    /// Restores a run from its checkpoint (the references must be the ones it trained on).
    pub fn resume(gpu: &Gpu, path: &Path, references: Vec<Arc<Reference>>, threads: usize) -> Result<Trainer> {
        let ck = Checkpoint::load(path)?;
        let mut config: TrainConfig = read_config(&ck).with_context(|| format!("checkpoint {}", path.display()))?;
        config.threads = threads;
        let mut t = Trainer::new(gpu, config, references)?;
        load_networks(&ck, &t.model).with_context(|| format!("checkpoint {} does not fit this policy", path.display()))?;
        for (prefix, opt, key) in [("opt.actor", &mut t.actor_opt, "actor_opt_steps"), ("opt.critic", &mut t.critic_opt, "critic_opt_steps")] {
            let shapes: Vec<Vec<usize>> = opt.state().1.iter().map(|(m, _)| m.shape().to_vec()).collect();
            let moments = shapes.iter().enumerate().map(|(i, s)| {
                Ok((ck.get(&format!("{prefix}.{i}.m"), s)?.to_gpu(gpu)?, ck.get(&format!("{prefix}.{i}.v"), s)?.to_gpu(gpu)?))
            }).collect::<Result<Vec<_>>>()?;
            opt.load_state(meta_parse(&ck, key)?, &moments)?;
        }
        t.norm = read_norm(&ck, t.env.obs_dim(), t.config.task.obs.clip)?;
        t.value_norm = read_value_norm(&ck, &t.config)?;
        if let Some(s) = t.env.start_sampler_mut() {
            let counts = ck.tensors.get(START_COUNTS).with_context(|| format!("checkpoint {} has no {START_COUNTS} although its config has hard_starts", path.display()))?;
            s.set_counts(&counts.data).with_context(|| format!("checkpoint {}: resume with the references the run trained on (the same --data and --refs)", path.display()))?;
        }
        t.iteration = meta_parse(&ck, "iteration")?;
        t.policy_steps = meta_parse(&ck, "policy_steps")?;
        t.seconds = meta_parse(&ck, "seconds")?;
        t.lr = meta_parse(&ck, "lr")?;
        t.history = serde_json::from_str(meta(&ck, "history")?).context("checkpoint history")?;
        Ok(t)
    }
}

/// A trained policy for inference: networks, normaliser and the config it was trained with.
pub struct TrainedPolicy {
    pub config: TrainConfig,
    pub model: ActorCritic,
    pub norm: RunningNorm,
    pub obs_dim: usize,
    pub iteration: u64,
    pub policy_steps: u64,
}

impl TrainedPolicy {
    /// Loads `RUN/policy.safetensors` (or a checkpoint file given directly), checking its format.
    pub fn load(gpu: &Gpu, path: &Path) -> Result<TrainedPolicy> {
        let file = if path.is_dir() { path.join(POLICY_FILE) } else { path.to_path_buf() };
        let ck = Checkpoint::load(&file).with_context(|| format!("loading the tracking policy (train one with `hoi-gpu train tracker --out {}`)", path.display()))?;
        let config = read_config(&ck).with_context(|| format!("checkpoint {}", file.display()))?;
        let obs_dim: usize = meta_parse(&ck, "obs_dim")?;
        let layout_dim = ObsLayout::new(&config.task).dim;
        ensure!(obs_dim == layout_dim, "checkpoint {} says its observations have {obs_dim} floats but its task config lays out {layout_dim}", file.display());
        let model = ActorCritic::new(gpu, &config.policy, input_width(obs_dim), ACTION_DIM, 0)?;
        load_networks(&ck, &model).with_context(|| format!("checkpoint {} does not fit the policy its config describes", file.display()))?;
        let norm = read_norm(&ck, obs_dim, config.task.obs.clip)?;
        Ok(TrainedPolicy { obs_dim, iteration: meta_parse(&ck, "iteration")?, policy_steps: meta_parse(&ck, "policy_steps")?, config, model, norm })
    }

    /// Checks that observations laid out by `task` are what this policy was trained on.
    pub fn check_task(&self, task: &TaskConfig) -> Result<()> {
        let layout = ObsLayout::new(task);
        if layout.dim != self.obs_dim || task.guided_contacts != self.config.task.guided_contacts {
            bail!(
                "the policy was trained on {}-float observations (guided contacts {:?}) but this task lays out {} floats (guided contacts {:?}): use the task config the policy was trained with (omit --task)",
                self.obs_dim, self.config.task.guided_contacts, layout.dim, task.guided_contacts
            );
        }
        Ok(())
    }
}

/// Copies the networks' tensors out of a checkpoint that also holds the normaliser and optimiser
/// state; every name and shape is checked before anything is copied.
fn load_networks(ck: &Checkpoint, model: &ActorCritic) -> Result<()> {
    let problems: Vec<String> = model.store.named().filter_map(|(n, t)| ck.get(n, t.shape()).err().map(|e| e.to_string())).collect();
    ensure!(problems.is_empty(), "{}", problems.join("; "));
    for (name, t) in model.store.named() {
        t.copy_from(&ck.get(name, t.shape())?.to_gpu(t.gpu())?)?;
    }
    Ok(())
}

fn meta<'a>(ck: &'a Checkpoint, key: &str) -> Result<&'a str> {
    ck.metadata.get(key).map(String::as_str).with_context(|| format!("checkpoint metadata has no `{key}`: not a tracker checkpoint?"))
}

fn meta_parse<T: std::str::FromStr>(ck: &Checkpoint, key: &str) -> Result<T> {
    let s = meta(ck, key)?;
    s.parse().ok().with_context(|| format!("checkpoint metadata `{key}` = {s:?} is not a valid number"))
}

fn read_config(ck: &Checkpoint) -> Result<TrainConfig> {
    let format = meta(ck, "format")?;
    ensure!(format == CHECKPOINT_FORMAT, "checkpoint format is {format:?}, expected {CHECKPOINT_FORMAT:?}");
    serde_json::from_str(meta(ck, "config")?).context("checkpoint config is not a valid tracker config")
}

/// The normaliser's f64 statistics as their bit patterns: JSON integers round-trip exactly, JSON
/// floats need not (serde_json parses them exactly only with its `float_roundtrip` feature).
#[derive(Serialize, Deserialize)]
struct NormBits {
    count: u64,
    mean: Vec<u64>,
    m2: Vec<u64>,
}

impl NormBits {
    fn of(s: &ExactNormState) -> NormBits {
        NormBits { count: s.count.to_bits(), mean: s.mean.iter().map(|v| v.to_bits()).collect(), m2: s.m2.iter().map(|v| v.to_bits()).collect() }
    }

    fn state(&self) -> ExactNormState {
        ExactNormState { count: f64::from_bits(self.count), mean: self.mean.iter().map(|&b| f64::from_bits(b)).collect(), m2: self.m2.iter().map(|&b| f64::from_bits(b)).collect() }
    }
}

/// The normaliser at full precision (the `norm_bits` metadata), else from the f32 tensors.
fn read_norm(ck: &Checkpoint, dim: usize, clip: f32) -> Result<RunningNorm> {
    if let Some(text) = ck.metadata.get("norm_bits") {
        let bits: NormBits = serde_json::from_str(text).context("checkpoint normaliser statistics")?;
        let exact = bits.state();
        ensure!(exact.mean.len() == dim, "checkpoint normaliser has {} dimensions, the observations {dim}", exact.mean.len());
        return RunningNorm::from_exact(&exact, clip).context("checkpoint observation normaliser");
    }
    let state = NormState { count: meta_parse(ck, "norm_count")?, mean: ck.get("norm.mean", &[dim])?.data.clone(), var: ck.get("norm.var", &[dim])?.data.clone() };
    RunningNorm::from_state(&state, clip).context("checkpoint observation normaliser")
}

/// The return statistics of a run with `normalize_value` (exact f64 bits), else none.
fn read_value_norm(ck: &Checkpoint, config: &TrainConfig) -> Result<Option<RunningNorm>> {
    if !config.normalize_value {
        return Ok(None);
    }
    let bits: NormBits = serde_json::from_str(meta(ck, "value_norm_bits")?).context("checkpoint return statistics")?;
    let exact = bits.state();
    ensure!(exact.mean.len() == 1, "checkpoint return statistics have {} dimensions, not 1", exact.mean.len());
    Ok(Some(RunningNorm::from_exact(&exact, f32::INFINITY).context("checkpoint return statistics")?))
}

/// (mean, sqrt(var + ε)) of the return statistics: a standardised value v is v·scale + mean.
fn value_shift_scale(vn: &RunningNorm) -> (f64, f64) {
    (vn.mean()[0] as f64, (vn.var()[0] as f64 + NORM_EPSILON).sqrt())
}

fn index_of(id: ParamId, model: &ActorCritic) -> usize {
    model.store.ids().position(|x| x == id).expect("the id comes from this store")
}

fn ensure_finite(what: &str, values: &[f32]) -> Result<()> {
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        bail!("the policy produced a non-finite {what} ({} at index {i}): training stopped; the last checkpoint is kept", values[i]);
    }
    Ok(())
}

/// (x − mean) / (std + 1e-8).
fn standardised(x: &[f32]) -> Vec<f32> {
    let n = x.len().max(1) as f64;
    let mean = x.iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
    let inv = 1.0 / (var.sqrt() + 1e-8);
    x.iter().map(|&v| ((v as f64 - mean) * inv) as f32).collect()
}

/// Fisher-Yates with the project's generator.
fn shuffle(v: &mut [usize], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        v.swap(i, rng.below(i + 1));
    }
}

/// A seed for stream `purpose` of iteration `k` (splitmix-style mixing).
fn mix(seed: u64, k: u64, purpose: u64) -> u64 {
    let mut z = seed ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ purpose.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The KL the learning rate adapts to after a minibatch whose epoch holds `epoch_kls` so far:
/// that minibatch's own (per-minibatch rule), or the epoch's mean once it is `epoch_done` (the
/// per-epoch rule; an early stop ends the epoch).
fn kl_to_adapt_on(per_epoch: bool, epoch_kls: &[f64], epoch_done: bool) -> Option<f64> {
    match (per_epoch, epoch_kls.last()) {
        (false, Some(&kl)) => Some(kl),
        (true, Some(_)) if epoch_done => Some(epoch_kls.iter().sum::<f64>() / epoch_kls.len() as f64),
        _ => None,
    }
}

/// `lr` ÷ 1.5 when `kl` is above twice the target, × 1.5 below half of it, within the bounds.
fn adapted_lr(lr: f32, kl: f64, c: &TrainConfig) -> f32 {
    let target = c.kl_target as f64;
    if target <= 0.0 || !kl.is_finite() {
        lr
    } else if kl > 2.0 * target {
        (lr / 1.5).max(c.lr_min)
    } else if kl < 0.5 * target {
        (lr * 1.5).min(c.lr_max)
    } else {
        lr
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::skeleton::Skeleton;
    use crate::sim::runs::standing_reference;

    /// The learning rate through one update of two epochs of two minibatches whose KLs are
    /// `kls` (target 0.01), under either rule.
    fn lr_through(per_epoch: bool, kls: [f64; 4]) -> f32 {
        let c = TrainConfig { lr: 1e-4, kl_target: 0.01, ..TrainConfig::default() };
        let mut lr = c.lr;
        for epoch in kls.chunks(2) {
            for k in 1..=epoch.len() {
                if let Some(kl) = kl_to_adapt_on(per_epoch, &epoch[..k], k == epoch.len()) {
                    lr = adapted_lr(lr, kl, &c);
                }
            }
        }
        lr
    }

    #[test]
    fn per_minibatch_rule_is_pinned_by_the_first_minibatch_and_per_epoch_rule_follows_the_mean() {
        // An update's first minibatch measures KL 0; the others move the policy ~3× the target.
        let kls = [0.0, 0.03, 0.025, 0.035];
        // Per minibatch: ×1.5, ÷1.5, ÷1.5, ÷1.5.
        assert!((lr_through(false, kls) - 1e-4 / 1.5 / 1.5).abs() < 1e-10);
        // Per epoch: means 0.015 (within [½, 2]× the target: kept) and 0.03 (÷1.5).
        assert!((lr_through(true, kls) - 1e-4 / 1.5).abs() < 1e-10);
        // Bounds hold and a zero target keeps the rate.
        let c = TrainConfig { lr_max: 1.2e-4, ..TrainConfig::default() };
        assert_eq!(adapted_lr(1e-4, 0.0, &c), 1.2e-4);
        assert_eq!(adapted_lr(1e-4, 1.0, &TrainConfig { kl_target: 0.0, ..TrainConfig::default() }), 1e-4);
        assert_eq!(kl_to_adapt_on(true, &[0.02], false), None);
    }

    /// 4 environments on standing references whose episodes the 3-step cap or the end of the
    /// reference cuts, never a termination rule; the 4-frame reference ends its episodes after 1
    /// to 3 steps, so the environments end episodes at different steps.
    fn trainer() -> Trainer {
        let mut task = TrainConfig::default().task;
        task.max_episode_steps = 3;
        let references = [400, 4].map(|frames| Arc::new(standing_reference(&Skeleton::neutral(), None, frames, &task)));
        let config = TrainConfig {
            policy: PolicyConfig { hidden: vec![16, 8], ..PolicyConfig::default() },
            envs: 4,
            threads: 1,
            horizon: 7,
            normalize_value: false,
            task,
            ..TrainConfig::default()
        };
        let gpu = Gpu::new().expect("an adapter (lavapipe on CI)");
        Trainer::new(&gpu, config, references.to_vec()).expect("trainer")
    }

    #[test]
    fn rollout_values_are_the_critic_of_the_rows_the_actor_saw() {
        let mut t = trainer();
        let r = t.rollout(&mut Rng::new(3), &mut EpisodeTally::default()).expect("rollout");
        let (n, steps) = (t.config.envs, t.config.horizon);
        assert_eq!(r.values.len(), (steps + 1) * n);
        let direct = t.model.values(&r.obs, steps * n).expect("values");
        crate::gpu::check_close("rollout values", &r.values[..steps * n], &direct, crate::gpu::Tolerance::new(1e-6, 1e-6)).expect("the values of the observed rows");
    }

    #[test]
    fn correlated_noise_carries_over_steps_of_an_episode_and_restarts_with_the_next() {
        let mut t = trainer();
        let alpha = 0.9f32;
        t.noise = ExplorationNoise::new(alpha, t.config.envs, ACTION_DIM).expect("noise");
        let mut rng = Rng::new(3);
        t.noise.restart_all(&mut rng);
        let r = t.rollout(&mut rng, &mut EpisodeTally::default()).expect("rollout");
        let (n, steps) = (t.config.envs, t.config.horizon);
        let mean = t.model.mean(&r.obs, steps * n).expect("means");
        let std: Vec<f64> = t.model.log_std_values().expect("log-std").iter().map(|&v| (v as f64).exp()).collect();
        let z = |row: usize, d: usize| (r.actions[row * ACTION_DIM + d] as f64 - mean[row * ACTION_DIM + d] as f64) / std[d];
        // Correlation of (z_t, z_t+1) pairs of the same environment, within an episode or across
        // an episode's end.
        let (mut within, mut across) = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0));
        for step in 0..steps - 1 {
            for e in 0..n {
                let (row, next) = (step * n + e, (step + 1) * n + e);
                let sums = if r.dones[row] > 0.5 { &mut across } else { &mut within };
                for d in 0..ACTION_DIM {
                    let (a, b) = (z(row, d), z(next, d));
                    *sums = (sums.0 + a * b, sums.1 + a * a, sums.2 + b * b);
                }
            }
        }
        let corr = |s: (f64, f64, f64)| s.0 / (s.1 * s.2).sqrt();
        assert!((corr(within) - alpha as f64).abs() < 0.06, "within episodes: correlation {}", corr(within));
        assert!(corr(across).abs() < 0.1, "across an episode's end: correlation {}", corr(across));
        let var = (0..steps * n).flat_map(|row| (0..ACTION_DIM).map(move |d| (row, d))).map(|(row, d)| z(row, d).powi(2)).sum::<f64>() / (steps * n * ACTION_DIM) as f64;
        assert!((var - 1.0).abs() < 0.1, "deviations in units of σ have variance {var}");
    }

    #[test]
    fn only_episodes_cut_by_the_step_cap_or_the_reference_end_get_gamma_times_the_final_value() {
        let mut t = trainer();
        // A critic whose last layer is only its bias values every state at 100.
        let last = t.model.critic_params();
        let (w, b) = (last[last.len() - 2], last[last.len() - 1]);
        t.model.store.get(w).fill_zero();
        t.model.store.set(t.model.store.name(b), &[100.0]).expect("bias");
        let r = t.rollout(&mut Rng::new(3), &mut EpisodeTally::default()).expect("rollout");
        assert!(r.values.iter().all(|&v| v == 100.0), "{:?}", r.values);
        let gamma = t.config.gamma;
        let mut cut = 0;
        for (i, (&reward, &done)) in r.rewards.iter().zip(&r.dones).enumerate() {
            let own = if done > 0.5 { reward - gamma * 100.0 } else { reward };
            cut += usize::from(done > 0.5);
            assert!((0.0..=1.5).contains(&own), "sample {i}: reward {reward}, done {done}");
        }
        assert!(cut >= 2 * t.config.envs, "every environment ends at least 2 episodes in 7 steps ({cut} ended)");
        let per_step: Vec<usize> = r.dones.chunks(t.config.envs).map(|d| d.iter().filter(|&&x| x > 0.5).count()).collect();
        assert!(per_step.iter().any(|&k| 0 < k && k < t.config.envs), "some steps end only some episodes: {per_step:?}");
    }
}
