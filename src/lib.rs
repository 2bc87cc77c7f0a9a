//! hoi-gpu: physically realistic whole-body human-object interaction generation (SimGenHOI).
//!
//! Stages, each in its own module, in data-path order (a stage depends only on those above it):
//! `gpu` <- `nn` <- `diffusion` (DiT denoiser, schedules, DDPM); `text` (prompt encoders); `motion`, `geometry` <- `data` <- `sim`; `eval` and `io` read all of them.

pub mod atomic_file;
pub mod bench;
pub mod data;
pub mod diffusion;
pub mod eval;
pub mod geometry;
pub mod gpu;
pub mod io;
pub mod motion;
pub mod nn;
pub mod pipeline;
pub mod rl;
pub mod rng;
pub mod sim;
pub mod text;
