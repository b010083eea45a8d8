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

    /// The same test as [`step`](NeuronModel::step), over the columns
    /// directly: the step's position in the cycle is computed once, not per
    /// neuron.
    fn step_columns(
        &self,
        cols: &mut [&mut [f64]],
        _inputs: &mut [&mut [f64]],
        _uniforms: &[f64],
        first: usize,
        len: usize,
        ctx: &StepCtx,
        spikes: &mut Vec<(u32, f64)>,
    ) {
        let n = ctx.step;
        if n < self.start_step || n >= self.stop_step {
            return;
        }
        let now = (n % self.steps) as f64;
        let [position, payload] = cols else {
            unreachable!("PeriodicSource has two state columns")
        };
        for (j, (&x, &p)) in position[..len].iter().zip(&payload[..len]).enumerate() {
            if x == now && p != 0.0 && x >= 0.0 {
                spikes.push(((first + j) as u32, p));
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_column_loop_fires_the_per_neuron_steps_spikes() {
        // 8 steps a cycle, active in steps [3, 20).
        let phases = vec![0.0, 0.25, 0.5, 0.875, 0.25, 0.5];
        let mut model = PeriodicSource::new(0.8, phases)
            .with_payloads(vec![1.0, 0.5, 0.0, 2.0, -1.5, 3.0])
            .active_between(0.3, 2.0);
        model.prepare(0.1).unwrap();
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(), Vec::new()];
        for i in 0..6 {
            let s = model.initial_state(i);
            cols[0].push(s.position);
            cols[1].push(s.payload);
        }
        // A negative, a non-integer and an out-of-cycle position.
        cols[0].extend([-1.0, 2.5, 9.0]);
        cols[1].extend([1.0, 1.0, 1.0]);
        let (mut fired, mut total) = (0, 0);
        for step in 0..24 {
            let ctx = StepCtx { step, dt_ms: 0.1 };
            let mut expected = Vec::new();
            for (j, (&position, &payload)) in cols[0].iter().zip(&cols[1]).enumerate() {
                let mut s = PeriodicState { position, payload };
                if let Some(p) = model.step(&mut s, j, 0.0, &ctx) {
                    expected.push((j as u32 + 10, p));
                }
            }
            let mut got = Vec::new();
            let mut refs: Vec<&mut [f64]> = cols.iter_mut().map(|c| c.as_mut_slice()).collect();
            model.step_columns(&mut refs, &mut [], &[], 10, 9, &ctx, &mut got);
            assert_eq!(got, expected, "step {step}");
            fired += usize::from(!got.is_empty());
            total += got.len();
        }
        // Steps 3..20 only, the silent and off-grid neurons never.
        assert!(fired > 5 && total > 8, "{fired} {total}");
    }
}
