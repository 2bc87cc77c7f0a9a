//! Physics environments on rapier: humanoid, world, PD control, observations, rewards, terminations,
//! parallel worlds.
