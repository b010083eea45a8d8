//! Transmission noise and precision, for fidelity studies.

/// What happens to a population's outgoing spikes on the way to their
/// targets (what the targets receive, not what the recorder shows: the
/// neuron fired; the axon is unreliable or narrow).
///
/// For every emitted spike, in emission order, from the population's own
/// seeded stream: first it is dropped with probability `drop_prob` (no
/// target receives it); otherwise a jitter `u` uniform in
/// `[-jitter_ms, jitter_ms]` is drawn and rounded to whole steps,
/// `k = round(u / dt)`, and added to every delay of that spike (the
/// effective delay is clamped to at least 1 step; sub-step jitter thus
/// moves a spike by one step with the probability its size implies). All
/// targets see the same jittered time. With `payload_bits = B > 0` the
/// graded payload is rounded to `B` significant bits (`x = m 2^e`,
/// `|m|` rounded to a multiple of `2^-B`), as on chips whose spikes carry
/// short payloads.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Noise {
    /// Maximum jitter (ms, >= 0; 0: none).
    pub jitter_ms: f64,
    /// Probability that a spike is dropped, in [0, 1].
    pub drop_prob: f64,
    /// Significant bits of the graded payload (0: full f64 precision).
    pub payload_bits: u8,
}

/// Most significant bits a payload or weight can be rounded to: an f64
/// carries 52 (a wider setting would change nothing without a word).
pub const MAX_SIGNIFICANT_BITS: u8 = 52;

impl Noise {
    /// Largest jitter in whole steps of `dt_ms` (saturating at `u64::MAX`).
    pub fn max_shift_steps(&self, dt_ms: f64) -> u64 {
        (self.jitter_ms / dt_ms).round() as u64
    }

    /// True when the spikes pass unchanged.
    pub fn is_none(&self) -> bool {
        self.jitter_ms == 0.0 && self.drop_prob == 0.0 && self.payload_bits == 0
    }
}

/// `x` rounded to `bits` significant bits (half away from zero); `bits = 0`
/// or a non-finite `x` leaves it as it is.
pub fn quantize_significant(x: f64, bits: u8) -> f64 {
    if bits == 0 || bits > MAX_SIGNIFICANT_BITS || x == 0.0 || !x.is_finite() {
        return x;
    }
    let e = x.abs().log2().floor() as i32 + 1;
    let scale = 2f64.powi(bits as i32 - e);
    (x * scale).round() / scale
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_rounding_keeps_the_significant_bits() {
        assert_eq!(quantize_significant(0.7, 0), 0.7);
        assert_eq!(quantize_significant(0.7, 1), 0.5);
        assert_eq!(quantize_significant(0.7, 2), 0.75);
        assert_eq!(quantize_significant(-3.3, 3), -3.5);
        for bits in [4u8, 8, 16, 24] {
            for &x in &[1e-5, 0.123, 1.0, 7.77, -250.0] {
                let q = quantize_significant(x, bits);
                assert!(
                    (q - x).abs() <= x.abs() * 2f64.powi(-(bits as i32)),
                    "{x} {bits}"
                );
            }
        }
    }
}
