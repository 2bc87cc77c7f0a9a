//! End-to-end runs built from the other stages: baselines and the demo pipeline.

pub mod baseline;
pub mod demo;
pub mod physics;
pub mod report;
