//! Parameters of the spiking mapper.

use crate::error::{require_non_negative, require_positive, require_probability, Error, Result};
use crate::mapper::vsa_ogm::VsaOgmConfig;
use crate::snn::MAX_SIGNIFICANT_BITS;

/// Largest steps per cycle: delays are `u16` steps and a readout needs one
/// cycle of delay range.
pub const MAX_STEPS_PER_CYCLE: u64 = 16_384;
/// Largest readout window (cycles).
pub const MAX_READOUT_CYCLES: u64 = 4096;
/// Largest number of presentation slots per tile encoder.
pub const MAX_POINTS_PER_CYCLE: usize = 64;
/// Most hops of a relay chain that builds a one-cycle delay from delays of
/// at most `max_delay_steps` (each hop adds relay neurons for every
/// neuron of the source population).
pub const MAX_DELAY_HOPS: u64 = 8;

/// Parameters of [`super::SpikingVsaOgm`]: the exact mapper's parameters
/// (the same axes for the same seed) plus the spiking knobs.
///
/// The hardware knobs (`payload_bits`, `weight_bits`, `max_delay_steps`)
/// default to 0, which changes nothing: full f64 payloads and weights, and
/// any delay a synapse needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpikingVsaOgmConfig {
    /// The VSA-OGM parameters (dimension, length scale, tiles, entropy
    /// radii, seed of the axes and of the noise).
    pub vsa: VsaOgmConfig,
    /// Steps per cycle `P` (phase resolution `2 pi / P`), 4..=16384.
    pub steps_per_cycle: u64,
    /// Readout window `W` in cycles (>= 1): the memories are relayed for
    /// `W` cycles with fresh noise each, and the readout counts for `W P`
    /// steps.
    pub readout_cycles: u64,
    /// Time step (ms); the cycle period is `P dt`.
    pub dt_ms: f64,
    /// Spike-time jitter (ms, uniform in `[-j, j]`, rounded to steps per
    /// spike) on the binding and memory spikes; below `P dt / 2`.
    pub jitter_ms: f64,
    /// Probability that a binding or memory spike is lost.
    pub drop_prob: f64,
    /// Points each tile's encoder takes per cycle (>= 1).
    pub points_per_cycle: usize,
    /// Significant bits of graded spike payloads (0: f64): the point
    /// coordinates and the memory amplitudes.
    pub payload_bits: u8,
    /// Significant bits of synaptic weights (0: f64): the memory kicks and
    /// the readout weights.
    pub weight_bits: u8,
    /// Longest synaptic delay in steps (0: no limit). The one-cycle delays
    /// (`P` steps) of the encoder are then built from chains of
    /// [`Relay`](crate::snn::Relay) neurons, each hop at most this long
    /// ([`MAX_DELAY_HOPS`] hops at most); the relays pass spikes on
    /// exactly, so the maps do not change, the spike and event counts do.
    pub max_delay_steps: u64,
    /// Keep every spike of the last update and readout (for rasters).
    pub record_spikes: bool,
}

impl Default for SpikingVsaOgmConfig {
    /// The exact mapper's defaults with `P = 256`, `W = 4`, `dt = 0.1 ms`,
    /// no noise, one point per cycle per tile, full precision.
    fn default() -> Self {
        SpikingVsaOgmConfig::from_exact(VsaOgmConfig::default())
    }
}

impl SpikingVsaOgmConfig {
    /// The default spiking knobs on top of an exact mapper's parameters.
    pub fn from_exact(vsa: VsaOgmConfig) -> Self {
        SpikingVsaOgmConfig {
            vsa,
            steps_per_cycle: 256,
            readout_cycles: 4,
            dt_ms: 0.1,
            jitter_ms: 0.0,
            drop_prob: 0.0,
            points_per_cycle: 1,
            payload_bits: 0,
            weight_bits: 0,
            max_delay_steps: 0,
            record_spikes: false,
        }
    }

    /// The cycle period `P dt` (ms).
    pub fn period_ms(&self) -> f64 {
        self.steps_per_cycle as f64 * self.dt_ms
    }

    /// Hops of the relay chain that makes a one-cycle delay (1: a direct
    /// synapse, no relay).
    pub fn delay_hops(&self) -> u64 {
        match self.max_delay_steps {
            0 => 1,
            m => self.steps_per_cycle.div_ceil(m),
        }
    }

    /// The largest jitter in whole steps.
    pub fn jitter_steps(&self) -> u64 {
        (self.jitter_ms / self.dt_ms).round() as u64
    }

    /// Checks the spiking knobs (the VSA parameters are checked by the
    /// exact mapper's constructor).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the first bad knob.
    pub fn validate(&self) -> Result<()> {
        let p = self.steps_per_cycle;
        if !(4..=MAX_STEPS_PER_CYCLE).contains(&p) {
            return Err(Error::param(
                "steps_per_cycle",
                format!("must lie in 4..={MAX_STEPS_PER_CYCLE}, got {p}"),
            ));
        }
        if self.readout_cycles == 0 || self.readout_cycles > MAX_READOUT_CYCLES {
            return Err(Error::param(
                "readout_cycles",
                format!(
                    "must lie in 1..={MAX_READOUT_CYCLES}, got {}",
                    self.readout_cycles
                ),
            ));
        }
        if self.points_per_cycle == 0 || self.points_per_cycle > MAX_POINTS_PER_CYCLE {
            return Err(Error::param(
                "points_per_cycle",
                format!(
                    "must lie in 1..={MAX_POINTS_PER_CYCLE}, got {}",
                    self.points_per_cycle
                ),
            ));
        }
        require_positive("dt_ms", self.dt_ms)?;
        require_non_negative("jitter_ms", self.jitter_ms)?;
        require_probability("drop_prob", self.drop_prob)?;
        // Saturating: a jitter of 1e300 ms is refused, not an overflow.
        if self.jitter_steps().saturating_mul(2) >= p {
            return Err(Error::param(
                "jitter_ms",
                format!(
                    "must round to fewer than P / 2 = {} steps of {} ms, got {} ms",
                    p / 2,
                    self.dt_ms,
                    self.jitter_ms
                ),
            ));
        }
        if self.delay_hops() > MAX_DELAY_HOPS {
            return Err(Error::param(
                "max_delay_steps",
                format!(
                    "must be 0 (no limit) or at least P / {MAX_DELAY_HOPS} = {} steps (a \
                     one-cycle delay takes at most {MAX_DELAY_HOPS} relay hops), got {}",
                    p.div_ceil(MAX_DELAY_HOPS),
                    self.max_delay_steps
                ),
            ));
        }
        if self.delay_hops() > 1 && self.jitter_steps() >= self.max_delay_steps {
            return Err(Error::param(
                "jitter_ms",
                format!(
                    "must round to fewer than max_delay_steps = {} steps (a relay hop's delay \
                     bounds the jitter), got {} ms",
                    self.max_delay_steps, self.jitter_ms
                ),
            ));
        }
        for (name, bits) in [
            ("payload_bits", self.payload_bits),
            ("weight_bits", self.weight_bits),
        ] {
            if bits > MAX_SIGNIFICANT_BITS {
                return Err(Error::param(
                    name,
                    format!("must lie in 0..={MAX_SIGNIFICANT_BITS}, got {bits}"),
                ));
            }
        }
        Ok(())
    }
}
