//! Leaky integrate-and-fire neuron with current-based exponential synapses
//! (the model of the Vogels-Abbott / Brette et al. CUBA benchmark).
//!
//! # Equations
//!
//! ```text
//! dv/dt   = (E_l - v + I_e + I_i) / tau_m      (held while refractory)
//! dI_e/dt = -I_e / tau_e
//! dI_i/dt = -I_i / tau_i
//! on an input spike of weight w (mV) on channel exc / inh:  I_e += w / I_i += w
//! threshold: v > V_th (and not refractory)  ->  spike, v <- V_r
//! ```
//!
//! The synaptic "currents" are in mV (they are the voltage the current
//! would hold the membrane at), as in Brian2's `examples/CUBA.py`.
//!
//! # Integration: exact exponential (no Euler)
//!
//! The system is linear, so one step of length `dt` is its exact solution
//! (with `x = v - E_l`, `a_m = e^{-dt/tau_m}`, `a_e = e^{-dt/tau_e}`):
//!
//! ```text
//! x'   = a_m x + k_e I_e + k_i I_i,   k_e = tau_e (a_e - a_m) / (tau_e - tau_m)
//! I_e' = a_e I_e,  I_i' = a_i I_i
//! ```
//!
//! (`k_e = (dt / tau_m) a_m` when `tau_e = tau_m`). During the refractory
//! period `v` is held at `V_r` (where the reset left it) and the currents
//! keep decaying, as with Brian2's `(unless refractory)`. (Brian2 holds
//! whatever value `v` has; the two differ only if `v` is overwritten during
//! a refractory period.)
//!
//! # Refractory period
//!
//! `R = floor(t_ref / dt + 0.001)` steps (Brian2's `timestep()` rounding).
//! After a spike at step `k`, steps `k+1 .. k+R-1` hold `v` and cannot
//! fire; step `k+R` integrates again. This is Brian2's
//! `timestep(t - lastspike) >= timestep(refractory)`.
//!
//! # Event-driven (between inputs)
//!
//! Without input the state after `k` steps has the closed form of the
//! linear map above (`K_s(k) = tau_s (a_s^k - a_m^k) / (tau_s - tau_m)`,
//! or `k (dt / tau_m) a_m^k` when `tau_s = tau_m`):
//!
//! ```text
//! x_k = a_m^k x_0 + K_e(k) I_e0 + K_i(k) I_i0,   I_s,k = a_s^k I_s0
//! ```
//!
//! after the refractory steps still to hold (`v = V_r` while they last).
//! [`next_spike`](NeuronModel::next_spike) steps a copy until it fires,
//! until no input-free future can reach the threshold, or until the state
//! stops changing: no input-free future can fire when
//!
//! ```text
//! E_l + max(x_0, 0) + k*_e max(I_e0, 0) + k*_i max(I_i0, 0) < V_th - margin,
//! k*_s = max_t K_s(t) = r^(1 / (1 - r)),  r = tau_s / tau_m  (e^-1 at r = 1)
//! ```
//!
//! (`x_0 = V_r - E_l` while refractory). It looks [`LOOKAHEAD_STEPS`]
//! ahead at most and otherwise returns a wake-up at that step: the engine
//! steps the neuron then (no spike) and predicts again. So every scheduled
//! gap is at most [`LOOKAHEAD_STEPS`] long, and
//! [`advance`](NeuronModel::advance) repeats the step itself over such
//! gaps (bitwise the clock mode); only a gap after a proof of silence can
//! be longer, and there the closed form is used (the clock mode's values
//! to float rounding, with no spike to move). The look-ahead also bounds
//! the work per touch of a driven neuron, whose prediction the next input
//! would discard anyway.
//! The engine's `Mode::Auto` keeps LIF networks in the clock
//! mode ([`AUTO_EVENT`](NeuronModel::AUTO_EVENT) is false): networks like
//! CUBA drive every neuron at every step.

use crate::{
    require_finite, require_non_negative, require_positive, NeuronModel, ParamError, StepCtx,
};

