//! PPO pieces against independent references: GAE against the direct discounted sum of TD errors,
//! the PPO loss against its f64 CPU reference and its gradients against finite differences;
//! training: resume equals an uninterrupted run (also with failure-weighted starts), and a tiny policy improves its return.

use hoi_gpu::gpu::{Gpu, HostTensor};
use hoi_gpu::motion::skeleton::Skeleton;
use hoi_gpu::nn::params::Graph;
use hoi_gpu::rl::gae::gae;
use hoi_gpu::rl::loss::{loss_gradients, ppo_loss, ppo_loss_cpu, HostBatch, LossCoefs};
use hoi_gpu::rl::policy::{gaussian_log_prob, ActorCritic, PolicyConfig};
use hoi_gpu::rl::train::{TrainConfig, Trainer};
use hoi_gpu::rng::Rng;
use hoi_gpu::sim::runs::standing_reference;
use hoi_gpu::sim::start_sampler::HardStartConfig;
use std::collections::BTreeMap;
use std::sync::Arc;

fn gpu() -> &'static Gpu {
    static GPU: std::sync::OnceLock<Gpu> = std::sync::OnceLock::new();
    GPU.get_or_init(|| Gpu::new().expect("a GPU adapter (lavapipe in CI)"))
}

/// A_t = Σ_k (γλ)^k δ_{t+k}, summed until (and including) the first step whose `done` is set.
fn gae_by_direct_sum(r: &[f32], v: &[f32], d: &[f32], n: usize, gamma: f64, lambda: f64) -> Vec<f64> {
    let steps = r.len() / n;
    let delta = |t: usize, e: usize| r[t * n + e] as f64 + gamma * (1.0 - d[t * n + e] as f64) * v[(t + 1) * n + e] as f64 - v[t * n + e] as f64;
    let mut out = vec![0.0; r.len()];
    for e in 0..n {
        for t in 0..steps {
            let (mut sum, mut w) = (0.0, 1.0);
            for k in t..steps {
                sum += w * delta(k, e);
                if d[k * n + e] > 0.5 {
                    break;
                }
                w *= gamma * lambda;
            }
            out[t * n + e] = sum;
        }
    }
    out
}

#[test]
fn gae_equals_the_direct_sum_of_discounted_td_errors() {
    let mut rng = Rng::new(3);
    let (steps, n) = (9, 4);
    let r: Vec<f32> = (0..steps * n).map(|_| rng.range(-1.0, 2.0)).collect();
    let v: Vec<f32> = (0..(steps + 1) * n).map(|_| rng.range(-3.0, 3.0)).collect();
    let d: Vec<f32> = (0..steps * n).map(|_| if rng.unit() < 0.2 { 1.0 } else { 0.0 }).collect();
    let got = gae(&r, &v, &d, n, 0.97, 0.9).expect("gae");
    let want = gae_by_direct_sum(&r, &v, &d, n, 0.97, 0.9);
    for i in 0..r.len() {
        assert!((got.advantages[i] as f64 - want[i]).abs() < 1e-5, "advantage {i}: {} vs {}", got.advantages[i], want[i]);
        assert!((got.returns[i] - (got.advantages[i] + v[i])).abs() < 1e-6);
    }
}

#[test]
fn gae_golden_values_and_shape_errors() {
    // One env, two steps, no done: δ1 = 1 + 0.5·4 − 3 = 0; δ0 = 2 + 0.5·3 − 1 = 2.5;
    // A1 = 0, A0 = 2.5 + 0.5·0.8·0 = 2.5. With done after step 0: δ0 = 2 − 1 = 1, A0 = 1.
    let g = gae(&[2.0, 1.0], &[1.0, 3.0, 4.0], &[0.0, 0.0], 1, 0.5, 0.8).expect("gae");
    assert_eq!(g.advantages, vec![2.5, 0.0]);
    assert_eq!(g.returns, vec![3.5, 3.0]);
    let g = gae(&[2.0, 1.0], &[1.0, 3.0, 4.0], &[1.0, 0.0], 1, 0.5, 0.8).expect("gae");
    assert_eq!(g.advantages, vec![1.0, 0.0]);
    assert!(gae(&[1.0; 4], &[0.0; 4], &[0.0; 4], 2, 0.9, 0.9).is_err(), "values must have T + 1 rows");
}

