//! The actor-critic on the GPU engine: two MLPs with SiLU between layers and linear outputs
//! (`actor.0`, `actor.2`, ... as a PyTorch `nn.Sequential` of Linear/SiLU names them), and a
//! Gaussian policy N(mean(obs), exp(log_std)²) with one state-independent log-std per action.

use crate::gpu::ops::elementwise::Unary;
use crate::gpu::{Gpu, Tensor, Var};
use crate::nn::init::Init;
use crate::nn::linear::Linear;
use crate::nn::params::{Builder, Graph, ParamId, ParamStore};
use anyhow::{ensure, Context, Result};
use serde::{Deserialize, Serialize};

/// ln(2π) / 2: the constant of a unit Gaussian's log-density.
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// Network sizes and the action noise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyConfig {
    /// Hidden widths of both MLPs. Default [256, 128]: what 2 CPU cores can train at useful
    /// speed (the 1,126-float observation makes the first layer most of the cost); PHC uses
    /// [1024, 512] (`PolicyConfig::phc()`).
    pub hidden: Vec<usize>,
    /// Initial log standard deviation of every action, in action units (PHC: −2.9, fixed; ours
    /// −3.0 with a 0.5 rad action scale: 0.025 rad of PD-target noise per axis). Why so low:
    /// under the training rules, zero actions with 0.05 action units of noise end their
    /// episodes after 18 policy steps instead of 30, with 0.1 (the earlier −2.3) after 10, so
    /// the noise, not the policy, decided what the rollouts saw (measured on gait 2 data).
    pub init_log_std: f32,
    /// Whether PPO updates the log-std (PHC: fixed, as ours; learned, it stayed near −2.3 with
    /// no entropy bonus).
    pub learn_log_std: bool,
    /// Correlation α of successive exploration noise draws (`rl::noise`; 0 = white noise, the
    /// default, which tracked more test frames than 0.95; configs written before it existed
    /// read 0).
    #[serde(default)]
    pub noise_correlation: f32,
}

impl Default for PolicyConfig {
    fn default() -> Self {
        PolicyConfig { hidden: vec![256, 128], init_log_std: -3.0, learn_log_std: false, noise_correlation: 0.0 }
    }
}

impl PolicyConfig {
    /// PHC's network size: [1024, 512].
    pub fn phc() -> PolicyConfig {
        PolicyConfig { hidden: vec![1024, 512], ..PolicyConfig::default() }
    }

    pub fn validate(&self) -> Result<()> {
        ensure!(!self.hidden.is_empty() && self.hidden.iter().all(|&h| h > 0), "policy hidden widths {:?} must be a non-empty list of positive sizes", self.hidden);
        ensure!(self.init_log_std.is_finite() && (-10.0..=2.0).contains(&self.init_log_std), "init_log_std {} must lie in [-10, 2]", self.init_log_std);
        super::noise::validate_correlation(self.noise_correlation)?;
        Ok(())
    }
}

/// Actor and critic parameters in one store (names as in the parity file format).
pub struct ActorCritic {
    pub store: ParamStore,
    pub config: PolicyConfig,
    pub obs_dim: usize,
    pub act_dim: usize,
    actor: Vec<Linear>,
    critic: Vec<Linear>,
    pub log_std: ParamId,
}

/// Outputs of one batched forward pass.
pub struct Heads {
    /// [N, A]
    pub mean: Var,
    /// [N]
    pub value: Var,
}

impl ActorCritic {
    /// Xavier-initialised MLPs with zero biases, except the actor's output weights, which start
    /// at zero so the first actions are exactly the reference (normalised observations of a
    /// fresh normaliser can be ±clip noise); log-std at `config.init_log_std`.
    pub fn new(gpu: &Gpu, config: &PolicyConfig, obs_dim: usize, act_dim: usize, seed: u64) -> Result<ActorCritic> {
        config.validate()?;
        ensure!(obs_dim > 0 && act_dim > 0, "observation ({obs_dim}) and action ({act_dim}) sizes must be positive");
        let mut b = Builder::new(gpu, seed);
        let actor = mlp(&mut b, "actor", obs_dim, &config.hidden, act_dim)?;
        let critic = mlp(&mut b, "critic", obs_dim, &config.hidden, 1)?;
        let log_std = b.param("log_std", &[act_dim], Init::Zeros)?;
        let store = b.store;
        store.set("log_std", &vec![config.init_log_std; act_dim])?;
        let last = actor.last().context("actor has layers")?;
        store.get(last.weight).fill_zero();
        Ok(ActorCritic { store, config: config.clone(), obs_dim, act_dim, actor, critic, log_std })
    }

