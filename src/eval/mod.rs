//! Evaluation: every metric of METRICS.md, dataset-level evaluation, the quality measure of
//! ground-truth data (`hoi-gpu data check`), and the report tables.

pub mod dataset_eval;
pub mod dataset_quality;
pub mod metrics;
pub mod report;
