//! Output formats: MCAP (Foxglove scenes), PNG rendering, configuration.

pub mod font;
pub mod foxglove;
pub mod mcap;
pub mod plot;
pub mod render;
pub mod view;
