//! Spiking VSA-OGM: the VSA-OGM algebra computed by phase-coded spiking
//! neurons on the [`crate::snn`] engine.
//!
//! # Code
//!
//! Time runs in cycles of `P` steps of `dt` (cycle origin at step 0). A
//! phasor `r e^{i 2 pi phi}` is a spike at cycle position `round(phi P)`
//! with graded payload `r`. Every value between the point coordinates and
//! the grid passes through spikes whose times are whole steps.
//!
//! # Network (per update, per tile and class, per query)
//!
//! 1. **Axis populations** `axis_x`, `axis_y` ([`PeriodicSource`], `K =
//!    D/2 + 1` neurons each) fire every cycle at the phases
//!    `phi^X_k / 2 pi`, `phi^Y_k / 2 pi` of the axis vectors (the same
//!    axes as [`VsaOgm`] for the same seed): positions `a_k`, `b_k`.
//! 2. **Fractional binding** `frac_x`, `frac_y` ([`FractionalBinder`], one
//!    neuron per point and bin, `alpha = x_l / l` resp. `y_l / l` with
//!    tile-local coordinates): point `j` is presented in cycle
//!    `j div points_per_cycle`; its binders take the axis spike of the
//!    next cycle (delay `P`) and fire once at position
//!    `tx_k = round(alpha_x signed(a_k)) mod P` (resp. `ty_k`).
//! 3. **Binding** `bind` ([`PhaseSum`], one per point and bin) receives
//!    both (delay `P`) and fires at `p_k = (tx_k + ty_k) mod P`: the point's
//!    phasor `S(p)_k = e^{i 2 pi p_k / P}`.
//! 4. **Memory** `memory/<class>/<tile>` ([`Resonator`], undamped, at the
//!    cycle frequency, `K` neurons per tile and class, persistent across
//!    updates) receives the points' spikes (delay `P`, complex weight
//!    `e^{i pi / (2 P)}` as two projections on channels `re`/`im`: a
//!    quarter step of phase lead, so that zero crossings fall inside steps,
//!    never on their boundaries).
//!    Its state holds the complex sum of all the points (bundling over
//!    time); it fires once per cycle at the phase of the sum, with payload
//!    `|sum|`: memory spike `s_k`, payload `m_k`, where
//!    `P arg(sum_k) / 2 pi` lies in `(s_k + 1/4, s_k + 5/4]` (the crossing,
//!    a quarter step early, is labelled by the step it falls in).
//! 5. **Readout** `readout/<class>/<tile>` ([`RateReadout`], one neuron per
//!    cell of the tile): the memory spikes of one cycle are relayed
//!    (`PeriodicSource` replaying their steps and payloads) through a dense
//!    projection whose synapse `(k, c)` has delay
//!    `phase_to_delay(-phi_k(c) / 2 pi)` (the conjugate cell phase, `phi_k(c)
//!    = (phi^X_k c_x + phi^Y_k c_y) / l`) and weight `w_k / (D ||M||)`
//!    (`w_k` the half-spectrum weight; `||M||^2 = sum_k w_k m_k^2 / D`
//!    from the memory spikes' payloads: divisive normalisation). The
//!    readout's dendrite therefore holds `u_c = Re <M / ||M||, S(c)>`
//!    (demodulated with a 3/4-step reference offset that centres the
//!    memory's label), and its push-pull soma fires a signed count `n_c` over
//!    `readout_cycles` cycles. The heatmap value is `n_c / (W P)`.
//!
//! The grid is [`entropy_decode`](super::entropy_decode) of the two rate heatmaps, as in the exact
//! mapper. Only tiles touched since the last query are read out again.
//!
//! # Two integration paths, the same spikes
//!
//! [`SpikingPath::Engine`] builds and runs the networks above on the
//! engine, event by event. [`SpikingPath::ClosedForm`] (the default)
//! computes the same spikes without stepping, exactly for these models:
//! binder and binding spike steps are integer functions of the input steps;
//! an undamped resonator kicked by `c` at step `n` holds
//! `S = sum c e^{-i 2 pi n / P}` in the clock frame, so its crossing step is
//! `ceil(P theta) - 1` with `theta = (-arg S / 2 pi) mod 1` and its payload
//! `|S|`; the readout's in-phase sum is one dot product per cell and the
//! soma runs its own integer-step loop. The two paths agree to floating
//! point rounding (summation order), which the tests check spike by spike.
//!
//! Noise (jitter, drop-out) acts on the binding and memory spikes (what
//! their targets receive). The engine path uses the engine's [`Noise`]; the
//! closed form draws its own seeded streams with the same distribution, so
//! noisy runs of the two paths are different samples.

use super::decode::{decode_grid, MAX_ENTROPY_RADIUS};
use super::spiking_neurons::{
    fractional_target, readout_cosines, readout_soma_step, round_half_away, FractionalBinder,
    RateReadout,
};
use super::vsa_ogm::{cell_encoding_phases, TileLayout, VsaOgm, VsaOgmConfig};
use super::{validate_batch, Heatmaps, Mapper, UpdateReport};
use crate::error::{require_positive, require_probability, Error, Result};
use crate::geometry::GridSpec;
use crate::persist::{expect_eq, StateReader, StateWriter};
use crate::rng::Rng;
use crate::snn::{
    phase_to_delay, phase_to_position, Connectivity, Delays, NetworkBuilder, Noise, PopId, Weights,
};
use crate::vsa::{half_len, half_weight, AxisPair};
use ndarray::{Array2, ArrayView1, ArrayView2};
use spikemap_neurons::{PeriodicSource, PhaseSum, Resonator, ResonatorParams};
use std::f64::consts::PI;

const STATE_KIND: &str = "SpikingVsaOgm";
const STATE_VERSION: u32 = 1;
/// Bins per parallel work item (fixed, so results do not depend on threads).
const CHUNK: usize = 256;
/// The memory resonators fire when their amplitude exceeds this.
const MEMORY_THRESHOLD: f64 = 1e-9;
/// Phase lead (steps) of the point -> memory complex weight: a quarter
/// step keeps the memory's zero crossings off the step boundaries, also
/// for the symmetric sums (two kicks: mean position, an integer or a half).
const KICK_LEAD: f64 = 0.25;
/// Reference offset (steps) of the readout's demodulating clock: the
/// memory spike at step `s` stands for the phase `(s + 1 - KICK_LEAD) / P`
/// (the crossing, a quarter step early, is labelled by its step's start).
const READOUT_OFFSET: f64 = 1.0 - KICK_LEAD;

