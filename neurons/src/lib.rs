//! Neuron models for the spikemap simulator.
//!
//! One file per model, each with its parameters (units in field names), its
//! state, an exact update for one step and the documented equations:
//!
//! | model | file | inputs (channels) | delivery |
//! |---|---|---|---|
//! | [`CubaLif`] LIF, exponential current synapses | `lif.rs` | `exc`, `inh` | accumulated |
//! | [`Resonator`] resonate-and-fire | `resonator.rs` | `re`, `im` | accumulated |
//! | [`PhaseSum`] binding (phase addition) | `phase_sum.rs` | `a`, `b` | per event |
//! | [`PhaseDiff`] unbinding (phase difference) | `phase_diff.rs` | `a`, `b` | per event |
//! | [`PhaseMult`] fractional binding (phase x alpha) | `phase_mult.rs` | `in` | per event |
//! | [`FractionalBinder`] one-shot fractional binding, graded exponent | `binder.rs` | `axis`, `alpha` | per event |
//! | [`Demodulator`] gated quadrature demodulator (spike times to amplitudes) | `demodulator.rs` | `in` | per event |
//! | [`RateReadout`] rate-coded signed count of the summed input | `rate_readout.rs` | `in` | accumulated |
//! | [`Relay`] passes a spike on in its arrival step (delay chains) | `relay.rs` | `in` | per event |
//! | [`PeriodicSource`] one spike per cycle at a phase | `periodic.rs` | none | - |
//! | [`PoissonSource`] Poisson spike trains | `poisson.rs` | none | - |
//! | [`SpikeTimesSource`] explicit spike times | `spike_times.rs` | none | - |
//! | [`SpikeInput`] spikes injected by the host at run time | `spike_input.rs` | none | - |
//!
//! Every model but [`PoissonSource`] is
//! [event-driven](NeuronModel::EVENT_DRIVEN): its state between inputs has
//! a closed form, so the engine can skip the steps in which nothing
//! happens to it. [`CubaLif`] is the one the engine's automatic mode
//! choice keeps clock-driven ([`AUTO_EVENT`](NeuronModel::AUTO_EVENT)).
//!
//! # Time convention (shared by every model)
//!
//! Time is a step counter `n` (time `t_n = n dt`). One call of
//! [`NeuronModel::step`] for step `n` advances the state over the interval
//! `(t_n, t_{n+1}]`, after the inputs delivered at `t_n` have been added by
//! [`NeuronModel::receive`]; a spike emitted by that call is labelled `n`
//! (it happened in `(t_n, t_{n+1}]`). This is Brian2's convention, which is
//! what makes exact spike-time comparisons with Brian2 possible.
//!
//! Phase-coded models share one cycle of `P = period / dt` steps whose origin
//! is step 0: the cycle position of step `n` is `n mod P`, and a phase
//! `phi` in `[0, 1)` is the position `round(phi P) mod P` (see [`phase`]).
#![warn(missing_docs)]

use std::fmt;

pub mod binder;
pub mod demodulator;
pub mod lif;
pub mod periodic;
pub mod phase;
pub mod phase_diff;
pub mod phase_mult;
pub mod phase_sum;
pub mod poisson;
pub mod rate_readout;
pub mod relay;
pub mod resonator;
pub mod spike_input;
pub mod spike_times;

pub use binder::{fractional_target, round_half_away, FractionalBinder, FractionalBinderState};
pub use demodulator::{Demodulator, DemodulatorState, Quadrature, MAX_TABLE_STEPS};
pub use lif::{CubaLif, LifParams, LifState};
pub use periodic::{PeriodicSource, PeriodicState};
pub use phase_diff::{PhaseDiff, PhaseDiffState};
pub use phase_mult::{PhaseMult, PhaseMultState};
pub use phase_sum::{PhaseSum, PhaseSumState};
pub use poisson::{PoissonSource, PoissonState};
pub use rate_readout::{RateReadout, RateReadoutState};
pub use relay::{Relay, RelayState};
pub use resonator::{Resonator, ResonatorParams, ResonatorState};
pub use spike_input::SpikeInput;
pub use spike_times::{SpikeTimesSource, SpikeTimesState};

/// A model parameter is invalid (the engine maps it to its own typed error).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError {
    /// Parameter name as the user spells it (`tau_m_ms`).
    pub name: &'static str,
    /// What is wrong with the value.
    pub reason: String,
}

