//! The two neuron models the spiking VSA-OGM network needs beyond those of
//! `spikemap-neurons`: a one-shot fractional-binding neuron with a
//! per-neuron exponent and presentation cycle, and a rate-coded readout
//! neuron that integrates a phase-coded dot product.
//!
//! Both use the engine's cycle convention: `P` steps per cycle, origin at
//! step 0, cycle position of step `n` is `n mod P`.

use spikemap_neurons::phase::signed_position;
use spikemap_neurons::{whole_steps, NeuronModel, ParamError, StepCtx};

/// One-shot fractional binding (phase x alpha) with the exponent as a
/// per-neuron state variable.
///
/// # Rule
///
/// The same arithmetic as [`spikemap_neurons::PhaseMult`]: an input spike
/// arriving at step `n` (cycle position `x = n mod P`, signed value
/// `s = x` if `2x < P` else `x - P`) sets the target position
/// `t = round(alpha s) mod P`; the neuron fires once, at the first step
/// `>= n` whose cycle position is `t`. Unlike `PhaseMult` it accepts only
/// the first input that arrives during its presentation cycle `gate`
/// (`n div P == gate`) and fires only once, so a point's phasor is one
/// spike per bin rather than a train that never stops. `alpha` and `gate`
/// are state variables, so one population holds many points (one `alpha`
/// per neuron: the point's coordinate over the length scale).
#[derive(Debug, Clone)]
pub struct FractionalBinder {
    /// Cycle period (ms); a whole number of steps.
    pub period_ms: f64,
    steps: u64,
}

/// State of one [`FractionalBinder`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FractionalBinderState {
    /// The exponent alpha.
    pub alpha: f64,
    /// Presentation cycle (inputs in other cycles are ignored; -1: closed).
    pub gate: f64,
    /// Step at which to fire (-1: none pending).
    pub fire_at: f64,
}

impl Default for FractionalBinderState {
    fn default() -> Self {
        FractionalBinderState {
            alpha: 1.0,
            gate: -1.0,
            fire_at: -1.0,
        }
    }
}

impl FractionalBinder {
    /// A binder on a cycle of `period_ms`.
    pub fn new(period_ms: f64) -> Self {
        FractionalBinder {
            period_ms,
            steps: 0,
        }
    }
}

/// Target cycle position `round(alpha signed(x)) mod P` of an input at cycle
/// position `x` (the rule shared with the closed-form path).
#[inline]
pub fn fractional_target(alpha: f64, position: u64, steps_per_cycle: u64) -> u64 {
    let signed = signed_position(position, steps_per_cycle) as f64;
    round_half_away(alpha * signed).rem_euclid(steps_per_cycle as i64) as u64
}

