//! Poisson spike source.
//!
//! # Rule
//!
//! Neuron `i` fires in a step with probability `p_i = rate_i dt` (rate in
//! Hz, dt in s), drawn from the engine's seeded per-neuron random stream:
//! a Bernoulli approximation of a Poisson process of rate `rate_i`, exact
//! in the limit `rate dt << 1` (at most one spike per step). The rate is a
//! state variable, so it can be set per neuron.

use crate::{require_non_negative, NeuronModel, ParamError, StepCtx};

/// Poisson spike source; see the module docs.
#[derive(Debug, Clone)]
pub struct PoissonSource {
    /// Initial rate of every neuron (Hz).
    pub rate_hz: f64,
    dt_s: f64,
}

/// State of one [`PoissonSource`] neuron.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PoissonState {
    /// Firing rate (Hz).
    pub rate_hz: f64,
}

impl PoissonSource {
    /// Sources firing at `rate_hz`.
    pub fn new(rate_hz: f64) -> Self {
        PoissonSource { rate_hz, dt_s: 0.0 }
    }
}

impl NeuronModel for PoissonSource {
    type State = PoissonState;
    const NAME: &'static str = "PoissonSource";
    const STATE_VARS: &'static [&'static str] = &["rate_hz"];
    const CHANNELS: &'static [&'static str] = &[];
    const USES_RANDOM: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        require_non_negative("rate_hz", self.rate_hz)?;
        self.dt_s = dt_ms * 1e-3;
        if self.rate_hz * self.dt_s > 1.0 {
            return Err(ParamError::new(
                "rate_hz",
                format!("rate x dt must be <= 1, got {}", self.rate_hz * self.dt_s),
            ));
        }
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> PoissonState {
        PoissonState {
            rate_hz: self.rate_hz,
        }
    }

    fn read(s: &PoissonState, _var: usize) -> f64 {
        s.rate_hz
    }

    fn write(s: &mut PoissonState, _var: usize, value: f64) {
        s.rate_hz = value;
    }

    fn receive(&self, _s: &mut PoissonState, _i: usize, _c: usize, _v: f64, _ctx: &StepCtx) {}

    #[inline]
    fn step(
        &self,
        s: &mut PoissonState,
        _index: usize,
        uniform: f64,
        _ctx: &StepCtx,
    ) -> Option<f64> {
        if uniform < s.rate_hz * self.dt_s {
            Some(1.0)
        } else {
            None
        }
    }
}