/// `(group, bin, re, im)`: a memory bin's new value from one work chunk.
type Contribution = (usize, usize, f64, f64);

/// Which integration the mapper uses (both give the same spikes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SpikingPath {
    /// Closed-form spike times (exact for the models; fast).
    #[default]
    ClosedForm,
    /// Networks built and stepped on the engine, event by event.
    Engine,
}

/// Parameters of [`SpikingVsaOgm`]: those of [`VsaOgmConfig`] plus the
/// spiking knobs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpikingVsaOgmConfig {
    /// Hypervector dimension `D` (>= 2).
    pub dim: usize,
    /// Length scale `l` (m).
    pub length_scale_m: f64,
    /// Tiles per axis.
    pub tiles: usize,
    /// Entropy-disk radii (cells), `[occupied, empty]`.
    pub entropy_radius_cells: [usize; 2],
    /// Seed of the axis vectors (same axes as [`VsaOgm`]) and of the noise.
    pub seed: u64,
    /// Steps per cycle `P` (phase resolution `2 pi / P`), 4..=16384.
    pub steps_per_cycle: u64,
    /// Readout window `W` in cycles (>= 1).
    pub readout_cycles: u64,
    /// Time step (ms); the cycle period is `P dt`.
    pub dt_ms: f64,
    /// Spike-time jitter (steps, uniform in `[-j, j]`) on binding and memory spikes.
    pub jitter_steps: u16,
    /// Probability that a binding or memory spike is lost.
    pub drop_prob: f64,
    /// Points presented per cycle (>= 1): sets the biological time of an update.
    pub points_per_cycle: usize,
    /// Integration path.
    pub path: SpikingPath,
    /// Keep every spike of the last update and readout (for rasters).
    pub record_spikes: bool,
}

impl Default for SpikingVsaOgmConfig {
    /// The exact mapper's defaults with `P = 256`, `W = 4`, `dt = 0.1 ms`,
    /// no noise, 1 point per cycle, closed-form path.
    fn default() -> Self {
        SpikingVsaOgmConfig::from_exact(VsaOgmConfig::default())
    }
}

impl SpikingVsaOgmConfig {
    /// The default spiking knobs on top of an exact mapper's parameters.
    pub fn from_exact(c: VsaOgmConfig) -> Self {
        SpikingVsaOgmConfig {
            dim: c.dim,
            length_scale_m: c.length_scale_m,
            tiles: c.tiles,
            entropy_radius_cells: c.entropy_radius_cells,
            seed: c.seed,
            steps_per_cycle: 256,
            readout_cycles: 4,
            dt_ms: 0.1,
            jitter_steps: 0,
            drop_prob: 0.0,
            points_per_cycle: 1,
            path: SpikingPath::ClosedForm,
            record_spikes: false,
        }
    }

    /// The exact mapper's parameters.
    pub fn exact(&self) -> VsaOgmConfig {
        VsaOgmConfig {
            dim: self.dim,
            length_scale_m: self.length_scale_m,
            tiles: self.tiles,
            entropy_radius_cells: self.entropy_radius_cells,
            seed: self.seed,
        }
    }

    fn period_ms(&self) -> f64 {
        self.steps_per_cycle as f64 * self.dt_ms
    }
}

/// The spikes of one population in the last run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PopulationSpikes {
    /// Population name (`axis_x`, `frac_x`, `bind`, `memory/occupied/3`, ...).
    pub name: String,
    /// Neuron index of each spike.
    pub ids: Vec<u32>,
    /// Step of each spike (relative to the start of that run).
    pub steps: Vec<u64>,
    /// Payload of each spike.
    pub payloads: Vec<f64>,
}

impl PopulationSpikes {
    fn new(name: String) -> Self {
        PopulationSpikes {
            name,
            ..Default::default()
        }
    }
    fn push(&mut self, id: usize, step: u64, payload: f64) {
        self.ids.push(id as u32);
        self.steps.push(step);
        self.payloads.push(payload);
    }
}

/// Activity counters of the last update and the last readout.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SpikeStats {
    /// Spikes emitted by the encoding network in the last update.
    pub update_spikes: u64,
    /// Synaptic events delivered (effective inputs) in the last update.
    pub update_events: u64,
    /// Biological time of the last update (ms).
    pub update_ms: f64,
    /// Spikes emitted by memory and readout neurons in the last readout.
    pub readout_spikes: u64,
    /// Synaptic events delivered in the last readout.
    pub readout_events: u64,
    /// Biological time of one readout (ms).
    pub readout_ms: f64,
}

/// The spiking VSA-OGM mapper (see the module docs).
#[derive(Debug, Clone)]
pub struct SpikingVsaOgm {
    spec: GridSpec,
    config: SpikingVsaOgmConfig,
    layout: TileLayout,
    axes: AxisPair,
    /// Axis spike positions `a_k`, `b_k`.
    pos_x: Vec<u64>,
    pos_y: Vec<u64>,
    /// Signed axis positions `signed(a_k)`, `signed(b_k)` (steps).
    signed_x: Vec<f64>,
    signed_y: Vec<f64>,
    /// Half-spectrum weights `w_k`.
    weights: Vec<f64>,
    /// Memory kick `c = e^{i pi / (2 P)}` rotated into the clock frame at
    /// position `n`: `c e^{-i 2 pi n / P}`, as (re, im) per position.
    kick: Vec<(f64, f64)>,
    /// Readout delays, cell-major: `delays[c K + k]`, `c = i q_y + j`.
    delays: Vec<u16>,
    cosines: Vec<f64>,
    /// Memory states in the clock frame, group-major (re then im, `2K` per group).
    memory: Vec<f64>,
    filled: Vec<bool>,
    stale: Vec<bool>,
    /// Rate heatmaps per group, `(q_x, q_y)` row-major.
    heat: Vec<f64>,
    decoded: Option<Array2<f64>>,
    dropped: u64,
    points_seen: u64,
    readouts: u64,
    stats: SpikeStats,
    spikes: Vec<PopulationSpikes>,
}

