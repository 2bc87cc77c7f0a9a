//! Dataset-level generation: sequence `index` of a dataset with `seed` depends on (seed, index)
//! only, so sequences are generated in parallel (rayon) and the result is identical for any
//! thread count.

use super::library::ObjectLibrary;
use super::path::FPS;
use super::plan::{plan, SequencePlan};
use super::prompts::prompt;
use crate::rng::Rng;
use super::sequence::generate;
use super::subjects::Subject;
use crate::data::dataset::{Dataset, DatasetInfo, SequenceMeta, Split};
use anyhow::{ensure, Context, Result};
use rayon::prelude::*;
use std::path::Path;

/// Name and version written to `dataset.json`.
/// The gait revision counts from 2, the first whose body sways over its stance feet (`gait::balance_shift`).
pub const GENERATOR: &str = concat!("hoi-gpu synth ", env!("CARGO_PKG_VERSION"), ", gait 2");
/// The split rule written to `dataset.json`.
pub const SPLIT_RULE: &str = "subjects 1-15 train, 16-17 test";
/// Largest dataset the CLI accepts (sequences).
pub const MAX_SEQUENCES: usize = 100_000;

/// One generated sequence, ready to push into its split.
pub struct SynthSequence {
    pub meta: SequenceMeta,
    /// Frames, [len, 220] row-major.
    pub frames: Vec<f32>,
    pub test: bool,
}

/// Generates sequence `index` of a dataset with `seed`.
pub fn generate_sequence(lib: &ObjectLibrary, seed: u64, index: usize) -> Result<SynthSequence> {
    let SequencePlan { subject, object, kind, .. } = plan(index);
    let subject = Subject::new(subject)?;
    let prepared = lib.prepared(object, kind)?;
    let mut rng = Rng::for_sequence(seed, index as u64);
    let g = generate(&subject, kind, &prepared.model, &prepared.grasp, &mut rng)
        .with_context(|| format!("generating sequence {index} ({} with {object})", kind.name()))?;
    let skel = subject.skeleton();
    let meta = SequenceMeta {
        name: format!("sub{}_{object}_{index:04}", subject.number),
        subject: subject.number,
        object: object.to_string(),
        text: prompt(kind, object, g.direction_rad, &mut rng),
        fps: FPS,
        start: 0,
        len: g.frames.len(),
        kind: Some(kind.name().to_string()),
        rest_offsets: Some(skel.offsets.iter().map(|o| o.to_array()).collect()),
    };
    let frames = g.frames.iter().flat_map(|f| f.to_vector()).collect();
    Ok(SynthSequence { meta, frames, test: subject.is_test() })
}

/// Generates `count` sequences (in parallel) and splits them by subject. `progress` is called
/// once per finished sequence, from any thread.
pub fn generate_splits(lib: &ObjectLibrary, seed: u64, count: usize, progress: &(dyn Fn() + Sync)) -> Result<(Split, Split)> {
    ensure!(count > 0, "the dataset needs at least one sequence");
    let sequences: Vec<SynthSequence> = (0..count)
        .into_par_iter()
        .map(|i| {
            let s = generate_sequence(lib, seed, i);
            progress();
            s
        })
        .collect::<Result<_>>()?;
    let (mut train, mut test) = (Split::default(), Split::default());
    for s in sequences {
        let split = if s.test { &mut test } else { &mut train };
        split.push(s.meta, &s.frames)?;
    }
    Ok((train, test))
}

/// Generates a dataset and writes it to `dir` (see [`Dataset::write`]).
pub fn write_dataset(dir: &Path, seed: u64, count: usize, progress: &(dyn Fn() + Sync)) -> Result<Dataset> {
    let lib = ObjectLibrary::build()?;
    let (train, test) = generate_splits(&lib, seed, count, progress)?;
    let used = train.sequences.iter().chain(&test.sequences).map(|m| m.object.as_str());
    let objects = lib.obj_files(used);
    let info = DatasetInfo { generator: GENERATOR.to_string(), seed: Some(seed), split_rule: SPLIT_RULE.to_string(), counts: Default::default() };
    Dataset::write(dir, info, &train, &test, &objects)
}
