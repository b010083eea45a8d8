//! Resonate-and-fire neuron: a linear complex oscillator that fires at the
//! upward zero crossing of its phase, with its amplitude as the payload.
//!
//! # Equations
//!
//! ```text
//! dz/dt = (-1/tau + i omega) z + input,    omega = 2 pi f
//! on an input of value w on channel re / im:  z += w / z += i w
//! spike in a step when Im z goes from < 0 to >= 0 with Re z > 0 (the phase
//! arg z passes upwards through 0), |z| > v_th and gate > 0; payload = |z|
//! no reset: the oscillator keeps its state (it is a memory)
//! ```
//!
//! `gate` (a state variable, 1 by default) is a modulatory enable: a
//! memory keeps integrating while its output is gated off, and a host
//! opens the gate for as many cycles as it wants the memory read.
//!
//! # Event-driven integration
//!
//! Between inputs `z(t_n) = z(t_a) (rho e^{i omega dt})^{n - a}`, so the
//! event-driven mode rotates and decays a neuron over a gap in one complex
//! product, `rho^m (cos m omega dt + i sin m omega dt)`, and predicts the
//! next spike from the phase: with `phi = arg z(t_a)` and
//! `theta = omega dt`, the upward crossing of 0 falls in step
//! `a + ceil((2 pi k - phi) / theta) - 1` (`k = 0` for `phi < 0`, else
//! 1), which is then checked with the step's own test (and the amplitude
//! `|z| rho^{m+1} > v_th`). The closed-form rotation equals the clock
//! mode's repeated one-step rotation to float rounding (relative 1e-15
//! per step), so the two modes give the same spike steps except where
//! `Im z` lies within rounding of 0 at a step boundary.
//!
//! # Integration: exact rotation and decay (never forward Euler)
//!
//! Between inputs the solution is `z(t + dt) = z(t) e^{(-1/tau + i omega) dt}`,
//! so one step multiplies `z` by the precomputed complex factor
//! `rho (cos(omega dt) + i sin(omega dt))`, `rho = e^{-dt/tau}` (1 when
//! `tau_ms` is infinite: an undamped oscillator that holds the complex sum
//! of its inputs for ever). Forward Euler would instead grow `|z|` by
//! `sqrt(1 + (omega dt)^2)` per step.
//!
//! # Phase semantics
//!
//! Inputs arriving at steps `m_j` with weights `w_j` (real, channel `re`)
//! leave, once they have all arrived, `z(t) = e^{i omega t} S` with
//! `S = sum_j w_j rho^{(t - t_j)/dt} e^{-i omega t_j}`. Its phase is 0 when
//! `omega t = -arg S` (mod 2 pi): for an undamped resonator the spike lands
//! at the phase of the complex sum `sum_j w_j e^{i 2 pi phi_j}` of the input
//! phases `phi_j = (m_j mod P) / P`, and its payload is `|sum|`. The step
//! that contains the crossing is labelled (crossing in `(t_n, t_{n+1}]`
//! gives spike step `n`), so the spike is at most one step early.
//!
//! Transient: while the inputs of a cycle are still arriving the phase
//! moves; the first spike at the phase of the full sum is in the cycle
//! after the last input of the set (a crossing that happens before the last
//! input reflects a partial sum).
//!
//! Design note for dense phase-coded drive: every kick on `re` is a
//! positive real number in the lab frame, so many inputs spread evenly over
//! the cycle act like a constant drive `I`, whose orbit
//! `z = (I / omega)(sin omega t + i (1 - cos omega t))` has `Im z >= 0`: the
//! partial sums then hide the zero crossings while inputs keep arriving.
//! The complex sum itself is exact at every cycle boundary (the state there
//! is `S = conj(sum_j w_j e^{i 2 pi phi_j})`), so either read the state, or let the
//! inputs stop and read the spikes a cycle later, or cancel the drive with
//! balanced kicks (`+w` at phase `phi` and `-w` at `phi + 1/2` encode the
//! same phasor and have no mean).

use crate::{require_finite, require_positive, NeuronModel, ParamError, StepCtx};