impl SpikingVsaOgm {
    /// A mapper over `spec` with `config`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for the exact mapper's invalid parameters
    /// and for `steps_per_cycle` outside `4..=16384`, `readout_cycles == 0`,
    /// `points_per_cycle == 0`, `dt_ms` not positive, `jitter_steps >= P / 2`
    /// or `drop_prob` outside `[0, 1]`.
    pub fn new(spec: GridSpec, config: SpikingVsaOgmConfig) -> Result<Self> {
        // The exact mapper validates the shared parameters.
        VsaOgm::new(spec, config.exact())?;
        let p = config.steps_per_cycle;
        if !(4..=16384).contains(&p) {
            return Err(Error::param(
                "steps_per_cycle",
                format!("must lie in 4..=16384, got {p}"),
            ));
        }
        if config.readout_cycles == 0 || config.readout_cycles > 4096 {
            return Err(Error::param("readout_cycles", "must lie in 1..=4096"));
        }
        if config.points_per_cycle == 0 {
            return Err(Error::param("points_per_cycle", "must be >= 1"));
        }
        require_positive("dt_ms", config.dt_ms)?;
        require_probability("drop_prob", config.drop_prob)?;
        if 2 * config.jitter_steps as u64 >= p {
            return Err(Error::param(
                "jitter_steps",
                format!("must be < P / 2 = {}", p / 2),
            ));
        }
        for r in config.entropy_radius_cells {
            debug_assert!(r <= MAX_ENTROPY_RADIUS);
        }
        let layout = TileLayout::new(spec, config.tiles)?;
        let axes = AxisPair::from_seed(config.dim, config.seed)?;
        let k = half_len(config.dim);
        let to_pos = |phases: &[f64]| -> Vec<u64> {
            phases
                .iter()
                .map(|ph| phase_to_position(ph / (2.0 * PI), p))
                .collect()
        };
        let pos_x = to_pos(&axes.x);
        let pos_y = to_pos(&axes.y);
        let signed = |pos: &[u64]| -> Vec<f64> {
            pos.iter()
                .map(|&a| spikemap_neurons::phase::signed_position(a, p) as f64)
                .collect()
        };
        let (signed_x, signed_y) = (signed(&pos_x), signed(&pos_y));
        let weights = (0..k).map(|i| half_weight(config.dim, i)).collect();
        let pf = p as f64;
        let kick = (0..p)
            .map(|n| {
                let a = KICK_LEAD * 2.0 * PI / pf - 2.0 * PI * n as f64 / pf;
                (a.cos(), a.sin())
            })
            .collect();
        let res = spec.resolution_m();
        let l = config.length_scale_m;
        let px = cell_encoding_phases(&axes.x, layout.q_x(), res, l);
        let py = cell_encoding_phases(&axes.y, layout.q_y(), res, l);
        let cells = layout.q_x() * layout.q_y();
        let mut delays = vec![0u16; cells * k];
        for i in 0..layout.q_x() {
            for j in 0..layout.q_y() {
                let c = i * layout.q_y() + j;
                for kk in 0..k {
                    let phase = -(px[[i, kk]] + py[[j, kk]]) / (2.0 * PI);
                    delays[c * k + kk] = phase_to_delay(phase, p) as u16;
                }
            }
        }
        let groups = 2 * layout.n_tiles();
        Ok(SpikingVsaOgm {
            spec,
            config,
            layout,
            axes,
            pos_x,
            pos_y,
            signed_x,
            signed_y,
            weights,
            kick,
            delays,
            cosines: readout_cosines(p, READOUT_OFFSET),
            memory: vec![0.0; groups * 2 * k],
            filled: vec![false; groups],
            stale: vec![false; groups],
            heat: vec![0.0; groups * cells],
            decoded: None,
            dropped: 0,
            points_seen: 0,
            readouts: 0,
            stats: SpikeStats::default(),
            spikes: Vec::new(),
        })
    }

    /// The parameters.
    pub fn config(&self) -> &SpikingVsaOgmConfig {
        &self.config
    }

    /// The tile layout.
    pub fn layout(&self) -> &TileLayout {
        &self.layout
    }

    /// The axis vectors (identical to [`VsaOgm::axes`] for the same seed).
    pub fn axes(&self) -> &AxisPair {
        &self.axes
    }

    /// Switches the integration path (the map is kept).
    pub fn set_path(&mut self, path: SpikingPath) {
        self.config.path = path;
    }

    /// Turns spike recording on or off.
    pub fn set_record_spikes(&mut self, on: bool) {
        self.config.record_spikes = on;
        if !on {
            self.spikes.clear();
        }
    }

    /// Activity of the last update and readout.
    pub fn stats(&self) -> SpikeStats {
        self.stats
    }

    /// Spikes of the last update and readout, per population (empty unless
    /// recording is on).
    pub fn last_spikes(&self) -> &[PopulationSpikes] {
        &self.spikes
    }

    /// The rate heatmaps (signed spike counts / window) before decoding,
    /// `(occupied, empty)`; the same as [`Mapper::heatmaps`].
    pub fn rate_heatmaps(&mut self) -> Heatmaps {
        self.heatmaps()
    }

    /// Memory state of `tile` for a class in the clock frame, `(re, im)`
    /// (length `K`): the resonators' complex sums.
    ///
    /// # Panics
    /// If `tile >= T^2`.
    pub fn memory_state(&self, occupied: bool, tile: usize) -> (&[f64], &[f64]) {
        assert!(tile < self.layout.n_tiles(), "tile out of range");
        let g = if occupied { 0 } else { self.layout.n_tiles() } + tile;
        let k = self.half();
        self.memory[2 * k * g..2 * k * (g + 1)].split_at(k)
    }

    fn half(&self) -> usize {
        self.pos_x.len()
    }

    fn group(&self, label: u8, tile: usize) -> usize {
        if label == 1 {
            tile
        } else {
            self.layout.n_tiles() + tile
        }
    }

    fn group_name(&self, g: usize) -> String {
        let n = self.layout.n_tiles();
        let class = if g < n { "occupied" } else { "empty" };
        format!("{class}/{}", g % n)
    }

    /// First step of the readout window: every memory spike (one cycle,
    /// delays up to `P`, plus jitter) has arrived.
    fn window_start(&self) -> u64 {
        2 * self.config.steps_per_cycle + self.config.jitter_steps as u64
    }

