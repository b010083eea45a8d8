//! Phase-difference neuron: unbinding (phase subtraction `a - b`).
//!
//! # Semantics (Orchard, Furlong & Simone's `PhaseDiffPop`, discretised)
//!
//! A spike on `b` at step `n_b` starts a timer. A spike on `a` at step `n_a`
//! sets the target cycle position `D = (n_a - n_b) mod P` (the time since
//! the last `b`, i.e. `x_a - x_b mod P`). The neuron fires whenever the
//! cycle position `n mod P` equals `D`: at phase `(a - b) mod 1`, once per
//! cycle. Payload: the product of the latest `a` and `b` values (for unit
//! phasors `|a conj(b)| = |a||b|`).
//!
//! Orchard's version fires when the cycle clock is *past* `D` (`x > D`,
//! with a refractory flag until the cycle wraps), which emits a spurious
//! spike at `a`'s time in the first cycle; firing on equality removes it.
//!
//! # Transient
//!
//! Nothing is emitted until `a` has spiked after a first `b`. If `D` lies
//! after `a`'s position in the cycle the first output is in that same cycle,
//! otherwise in the next one. Afterwards the output is exact every cycle.

use crate::{whole_steps, NeuronModel, ParamError, StepCtx};

/// Phase-difference (unbinding) neuron; see the module docs.
#[derive(Debug, Clone)]
pub struct PhaseDiff {
    /// Cycle period (ms); a whole number of steps.
    pub period_ms: f64,
    steps: u64,
}

/// State of one [`PhaseDiff`] neuron.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseDiffState {
    /// Step of the last `b` spike (-1: none yet).
    pub last_b: f64,
    /// Value of the last `b` spike.
    pub b_value: f64,
    /// Target cycle position (-1: none yet).
    pub target: f64,
    /// Payload of the outputs.
    pub payload: f64,
}

impl Default for PhaseDiffState {
    fn default() -> Self {
        PhaseDiffState {
            last_b: -1.0,
            b_value: 0.0,
            target: -1.0,
            payload: 0.0,
        }
    }
}

impl PhaseDiff {
    /// A phase-difference neuron on a cycle of `period_ms`.
    pub fn new(period_ms: f64) -> Self {
        PhaseDiff {
            period_ms,
            steps: 0,
        }
    }
}

impl NeuronModel for PhaseDiff {
    type State = PhaseDiffState;
    const NAME: &'static str = "PhaseDiff";
    const STATE_VARS: &'static [&'static str] = &["last_b", "b_value", "target", "payload"];
    const CHANNELS: &'static [&'static str] = &["a", "b"];
    const PER_EVENT: bool = true;
    const EVENT_DRIVEN: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        self.steps = whole_steps("period_ms", self.period_ms, dt_ms)?;
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> PhaseDiffState {
        PhaseDiffState::default()
    }

    fn read(s: &PhaseDiffState, var: usize) -> f64 {
        match var {
            0 => s.last_b,
            1 => s.b_value,
            2 => s.target,
            _ => s.payload,
        }
    }

    fn write(s: &mut PhaseDiffState, var: usize, value: f64) {
        match var {
            0 => s.last_b = value,
            1 => s.b_value = value,
            2 => s.target = value,
            _ => s.payload = value,
        }
    }

    fn receive(
        &self,
        s: &mut PhaseDiffState,
        _index: usize,
        channel: usize,
        value: f64,
        ctx: &StepCtx,
    ) {
        if channel == 1 {
            s.last_b = ctx.step as f64;
            s.b_value = value;
        } else if s.last_b >= 0.0 {
            let elapsed = ctx.step - s.last_b as u64;
            s.target = (elapsed % self.steps) as f64;
            s.payload = value * s.b_value;
        }
    }

    fn step(&self, s: &mut PhaseDiffState, _index: usize, _u: f64, ctx: &StepCtx) -> Option<f64> {
        if s.target >= 0.0 && (ctx.step % self.steps) as f64 == s.target {
            Some(s.payload)
        } else {
            None
        }
    }

    fn next_spike(&self, s: &PhaseDiffState, _index: usize, from: u64) -> Option<u64> {
        crate::phase::next_at_target(s.target, from, self.steps)
    }
}