/// Parameters of [`CubaLif`].
#[derive(Debug, Clone, PartialEq)]
pub struct LifParams {
    /// Membrane time constant (ms).
    pub tau_m_ms: f64,
    /// Leak reversal potential E_l (mV).
    pub v_rest_mv: f64,
    /// Threshold V_th (mV); fires when v > V_th.
    pub v_th_mv: f64,
    /// Reset potential V_r (mV).
    pub v_reset_mv: f64,
    /// Absolute refractory period (ms).
    pub t_ref_ms: f64,
    /// Excitatory synaptic time constant (ms).
    pub tau_e_ms: f64,
    /// Inhibitory synaptic time constant (ms).
    pub tau_i_ms: f64,
    /// Initial membrane potential (mV) of every neuron (set per neuron
    /// through the engine's state setter).
    pub v_init_mv: f64,
}

impl LifParams {
    /// The CUBA benchmark's neuron: tau_m 20 ms, E_l -49 mV, V_th -50 mV,
    /// V_r -60 mV, refractory 5 ms, tau_e 5 ms, tau_i 10 ms.
    pub fn cuba() -> Self {
        LifParams {
            tau_m_ms: 20.0,
            v_rest_mv: -49.0,
            v_th_mv: -50.0,
            v_reset_mv: -60.0,
            t_ref_ms: 5.0,
            tau_e_ms: 5.0,
            tau_i_ms: 10.0,
            v_init_mv: -60.0,
        }
    }
}

/// State of one [`CubaLif`] neuron.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LifState {
    /// Membrane potential (mV).
    pub v_mv: f64,
    /// Excitatory synaptic input (mV).
    pub i_e_mv: f64,
    /// Inhibitory synaptic input (mV).
    pub i_i_mv: f64,
    /// Refractory steps still to hold (a whole number).
    pub refractory_steps: f64,
}

/// How far a [`CubaLif`] spike prediction looks ahead, and the longest gap
/// its `advance` covers by repeating the step (see the module docs).
pub const LOOKAHEAD_STEPS: u64 = 64;

/// LIF with exponential current synapses; see the module docs.
#[derive(Debug, Clone)]
pub struct CubaLif {
    /// The parameters.
    pub params: LifParams,
    a_m: f64,
    a_e: f64,
    a_i: f64,
    k_e: f64,
    k_i: f64,
    ref_steps: f64,
    dt_ms: f64,
    /// Peaks of the membrane's response to a unit synaptic input.
    peak_e: f64,
    peak_i: f64,
}

/// `max_t` of the membrane's response to a unit input of a synapse with
/// time constant `tau_s`: `r^(1 / (1 - r))`, `r = tau_s / tau_m`.
fn response_peak(tau_s: f64, tau_m: f64) -> f64 {
    let r = tau_s / tau_m;
    if (r - 1.0).abs() <= 1e-9 {
        (-1.0f64).exp()
    } else {
        r.powf(1.0 / (1.0 - r))
    }
}

fn coupling(tau_s: f64, tau_m: f64, dt: f64, a_s: f64, a_m: f64) -> f64 {
    if (tau_s - tau_m).abs() <= 1e-12 * tau_m {
        dt / tau_m * a_m
    } else {
        tau_s * (a_s - a_m) / (tau_s - tau_m)
    }
}

impl CubaLif {
    /// A model with these parameters (validated by [`NeuronModel::prepare`]).
    pub fn new(params: LifParams) -> Self {
        CubaLif {
            params,
            a_m: 0.0,
            a_e: 0.0,
            a_i: 0.0,
            k_e: 0.0,
            k_i: 0.0,
            ref_steps: 0.0,
            dt_ms: 0.0,
            peak_e: 0.0,
            peak_i: 0.0,
        }
    }

    /// True when no input-free future of `s` reaches the threshold (the
    /// bound of the module docs, with a margin for rounding).
    fn cannot_fire(&self, s: &LifState) -> bool {
        let p = &self.params;
        let x = if s.refractory_steps > 0.0 {
            p.v_reset_mv - p.v_rest_mv
        } else {
            s.v_mv - p.v_rest_mv
        };
        let rise = x.max(0.0) + self.peak_e * s.i_e_mv.max(0.0) + self.peak_i * s.i_i_mv.max(0.0);
        let scale = p.v_rest_mv.abs() + p.v_th_mv.abs() + x.abs() + rise;
        p.v_rest_mv + rise * (1.0 + 1e-9) < p.v_th_mv - 1e-9 * scale
    }