    fn noisy(&self) -> bool {
        self.config.jitter_steps > 0 || self.config.drop_prob > 0.0
    }

    /// Draws (dropped, jitter) for one spike.
    fn draw_noise(&self, rng: &mut Rng) -> (bool, i64) {
        let c = &self.config;
        if c.drop_prob > 0.0 && rng.bernoulli(c.drop_prob) {
            return (true, 0);
        }
        let j = c.jitter_steps as u64;
        let jit = if j > 0 {
            rng.below(2 * j + 1) as i64 - j as i64
        } else {
            0
        };
        (false, jit)
    }

    /// Binding-spike position `p_k` of a point with exponents `(ax, ay)`.
    #[inline]
    fn bind_position(&self, ax: f64, ay: f64, k: usize) -> u64 {
        let p = self.config.steps_per_cycle;
        (fractional_target(ax, self.pos_x[k], p) + fractional_target(ay, self.pos_y[k], p)) % p
    }

    // ------------------------------------------------------------------
    // Encoding + bundling
    // ------------------------------------------------------------------

    /// Closed-form encoding: adds every point's kicks to its group's memory.
    fn encode_closed_form(&mut self, points: &[(usize, f64, f64, u64)]) {
        let k = self.half();
        let p = self.config.steps_per_cycle;
        let l = self.config.length_scale_m;
        let noisy = self.noisy() || !p.is_power_of_two();
        // Two's-complement `& (P - 1)` is `rem_euclid(P)` for a power of two.
        let mask = p as i64 - 1;
        let noise_seed = self.config.seed ^ 0xB1_4D5E_ED00;
        let this = &*self;
        let per_chunk = points.len() * CHUNK;
        let chunks: Vec<(usize, Vec<Contribution>)> =
            crate::parallel::map_items(k.div_ceil(CHUNK), per_chunk, |c| {
                let (c0, c1) = (c * CHUNK, ((c + 1) * CHUNK).min(k));
                // (group, bin, d_re, d_im) contributions, in point order.
                let mut acc: Vec<Contribution> = Vec::new();
                let mut sums: Vec<(usize, Vec<f64>)> = Vec::new();
                for &(g, xl, yl, serial) in points {
                    let (ax, ay) = (xl / l, yl / l);
                    let slot = match sums.iter().position(|(gg, _)| *gg == g) {
                        Some(s) => s,
                        None => {
                            let mut v = vec![0.0; 2 * (c1 - c0)];
                            let base = 2 * k * g;
                            v[..c1 - c0].copy_from_slice(&this.memory[base + c0..base + c1]);
                            v[c1 - c0..]
                                .copy_from_slice(&this.memory[base + k + c0..base + k + c1]);
                            sums.push((g, v));
                            sums.len() - 1
                        }
                    };
                    let mut rng = Rng::stream(noise_seed, serial.wrapping_mul(65_537) + c as u64);
                    let n = c1 - c0;
                    let v = &mut sums[slot].1;
                    let (sx, sy) = (&this.signed_x[c0..c1], &this.signed_y[c0..c1]);
                    if !noisy {
                        // The binder and binding rules of `bind_position`,
                        // with the signed positions precomputed.
                        let (vr, vi) = v.split_at_mut(n);
                        for i in 0..n {
                            let t = round_half_away(ax * sx[i]) + round_half_away(ay * sy[i]);
                            let pos = (t & mask) as usize;
                            let (kr, ki) = this.kick[pos];
                            vr[i] += kr;
                            vi[i] += ki;
                        }
                        continue;
                    }
                    for kk in c0..c1 {
                        let mut pos = this.bind_position(ax, ay, kk);
                        {
                            let (dropped, jit) = this.draw_noise(&mut rng);
                            if dropped {
                                continue;
                            }
                            pos = (pos as i64 + jit).rem_euclid(p as i64) as u64;
                        }
                        let (kr, ki) = this.kick[pos as usize];
                        v[kk - c0] += kr;
                        v[n + kk - c0] += ki;
                    }
                }
                for (g, v) in sums {
                    let n = c1 - c0;
                    for i in 0..n {
                        acc.push((g, c0 + i, v[i], v[n + i]));
                    }
                }
                (c, acc)
            });
        for (_, acc) in chunks {
            for (g, kk, re, im) in acc {
                self.memory[2 * k * g + kk] = re;
                self.memory[2 * k * g + k + kk] = im;
            }
        }
        if self.config.record_spikes {
            self.record_encoding(points);
        }
    }

    /// Rebuilds the encoding spikes of the closed form (same steps as the
    /// engine path: point `j` in cycle `j div ppc`).
    fn record_encoding(&mut self, points: &[(usize, f64, f64, u64)]) {
        let k = self.half();
        let p = self.config.steps_per_cycle;
        let ppc = self.config.points_per_cycle;
        let l = self.config.length_scale_m;
        let cycles = points.len().div_ceil(ppc) as u64;
        let mut ax_s = PopulationSpikes::new("axis_x".into());
        let mut ay_s = PopulationSpikes::new("axis_y".into());
        for c in 0..cycles + 1 {
            for kk in 0..k {
                ax_s.push(kk, c * p + self.pos_x[kk], 1.0);
                ay_s.push(kk, c * p + self.pos_y[kk], 1.0);
            }
        }
        let mut fx = PopulationSpikes::new("frac_x".into());
        let mut fy = PopulationSpikes::new("frac_y".into());
        let mut bind = PopulationSpikes::new("bind".into());
        for (j, &(_, xl, yl, _)) in points.iter().enumerate() {
            let gate = (j / ppc) as u64 + 1;
            for kk in 0..k {
                let fire = |alpha: f64, a: u64| {
                    let t = fractional_target(alpha, a, p);
                    gate * p + a + (t + p - a) % p
                };
                let sx = fire(xl / l, self.pos_x[kk]);
                let sy = fire(yl / l, self.pos_y[kk]);
                fx.push(j * k + kk, sx, 1.0);
                fy.push(j * k + kk, sy, 1.0);
                // Arrivals one cycle later; fire at the second arrival plus
                // the first one's cycle position.
                let (a1, a2) = (sx.min(sy) + p, sx.max(sy) + p);
                bind.push(j * k + kk, a2 + a1 % p, 1.0);
            }
        }
        self.spikes = vec![ax_s, ay_s, fx, fy, bind];
    }

