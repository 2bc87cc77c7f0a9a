//! End-to-end runs built from the other stages: baselines, the demo pipeline, generator training.

pub mod ablation;
pub mod baseline;
pub mod demo;
pub mod demo_models;
pub mod eval_generator;
pub mod finetune;
pub mod generate;
pub mod infer;
pub mod method;
pub mod pair;
pub mod physics;
pub mod report;
pub mod train_generator;
