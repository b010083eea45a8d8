//! Phase-multiplication neuron: fractional binding (phase x alpha).
//!
//! # Semantics (Orchard, Furlong & Simone's `PhaseMultPop`, discretised)
//!
//! An input spike at cycle position `x` is read as its signed value
//! `s = x` if `2x < P`, else `x - P` (the principal phase in `[-1/2, 1/2)`
//! cycles; see [`crate::phase`]). The target position is
//! `round(alpha s) mod P` (rounded half away from zero), and the neuron
//! fires whenever the cycle position equals it: at phase
//! `(alpha signed(phi)) mod 1`. Example: phase 0.9 is -0.1, times 2.5 is
//! -0.25, so the output is at phase 0.75. The result depends on the signed
//! convention whenever alpha is not an integer (0.9 and -0.1 are the same
//! phase but 2.25 != -0.25 mod 1).
//! Payload: `|value|^alpha` (the magnitude of `z^alpha`).
//!
//! Orchard's version fires when a signed clock is past the target, which
//! emits a spurious spike at the input time in the first cycle; firing on
//! equality removes it.
//!
//! # Transient
//!
//! The first output comes at the first time the cycle position reaches the
//! target after the first input: in the input's cycle if the target lies
//! after the input position, else in the next cycle. A change of the input
//! phase takes effect at the next input spike.

use crate::{
    phase::signed_position, require_finite, whole_steps, NeuronModel, ParamError, StepCtx,
};

/// Fractional-binding neuron; see the module docs.
#[derive(Debug, Clone)]
pub struct PhaseMult {
    /// Cycle period (ms); a whole number of steps.
    pub period_ms: f64,
    /// The exponent alpha.
    pub alpha: f64,
    steps: u64,
}

/// State of one [`PhaseMult`] neuron.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseMultState {
    /// Target cycle position (-1: no input yet).
    pub target: f64,
    /// Payload of the outputs.
    pub payload: f64,
}

impl Default for PhaseMultState {
    fn default() -> Self {
        PhaseMultState {
            target: -1.0,
            payload: 0.0,
        }
    }
}

impl PhaseMult {
    /// A fractional-binding neuron with exponent `alpha`.
    pub fn new(period_ms: f64, alpha: f64) -> Self {
        PhaseMult {
            period_ms,
            alpha,
            steps: 0,
        }
    }
}

impl NeuronModel for PhaseMult {
    type State = PhaseMultState;
    const NAME: &'static str = "PhaseMult";
    const STATE_VARS: &'static [&'static str] = &["target", "payload"];
    const CHANNELS: &'static [&'static str] = &["in"];
    const PER_EVENT: bool = true;
    const EVENT_DRIVEN: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        require_finite("alpha", self.alpha)?;
        self.steps = whole_steps("period_ms", self.period_ms, dt_ms)?;
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> PhaseMultState {
        PhaseMultState::default()
    }

    fn read(s: &PhaseMultState, var: usize) -> f64 {
        if var == 0 {
            s.target
        } else {
            s.payload
        }
    }

    fn write(s: &mut PhaseMultState, var: usize, value: f64) {
        if var == 0 {
            s.target = value
        } else {
            s.payload = value
        }
    }

    fn receive(
        &self,
        s: &mut PhaseMultState,
        _index: usize,
        _channel: usize,
        value: f64,
        ctx: &StepCtx,
    ) {
        let signed = signed_position(ctx.step, self.steps) as f64;
        let scaled = (self.alpha * signed).round() as i64;
        s.target = scaled.rem_euclid(self.steps as i64) as f64;
        s.payload = value.abs().powf(self.alpha);
    }

    fn step(&self, s: &mut PhaseMultState, _index: usize, _u: f64, ctx: &StepCtx) -> Option<f64> {
        if s.target >= 0.0 && (ctx.step % self.steps) as f64 == s.target {
            Some(s.payload)
        } else {
            None
        }
    }

    fn next_spike(&self, s: &PhaseMultState, _index: usize, from: u64) -> Option<u64> {
        crate::phase::next_at_target(s.target, from, self.steps)
    }
}
