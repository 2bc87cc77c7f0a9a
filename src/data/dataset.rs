//! The dataset folder of DATA.md: `train.safetensors` / `test.safetensors` (tensor `frames` F32
//! [total_frames, 220], tensor `seq_offsets` I64 [num_sequences + 1], metadata key `sequences` with
//! a JSON list of per-sequence records), `objects/NAME.obj`, and `dataset.json`.
//! Python reads it with `safetensors.numpy.load_file` and `json`.

use crate::atomic_file::write_atomic;
use crate::motion::features::FRAME_DIM;
use crate::motion::skeleton::{Skeleton, NUM_JOINTS};
use anyhow::{bail, ensure, Context, Result};
use glam::Vec3;
use safetensors::{tensor::TensorView, Dtype, SafeTensors};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Frames per training window and the stride between windows (DATA.md).
pub const WINDOW_LEN: usize = 120;
pub const WINDOW_STRIDE: usize = 30;

/// One sequence's record in the `sequences` metadata list.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceMeta {
    /// `sub<k>_<object>_<idx>` like OMOMO.
    pub name: String,
    /// Subject number, 1-17 (1-15 train, 16-17 test).
    pub subject: u32,
    /// Object name; its mesh is `objects/<object>.obj`.
    pub object: String,
    /// Text prompt describing the interaction.
    pub text: String,
    pub fps: f32,
    /// First frame of the sequence in the split's `frames` tensor.
    pub start: usize,
    /// Number of frames.
    pub len: usize,
    /// Interaction kind (e.g. `lift_carry`, `push`), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<String>,
    /// The subject's 24 rest offsets (child relative to parent, m), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rest_offsets: Option<Vec<[f32; 3]>>,
}

impl SequenceMeta {
    /// The subject's skeleton: from the stored rest offsets, else the neutral body.
    pub fn skeleton(&self) -> Skeleton {
        match &self.rest_offsets {
            Some(o) if o.len() == NUM_JOINTS => {
                Skeleton::from_offsets(std::array::from_fn(|j| Vec3::from_array(o[j])))
            }
            _ => Skeleton::neutral(),
        }
    }
}

/// `dataset.json`: where the data came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetInfo {
    /// Generator or importer name and version, e.g. `hoi-gpu synth 0.1.0`.
    pub generator: String,
    /// Seed of a generated dataset.
    #[serde(default)]
    pub seed: Option<u64>,
    /// How sequences were split, e.g. `subjects 1-15 train, 16-17 test`.
    pub split_rule: String,
    /// Sequence counts per split (filled in by [`Dataset::write`]); written in key order so the
    /// same dataset always gives the same `dataset.json` bytes.
    #[serde(default, serialize_with = "serialize_sorted")]
    pub counts: HashMap<String, usize>,
}

fn serialize_sorted<S: serde::Serializer>(counts: &HashMap<String, usize>, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.collect_map(counts.iter().collect::<std::collections::BTreeMap<_, _>>())
}

/// One split: all frames back to back plus the sequence records.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Split {
    /// Row-major [total_frames, 220].
    pub frames: Vec<f32>,
    pub sequences: Vec<SequenceMeta>,
}

/// A window of a sequence: `len` frames from `start` (relative to the sequence).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    pub sequence: usize,
    pub start: usize,
    pub len: usize,
}

impl Split {
    /// Appends a sequence; its `start` and `len` are set from `frames` (a multiple of 220 floats).
    pub fn push(&mut self, mut meta: SequenceMeta, frames: &[f32]) -> Result<()> {
        ensure!(!frames.is_empty() && frames.len().is_multiple_of(FRAME_DIM),
            "sequence {} has {} floats, not a positive multiple of {FRAME_DIM}", meta.name, frames.len());
        ensure!(frames.iter().all(|v| v.is_finite()), "sequence {} contains NaN or infinite values", meta.name);
        meta.start = self.total_frames();
        meta.len = frames.len() / FRAME_DIM;
        self.frames.extend_from_slice(frames);
        self.sequences.push(meta);
        Ok(())
    }

    pub fn total_frames(&self) -> usize {
        self.frames.len() / FRAME_DIM
    }

    pub fn len(&self) -> usize {
        self.sequences.len()
    }

    pub fn is_empty(&self) -> bool {
        self.sequences.is_empty()
    }

