//! Evaluation: every metric of METRICS.md, dataset-level evaluation, and the report tables.

pub mod dataset_eval;
pub mod metrics;
pub mod report;
