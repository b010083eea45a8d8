//! Source that replays explicit spike times.
//!
//! # Rule
//!
//! Neuron `i` fires at the steps in its sorted list `steps_i`. Times given
//! in ms are quantised to the nearest step (`round(t / dt)`); several times
//! in one step give one spike. This is the `SpikeGeneratorGroup` of Brian2
//! (for times on the dt grid, both give the same steps).

use crate::{NeuronModel, ParamError, StepCtx};

/// Explicit spike-time source; see the module docs.
#[derive(Debug, Clone)]
pub struct SpikeTimesSource {
    /// Spike times of each neuron (ms), sorted ascending, or steps when
    /// built with [`SpikeTimesSource::from_steps`].
    pub times_ms: Vec<Vec<f64>>,
    given_in_steps: bool,
    steps: Vec<Vec<u64>>,
}

/// State of one [`SpikeTimesSource`] neuron.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SpikeTimesState {
    /// Index of the next spike in the neuron's list.
    pub next: f64,
}

impl SpikeTimesSource {
    /// Spike times in ms per neuron (each list sorted ascending, >= 0).
    pub fn from_times_ms(times_ms: Vec<Vec<f64>>) -> Self {
        SpikeTimesSource {
            times_ms,
            given_in_steps: false,
            steps: Vec::new(),
        }
    }

    /// Spike steps per neuron (each list sorted ascending).
    pub fn from_steps(steps: Vec<Vec<u64>>) -> Self {
        SpikeTimesSource {
            times_ms: Vec::new(),
            given_in_steps: true,
            steps,
        }
    }

    /// The spike steps of neuron `i` (after `prepare`).
    ///
    /// # Panics
    /// For `i` beyond the source's neurons.
    pub fn steps_of(&self, i: usize) -> &[u64] {
        &self.steps[i]
    }
}

impl NeuronModel for SpikeTimesSource {
    type State = SpikeTimesState;
    const NAME: &'static str = "SpikeTimesSource";
    const STATE_VARS: &'static [&'static str] = &["next"];
    const CHANNELS: &'static [&'static str] = &[];
    const EVENT_DRIVEN: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        if !self.given_in_steps {
            let mut steps = Vec::with_capacity(self.times_ms.len());
            for times in &self.times_ms {
                if times.iter().any(|t| !t.is_finite() || *t < 0.0) {
                    return Err(ParamError::new("times_ms", "must all be finite and >= 0"));
                }
                steps.push(
                    times
                        .iter()
                        .map(|t| (t / dt_ms).round() as u64)
                        .collect::<Vec<u64>>(),
                );
            }
            self.steps = steps;
        }
        for (i, s) in self.steps.iter_mut().enumerate() {
            if s.windows(2).any(|w| w[1] < w[0]) {
                return Err(ParamError::new(
                    "times_ms",
                    format!("the spike times of neuron {i} are not sorted"),
                ));
            }
            s.dedup();
        }
        Ok(())
    }

    fn fixed_len(&self) -> Option<usize> {
        Some(self.steps.len().max(self.times_ms.len()))
    }

    fn initial_state(&self, _index: usize) -> SpikeTimesState {
        SpikeTimesState::default()
    }

    fn read(s: &SpikeTimesState, _var: usize) -> f64 {
        s.next
    }

    fn write(s: &mut SpikeTimesState, _var: usize, value: f64) {
        s.next = value;
    }

    fn receive(&self, _s: &mut SpikeTimesState, _i: usize, _c: usize, _v: f64, _ctx: &StepCtx) {}

    #[inline]
    fn step(&self, s: &mut SpikeTimesState, index: usize, _u: f64, ctx: &StepCtx) -> Option<f64> {
        let list = &self.steps[index];
        let mut k = s.next as usize;
        // Skip times already past (a run that started late, or a reset).
        while k < list.len() && list[k] < ctx.step {
            k += 1;
        }
        let fired = k < list.len() && list[k] == ctx.step;
        if fired {
            k += 1;
        }
        s.next = k as f64;
        fired.then_some(1.0)
    }

    fn advance(&self, s: &mut SpikeTimesState, index: usize, from: u64, to: u64) {
        if to > from {
            let list = &self.steps[index];
            let mut k = s.next as usize;
            while k < list.len() && list[k] < to {
                k += 1;
            }
            s.next = k as f64;
        }
    }

    fn next_spike(&self, s: &SpikeTimesState, index: usize, from: u64) -> Option<u64> {
        let list = &self.steps[index];
        let k = (s.next as usize).min(list.len());
        list[k..].iter().copied().find(|&t| t >= from)
    }
}
