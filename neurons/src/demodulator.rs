//! Quadrature demodulator: a gated integrator that turns spike times into
//! graded amplitudes.
//!
//! # Equations
//!
//! The neuron integrates in the frame of the shared cycle clock of `P`
//! steps. A spike of value `a` arriving at step `n` adds
//!
//! ```text
//! acc += a cos(2 pi (n + offset) / P)     (in-phase, I)
//! acc += a sin(2 pi (n + offset) / P)     (quadrature, Q)
//! ```
//!
//! so inputs at phases `theta_k` with magnitudes `a_k` leave
//! `acc = Re sum_k a_k e^{i theta_k}` (I) or `Im sum_k a_k e^{i theta_k}`
//! (Q): the pair is the complex amplitude of the spike train. `offset`
//! (steps, may be fractional) shifts the reference, e.g. to undo a
//! synaptic delay. At step `fire_at` (a state variable the host writes;
//! `-1`: never) the neuron fires one graded spike of payload `acc` after
//! that step's inputs, then `acc = 0` and `fire_at = -1`. An empty
//! integrator (`acc = 0`) stays silent and keeps its `fire_at`.
//!
//! A pair (I, Q) driving a target through weights `cos psi`, `sin psi`
//! gives it `Re (sum_k a_k e^{i theta_k}) e^{-i psi}`: the dot product with
//! a phasor `e^{i psi}` by weights instead of delays.

use crate::{whole_steps, NeuronModel, ParamError, StepCtx};

/// Most steps per period a demodulator takes (its table: 128 MiB of f64).
pub const MAX_TABLE_STEPS: u64 = 1 << 24;

/// Which component a [`Demodulator`] integrates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quadrature {
    /// `cos`: the real part.
    InPhase,
    /// `sin`: the imaginary part.
    Quadrature,
}

/// Gated quadrature demodulator; see the module docs.
#[derive(Debug, Clone)]
pub struct Demodulator {
    /// Cycle period (ms); a whole number of steps.
    pub period_ms: f64,
    /// Reference offset of the demodulating clock (steps).
    pub offset_steps: f64,
    /// The component integrated.
    pub quadrature: Quadrature,
    table: Vec<f64>,
}

/// State of one [`Demodulator`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemodulatorState {
    /// The integrated component.
    pub acc: f64,
    /// Step at which to fire (-1: none pending).
    pub fire_at: f64,
}

impl Default for DemodulatorState {
    fn default() -> Self {
        DemodulatorState {
            acc: 0.0,
            fire_at: -1.0,
        }
    }
}

impl Demodulator {
    /// A demodulator of `quadrature` on a cycle of `period_ms`, reference
    /// shifted by `offset_steps`.
    pub fn new(period_ms: f64, offset_steps: f64, quadrature: Quadrature) -> Self {
        Demodulator {
            period_ms,
            offset_steps,
            quadrature,
            table: Vec::new(),
        }
    }
}