    /// Engine encoding: builds the network of the module docs for this batch,
    /// runs it, and stores the memory resonators' final states.
    fn encode_engine(&mut self, points: &[(usize, f64, f64, u64)]) -> Result<()> {
        let k = self.half();
        let p = self.config.steps_per_cycle;
        let ppc = self.config.points_per_cycle;
        let l = self.config.length_scale_m;
        let period = self.config.period_ms();
        let n = points.len();
        let mut b = NetworkBuilder::new(self.config.dt_ms)?;
        b.seed(self.config.seed ^ 0xE4_61E0 ^ self.points_seen);
        let phases = |v: &[f64]| v.iter().map(|ph| ph / (2.0 * PI)).collect::<Vec<f64>>();
        let axis_x = b.add_population(
            "axis_x",
            k,
            PeriodicSource::new(period, phases(&self.axes.x)),
        )?;
        let axis_y = b.add_population(
            "axis_y",
            k,
            PeriodicSource::new(period, phases(&self.axes.y)),
        )?;
        let frac_x = b.add_population("frac_x", n * k, FractionalBinder::new(period))?;
        let frac_y = b.add_population("frac_y", n * k, FractionalBinder::new(period))?;
        let mut alpha_x = Vec::with_capacity(n * k);
        let mut alpha_y = Vec::with_capacity(n * k);
        let mut gate = Vec::with_capacity(n * k);
        for (j, &(_, xl, yl, _)) in points.iter().enumerate() {
            for _ in 0..k {
                alpha_x.push(xl / l);
                alpha_y.push(yl / l);
                gate.push((j / ppc + 1) as f64);
            }
        }
        b.set_state(frac_x, "alpha", &alpha_x)?;
        b.set_state(frac_y, "alpha", &alpha_y)?;
        b.set_state(frac_x, "gate", &gate)?;
        b.set_state(frac_y, "gate", &gate)?;
        let fan_pre: Vec<u32> = (0..n).flat_map(|_| 0..k as u32).collect();
        let fan_post: Vec<u32> = (0..(n * k) as u32).collect();
        let fan = Connectivity::Pairs {
            pre: fan_pre,
            post: fan_post,
        };
        b.connect(
            axis_x,
            frac_x,
            "in",
            fan.clone(),
            Weights::Uniform(1.0),
            Delays::Uniform(p),
        )?;
        b.connect(
            axis_y,
            frac_y,
            "in",
            fan,
            Weights::Uniform(1.0),
            Delays::Uniform(p),
        )?;
        let bind = b.add_population("bind", n * k, PhaseSum::new(period))?;
        b.connect(
            frac_x,
            bind,
            "a",
            Connectivity::OneToOne,
            Weights::Uniform(1.0),
            Delays::Uniform(p),
        )?;
        b.connect(
            frac_y,
            bind,
            "b",
            Connectivity::OneToOne,
            Weights::Uniform(1.0),
            Delays::Uniform(p),
        )?;
        let noise = Noise {
            jitter_steps: self.config.jitter_steps,
            drop_prob: self.config.drop_prob,
        };
        b.set_noise(bind, noise)?;
        let mut groups: Vec<usize> = points.iter().map(|q| q.0).collect();
        groups.sort_unstable();
        groups.dedup();
        let freq_hz = 1000.0 / period;
        let lead = KICK_LEAD * 2.0 * PI / p as f64;
        let (cr, ci) = (lead.cos(), lead.sin());
        let mut mem_pops: Vec<(usize, PopId)> = Vec::new();
        for &g in &groups {
            let name = format!("memory/{}", self.group_name(g));
            let pop = b.add_population(
                &name,
                k,
                Resonator::new(ResonatorParams {
                    freq_hz,
                    tau_ms: f64::INFINITY,
                    v_th: MEMORY_THRESHOLD,
                }),
            )?;
            let base = 2 * k * g;
            b.set_state(pop, "re", &self.memory[base..base + k])?;
            b.set_state(pop, "im", &self.memory[base + k..base + 2 * k])?;
            let mut pre = Vec::new();
            let mut post = Vec::new();
            for (j, q) in points.iter().enumerate() {
                if q.0 == g {
                    pre.extend((j * k) as u32..((j + 1) * k) as u32);
                    post.extend(0..k as u32);
                }
            }
            let conn = Connectivity::Pairs { pre, post };
            b.connect(
                bind,
                pop,
                "re",
                conn.clone(),
                Weights::Uniform(cr),
                Delays::Uniform(p),
            )?;
            b.connect(
                bind,
                pop,
                "im",
                conn,
                Weights::Uniform(ci),
                Delays::Uniform(p),
            )?;
            mem_pops.push((g, pop));
        }
        let pops = [axis_x, axis_y, frac_x, frac_y, bind];
        let recs = if self.config.record_spikes {
            pops.iter()
                .map(|&q| b.record_spikes(q))
                .collect::<Result<Vec<_>>>()?
        } else {
            Vec::new()
        };
        let mut net = b.build()?;
        // Last point in cycle C - 1: binders by C + 1, binding by C + 3,
        // memory kicks by C + 4 (+ jitter): run whole cycles past that.
        let cycles = n.div_ceil(ppc) as u64 + 6;
        net.run(cycles * p);
        for &(g, pop) in &mem_pops {
            let base = 2 * k * g;
            let re = net.state(pop, "re")?.to_vec();
            let im = net.state(pop, "im")?.to_vec();
            self.memory[base..base + k].copy_from_slice(&re);
            self.memory[base + k..base + 2 * k].copy_from_slice(&im);
        }
        if self.config.record_spikes {
            let names = ["axis_x", "axis_y", "frac_x", "frac_y", "bind"];
            self.spikes = recs
                .iter()
                .zip(names)
                .map(|(&r, name)| {
                    let s = net.spikes(r);
                    PopulationSpikes {
                        name: name.into(),
                        ids: s.ids.clone(),
                        steps: s.steps.clone(),
                        payloads: s.payloads.clone(),
                    }
                })
                .collect();
        }
        Ok(())
    }

    // ------------------------------------------------------------------
    // Readout
    // ------------------------------------------------------------------