/// `x.round() as i64` (half away from zero) without a libm call: for
/// `|x| < 2^52` the fractional part `x - trunc(x)` is exact, so this is
/// bitwise the same integer. Larger `|x|` saturate like `as i64`.
#[inline]
pub fn round_half_away(x: f64) -> i64 {
    let i = x as i64;
    let frac = x - i as f64;
    // Branch-free: the comparisons are data-dependent coin flips.
    i + (frac >= 0.5) as i64 - (frac <= -0.5) as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_rounding_matches_f64_round() {
        let mut x = -1000.37_f64;
        while x < 1000.0 {
            for v in [x, x.floor() + 0.5, x.ceil() - 0.5, -(x.floor() + 0.5)] {
                assert_eq!(round_half_away(v), v.round() as i64, "{v}");
            }
            x += 0.173;
        }
    }

    #[test]
    fn binder_fires_once_at_alpha_times_the_signed_phase() {
        let mut m = FractionalBinder::new(10.0);
        m.prepare(1.0).unwrap();
        let mut s = FractionalBinderState {
            alpha: 2.5,
            gate: 1.0,
            fire_at: -1.0,
        };
        // Input at step 19 (position 9 = signed -1): target round(-2.5) = -3 -> 7.
        m.receive(
            &mut s,
            0,
            0,
            1.0,
            &StepCtx {
                step: 19,
                dt_ms: 1.0,
            },
        );
        let fired: Vec<u64> = (19..60)
            .filter(|&n| {
                m.step(
                    &mut s,
                    0,
                    0.0,
                    &StepCtx {
                        step: n,
                        dt_ms: 1.0,
                    },
                )
                .is_some()
            })
            .collect();
        assert_eq!(fired, vec![27]);
        // Closed gate: later inputs are ignored.
        m.receive(
            &mut s,
            0,
            0,
            1.0,
            &StepCtx {
                step: 25,
                dt_ms: 1.0,
            },
        );
        assert_eq!(s.fire_at, -1.0);
    }

    #[test]
    fn readout_counts_the_in_phase_component() {
        let mut m = RateReadout::new(8.0, 0.0, 16, 80);
        m.prepare(1.0).unwrap();
        let mut s = RateReadoutState::default();
        // 0.5 at phase 0 and 0.5 at phase 1/2: cancel; 0.25 at phase 0: u = 0.25.
        for (step, v) in [(8, 0.5), (12, 0.5), (9, 0.0), (0, 0.25)] {
            m.receive(&mut s, 0, 0, v, &StepCtx { step, dt_ms: 1.0 });
        }
        assert!((s.u - 0.25).abs() < 1e-12);
        let count: f64 = (0..200)
            .filter_map(|n| {
                m.step(
                    &mut s,
                    0,
                    0.0,
                    &StepCtx {
                        step: n,
                        dt_ms: 1.0,
                    },
                )
            })
            .sum();
        assert_eq!(count, 20.0);
    }
}

impl NeuronModel for FractionalBinder {
    type State = FractionalBinderState;
    const NAME: &'static str = "FractionalBinder";
    const STATE_VARS: &'static [&'static str] = &["alpha", "gate", "fire_at"];
    const CHANNELS: &'static [&'static str] = &["in"];
    const PER_EVENT: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        self.steps = whole_steps("period_ms", self.period_ms, dt_ms)?;
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> FractionalBinderState {
        FractionalBinderState::default()
    }

    fn read(s: &FractionalBinderState, var: usize) -> f64 {
        match var {
            0 => s.alpha,
            1 => s.gate,
            _ => s.fire_at,
        }
    }

    fn write(s: &mut FractionalBinderState, var: usize, value: f64) {
        match var {
            0 => s.alpha = value,
            1 => s.gate = value,
            _ => s.fire_at = value,
        }
    }

    fn receive(
        &self,
        s: &mut FractionalBinderState,
        _index: usize,
        _channel: usize,
        _value: f64,
        ctx: &StepCtx,
    ) {
        let p = self.steps;
        if s.gate < 0.0 || (ctx.step / p) as f64 != s.gate {
            return;
        }
        let x = ctx.step % p;
        let t = fractional_target(s.alpha, x, p);
        s.fire_at = (ctx.step + (t + p - x) % p) as f64;
        s.gate = -1.0;
    }

    fn step(
        &self,
        s: &mut FractionalBinderState,
        _index: usize,
        _u: f64,
        ctx: &StepCtx,
    ) -> Option<f64> {
        if s.fire_at >= 0.0 && s.fire_at == ctx.step as f64 {
            s.fire_at = -1.0;
            Some(1.0)
        } else {
            None
        }
    }
}

/// Demodulation table `cos(2 pi (n + offset) / P)`, `n < P`, shared by the
/// readout model and the closed-form path so both use the same numbers.
pub fn readout_cosines(steps_per_cycle: u64, offset_steps: f64) -> Vec<f64> {
    let p = steps_per_cycle as f64;
    (0..steps_per_cycle)
        .map(|n| (2.0 * std::f64::consts::PI * (n as f64 + offset_steps) / p).cos())
        .collect()
}

