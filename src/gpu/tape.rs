//! Reverse-mode autodiff. Ops on `Var`s run on the GPU immediately and, when any input needs a
//! gradient, append a node (op kind + the tensors its backward needs) to the tape. `backward`
//! walks the nodes in reverse with one `match` over op kinds; a value used several times gets
//! the sum of its gradients. An inference tape records nothing, so intermediates are freed as
//! soon as their `Var`s drop.

use super::ops::elementwise::{self as ew, Binary, Unary};
use super::ops::matmul::{self, GradOperand};
use super::ops::reduce;
use super::ops::ppo::{self, PpoInputs, PpoTermCoefs};
use super::ops::{attention, norm, shape};
use super::tensor::Tensor;
use anyhow::{ensure, Context};
use std::collections::HashMap;

/// A value in a computation: the tensor plus, when it needs a gradient, its node on the tape.
#[derive(Clone, Debug)]
pub struct Var {
    node: Option<usize>,
    value: Tensor,
}

impl Var {
    pub fn value(&self) -> &Tensor {
        &self.value
    }

    pub fn shape(&self) -> &[usize] {
        self.value.shape()
    }

    /// True when gradients flow to this value.
    pub fn requires_grad(&self) -> bool {
        self.node.is_some()
    }
}

/// What a node's backward needs.
enum Op {
    /// A parameter or input whose gradient is wanted.
    Leaf,
    /// Operands: a, b, then the bias when `biased` (`matmul_bias`).
    Matmul { a: Tensor, b: Tensor, trans_a: bool, trans_b: bool, biased: bool },
    Binary { op: Binary, a: Tensor, b: Tensor },
    Unary { op: Unary, x: Tensor },
    /// `sum_to` / `sum` / `mean`: the gradient, reshaped to `keep_shape` (reduced dimensions
    /// as 1), is broadcast back to `in_shape` and multiplied by `scale`.
    Reduce { in_shape: Vec<usize>, keep_shape: Vec<usize>, scale: f32 },
    /// Gradient is summed back down to `in_shape`.
    Broadcast { in_shape: Vec<usize> },
    Reshape { in_shape: Vec<usize> },
    Softmax { y: Tensor },
    /// Operands: x, then gamma and beta when affine.
    LayerNorm { x: Tensor, stats: Tensor, gamma: Option<Tensor> },
    /// Operands: x, scale, shift.
    LayerNormModulate { x: Tensor, stats: Tensor, scale: Tensor },
    /// Operands: base, v, gate.
    GatedResidual { v: Tensor, gate: Tensor },
    /// Operand: the packed qkv (masks are constants, and carried by the zero probabilities).
    Attention { qkv: Tensor, probs: Tensor, heads: usize },
    Slice { in_shape: Vec<usize>, axis: usize, start: usize },
    /// Operands: the parts, of these extents along `axis`.
    Concat { axis: usize, extents: Vec<usize> },
    GatherRows { indices: Vec<usize>, table_rows: usize },
    /// Inputs: action means, log-std, values (actions and the per-sample data are constants).
    PpoTerms { mean: Tensor, log_std: Tensor, value: Tensor, actions: Tensor, samples: Tensor, coefs: PpoTermCoefs },
}

struct Node {
    op: Op,
    /// Tape nodes of the op's operands, in operand order (None: no gradient wanted).
    inputs: Vec<Option<usize>>,
}

/// Records ops for a backward pass (or, for inference, records nothing).
pub struct Tape {
    nodes: Vec<Node>,
    recording: bool,
}

impl Default for Tape {
    fn default() -> Self {
        Tape::new()
    }
}

/// Gradients of the leaves (parameters and inputs made with [`Tape::param`]).
pub struct Grads {
    by_node: HashMap<usize, Tensor>,
}

impl Grads {
    /// Gradient of `v` (None when `v` is not a leaf of this tape or the loss does not depend on it).
    pub fn get(&self, v: &Var) -> Option<&Tensor> {
        v.node.and_then(|n| self.by_node.get(&n))
    }