    /// Memory spikes of group `g` over one cycle (closed form): `(step,
    /// payload)` per bin, `None` when silent.
    fn memory_spikes_closed_form(&self, g: usize) -> Vec<Option<(u64, f64)>> {
        let k = self.half();
        let p = self.config.steps_per_cycle;
        let base = 2 * k * g;
        (0..k)
            .map(|kk| {
                let (re, im) = (self.memory[base + kk], self.memory[base + k + kk]);
                let amp = re.hypot(im);
                if amp.is_nan() || amp <= MEMORY_THRESHOLD {
                    return None;
                }
                let theta = (-im.atan2(re) / (2.0 * PI)).rem_euclid(1.0);
                let s = ((theta * p as f64).ceil() as i64 - 1).rem_euclid(p as i64) as u64;
                Some((s, amp))
            })
            .collect()
    }

    /// Memory spikes of group `g` from the engine: one cycle of the memory
    /// resonators started from the stored state.
    fn memory_spikes_engine(&self, g: usize) -> Result<Vec<Option<(u64, f64)>>> {
        let k = self.half();
        let p = self.config.steps_per_cycle;
        let period = self.config.period_ms();
        let mut b = NetworkBuilder::new(self.config.dt_ms)?;
        let pop = b.add_population(
            "memory",
            k,
            Resonator::new(ResonatorParams {
                freq_hz: 1000.0 / period,
                tau_ms: f64::INFINITY,
                v_th: MEMORY_THRESHOLD,
            }),
        )?;
        let base = 2 * k * g;
        b.set_state(pop, "re", &self.memory[base..base + k])?;
        b.set_state(pop, "im", &self.memory[base + k..base + 2 * k])?;
        let rec = b.record_spikes(pop)?;
        let mut net = b.build()?;
        net.run(p);
        Ok(net.spikes(rec).first_in_window(k, 0, p))
    }

    /// Noise on the memory spikes of readout `serial`, group `g`:
    /// `(dropped, jitter)` per bin (closed form).
    fn memory_noise(&self, g: usize, serial: u64) -> Vec<(bool, i64)> {
        let k = self.half();
        let mut rng = Rng::stream(
            self.config.seed ^ 0x3E30_5EED,
            serial.wrapping_mul(4099) + g as u64,
        );
        (0..k).map(|_| self.draw_noise(&mut rng)).collect()
    }

    /// `(weights per bin, norm)`: the readout synapses' magnitudes
    /// `w_k / (D ||M||)` from the memory spikes' payloads.
    fn readout_gains(&self, mem: &[Option<(u64, f64)>]) -> Option<Vec<f64>> {
        let d = self.config.dim as f64;
        let n2: f64 = mem
            .iter()
            .zip(&self.weights)
            .map(|(m, w)| m.map_or(0.0, |(_, a)| w * a * a))
            .sum();
        let norm = (n2 / d).sqrt();
        if !(norm > 0.0 && norm.is_finite()) {
            return None;
        }
        Some(self.weights.iter().map(|w| w / (d * norm)).collect())
    }

    /// Closed-form readout of group `g`: signed spike counts per cell.
    fn readout_closed_form(
        &self,
        g: usize,
        serial: u64,
    ) -> (Vec<i64>, u64, Option<Vec<PopulationSpikes>>) {
        let k = self.half();
        let p = self.config.steps_per_cycle;
        let cells = self.layout.q_x() * self.layout.q_y();
        let mem = self.memory_spikes_closed_form(g);
        let Some(gains) = self.readout_gains(&mem) else {
            return (vec![0; cells], 0, None);
        };
        let noise = if self.noisy() {
            Some(self.memory_noise(g, serial))
        } else {
            None
        };
        // (step, value) of each delivered memory spike.
        let mut arrivals: Vec<(usize, i64, i64, f64)> = Vec::with_capacity(k);
        for (kk, m) in mem.iter().enumerate() {
            if let Some((s, a)) = m {
                let (dropped, jit) = noise.as_ref().map_or((false, 0), |n| n[kk]);
                if !dropped {
                    arrivals.push((kk, *s as i64, jit, gains[kk] * a));
                }
            }
        }
        let window = self.config.readout_cycles * p;
        let start = self.window_start();
        let record = self.config.record_spikes;
        let results: Vec<(i64, Vec<u64>)> =
            crate::parallel::map_items(cells, arrivals.len(), |c| {
                let row = &self.delays[c * k..(c + 1) * k];
                let mut u = 0.0;
                if noise.is_none() && p.is_power_of_two() {
                    let mask = p as usize - 1;
                    for &(kk, s, _, value) in &arrivals {
                        u += value * self.cosines[(s as usize + row[kk] as usize) & mask];
                    }
                } else {
                    for &(kk, s, jit, value) in &arrivals {
                        // The engine clamps a jittered delay to >= 1 step.
                        let d = (row[kk] as i64 + jit).max(1);
                        u += value * self.cosines[(s + d).rem_euclid(p as i64) as usize];
                    }
                }
                let mut v = 0.0;
                let mut count = 0i64;
                let mut steps = Vec::new();
                for n in 0..window {
                    if let Some(sign) = readout_soma_step(u, &mut v) {
                        count += sign as i64;
                        if record {
                            steps.push(start + n);
                        }
                    }
                }
                (count, steps)
            });
        let spikes: u64 = mem.iter().filter(|m| m.is_some()).count() as u64
            + results
                .iter()
                .map(|r| r.1.len().max(r.0.unsigned_abs() as usize) as u64)
                .sum::<u64>();
        let recorded = record.then(|| {
            let mut ms = PopulationSpikes::new(format!("memory/{}", self.group_name(g)));
            for (kk, m) in mem.iter().enumerate() {
                if let Some((s, a)) = m {
                    ms.push(kk, *s, *a);
                }
            }
            let mut rs = PopulationSpikes::new(format!("readout/{}", self.group_name(g)));
            for (c, (count, steps)) in results.iter().enumerate() {
                let sign = if *count < 0 { -1.0 } else { 1.0 };
                for &s in steps {
                    rs.push(c, s, sign);
                }
            }
            vec![ms, rs]
        });
        (results.iter().map(|r| r.0).collect(), spikes, recorded)
    }

