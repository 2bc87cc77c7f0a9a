//! Output formats: MCAP (Foxglove scenes), PNG rendering, configuration.