    /// Moves the gradient of `v` out.
    pub fn take(&mut self, v: &Var) -> Option<Tensor> {
        v.node.and_then(|n| self.by_node.remove(&n))
    }

    /// Gradient of `v`, or zeros of its shape when the loss does not depend on it.
    pub fn get_or_zeros(&self, v: &Var) -> anyhow::Result<Tensor> {
        match self.get(v) {
            Some(g) => Ok(g.clone()),
            None => Tensor::zeros(v.value.gpu(), v.shape()),
        }
    }
}

impl Tape {
    /// A tape that records for a backward pass.
    pub fn new() -> Tape {
        Tape { nodes: Vec::new(), recording: true }
    }

    /// A tape that records nothing: same op calls, no gradients, no memory kept.
    pub fn inference() -> Tape {
        Tape { nodes: Vec::new(), recording: false }
    }

    pub fn is_recording(&self) -> bool {
        self.recording
    }

    /// A leaf whose gradient `backward` returns (a parameter, or an input such as `x` in a
    /// parity check). The tensor is shared, not copied.
    pub fn param(&mut self, t: &Tensor) -> Var {
        if !self.recording {
            return self.constant(t);
        }
        self.nodes.push(Node { op: Op::Leaf, inputs: Vec::new() });
        Var { node: Some(self.nodes.len() - 1), value: t.clone() }
    }

    /// A value that needs no gradient (data, targets, masks).
    pub fn constant(&self, t: &Tensor) -> Var {
        Var { node: None, value: t.clone() }
    }

    /// Whether an op on `inputs` is recorded for a backward: while recording, when one of them
    /// is on the tape.
    fn records(&self, inputs: &[&Var]) -> bool {
        self.recording && inputs.iter().any(|v| v.node.is_some())
    }

    /// Wraps an op result, recording `op` when recording and some input needs a gradient.
    fn record(&mut self, value: Tensor, inputs: &[&Var], op: impl FnOnce() -> Op) -> Var {
        if !self.records(inputs) {
            return Var { node: None, value };
        }
        let ids: Vec<Option<usize>> = inputs.iter().map(|v| v.node).collect();
        self.nodes.push(Node { op: op(), inputs: ids });
        Var { node: Some(self.nodes.len() - 1), value }
    }

    /// `op(a) · op(b)`; see [`matmul::matmul`] for shapes.
    pub fn matmul(&mut self, a: &Var, b: &Var, trans_a: bool, trans_b: bool) -> anyhow::Result<Var> {
        let y = matmul::matmul(&a.value, &b.value, trans_a, trans_b)?;
        Ok(self.record(y, &[a, b], || Op::Matmul { a: a.value.clone(), b: b.value.clone(), trans_a, trans_b, biased: false }))
    }

    /// `op(a) · op(b) + bias`, bias [N] on every row (a linear layer); see [`matmul::matmul_bias`].
    pub fn matmul_bias(&mut self, a: &Var, b: &Var, trans_a: bool, trans_b: bool, bias: &Var) -> anyhow::Result<Var> {
        let y = matmul::matmul_bias(&a.value, &b.value, trans_a, trans_b, &bias.value)?;
        Ok(self.record(y, &[a, b, bias], || Op::Matmul { a: a.value.clone(), b: b.value.clone(), trans_a, trans_b, biased: true }))
    }

    /// GELU (tanh form) of `x · wᵀ + bias` (an MLP's first layer). Recorded for a backward it is
    /// the product and the activation, whose backward needs the pre-activation; otherwise one
    /// fused product where the kernel has it ([`matmul::linear_gelu`]).
    pub fn linear_gelu(&mut self, x: &Var, w: &Var, bias: &Var) -> anyhow::Result<Var> {
        if self.records(&[x, w, bias]) {
            let h = self.matmul_bias(x, w, false, true, bias)?;
            return self.unary(&h, Unary::Gelu);
        }
        Ok(Var { node: None, value: matmul::linear_gelu(&x.value, &w.value, &bias.value)? })
    }

