//! Diffusion of key actions: noise schedules and DDPM training loss and ancestral sampling on the GPU.

pub mod schedule;