/// A tiny actor-critic with its weights as host tensors, a batch whose ratios fall inside and
/// outside the clip range, and advantages of both signs.
fn tiny_problem() -> (ActorCritic, BTreeMap<String, HostTensor>, HostBatch) {
    let (n, o, a) = (12, 5, 3);
    let cfg = PolicyConfig { hidden: vec![6, 4], init_log_std: -0.3, learn_log_std: true, ..PolicyConfig::default() };
    let model = ActorCritic::new(gpu(), &cfg, o, a, 11).expect("model");
    model.store.set("log_std", &[-0.5, 0.3, 0.1]).expect("log_std");
    model.store.set("actor.4.bias", &[1.3, -1.4, 0.2]).expect("bias beyond the action bounds");
    let mut rng = Rng::new(5);
    let obs: Vec<f32> = (0..n * o).map(|_| rng.range(-1.5, 1.5)).collect();
    let mean = model.mean(&obs, n).expect("forward");
    let log_std = model.log_std_values().expect("log_std");
    let actions: Vec<f32> = mean.iter().map(|m| m + rng.range(-1.0, 1.0)).collect();
    let offsets = [0.05, -0.05, 0.6, -0.6];
    let old_logp: Vec<f32> = (0..n).map(|i| gaussian_log_prob(&actions[i * a..(i + 1) * a], &mean[i * a..(i + 1) * a], &log_std) - offsets[i % 4]).collect();
    let advantages: Vec<f32> = (0..n).map(|i| if (i / 4) % 2 == 0 { 1.0 + 0.1 * i as f32 } else { -0.7 - 0.05 * i as f32 }).collect();
    let returns: Vec<f32> = (0..n).map(|_| rng.range(-2.0, 2.0)).collect();
    let batch = HostBatch {
        obs: HostTensor::new(&[n, o], obs).unwrap(),
        actions: HostTensor::new(&[n, a], actions).unwrap(),
        old_logp: HostTensor::new(&[n], old_logp).unwrap(),
        advantages: HostTensor::new(&[n], advantages).unwrap(),
        returns: HostTensor::new(&[n], returns).unwrap(),
    };
    let weights = model.store.named().map(|(name, t)| (name.to_string(), HostTensor::from_gpu(t).unwrap())).collect();
    (model, weights, batch)
}

const COEFS: LossCoefs = LossCoefs { clip: 0.2, value_coef: 0.7, entropy_coef: 0.03, bound_coef: 2.0 };

#[test]
fn ppo_loss_terms_match_the_cpu_reference() {
    let (model, weights, batch) = tiny_problem();
    let mut g = Graph::training(&model.store);
    let got = ppo_loss(&mut g, &model, &batch.to_gpu(gpu()).unwrap(), &COEFS).unwrap().read().unwrap();
    let want = ppo_loss_cpu(&weights, &batch, &COEFS).unwrap();
    for (name, x, y) in [("loss", got.loss, want.loss), ("policy", got.policy, want.policy), ("value", got.value, want.value), ("entropy", got.entropy, want.entropy), ("bound", got.bound, want.bound), ("approx_kl", got.approx_kl, want.approx_kl)] {
        assert!((x - y).abs() <= 1e-4 * (1.0 + y.abs()), "{name}: GPU {x} vs CPU {y}");
    }
    assert!(want.bound > 0.01, "the bound term is exercised");
    assert!((got.clip_fraction - want.clip_fraction).abs() < 1e-6 && (want.clip_fraction - 0.5).abs() < 1e-9, "half the ratios are clipped: {} / {}", got.clip_fraction, want.clip_fraction);
}

