//! Physics environments on rapier: humanoid, world, PD control, observations, rewards, terminations,
//! parallel worlds.

pub mod humanoid;
pub mod mjcf;
pub mod pd;
pub mod world;