    /// The closed form of `k` input-free steps (module docs).
    fn free_steps(&self, s: &mut LifState, mut k: u64) {
        let p = &self.params;
        let decay = |tau_ms: f64, steps: u64| (-(steps as f64) * self.dt_ms / tau_ms).exp();
        if s.refractory_steps > 0.0 && k > 0 {
            let hold = k.min(s.refractory_steps as u64);
            s.v_mv = p.v_reset_mv;
            s.refractory_steps -= hold as f64;
            s.i_e_mv *= decay(p.tau_e_ms, hold);
            s.i_i_mv *= decay(p.tau_i_ms, hold);
            k -= hold;
        }
        if k == 0 {
            return;
        }
        let t_ms = k as f64 * self.dt_ms;
        s.v_mv = self.free_trajectory(s, t_ms);
        s.i_e_mv *= decay(p.tau_e_ms, k);
        s.i_i_mv *= decay(p.tau_i_ms, k);
    }

    fn ctx(&self, step: u64) -> StepCtx {
        StepCtx {
            step,
            dt_ms: self.dt_ms,
        }
    }

    /// Refractory period in steps (valid after `prepare`).
    pub fn refractory_steps(&self) -> u64 {
        self.ref_steps as u64
    }

    /// Closed-form free membrane trajectory: `v(t)` for `t_ms` after a state
    /// `(v0, I_e0, I_i0)` with no further input and no threshold.
    pub fn free_trajectory(&self, state: &LifState, t_ms: f64) -> f64 {
        let p = &self.params;
        let a_m = (-t_ms / p.tau_m_ms).exp();
        let a_e = (-t_ms / p.tau_e_ms).exp();
        let a_i = (-t_ms / p.tau_i_ms).exp();
        let k_e = coupling(p.tau_e_ms, p.tau_m_ms, t_ms, a_e, a_m);
        let k_i = coupling(p.tau_i_ms, p.tau_m_ms, t_ms, a_i, a_m);
        p.v_rest_mv + (state.v_mv - p.v_rest_mv) * a_m + k_e * state.i_e_mv + k_i * state.i_i_mv
    }
}

