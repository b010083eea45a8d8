//! Environment dynamics, free of Python, so that a Rust user can run the
//! same environments the gymnasium classes in `spikemap.envs` wrap.
//!
//! * [`mars`]: the MarsExplorer grid world (exploration of an unknown
//!   square map with a 360-degree LiDAR).
//! * [`racecar`]: a 2-D F1TENTH-style race car with a 1080-beam LiDAR on
//!   ROS map_server or procedural tracks.

pub mod mars;
pub mod racecar;

pub use mars::{level_size, Action, LayoutKind, MarsConfig, MarsExplorer, MarsReward, StepOutcome};
