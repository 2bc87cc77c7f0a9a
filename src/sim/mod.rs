//! Physics environments on rapier: humanoid, world, PD control, observations, rewards, terminations,
//! parallel worlds.

pub mod config;
pub mod obs;
pub mod reward;
pub mod termination;
