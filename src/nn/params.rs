//! Named parameters and the per-step binding of parameters to a tape.
//!
//! Layers hold [`ParamId`]s into one [`ParamStore`], so a model's parameters have stable names
//! (`blocks.0.qkv.weight`, ...) for checkpoints, parity files and the optimiser, and one place to
//! iterate them. A [`Graph`] binds each parameter to the tape at most once per forward pass, so a
//! parameter used twice gets the sum of its gradients.

use super::init::{init_tensor, Init};
use crate::rng::Rng;
use crate::gpu::{Gpu, Grads, Tape, Tensor, Var};
use anyhow::{bail, Context, Result};

/// Index of a parameter in its [`ParamStore`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ParamId(usize);

/// The parameters of a model, in creation order, each with a unique name.
#[derive(Clone, Default)]
pub struct ParamStore {
    names: Vec<String>,
    tensors: Vec<Tensor>,
}

impl ParamStore {
    pub fn new() -> ParamStore {
        ParamStore::default()
    }

    /// Adds a parameter; names must be unique.
    pub fn add(&mut self, name: &str, value: Tensor) -> Result<ParamId> {
        if self.names.iter().any(|n| n == name) {
            bail!("parameter {name:?} is defined twice");
        }
        self.names.push(name.to_string());
        self.tensors.push(value);
        Ok(ParamId(self.tensors.len() - 1))
    }

    pub fn get(&self, id: ParamId) -> &Tensor {
        &self.tensors[id.0]
    }

    pub fn name(&self, id: ParamId) -> &str {
        &self.names[id.0]
    }

    /// The parameter called `name`, if any.
    pub fn find(&self, name: &str) -> Option<ParamId> {
        self.names.iter().position(|n| n == name).map(ParamId)
    }

    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }

    /// Every parameter id, in creation order.
    pub fn ids(&self) -> impl Iterator<Item = ParamId> {
        (0..self.tensors.len()).map(ParamId)
    }

    /// (name, tensor) pairs in creation order.
    pub fn named(&self) -> impl Iterator<Item = (&str, &Tensor)> {
        self.names.iter().map(String::as_str).zip(&self.tensors)
    }

    /// The tensors in creation order (what the optimiser updates in place).
    pub fn tensors(&self) -> &[Tensor] {
        &self.tensors
    }

    /// Total number of scalars.
    pub fn numel(&self) -> usize {
        self.tensors.iter().map(Tensor::numel).sum()
    }

    /// Overwrites the parameter called `name` with `data` (row-major, same shape).
    pub fn set(&self, name: &str, data: &[f32]) -> Result<()> {
        let id = self.find(name).with_context(|| format!("the model has no parameter {name:?}"))?;
        let target = self.get(id);
        let upload = Tensor::from_slice(target.gpu(), target.shape(), data).with_context(|| format!("parameter {name:?}"))?;
        target.copy_from(&upload)
    }
}

/// One forward pass: the tape plus the variables of the parameters bound so far.
pub struct Graph<'a> {
    pub tape: Tape,
    params: &'a ParamStore,
    bound: Vec<Option<Var>>,
}

/// Gradients of every parameter after a backward pass, in store order (None: the loss does not
/// depend on it).
pub struct ParamGrads(pub Vec<Option<Tensor>>);

impl ParamGrads {
    pub fn get(&self, id: ParamId) -> Option<&Tensor> {
        self.0[id.0].as_ref()
    }
}

impl<'a> Graph<'a> {
    /// A graph that records for backward.
    pub fn training(params: &'a ParamStore) -> Graph<'a> {
        Graph { tape: Tape::new(), params, bound: vec![None; params.len()] }
    }

    /// A graph that records nothing (sampling); parameters enter as constants.
    pub fn inference(params: &'a ParamStore) -> Graph<'a> {
        Graph { tape: Tape::inference(), params, bound: vec![None; params.len()] }
    }

    /// The variable of parameter `id` (bound to the tape on first use).
    pub fn param(&mut self, id: ParamId) -> Var {
        if let Some(v) = &self.bound[id.0] {
            return v.clone();
        }
        let v = self.tape.param(self.params.get(id));
        self.bound[id.0] = Some(v.clone());
        v
    }

    /// A value that needs no gradient.
    pub fn constant(&self, t: &Tensor) -> Var {
        self.tape.constant(t)
    }

    /// Backward of a scalar loss; gradients of the parameters in store order.
    pub fn backward(self, loss: &Var) -> Result<ParamGrads> {
        let grads = self.tape.backward(loss)?;
        Ok(collect(&self.bound, &grads))
    }

    /// Backward of sum(y · dy); also returns the tape's gradients (for leaves made with
    /// `tape.param` outside the store, such as the inputs of a parity check).
    pub fn backward_with(self, y: &Var, dy: &Tensor) -> Result<(ParamGrads, Grads)> {
        let grads = self.tape.backward_with(y, dy)?;
        Ok((collect(&self.bound, &grads), grads))
    }
}

fn collect(bound: &[Option<Var>], grads: &Grads) -> ParamGrads {
    ParamGrads(bound.iter().map(|v| v.as_ref().and_then(|v| grads.get(v).cloned())).collect())
}

/// Creates a model's parameters: seeded initial values, uploaded once, registered by name.
pub struct Builder {
    pub gpu: Gpu,
    pub store: ParamStore,
    pub rng: Rng,
}

impl Builder {
    pub fn new(gpu: &Gpu, seed: u64) -> Builder {
        Builder { gpu: gpu.clone(), store: ParamStore::new(), rng: Rng::new(seed) }
    }

    /// Registers parameter `name` of `shape` drawn by `init`.
    pub fn param(&mut self, name: &str, shape: &[usize], init: Init) -> Result<ParamId> {
        let t = init_tensor(&mut self.rng, &self.gpu, shape, init)?;
        self.store.add(name, t)
    }
}

/// `prefix.name`, or `name` alone for an empty prefix.
pub fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}
