//! Periodic phase generator: one spike per cycle at a given phase.
//!
//! # Rule
//!
//! Neuron `i` has a cycle position `x_i = round(phi_i P) mod P` (phase
//! `phi_i` in cycles, `P = period / dt` steps) and a payload `r_i`. It
//! fires at every step `n` with `n mod P == x_i` inside the active window
//! `[start, stop)` (in steps). A neuron whose position is negative or whose
//! payload is 0 is silent (Orchard's `GenerateSP` silences small
//! magnitudes the same way). Both are state variables, so a phasor vector
//! can be changed between runs.
//!
//! A phasor `r e^{i 2 pi phi}` is thus the spike train at phase `phi` with
//! graded payload `r`.

use crate::{
    phase::phase_to_position, require_finite, require_non_negative, whole_steps, NeuronModel,
    ParamError, StepCtx,
};

/// Periodic phase generator; see the module docs.
#[derive(Debug, Clone)]
pub struct PeriodicSource {
    /// Cycle period (ms); a whole number of steps.
    pub period_ms: f64,
    /// Phase of each neuron, in cycles (any real; taken mod 1).
    pub phases: Vec<f64>,
    /// Payload of each neuron's spikes (empty: all 1).
    pub payloads: Vec<f64>,
    /// Start of the active window (ms).
    pub start_ms: f64,
    /// End of the active window (ms; `f64::INFINITY`: never stops).
    pub stop_ms: f64,
    steps: u64,
    start_step: u64,
    stop_step: u64,
}

/// State of one [`PeriodicSource`] neuron.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PeriodicState {
    /// Cycle position in steps (`[0, P)`; negative: silent).
    pub position: f64,
    /// Spike payload (0: silent).
    pub payload: f64,
}

impl PeriodicSource {
    /// Sources at `phases` (cycles) with unit payloads, always active.
    pub fn new(period_ms: f64, phases: Vec<f64>) -> Self {
        PeriodicSource {
            period_ms,
            phases,
            payloads: Vec::new(),
            start_ms: 0.0,
            stop_ms: f64::INFINITY,
            steps: 0,
            start_step: 0,
            stop_step: u64::MAX,
        }
    }

    /// Sets the per-neuron payloads (graded magnitudes).
    pub fn with_payloads(mut self, payloads: Vec<f64>) -> Self {
        self.payloads = payloads;
        self
    }

    /// Restricts firing to `[start_ms, stop_ms)`.
    pub fn active_between(mut self, start_ms: f64, stop_ms: f64) -> Self {
        self.start_ms = start_ms;
        self.stop_ms = stop_ms;
        self
    }

    /// Steps per cycle (valid after `prepare`).
    pub fn steps_per_cycle(&self) -> u64 {
        self.steps
    }
}

impl NeuronModel for PeriodicSource {
    type State = PeriodicState;
    const NAME: &'static str = "PeriodicSource";
    const STATE_VARS: &'static [&'static str] = &["position", "payload"];
    const CHANNELS: &'static [&'static str] = &[];
    const EVENT_DRIVEN: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        self.steps = whole_steps("period_ms", self.period_ms, dt_ms)?;
        if self.phases.iter().any(|p| !p.is_finite()) {
            return Err(ParamError::new("phases", "must all be finite"));
        }
        if !self.payloads.is_empty() && self.payloads.len() != self.phases.len() {
            return Err(ParamError::new(
                "payloads",
                format!(
                    "has {} entries for {} phases",
                    self.payloads.len(),
                    self.phases.len()
                ),
            ));
        }
        if self.payloads.iter().any(|p| !p.is_finite()) {
            return Err(ParamError::new("payloads", "must all be finite"));
        }
        require_non_negative("start_ms", self.start_ms)?;
        if self.stop_ms.is_nan() || self.stop_ms < self.start_ms {
            return Err(ParamError::new(
                "stop_ms",
                format!("must be >= start_ms, got {}", self.stop_ms),
            ));
        }
        if self.stop_ms.is_finite() {
            require_finite("stop_ms", self.stop_ms)?;
        }
        // A window edge rounds to the nearest step.
        self.start_step = (self.start_ms / dt_ms).round() as u64;
        self.stop_step = if self.stop_ms.is_infinite() {
            u64::MAX
        } else {
            (self.stop_ms / dt_ms).round() as u64
        };
        Ok(())
    }

    fn fixed_len(&self) -> Option<usize> {
        Some(self.phases.len())
    }

    fn initial_state(&self, index: usize) -> PeriodicState {
        PeriodicState {
            position: phase_to_position(self.phases[index], self.steps) as f64,
            payload: self.payloads.get(index).copied().unwrap_or(1.0),
        }
    }

    fn read(s: &PeriodicState, var: usize) -> f64 {
        if var == 0 {
            s.position
        } else {
            s.payload
        }
    }

    fn write(s: &mut PeriodicState, var: usize, value: f64) {
        if var == 0 {
            s.position = value
        } else {
            s.payload = value
        }
    }

    fn receive(&self, _s: &mut PeriodicState, _i: usize, _c: usize, _v: f64, _ctx: &StepCtx) {}

    #[inline]
    fn step(&self, s: &mut PeriodicState, _index: usize, _u: f64, ctx: &StepCtx) -> Option<f64> {
        let n = ctx.step;
        if n >= self.start_step
            && n < self.stop_step
            && s.payload != 0.0
            && s.position >= 0.0
            && (n % self.steps) as f64 == s.position
        {
            Some(s.payload)
        } else {
            None
        }
    }

    fn next_spike(&self, s: &PeriodicState, _index: usize, from: u64) -> Option<u64> {
        if s.payload == 0.0 || s.position < 0.0 || s.position >= self.steps as f64 {
            return None;
        }
        let from = from.max(self.start_step);
        let n = crate::phase::next_at_position(from, s.position as u64, self.steps);
        // A non-integer position never matches a step.
        (n < self.stop_step && s.position.fract() == 0.0).then_some(n)
    }
}