/// Parameters of [`Resonator`].
#[derive(Debug, Clone, PartialEq)]
pub struct ResonatorParams {
    /// Oscillation frequency f (Hz); `omega = 2 pi f`.
    pub freq_hz: f64,
    /// Decay time constant (ms); `f64::INFINITY` for an undamped oscillator.
    pub tau_ms: f64,
    /// Amplitude threshold: the neuron fires only when |z| > v_th.
    pub v_th: f64,
}

/// State of one [`Resonator`] neuron: `z = re + i im`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResonatorState {
    /// Real part of z.
    pub re: f64,
    /// Imaginary part of z.
    pub im: f64,
    /// Output gate: the neuron fires only while `gate > 0`.
    pub gate: f64,
}

impl Default for ResonatorState {
    fn default() -> Self {
        ResonatorState {
            re: 0.0,
            im: 0.0,
            gate: 1.0,
        }
    }
}

/// Resonate-and-fire neuron; see the module docs.
#[derive(Debug, Clone)]
pub struct Resonator {
    /// The parameters.
    pub params: ResonatorParams,
    rot_re: f64,
    rot_im: f64,
    /// `omega dt` (rad per step).
    angle: f64,
    /// `-dt / tau` (0 when undamped).
    log_rho: f64,
    /// `propagator_pow(m)` for `m < POW_TABLE` (the same expression, so
    /// bitwise the same values; saves a `sin_cos` per event-mode advance).
    pow_table: std::sync::Arc<[(f64, f64)]>,
    /// `v_th^2 (1 -+ THRESHOLD_BAND)` where the squared amplitude decides
    /// `|z| > v_th` (see [`Resonator::above_threshold`]); `(0, 0)` where it
    /// may not.
    th2_band: (f64, f64),
}

/// Gaps (steps) whose propagators are tabulated.
const POW_TABLE: u64 = 4096;
/// Relative band around `v_th^2` inside which `|z| > v_th` is decided by
/// `hypot`: far wider than the rounding of `re^2 + im^2` (3 ulp) or of
/// `hypot` (1 ulp), so outside it the two tests agree.
const THRESHOLD_BAND: f64 = 1e-9;
/// Thresholds whose squares, and the amplitudes near them, are far from
/// underflow and overflow (where `re^2 + im^2` would lose digits).
const SQUARED_TEST_RANGE: (f64, f64) = (1e-100, 1e100);

impl Resonator {
    /// One step's rotation of one neuron (`z <- z e^{i omega dt}` with the
    /// decay, unfused as in `step`); true when it crosses the positive real
    /// axis upwards with the gate open (a spike if `|z| > v_th`).
    #[inline(always)]
    fn rotate_one(&self, re: &mut f64, im: &mut f64, gate: f64) -> bool {
        let i = *im;
        (*re, *im) = self.rotate_once(&ResonatorState {
            re: *re,
            im: i,
            gate,
        });
        i < 0.0 && *im >= 0.0 && *re > 0.0 && gate > 0.0
    }

    /// [`rotate_one`](Self::rotate_one) over eight neurons.
    #[inline(always)]
    fn rotate_lanes(
        &self,
        re: &mut [f64; 8],
        im: &mut [f64; 8],
        gate: &[f64],
        cross: &mut [bool; 8],
    ) {
        for l in 0..8 {
            cross[l] = self.rotate_one(&mut re[l], &mut im[l], gate[l]);
        }
    }

    /// A model with these parameters (validated by [`NeuronModel::prepare`]).
    pub fn new(params: ResonatorParams) -> Self {
        Resonator {
            params,
            rot_re: 1.0,
            rot_im: 0.0,
            angle: 0.0,
            log_rho: 0.0,
            pow_table: std::sync::Arc::new([]),
            th2_band: (0.0, 0.0),
        }
    }