    /// `base + (x · wᵀ + bias) · gate` (a DiT block's output projection and its gated residual).
    /// Recorded for a backward it is the product and the gated residual, whose backward needs
    /// the projection; otherwise one fused product where the kernel has it
    /// ([`matmul::linear_gated_residual`]).
    pub fn linear_gated_residual(&mut self, x: &Var, w: &Var, bias: &Var, base: &Var, gate: &Var) -> anyhow::Result<Var> {
        if self.records(&[x, w, bias, base, gate]) {
            let v = self.matmul_bias(x, w, false, true, bias)?;
            return self.gated_residual(base, &v, gate);
        }
        Ok(Var { node: None, value: matmul::linear_gated_residual(&x.value, &w.value, &bias.value, &base.value, &gate.value)? })
    }

    /// Broadcasting `a (op) b`.
    pub fn binary(&mut self, a: &Var, b: &Var, op: Binary) -> anyhow::Result<Var> {
        let y = ew::binary(&a.value, &b.value, op)?;
        Ok(self.record(y, &[a, b], || Op::Binary { op, a: a.value.clone(), b: b.value.clone() }))
    }

    pub fn add(&mut self, a: &Var, b: &Var) -> anyhow::Result<Var> {
        self.binary(a, b, Binary::Add)
    }

    pub fn sub(&mut self, a: &Var, b: &Var) -> anyhow::Result<Var> {
        self.binary(a, b, Binary::Sub)
    }

    pub fn mul(&mut self, a: &Var, b: &Var) -> anyhow::Result<Var> {
        self.binary(a, b, Binary::Mul)
    }

    /// Element-wise `op(x)`.
    pub fn unary(&mut self, x: &Var, op: Unary) -> anyhow::Result<Var> {
        let y = ew::unary(&x.value, op)?;
        Ok(self.record(y, &[x], || Op::Unary { op, x: x.value.clone() }))
    }

    pub fn relu(&mut self, x: &Var) -> anyhow::Result<Var> {
        self.unary(x, Unary::Relu)
    }

    pub fn gelu(&mut self, x: &Var) -> anyhow::Result<Var> {
        self.unary(x, Unary::Gelu)
    }

    pub fn silu(&mut self, x: &Var) -> anyhow::Result<Var> {
        self.unary(x, Unary::Silu)
    }

    pub fn tanh(&mut self, x: &Var) -> anyhow::Result<Var> {
        self.unary(x, Unary::Tanh)
    }

    pub fn exp(&mut self, x: &Var) -> anyhow::Result<Var> {
        self.unary(x, Unary::Exp)
    }

    /// `alpha · x`.
    pub fn scale(&mut self, x: &Var, alpha: f32) -> anyhow::Result<Var> {
        self.unary(x, Unary::Affine { alpha, beta: 0.0 })
    }

    /// `alpha · x + beta`.
    pub fn affine(&mut self, x: &Var, alpha: f32, beta: f32) -> anyhow::Result<Var> {
        self.unary(x, Unary::Affine { alpha, beta })
    }

    /// Sums over the dimensions where `target` has extent 1 (right-aligned).
    pub fn sum_to(&mut self, x: &Var, target: &[usize]) -> anyhow::Result<Var> {
        let y = reduce::sum_to(&x.value, target)?;
        Ok(self.record(y, &[x], || Op::Reduce { in_shape: x.shape().to_vec(), keep_shape: target.to_vec(), scale: 1.0 }))
    }

    /// Sum along `axis`.
    pub fn sum(&mut self, x: &Var, axis: usize, keepdim: bool) -> anyhow::Result<Var> {
        let y = reduce::sum(&x.value, axis, keepdim)?;
        Ok(self.record(y, &[x], || Op::Reduce { in_shape: x.shape().to_vec(), keep_shape: keepdim_shape(x.shape(), axis), scale: 1.0 }))
    }

