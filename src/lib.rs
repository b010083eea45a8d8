//! # spikemap
//!
//! A spiking-neural-network simulator backend on which hyperdimensional
//! occupancy grid mapping (VSA-OGM) runs as populations of phase-coded
//! spiking neurons, side by side with the exact-arithmetic VSA-OGM reference
//! and Bayesian Hilbert Maps.
//!
//! * [`vsa`]: the FHRR / spatial-semantic-pointer algebra.
//! * [`geometry`]: LiDAR scans to labelled points; the world grid.
//! * [`mapper`]: the [`mapper::Mapper`] trait and the mappers.
//! * [`envs`]: environment dynamics (MarsExplorer).
//! * [`scene`]: synthetic scenes with exact ground truth.
//! * [`metrics`]: ROC AUC, Pearson r.
//! * [`persist`]: the versioned state-file format.
//! * [`snn`]: the spiking simulator engine (populations, projections, run loop).
#![warn(missing_docs)]

pub mod envs;
pub mod error;
pub mod geometry;
pub mod mapper;
pub mod metrics;
pub mod parallel;
pub mod persist;
pub mod rng;
pub mod scene;
pub mod simd;
pub mod snn;
pub mod vsa;

pub use error::{Error, Result};