impl ParamError {
    /// Builds a [`ParamError`].
    pub fn new(name: &'static str, reason: impl fmt::Display) -> Self {
        ParamError {
            name,
            reason: reason.to_string(),
        }
    }
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid parameter `{}`: {}", self.name, self.reason)
    }
}

impl std::error::Error for ParamError {}

/// Checks that `value` is finite and strictly positive.
pub fn require_positive(name: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamError::new(
            name,
            format!("must be finite and > 0, got {value}"),
        ))
    }
}

/// Checks that `value` is finite and not negative.
pub fn require_non_negative(name: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ParamError::new(
            name,
            format!("must be finite and >= 0, got {value}"),
        ))
    }
}

/// Checks that `value` is finite.
pub fn require_finite(name: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ParamError::new(
            name,
            format!("must be finite, got {value}"),
        ))
    }
}

/// Number of whole steps in `period_ms`; the period must be a whole number
/// of steps (within 1e-6 of a step) so that phases are exact cycle positions.
pub fn whole_steps(name: &'static str, period_ms: f64, dt_ms: f64) -> Result<u64, ParamError> {
    require_positive(name, period_ms)?;
    let steps = period_ms / dt_ms;
    let rounded = steps.round();
    if rounded < 1.0 || (steps - rounded).abs() > 1e-6 || rounded > u32::MAX as f64 {
        return Err(ParamError::new(
            name,
            format!(
                "must be a whole number (>= 1) of steps of dt = {dt_ms} ms, got {period_ms} ms"
            ),
        ));
    }
    Ok(rounded as u64)
}

/// What a model sees of the clock during one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepCtx {
    /// The step index `n` (time `n dt`).
    pub step: u64,
    /// The time step in milliseconds.
    pub dt_ms: f64,
}

