//! File format of `hoi-gpu parity dit-block`: a safetensors file of block inputs and weights in,
//! a safetensors file of the output and gradients out. Lets another framework (benches/peers)
//! cross-check our DiT block tensor by tensor.
//!
//! Input tensors (all F32, PyTorch nn.Linear convention: weight [out, in]): `x` [B,T,D], `c` [B,D],
//! `gy` [B,T,D] (upstream gradient of `y`), `qkv.weight` [3D,D], `qkv.bias` [3D], `proj.weight`
//! [D,D], `proj.bias` [D], `fc1.weight` [H,D], `fc1.bias` [H], `fc2.weight` [D,H], `fc2.bias` [D],
//! `ada.weight` [6D,D], `ada.bias` [6D]; metadata `n_heads` (a decimal integer dividing D).
//! Output tensors: `y` and the gradients of sum(y·gy): `grad.x`, `grad.c`, `grad.<weight name>`.

use super::dit::DitBlock;
use super::params::{Builder, Graph};
use crate::gpu::{Checkpoint, Gpu, HostTensor};
use anyhow::{bail, ensure, Context, Result};
use std::collections::HashMap;
use std::path::Path;

/// Everything a parity run needs, validated.
#[derive(Clone, Debug)]
pub struct DitBlockParityInput {
    pub batch: usize,
    pub tokens: usize,
    pub d_model: usize,
    pub n_heads: usize,
    pub mlp_hidden: usize,
    pub x: HostTensor,
    pub c: HostTensor,
    pub gy: HostTensor,
    /// `qkv.weight`, `qkv.bias`, ... keyed by their file names.
    pub weights: HashMap<String, HostTensor>,
}

impl DitBlockParityInput {
    /// Reads and validates a parity input file.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read parity input {}", path.display()))?;
        Self::parse(&bytes).with_context(|| format!("invalid parity input {}", path.display()))
    }

    /// Parses and validates the bytes of a parity input file.
    pub fn parse(bytes: &[u8]) -> Result<Self> {
        let file = Checkpoint::from_bytes(bytes, "the file")?;
        let n_heads = read_n_heads(&file)?;
        let x = read_f32(&file, "x")?;
        ensure!(x.shape.len() == 3, "tensor `x` must be [B,T,D], got shape {:?}", x.shape);
        let (batch, tokens, d_model) = (x.shape[0], x.shape[1], x.shape[2]);
        ensure!(batch > 0 && tokens > 0 && d_model > 0, "tensor `x` has an empty dimension: shape {:?}", x.shape);
        ensure!(
            d_model % n_heads == 0,
            "d_model {d_model} (last dimension of `x`) is not divisible by n_heads {n_heads}"
        );
        let fc1 = read_f32(&file, "fc1.weight")?;
        ensure!(fc1.shape.len() == 2 && fc1.shape[0] > 0, "tensor `fc1.weight` must be [H,D] with H > 0, got shape {:?}", fc1.shape);
        let mlp_hidden = fc1.shape[0];
        let (d, h) = (d_model, mlp_hidden);
        let expected: [(&str, Vec<usize>); 12] = [
            ("c", vec![batch, d]),
            ("gy", vec![batch, tokens, d]),
            ("qkv.weight", vec![3 * d, d]),
            ("qkv.bias", vec![3 * d]),
            ("proj.weight", vec![d, d]),
            ("proj.bias", vec![d]),
            ("fc1.weight", vec![h, d]),
            ("fc1.bias", vec![h]),
            ("fc2.weight", vec![d, h]),
            ("fc2.bias", vec![d]),
            ("ada.weight", vec![6 * d, d]),
            ("ada.bias", vec![6 * d]),
        ];
        let mut tensors = HashMap::new();
        for (name, shape) in expected {
            let t = read_f32(&file, name)?;
            ensure!(
                t.shape == shape,
                "tensor `{name}` has shape {:?} but {shape:?} is expected (from `x` [B,T,D] = {:?} and `fc1.weight` [H,D] = {:?})",
                t.shape, x.shape, fc1.shape
            );
            tensors.insert(name.to_string(), t);
        }
        let c = tensors.remove("c").expect("validated above");
        let gy = tensors.remove("gy").expect("validated above");
        Ok(Self { batch, tokens, d_model, n_heads, mlp_hidden, x, c, gy, weights: tensors })
    }
}

fn read_n_heads(file: &Checkpoint) -> Result<usize> {
    let raw = file
        .metadata
        .get("n_heads")
        .context("metadata entry `n_heads` is missing: save with metadata={\"n_heads\": \"<heads>\"}")?;
    match raw.trim().parse::<usize>() {
        Ok(n) if n > 0 => Ok(n),
        _ => bail!("metadata entry `n_heads` = {raw:?} is not a positive integer"),
    }
}

/// Tensor `name` of a parity file, with the names it has when missing.
pub fn read_f32(file: &Checkpoint, name: &str) -> Result<HostTensor> {
    file.tensors.get(name).cloned().with_context(|| {
        let names: Vec<&String> = file.tensors.keys().collect();
        format!("tensor `{name}` is missing (the file has {names:?})")
    })
}

/// Writes named f32 tensors as safetensors, atomically (the checkpoint format, checksums included).
pub fn write_tensors(path: &Path, tensors: &[(String, HostTensor)]) -> Result<()> {
    let mut file = Checkpoint::default();
    for (name, t) in tensors {
        ensure!(file.tensors.insert(name.clone(), t.clone()).is_none(), "tensor name {name:?} used twice");
    }
    file.save(path)
}

/// Runs the DiT block of `input` forward and backward on the GPU; returns `y`, `grad.x`,
/// `grad.c` and `grad.<weight name>` for every weight, in that order.
pub fn run_dit_block(gpu: &Gpu, input: &DitBlockParityInput) -> Result<Vec<(String, HostTensor)>> {
    let mut builder = Builder::new(gpu, 0);
    let block = DitBlock::new(&mut builder, "", input.d_model, input.n_heads, input.mlp_hidden)?;
    let params = builder.store;
    for (name, tensor) in &input.weights {
        params.set(name, &tensor.data)?;
    }
    let x = input.x.to_gpu(gpu)?;
    let c = input.c.to_gpu(gpu)?;
    let gy = input.gy.to_gpu(gpu)?;
    let mut g = Graph::training(&params);
    let (xv, cv) = (g.tape.param(&x), g.tape.param(&c));
    let c_silu = g.tape.silu(&cv)?;
    let y = block.forward(&mut g, &xv, &c_silu, None)?;
    let y_host = HostTensor::from_gpu(y.value())?;
    let (param_grads, input_grads) = g.backward_with(&y, &gy)?;
    let mut out = vec![("y".to_string(), y_host)];
    for (name, var) in [("x", &xv), ("c", &cv)] {
        out.push((format!("grad.{name}"), HostTensor::from_gpu(&input_grads.get_or_zeros(var)?)?));
    }
    for id in params.ids() {
        let grad = match param_grads.get(id) {
            Some(t) => HostTensor::from_gpu(t)?,
            None => HostTensor::zeros(params.get(id).shape()),
        };
        out.push((format!("grad.{}", params.name(id)), grad));
    }
    Ok(out)
}
