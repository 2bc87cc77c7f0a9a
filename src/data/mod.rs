//! Interaction data: the dataset folder format, the procedural generator, OMOMO import.

pub mod dataset;
pub mod synth;
pub mod omomo;
