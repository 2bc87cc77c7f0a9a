//! Physics environments on rapier: humanoid, world, PD control, observations, rewards, terminations,
//! parallel worlds.

pub mod config;
pub mod humanoid;
pub mod mjcf;
pub mod obs;
pub mod overlap;
pub mod pd;
pub mod reward;
pub mod runs;
pub mod start_sampler;
pub mod termination;
pub mod vec_env;
pub mod world;
