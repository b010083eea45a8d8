//! Host input: a population whose spikes the host injects at run time.
//!
//! A [`SpikeInput`] neuron never fires on its own and has no state; every
//! spike it emits was scheduled by the engine's `inject` call (neuron,
//! step, graded payload), the way Brian2's `SpikeGeneratorGroup` or NEST's
//! `spike_generator` feed a network from outside. Its spikes then pass
//! noise and projections like any other population's.

use crate::{NeuronModel, ParamError, StepCtx};

/// Spikes injected by the host; see the module docs.
#[derive(Debug, Clone, Copy, Default)]
pub struct SpikeInput;

impl NeuronModel for SpikeInput {
    type State = ();
    const NAME: &'static str = "SpikeInput";
    const STATE_VARS: &'static [&'static str] = &[];
    const CHANNELS: &'static [&'static str] = &[];
    const EVENT_DRIVEN: bool = true;

    fn prepare(&mut self, _dt_ms: f64) -> Result<(), ParamError> {
        Ok(())
    }
    fn initial_state(&self, _index: usize) {}
    fn read(_s: &(), _var: usize) -> f64 {
        0.0
    }
    fn write(_s: &mut (), _var: usize, _value: f64) {}
    fn receive(&self, _s: &mut (), _i: usize, _c: usize, _v: f64, _ctx: &StepCtx) {}
    fn step(&self, _s: &mut (), _i: usize, _u: f64, _ctx: &StepCtx) -> Option<f64> {
        None
    }
}
