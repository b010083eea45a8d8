//! Environment dynamics, free of Python, so that a Rust user can run the
//! same environments the gymnasium classes in `spikemap.envs` wrap.
//!
//! * [`mars`]: the MarsExplorer grid world (exploration of an unknown
//!   square map with a 360-degree LiDAR).

pub mod mars;

pub use mars::{level_size, Action, MarsConfig, MarsExplorer, MarsReward, StepOutcome};
