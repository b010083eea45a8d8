//! Spiking VSA-OGM: the VSA-OGM algebra computed by phase-coded spiking
//! neurons on the [`crate::snn`] engine, in its event-driven mode.
//!
//! # Code
//!
//! Time runs in cycles of `P` steps of `dt` (cycle origin at step 0). A
//! phasor `r e^{i 2 pi phi}` is a spike at cycle position `round(phi P)`
//! with graded payload `r`. Every value between the point coordinates and
//! the grid passes through spikes whose times are whole steps.
//!
//! # Network (built once; see [`MapperPopulations`])
//!
//! With `K = D/2 + 1` bins, `G = 2 T^2` groups (class x tile: group `g <
//! T^2` is tile `g` of class occupied, `g - T^2` of class empty), `S = 2
//! points_per_cycle` presentation slots per group and `C = q_x q_y` cells
//! per tile:
//!
//! 1. **Axis sources** `axis_x`, `axis_y` ([`PeriodicSource`](crate::snn::PeriodicSource), `K` each) fire in
//!    cycle 0 at the phases `phi^X_k / 2 pi`, `phi^Y_k / 2 pi` of the axis
//!    vectors (the exact mapper's axes for the same seed), rounded to
//!    positions `a_k`, `b_k`.
//! 2. **Fractional binders** `frac_x`, `frac_y` ([`FractionalBinder`](crate::snn::FractionalBinder),
//!    `G S K` each) latch `a_k` (resp. `b_k`) from the axis spike (delay
//!    `P`). The host presents a point of group `g` in slot `s` as two
//!    graded spikes of the `points` population ([`SpikeInput`](crate::snn::SpikeInput), `G S 2`)
//!    at a cycle start, of values `x_l / l` and `y_l / l` (tile-local
//!    coordinates over the length scale), which reach the slot's `K`
//!    binders a cycle later; binder `k` fires once at
//!    `tx_k = round((x_l / l) signed(a_k)) mod P` (resp. `ty_k`).
//! 3. **Binding** `bind` ([`PhaseSum`](crate::snn::PhaseSum), `G S K`) receives both (delay `P`)
//!    and fires at `p_k = (tx_k + ty_k) mod P`: the point's phasor
//!    `S(p)_k = e^{i 2 pi p_k / P}`. A slot takes a point every other
//!    cycle (so the binding of one point has fired before the next
//!    arrives), which is why `S` is twice `points_per_cycle`.
//! 4. **Memory** `memory` ([`Resonator`](crate::snn::Resonator), undamped, at the cycle frequency,
//!    `G K`, persistent) receives the binding spikes (delay `P`, complex
//!    weight `e^{i pi / (2 P)}` as two projections on `re` / `im`: a
//!    quarter step of phase lead keeps zero crossings inside steps). Its
//!    state is the complex sum of the group's points (bundling over time).
//!    Its output gate is closed except during a readout, when it fires
//!    once a cycle at the phase of the sum with payload `|sum|`.
//! 5. **Demodulators** `demod_i`, `demod_q` ([`Demodulator`](crate::snn::Demodulator), `G K` each):
//!    memory `(g, k)` drives its pair (delay 1). During a readout the
//!    memories are relayed for `W = readout_cycles` cycles, each through
//!    fresh noise; the pair integrates the relayed spikes' complex
//!    amplitude (`I = sum m cos theta`, `Q = sum m sin theta`, `theta` the
//!    spike's cycle phase) and fires the two sums once, as graded spikes.
//! 6. **Readout** `readout` ([`RateReadout`](crate::snn::RateReadout), `G C`): pair `(g, k)` drives
//!    readout `(g, c)` through one block-diagonal projection per component
//!    with weights `(w_k / D) cos psi_k(c)` and `(w_k / D) sin psi_k(c)`
//!    (`psi_k(c) = (phi^X_k c_x + phi^Y_k c_y) / l`, the cell phase from
//!    the latched axis phases; `w_k` the half-spectrum weight), so the
//!    dendrite sums `I cos psi + Q sin psi = W Re <M, S(c)>`: the dot
//!    product with the cell's phasor by weights, one event per synapse.
//!    The soma (gain `1 / (W ||M||)`) fires a signed count `n_c` over
//!    `W P` steps after the sums have arrived, and the heatmap value is
//!    `n_c / (W P)`.
//!
//! The grid is [`entropy_decode`](super::entropy_decode) of the two rate
//! heatmaps, as in the exact mapper. Only groups touched since the last
//! query are read out again. Noise (jitter, drop-out, payload bits) acts on
//! the binding and memory spikes (what their targets receive); payload bits
//! also round the points' and demodulators' graded spikes; weight bits
//! round the kick and readout weights. With a delay limit
//! (`max_delay_steps`, as on chips whose synapses hold a few tens of
//! steps), every one-cycle delay above leaves its source through a chain
//! of [`Relay`](crate::snn::Relay) populations `{source}_relay{h}`, one
//! relay per source neuron and hop, hops of at most the limit; relays pass
//! spikes on exactly, so the maps stay bitwise the same and the counts
//! show the cost.
//!
//! # On the network, on the host
//!
//! | step | where |
//! |---|---|
//! | axis phases, fractional binding, x-y binding, bundling, phase readout, quadrature demodulation, dot products with the cell phasors, rate coding | on the network (spikes on the engine) |
//! | presenting a point: its tile (which slot's input neurons), its local coordinates over `l` as graded spike values | host (the input encoder) |
//! | opening and closing a memory's output gate, the demodulators' firing step, setting the readout window | host (a readout schedule) |
//! | `||M|| = (sum_k w_k m_k^2 / D)^{1/2}` from the first readout cycle's recorded memory payloads `m_k`, written as the readout gain | host (divisive normalisation) |
//! | counting readout spikes, dividing by `W P`, entropy decoding | host (what a chip's host reads) |
//!
//! The engine counts every spike and synaptic event
//! ([`SpikingVsaOgm::stats`], [`SpikingVsaOgm::network`]).