impl NeuronModel for CubaLif {
    type State = LifState;
    const NAME: &'static str = "CubaLif";
    const STATE_VARS: &'static [&'static str] = &["v", "i_e", "i_i", "refractory"];
    const CHANNELS: &'static [&'static str] = &["exc", "inh"];
    const CLEARS_INPUTS: bool = true;
    const ADDITIVE_INPUT: &'static [usize] = &[1, 2];
    const EVENT_DRIVEN: bool = true;
    const AUTO_EVENT: bool = false;

    fn advance(&self, s: &mut LifState, index: usize, from: u64, to: u64) {
        let k = to - from;
        if k <= LOOKAHEAD_STEPS {
            for n in from..to {
                let fired = self.step(s, index, 0.0, &self.ctx(n));
                debug_assert!(fired.is_none(), "advance over a step with a spike");
            }
        } else {
            self.free_steps(s, k);
        }
    }

    fn next_spike(&self, state: &LifState, index: usize, from: u64) -> Option<u64> {
        let mut s = *state;
        for n in from..from.saturating_add(LOOKAHEAD_STEPS) {
            if self.cannot_fire(&s) {
                return None;
            }
            let before = s;
            if self.step(&mut s, index, 0.0, &self.ctx(n)).is_some() {
                return Some(n);
            }
            if s == before {
                return None; // a fixed point: every later step is this one
            }
        }
        Some(from.saturating_add(LOOKAHEAD_STEPS))
    }

    fn prepare(&mut self, dt_ms: f64) -> Result<(), ParamError> {
        let p = &self.params;
        require_positive("tau_m_ms", p.tau_m_ms)?;
        require_positive("tau_e_ms", p.tau_e_ms)?;
        require_positive("tau_i_ms", p.tau_i_ms)?;
        require_non_negative("t_ref_ms", p.t_ref_ms)?;
        require_finite("v_rest_mv", p.v_rest_mv)?;
        require_finite("v_th_mv", p.v_th_mv)?;
        require_finite("v_reset_mv", p.v_reset_mv)?;
        require_finite("v_init_mv", p.v_init_mv)?;
        self.a_m = (-dt_ms / p.tau_m_ms).exp();
        self.a_e = (-dt_ms / p.tau_e_ms).exp();
        self.a_i = (-dt_ms / p.tau_i_ms).exp();
        self.k_e = coupling(p.tau_e_ms, p.tau_m_ms, dt_ms, self.a_e, self.a_m);
        self.k_i = coupling(p.tau_i_ms, p.tau_m_ms, dt_ms, self.a_i, self.a_m);
        self.ref_steps = (p.t_ref_ms / dt_ms + 1e-3).floor();
        self.dt_ms = dt_ms;
        self.peak_e = response_peak(p.tau_e_ms, p.tau_m_ms);
        self.peak_i = response_peak(p.tau_i_ms, p.tau_m_ms);
        Ok(())
    }

    fn initial_state(&self, _index: usize) -> LifState {
        LifState {
            v_mv: self.params.v_init_mv,
            ..LifState::default()
        }
    }

    fn read(s: &LifState, var: usize) -> f64 {
        match var {
            0 => s.v_mv,
            1 => s.i_e_mv,
            2 => s.i_i_mv,
            _ => s.refractory_steps,
        }
    }

    fn write(s: &mut LifState, var: usize, value: f64) {
        match var {
            0 => s.v_mv = value,
            1 => s.i_e_mv = value,
            2 => s.i_i_mv = value,
            _ => s.refractory_steps = value,
        }
    }

    fn receive(&self, s: &mut LifState, _index: usize, channel: usize, value: f64, _ctx: &StepCtx) {
        if channel == 0 {
            s.i_e_mv += value;
        } else {
            s.i_i_mv += value;
        }
    }

    #[inline]
    fn step(&self, s: &mut LifState, _index: usize, _u: f64, _ctx: &StepCtx) -> Option<f64> {
        let p = &self.params;
        let active = s.refractory_steps <= 0.0;
        if active {
            s.v_mv = p.v_rest_mv
                + (s.v_mv - p.v_rest_mv) * self.a_m
                + self.k_e * s.i_e_mv
                + self.k_i * s.i_i_mv;
        } else {
            // Held at the reset value (where the spike left it).
            s.v_mv = p.v_reset_mv;
            s.refractory_steps -= 1.0;
        }
        s.i_e_mv *= self.a_e;
        s.i_i_mv *= self.a_i;
        if active && s.v_mv > p.v_th_mv {
            s.v_mv = p.v_reset_mv;
            s.refractory_steps = (self.ref_steps - 1.0).max(0.0);
            Some(1.0)
        } else {
            None
        }
    }

    /// Column loop: the same arithmetic as [`step`](NeuronModel::step), in a
    /// form the compiler vectorises (a branch-free update pass, compiled
    /// for AVX2 when the CPU has it, then a threshold pass). No fused
    /// multiply-add is used, so every path gives bitwise the same values.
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
        let [v, ie, ii, refr] = cols else {
            unreachable!("CubaLif has four state columns")
        };
        let (v, ie, ii, refr) = (
            &mut v[..len],
            &mut ie[..len],
            &mut ii[..len],
            &mut refr[..len],
        );
        let k = UpdateConsts {
            el: self.params.v_rest_mv,
            am: self.a_m,
            ae: self.a_e,
            ai: self.a_i,
            ke: self.k_e,
            ki: self.k_i,
            th: self.params.v_th_mv,
            vr: self.params.v_reset_mv,
            reset_refr: (self.ref_steps - 1.0).max(0.0),
        };
        let out = Spikes {
            first,
            list: spikes,
        };
        // No inputs: the engine knows the ring slot is empty (all zeros).
        let (exc, inh): (&mut [f64], &mut [f64]) = match inputs {
            [exc, inh] => (&mut exc[..len], &mut inh[..len]),
            _ => (&mut [], &mut []),
        };
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked just above).
                unsafe { update_avx2(&k, v, ie, ii, refr, exc, inh, out) }
            } else {
                update(&k, v, ie, ii, refr, exc, inh, out)
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        update(&k, v, ie, ii, refr, exc, inh, out);
    }
}

/// Propagators of one step, gathered for the column loop.
struct UpdateConsts {
    el: f64,
    am: f64,
    ae: f64,
    ai: f64,
    ke: f64,
    ki: f64,
    th: f64,
    vr: f64,
    reset_refr: f64,
}

/// Where the column loop puts its spikes.
struct Spikes<'a> {
    first: usize,
    list: &'a mut Vec<(u32, f64)>,
}

/// Neurons per block: the update runs branch-free over a block, then the
/// (rare) spikes of the block are found and reset while it is still in L1.
const BLOCK: usize = 64;

