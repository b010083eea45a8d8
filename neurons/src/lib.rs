//! Neuron models for the spikemap simulator.
//!
//! One file per model, each with its parameters (units in field names), its
//! state, an exact update for one step and the documented equations.
#![warn(missing_docs)]