    /// Parameters the actor's optimiser updates (with the log-std when it is learned).
    pub fn actor_params(&self) -> Vec<ParamId> {
        let mut ids = layer_params(&self.actor);
        if self.config.learn_log_std {
            ids.push(self.log_std);
        }
        ids
    }

    pub fn critic_params(&self) -> Vec<ParamId> {
        layer_params(&self.critic)
    }

    /// Biases and the log-std take no weight decay.
    pub fn decays(&self, id: ParamId) -> bool {
        self.store.name(id).ends_with(".weight")
    }

    /// mean [N, A] and value [N] of normalised observations [N, O].
    pub fn forward(&self, g: &mut Graph, obs: &Var) -> Result<Heads> {
        ensure!(obs.shape().len() == 2 && obs.shape()[1] == self.obs_dim, "policy expects observations [N, {}], got {:?}", self.obs_dim, obs.shape());
        let n = obs.shape()[0];
        let mean = run_mlp(g, &self.actor, obs)?;
        let value = run_mlp(g, &self.critic, obs)?;
        let value = g.tape.reshape(&value, &[n])?;
        Ok(Heads { mean, value })
    }

    /// Action means [n × A] of `n` normalised observation rows, read back (the actor alone: what
    /// acting needs every policy step).
    pub fn mean(&self, obs: &[f32], n: usize) -> Result<Vec<f32>> {
        self.run_head(&self.actor, obs, n)
    }

    /// Values [n] of `n` normalised observation rows, read back (the critic alone: PPO evaluates
    /// a whole rollout's rows in one batch after it).
    pub fn values(&self, obs: &[f32], n: usize) -> Result<Vec<f32>> {
        self.run_head(&self.critic, obs, n)
    }

    fn run_head(&self, layers: &[Linear], obs: &[f32], n: usize) -> Result<Vec<f32>> {
        let gpu = self.store.get(self.log_std).gpu();
        let x = Tensor::from_slice(gpu, &[n, self.obs_dim], obs)?;
        let mut g = Graph::inference(&self.store);
        let xv = g.constant(&x);
        run_mlp(&mut g, layers, &xv)?.value().to_vec()
    }

    /// The log-std values (host copy).
    pub fn log_std_values(&self) -> Result<Vec<f32>> {
        self.store.get(self.log_std).to_vec()
    }
}

fn mlp(b: &mut Builder, name: &str, input: usize, hidden: &[usize], output: usize) -> Result<Vec<Linear>> {
    let widths: Vec<usize> = std::iter::once(input).chain(hidden.iter().copied()).chain(std::iter::once(output)).collect();
    widths.windows(2).enumerate().map(|(k, w)| Linear::new(b, &format!("{name}.{}", 2 * k), w[0], w[1], true, Init::XavierUniform)).collect()
}

fn run_mlp(g: &mut Graph, layers: &[Linear], x: &Var) -> Result<Var> {
    let mut h = x.clone();
    for (k, layer) in layers.iter().enumerate() {
        h = layer.forward(g, &h)?;
        if k + 1 < layers.len() {
            h = g.tape.unary(&h, Unary::Silu)?;
        }
    }
    Ok(h)
}

fn layer_params(layers: &[Linear]) -> Vec<ParamId> {
    layers.iter().flat_map(|l| std::iter::once(l.weight).chain(l.bias)).collect()
}

/// Network input width for `obs_dim`-float observations: padded with zeros to a multiple of 4 so
/// the first layer (and its weight gradient) runs on the vec4 matmul kernel, not the scalar one
/// (1,126 → 1,128 for the default task; the padding columns are always zero).
pub fn input_width(obs_dim: usize) -> usize {
    obs_dim.next_multiple_of(4)
}

/// Normalised observation rows, zero-padded to [`input_width`] floats each.
pub fn network_input(norm: &crate::sim::obs::RunningNorm, rows: &[f32]) -> Result<Vec<f32>> {
    let dim = norm.dim();
    let mut x = rows.to_vec();
    norm.normalize(&mut x)?;
    let width = input_width(dim);
    if width == dim {
        return Ok(x);
    }
    let mut out = Vec::with_capacity(x.len() / dim * width);
    for row in x.chunks_exact(dim) {
        out.extend_from_slice(row);
        out.resize(out.len() + width - dim, 0.0);
    }
    Ok(out)
}

/// log N(action; mean, exp(log_std)²) summed over the action dimensions (f64 inside).
pub fn gaussian_log_prob(action: &[f32], mean: &[f32], log_std: &[f32]) -> f32 {
    let mut s = 0.0f64;
    for ((&a, &m), &ls) in action.iter().zip(mean).zip(log_std) {
        let z = (a as f64 - m as f64) * (-(ls as f64)).exp();
        s += -0.5 * z * z - ls as f64 - HALF_LN_2PI;
    }
    s as f32
}