    /// Mean along `axis`.
    pub fn mean(&mut self, x: &Var, axis: usize, keepdim: bool) -> anyhow::Result<Var> {
        let y = reduce::mean(&x.value, axis, keepdim)?;
        let scale = 1.0 / x.shape()[axis].max(1) as f32;
        Ok(self.record(y, &[x], || Op::Reduce { in_shape: x.shape().to_vec(), keep_shape: keepdim_shape(x.shape(), axis), scale }))
    }

    /// Sum of all elements, shape `[1]`.
    pub fn sum_all(&mut self, x: &Var) -> anyhow::Result<Var> {
        let y = reduce::sum_all(&x.value)?;
        Ok(self.record(y, &[x], || Op::Reduce { in_shape: x.shape().to_vec(), keep_shape: vec![1], scale: 1.0 }))
    }

    /// Mean of all elements, shape `[1]`.
    pub fn mean_all(&mut self, x: &Var) -> anyhow::Result<Var> {
        let y = reduce::mean_all(&x.value)?;
        let scale = 1.0 / x.value.numel() as f32;
        Ok(self.record(y, &[x], || Op::Reduce { in_shape: x.shape().to_vec(), keep_shape: vec![1], scale }))
    }

    /// Repeats `x` to `shape` along its size-1 or missing leading dimensions.
    pub fn broadcast_to(&mut self, x: &Var, shape: &[usize]) -> anyhow::Result<Var> {
        let y = ew::broadcast_to(&x.value, shape)?;
        Ok(self.record(y, &[x], || Op::Broadcast { in_shape: x.shape().to_vec() }))
    }

    /// Same data, new shape (free).
    pub fn reshape(&mut self, x: &Var, shape: &[usize]) -> anyhow::Result<Var> {
        let y = x.value.reshape(shape)?;
        Ok(self.record(y, &[x], || Op::Reshape { in_shape: x.shape().to_vec() }))
    }

    /// Softmax along the last axis.
    pub fn softmax(&mut self, x: &Var) -> anyhow::Result<Var> {
        let y = norm::softmax(&x.value)?;
        Ok(self.record(y.clone(), &[x], || Op::Softmax { y }))
    }

    /// Layer norm along the last axis; `affine` = (gamma, beta).
    pub fn layer_norm(&mut self, x: &Var, affine: Option<(&Var, &Var)>, eps: f32) -> anyhow::Result<Var> {
        let out = norm::layer_norm(&x.value, affine.map(|(g, b)| (&g.value, &b.value)), eps)?;
        let inputs: Vec<&Var> = match affine {
            Some((g, b)) => vec![x, g, b],
            None => vec![x],
        };
        let gamma = affine.map(|(g, _)| g.value.clone());
        Ok(self.record(out.y, &inputs, || Op::LayerNorm { x: x.value.clone(), stats: out.stats, gamma }))
    }

    /// The DiT's adaLN-modulated layer norm `LN(x)·(1+scale)+shift` (LN without affine): x
    /// `[B, T, D]`, scale and shift `[B, D]`.
    pub fn layer_norm_modulate(&mut self, x: &Var, scale: &Var, shift: &Var, eps: f32) -> anyhow::Result<Var> {
        let out = norm::layer_norm_modulate(&x.value, &scale.value, &shift.value, eps)?;
        Ok(self.record(out.y, &[x, scale, shift], || Op::LayerNormModulate { x: x.value.clone(), stats: out.stats, scale: scale.value.clone() }))
    }

    /// The DiT's gated residual `base + v·gate`, gate `[B, D]` broadcast over the tokens of v.
    pub fn gated_residual(&mut self, base: &Var, v: &Var, gate: &Var) -> anyhow::Result<Var> {
        let y = norm::gated_residual(&base.value, &v.value, &gate.value)?;
        Ok(self.record(y, &[base, v, gate], || Op::GatedResidual { v: v.value.clone(), gate: gate.value.clone() }))
    }

    /// Multi-head self-attention of a packed qkv `[B, T, 3D]`; see [`attention::attention`].
    pub fn attention(&mut self, qkv: &Var, heads: usize, key_mask: Option<&Tensor>) -> anyhow::Result<Var> {
        self.attention_with(qkv, heads, key_mask, false)
    }