impl NeuronModel for Demodulator {
    type State = DemodulatorState;
    const NAME: &'static str = "Demodulator";
    const STATE_VARS: &'static [&'static str] = &["acc", "fire_at"];
    const CHANNELS: &'static [&'static str] = &["in"];
    // The handler reads the clock phase of each arrival.
    const PER_EVENT: bool = true;
    const EVENT_DRIVEN: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        let p = whole_steps("period_ms", self.period_ms, dt_ms)?;
        // The table holds one value per step of the period.
        if p > MAX_TABLE_STEPS {
            return Err(ParamError::new(
                "period_ms",
                format!(
                    "{p} steps of dt = {dt_ms} ms per period: the demodulator's table holds at \
                     most {MAX_TABLE_STEPS}"
                ),
            ));
        }
        if !self.offset_steps.is_finite() {
            return Err(ParamError::new("offset_steps", "must be finite"));
        }
        let q = self.quadrature;
        self.table = (0..p)
            .map(|n| {
                let x = 2.0 * std::f64::consts::PI * (n as f64 + self.offset_steps) / p as f64;
                match q {
                    Quadrature::InPhase => x.cos(),
                    Quadrature::Quadrature => x.sin(),
                }
            })
            .collect();
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> DemodulatorState {
        DemodulatorState::default()
    }

    fn read(s: &DemodulatorState, var: usize) -> f64 {
        if var == 0 {
            s.acc
        } else {
            s.fire_at
        }
    }

    fn write(s: &mut DemodulatorState, var: usize, value: f64) {
        if var == 0 {
            s.acc = value
        } else {
            s.fire_at = value
        }
    }

    #[inline]
    fn receive(&self, s: &mut DemodulatorState, _i: usize, _c: usize, value: f64, ctx: &StepCtx) {
        let p = self.table.len() as u64;
        s.acc += value * self.table[crate::phase::cycle_position(ctx.step, p) as usize];
    }

    #[inline]
    fn step(&self, s: &mut DemodulatorState, _i: usize, _u: f64, ctx: &StepCtx) -> Option<f64> {
        // An empty integrator keeps its `fire_at`: the event mode never
        // steps it there, and both modes must leave the same state.
        if s.fire_at >= 0.0 && s.fire_at == ctx.step as f64 && s.acc != 0.0 {
            s.fire_at = -1.0;
            Some(std::mem::replace(&mut s.acc, 0.0))
        } else {
            None
        }
    }

    fn next_spike(&self, s: &DemodulatorState, _i: usize, from: u64) -> Option<u64> {
        (s.fire_at >= from as f64 && s.acc != 0.0).then_some(s.fire_at as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctx(step: u64) -> StepCtx {
        StepCtx { step, dt_ms: 1.0 }
    }

    #[test]
    fn a_period_longer_than_the_table_is_refused_before_it_is_built() {
        // 4e6 ms at 1 us: 4e9 steps, a 32 GB table that aborted.
        let mut d = Demodulator::new(4.0e6, 0.0, Quadrature::InPhase);
        assert_eq!(d.prepare(1e-3).unwrap_err().name, "period_ms");
        let mut d = Demodulator::new(MAX_TABLE_STEPS as f64, 0.0, Quadrature::InPhase);
        assert!(d.prepare(1.0).is_ok());
    }

    #[test]
    fn the_pair_recovers_the_complex_amplitude() {
        let p = 16u64;
        let mut i = Demodulator::new(p as f64, 0.0, Quadrature::InPhase);
        let mut q = Demodulator::new(p as f64, 0.0, Quadrature::Quadrature);
        i.prepare(1.0).unwrap();
        q.prepare(1.0).unwrap();
        let (mut si, mut sq) = (DemodulatorState::default(), DemodulatorState::default());
        // Spikes at positions 3 (value 2) and 20 = 4 + 16 (value 0.5).
        for (n, a) in [(3u64, 2.0), (20, 0.5)] {
            i.receive(&mut si, 0, 0, a, &ctx(n));
            q.receive(&mut sq, 0, 0, a, &ctx(n));
        }
        let w = 2.0 * std::f64::consts::PI / p as f64;
        let re = 2.0 * (3.0 * w).cos() + 0.5 * (4.0 * w).cos();
        let im = 2.0 * (3.0 * w).sin() + 0.5 * (4.0 * w).sin();
        assert!((si.acc - re).abs() < 1e-12 && (sq.acc - im).abs() < 1e-12);
        // Silent until the host sets fire_at; then one spike and a reset.
        assert_eq!(i.next_spike(&si, 0, 21), None);
        si.fire_at = 30.0;
        assert_eq!(i.next_spike(&si, 0, 21), Some(30));
        let fired: Vec<(u64, f64)> = (21..40)
            .filter_map(|n| i.step(&mut si, 0, 0.0, &ctx(n)).map(|v| (n, v)))
            .collect();
        assert_eq!(fired.len(), 1);
        assert_eq!(fired[0].0, 30);
        assert!((fired[0].1 - re).abs() < 1e-12);
        assert_eq!((si.acc, si.fire_at), (0.0, -1.0));
    }

    #[test]
    fn an_empty_integrator_stays_silent() {
        let mut m = Demodulator::new(8.0, 0.0, Quadrature::InPhase);
        m.prepare(1.0).unwrap();
        let mut s = DemodulatorState {
            acc: 0.0,
            fire_at: 5.0,
        };
        assert_eq!(m.next_spike(&s, 0, 0), None);
        assert_eq!(m.step(&mut s, 0, 0.0, &ctx(5)), None);
        assert_eq!(s.fire_at, 5.0);
    }

    #[test]
    fn rejects_a_non_finite_offset() {
        let mut m = Demodulator::new(8.0, f64::NAN, Quadrature::InPhase);
        assert_eq!(m.prepare(1.0).unwrap_err().name, "offset_steps");
    }
}