/// The exact update of every neuron of a chunk, then threshold and reset.
/// Consumes (zeroes) the inputs.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn update(
    k: &UpdateConsts,
    v: &mut [f64],
    ie: &mut [f64],
    ii: &mut [f64],
    refr: &mut [f64],
    exc: &mut [f64],
    inh: &mut [f64],
    out: Spikes<'_>,
) {
    let has_input = !exc.is_empty();
    let len = v.len();
    for b in 0..len.div_ceil(BLOCK) {
        let r = b * BLOCK..((b + 1) * BLOCK).min(len);
        let (v, ie, ii, refr) = (
            &mut v[r.clone()],
            &mut ie[r.clone()],
            &mut ii[r.clone()],
            &mut refr[r.clone()],
        );
        let marked = if has_input {
            update_block(k, v, ie, ii, refr, &mut exc[r.clone()], &mut inh[r])
        } else {
            update_block_no_input(k, v, ie, ii, refr)
        };
        if marked > 0 {
            for (o, r) in refr.iter_mut().enumerate() {
                if *r < 0.0 {
                    v[o] = k.vr;
                    *r = k.reset_refr;
                    out.list.push(((out.first + b * BLOCK + o) as u32, 1.0));
                }
            }
        }
    }
}

/// Branch-free update of one block; a neuron that ends above threshold (and
/// was not refractory) is marked with refractory = -1. Returns the number
/// of marked neurons.
#[inline(always)]
fn update_block(
    k: &UpdateConsts,
    v: &mut [f64],
    ie: &mut [f64],
    ii: &mut [f64],
    refr: &mut [f64],
    exc: &mut [f64],
    inh: &mut [f64],
) -> usize {
    let len = v.len();
    let (ie, ii, refr, exc, inh) = (
        &mut ie[..len],
        &mut ii[..len],
        &mut refr[..len],
        &mut exc[..len],
        &mut inh[..len],
    );
    let mut marked = 0usize;
    for j in 0..len {
        // Same additions as `receive` (x + 0.0 == x, so adding every
        // channel unconditionally changes no value).
        let ge = ie[j] + exc[j];
        let gi = ii[j] + inh[j];
        marked += step_lanes(k, &mut v[j], &mut ie[j], &mut ii[j], &mut refr[j], ge, gi) as usize;
        exc[j] = 0.0;
        inh[j] = 0.0;
    }
    marked
}

/// One neuron of a block update with synaptic currents `ge`, `gi` (inputs
/// already added): exact step, refractory hold, threshold, and decay of the
/// currents; returns whether it fired. Branch-free so the block loops
/// vectorise.
#[inline(always)]
fn step_lanes(
    k: &UpdateConsts,
    v: &mut f64,
    ie: &mut f64,
    ii: &mut f64,
    refr: &mut f64,
    ge: f64,
    gi: f64,
) -> bool {
    let r = *refr;
    let active = r <= 0.0;
    let integrated = k.el + (*v - k.el) * k.am + k.ke * ge + k.ki * gi;
    // Refractory neurons are held at V_r (a select of two computed values,
    // which vectorises without a masked store).
    let vn = if active { integrated } else { k.vr };
    *v = vn;
    let counted = if active { r } else { r - 1.0 };
    let fire = active & (vn > k.th);
    *refr = if fire { -1.0 } else { counted };
    *ie = ge * k.ae;
    *ii = gi * k.ai;
    fire
}