mod config;
mod network;

pub use config::{
    SpikingVsaOgmConfig, MAX_DELAY_HOPS, MAX_POINTS_PER_CYCLE, MAX_READOUT_CYCLES,
    MAX_STEPS_PER_CYCLE,
};
pub use network::MapperPopulations;

use network::MapperNetwork;

use super::vsa_ogm::TileLayout;
use super::vsa_plan::{TileCache, VsaPlan, MAX_ABS_MEMORY};
use super::{validate_batch, Heatmaps, Mapper, UpdateReport};
use crate::error::{Error, Result};
use crate::geometry::GridSpec;
use crate::persist::{expect_eq, StateReader, StateWriter};
use crate::snn::Network;
use crate::vsa::{half_len, AxisPair};
use ndarray::{Array2, ArrayView1, ArrayView2};
use std::sync::Arc;

const STATE_KIND: &str = "SpikingVsaOgm";
/// Version 3 adds `max_delay_steps`, version 4 `record_spikes` and the
/// noise streams' states (so that a noisy map goes on drawing the same
/// noise); older files still load, with no delay limit, no recording and
/// fresh streams.
const STATE_VERSION: u32 = 4;
/// Refuse networks with more neurons than this (about 40 bytes each).
pub const MAX_NEURONS: usize = 1 << 27;

/// The spikes of one population, as recorded by the engine.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PopulationSpikes {
    /// Population name (`axis_x`, `points`, `frac_x`, `bind`, `memory`, ...).
    pub name: String,
    /// Neuron index of each spike.
    pub ids: Vec<u32>,
    /// Step of each spike (the network's clock).
    pub steps: Vec<u64>,
    /// Payload of each spike.
    pub payloads: Vec<f64>,
}

/// Activity of the last update and the last readout, counted by the engine.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SpikeStats {
    /// Spikes emitted in the last update (host input spikes included).
    pub update_spikes: u64,
    /// Synaptic events delivered in the last update.
    pub update_events: u64,
    /// Biological time of the last update (ms).
    pub update_ms: f64,
    /// Spikes emitted in the last readout.
    pub readout_spikes: u64,
    /// Synaptic events delivered in the last readout.
    pub readout_events: u64,
    /// Biological time of the last readout (ms).
    pub readout_ms: f64,
}

/// The spiking VSA-OGM mapper (see the module docs).
pub struct SpikingVsaOgm {
    /// The exact mapper's plan for the same settings (grid, layout, axes).
    plan: Arc<VsaPlan>,
    config: SpikingVsaOgmConfig,
    net: MapperNetwork,
    /// Which groups hold points, the rate heatmaps per group (`(q_x, q_y)`
    /// row-major) and the decoded grid.
    cache: TileCache,
    points_seen: u64,
    stats: SpikeStats,
    spikes: Vec<PopulationSpikes>,
}