#[test]
fn ppo_loss_gradients_match_finite_differences_of_the_cpu_reference() {
    let (model, weights, batch) = tiny_problem();
    let mut g = Graph::training(&model.store);
    let vars = ppo_loss(&mut g, &model, &batch.to_gpu(gpu()).unwrap(), &COEFS).unwrap();
    let grads = loss_gradients(&model, &g.backward(&vars.loss).unwrap()).unwrap();
    let eps = 1e-3f32;
    let mut checked = 0;
    for ((name, _), grad) in model.store.named().zip(&grads) {
        let got = grad.to_vec().unwrap();
        for (i, &gi) in got.iter().enumerate() {
            let mut w = weights.clone();
            let base = w[name].data[i];
            w.get_mut(name).unwrap().data[i] = base + eps;
            let up = ppo_loss_cpu(&w, &batch, &COEFS).unwrap().loss;
            w.get_mut(name).unwrap().data[i] = base - eps;
            let down = ppo_loss_cpu(&w, &batch, &COEFS).unwrap().loss;
            let fd = (up - down) / (2.0 * eps as f64);
            assert!((gi as f64 - fd).abs() <= 2e-3 + 2e-2 * fd.abs(), "d loss / d {name}[{i}]: GPU {gi} vs finite difference {fd}");
            checked += 1;
        }
    }
    assert!(checked > 150, "every parameter checked ({checked})");
}

/// Training on a standing reference with a small box in front (episodes end at 60 frames).
/// The strict 0.25 m training rule and a learned log-std from −2.3 (not the defaults) keep the
/// starting episodes short and the exploration wide enough to see improvement in 24 iterations.
fn tiny_config() -> (TrainConfig, Vec<Arc<hoi_gpu::sim::vec_env::Reference>>) {
    let mut task = TrainConfig::default().task;
    task.termination.train_body_dist_m = 0.25;
    let box_ = hoi_gpu::geometry::objects::object("smallbox").unwrap();
    let reference = Arc::new(standing_reference(&Skeleton::neutral(), Some(&box_), 60, &task));
    let config = TrainConfig {
        policy: PolicyConfig { hidden: vec![32, 32], init_log_std: -2.3, learn_log_std: true, ..PolicyConfig::default() },
        envs: 6,
        threads: 2,
        horizon: 16,
        epochs: 2,
        minibatch: 48,
        lr: 1e-3,
        checkpoint_every: 2,
        seed: 4,
        task,
        ..TrainConfig::default()
    };
    (config, vec![reference])
}

fn params(t: &Trainer) -> Vec<Vec<f32>> {
    t.model.store.tensors().iter().map(|x| x.to_vec().unwrap()).collect()
}

#[test]
fn resume_from_a_checkpoint_equals_an_uninterrupted_run() {
    let (config, refs) = tiny_config();
    resume_equals_uninterrupted(config, refs);
}

#[test]
fn resume_with_failure_weighted_starts_equals_an_uninterrupted_run() {
    let (mut config, refs) = tiny_config();
    config.hard_starts = Some(HardStartConfig { bin_frames: 10, fail_steps: 8, floor: 0.1, decay: 0.9 });
    let straight = resume_equals_uninterrupted(config, refs);
    let counts = straight.start_sampler().expect("hard starts are on").counts();
    assert!(counts.iter().any(|&c| c > 0.0), "episodes were counted: {counts:?}");
}

#[test]
fn resume_with_shared_worlds_equals_an_uninterrupted_run() {
    let (mut config, refs) = tiny_config();
    config.envs_per_world = 3;
    resume_equals_uninterrupted(config, refs);
}

