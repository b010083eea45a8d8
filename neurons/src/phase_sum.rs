//! Phase-sum neuron: binding of two phase-coded inputs (phase addition).
//!
//! # Semantics (Orchard, Furlong & Simone's `PhaseSumPop`, discretised)
//!
//! Inputs `a` and `b` each spike once per cycle of `P` steps, at cycle
//! positions `x_a` and `x_b`. The first input of a pair stores its cycle
//! position `x_1`; the second input, arriving at step `n_2`, starts a
//! count-down of `x_1` steps; the neuron fires at step `n_2 + x_1`, i.e. at
//! cycle position `(x_a + x_b) mod P`: phase `(a + b) mod 1`. The count-down
//! is exact in steps (Orchard's version integrates `dq/dt = -1/T`).
//! The two channels play the same role (binding commutes). The payload is
//! the product of the two inputs' values (weight x payload), so magnitudes
//! multiply as in the phasor product.
//!
//! Order: inputs are handled per event (the handler reads the state), in
//! the engine's delivery order; an input arriving while a count-down runs
//! starts a new pair.
//!
//! # Transient
//!
//! The first output appears `x_1` steps after the second input of the first
//! pair: in the first cycle in which both inputs have spiked, or (when
//! `a + b >= 1`) early in the next one. There are no spurious spikes; the
//! output is exact from the first spike on, provided the inputs keep their
//! phases.

use crate::{whole_steps, NeuronModel, ParamError, StepCtx};

/// Phase-sum (binding) neuron; see the module docs.
#[derive(Debug, Clone)]
pub struct PhaseSum {
    /// Cycle period (ms); a whole number of steps.
    pub period_ms: f64,
    steps: u64,
}

/// State of one [`PhaseSum`] neuron.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseSumState {
    /// Cycle position of the first input of the pending pair (-1: none).
    pub stored: f64,
    /// Value of the first input.
    pub stored_value: f64,
    /// Step at which to fire (-1: no count-down running).
    pub fire_at: f64,
    /// Payload of the pending output.
    pub payload: f64,
}

impl Default for PhaseSumState {
    fn default() -> Self {
        PhaseSumState {
            stored: -1.0,
            stored_value: 0.0,
            fire_at: -1.0,
            payload: 0.0,
        }
    }
}

impl PhaseSum {
    /// A phase-sum neuron on a cycle of `period_ms`.
    pub fn new(period_ms: f64) -> Self {
        PhaseSum {
            period_ms,
            steps: 0,
        }
    }

    /// Steps per cycle (valid after `prepare`).
    pub fn steps_per_cycle(&self) -> u64 {
        self.steps
    }
}

impl NeuronModel for PhaseSum {
    type State = PhaseSumState;
    const NAME: &'static str = "PhaseSum";
    const STATE_VARS: &'static [&'static str] = &["stored", "stored_value", "fire_at", "payload"];
    const CHANNELS: &'static [&'static str] = &["a", "b"];
    const PER_EVENT: bool = true;
    const EVENT_DRIVEN: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        self.steps = whole_steps("period_ms", self.period_ms, dt_ms)?;
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> PhaseSumState {
        PhaseSumState::default()
    }

    fn read(s: &PhaseSumState, var: usize) -> f64 {
        match var {
            0 => s.stored,
            1 => s.stored_value,
            2 => s.fire_at,
            _ => s.payload,
        }
    }

    fn write(s: &mut PhaseSumState, var: usize, value: f64) {
        match var {
            0 => s.stored = value,
            1 => s.stored_value = value,
            2 => s.fire_at = value,
            _ => s.payload = value,
        }
    }

    fn receive(
        &self,
        s: &mut PhaseSumState,
        _index: usize,
        _channel: usize,
        value: f64,
        ctx: &StepCtx,
    ) {
        let x = crate::phase::cycle_position(ctx.step, self.steps) as f64;
        if s.stored < 0.0 {
            s.stored = x;
            s.stored_value = value;
        } else {
            s.fire_at = ctx.step as f64 + s.stored;
            s.payload = s.stored_value * value;
            s.stored = -1.0;
        }
    }

    fn step(&self, s: &mut PhaseSumState, _index: usize, _u: f64, ctx: &StepCtx) -> Option<f64> {
        if s.fire_at >= 0.0 && s.fire_at == ctx.step as f64 {
            s.fire_at = -1.0;
            Some(s.payload)
        } else {
            None
        }
    }

    fn next_spike(&self, s: &PhaseSumState, _index: usize, from: u64) -> Option<u64> {
        (s.fire_at >= from as f64).then_some(s.fire_at as u64)
    }
}