/// [`update_block`] with all-zero inputs (`x + 0.0 == x`: the same values).
#[inline(always)]
fn update_block_no_input(
    k: &UpdateConsts,
    v: &mut [f64],
    ie: &mut [f64],
    ii: &mut [f64],
    refr: &mut [f64],
) -> usize {
    let len = v.len();
    let (ie, ii, refr) = (&mut ie[..len], &mut ii[..len], &mut refr[..len]);
    let mut marked = 0usize;
    for j in 0..len {
        let (ge, gi) = (ie[j], ii[j]);
        marked += step_lanes(k, &mut v[j], &mut ie[j], &mut ii[j], &mut refr[j], ge, gi) as usize;
    }
    marked
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
/// # Safety
/// The CPU must support AVX2.
unsafe fn update_avx2(
    k: &UpdateConsts,
    v: &mut [f64],
    ie: &mut [f64],
    ii: &mut [f64],
    refr: &mut [f64],
    exc: &mut [f64],
    inh: &mut [f64],
    out: Spikes<'_>,
) {
    update(k, v, ie, ii, refr, exc, inh, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctx(step: u64) -> StepCtx {
        StepCtx { step, dt_ms: 0.1 }
    }

    #[test]
    fn prepare_rejects_bad_time_constants() {
        let mut p = LifParams::cuba();
        p.tau_m_ms = -1.0;
        assert_eq!(CubaLif::new(p).prepare(0.1).unwrap_err().name, "tau_m_ms");
        let mut p = LifParams::cuba();
        p.t_ref_ms = f64::NAN;
        assert_eq!(CubaLif::new(p).prepare(0.1).unwrap_err().name, "t_ref_ms");
    }

    #[test]
    fn one_step_matches_the_closed_form_with_synaptic_input() {
        let mut m = CubaLif::new(LifParams {
            v_rest_mv: -70.0,
            ..LifParams::cuba()
        });
        m.prepare(0.1).unwrap();
        let mut s = LifState {
            v_mv: -65.0,
            i_e_mv: 3.0,
            i_i_mv: -1.5,
            refractory_steps: 0.0,
        };
        let expect = m.free_trajectory(&s, 0.1);
        m.step(&mut s, 0, 0.0, &ctx(0));
        assert!((s.v_mv - expect).abs() < 1e-12);
        // Equal time constants use the degenerate coupling.
        let mut m2 = CubaLif::new(LifParams {
            tau_e_ms: 20.0,
            v_rest_mv: -70.0,
            ..LifParams::cuba()
        });
        m2.prepare(0.1).unwrap();
        let mut s2 = LifState {
            v_mv: -70.0,
            i_e_mv: 2.0,
            ..LifState::default()
        };
        for _ in 0..100 {
            m2.step(&mut s2, 0, 0.0, &ctx(0));
        }
        // v(t) - E_l = I_0 (t / tau) e^{-t/tau} at t = 10 ms.
        let expect = -70.0 + 2.0 * 0.5 * (-0.5f64).exp();
        assert!((s2.v_mv - expect).abs() < 1e-10, "{} vs {expect}", s2.v_mv);
    }

    #[test]
    fn column_loop_is_bitwise_the_per_neuron_step() {
        let mut m = CubaLif::new(LifParams::cuba());
        m.prepare(0.1).unwrap();
        let n = 37;
        let mut states: Vec<LifState> = (0..n)
            .map(|i| LifState {
                v_mv: -60.0 + 10.5 * (i as f64 / n as f64),
                i_e_mv: (i % 3) as f64,
                i_i_mv: -((i % 5) as f64),
                refractory_steps: (i % 4) as f64,
            })
            .collect();
        let mut cols: Vec<Vec<f64>> = (0..4)
            .map(|k| states.iter().map(|s| CubaLif::read(s, k)).collect())
            .collect();
        for step in 0..300u64 {
            let quiet = step % 5 == 0;
            let mut exc: Vec<f64> = (0..n)
                .map(|i| {
                    if !quiet && (i + step as usize) % 7 == 0 {
                        1.62
                    } else {
                        0.0
                    }
                })
                .collect();
            let mut inh: Vec<f64> = (0..n)
                .map(|i| {
                    if !quiet && (i + step as usize) % 11 == 0 {
                        -9.0
                    } else {
                        0.0
                    }
                })
                .collect();
            let mut want = Vec::new();
            for (i, s) in states.iter_mut().enumerate() {
                if exc[i] != 0.0 {
                    m.receive(s, i, 0, exc[i], &ctx(step));
                }
                if inh[i] != 0.0 {
                    m.receive(s, i, 1, inh[i], &ctx(step));
                }
                if let Some(p) = m.step(s, i, 0.0, &ctx(step)) {
                    want.push((i as u32, p));
                }
            }
            let mut got = Vec::new();
            let mut refs: Vec<&mut [f64]> = cols.iter_mut().map(|c| c.as_mut_slice()).collect();
            if exc.iter().chain(&inh).all(|&x| x == 0.0) {
                // The engine passes no inputs for an empty ring slot.
                m.step_columns(&mut refs, &mut [], &[], 0, n, &ctx(step), &mut got);
            } else {
                m.step_columns(
                    &mut refs,
                    &mut [&mut exc, &mut inh],
                    &[],
                    0,
                    n,
                    &ctx(step),
                    &mut got,
                );
            }
            assert!(exc.iter().chain(&inh).all(|&x| x == 0.0), "inputs consumed");
            assert_eq!(want, got, "step {step}");
            for (i, s) in states.iter().enumerate() {
                for (k, col) in cols.iter().enumerate() {
                    // Value equality (-0.0 == 0.0: the column loop adds +0.0).
                    assert_eq!(CubaLif::read(s, k), col[i]);
                }
            }
        }
    }

    /// States on a grid: membrane below, near and above threshold, either
    /// current sign, refractory or not, for rests below and above threshold.
    fn states_and_models() -> Vec<(CubaLif, LifState)> {
        let mut out = Vec::new();
        for v_rest in [-70.0, -50.0 - 1e-9, -49.0] {
            for tau_e in [2.0, 20.0, 5.0] {
                let mut m = CubaLif::new(LifParams {
                    v_rest_mv: v_rest,
                    tau_e_ms: tau_e,
                    ..LifParams::cuba()
                });
                m.prepare(0.1).unwrap();
                for v in [-75.0, -60.0, -51.0, -50.0001] {
                    for i_e in [0.0, 3.0, 40.0, 130.0] {
                        for i_i in [-30.0, 0.0, 8.0] {
                            for refr in [0.0, 20.0] {
                                let s = LifState {
                                    v_mv: v,
                                    i_e_mv: i_e,
                                    i_i_mv: i_i,
                                    refractory_steps: refr,
                                };
                                out.push((m.clone(), s));
                            }
                        }
                    }
                }
            }
        }
        out
    }

    /// The first step at which the clock steps of `s` fire (within `max`).
    fn clock_first_spike(m: &CubaLif, s: &LifState, from: u64, max: u64) -> Option<u64> {
        let mut s = *s;
        (from..from + max).find(|&n| m.step(&mut s, 0, 0.0, &ctx(n)).is_some())
    }

    #[test]
    fn predicted_spikes_are_the_clock_steps_first_spike() {
        let (mut fired, mut silent) = (0, 0);
        for (m, s) in states_and_models() {
            const HORIZON: u64 = 60_000;
            let want = clock_first_spike(&m, &s, 7, HORIZON);
            // Follow wake-ups the way the engine does: step, predict again.
            let (mut state, mut from) = (s, 7u64);
            let got = loop {
                match m.next_spike(&state, 0, from) {
                    Some(n) if n < 7 + HORIZON => {
                        m.advance(&mut state, 0, from, n);
                        if m.step(&mut state, 0, 0.0, &ctx(n)).is_some() {
                            break Some(n);
                        }
                        from = n + 1;
                    }
                    _ => break None,
                }
            };
            assert_eq!(got, want, "{:?} rest {}", s, m.params.v_rest_mv);
            if want.is_some() {
                fired += 1;
            } else {
                silent += 1;
            }
        }
        assert!(
            fired > 100 && silent > 100,
            "{fired} fired, {silent} silent"
        );
    }

    #[test]
    fn advance_is_the_clock_steps_over_short_gaps_and_close_over_long_ones() {
        for (m, s) in states_and_models() {
            let spike = clock_first_spike(&m, &s, 0, 20_000).unwrap_or(20_000);
            for gap in [1, 2, LOOKAHEAD_STEPS, LOOKAHEAD_STEPS + 1, 5_000, 19_999] {
                if gap >= spike {
                    continue; // advance is only asked over spike-free gaps
                }
                let mut stepped = s;
                for n in 0..gap {
                    m.step(&mut stepped, 0, 0.0, &ctx(n));
                }
                let mut jumped = s;
                m.advance(&mut jumped, 0, 0, gap);
                if gap <= LOOKAHEAD_STEPS {
                    assert_eq!(jumped, stepped, "gap {gap}");
                } else {
                    assert_eq!(jumped.refractory_steps, stepped.refractory_steps);
                    for (a, b) in [
                        (jumped.v_mv, stepped.v_mv),
                        (jumped.i_e_mv, stepped.i_e_mv),
                        (jumped.i_i_mv, stepped.i_i_mv),
                    ] {
                        assert!(
                            (a - b).abs() <= 1e-9 * b.abs().max(1.0),
                            "gap {gap}: {a} {b}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_no_spike_bound_holds_and_is_not_vacuous() {
        let mut proved = 0;
        for (m, s) in states_and_models() {
            if m.cannot_fire(&s) {
                proved += 1;
                assert_eq!(clock_first_spike(&m, &s, 0, 60_000), None, "{s:?}");
            }
        }
        assert!(proved > 100, "{proved}");
    }
}
