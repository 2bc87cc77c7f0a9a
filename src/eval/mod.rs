//! Evaluation: every metric of METRICS.md and the report tables.

pub mod metrics;