/// Rate-coded readout of a phase-coded dot product.
///
/// # Equations
///
/// Two compartments. The dendrite is an undamped resonator at the cycle
/// frequency read in the frame of the shared cycle clock: an input of
/// value `a` (weight x payload) arriving at step `n` adds
/// `a cos(2 pi (n + offset) / P)` to its in-phase component `u` (the real
/// part of `z e^{-i omega t}` for a resonator kicked by `a`, with the
/// clock's reference shifted by `offset` steps). Inputs arriving at phases
/// `theta_k` with magnitudes `a_k` thus leave `u = Re sum_k a_k e^{i theta_k}`.
///
/// The soma is a push-pull pair of integrate-and-fire units folded into
/// one neuron, active only in the readout window `[start, start + len)`:
/// each step `v += u`; if `v >= 1/2` it fires a spike of payload `+1` (the
/// ON unit) and `v -= 1`; if `v <= -1/2` it fires payload `-1` (the OFF
/// unit) and `v += 1` (thresholds half a unit from rest, so that the count
/// rounds rather than truncates). Starting from `v = 0`, the signed spike
/// count over the window is `round(len u)` for `|u| <= 1` (up to float
/// rounding of the sum; above 1 it saturates at one spike per step).
#[derive(Debug, Clone)]
pub struct RateReadout {
    /// Cycle period (ms); a whole number of steps.
    pub period_ms: f64,
    /// Reference offset of the demodulating clock (steps, may be fractional).
    pub offset_steps: f64,
    /// First step of the counting window.
    pub window_start: u64,
    /// Length of the counting window (steps).
    pub window_len: u64,
    cosines: Vec<f64>,
}

impl RateReadout {
    /// A readout neuron counting over `[window_start, window_start + window_len)`.
    pub fn new(period_ms: f64, offset_steps: f64, window_start: u64, window_len: u64) -> Self {
        RateReadout {
            period_ms,
            offset_steps,
            window_start,
            window_len,
            cosines: Vec::new(),
        }
    }
}

/// State of one [`RateReadout`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RateReadoutState {
    /// In-phase component of the dendritic resonator.
    pub u: f64,
    /// Somatic integrator.
    pub v: f64,
}

/// One somatic step of [`RateReadout`] (shared with the closed-form path).
#[inline]
pub fn readout_soma_step(u: f64, v: &mut f64) -> Option<f64> {
    *v += u;
    if *v >= 0.5 {
        *v -= 1.0;
        Some(1.0)
    } else if *v <= -0.5 {
        *v += 1.0;
        Some(-1.0)
    } else {
        None
    }
}

impl NeuronModel for RateReadout {
    type State = RateReadoutState;
    const NAME: &'static str = "RateReadout";
    const STATE_VARS: &'static [&'static str] = &["u", "v"];
    const CHANNELS: &'static [&'static str] = &["in"];
    // The handler reads the clock phase of each arrival.
    const PER_EVENT: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        let p = whole_steps("period_ms", self.period_ms, dt_ms)?;
        self.cosines = readout_cosines(p, self.offset_steps);
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> RateReadoutState {
        RateReadoutState::default()
    }

    fn read(s: &RateReadoutState, var: usize) -> f64 {
        if var == 0 {
            s.u
        } else {
            s.v
        }
    }

    fn write(s: &mut RateReadoutState, var: usize, value: f64) {
        if var == 0 {
            s.u = value
        } else {
            s.v = value
        }
    }

    fn receive(
        &self,
        s: &mut RateReadoutState,
        _index: usize,
        _channel: usize,
        value: f64,
        ctx: &StepCtx,
    ) {
        let p = self.cosines.len() as u64;
        s.u += value * self.cosines[(ctx.step % p) as usize];
    }

    fn step(&self, s: &mut RateReadoutState, _index: usize, _u: f64, ctx: &StepCtx) -> Option<f64> {
        if ctx.step < self.window_start || ctx.step >= self.window_start + self.window_len {
            return None;
        }
        readout_soma_step(s.u, &mut s.v)
    }
}
