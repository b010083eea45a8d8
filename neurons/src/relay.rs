//! Relay: passes each spike on in the step it arrives, payload kept.
//!
//! Neuromorphic chips bound the synaptic delay (a few tens of steps on
//! some); a longer delay `d` is built from a chain of relays, each hop at
//! most the chip's maximum: `pre -> relay -> ... -> relay -> post` with
//! hop delays summing to `d`. A relay fires in the step its input
//! arrives, so the chain delivers at exactly `d` steps.
//!
//! # Equations
//!
//! ```text
//! on an input of value a (weight x payload) at step n:  s <- s + a, armed
//! step n, if armed:  spike with payload s;  s <- 0, disarmed
//! ```
//!
//! With one input per step (a one-to-one chain) the payload is passed on
//! unchanged, a zero payload included (hence the `armed` flag: a sum alone
//! would lose a spike of payload 0). Inputs of one step are summed.

use crate::{NeuronModel, ParamError, StepCtx};

/// A relay neuron; see the module docs.
#[derive(Debug, Clone, Copy, Default)]
pub struct Relay;

/// State of one [`Relay`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RelayState {
    /// Sum of the inputs of the current step.
    pub sum: f64,
    /// 1 when an input arrived in the current step, else 0.
    pub armed: f64,
}

impl Relay {
    /// A relay (the model has no parameters).
    pub fn new() -> Self {
        Relay
    }
}

impl NeuronModel for Relay {
    type State = RelayState;
    const NAME: &'static str = "Relay";
    const STATE_VARS: &'static [&'static str] = &["sum", "armed"];
    const CHANNELS: &'static [&'static str] = &["in"];
    /// Per event: a spike of payload 0 must arm the relay too.
    const PER_EVENT: bool = true;
    const EVENT_DRIVEN: bool = true;

    fn next_spike(&self, s: &RelayState, _index: usize, from: u64) -> Option<u64> {
        (s.armed > 0.0).then_some(from)
    }

    fn prepare(&mut self, _dt_ms: f64) -> Result<(), ParamError> {
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> RelayState {
        RelayState::default()
    }

    fn read(s: &RelayState, var: usize) -> f64 {
        if var == 0 {
            s.sum
        } else {
            s.armed
        }
    }

    fn write(s: &mut RelayState, var: usize, value: f64) {
        if var == 0 {
            s.sum = value;
        } else {
            s.armed = value;
        }
    }

    fn receive(&self, s: &mut RelayState, _i: usize, _c: usize, value: f64, _ctx: &StepCtx) {
        s.sum += value;
        s.armed = 1.0;
    }

    fn step(&self, s: &mut RelayState, _i: usize, _u: f64, _ctx: &StepCtx) -> Option<f64> {
        if s.armed > 0.0 {
            let payload = s.sum;
            *s = RelayState::default();
            Some(payload)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_every_payload_on_in_its_step_zero_included() {
        let r = Relay::new();
        let ctx = StepCtx {
            step: 3,
            dt_ms: 0.1,
        };
        let mut s = r.initial_state(0);
        assert_eq!(r.step(&mut s, 0, 0.0, &ctx), None);
        for payload in [0.0, -2.5, 0.375] {
            r.receive(&mut s, 0, 0, payload, &ctx);
            assert_eq!(r.next_spike(&s, 0, 3), Some(3));
            assert_eq!(r.step(&mut s, 0, 0.0, &ctx), Some(payload));
            assert_eq!(s, RelayState::default());
            assert_eq!(r.next_spike(&s, 0, 4), None);
        }
        r.receive(&mut s, 0, 0, 1.0, &ctx);
        r.receive(&mut s, 0, 0, 2.0, &ctx);
        assert_eq!(r.step(&mut s, 0, 0.0, &ctx), Some(3.0));
    }
}