/// A neuron model the engine can simulate.
///
/// The engine stores a population's state as structure-of-arrays: one `f64`
/// column per entry of [`STATE_VARS`](NeuronModel::STATE_VARS), and converts
/// to and from the per-neuron [`State`](NeuronModel::State) with
/// [`read`](NeuronModel::read) / [`write`](NeuronModel::write). Models with a
/// hot loop override [`step_columns`](NeuronModel::step_columns) with a loop
/// over the columns; it must give bitwise the same result as the default
/// (per-neuron [`receive`](NeuronModel::receive) + [`step`](NeuronModel::step)),
/// which the tests check.
pub trait NeuronModel: Clone + Send + Sync + 'static {
    /// The state of one neuron.
    type State: Copy + Default + fmt::Debug + Send + Sync;
    /// Model name, for error messages and reprs.
    const NAME: &'static str;
    /// Names of the state variables, in column order.
    const STATE_VARS: &'static [&'static str];
    /// Names of the input channels a projection can target (empty: a source).
    const CHANNELS: &'static [&'static str];
    /// True when the handlers read the neuron's own state, so that every
    /// spike must be delivered as its own event, in order; false for linear
    /// targets, whose inputs the engine sums per step and channel.
    const PER_EVENT: bool = false;
    /// True when [`step`](NeuronModel::step) consumes a uniform random number.
    const USES_RANDOM: bool = false;
    /// True when [`step_columns`](NeuronModel::step_columns) sets every
    /// input value it consumed to 0 (saving the engine a pass that clears
    /// the ring slot); false (default): the engine clears the slot.
    const CLEARS_INPUTS: bool = false;
    /// For models whose [`receive`](NeuronModel::receive) on channel `c` is
    /// exactly `column[ADDITIVE_INPUT[c]] += value` (and nothing else):
    /// the state column each channel adds into. The engine then adds inputs
    /// of delay-1 synapses straight into that column at the end of the
    /// emitting step, which is the same as delivering them at the start of
    /// the next one (nothing touches the state in between). Empty: no such
    /// shortcut.
    const ADDITIVE_INPUT: &'static [usize] = &[];

    /// True when the model can run event-driven (see the engine's docs):
    /// [`advance`](NeuronModel::advance) propagates an input-free state
    /// over a gap of steps in closed form and
    /// [`next_spike`](NeuronModel::next_spike) predicts the next spike, so
    /// a neuron is touched only when an input reaches it or a spike is due.
    const EVENT_DRIVEN: bool = false;

    /// True when the engine's automatic mode choice may run this model
    /// event-driven; false for models that are usually driven at every
    /// step (the CUBA LIF network), where the clock mode is faster. Only
    /// read for [`EVENT_DRIVEN`](NeuronModel::EVENT_DRIVEN) models.
    const AUTO_EVENT: bool = true;

    /// Propagates `state` over the input-free steps `from..to` (`from <=
    /// to`), in which the engine guarantees no spike is due: the state at
    /// the start of step `to` given the state at the start of step `from`.
    /// It must equal `to - from` input-free calls of
    /// [`step`](NeuronModel::step): exactly for models whose state only
    /// changes at events (the default, which does nothing), and to float
    /// rounding for models whose state rotates or decays in closed form.
    fn advance(&self, _state: &mut Self::State, _index: usize, _from: u64, _to: u64) {}

    /// First step `n >= from` at which [`step`](NeuronModel::step) fires
    /// if no input arrives from `from` on (`state` holds at the start of
    /// `from`); `None` when it never fires. A model may return an earlier
    /// step as a wake-up (when its prediction would cost too much): the
    /// engine steps the neuron then, without a spike, and asks again. Only
    /// called for [`EVENT_DRIVEN`](NeuronModel::EVENT_DRIVEN) models.
    fn next_spike(&self, _state: &Self::State, _index: usize, _from: u64) -> Option<u64> {
        None
    }

    /// Validates the parameters and precomputes the step's propagators for
    /// time step `dt_ms`. Called once, when the population is added.
    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError>;
    /// Number of neurons the parameters describe, for models with
    /// per-neuron parameters (sources); `None` when any size fits.
    fn fixed_len(&self) -> Option<usize> {
        None
    }
    /// Initial state of neuron `index`.
    fn initial_state(&self, index: usize) -> Self::State;
    /// Value of state variable `var` (index into `STATE_VARS`).
    fn read(state: &Self::State, var: usize) -> f64;
    /// Sets state variable `var`.
    fn write(state: &mut Self::State, var: usize, value: f64);
    /// Adds input `value` (weight x payload; a per-step sum for accumulated
    /// models) on `channel` at the start of step `ctx.step`.
    fn receive(
        &self,
        state: &mut Self::State,
        index: usize,
        channel: usize,
        value: f64,
        ctx: &StepCtx,
    );
    /// Advances one step: update, threshold, reset. Returns the spike's
    /// payload if the neuron fired. `uniform` is a fresh uniform number in
    /// `[0, 1)` when [`USES_RANDOM`](NeuronModel::USES_RANDOM), else 0.
    fn step(
        &self,
        state: &mut Self::State,
        index: usize,
        uniform: f64,
        ctx: &StepCtx,
    ) -> Option<f64>;

    /// Steps neurons `first .. first + len` held as columns (`cols[k]` is
    /// variable `k`), after adding their summed inputs (`inputs[c]` is
    /// channel `c`; empty for per-event models, whose events were already
    /// received). Spikes are pushed as `(index, payload)` in index order.
    /// The inputs are mutable only so that a model with
    /// [`CLEARS_INPUTS`](NeuronModel::CLEARS_INPUTS) can zero them as it reads.
    #[allow(clippy::too_many_arguments)]
    fn step_columns(
        &self,
        cols: &mut [&mut [f64]],
        inputs: &mut [&mut [f64]],
        uniforms: &[f64],
        first: usize,
        len: usize,
        ctx: &StepCtx,
        spikes: &mut Vec<(u32, f64)>,
    ) {
        for j in 0..len {
            let mut s = Self::State::default();
            for (k, col) in cols.iter().enumerate() {
                Self::write(&mut s, k, col[j]);
            }
            for (c, input) in inputs.iter().enumerate() {
                let x = input[j];
                if x != 0.0 {
                    self.receive(&mut s, first + j, c, x, ctx);
                }
            }
            let u = if Self::USES_RANDOM { uniforms[j] } else { 0.0 };
            if let Some(p) = self.step(&mut s, first + j, u, ctx) {
                spikes.push(((first + j) as u32, p));
            }
            for (k, col) in cols.iter_mut().enumerate() {
                col[j] = Self::read(&s, k);
            }
        }
    }
}