    /// The frames of sequence `i`, [len, 220] row-major.
    pub fn sequence_frames(&self, i: usize) -> &[f32] {
        let m = &self.sequences[i];
        &self.frames[m.start * FRAME_DIM..(m.start + m.len) * FRAME_DIM]
    }

    /// Frame `t` of sequence `i`.
    pub fn frame(&self, i: usize, t: usize) -> &[f32] {
        let f = &self.sequence_frames(i)[t * FRAME_DIM..];
        &f[..FRAME_DIM]
    }

    /// Index of the sequence called `name`.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.sequences.iter().position(|m| m.name == name)
    }

    /// Every window of `len` frames at `stride` that lies inside a sequence; a sequence shorter
    /// than `len` gives no window.
    pub fn windows(&self, len: usize, stride: usize) -> Vec<Window> {
        let stride = stride.max(1);
        let mut out = Vec::new();
        for (sequence, m) in self.sequences.iter().enumerate() {
            let mut start = 0;
            while start + len <= m.len {
                out.push(Window { sequence, start, len });
                start += stride;
            }
        }
        out
    }

    /// The frames of a window, [len, 220].
    pub fn window_frames(&self, w: Window) -> &[f32] {
        &self.sequence_frames(w.sequence)[w.start * FRAME_DIM..(w.start + w.len) * FRAME_DIM]
    }

    /// Writes the split as one safetensors file (atomically).
    pub fn write(&self, path: &Path) -> Result<()> {
        let offsets: Vec<i64> = std::iter::once(0)
            .chain(self.sequences.iter().map(|m| (m.start + m.len) as i64))
            .collect();
        let frames = TensorView::new(Dtype::F32, vec![self.total_frames(), FRAME_DIM], bytemuck::cast_slice(&self.frames))?;
        let offs = TensorView::new(Dtype::I64, vec![offsets.len()], bytemuck::cast_slice(&offsets))?;
        let meta = HashMap::from([("sequences".to_string(), serde_json::to_string(&self.sequences)?)]);
        let bytes = safetensors::serialize([("frames", frames), ("seq_offsets", offs)], Some(meta))?;
        write_atomic(path, &bytes)
    }

    /// Reads and validates a split file.
    pub fn read(path: &Path) -> Result<Split> {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
        Split::from_bytes(&bytes).with_context(|| format!("{} is not a valid hoi-gpu split file", path.display()))
    }

    fn from_bytes(bytes: &[u8]) -> Result<Split> {
        let (_, header) = SafeTensors::read_metadata(bytes).context("corrupt or truncated safetensors header")?;
        let st = SafeTensors::deserialize(bytes).context("corrupt or truncated safetensors data")?;
        let json = header.metadata().as_ref().and_then(|m| m.get("sequences"))
            .context("metadata key `sequences` is missing")?;
        let sequences: Vec<SequenceMeta> = serde_json::from_str(json).context("metadata `sequences` is not a valid list of sequence records")?;
        let frames = read_tensor(&st, "frames", Dtype::F32)?;
        ensure!(frames.shape().len() == 2 && frames.shape()[1] == FRAME_DIM,
            "tensor `frames` has shape {:?}, expected [total_frames, {FRAME_DIM}]", frames.shape());
        let frames: Vec<f32> = bytemuck::pod_collect_to_vec(frames.data());
        let offsets: Vec<i64> = bytemuck::pod_collect_to_vec(read_tensor(&st, "seq_offsets", Dtype::I64)?.data());
        let split = Split { frames, sequences };
        split.check_offsets(&offsets)?;
        Ok(split)
    }

    fn check_offsets(&self, offsets: &[i64]) -> Result<()> {
        ensure!(offsets.len() == self.sequences.len() + 1,
            "seq_offsets has {} entries for {} sequences (expected one more)", offsets.len(), self.sequences.len());
        ensure!(offsets.first() == Some(&0), "seq_offsets must start at 0");
        ensure!(*offsets.last().unwrap_or(&0) as usize == self.total_frames(),
            "seq_offsets ends at {:?} but there are {} frames", offsets.last(), self.total_frames());
        for (i, m) in self.sequences.iter().enumerate() {
            ensure!(offsets[i + 1] > offsets[i], "seq_offsets is not increasing at sequence {i}");
            ensure!(m.start as i64 == offsets[i] && (m.start + m.len) as i64 == offsets[i + 1],
                "sequence {} says frames {}..{} but seq_offsets says {}..{}", m.name, m.start, m.start + m.len, offsets[i], offsets[i + 1]);
        }
        if let Some(bad) = self.frames.iter().position(|v| !v.is_finite()) {
            bail!("frame {} contains NaN or infinite values", bad / FRAME_DIM);
        }
        Ok(())
    }
}

