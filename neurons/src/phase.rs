//! Phase <-> cycle-position conversions shared by the phase-coded models.
//!
//! A phasor `e^{i 2 pi phi}` is one spike per cycle of `P` steps, at cycle
//! position `round(phi P) mod P` (phase in cycles, `[0, 1)`). The cycle of
//! every population starts at step 0, so the position of step `n` is
//! `n mod P`.
//!
//! Signed convention (used by fractional binding): a position `x` in
//! `[0, P)` has the signed value `x` if `2x < P`, else `x - P`, i.e. the
//! phase's principal representative in `[-1/2, 1/2)` cycles. Phase 0.9 is
//! therefore -0.1 and 0.5 is -0.5.
//!
//! Every function here panics for `steps_per_cycle = 0` (a cycle of no
//! steps); the models that use them check their periods at `prepare`.

/// Cycle position (in steps, `[0, P)`) of phase `phase` (cycles, any real).
pub fn phase_to_position(phase: f64, steps_per_cycle: u64) -> u64 {
    let p = steps_per_cycle as f64;
    let x = (phase.rem_euclid(1.0) * p).round();
    (x as u64) % steps_per_cycle
}

/// Phase in cycles, `[0, 1)`, of cycle position `position`.
pub fn position_to_phase(position: u64, steps_per_cycle: u64) -> f64 {
    (position % steps_per_cycle) as f64 / steps_per_cycle as f64
}

/// Signed cycle position in `[-P/2, P/2)` of `position` (see module docs).
pub fn signed_position(position: u64, steps_per_cycle: u64) -> i64 {
    // Positions are usually in range: skip the division then.
    let x = if position < steps_per_cycle {
        position
    } else {
        position % steps_per_cycle
    } as i64;
    let p = steps_per_cycle as i64;
    // Branch-free: the sign of a random phase is a coin toss.
    x - p * (2 * x >= p) as i64
}

/// Cycle position `n mod P` of step `n` (a mask when `P` is a power of two).
#[inline(always)]
pub fn cycle_position(step: u64, steps_per_cycle: u64) -> u64 {
    if steps_per_cycle.is_power_of_two() {
        step & (steps_per_cycle - 1)
    } else {
        step % steps_per_cycle
    }
}

/// First step `n >= from` with `n mod P == position` (`position < P`).
pub fn next_at_position(from: u64, position: u64, steps_per_cycle: u64) -> u64 {
    let x = from % steps_per_cycle;
    from + (position + steps_per_cycle - x) % steps_per_cycle
}

/// First step `n >= from` at cycle position `target` for a state variable
/// holding a whole position in `[0, P)`; `None` for a negative (unset) or
/// non-whole target.
pub fn next_at_target(target: f64, from: u64, steps_per_cycle: u64) -> Option<u64> {
    if target < 0.0 || target >= steps_per_cycle as f64 || target.fract() != 0.0 {
        return None;
    }
    Some(next_at_position(from, target as u64, steps_per_cycle))
}

/// Synaptic delay (steps, in `[1, P]`) that shifts a phase by `phase`
/// cycles: `round(phase P) mod P`, with 0 replaced by a whole cycle `P`
/// (delays are at least one step, and a whole cycle is the same phase).
/// A complex weight `r e^{i 2 pi phase}` is this delay plus magnitude `r`.
pub fn phase_to_delay(phase: f64, steps_per_cycle: u64) -> u64 {
    let x = phase_to_position(phase, steps_per_cycle);
    if x == 0 {
        steps_per_cycle
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_and_signed_values() {
        assert_eq!(phase_to_position(0.25, 1000), 250);
        assert_eq!(phase_to_position(1.25, 1000), 250);
        assert_eq!(phase_to_position(-0.1, 1000), 900);
        assert_eq!(phase_to_position(0.9999, 1000), 0);
        assert_eq!(signed_position(900, 1000), -100);
        assert_eq!(signed_position(500, 1000), -500);
        assert_eq!(signed_position(499, 1000), 499);
        assert_eq!(phase_to_delay(0.0, 1000), 1000);
        assert_eq!(phase_to_delay(0.3, 1000), 300);
        assert!((position_to_phase(750, 1000) - 0.75).abs() < 1e-15);
    }
}