    /// Attention with an optional causal mask; see [`attention::attention_with`].
    pub fn attention_with(&mut self, qkv: &Var, heads: usize, key_mask: Option<&Tensor>, causal: bool) -> anyhow::Result<Var> {
        if !self.records(&[qkv]) {
            return Ok(self.constant(&attention::attention_output_for(&qkv.value, heads, key_mask, causal, qkv.value.gpu().flavor())?));
        }
        let out = attention::attention_with(&qkv.value, heads, key_mask, causal)?;
        Ok(self.record(out.y, &[qkv], || Op::Attention { qkv: qkv.value.clone(), probs: out.probs, heads }))
    }

    /// Entries `start .. start + len` along `axis`.
    pub fn slice(&mut self, x: &Var, axis: usize, start: usize, len: usize) -> anyhow::Result<Var> {
        let y = shape::slice(&x.value, axis, start, len)?;
        Ok(self.record(y, &[x], || Op::Slice { in_shape: x.shape().to_vec(), axis, start }))
    }

    /// `n` equal parts along `axis` (e.g. the six adaLN vectors); each part's backward is a
    /// slice's.
    pub fn split(&mut self, x: &Var, axis: usize, n: usize) -> anyhow::Result<Vec<Var>> {
        let parts = shape::split(&x.value, axis, n)?;
        let len = parts.first().map_or(0, |p| p.shape()[axis]);
        let in_shape = x.shape().to_vec();
        Ok(parts.into_iter().enumerate().map(|(i, part)| self.record(part, &[x], || Op::Slice { in_shape: in_shape.clone(), axis, start: i * len })).collect())
    }

    /// Concatenation along `axis`.
    pub fn concat(&mut self, parts: &[&Var], axis: usize) -> anyhow::Result<Var> {
        let tensors: Vec<&Tensor> = parts.iter().map(|v| &v.value).collect();
        let y = shape::concat(&tensors, axis)?;
        let extents = parts.iter().map(|v| v.shape()[axis]).collect();
        Ok(self.record(y, parts, || Op::Concat { axis, extents }))
    }

    /// Rows `table[indices[r]]` of a `[rows, dim]` table (embedding lookup).
    pub fn gather_rows(&mut self, table: &Var, indices: &[usize]) -> anyhow::Result<Var> {
        let y = shape::gather_rows(&table.value, indices)?;
        let table_rows = table.shape()[0];
        Ok(self.record(y, &[table], || Op::GatherRows { indices: indices.to_vec(), table_rows }))
    }

    /// The PPO loss terms of every sample [N, 6] in one kernel; see [`ppo::ppo_terms`]. `actions`
    /// [N, A] and `samples` (old log-probability, advantage, return) [N, 3] get no gradient.
    pub fn ppo_terms(&mut self, mean: &Var, log_std: &Var, value: &Var, actions: &Tensor, samples: &Tensor, coefs: PpoTermCoefs) -> anyhow::Result<Var> {
        let inputs = PpoInputs { mean: &mean.value, log_std: &log_std.value, value: &value.value, actions, samples };
        let y = ppo::ppo_terms(&inputs, coefs)?;
        Ok(self.record(y, &[mean, log_std, value], || Op::PpoTerms {
            mean: mean.value.clone(), log_std: log_std.value.clone(), value: value.value.clone(), actions: actions.clone(), samples: samples.clone(), coefs,
        }))
    }

    /// Mean squared error `mean((a - b)²)`, shape `[1]`.
    pub fn mse(&mut self, a: &Var, b: &Var) -> anyhow::Result<Var> {
        ensure!(a.shape() == b.shape(), "mse: shapes {:?} and {:?} differ", a.shape(), b.shape());
        let d = self.sub(a, b)?;
        let sq = self.unary(&d, Unary::Square)?;
        self.mean_all(&sq)
    }