fn read_tensor<'a>(st: &'a SafeTensors<'a>, name: &str, dtype: Dtype) -> Result<TensorView<'a>> {
    let t = st.tensor(name).with_context(|| format!("tensor `{name}` is missing"))?;
    ensure!(t.dtype() == dtype, "tensor `{name}` has dtype {:?}, expected {dtype:?}", t.dtype());
    Ok(t)
}

/// Which split a sequence lives in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SplitName {
    Train,
    Test,
}

impl SplitName {
    pub fn file_name(self) -> &'static str {
        match self {
            SplitName::Train => "train.safetensors",
            SplitName::Test => "test.safetensors",
        }
    }
}

/// A dataset folder in memory.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub root: PathBuf,
    pub info: DatasetInfo,
    pub train: Split,
    pub test: Split,
}

impl Dataset {
    /// Opens and validates a dataset folder: both splits, `dataset.json`, and an OBJ file for every
    /// object a sequence names.
    pub fn open(dir: &Path) -> Result<Dataset> {
        ensure!(dir.is_dir(), "dataset folder {} does not exist (create one with `hoi-gpu data synth --out {}`)", dir.display(), dir.display());
        let info_path = dir.join("dataset.json");
        let info_text = std::fs::read_to_string(&info_path).with_context(|| format!("cannot read {}", info_path.display()))?;
        let info: DatasetInfo = serde_json::from_str(&info_text).with_context(|| format!("{} is not valid dataset info", info_path.display()))?;
        let train = Split::read(&dir.join(SplitName::Train.file_name()))?;
        let test = Split::read(&dir.join(SplitName::Test.file_name()))?;
        let ds = Dataset { root: dir.to_path_buf(), info, train, test };
        for m in ds.train.sequences.iter().chain(&ds.test.sequences) {
            let p = ds.object_path(&m.object);
            ensure!(p.is_file(), "sequence {} uses object `{}` but {} is missing", m.name, m.object, p.display());
        }
        Ok(ds)
    }

    /// Writes a dataset folder: `objects` are (name, OBJ text) pairs; `info.counts` is filled in.
    pub fn write(dir: &Path, mut info: DatasetInfo, train: &Split, test: &Split, objects: &[(String, String)]) -> Result<Dataset> {
        let obj_dir = dir.join("objects");
        std::fs::create_dir_all(&obj_dir).with_context(|| format!("cannot create {}", obj_dir.display()))?;
        for (name, text) in objects {
            ensure!(!name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-'),
                "object name `{name}` must be letters, digits, `_` or `-`");
            write_atomic(&obj_dir.join(format!("{name}.obj")), text.as_bytes())?;
        }
        train.write(&dir.join(SplitName::Train.file_name()))?;
        test.write(&dir.join(SplitName::Test.file_name()))?;
        info.counts = HashMap::from([("train".to_string(), train.len()), ("test".to_string(), test.len())]);
        write_atomic(&dir.join("dataset.json"), serde_json::to_string_pretty(&info)?.as_bytes())?;
        Dataset::open(dir)
    }

    /// A folder a dataset is about to be written to must be absent, empty, or (with `overwrite`) an
    /// existing dataset folder, so nothing else is ever overwritten.
    pub fn check_output_folder(out: &Path, overwrite: bool) -> Result<()> {
        if !out.exists() {
            return Ok(());
        }
        ensure!(out.is_dir(), "--out {} exists and is not a folder", out.display());
        let empty = std::fs::read_dir(out).with_context(|| format!("cannot read {}", out.display()))?.next().is_none();
        if empty {
            return Ok(());
        }
        if !out.join("dataset.json").is_file() {
            bail!("--out {} is a non-empty folder that is not a dataset; choose a new or empty folder", out.display());
        }
        ensure!(overwrite, "--out {} already holds a dataset; pass --force to overwrite it", out.display());
        Ok(())
    }

    /// Path of an object's mesh in this dataset.
    pub fn object_path(&self, object: &str) -> PathBuf {
        self.root.join("objects").join(format!("{object}.obj"))
    }

