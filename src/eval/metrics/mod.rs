//! Every metric of METRICS.md: generation (condition matching, human motion, interaction,
//! difference from GT), physical consistency, and tracking. Distances in millimetres unless a name
//! says otherwise; inputs are decoded 220-float frames (`motion::features::Frame`).

pub mod feet;
pub mod generation;
pub mod hands;
pub mod tracking;

pub use feet::{floor_height_m, foot_sliding};
pub use generation::{generation_metrics, physical_metrics, GenerationMetrics, PhysicalMetrics};
pub use hands::{contact_labels, hand_penetration_mm, EvalObject};
pub use tracking::{summarize_tracking, tracking_metrics, TrackingMetrics, TrackingSummary};

use anyhow::{Context, Result};
use serde::{de::DeserializeOwned, Serialize};

/// Field-wise mean of metric records over sequences: every numeric field is averaged (fields that
/// are not numbers are taken from the first record). `None` for an empty list.
pub fn mean_of<T: Serialize + DeserializeOwned>(items: &[T]) -> Result<Option<T>> {
    let Some(first) = items.first() else { return Ok(None) };
    let mut out = serde_json::to_value(first)?;
    let maps: Vec<serde_json::Value> = items.iter().map(serde_json::to_value).collect::<Result<_, _>>()?;
    if let serde_json::Value::Object(fields) = &mut out {
        for (key, value) in fields.iter_mut() {
            if value.is_number() {
                let sum: f64 = maps.iter().filter_map(|m| m.get(key).and_then(serde_json::Value::as_f64)).sum();
                *value = serde_json::json!(sum / items.len() as f64);
            }
        }
    }
    serde_json::from_value(out).context("averaged metrics no longer fit their record").map(Some)
}
