//! The contact-aware tracking policy: actor-critic MLPs on the GPU engine (`policy`), its
//! exploration noise (`noise`), the PPO loss (`loss`), GAE (`gae`), the training loop with
//! checkpoints (`train`), deterministic tracking of reference motions into dataset folders
//! (`track`) and the parity file formats (`parity`).

pub mod gae;
pub mod loss;
pub mod noise;
pub mod policy;
pub mod session;
pub mod track;
pub mod train;
pub mod parity;
