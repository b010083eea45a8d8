//! One-shot fractional binding: a graded exponent times a latched phase.
//!
//! # Rule
//!
//! The neuron holds the cycle position `x` of the last spike on channel
//! `axis` (its axis phase `phi = x / P`; latched, so one cycle of axis
//! spikes configures it for good). A graded spike of value `alpha` on
//! channel `alpha` arriving at step `n` sets the target position
//! `t = round(alpha signed(x)) mod P` (rounded half away from zero; the
//! signed convention of [`crate::phase`]) and the neuron fires once, at the
//! first step `>= n` whose cycle position is `t`:
//!
//! ```text
//! fire_at = n + (t - n mod P) mod P,     payload 1
//! ```
//!
//! so its spike is the phasor `e^{i 2 pi alpha phi}` of fractional power
//! encoding. Arithmetic as in [`crate::PhaseMult`], but the exponent is the
//! input's value instead of a parameter (one population serves every point
//! presented to it) and the neuron fires once per exponent instead of every
//! cycle. An `alpha` spike before any `axis` spike is ignored; a new
//! `alpha` replaces a pending one.

use crate::phase::signed_position;
use crate::{whole_steps, NeuronModel, ParamError, StepCtx};

/// One-shot fractional binder; see the module docs.
#[derive(Debug, Clone)]
pub struct FractionalBinder {
    /// Cycle period (ms); a whole number of steps.
    pub period_ms: f64,
    steps: u64,
}

/// State of one [`FractionalBinder`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FractionalBinderState {
    /// Latched cycle position of the axis phase (-1: none yet).
    pub axis: f64,
    /// Step at which to fire (-1: none pending).
    pub fire_at: f64,
}

impl Default for FractionalBinderState {
    fn default() -> Self {
        FractionalBinderState {
            axis: -1.0,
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

    /// Steps per cycle (valid after `prepare`).
    pub fn steps_per_cycle(&self) -> u64 {
        self.steps
    }
}

/// Target cycle position `round(alpha signed(x)) mod P` of an axis phase at
/// cycle position `x`.
#[inline]
pub fn fractional_target(alpha: f64, position: u64, steps_per_cycle: u64) -> u64 {
    let signed = signed_position(position, steps_per_cycle) as f64;
    let (r, p) = (round_half_away(alpha * signed), steps_per_cycle as i64);
    // `rem_euclid` without a division for exponents below 2 in magnitude,
    // and without branches there (the sign of `r` is a coin toss per
    // neuron, which a branch would mispredict half the time).
    let t = if (-p..2 * p).contains(&r) {
        r + p * (r < 0) as i64 - p * (r >= p) as i64
    } else {
        r.rem_euclid(p)
    };
    t as u64
}

/// `x.round() as i64` (half away from zero) without a libm call: for
/// `|x| < 2^52` the fractional part `x - trunc(x)` is exact, so this is
/// bitwise the same integer. Larger `|x|` saturate like `as i64`.
#[inline]
pub fn round_half_away(x: f64) -> i64 {
    let i = x as i64;
    let frac = x - i as f64;
    i + (frac >= 0.5) as i64 - (frac <= -0.5) as i64
}

impl NeuronModel for FractionalBinder {
    type State = FractionalBinderState;
    const NAME: &'static str = "FractionalBinder";
    const STATE_VARS: &'static [&'static str] = &["axis", "fire_at"];
    const CHANNELS: &'static [&'static str] = &["axis", "alpha"];
    const PER_EVENT: bool = true;
    const EVENT_DRIVEN: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        self.steps = whole_steps("period_ms", self.period_ms, dt_ms)?;
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> FractionalBinderState {
        FractionalBinderState::default()
    }

    fn read(s: &FractionalBinderState, var: usize) -> f64 {
        if var == 0 {
            s.axis
        } else {
            s.fire_at
        }
    }

    fn write(s: &mut FractionalBinderState, var: usize, value: f64) {
        if var == 0 {
            s.axis = value
        } else {
            s.fire_at = value
        }
    }

    fn receive(
        &self,
        s: &mut FractionalBinderState,
        _index: usize,
        channel: usize,
        value: f64,
        ctx: &StepCtx,
    ) {
        let p = self.steps;
        let x = crate::phase::cycle_position(ctx.step, p);
        if channel == 0 {
            s.axis = x as f64;
        } else if s.axis >= 0.0 {
            let t = fractional_target(value, s.axis as u64, p);
            // t, x < P: (t - x) mod P by one conditional addition.
            let wait = t + p * (t < x) as u64 - x;
            s.fire_at = (ctx.step + wait) as f64;
        }
    }

    #[inline]
    fn step(
        &self,
        s: &mut FractionalBinderState,
        _i: usize,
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

    fn next_spike(&self, s: &FractionalBinderState, _i: usize, from: u64) -> Option<u64> {
        (s.fire_at >= from as f64).then_some(s.fire_at as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctx(step: u64) -> StepCtx {
        StepCtx { step, dt_ms: 1.0 }
    }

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
    fn target_matches_the_plain_formula() {
        for p in [1u64, 2, 7, 16, 256] {
            for pos in 0..2 * p {
                for i in -400..400 {
                    let alpha = i as f64 * 0.0173;
                    let plain = (alpha * signed_position(pos % p, p) as f64)
                        .round()
                        .rem_euclid(p as f64) as u64;
                    assert_eq!(fractional_target(alpha, pos, p), plain, "{p} {pos} {alpha}");
                }
            }
        }
    }

    #[test]
    fn fires_once_at_alpha_times_the_signed_axis_phase() {
        let mut m = FractionalBinder::new(10.0);
        m.prepare(1.0).unwrap();
        let mut s = FractionalBinderState::default();
        // No axis phase yet: the exponent is ignored.
        m.receive(&mut s, 0, 1, 2.5, &ctx(3));
        assert_eq!(s.fire_at, -1.0);
        // Axis spike at position 9 (signed -1); alpha 2.5 at step 20:
        // target round(-2.5) = -3 -> 7, first step >= 20 at position 7 is 27.
        m.receive(&mut s, 0, 0, 1.0, &ctx(19));
        m.receive(&mut s, 0, 1, 2.5, &ctx(20));
        assert_eq!(m.next_spike(&s, 0, 20), Some(27));
        let fired: Vec<u64> = (20..80)
            .filter(|&n| m.step(&mut s, 0, 0.0, &ctx(n)).is_some())
            .collect();
        assert_eq!(fired, vec![27]);
        assert_eq!(m.next_spike(&s, 0, 28), None);
        // A target behind the arrival's position waits into the next
        // cycle: alpha 3 at step 88 (position 8): target 7, fires at 97.
        m.receive(&mut s, 0, 1, 3.0, &ctx(88));
        assert_eq!(m.next_spike(&s, 0, 88), Some(97));
    }
}