impl std::fmt::Debug for SpikingVsaOgm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SpikingVsaOgm")
            .field("spec", &self.plan.spec)
            .field("config", &self.config)
            .field("points_seen", &self.points_seen)
            .finish_non_exhaustive()
    }
}

impl SpikingVsaOgm {
    /// A mapper over `spec` with `config`; builds its network.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for the exact mapper's invalid
    /// parameters, for the spiking knobs (see
    /// [`SpikingVsaOgmConfig::validate`]) and for a network of more than
    /// [`MAX_NEURONS`] neurons.
    pub fn new(spec: GridSpec, config: SpikingVsaOgmConfig) -> Result<Self> {
        config.validate()?;
        // The exact mapper's plan validates the shared parameters.
        let plan = VsaPlan::new(spec, config.vsa)?;
        let layout = &plan.layout;
        if network::neuron_count(&config, layout).is_none_or(|n| n > MAX_NEURONS as u128) {
            return Err(Error::param(
                "dim",
                format!(
                    "the network would exceed {MAX_NEURONS} neurons (dim, tiles, points_per_cycle \
                     and, through its relays, max_delay_steps set its size)"
                ),
            ));
        }
        let net = MapperNetwork::build(&config, layout, &plan.axes, spec.resolution_m())?;
        Ok(SpikingVsaOgm {
            cache: TileCache::new(&plan),
            plan: Arc::new(plan),
            config,
            net,
            points_seen: 0,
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
        &self.plan.layout
    }

    /// The axis vectors (identical to [`VsaOgm::axes`] for the same seed).
    pub fn axes(&self) -> &AxisPair {
        &self.plan.axes
    }

    /// The network the mapper runs on (populations, state, engine counters).
    pub fn network(&self) -> &Network {
        &self.net.net
    }

    /// The network, to add recorders or inspect state between updates.
    /// Changing its state changes the map.
    pub fn network_mut(&mut self) -> &mut Network {
        &mut self.net.net
    }

    /// Handles of the network's populations.
    pub fn populations(&self) -> MapperPopulations {
        self.net.pops
    }

    /// Turns spike recording on or off (on: the next update and readout
    /// keep every spike; the network is rebuilt with recorders, the map is
    /// kept).
    pub fn set_record_spikes(&mut self, on: bool) -> Result<()> {
        if on == self.config.record_spikes {
            return Ok(());
        }
        let (re, im) = self.net.memory_state()?;
        let mut config = self.config;
        config.record_spikes = on;
        let mut net = MapperNetwork::build(
            &config,
            &self.plan.layout,
            &self.plan.axes,
            self.plan.spec.resolution_m(),
        )?;
        net.set_memory_state(&re, &im)?;
        // The same populations (recorders add none): the noise goes on.
        net.net
            .set_noise_rng_states(&self.net.net.noise_rng_states())?;
        self.net = net;
        self.config = config;
        self.spikes.clear();
        Ok(())
    }

    /// Activity of the last update and readout (engine counts).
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

    /// Memory state of `tile` for a class, `(re, im)` (length `K`): the
    /// resonators' complex sums at the current cycle boundary.
    ///
    /// # Errors
    /// [`Error::IndexOutOfRange`] for `tile >= T^2`.
    pub fn memory_state(&self, occupied: bool, tile: usize) -> Result<(Vec<f64>, Vec<f64>)> {
        if tile >= self.plan.layout.n_tiles() {
            return Err(Error::IndexOutOfRange(format!("tile {tile}")));
        }
        let g = self.plan.group(if occupied { 1 } else { 0 }, tile);
        let k = half_len(self.config.vsa.dim);
        let (re, im) = self.net.memory_state()?;
        Ok((
            re[g * k..(g + 1) * k].to_vec(),
            im[g * k..(g + 1) * k].to_vec(),
        ))
    }

    fn collect_records(&mut self, keep: bool) {
        if !self.config.record_spikes {
            return;
        }
        let recs = self.net.take_records();
        if !keep {
            self.spikes.clear();
        }
        for (name, r) in recs {
            if r.is_empty() && self.spikes.iter().any(|s| s.name == name) {
                continue;
            }
            self.spikes.retain(|s| s.name != name);
            self.spikes.push(PopulationSpikes {
                name,
                ids: r.ids,
                steps: r.steps,
                payloads: r.payloads,
            });
        }
    }

    /// Re-runs the readout of stale groups.
    fn refresh(&mut self) {
        let stale = self.cache.stale_groups();
        if stale.is_empty() {
            return;
        }
        let before = self.net.stats().clone();
        let (result, steps) = self
            .net
            .read(&stale)
            .expect("the readout schedule uses validated populations and values");
        let after = self.net.stats();
        self.stats.readout_spikes = after.spikes() - before.spikes();
        self.stats.readout_events = after.events() - before.events();
        self.stats.readout_ms = steps as f64 * self.config.dt_ms;
        let cells = self.plan.cells_per_tile();
        let window = (self.config.readout_cycles * self.config.steps_per_cycle) as f64;
        for (g, counts) in result.counts {
            self.cache
                .store(g, counts.iter().map(|&c| c as f64 / window), cells);
        }
        self.collect_records(true);
    }

    /// Loads a mapper written by [`Mapper::save`].
    ///
    /// # Errors
    /// [`Error::StateFormat`] for a corrupt, truncated or foreign file or
    /// invalid stored parameters; [`Error::Io`] for read failures.
    pub fn load(r: &mut dyn std::io::Read) -> Result<Self> {
        let (mut rd, version) = StateReader::open_versions(r, STATE_KIND, 2..=STATE_VERSION)?;
        let bounds = rd.f64s()?;
        let resolution = rd.f64()?;
        let n_ints = if version >= 3 { 13 } else { 12 };
        let mut ints = Vec::with_capacity(n_ints);
        for _ in 0..n_ints {
            ints.push(rd.u64()?);
        }
        let floats = rd.f64s()?;
        let filled = rd.bytes()?;
        let memory = rd.f64s()?;
        let (record_spikes, streams) = if version >= 4 {
            (rd.u64()?, Some(rd.u64s()?))
        } else {
            (0, None)
        };
        rd.finish()?;
        if record_spikes > 1 {
            return Err(Error::StateFormat("record_spikes is not 0 or 1".into()));
        }
        expect_eq("number of world bounds", bounds.len(), 4)?;
        expect_eq("real parameters", floats.len(), 4)?;
        let bad = |e: Error| Error::StateFormat(format!("stored parameters are invalid: {e}"));
        let spec =
            GridSpec::new([bounds[0], bounds[1], bounds[2], bounds[3]], resolution).map_err(bad)?;
        let u = |v: u64| {
            usize::try_from(v).map_err(|_| Error::StateFormat("value out of range".into()))
        };
        let bits = |v: u64| {
            u8::try_from(v).map_err(|_| Error::StateFormat("bit count out of range".into()))
        };
        let config = SpikingVsaOgmConfig {
            vsa: super::VsaOgmConfig {
                dim: u(ints[0])?,
                tiles: u(ints[1])?,
                entropy_radius_cells: [u(ints[2])?, u(ints[3])?],
                seed: ints[4],
                length_scale_m: floats[0],
            },
            steps_per_cycle: ints[5],
            readout_cycles: ints[6],
            points_per_cycle: u(ints[7])?,
            payload_bits: bits(ints[8])?,
            weight_bits: bits(ints[9])?,
            max_delay_steps: ints.get(12).copied().unwrap_or(0),
            dt_ms: floats[1],
            drop_prob: floats[2],
            jitter_ms: floats[3],
            record_spikes: record_spikes == 1,
        };
        // Sizes against what the file holds before the network is built.
        let groups = config
            .vsa
            .tiles
            .saturating_mul(config.vsa.tiles)
            .saturating_mul(2);
        let k = half_len(config.vsa.dim);
        expect_eq("group count", filled.len(), groups)?;
        expect_eq(
            "memory length",
            memory.len(),
            groups.saturating_mul(k).saturating_mul(2),
        )?;
        let mut m = SpikingVsaOgm::new(spec, config).map_err(bad)?;
        if memory
            .iter()
            .any(|v| !v.is_finite() || v.abs() > MAX_ABS_MEMORY)
            || filled.iter().any(|&f| f > 1)
        {
            return Err(Error::StateFormat("memory holds invalid values".into()));
        }
        let (re, im) = memory.split_at(memory.len() / 2);
        m.net.set_memory_state(re, im).map_err(bad)?;
        if let Some(words) = streams {
            if words.len() % 4 != 0 {
                return Err(Error::StateFormat(
                    "noise stream states are cut short".into(),
                ));
            }
            let states: Vec<[u64; 4]> = words
                .chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect();
            m.net.net.set_noise_rng_states(&states).map_err(bad)?;
        }
        m.cache.dropped = ints[10];
        m.points_seen = ints[11];
        // Memory g: re at [g K, (g + 1) K) of the first half, im of the second.
        m.cache.restore_filled(&filled, |g| {
            (k * g..k * (g + 1)).any(|i| re[i] != 0.0 || im[i] != 0.0)
        });
        Ok(m)
    }
}

impl Mapper for SpikingVsaOgm {
    fn name(&self) -> &'static str {
        "spiking"
    }

    fn grid_spec(&self) -> &GridSpec {
        &self.plan.spec
    }

    fn update(&mut self, points: ArrayView2<f64>, labels: ArrayView1<u8>) -> Result<UpdateReport> {
        let batch = validate_batch(&self.plan.spec, points, labels)?;
        let l = self.config.vsa.length_scale_m;
        // (group, x_l / l, y_l / l) in presentation order: occupied, then free.
        let pts: Vec<(usize, f64, f64)> = self
            .plan
            .locate_batch(points, &batch)
            .into_iter()
            .map(|(g, xl, yl)| (g, xl / l, yl / l))
            .collect();
        let before = self.net.stats().clone();
        let steps = if pts.is_empty() {
            0
        } else {
            self.net
                .present(&pts)
                .expect("presented points come from validated input")
        };
        for q in &pts {
            self.cache.touch(q.0);
        }
        let after = self.net.stats();
        self.stats.update_spikes = after.spikes() - before.spikes();
        self.stats.update_events = after.events() - before.events();
        self.stats.update_ms = steps as f64 * self.config.dt_ms;
        self.collect_records(false);
        // Counts loaded from a state file may sit near the top of u64.
        self.points_seen = self.points_seen.saturating_add(pts.len() as u64);
        self.cache.dropped = self
            .cache
            .dropped
            .saturating_add(batch.dropped_outside as u64);
        Ok(UpdateReport {
            accepted: pts.len(),
            dropped_outside: batch.dropped_outside,
        })
    }

    fn grid(&mut self) -> Array2<f64> {
        self.refresh();
        self.cache.grid(&self.plan)
    }

    /// Rate heatmaps: signed readout spike counts over the window divided by
    /// the window length (`~ <M / ||M||, S(cell)>`; 0 in tiles without points
    /// of that class).
    fn heatmaps(&mut self) -> Heatmaps {
        self.refresh();
        self.cache.heatmaps(&self.plan)
    }

    fn reset(&mut self) {
        let n = self.plan.groups() * self.plan.half();
        let zeros = vec![0.0; n];
        self.net
            .set_memory_state(&zeros, &zeros)
            .expect("zero memories are valid");
        self.cache.reset(self.plan.cells_per_tile());
        self.points_seen = 0;
        self.stats = SpikeStats::default();
        self.spikes.clear();
    }

    /// The memory resonators' states: `2 T^2 K` complex values (re, im f64).
    fn memory_bytes(&self) -> usize {
        self.plan.groups() * self.plan.half() * 2 * std::mem::size_of::<f64>()
    }

    fn dropped_points(&self) -> u64 {
        self.cache.dropped
    }

    fn save(&self, w: &mut dyn std::io::Write) -> Result<()> {
        let c = &self.config;
        let mut st = StateWriter::new();
        st.f64s(&self.plan.spec.bounds())
            .f64(self.plan.spec.resolution_m());
        for v in [
            c.vsa.dim as u64,
            c.vsa.tiles as u64,
            c.vsa.entropy_radius_cells[0] as u64,
            c.vsa.entropy_radius_cells[1] as u64,
            c.vsa.seed,
            c.steps_per_cycle,
            c.readout_cycles,
            c.points_per_cycle as u64,
            c.payload_bits as u64,
            c.weight_bits as u64,
            self.cache.dropped,
            self.points_seen,
            c.max_delay_steps,
        ] {
            st.u64(v);
        }
        st.f64s(&[c.vsa.length_scale_m, c.dt_ms, c.drop_prob, c.jitter_ms]);
        let filled: Vec<u8> = self.cache.filled.iter().map(|&f| f as u8).collect();
        let (mut re, im) = self.net.memory_state()?;
        re.extend(im);
        st.bytes(&filled).f64s(&re);
        let streams: Vec<u64> = self.net.net.noise_rng_states().concat();
        st.u64(c.record_spikes as u64).u64s(&streams);
        st.finish(STATE_KIND, STATE_VERSION, w)
    }
}