    pub fn split(&self, s: SplitName) -> &Split {
        match s {
            SplitName::Train => &self.train,
            SplitName::Test => &self.test,
        }
    }

    /// Finds a sequence by name in either split.
    pub fn find(&self, name: &str) -> Result<(SplitName, usize)> {
        for s in [SplitName::Train, SplitName::Test] {
            if let Some(i) = self.split(s).find(name) {
                return Ok((s, i));
            }
        }
        let examples: Vec<&str> = self.test.sequences.iter().chain(&self.train.sequences).take(5).map(|m| m.name.as_str()).collect();
        bail!("no sequence called `{name}` in {} (e.g. {})", self.root.display(), examples.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta(name: &str) -> SequenceMeta {
        SequenceMeta {
            name: name.into(), subject: 1, object: "smallbox".into(), text: "Lift the small box.".into(),
            fps: 30.0, start: 0, len: 0, kind: Some("lift_carry".into()), rest_offsets: None,
        }
    }

    fn ramp(frames: usize, base: f32) -> Vec<f32> {
        (0..frames * FRAME_DIM).map(|i| base + i as f32 * 1e-3).collect()
    }

    fn sample(dir: &Path) -> Dataset {
        let mut train = Split::default();
        train.push(meta("sub1_smallbox_0"), &ramp(150, 0.0)).expect("push");
        train.push(meta("sub2_smallbox_1"), &ramp(100, 1.0)).expect("push");
        let mut test = Split::default();
        test.push(meta("sub16_smallbox_0"), &ramp(240, 2.0)).expect("push");
        let info = DatasetInfo { generator: "test".into(), seed: Some(7), split_rule: "subjects".into(), counts: HashMap::new() };
        Dataset::write(dir, info, &train, &test, &[("smallbox".into(), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".into())]).expect("write")
    }

    #[test]
    fn round_trip_keeps_frames_and_records() {
        let dir = tempfile::tempdir().expect("tempdir");
        let written = sample(dir.path());
        let back = Dataset::open(dir.path()).expect("open");
        assert_eq!(back.train, written.train);
        assert_eq!(back.test.sequences[0].len, 240);
        assert_eq!(back.train.frame(1, 3)[0], 1.0 + (3 * FRAME_DIM) as f32 * 1e-3);
        assert_eq!(back.info.counts["train"], 2);
        assert_eq!(back.find("sub16_smallbox_0").expect("found"), (SplitName::Test, 0));
        assert!(back.find("nope").is_err());
    }

    #[test]
    fn windows_stay_inside_sequences() {
        let dir = tempfile::tempdir().expect("tempdir");
        let ds = sample(dir.path());
        let w = ds.train.windows(WINDOW_LEN, WINDOW_STRIDE);
        assert_eq!(w, vec![Window { sequence: 0, start: 0, len: 120 }, Window { sequence: 0, start: 30, len: 120 }]);
        assert_eq!(ds.train.window_frames(w[1]).len(), 120 * FRAME_DIM);
        assert_eq!(ds.test.windows(WINDOW_LEN, WINDOW_STRIDE).len(), 5);
    }

    #[test]
    fn malformed_folders_give_clear_errors() {
        let dir = tempfile::tempdir().expect("tempdir");
        sample(dir.path());
        let test_file = dir.path().join("test.safetensors");
        let bytes = std::fs::read(&test_file).expect("read");
        std::fs::write(&test_file, &bytes[..bytes.len() / 2]).expect("truncate");
        let err = format!("{:#}", Dataset::open(dir.path()).expect_err("truncated"));
        assert!(err.contains("test.safetensors") && err.contains("truncated"), "{err}");
        std::fs::write(&test_file, &bytes).expect("restore");
        std::fs::remove_file(dir.path().join("objects/smallbox.obj")).expect("rm");
        let err = format!("{:#}", Dataset::open(dir.path()).expect_err("missing object"));
        assert!(err.contains("smallbox"), "{err}");
        let err = format!("{:#}", Dataset::open(&dir.path().join("absent")).expect_err("missing dir"));
        assert!(err.contains("does not exist"), "{err}");
        let mut bad = Split::default();
        assert!(bad.push(meta("x"), &[f32::NAN; FRAME_DIM]).is_err());
        assert!(bad.push(meta("x"), &[0.0; 10]).is_err());
    }
}