    /// Engine readout of group `g`: memory spikes relayed into the readout
    /// population through the delayed dense projection.
    fn readout_engine(&self, g: usize) -> Result<(Vec<i64>, u64, Option<Vec<PopulationSpikes>>)> {
        let k = self.half();
        let p = self.config.steps_per_cycle;
        let cells = self.layout.q_x() * self.layout.q_y();
        let mem = self.memory_spikes_engine(g)?;
        let Some(gains) = self.readout_gains(&mem) else {
            return Ok((vec![0; cells], 0, None));
        };
        let period = self.config.period_ms();
        let mut b = NetworkBuilder::new(self.config.dt_ms)?;
        b.seed(self.config.seed ^ 0x7E1A ^ g as u64);
        let phases: Vec<f64> = mem
            .iter()
            .map(|m| m.map_or(0.0, |(s, _)| s as f64 / p as f64))
            .collect();
        let payloads: Vec<f64> = mem.iter().map(|m| m.map_or(0.0, |(_, a)| a)).collect();
        let relay = b.add_population(
            "memory",
            k,
            PeriodicSource::new(period, phases)
                .with_payloads(payloads)
                .active_between(0.0, period),
        )?;
        let window = self.config.readout_cycles * p;
        let readout = b.add_population(
            "readout",
            cells,
            RateReadout::new(period, READOUT_OFFSET, self.window_start(), window),
        )?;
        let mut w = Vec::with_capacity(k * cells);
        let mut d = Vec::with_capacity(k * cells);
        for (kk, &gain) in gains.iter().enumerate() {
            for c in 0..cells {
                w.push(gain);
                d.push(self.delays[c * k + kk]);
            }
        }
        b.set_noise(
            relay,
            Noise {
                jitter_steps: self.config.jitter_steps,
                drop_prob: self.config.drop_prob,
            },
        )?;
        b.connect(
            relay,
            readout,
            "in",
            Connectivity::Dense,
            Weights::PerSynapse(w),
            Delays::PerSynapse(d),
        )?;
        let rec_m = b.record_spikes(relay)?;
        let rec_r = b.record_spikes(readout)?;
        let mut net = b.build()?;
        net.run(self.window_start() + window);
        let rs = net.spikes(rec_r);
        let mut counts = vec![0i64; cells];
        for (&i, &s) in rs.ids.iter().zip(&rs.payloads) {
            counts[i as usize] += s as i64;
        }
        let spikes = (net.spikes(rec_m).len() + rs.len()) as u64;
        let recorded = self.config.record_spikes.then(|| {
            let ms = net.spikes(rec_m);
            vec![
                PopulationSpikes {
                    name: format!("memory/{}", self.group_name(g)),
                    ids: ms.ids.clone(),
                    steps: ms.steps.clone(),
                    payloads: ms.payloads.clone(),
                },
                PopulationSpikes {
                    name: format!("readout/{}", self.group_name(g)),
                    ids: rs.ids.clone(),
                    steps: rs.steps.clone(),
                    payloads: rs.payloads.clone(),
                },
            ]
        });
        Ok((counts, spikes, recorded))
    }

    /// Memory spikes of every filled group over one readout cycle, as the
    /// configured path produces them (for tests and rasters).
    pub fn memory_spikes(&self, occupied: bool, tile: usize) -> Result<Vec<Option<(u64, f64)>>> {
        if tile >= self.layout.n_tiles() {
            return Err(Error::IndexOutOfRange(format!("tile {tile}")));
        }
        let g = if occupied { 0 } else { self.layout.n_tiles() } + tile;
        match self.config.path {
            SpikingPath::ClosedForm => Ok(self.memory_spikes_closed_form(g)),
            SpikingPath::Engine => self.memory_spikes_engine(g),
        }
    }

    /// Re-runs the readout of stale groups.
    fn refresh(&mut self) {
        let stale: Vec<usize> = (0..self.stale.len()).filter(|&g| self.stale[g]).collect();
        if stale.is_empty() {
            return;
        }
        let cells = self.layout.q_x() * self.layout.q_y();
        let window = (self.config.readout_cycles * self.config.steps_per_cycle) as f64;
        let serial = self.readouts;
        self.readouts += 1;
        let k = self.half() as u64;
        let this = &*self;
        let results: Vec<(Vec<i64>, u64, Option<Vec<PopulationSpikes>>)> = stale
            .iter()
            .map(|&g| match this.config.path {
                SpikingPath::ClosedForm => this.readout_closed_form(g, serial),
                SpikingPath::Engine => this
                    .readout_engine(g)
                    .expect("readout network parameters were validated"),
            })
            .collect();
        let mut spikes = 0;
        let mut recorded = Vec::new();
        for (&g, (counts, s, rec)) in stale.iter().zip(results) {
            for (dst, c) in self.heat[g * cells..(g + 1) * cells]
                .iter_mut()
                .zip(&counts)
            {
                *dst = *c as f64 / window;
            }
            spikes += s;
            if let Some(r) = rec {
                recorded.extend(r);
            }
            self.stale[g] = false;
        }
        self.stats.readout_spikes = spikes;
        self.stats.readout_events = stale.len() as u64 * k * cells as u64;
        self.stats.readout_ms =
            (self.window_start() + self.config.readout_cycles * self.config.steps_per_cycle) as f64
                * self.config.dt_ms;
        if self.config.record_spikes {
            self.spikes
                .retain(|s| !s.name.starts_with("memory/") && !s.name.starts_with("readout/"));
            self.spikes.extend(recorded);
        }
    }

    fn assemble(&self, class: usize) -> Array2<f64> {
        let (qx, qy) = (self.layout.q_x(), self.layout.q_y());
        let n_tiles = self.layout.n_tiles();
        Array2::from_shape_fn(self.spec.shape(), |(ix, iy)| {
            let (tx, ty) = self.layout.tile_of_cell(ix, iy);
            let g = class * n_tiles + self.layout.tile_index(tx, ty);
            self.heat[g * qx * qy + (ix - tx * qx) * qy + (iy - ty * qy)]
        })
    }

