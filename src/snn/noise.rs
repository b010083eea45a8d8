//! Transmission noise for fidelity studies.

/// Noise on a population's outgoing spikes: what its targets receive, not
/// what its recorder shows (the neuron fired; the axon is unreliable).
///
/// For every emitted spike, in emission order, from the population's own
/// seeded stream: first it is dropped with probability `drop_prob` (no
/// target receives it); otherwise a jitter `k` uniform in
/// `[-jitter_steps, jitter_steps]` is added to every delay of that spike
/// (the effective delay is clamped to at least 1 step). All targets see the
/// same jittered time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Noise {
    /// Maximum jitter in steps (0: none).
    pub jitter_steps: u16,
    /// Probability that a spike is dropped, in [0, 1].
    pub drop_prob: f64,
}
