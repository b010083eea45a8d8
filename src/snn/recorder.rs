//! Recorders: spikes (neuron id, step, payload) and sampled state.

/// Spikes recorded from one population, in emission order (by step, then
/// neuron index).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SpikeRecord {
    /// Neuron index within the population.
    pub ids: Vec<u32>,
    /// Step of each spike (time `step * dt`).
    pub steps: Vec<u64>,
    /// Payload of each spike (1 for binary spikes).
    pub payloads: Vec<f64>,
    /// Spikes not recorded because the network's recorders were full
    /// ([`NetworkBuilder::max_recorded_spikes`](super::NetworkBuilder::max_recorded_spikes)).
    pub dropped: u64,
}

impl SpikeRecord {
    /// Number of recorded spikes.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Spike count of each of `n` neurons over steps `[from, to)`: the
    /// rate-coded readout.
    pub fn counts(&self, n: usize, from: u64, to: u64) -> Vec<u32> {
        let mut out = vec![0u32; n];
        for (&i, &s) in self.ids.iter().zip(&self.steps) {
            if s >= from && s < to && (i as usize) < n {
                out[i as usize] += 1;
            }
        }
        out
    }

    /// First spike of each of `n` neurons in steps `[from, to)` as
    /// `(step, payload)`; `None` for a silent neuron. With `to - from` one
    /// cycle this is the phase readout (Orchard's `spikes2complex`).
    pub fn first_in_window(&self, n: usize, from: u64, to: u64) -> Vec<Option<(u64, f64)>> {
        let mut out = vec![None; n];
        for k in 0..self.ids.len() {
            let (i, s) = (self.ids[k] as usize, self.steps[k]);
            if s >= from && s < to && i < n && out[i].is_none() {
                out[i] = Some((s, self.payloads[k]));
            }
        }
        out
    }
}

/// Sampled values of one state variable of chosen neurons.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StateRecord {
    /// The sampled neurons.
    pub neurons: Vec<u32>,
    /// Steps at which samples were taken (after that step's update).
    pub steps: Vec<u64>,
    /// Row-major `(steps.len(), neurons.len())` values.
    pub values: Vec<f64>,
}

pub(crate) struct SpikeRecorder {
    pub pop: usize,
    pub record: SpikeRecord,
}

pub(crate) struct StateRecorder {
    pub pop: usize,
    pub var: usize,
    pub every: u64,
    pub record: StateRecord,
}
