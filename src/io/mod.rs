//! Output formats: MCAP (Foxglove scenes), PNG rendering, configuration.

pub mod foxglove;
pub mod mcap;
pub mod view;