    /// `re.hypot(im) > v_th`, decided by `re^2 + im^2` against `v_th^2`
    /// outside a relative band of [`THRESHOLD_BAND`] and by `hypot` inside
    /// it (or where the threshold is outside [`SQUARED_TEST_RANGE`]): the
    /// same answer, without a `hypot` for almost every test.
    #[inline]
    fn above_threshold(&self, re: f64, im: f64) -> bool {
        let (lo, hi) = self.th2_band;
        if hi > 0.0 {
            let q = re * re + im * im;
            if q > hi {
                return true;
            }
            if q < lo {
                return false;
            }
        }
        re.hypot(im) > self.params.v_th
    }

    /// One step of the free rotation, `(re, im)` after it; the step's own
    /// arithmetic.
    #[inline]
    fn rotate_once(&self, s: &ResonatorState) -> (f64, f64) {
        (
            s.re * self.rot_re - s.im * self.rot_im,
            s.re * self.rot_im + s.im * self.rot_re,
        )
    }

    /// Whether [`NeuronModel::step`] from state `z` fires (the same test,
    /// without the payload).
    #[inline]
    fn step_fires(&self, z: &ResonatorState) -> bool {
        let (re, im) = self.rotate_once(z);
        z.im < 0.0 && im >= 0.0 && re > 0.0 && z.gate > 0.0 && self.above_threshold(re, im)
    }

    /// The one-step propagator `e^{(-1/tau + i omega) dt}` as (re, im)
    /// (valid after `prepare`).
    pub fn propagator(&self) -> (f64, f64) {
        (self.rot_re, self.rot_im)
    }

    /// The `m`-step propagator `rho^m e^{i m omega dt}` as (re, im).
    #[inline]
    fn propagator_pow(&self, m: u64) -> (f64, f64) {
        match self.pow_table.get(m as usize) {
            Some(&z) => z,
            None => self.propagator_pow_direct(m),
        }
    }

    fn propagator_pow_direct(&self, m: u64) -> (f64, f64) {
        let rho = if self.log_rho == 0.0 {
            1.0
        } else {
            (self.log_rho * m as f64).exp()
        };
        let (s, c) = (self.angle * m as f64).sin_cos();
        (rho * c, rho * s)
    }

    fn rotated(&self, s: &ResonatorState, m: u64) -> ResonatorState {
        if m == 0 {
            return *s;
        }
        let (a, b) = self.propagator_pow(m);
        ResonatorState {
            re: s.re * a - s.im * b,
            im: s.re * b + s.im * a,
            gate: s.gate,
        }
    }
}

