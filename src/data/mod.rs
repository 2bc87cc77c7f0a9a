//! Interaction data: the dataset folder format, the procedural generator, OMOMO import.

pub mod dataset;
pub mod omomo;
pub mod synth;