    /// Mean absolute error `mean(|a - b|)`, shape `[1]`.
    pub fn l1(&mut self, a: &Var, b: &Var) -> anyhow::Result<Var> {
        ensure!(a.shape() == b.shape(), "l1: shapes {:?} and {:?} differ", a.shape(), b.shape());
        let d = self.sub(a, b)?;
        let ad = self.unary(&d, Unary::Abs)?;
        self.mean_all(&ad)
    }

    /// Gradients of the (usually scalar) `loss` with respect to every leaf, seeding d loss = 1.
    pub fn backward(self, loss: &Var) -> anyhow::Result<Grads> {
        let seed = Tensor::full(loss.value.gpu(), loss.shape(), 1.0)?;
        self.backward_with(loss, &seed)
    }

    /// Gradients of `sum(y · dy)` with respect to every leaf.
    pub fn backward_with(self, y: &Var, dy: &Tensor) -> anyhow::Result<Grads> {
        ensure!(dy.shape() == y.shape(), "backward: upstream gradient {:?} does not match the output {:?}", dy.shape(), y.shape());
        let root = y.node.context("backward: the output does not depend on any parameter of this tape")?;
        let mut grads: Vec<Option<Tensor>> = vec![None; self.nodes.len()];
        grads[root] = Some(dy.clone());
        let mut leaves = HashMap::new();
        for (i, node) in self.nodes.into_iter().enumerate().rev() {
            let Some(g) = grads[i].take() else { continue };
            let input_grads = node_backward(&node, &g)?;
            if matches!(node.op, Op::Leaf) {
                leaves.insert(i, g);
                continue;
            }
            for (input, ig) in node.inputs.iter().zip(input_grads) {
                if let (Some(j), Some(ig)) = (input, ig) {
                    grads[*j] = Some(match grads[*j].take() {
                        Some(acc) => ew::add(&acc, &ig)?,
                        None => ig,
                    });
                }
            }
        }
        Ok(Grads { by_node: leaves })
    }
}

