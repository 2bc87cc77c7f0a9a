//! Per-dispatch timing for `hoi-gpu bench profile`. While a profile is open, every dispatch is
//! submitted alone and waited for, so its wall time is its own (plus one submit-and-wait, the
//! same for every dispatch; the bench reports the unprofiled step beside the sum). Work recorded
//! outside dispatches (copies, clears) is flushed untimed before each dispatch.

use std::time::Instant;

/// One timed dispatch.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct DispatchRecord {
    /// Shader entry point.
    pub kernel: &'static str,
    /// The first words of its uniform parameters (for matmuls: M, N, K, batch): the shape.
    pub params: Vec<u32>,
    pub workgroups: [u32; 3],
    /// Bytes of the buffers it binds (an upper bound on the bytes it moves: pooled buffers can be
    /// larger than their tensors).
    pub bytes: u64,
    /// Floating-point operations, where the op knows them (matmuls: 2·M·N·K·batch).
    pub flops: Option<f64>,
    pub seconds: f64,
}

/// Words of the uniform kept in a record.
const PARAM_WORDS: usize = 4;

/// An open profile: the records so far.
#[derive(Default)]
pub(crate) struct Profile {
    pub(crate) records: Vec<DispatchRecord>,
}

/// What a dispatch about to be timed is.
pub(crate) struct PendingRecord {
    pub(crate) kernel: &'static str,
    pub(crate) params: Vec<u32>,
    pub(crate) workgroups: [u32; 3],
    pub(crate) bytes: u64,
    pub(crate) flops: Option<f64>,
    pub(crate) started: Instant,
}

impl PendingRecord {
    pub(crate) fn new(kernel: &'static str, params: &[u8], workgroups: [u32; 3], bytes: u64, flops: Option<f64>) -> PendingRecord {
        let params = params.chunks_exact(4).take(PARAM_WORDS).map(|w| u32::from_le_bytes([w[0], w[1], w[2], w[3]])).collect();
        PendingRecord { kernel, params, workgroups, bytes, flops, started: Instant::now() }
    }

    pub(crate) fn finish(self) -> DispatchRecord {
        DispatchRecord { kernel: self.kernel, params: self.params, workgroups: self.workgroups, bytes: self.bytes, flops: self.flops, seconds: self.started.elapsed().as_secs_f64() }
    }
}
