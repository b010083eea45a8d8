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
    let e = binary_exponent(x);
    // The scale 2^(bits - e) in two exact halves: one power of two
    // overflows for |x| below ~2^(bits - 1024) (tiny and subnormal x).
    let k = bits as i32 - e;
    let (s1, s2) = (2f64.powi(k / 2), 2f64.powi(k - k / 2));
    let rounded = (x * s1 * s2).round() / s1 / s2;
    if rounded.is_finite() {
        rounded
    } else {
        // Rounding up past f64::MAX: the largest value of `bits` bits below.
        (x * s1 * s2).trunc() / s1 / s2
    }
}

/// `e` with `x = m 2^e`, `0.5 <= |m| < 1`, for finite nonzero `x`, read
/// from the bits (`log2` rounds up just below a power of two, the largest
/// f64 included).
fn binary_exponent(x: f64) -> i32 {
    let bits = x.abs().to_bits();
    match (bits >> 52) as i32 {
        // Subnormal: the mantissa's leading one sets it.
        0 => 64 - (bits & ((1 << 52) - 1)).leading_zeros() as i32 - 1074,
        biased => biased - 1022,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_rounding_is_finite_at_the_ends_of_the_f64_range() {
        // 2^(bits - e) overflowed for tiny x: NaN; f64::MAX rounded to inf.
        for x in [1e-300, 5e-324, 2.3e-308, -1e-310] {
            let q = quantize_significant(x, 52);
            assert!(
                q.is_finite() && (q - x).abs() <= x.abs() * 1e-15,
                "{x}: {q}"
            );
        }
        assert_eq!(quantize_significant(5e-324, 3), 5e-324);
        // x = m 2^e with 0.5 <= |m| < 1.
        for (x, e) in [
            (1.0, 1),
            (0.7, 0),
            (0.5, 0),
            (-3.3, 2),
            (f64::MAX, 1024),
            (f64::MIN_POSITIVE, -1021),
            (f64::MIN_POSITIVE / 2.0, -1022),
            (5e-324, -1073),
        ] {
            assert_eq!(binary_exponent(x), e, "{x}");
        }
        assert_eq!(quantize_significant(f64::MAX, 1), 2f64.powi(1023));
        assert_eq!(quantize_significant(-f64::MAX, 1), -(2f64.powi(1023)));
    }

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