impl NeuronModel for Resonator {
    type State = ResonatorState;
    const NAME: &'static str = "Resonator";
    const STATE_VARS: &'static [&'static str] = &["re", "im", "gate"];
    const CHANNELS: &'static [&'static str] = &["re", "im"];
    const ADDITIVE_INPUT: &'static [usize] = &[0, 1];
    const EVENT_DRIVEN: bool = true;

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        let p = &self.params;
        require_positive("freq_hz", p.freq_hz)?;
        if p.tau_ms.is_nan() || p.tau_ms <= 0.0 {
            return Err(ParamError::new(
                "tau_ms",
                format!("must be > 0 (or infinite for no decay), got {}", p.tau_ms),
            ));
        }
        require_finite("v_th", p.v_th)?;
        let rho = if p.tau_ms.is_infinite() {
            1.0
        } else {
            (-dt_ms / p.tau_ms).exp()
        };
        let angle = 2.0 * std::f64::consts::PI * p.freq_hz * dt_ms * 1e-3;
        // A finite but huge frequency overflows the angle: NaN states.
        if !angle.is_finite() {
            return Err(ParamError::new(
                "freq_hz",
                format!(
                    "{} Hz turns by more than f64 holds in one step of {dt_ms} ms",
                    p.freq_hz
                ),
            ));
        }
        self.rot_re = rho * angle.cos();
        self.rot_im = rho * angle.sin();
        self.angle = angle;
        self.log_rho = if p.tau_ms.is_infinite() {
            0.0
        } else {
            -dt_ms / p.tau_ms
        };
        self.pow_table = (0..POW_TABLE)
            .map(|m| self.propagator_pow_direct(m))
            .collect();
        let (lo, hi) = SQUARED_TEST_RANGE;
        let th = p.v_th;
        self.th2_band = if (lo..=hi).contains(&th) {
            (
                th * th * (1.0 - THRESHOLD_BAND),
                th * th * (1.0 + THRESHOLD_BAND),
            )
        } else {
            (0.0, 0.0)
        };
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> ResonatorState {
        ResonatorState::default()
    }

    fn read(s: &ResonatorState, var: usize) -> f64 {
        match var {
            0 => s.re,
            1 => s.im,
            _ => s.gate,
        }
    }

    fn write(s: &mut ResonatorState, var: usize, value: f64) {
        match var {
            0 => s.re = value,
            1 => s.im = value,
            _ => s.gate = value,
        }
    }

    fn receive(
        &self,
        s: &mut ResonatorState,
        _index: usize,
        channel: usize,
        value: f64,
        _ctx: &StepCtx,
    ) {
        if channel == 0 {
            s.re += value;
        } else {
            s.im += value;
        }
    }

    #[inline]
    fn step(&self, s: &mut ResonatorState, _index: usize, _u: f64, _ctx: &StepCtx) -> Option<f64> {
        if self.rotate_one(&mut s.re, &mut s.im, s.gate) {
            let amp = s.re.hypot(s.im);
            if amp > self.params.v_th {
                return Some(amp);
            }
        }
        None
    }

    /// Column loop: the same arithmetic as [`receive`](NeuronModel::receive)
    /// then [`step`](NeuronModel::step) per neuron (an input is added only
    /// where it is nonzero, as the engine delivers it; no fused
    /// multiply-add), over the columns directly instead of through a
    /// gathered state.
    fn step_columns(
        &self,
        cols: &mut [&mut [f64]],
        inputs: &mut [&mut [f64]],
        _uniforms: &[f64],
        first: usize,
        len: usize,
        _ctx: &StepCtx,
        spikes: &mut Vec<(u32, f64)>,
    ) {
        let [re, im, gate] = cols else {
            unreachable!("Resonator has three state columns")
        };
        let (re, im, gate) = (&mut re[..len], &mut im[..len], &gate[..len]);
        if let [in_re, in_im] = inputs {
            // Selects, not branches, so that the loop vectorises.
            for ((r, i), (&x, &y)) in re
                .iter_mut()
                .zip(im.iter_mut())
                .zip(in_re[..len].iter().zip(&in_im[..len]))
            {
                *r = if x != 0.0 { *r + x } else { *r };
                *i = if y != 0.0 { *i + y } else { *i };
            }
        }
        // Eight neurons at a time: the rotation and the crossing test
        // vectorise, the rare crossings are checked after.
        const LANES: usize = 8;
        let mut cross = [false; LANES];
        for (k, ((re, im), gate)) in re
            .chunks_mut(LANES)
            .zip(im.chunks_mut(LANES))
            .zip(gate.chunks(LANES))
            .enumerate()
        {
            if re.len() == LANES {
                self.rotate_lanes(
                    re.try_into().unwrap(),
                    im.try_into().unwrap(),
                    gate,
                    &mut cross,
                );
            } else {
                for l in 0..re.len() {
                    cross[l] = self.rotate_one(&mut re[l], &mut im[l], gate[l]);
                }
            }
            for (l, _) in cross[..re.len()].iter().enumerate().filter(|c| *c.1) {
                let amp = re[l].hypot(im[l]);
                if amp > self.params.v_th {
                    spikes.push(((first + k * LANES + l) as u32, amp));
                }
            }
        }
    }

    fn advance(&self, s: &mut ResonatorState, _index: usize, from: u64, to: u64) {
        *s = self.rotated(s, to.saturating_sub(from));
    }

    fn next_spike(&self, s: &ResonatorState, _index: usize, from: u64) -> Option<u64> {
        if s.gate <= 0.0 {
            return None;
        }
        // `|z| = 0` or not finite, without the `hypot`.
        if (s.re == 0.0 && s.im == 0.0)
            || !s.re.is_finite()
            || !s.im.is_finite()
            || self.angle <= 0.0
        {
            return None;
        }
        // The amplitude only falls (or stays): undamped and at most the
        // threshold, it never fires.
        let amp = if self.log_rho == 0.0 {
            if !self.above_threshold(s.re, s.im) {
                return None;
            }
            f64::NAN
        } else {
            s.re.hypot(s.im)
        };
        // The step's own test on the state the engine will have at `from + j`.
        let fires = |j: u64| self.step_fires(&self.rotated(s, j));
        let two_pi = 2.0 * std::f64::consts::PI;
        let theta = self.angle;
        let steps_per_turn = (two_pi / theta).ceil() as u64;
        if theta > std::f64::consts::FRAC_PI_2 {
            // Fewer than 4 steps a cycle: the phase test is unreliable; scan.
            return (0..4 * steps_per_turn + 4)
                .find(|&j| fires(j))
                .map(|j| from + j);
        }
        let phi = s.im.atan2(s.re);
        let mut k = if phi < 0.0 { 0.0 } else { 1.0 };
        // Crossings come once a turn.
        for _ in 0..3 {
            let c = (two_pi * k - phi) / theta;
            let j = (c.ceil() - 1.0).max(0.0) as u64;
            if self.log_rho != 0.0 {
                let reach = amp * (self.log_rho * (j + 1) as f64).exp();
                if reach <= self.params.v_th {
                    return None;
                }
            }
            for jj in [j.saturating_sub(1), j, j + 1] {
                if fires(jj) {
                    return Some(from + jj);
                }
            }
            k += 1.0;
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frequency_whose_step_angle_overflows_is_refused() {
        // 1e308 Hz: a finite frequency, an infinite angle, NaN states.
        let params = |freq_hz| ResonatorParams {
            freq_hz,
            tau_ms: 10.0,
            v_th: 0.5,
        };
        let err = Resonator::new(params(1e308)).prepare(0.1).unwrap_err();
        assert_eq!(err.name, "freq_hz");
        assert!(Resonator::new(params(1e300)).prepare(0.1).is_ok());
    }

    #[test]
    fn the_squared_threshold_test_is_the_hypot_test() {
        // Amplitudes on both sides of the threshold, within a few ulp of it,
        // and far from it; thresholds inside and outside the squared
        // test's range (where `hypot` decides every case).
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut uniform = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        for v_th in [1e-9, 0.3, 1.0, 7.5e40, 1e-120, 1e120, 0.0, -1.0] {
            let mut m = Resonator::new(ResonatorParams {
                freq_hz: 10.0,
                tau_ms: f64::INFINITY,
                v_th,
            });
            m.prepare(0.1).unwrap();
            for _ in 0..20_000 {
                let angle = uniform() * std::f64::consts::TAU;
                let r = match (uniform() * 4.0) as u32 {
                    0 => v_th * (1.0 + (uniform() - 0.5) * 1e-14),
                    1 => v_th * (1.0 + (uniform() - 0.5) * 4e-9),
                    2 => v_th.abs() * uniform() * 3.0,
                    _ => f64::from_bits(
                        v_th.to_bits()
                            .wrapping_add((uniform() * 9.0) as u64)
                            .wrapping_sub(4),
                    ),
                };
                let (re, im) = (r * angle.cos(), r * angle.sin());
                assert_eq!(
                    m.above_threshold(re, im),
                    re.hypot(im) > v_th,
                    "v_th {v_th}, re {re:e}, im {im:e}"
                );
            }
            for (re, im) in [
                (0.0, 0.0),
                (f64::NAN, 1.0),
                (f64::INFINITY, 0.0),
                (1e300, 1e300),
                (1e-310, 0.0),
            ] {
                assert_eq!(
                    m.above_threshold(re, im),
                    re.hypot(im) > v_th,
                    "{v_th} {re} {im}"
                );
            }
        }
    }

    #[test]
    fn the_column_loop_is_bitwise_the_per_neuron_step() {
        let mut model = Resonator::new(ResonatorParams {
            freq_hz: 37.0,
            tau_ms: 40.0,
            v_th: 0.3,
        });
        model.prepare(0.1).unwrap();
        let ctx = StepCtx {
            step: 5,
            dt_ms: 0.1,
        };
        // A small deterministic generator: values of both signs, exact
        // zeros and negative zeros among states and inputs.
        let mut x = 0x2545_f491_u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            match x % 7 {
                0 => 0.0,
                1 => -0.0,
                _ => (x % 2001) as f64 / 1000.0 - 1.0,
            }
        };
        let n = 500;
        let mut start: Vec<Vec<f64>> = (0..3).map(|_| (0..n).map(|_| next()).collect()).collect();
        let inputs: Vec<Vec<f64>> = (0..2).map(|_| (0..n).map(|_| next()).collect()).collect();
        // Every fifth neuron just below the crossing that fires.
        for j in (0..n).step_by(5) {
            (start[0][j], start[1][j], start[2][j]) = (0.8, -0.004, 1.0);
        }
        for with_inputs in [true, false] {
            let mut cols = start.clone();
            let mut expected = Vec::new();
            let mut want_cols = start.clone();
            for j in 0..n {
                let mut st = ResonatorState {
                    re: want_cols[0][j],
                    im: want_cols[1][j],
                    gate: want_cols[2][j],
                };
                if with_inputs {
                    for (c, input) in inputs.iter().enumerate() {
                        if input[j] != 0.0 {
                            model.receive(&mut st, j, c, input[j], &ctx);
                        }
                    }
                }
                if let Some(p) = model.step(&mut st, j, 0.0, &ctx) {
                    expected.push(((10 + j) as u32, p));
                }
                want_cols[0][j] = st.re;
                want_cols[1][j] = st.im;
            }
            let mut got = Vec::new();
            let mut ins = inputs.clone();
            let mut refs: Vec<&mut [f64]> = cols.iter_mut().map(|c| c.as_mut_slice()).collect();
            let mut in_refs: Vec<&mut [f64]> = if with_inputs {
                ins.iter_mut().map(|c| c.as_mut_slice()).collect()
            } else {
                Vec::new()
            };
            model.step_columns(&mut refs, &mut in_refs, &[], 10, n, &ctx, &mut got);
            let bits =
                |v: &Vec<Vec<f64>>| v.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&cols), bits(&want_cols));
            assert_eq!(got, expected);
            assert!(got.len() > 10, "{}", got.len());
        }
    }

    #[test]
    fn undamped_rotation_keeps_the_amplitude_and_period() {
        let mut m = Resonator::new(ResonatorParams {
            freq_hz: 10.0,
            tau_ms: f64::INFINITY,
            v_th: 0.5,
        });
        m.prepare(0.1).unwrap();
        let ctx = StepCtx {
            step: 0,
            dt_ms: 0.1,
        };
        let mut s = ResonatorState::default();
        m.receive(&mut s, 0, 0, 1.0, &ctx);
        let mut spikes = vec![];
        for n in 0..9_500u64 {
            if let Some(p) = m.step(&mut s, 0, 0.0, &ctx) {
                spikes.push((n, p));
            }
        }
        // Phase 0 kick at step 0: crossings every 1000 steps, amplitude 1.
        assert_eq!(spikes.len(), 9);
        for (c, (n, p)) in spikes.iter().enumerate() {
            assert!((*n as i64 - 1000 * (c as i64 + 1)).abs() <= 1, "{n}");
            assert!((p - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn damping_and_bad_parameters() {
        let mut m = Resonator::new(ResonatorParams {
            freq_hz: 10.0,
            tau_ms: 50.0,
            v_th: 0.0,
        });
        m.prepare(0.1).unwrap();
        let (a, b) = m.propagator();
        assert!((a.hypot(b) - (-0.1f64 / 50.0).exp()).abs() < 1e-15);
        let mut bad = Resonator::new(ResonatorParams {
            freq_hz: 10.0,
            tau_ms: -1.0,
            v_th: 0.0,
        });
        assert_eq!(bad.prepare(0.1).unwrap_err().name, "tau_ms");
    }
}