    /// Loads a mapper written by [`Mapper::save`].
    ///
    /// # Errors
    /// [`Error::StateFormat`] for a corrupt, truncated or foreign file or
    /// invalid stored parameters; [`Error::Io`] for read failures.
    pub fn load(r: &mut dyn std::io::Read) -> Result<Self> {
        let mut rd = StateReader::open(r, STATE_KIND, STATE_VERSION)?;
        let bounds = rd.f64s()?;
        let resolution = rd.f64()?;
        let mut ints = Vec::with_capacity(12);
        for _ in 0..12 {
            ints.push(rd.u64()?);
        }
        let floats = rd.f64s()?;
        let filled = rd.bytes()?;
        let memory = rd.f64s()?;
        rd.finish()?;
        expect_eq("number of world bounds", bounds.len(), 4)?;
        expect_eq("real parameters", floats.len(), 3)?;
        let bad = |e: Error| Error::StateFormat(format!("stored parameters are invalid: {e}"));
        let spec =
            GridSpec::new([bounds[0], bounds[1], bounds[2], bounds[3]], resolution).map_err(bad)?;
        let u = |v: u64| {
            usize::try_from(v).map_err(|_| Error::StateFormat("value out of range".into()))
        };
        let config = SpikingVsaOgmConfig {
            dim: u(ints[0])?,
            tiles: u(ints[1])?,
            entropy_radius_cells: [u(ints[2])?, u(ints[3])?],
            seed: ints[4],
            steps_per_cycle: ints[5],
            readout_cycles: ints[6],
            jitter_steps: u16::try_from(ints[7])
                .map_err(|_| Error::StateFormat("jitter out of range".into()))?,
            points_per_cycle: u(ints[8])?,
            path: if ints[9] == 1 {
                SpikingPath::Engine
            } else {
                SpikingPath::ClosedForm
            },
            record_spikes: false,
            length_scale_m: floats[0],
            dt_ms: floats[1],
            drop_prob: floats[2],
        };
        let mut m = SpikingVsaOgm::new(spec, config).map_err(bad)?;
        m.dropped = ints[10];
        m.points_seen = ints[11];
        expect_eq("memory length", memory.len(), m.memory.len())?;
        expect_eq("group count", filled.len(), m.filled.len())?;
        if memory.iter().any(|v| !v.is_finite()) || filled.iter().any(|&f| f > 1) {
            return Err(Error::StateFormat("memory holds invalid values".into()));
        }
        m.memory = memory;
        for (g, &f) in filled.iter().enumerate() {
            m.filled[g] = f == 1;
            m.stale[g] = f == 1;
        }
        Ok(m)
    }
}

impl Mapper for SpikingVsaOgm {
    fn name(&self) -> &'static str {
        "spiking"
    }

    fn grid_spec(&self) -> &GridSpec {
        &self.spec
    }

    fn update(&mut self, points: ArrayView2<f64>, labels: ArrayView1<u8>) -> Result<UpdateReport> {
        let batch = validate_batch(&self.spec, points, labels)?;
        // (group, x_l, y_l, serial) in presentation order: occupied, then free.
        let mut pts = Vec::with_capacity(batch.occupied.len() + batch.empty.len());
        for (label, indices) in [(1u8, &batch.occupied), (0u8, &batch.empty)] {
            for &i in indices.iter() {
                let (tile, xl, yl) = self
                    .layout
                    .locate(points[[i, 0]], points[[i, 1]])
                    .expect("validated points lie in the world");
                let serial = self.points_seen + pts.len() as u64;
                pts.push((self.group(label, tile), xl, yl, serial));
            }
        }
        if !pts.is_empty() {
            match self.config.path {
                SpikingPath::ClosedForm => self.encode_closed_form(&pts),
                SpikingPath::Engine => self.encode_engine(&pts)?,
            }
            for q in &pts {
                self.filled[q.0] = true;
                self.stale[q.0] = true;
            }
            self.decoded = None;
        }
        let k = self.half() as u64;
        let n = pts.len() as u64;
        let cycles = (pts.len().div_ceil(self.config.points_per_cycle) + 6) as u64;
        self.stats.update_spikes = n * 3 * k + 2 * k * cycles;
        self.stats.update_events = n * 6 * k;
        self.stats.update_ms = if n > 0 {
            cycles as f64 * self.config.period_ms()
        } else {
            0.0
        };
        self.points_seen += n;
        self.dropped += batch.dropped_outside as u64;
        Ok(UpdateReport {
            accepted: pts.len(),
            dropped_outside: batch.dropped_outside,
        })
    }

    fn grid(&mut self) -> Array2<f64> {
        if self.decoded.is_none() {
            let has_data = self.filled.iter().any(|&f| f);
            let (shape, radii) = (self.spec.shape(), self.config.entropy_radius_cells);
            self.decoded = Some(decode_grid(has_data, shape, radii, || self.heatmaps()));
        }
        self.decoded.clone().expect("decoded above")
    }

    /// Rate heatmaps: signed readout spike counts over the window divided by
    /// the window length (`~ <M / ||M||, S(cell)>`; 0 in tiles without points
    /// of that class).
    fn heatmaps(&mut self) -> Heatmaps {
        self.refresh();
        Heatmaps {
            occupied: self.assemble(0),
            empty: self.assemble(1),
        }
    }

    fn reset(&mut self) {
        self.memory.fill(0.0);
        self.heat.fill(0.0);
        self.filled.fill(false);
        self.stale.fill(false);
        self.decoded = None;
        self.dropped = 0;
        self.points_seen = 0;
        self.readouts = 0;
        self.stats = SpikeStats::default();
        self.spikes.clear();
    }

    /// The memory resonators' states: `2 T^2 K` complex values (re, im f64).
    fn memory_bytes(&self) -> usize {
        self.memory.len() * std::mem::size_of::<f64>()
    }

    fn dropped_points(&self) -> u64 {
        self.dropped
    }

    fn save(&self, w: &mut dyn std::io::Write) -> Result<()> {
        let c = &self.config;
        let mut st = StateWriter::new();
        st.f64s(&self.spec.bounds()).f64(self.spec.resolution_m());
        for v in [
            c.dim as u64,
            c.tiles as u64,
            c.entropy_radius_cells[0] as u64,
            c.entropy_radius_cells[1] as u64,
            c.seed,
            c.steps_per_cycle,
            c.readout_cycles,
            c.jitter_steps as u64,
            c.points_per_cycle as u64,
            (c.path == SpikingPath::Engine) as u64,
            self.dropped,
            self.points_seen,
        ] {
            st.u64(v);
        }
        st.f64s(&[c.length_scale_m, c.dt_ms, c.drop_prob]);
        let filled: Vec<u8> = self.filled.iter().map(|&f| f as u8).collect();
        st.bytes(&filled).f64s(&self.memory);
        st.finish(STATE_KIND, STATE_VERSION, w)
    }
}
