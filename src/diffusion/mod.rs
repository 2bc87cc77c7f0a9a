//! Diffusion of key actions: noise schedules, DDPM (x0-prediction training loss, ancestral
//! sampling), and the conditioned key-action generator: token layout (`tokens`), conditions S,
//! mask and BPS (`condition`), training samples (`samples`), the model (`generator`), sampling
//! (`sampler`: DDPM 1000 / respaced / DDIM) and decoding to dense motion, window by window
//! (`generate`).

pub mod condition;
pub mod ddpm;
pub mod generate;
pub mod generator;
pub mod sampler;
pub mod samples;
pub mod schedule;
pub mod tokens;
