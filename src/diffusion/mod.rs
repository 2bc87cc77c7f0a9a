//! Diffusion of key actions: noise schedules and DDPM (x0-prediction training loss, ancestral
//! sampling on the GPU with many steps per submit).

pub mod ddpm;
pub mod schedule;