/// Gradients of one node's operands from its output gradient `g` (None where not wanted).
fn node_backward(node: &Node, g: &Tensor) -> anyhow::Result<Vec<Option<Tensor>>> {
    let wants = |k: usize| node.inputs.get(k).copied().flatten().is_some();
    Ok(match &node.op {
        Op::Leaf => Vec::new(),
        Op::Matmul { a, b, trans_a, trans_b, biased } => {
            let products = matmul::grad_products(*trans_a, *trans_b);
            let mut out = Vec::with_capacity(3);
            for (k, (target, (l, tl, r, tr))) in [a, b].into_iter().zip(products).enumerate() {
                let pick = |o: GradOperand| match o {
                    GradOperand::A => a,
                    GradOperand::B => b,
                    GradOperand::DC => g,
                };
                out.push(if wants(k) { Some(matmul_grad(pick(l), tl, pick(r), tr, target.shape())?) } else { None });
            }
            if *biased {
                out.push(if wants(2) { Some(reduce::sum_rows(g)?) } else { None });
            }
            out
        }
        Op::Binary { op, a, b } => {
            let (ga, gb) = match op {
                Binary::Add => (wants(0).then(|| g.clone()), wants(1).then(|| g.clone())),
                Binary::Sub => (wants(0).then(|| g.clone()), if wants(1) { Some(ew::scale(g, -1.0)?) } else { None }),
                Binary::Mul => (
                    if wants(0) { Some(ew::mul(g, b)?) } else { None },
                    if wants(1) { Some(ew::mul(g, a)?) } else { None },
                ),
            };
            vec![ga.map(|t| unbroadcast(t, a.shape())).transpose()?, gb.map(|t| unbroadcast(t, b.shape())).transpose()?]
        }
        Op::Unary { op, x } => vec![Some(ew::unary_backward(x, g, *op)?)],
        Op::Reduce { in_shape, keep_shape, scale } => {
            let expanded = ew::broadcast_to(&g.reshape(keep_shape)?, in_shape)?;
            vec![Some(if *scale == 1.0 { expanded } else { ew::scale(&expanded, *scale)? })]
        }
        Op::Broadcast { in_shape } => vec![Some(reduce::sum_to(g, in_shape)?)],
        Op::Reshape { in_shape } => vec![Some(g.reshape(in_shape)?)],
        Op::Softmax { y } => vec![Some(norm::softmax_backward(y, g)?)],
        Op::LayerNorm { x, stats, gamma } => {
            let dx = if wants(0) { Some(norm::layer_norm_backward(x, stats, gamma.as_ref(), g)?) } else { None };
            match gamma {
                Some(_) if wants(1) || wants(2) => {
                    let (dgamma, dbeta) = norm::layer_norm_param_grads(x, stats, g)?;
                    vec![dx, Some(dgamma), Some(dbeta)]
                }
                _ => vec![dx],
            }
        }
        Op::LayerNormModulate { x, stats, scale } => {
            let (dx, dscale, dshift) = norm::layer_norm_modulate_backward(x, stats, scale, g)?;
            vec![Some(dx), Some(dscale), Some(dshift)]
        }
        Op::GatedResidual { v, gate } => {
            let (dv, dgate) = norm::gated_residual_backward(v, gate, g)?;
            vec![Some(g.clone()), Some(dv), Some(dgate)]
        }
        Op::Attention { qkv, probs, heads } => vec![Some(attention::attention_backward(qkv, probs, g, *heads)?)],
        Op::Slice { in_shape, axis, start } => vec![Some(shape::slice_backward(g, in_shape, *axis, *start)?)],
        Op::Concat { axis, extents } => {
            let mut start = 0;
            let mut out = Vec::with_capacity(extents.len());
            for (k, &e) in extents.iter().enumerate() {
                out.push(if wants(k) { Some(shape::slice(g, *axis, start, e)?) } else { None });
                start += e;
            }
            out
        }
        Op::GatherRows { indices, table_rows } => vec![Some(shape::gather_rows_backward(g, indices, *table_rows)?)],
        Op::PpoTerms { mean, log_std, value, actions, samples, coefs } => {
            let inputs = PpoInputs { mean, log_std, value, actions, samples };
            let (dmean, dlog_std, dvalue) = ppo::ppo_terms_backward(&inputs, *coefs, g)?;
            vec![Some(dmean), Some(dlog_std), Some(dvalue)]
        }
    })
}

/// `shape` with `axis` set to 1.
fn keepdim_shape(shape: &[usize], axis: usize) -> Vec<usize> {
    let mut s = shape.to_vec();
    s[axis] = 1;
    s
}

/// Sums a broadcast result's gradient back down to the operand's shape.
fn unbroadcast(g: Tensor, shape: &[usize]) -> anyhow::Result<Tensor> {
    if g.shape() == shape {
        Ok(g)
    } else {
        reduce::sum_to(&g, shape)
    }
}

/// `op(l) · op(r)` reduced to `target`'s shape: when the operand was shared across the batch
/// its gradient is summed over the batch. A contraction over the rows of two batched operands
/// (`lᵀ · r`) folds the batch into the rows instead, giving the sum in one product.
fn matmul_grad(l: &Tensor, tl: bool, r: &Tensor, tr: bool, target: &[usize]) -> anyhow::Result<Tensor> {
    let (ls, rs) = (l.shape(), r.shape());
    let folds = target.len() == 2 && tl && !tr && ls.len() > 2 && rs.len() > 2 && ls[..ls.len() - 2] == rs[..rs.len() - 2];
    if folds {
        let rows = crate::gpu::numel(&ls[..ls.len() - 1]);
        let l2 = l.reshape(&[rows, ls[ls.len() - 1]])?;
        let r2 = r.reshape(&[rows, rs[rs.len() - 1]])?;
        return matmul::matmul(&l2, &r2, true, false);
    }
    let p = matmul::matmul(l, r, tl, tr)?;
    if p.shape() == target {
        Ok(p)
    } else {
        reduce::sum_to(&p, target)
    }
}