/// Trains 4 iterations straight and 2 + save + resume + 2, and checks both end the same; returns
/// the uninterrupted trainer.
fn resume_equals_uninterrupted(config: TrainConfig, refs: Vec<Arc<hoi_gpu::sim::vec_env::Reference>>) -> Trainer {
    let mut straight = Trainer::new(gpu(), config.clone(), refs.clone()).unwrap();
    for _ in 0..4 {
        straight.iterate().unwrap();
    }
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("tracker.safetensors");
    let mut first = Trainer::new(gpu(), config.clone(), refs.clone()).unwrap();
    for _ in 0..2 {
        first.iterate().unwrap();
    }
    first.save(&path, true).unwrap();
    let pf = params(&first);
    let nf = first.norm.to_exact();
    let vf = first.value_norm.as_ref().expect("value normalisation is on by default").to_exact();
    assert_eq!(vf.count, (2 * config.batch()) as f64, "every return of both iterations is in the statistics");
    assert!(vf.mean[0] > 0.0 && vf.m2[0] > 0.0, "positive rewards give positive, varying returns: {vf:?}");
    drop(first);
    let mut resumed = Trainer::resume(gpu(), &path, refs, config.threads).unwrap();
    assert!(pf == params(&resumed), "the networks load exactly");
    assert!(nf == resumed.norm.to_exact(), "the normaliser's f64 statistics load exactly");
    assert!(Some(vf) == resumed.value_norm.as_ref().map(|v| v.to_exact()), "the return statistics load exactly");
    assert_eq!(resumed.iteration, 2);
    for _ in 0..2 {
        resumed.iterate().unwrap();
    }
    let (a, b) = (params(&straight), params(&resumed));
    assert!(a.iter().flatten().zip(b.iter().flatten()).all(|(x, y)| x.to_bits() == y.to_bits()), "resumed parameters differ from the uninterrupted run");
    assert_eq!(straight.norm.to_state(), resumed.norm.to_state());
    assert_eq!(straight.value_norm.as_ref().unwrap().to_exact(), resumed.value_norm.as_ref().unwrap().to_exact());
    assert_eq!(straight.history.last().unwrap().mean_reward, resumed.history.last().unwrap().mean_reward);
    assert_eq!(straight.start_sampler().map(|s| s.counts()), resumed.start_sampler().map(|s| s.counts()));
    straight
}

#[test]
fn a_tiny_policy_improves_its_return() {
    // Start badly: every PD target offset by 0.075 rad and noisy actions; PPO must learn to
    // undo both: over 24 iterations the episodes (first vs last three iterations) must get
    // 1.5× longer and earn more per step.
    let (config, refs) = tiny_config();
    let mut t = Trainer::new(gpu(), config, refs).unwrap();
    let bias = t.model.store.find("actor.4.bias").unwrap();
    let n = t.model.store.get(bias).numel();
    t.model.store.set("actor.4.bias", &vec![0.15; n]).unwrap();
    let stats: Vec<_> = (0..24).map(|_| t.iterate().unwrap()).collect();
    let avg = |f: fn(&hoi_gpu::rl::train::IterationStats) -> f64, r: std::ops::Range<usize>| stats[r.clone()].iter().map(f).sum::<f64>() / r.len() as f64;
    let (len0, len1) = (avg(|s| s.episode_length, 0..3), avg(|s| s.episode_length, 21..24));
    let (rew0, rew1) = (avg(|s| s.mean_reward, 0..3), avg(|s| s.mean_reward, 21..24));
    let curve: Vec<(f64, f64)> = stats.iter().map(|s| (s.mean_reward, s.episode_length)).collect();
    assert!(len1 > 1.5 * len0 && rew1 > rew0, "episodes did not get longer and better: length {len0:.2} -> {len1:.2}, reward per step {rew0:.4} -> {rew1:.4} ({curve:?})");
}



#[test]
fn a_non_finite_action_stops_training_with_a_clear_error() {
    let (config, refs) = tiny_config();
    let mut t = Trainer::new(gpu(), config, refs).unwrap();
    let n = t.model.store.get(t.model.store.find("actor.4.bias").unwrap()).numel();
    t.model.store.set("actor.4.bias", &vec![f32::NAN; n]).unwrap();
    let err = format!("{:#}", t.iterate().expect_err("NaN actions must stop the run"));
    assert!(err.contains("non-finite action mean") && err.contains("last checkpoint is kept"), "{err}");
    assert_eq!(t.iteration, 0, "the failed iteration is not counted");
}
