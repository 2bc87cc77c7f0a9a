//! File formats of `hoi-gpu parity ppo-loss` and `parity gae` (see benches/peers for the
//! PyTorch side).
//!
//! ppo-loss input: `obs` [N, O], `actions` [N, A], `old_logp`, `advantages`, `returns` [N],
//! `actor.{0,2,4}.weight/bias`, `critic.{0,2,4}.weight/bias` (nn.Linear layout, SiLU between
//! layers), `log_std` [A]; metadata `clip`, `value_coef`, `entropy_coef`. Output: `loss`,
//! `policy_loss`, `value_loss`, `entropy` [1] and `grad.<name>` for every network tensor.
//! gae input: `rewards` [T, N], `values` [T + 1, N], `dones` [T, N]; metadata `gamma`, `lambda`.
//! Output: `advantages`, `returns` [T, N].

use super::gae::gae;
use super::loss::{loss_gradients, ppo_loss, HostBatch, LossCoefs};
use super::policy::{ActorCritic, PolicyConfig};
use crate::gpu::{Checkpoint, Gpu, HostTensor};
use crate::nn::params::Graph;
use crate::nn::parity::read_f32;
use anyhow::{ensure, Context, Result};
use std::path::Path;

/// A parity input file: its tensors and metadata.
struct ParityFile {
    file: Checkpoint,
}

impl ParityFile {
    fn read(path: &Path) -> Result<ParityFile> {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read parity input {}", path.display()))?;
        Ok(ParityFile { file: Checkpoint::from_bytes(&bytes, &path.display().to_string())? })
    }

    fn tensor(&self, name: &str) -> Result<HostTensor> {
        read_f32(&self.file, name)
    }

    /// Metadata `key` as a number.
    fn number(&self, key: &str) -> Result<f32> {
        let text = self.file.metadata.get(key).with_context(|| format!("metadata `{key}` is missing"))?;
        let v: f32 = text.trim().parse().with_context(|| format!("metadata `{key}` = {text:?} is not a number"))?;
        ensure!(v.is_finite(), "metadata `{key}` = {v} must be finite");
        Ok(v)
    }
}

/// Runs the PPO loss of a parity input on the GPU; outputs in the order of the module doc.
pub fn run_ppo_loss(gpu: &Gpu, path: &Path) -> Result<Vec<(String, HostTensor)>> {
    let t = ParityFile::read(path)?;
    let coefs = LossCoefs { clip: t.number("clip")?, value_coef: t.number("value_coef")?, entropy_coef: t.number("entropy_coef")?, bound_coef: 0.0 };
    let batch = HostBatch { obs: t.tensor("obs")?, actions: t.tensor("actions")?, old_logp: t.tensor("old_logp")?, advantages: t.tensor("advantages")?, returns: t.tensor("returns")? };
    ensure!(batch.obs.shape.len() == 2 && batch.actions.shape.len() == 2, "`obs` must be [N, O] and `actions` [N, A]; got {:?} and {:?}", batch.obs.shape, batch.actions.shape);
    let (o, a) = (batch.obs.shape[1], batch.actions.shape[1]);
    let h1 = t.tensor("actor.0.weight")?.shape.first().copied().context("`actor.0.weight` is empty")?;
    let h2 = t.tensor("actor.2.weight")?.shape.first().copied().context("`actor.2.weight` is empty")?;
    let model = ActorCritic::new(gpu, &PolicyConfig { hidden: vec![h1, h2], init_log_std: 0.0, learn_log_std: true, ..PolicyConfig::default() }, o, a, 0)?;
    let names: Vec<String> = model.store.named().map(|(n, _)| n.to_string()).collect();
    for name in &names {
        let w = t.tensor(name)?;
        let want = model.store.get(model.store.find(name).context("own parameter")?).shape().to_vec();
        ensure!(w.shape == want, "tensor `{name}` has shape {:?} but {want:?} is expected (O = {o}, A = {a}, H1 = {h1}, H2 = {h2})", w.shape);
        model.store.set(name, &w.data)?;
    }
    let gb = batch.to_gpu(gpu)?;
    let mut g = Graph::training(&model.store);
    let vars = ppo_loss(&mut g, &model, &gb, &coefs)?;
    let v = vars.read()?;
    let grads = loss_gradients(&model, &g.backward(&vars.loss)?)?;
    let mut out: Vec<(String, HostTensor)> = [("loss", v.loss), ("policy_loss", v.policy), ("value_loss", v.value), ("entropy", v.entropy)]
        .into_iter()
        .map(|(n, x)| Ok((n.to_string(), HostTensor::new(&[1], vec![x as f32])?)))
        .collect::<Result<_>>()?;
    for (name, grad) in names.iter().zip(&grads) {
        out.push((format!("grad.{name}"), HostTensor::from_gpu(grad)?));
    }
    Ok(out)
}

/// Runs GAE on a parity input; returns `advantages` and `returns`.
pub fn run_gae(path: &Path) -> Result<Vec<(String, HostTensor)>> {
    let t = ParityFile::read(path)?;
    let (rewards, values, dones) = (t.tensor("rewards")?, t.tensor("values")?, t.tensor("dones")?);
    ensure!(rewards.shape.len() == 2, "`rewards` must be [T, N], got {:?}", rewards.shape);
    let (steps, envs) = (rewards.shape[0], rewards.shape[1]);
    ensure!(dones.shape == rewards.shape, "`dones` has shape {:?}, `rewards` {:?}", dones.shape, rewards.shape);
    ensure!(values.shape == [steps + 1, envs], "`values` has shape {:?}; [T + 1, N] = [{}, {envs}] is expected", values.shape, steps + 1);
    let r = gae(&rewards.data, &values.data, &dones.data, envs, t.number("gamma")?, t.number("lambda")?)?;
    Ok(vec![("advantages".into(), HostTensor::new(&[steps, envs], r.advantages)?), ("returns".into(), HostTensor::new(&[steps, envs], r.returns)?)])
}
