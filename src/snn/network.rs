//! The network builder and the run loop.

use spikemap_neurons::{NeuronModel, StepCtx};

use std::collections::BTreeMap;
use std::ops::Range;

use super::event::{EventPopDyn, Scheduler};
use super::noise::{quantize_significant, Noise, MAX_SIGNIFICANT_BITS};
use super::population::{PopMeta, Population, PopulationDyn, MAX_BLOCK_CHANNELS};
use super::projection::{Connectivity, Delays, Layout, Projection, Weights};
use super::recorder::{SpikeRecord, SpikeRecorder, StateRecord, StateRecorder};
use super::sorted::{Delivery, SortedQueue, SortedRows, SORTED_MIN_RING_BYTES};
use super::team::Team;
use super::window::{self, WindowPlan, WindowSpikes, WINDOW_MAX_EXTRA_BYTES};
use crate::error::{require_positive, require_probability, Error, Result};
use crate::rng::Rng;

/// Handle of a population (its index in creation order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PopId(pub usize);

/// Handle of a projection (its index in creation order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ProjId(pub usize);

/// Handle of a spike recorder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SpikeRecId(pub usize);

/// Handle of a state recorder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct StateRecId(pub usize);

/// A summary of one population.
#[derive(Debug, Clone, PartialEq)]
pub struct PopulationInfo {
    /// Name given at creation.
    pub name: String,
    /// Number of neurons.
    pub len: usize,
    /// The model's name.
    pub model: &'static str,
    /// The model's state variables.
    pub state_vars: &'static [&'static str],
    /// The model's input channels.
    pub channels: &'static [&'static str],
}

/// One projection read back from a built network: its ends and every
/// synapse (see [`Network::projection`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ProjectionInfo {
    /// Source population.
    pub pre: PopId,
    /// Target population.
    pub post: PopId,
    /// The target's input channel.
    pub channel: &'static str,
    /// Source neuron of each synapse.
    pub pre_idx: Vec<u32>,
    /// Target neuron of each synapse.
    pub post_idx: Vec<u32>,
    /// Weight of each synapse (added to the channel, times the payload).
    pub weights: Vec<f64>,
    /// Delay of each synapse (steps, >= 1).
    pub delay_steps: Vec<u16>,
}

/// How a network advances its neurons (the same spikes either way; see
/// [`crate::snn`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// Every neuron is stepped at every step (dense drive: LIF networks
    /// like CUBA; Poisson sources can only run so).
    Clock,
    /// A neuron is touched only when an input reaches it or its predicted
    /// spike is due, and steps where nothing happens are skipped; every
    /// model must be [`NeuronModel::EVENT_DRIVEN`].
    Event,
    /// `Event` when every population's model can run event-driven (and
    /// draws no per-step random numbers), none is one that is usually
    /// driven at every step (LIF: [`NeuronModel::AUTO_EVENT`]), and no
    /// projection is [`Connectivity::Dense`] (all-to-all drive touches
    /// every target from every spike, which the clock mode's dense ring
    /// delivers faster), else `Clock`.
    #[default]
    Auto,
}

impl Mode {
    /// The mode's name (`clock`, `event`, `auto`).
    pub fn name(self) -> &'static str {
        match self {
            Mode::Clock => "clock",
            Mode::Event => "event",
            Mode::Auto => "auto",
        }
    }

    /// Parses a name given by [`name`](Mode::name).
    pub fn from_name(name: &str) -> Result<Mode> {
        match name {
            "clock" => Ok(Mode::Clock),
            "event" => Ok(Mode::Event),
            "auto" => Ok(Mode::Auto),
            _ => Err(Error::param(
                "mode",
                format!("must be \"clock\", \"event\" or \"auto\", got {name:?}"),
            )),
        }
    }
}

/// Activity of one population, counted by the engine.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PopulationStats {
    /// Spikes the population emitted (before transmission noise).
    pub spikes: u64,
    /// Of those, spikes dropped by its transmission noise.
    pub dropped: u64,
    /// Synaptic events delivered into it (one per spike per synapse).
    pub events: u64,
    /// Neuron updates computed (every neuron every step in the clock
    /// mode; the touched neurons in the event mode).
    pub updates: u64,
}

/// Activity counted by the engine since it was built or last reset.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct NetworkStats {
    /// Steps run.
    pub steps: u64,
    /// Steps in which anything was computed (all of them in the clock mode).
    pub active_steps: u64,
    /// Per population, in creation order.
    pub populations: Vec<PopulationStats>,
}

impl NetworkStats {
    /// Spikes emitted by every population.
    pub fn spikes(&self) -> u64 {
        self.populations.iter().map(|p| p.spikes).sum()
    }
    /// Synaptic events delivered into every population.
    pub fn events(&self) -> u64 {
        self.populations.iter().map(|p| p.events).sum()
    }
    /// Neuron updates computed.
    pub fn updates(&self) -> u64 {
        self.populations.iter().map(|p| p.updates).sum()
    }
}

/// Smallest time step (ms): finer steps make any run of biological length
/// astronomically long.
pub const MIN_DT_MS: f64 = 1e-6;
/// Largest time step (ms).
pub const MAX_DT_MS: f64 = 1e3;
/// Largest thread team a network may ask for.
pub const MAX_THREADS: usize = 1024;
/// Largest population (neurons), checked before anything is allocated.
pub const MAX_POPULATION: usize = 1 << 27;
/// Largest number of steps one `run_ms` call may ask for.
pub const MAX_RUN_STEPS: u64 = 1 << 40;
/// Longest delay (steps) a network may hold, and the default cap of
/// [`NetworkBuilder::max_delay_steps`] (delays are stored as `u16`).
pub const MAX_DELAY_STEPS: u64 = u16::MAX as u64;
/// Most bytes the clock mode's delay rings of one network may take, and
/// the delay-sorted rows of one population's inputs (refused at build,
/// before they are allocated).
pub const MAX_RING_BYTES: usize = 8 << 30;
/// Default of [`NetworkBuilder::max_recorded_spikes`]: 2^28 spikes (about
/// 5 GiB of ids, steps and payloads).
pub const MAX_RECORDED_SPIKES: usize = 1 << 28;
/// Most values the state recorders of one network may hold after a run
/// from Python (2^28 f64, 2 GiB): a longer run is refused before it starts.
pub const MAX_RECORDED_STATE_VALUES: u64 = 1 << 28;
/// Default of [`NetworkBuilder::parallel_min_neurons`]: below it handing
/// half a population's update to the second thread each step costs about
/// what it saves (BENCHMARKS.md, "Thread team": 4,000 LIF neurons forced
/// onto two threads 0.78-0.96x of one in fast minutes, 16,000 up to
/// 1.3-1.5x).
pub const DEFAULT_PARALLEL_MIN_NEURONS: usize = 8192;

/// Below this many synapse visits in one emission a dense projection's
/// delivery stays on one thread (thread hand-off costs more than it saves).
pub(crate) const PARALLEL_MIN_SYNAPSE_OPS: usize = 1 << 16;

/// Builds a [`Network`] explicitly: every population, projection and
/// recorder is added by a call; nothing is collected implicitly.
///
/// ```
/// use spikemap::snn::{Connectivity, Delays, NetworkBuilder, Weights};
/// use spikemap_neurons::{CubaLif, LifParams, SpikeTimesSource};
///
/// let mut b = NetworkBuilder::new(0.1).unwrap();
/// let src = b.add_population("in", 1, SpikeTimesSource::from_steps(vec![vec![10, 20, 30]])).unwrap();
/// let lif = b
///     .add_population("lif", 1, CubaLif::new(LifParams { v_init_mv: -60.0, ..LifParams::cuba() }))
///     .unwrap();
/// b.connect(src, lif, "exc", Connectivity::Dense, Weights::Uniform(5.0), Delays::Uniform(1)).unwrap();
/// let rec = b.record_spikes(lif).unwrap();
/// let mut net = b.build().unwrap();
/// net.run(1000).unwrap();
/// assert!(!net.spikes(rec).is_empty());
/// ```
pub struct NetworkBuilder {
    dt_ms: f64,
    seed: u64,
    threads: usize,
    max_delay_steps: u64,
    parallel_min_neurons: usize,
    direct_delivery: bool,
    delivery: Delivery,
    windowed: bool,
    max_recorded_spikes: usize,
    mode: Mode,
    pops: Vec<Box<dyn PopulationDyn>>,
    projections: Vec<Projection>,
    noise: Vec<Noise>,
    spike_recs: Vec<SpikeRecorder>,
    state_recs: Vec<StateRecorder>,
}

impl NetworkBuilder {
    /// A builder for a network stepped at `dt_ms` (> 0).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] unless `MIN_DT_MS <= dt_ms <= MAX_DT_MS`.
    pub fn new(dt_ms: f64) -> Result<Self> {
        require_positive("dt_ms", dt_ms)?;
        if !(MIN_DT_MS..=MAX_DT_MS).contains(&dt_ms) {
            return Err(Error::param(
                "dt_ms",
                format!("must lie in [{MIN_DT_MS}, {MAX_DT_MS}] ms, got {dt_ms}"),
            ));
        }
        Ok(NetworkBuilder {
            dt_ms,
            seed: 0,
            threads: 1,
            max_delay_steps: MAX_DELAY_STEPS,
            parallel_min_neurons: DEFAULT_PARALLEL_MIN_NEURONS,
            direct_delivery: true,
            delivery: Delivery::Auto,
            windowed: true,
            max_recorded_spikes: MAX_RECORDED_SPIKES,
            mode: Mode::Auto,
            pops: Vec::new(),
            projections: Vec::new(),
            noise: Vec::new(),
            spike_recs: Vec::new(),
            state_recs: Vec::new(),
        })
    }

    /// The time step (ms).
    pub fn dt_ms(&self) -> f64 {
        self.dt_ms
    }

    /// Seed of every random stream (Poisson sources, noise). Default 0.
    pub fn seed(&mut self, seed: u64) -> &mut Self {
        self.seed = seed;
        self
    }

    /// Threads of the network's team (>= 1; default 1). Results do not
    /// depend on it. A network copied into a forked child starts its own
    /// team at its first run (the parent's threads are not in the child).
    pub fn threads(&mut self, threads: usize) -> Result<&mut Self> {
        if threads == 0 || threads > MAX_THREADS {
            return Err(Error::param(
                "threads",
                format!("must lie in 1..={MAX_THREADS}, got {threads}"),
            ));
        }
        self.threads = threads;
        Ok(self)
    }

    /// Populations with fewer neurons than this are updated on one thread
    /// (default [`DEFAULT_PARALLEL_MIN_NEURONS`]). Results do not depend
    /// on it.
    pub fn parallel_min_neurons(&mut self, n: usize) -> &mut Self {
        self.parallel_min_neurons = n.max(1);
        self
    }

    /// The integration mode (default [`Mode::Auto`]).
    pub fn mode(&mut self, mode: Mode) -> &mut Self {
        self.mode = mode;
        self
    }

    /// Enables (default) or disables the delay-1 shortcut into additive
    /// models (see [`crate::snn`], step 6); disabled, every input goes
    /// through the ring (the plain path, for comparisons).
    pub fn direct_delivery(&mut self, on: bool) -> &mut Self {
        self.direct_delivery = on;
        self
    }

    /// How the clock mode delivers delayed inputs when it runs step by
    /// step (default [`Delivery::Auto`]: delay-sorted where a population's
    /// ring outgrows the caches; see [`crate::snn::sorted`]). A windowed
    /// run ([`NetworkBuilder::windowed`]) takes its own rings under `Auto`
    /// and `Ring`; `Sorted` keeps the network step by step. Results do
    /// not depend on it.
    pub fn delivery(&mut self, delivery: Delivery) -> &mut Self {
        self.delivery = delivery;
        self
    }

    /// Enables (default) or disables windowed runs of feed-forward networks
    /// in the clock mode ([`crate::snn::window`]): populations one after
    /// another over windows of up to 16 sub-windows of `d_max + 1` steps,
    /// with rings of `2 d_max + 1` slots. Results do not depend on it;
    /// disabled, every network runs step by step (the plain path, for
    /// comparisons).
    pub fn windowed(&mut self, on: bool) -> &mut Self {
        self.windowed = on;
        self
    }

    /// Caps the spikes the network's spike recorders hold together
    /// (default [`MAX_RECORDED_SPIKES`]): a step whose spikes would pass
    /// it records none of them and counts them in
    /// [`SpikeRecord::dropped`] instead (see [`Network::dropped_spikes`]),
    /// so a long recording can not exhaust the memory.
    pub fn max_recorded_spikes(&mut self, spikes: usize) -> &mut Self {
        self.max_recorded_spikes = spikes;
        self
    }

    /// Caps the delay ring: a projection with a longer delay (plus jitter)
    /// is refused. At most (and by default) [`MAX_DELAY_STEPS`]. The ring
    /// actually allocated has `max delay used + 1` slots, or twice the
    /// longest delay + 1 in a windowed run ([`NetworkBuilder::windowed`]).
    pub fn max_delay_steps(&mut self, steps: u64) -> Result<&mut Self> {
        if steps == 0 || steps > MAX_DELAY_STEPS {
            return Err(Error::param(
                "max_delay_steps",
                format!("must lie in 1..={MAX_DELAY_STEPS}, got {steps}"),
            ));
        }
        if let Some(d) = self.max_delay_in_use() {
            if d > steps {
                return Err(Error::param(
                    "max_delay_steps",
                    format!("a projection already uses a delay (plus jitter) of {d} steps"),
                ));
            }
        }
        self.max_delay_steps = steps;
        Ok(self)
    }

    fn max_delay_in_use(&self) -> Option<u64> {
        self.projections
            .iter()
            .map(|p| {
                (p.delays.max() as u64)
                    .saturating_add(self.noise[p.pre].max_shift_steps(self.dt_ms))
            })
            .max()
    }

    /// Adds `n` neurons of `model` (validated and prepared for `dt_ms`).
    /// Models with per-neuron parameters (sources) must describe `n` neurons.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for an empty `name` or one another
    /// population has (names identify populations in stats, recordings
    /// and NIR graphs), for more than [`MAX_POPULATION`] neurons or for
    /// invalid model parameters; [`Error::Shape`] when the model's
    /// parameters describe another number of neurons.
    pub fn add_population<M: NeuronModel>(
        &mut self,
        name: &str,
        n: usize,
        mut model: M,
    ) -> Result<PopId> {
        if name.is_empty() {
            return Err(Error::param("name", "a population needs a name"));
        }
        if let Some(k) = self.pops.iter().position(|p| p.name() == name) {
            return Err(Error::param(
                "name",
                format!("population {k} is already named `{name}`"),
            ));
        }
        if n > MAX_POPULATION {
            return Err(Error::param(
                "n",
                format!("at most {MAX_POPULATION} neurons per population, got {n}"),
            ));
        }
        model
            .prepare(self.dt_ms)
            .map_err(|e| Error::param(e.name, e.reason))?;
        if let Some(len) = model.fixed_len() {
            if len != n {
                return Err(Error::Shape(format!(
                    "{} parameters describe {len} neurons, population `{name}` has {n}",
                    M::NAME
                )));
            }
        }
        if n > u32::MAX as usize {
            return Err(Error::param("n", "at most 2^32 - 1 neurons per population"));
        }
        let index = self.pops.len() as u64;
        let seed = Rng::stream(self.seed ^ 0x5EED_0F00, index).next_u64();
        self.pops
            .push(Box::new(Population::new(name, n, model, seed)));
        self.noise.push(Noise::default());
        Ok(PopId(self.pops.len() - 1))
    }

    /// Size of population `pop`.
    pub fn population_len(&self, pop: PopId) -> Result<usize> {
        self.check_pop(pop)?;
        Ok(self.pops[pop.0].len())
    }

    fn check_pop(&self, pop: PopId) -> Result<()> {
        if pop.0 < self.pops.len() {
            Ok(())
        } else {
            Err(Error::IndexOutOfRange(format!(
                "population {} (the network has {})",
                pop.0,
                self.pops.len()
            )))
        }
    }

    /// Connects `pre` to input `channel` of `post`.
    pub fn connect(
        &mut self,
        pre: PopId,
        post: PopId,
        channel: &str,
        conn: Connectivity,
        weights: Weights,
        delays: Delays,
    ) -> Result<ProjId> {
        self.check_pop(pre)?;
        self.check_pop(post)?;
        let target = &self.pops[post.0];
        let channels = target.channels();
        let ch = channels.iter().position(|c| *c == channel).ok_or_else(|| {
            if channels.is_empty() {
                Error::param(
                    "channel",
                    format!(
                        "population `{}` ({}) takes no input",
                        target.name(),
                        target.model_name()
                    ),
                )
            } else {
                Error::param(
                    "channel",
                    format!(
                        "`{channel}` is not an input of {} (its channels: {channels:?})",
                        target.model_name()
                    ),
                )
            }
        })?;
        let proj = Projection::new(
            pre.0,
            post.0,
            ch,
            self.pops[pre.0].len(),
            target.len(),
            conn,
            weights,
            delays,
        )?;
        // Saturating: a huge jitter must not wrap round to a short delay.
        let longest = (proj.delays.max() as u64)
            .saturating_add(self.noise[pre.0].max_shift_steps(self.dt_ms));
        if longest > self.max_delay_steps {
            return Err(Error::param(
                "delays",
                format!(
                    "delay (plus jitter) of {longest} steps is longer than the ring allows ({} steps)",
                    self.max_delay_steps
                ),
            ));
        }
        self.projections.push(proj);
        Ok(ProjId(self.projections.len() - 1))
    }

    /// Sets the transmission noise of `pop`'s outgoing spikes.
    pub fn set_noise(&mut self, pop: PopId, noise: Noise) -> Result<()> {
        self.check_pop(pop)?;
        require_probability("drop_prob", noise.drop_prob)?;
        crate::error::require_non_negative("jitter_ms", noise.jitter_ms)?;
        if noise.payload_bits > MAX_SIGNIFICANT_BITS {
            return Err(Error::param(
                "payload_bits",
                format!(
                    "must lie in 0..={MAX_SIGNIFICANT_BITS} (0: full precision), got {}",
                    noise.payload_bits
                ),
            ));
        }
        let longest = self
            .projections
            .iter()
            .filter(|p| p.pre == pop.0)
            .map(|p| p.delays.max() as u64)
            .max()
            .unwrap_or(0)
            .saturating_add(noise.max_shift_steps(self.dt_ms));
        if longest > self.max_delay_steps {
            return Err(Error::param(
                "jitter_ms",
                format!(
                    "delay plus jitter of {longest} steps is longer than the ring allows ({} steps)",
                    self.max_delay_steps
                ),
            ));
        }
        self.noise[pop.0] = noise;
        Ok(())
    }

    /// Records every spike of `pop`.
    pub fn record_spikes(&mut self, pop: PopId) -> Result<SpikeRecId> {
        self.check_pop(pop)?;
        self.spike_recs.push(SpikeRecorder {
            pop: pop.0,
            record: SpikeRecord::default(),
        });
        Ok(SpikeRecId(self.spike_recs.len() - 1))
    }

    /// Samples state variable `var` of `neurons` of `pop` after every
    /// `every_steps`-th step (steps `0, k, 2k, ...`).
    pub fn record_state(
        &mut self,
        pop: PopId,
        var: &str,
        neurons: &[u32],
        every_steps: u64,
    ) -> Result<StateRecId> {
        self.check_pop(pop)?;
        let p = &self.pops[pop.0];
        let var = var_index(p.as_meta(), var)?;
        if let Some(&bad) = neurons.iter().find(|&&i| i as usize >= p.len()) {
            return Err(Error::IndexOutOfRange(format!(
                "neuron {bad} in population `{}` of {}",
                p.name(),
                p.len()
            )));
        }
        if every_steps == 0 {
            return Err(Error::param("every_steps", "must be >= 1"));
        }
        self.state_recs.push(StateRecorder {
            pop: pop.0,
            var,
            every: every_steps,
            record: StateRecord {
                neurons: neurons.to_vec(),
                ..StateRecord::default()
            },
        });
        Ok(StateRecId(self.state_recs.len() - 1))
    }

    /// Sets state variable `var` of every neuron of `pop` (initial values).
    pub fn set_state(&mut self, pop: PopId, var: &str, values: &[f64]) -> Result<()> {
        self.check_pop(pop)?;
        set_column(self.pops[pop.0].as_mut(), var, values)
    }

    /// Allocates the delay rings, the thread team and, in the event mode,
    /// the scheduler (every neuron's first spike is predicted here).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`mode`) when [`Mode::Event`] is asked
    /// for a population whose model can not run event-driven.
    pub fn build(self) -> Result<Network> {
        let capable = self.pops.iter().all(|p| p.auto_event());
        let dense = self
            .projections
            .iter()
            .any(|p| matches!(p.layout, Layout::Dense));
        let mode = match self.mode {
            Mode::Clock => Mode::Clock,
            Mode::Auto if capable && !dense && !self.pops.is_empty() => Mode::Event,
            Mode::Auto => Mode::Clock,
            Mode::Event => {
                if let Some(p) = self.pops.iter().find(|p| !p.event_capable()) {
                    return Err(Error::param(
                        "mode",
                        format!(
                            "population `{}` ({}) can not run event-driven; use the clock mode",
                            p.name(),
                            p.model_name()
                        ),
                    ));
                }
                Mode::Event
            }
        };
        let longest = self.max_delay_in_use().unwrap_or(1).max(1);
        let (mut window, mut tile_budget) = match self.window_plan(mode, longest) {
            Some((plan, budget)) => (Some(plan), budget),
            None => (None, 0),
        };
        // A windowed target holds inputs due up to `L - 1 + longest` steps
        // ahead (`L` steps a sub-window).
        let slots = match &window {
            Some(plan) => (plan.sub_steps + longest) as usize,
            None => longest as usize + 1,
        };
        let delivery = if window.is_some() {
            Delivery::Ring
        } else {
            self.delivery
        };
        let team = if self.threads > 1 && mode == Mode::Clock {
            Some(Team::new(self.threads)?)
        } else {
            None
        };
        let n = self.pops.len();
        let noise_rngs = (0..n as u64)
            .map(|i| Rng::stream(self.seed ^ 0x0015_E0F5_91CE, i))
            .collect();
        let mut outgoing = vec![Vec::new(); n];
        for (k, p) in self.projections.iter().enumerate() {
            outgoing[p.pre].push(k);
        }
        let mut clock = Vec::new();
        let mut event = Vec::new();
        let mut sorted_queues: Vec<Option<SortedQueue>> = Vec::new();
        let mut inputless: Vec<bool> = Vec::new();
        // Per projection: delay-sorted rows where its target uses them.
        let mut sorted_rows: Vec<Option<SortedRows>> = vec![None; self.projections.len()];
        let mut sched = Scheduler::new(2 * slots);
        if mode == Mode::Event {
            for (k, p) in self.pops.into_iter().enumerate() {
                let mut e = p.into_event(self.dt_ms);
                e.alloc_slots(slots);
                e.schedule_all(0, &mut sched, k as u32);
                event.push(e);
            }
        } else {
            // A population takes delay-sorted delivery for all of its
            // inputs or for none.
            let mut ring_total = 0usize;
            for (k, mut p) in self.pops.into_iter().enumerate() {
                let (channels, neurons) = (p.channels().len(), p.len());
                let ring_bytes_of = |rows: usize| {
                    rows.saturating_mul(channels)
                        .saturating_mul(neurons)
                        .saturating_mul(8)
                };
                let ring_bytes = ring_bytes_of(slots);
                let incoming: Vec<usize> = (0..self.projections.len())
                    .filter(|&q| self.projections[q].post == k)
                    .collect();
                inputless.push(incoming.is_empty());
                // The sorted rows take a few bytes per synapse: within the
                // rings' cap, or (auto) the ring, or (asked for) an error.
                let sorted_bytes = incoming
                    .iter()
                    .map(|&q| self.projections[q].sorted_row_bytes())
                    .fold(0usize, usize::saturating_add);
                let sorted_fits = sorted_bytes <= MAX_RING_BYTES;
                let wanted = !incoming.is_empty()
                    && !p.per_event()
                    && !p.channels().is_empty()
                    && match delivery {
                        Delivery::Ring => false,
                        Delivery::Sorted => true,
                        Delivery::Auto => ring_bytes >= SORTED_MIN_RING_BYTES && sorted_fits,
                    };
                if wanted && !sorted_fits {
                    return Err(Error::param(
                        "delivery",
                        format!(
                            "the delay-sorted rows of population `{}`'s inputs would take \
                             {sorted_bytes} bytes, more than MAX_RING_BYTES = {MAX_RING_BYTES}",
                            p.name()
                        ),
                    ));
                }
                let tables: Option<Vec<SortedRows>> = if wanted {
                    incoming
                        .iter()
                        .map(|&q| self.projections[q].sorted_rows())
                        .collect()
                } else {
                    None
                };
                let sorted = tables.is_some();
                if let Some(tables) = tables {
                    for (&q, t) in incoming.iter().zip(tables) {
                        sorted_rows[q] = Some(t);
                    }
                }
                // A windowed target with only dense inputs and no state
                // recorder steps block by block over its block-major ring.
                let blocked = !p.per_event()
                    && (1..=MAX_BLOCK_CHANNELS).contains(&channels)
                    && !incoming.is_empty()
                    && incoming
                        .iter()
                        .all(|&q| matches!(self.projections[q].layout, Layout::Dense))
                    && self.state_recs.iter().all(|r| r.pop != k);
                // Its tiled synapses within what the budget has left.
                let tiles: usize = incoming
                    .iter()
                    .map(|&q| self.projections[q].memory_bytes())
                    .sum();
                let blocked = blocked && tiles <= tile_budget;
                match &mut window {
                    Some(plan) if blocked => {
                        // Cells only for the channels a projection feeds.
                        let mut fed = vec![false; channels];
                        for &q in &incoming {
                            fed[self.projections[q].channel] = true;
                        }
                        let lane = |c: usize| fed[..c].iter().filter(|&&f| f).count();
                        let lanes = lane(channels);
                        let block = window::block_neurons(slots, lanes);
                        plan.blocks[k] = (block, lanes);
                        for &q in &incoming {
                            let proj = &self.projections[q];
                            plan.tiles[q] = Some(proj.dense_tiles(block, lane(proj.channel)));
                        }
                        let cells = p.len().div_ceil(block) * slots * lanes * block;
                        reserve_ring(&mut ring_total, cells.saturating_mul(8), p.name())?;
                        p.alloc_block_ring(slots, block, &fed);
                        tile_budget -= tiles;
                    }
                    // A sorted target only ever fills the row that is due;
                    // nothing ever fills the ring of a population without
                    // inputs.
                    _ => {
                        let rows = if sorted || incoming.is_empty() {
                            1
                        } else {
                            slots
                        };
                        reserve_ring(&mut ring_total, ring_bytes_of(rows), p.name())?;
                        p.alloc_rings(rows);
                    }
                }
                sorted_queues.push(sorted.then(|| SortedQueue::new(slots)));
                clock.push(p);
            }
        }
        Ok(Network {
            dt_ms: self.dt_ms,
            step: 0,
            slots,
            threads: self.threads,
            parallel_min_neurons: self.parallel_min_neurons,
            direct_delivery: self.direct_delivery,
            team,
            team_pid: std::process::id(),
            mode,
            clock,
            event,
            sched,
            slot_busy: vec![false; if mode == Mode::Event { slots } else { 0 }],
            due: Vec::new(),
            projections: self.projections,
            sorted_rows,
            sorted_queues,
            inputless,
            outgoing,
            noise: self.noise,
            noise_rngs,
            spike_recs: self.spike_recs,
            max_recorded_spikes: self.max_recorded_spikes,
            state_recs: self.state_recs,
            spikes: vec![Vec::new(); n],
            jittered: Vec::new(),
            window_spikes: vec![WindowSpikes::default(); if window.is_some() { n } else { 0 }],
            window_items: Vec::new(),
            window_out: Vec::new(),
            window_flags: Vec::new(),
            window,
            injected: vec![BTreeMap::new(); n],
            stats: NetworkStats {
                populations: vec![PopulationStats::default(); n],
                ..NetworkStats::default()
            },
        })
    }
}

/// Adds `bytes` of delay ring for population `name` to `total`, refusing a
/// total above [`MAX_RING_BYTES`] before it is allocated (an allocation
/// that fails would abort the process).
fn reserve_ring(total: &mut usize, bytes: usize, name: &str) -> Result<()> {
    *total = total.saturating_add(bytes);
    if *total > MAX_RING_BYTES {
        return Err(Error::param(
            "delays",
            format!(
                "the delay rings need more than {MAX_RING_BYTES} bytes (reached at population \
                 `{name}`: slots of the longest delay x channels x neurons x 8 bytes); shorten \
                 the delays or ask for delay-sorted delivery, which keeps one slot"
            ),
        ));
    }
    Ok(())
}

impl NetworkBuilder {
    /// The schedule of a windowed run, when this network may have one: the
    /// clock mode, windows enabled, no delay-sorted delivery asked for, no
    /// projection on the delay-1 shortcut (it acts within the step), no
    /// cycle, and at most [`WINDOW_MAX_EXTRA_BYTES`] more ring memory; with
    /// the bytes of that budget left for tiled synapses.
    fn window_plan(&self, mode: Mode, longest: u64) -> Option<(WindowPlan, usize)> {
        if mode != Mode::Clock || !self.windowed || self.delivery == Delivery::Sorted {
            return None;
        }
        let direct = self.projections.iter().any(|p| {
            let target = &self.pops[p.post];
            self.direct_delivery
                && self.noise[p.pre].jitter_ms == 0.0
                && p.all_delays_one()
                && !target.per_event()
                && target.additive_column(p.channel).is_some()
        });
        // Accumulated targets hold `longest` more slots of channels x neurons.
        let extra: usize = self
            .pops
            .iter()
            .filter(|p| !p.per_event())
            .map(|p| longest as usize * p.channels().len() * p.len() * 8)
            .sum();
        if direct || extra > WINDOW_MAX_EXTRA_BYTES {
            return None;
        }
        // Only populations with outgoing projections keep a window's spikes.
        let senders = (0..self.pops.len())
            .filter(|&k| self.projections.iter().any(|p| p.pre == k))
            .map(|k| self.pops[k].len())
            .sum();
        WindowPlan::new(self.pops.len(), &self.projections, longest + 1, senders)
            .map(|plan| (plan, WINDOW_MAX_EXTRA_BYTES - extra))
    }
}

fn var_index(p: &dyn PopMeta, var: &str) -> Result<usize> {
    p.vars().iter().position(|v| *v == var).ok_or_else(|| {
        Error::param(
            "var",
            format!(
                "`{var}` is not a state variable of {} (its variables: {:?})",
                p.model_name(),
                p.vars()
            ),
        )
    })
}

fn check_values(p: &dyn PopMeta, first: usize, values: &[f64]) -> Result<()> {
    if first
        .checked_add(values.len())
        .is_none_or(|end| end > p.len())
    {
        return Err(Error::Shape(format!(
            "{} values from neuron {first} for population `{}` of {}",
            values.len(),
            p.name(),
            p.len()
        )));
    }
    let bad = values.iter().filter(|v| !v.is_finite()).count();
    if bad > 0 {
        return Err(Error::NonFinite {
            name: "values",
            count: bad,
        });
    }
    Ok(())
}

fn set_column(p: &mut dyn PopulationDyn, var: &str, values: &[f64]) -> Result<()> {
    let k = var_index(p.as_meta(), var)?;
    if values.len() != p.len() {
        return Err(Error::Shape(format!(
            "{} values for population `{}` of {}",
            values.len(),
            p.name(),
            p.len()
        )));
    }
    check_values(p.as_meta(), 0, values)?;
    p.column_mut(k).copy_from_slice(values);
    Ok(())
}

/// A built network, stepped by [`Network::run`]; see [`crate::snn`] for the
/// order of operations within a step.
pub struct Network {
    dt_ms: f64,
    step: u64,
    slots: usize,
    threads: usize,
    parallel_min_neurons: usize,
    direct_delivery: bool,
    team: Option<Team>,
    /// The process that started `team` (see [`Network::own_team`]).
    team_pid: u32,
    mode: Mode,
    /// Populations of the clock mode (empty in the event mode).
    clock: Vec<Box<dyn PopulationDyn>>,
    /// Populations of the event mode (empty in the clock mode).
    event: Vec<Box<dyn EventPopDyn>>,
    sched: Scheduler,
    /// Event mode: ring slots that hold inputs of some population.
    slot_busy: Vec<bool>,
    due: Vec<(u32, u32)>,
    projections: Vec<Projection>,
    /// Per projection: its delay-sorted rows when its target uses
    /// delay-sorted delivery.
    sorted_rows: Vec<Option<SortedRows>>,
    /// Per population (clock mode): its pending spikes when it uses
    /// delay-sorted delivery (its ring is then one row).
    sorted_queues: Vec<Option<SortedQueue>>,
    /// Per clock population: no projection targets it, so its ring has
    /// one (always empty) slot.
    inputless: Vec<bool>,
    outgoing: Vec<Vec<usize>>,
    noise: Vec<Noise>,
    noise_rngs: Vec<Rng>,
    spike_recs: Vec<SpikeRecorder>,
    max_recorded_spikes: usize,
    state_recs: Vec<StateRecorder>,
    spikes: Vec<Vec<(u32, f64)>>,
    jittered: Vec<(u32, f64, i32)>,
    /// The schedule of windowed runs (clock mode, feed-forward networks).
    window: Option<WindowPlan>,
    /// Windowed runs: per population, its emitted spikes of the window.
    window_spikes: Vec<WindowSpikes>,
    /// Windowed runs: one target's inputs of the window, in emission order.
    window_items: Vec<window::Item>,
    /// Windowed runs: one block-major population's spikes, per step.
    window_out: Vec<Vec<(u32, f64)>>,
    /// Windowed runs: per step of the window, whether its slot has inputs.
    window_flags: Vec<bool>,
    /// Host-injected spikes per population, by step.
    injected: Vec<BTreeMap<u64, Vec<(u32, f64)>>>,
    stats: NetworkStats,
}

impl Network {
    /// The time step (ms).
    pub fn dt_ms(&self) -> f64 {
        self.dt_ms
    }

    /// The integration mode in use ([`Mode::Clock`] or [`Mode::Event`]).
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Steps run so far (the index of the next step).
    pub fn current_step(&self) -> u64 {
        self.step
    }

    /// Slots of the delay rings: longest delay (plus jitter) + 1, or twice
    /// the longest + 1 in a windowed run.
    pub fn ring_slots(&self) -> usize {
        self.slots
    }

    /// Steps per window of a windowed run ([`crate::snn::window`]); 1 when
    /// the network runs step by step.
    pub fn window_steps(&self) -> u64 {
        self.window.as_ref().map_or(1, |w| w.steps)
    }

    /// Steps per sub-window of a windowed run (the longest delay plus
    /// jitter, + 1); 1 when the network runs step by step.
    pub fn window_sub_steps(&self) -> u64 {
        self.window.as_ref().map_or(1, |w| w.sub_steps)
    }

    /// Threads of the team (the event mode runs on one thread).
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Synaptic events delivered so far (one per spike per outgoing synapse).
    pub fn synaptic_events(&self) -> u64 {
        self.stats.events()
    }

    /// Activity counted since the network was built or
    /// [`reset_stats`](Network::reset_stats) was called.
    pub fn stats(&self) -> &NetworkStats {
        &self.stats
    }

    /// Sets every counter of [`stats`](Network::stats) to 0.
    pub fn reset_stats(&mut self) {
        let n = self.stats.populations.len();
        self.stats = NetworkStats {
            populations: vec![PopulationStats::default(); n],
            ..NetworkStats::default()
        };
    }

    /// Number of synapses of every projection.
    pub fn synapse_count(&self) -> usize {
        self.projections.iter().map(|p| p.synapse_count()).sum()
    }

    /// Number of projections.
    pub fn projection_count(&self) -> usize {
        self.projections.len()
    }

    /// Projection `proj` with every synapse, in delivery order within each
    /// source (for export; the engine does not use it).
    ///
    /// # Errors
    /// [`Error::IndexOutOfRange`] for an unknown projection;
    /// [`Error::InvalidParameter`] above [`MAX_LISTED_SYNAPSES`](super::MAX_LISTED_SYNAPSES) synapses
    /// (18 bytes each in the lists; a dense projection stores none) or
    /// when the lists do not fit in memory.
    pub fn projection(&self, proj: ProjId) -> Result<ProjectionInfo> {
        let p = self.projections.get(proj.0).ok_or_else(|| {
            Error::IndexOutOfRange(format!(
                "projection {} (the network has {})",
                proj.0,
                self.projections.len()
            ))
        })?;
        let channel = self.meta(PopId(p.post))?.channels()[p.channel];
        let (pre_idx, post_idx, weights, delay_steps) = p.synapses()?;
        Ok(ProjectionInfo {
            pre: PopId(p.pre),
            post: PopId(p.post),
            channel,
            pre_idx,
            post_idx,
            weights,
            delay_steps,
        })
    }

    /// Bytes held by states, rings, schedules and synapses.
    pub fn memory_bytes(&self) -> usize {
        self.clock.iter().map(|p| p.memory_bytes()).sum::<usize>()
            + self.event.iter().map(|p| p.memory_bytes()).sum::<usize>()
            + self.sched.memory_bytes()
            + self
                .projections
                .iter()
                .map(|p| p.memory_bytes())
                .sum::<usize>()
            + self
                .sorted_rows
                .iter()
                .flatten()
                .map(|r| r.memory_bytes())
                .sum::<usize>()
            + self
                .sorted_queues
                .iter()
                .flatten()
                .map(|q| q.memory_bytes())
                .sum::<usize>()
            + self
                .window_spikes
                .iter()
                .map(|w| w.memory_bytes())
                .sum::<usize>()
            + self.window.as_ref().map_or(0, |w| {
                w.tiles
                    .iter()
                    .flatten()
                    .map(|t| t.memory_bytes())
                    .sum::<usize>()
            })
    }

    /// Number of populations.
    pub fn population_count(&self) -> usize {
        self.spikes.len()
    }

    /// A summary of population `pop`.
    pub fn population(&self, pop: PopId) -> Result<PopulationInfo> {
        let p = self.meta(pop)?;
        Ok(PopulationInfo {
            name: p.name().to_string(),
            len: p.len(),
            model: p.model_name(),
            state_vars: p.vars(),
            channels: p.channels(),
        })
    }

    /// The population called `name`.
    pub fn population_id(&self, name: &str) -> Option<PopId> {
        (0..self.population_count())
            .find(|&k| self.meta(PopId(k)).is_ok_and(|p| p.name() == name))
            .map(PopId)
    }

    fn meta(&self, pop: PopId) -> Result<&dyn PopMeta> {
        let found = match self.mode {
            Mode::Event => self.event.get(pop.0).map(|p| p.as_meta()),
            _ => self.clock.get(pop.0).map(|p| p.as_meta()),
        };
        found.ok_or_else(|| {
            Error::IndexOutOfRange(format!(
                "population {} (the network has {})",
                pop.0,
                self.population_count()
            ))
        })
    }

    /// Current values of state variable `var` of every neuron of `pop`
    /// (at the start of step [`current_step`](Network::current_step)).
    pub fn state(&self, pop: PopId, var: &str) -> Result<Vec<f64>> {
        let k = var_index(self.meta(pop)?, var)?;
        Ok(match self.mode {
            Mode::Event => {
                let p = &self.event[pop.0];
                (0..p.len()).map(|i| p.read_at(i, k, self.step)).collect()
            }
            _ => self.clock[pop.0].column(k).to_vec(),
        })
    }

    /// Overwrites state variable `var` of every neuron of `pop`.
    pub fn set_state(&mut self, pop: PopId, var: &str, values: &[f64]) -> Result<()> {
        self.set_state_range(pop, var, 0, values)
    }

    /// Overwrites state variable `var` of neurons `first .. first +
    /// values.len()` of `pop` (the rest keep theirs), as of the start of
    /// step [`current_step`](Network::current_step).
    pub fn set_state_range(
        &mut self,
        pop: PopId,
        var: &str,
        first: usize,
        values: &[f64],
    ) -> Result<()> {
        let meta = self.meta(pop)?;
        let k = var_index(meta, var)?;
        check_values(meta, first, values)?;
        match self.mode {
            Mode::Event => {
                self.sched.set_now(self.step);
                self.event[pop.0].write_range(
                    k,
                    first,
                    values,
                    self.step,
                    &mut self.sched,
                    pop.0 as u32,
                );
            }
            _ => {
                self.clock[pop.0].column_mut(k)[first..first + values.len()]
                    .copy_from_slice(values);
            }
        }
        Ok(())
    }

    /// Schedules host spikes `(neuron, step, payload)` of population `pop`:
    /// at that step the population emits them (after its own spikes, in
    /// the order given), through its noise and projections like any other
    /// spike. Meant for [`spikemap_neurons::SpikeInput`] populations.
    ///
    /// # Errors
    /// [`Error::IndexOutOfRange`] for an unknown population or neuron,
    /// [`Error::InvalidParameter`] for a step before
    /// [`current_step`](Network::current_step), [`Error::NonFinite`] for a
    /// non-finite payload; nothing is scheduled then.
    pub fn inject(&mut self, pop: PopId, spikes: &[(u32, u64, f64)]) -> Result<()> {
        let n = self.meta(pop)?.len();
        if let Some(&(i, _, _)) = spikes.iter().find(|s| s.0 as usize >= n) {
            return Err(Error::IndexOutOfRange(format!(
                "neuron {i} in a population of {n}"
            )));
        }
        if let Some(&(_, s, _)) = spikes.iter().find(|s| s.1 < self.step) {
            return Err(Error::param(
                "step",
                format!("step {s} has already run (the next step is {})", self.step),
            ));
        }
        let bad = spikes.iter().filter(|s| !s.2.is_finite()).count();
        if bad > 0 {
            return Err(Error::NonFinite {
                name: "payloads",
                count: bad,
            });
        }
        for &(i, s, payload) in spikes {
            self.injected[pop.0]
                .entry(s)
                .or_default()
                .push((i, payload));
        }
        Ok(())
    }

    /// What spike recorder `rec` holds.
    ///
    /// # Panics
    /// For a recorder of another network (`try_spikes` returns an error).
    pub fn spikes(&self, rec: SpikeRecId) -> &SpikeRecord {
        &self.spike_recs[rec.0].record
    }

    /// Spike record `rec`, or an error for an unknown handle.
    pub fn try_spikes(&self, rec: SpikeRecId) -> Result<&SpikeRecord> {
        self.spike_recs
            .get(rec.0)
            .map(|r| &r.record)
            .ok_or_else(|| Error::IndexOutOfRange(format!("spike recorder {}", rec.0)))
    }

    /// What state recorder `rec` holds.
    ///
    /// # Panics
    /// For a recorder of another network (`try_state_trace` returns an
    /// error).
    pub fn state_trace(&self, rec: StateRecId) -> &StateRecord {
        &self.state_recs[rec.0].record
    }

    /// State record `rec`, or an error for an unknown handle.
    pub fn try_state_trace(&self, rec: StateRecId) -> Result<&StateRecord> {
        self.state_recs
            .get(rec.0)
            .map(|r| &r.record)
            .ok_or_else(|| Error::IndexOutOfRange(format!("state recorder {}", rec.0)))
    }

    /// Adds a recorder of every spike of `pop` from the current step on
    /// (the builder's [`NetworkBuilder::record_spikes`] for a built network).
    pub fn record_spikes(&mut self, pop: PopId) -> Result<SpikeRecId> {
        self.meta(pop)?;
        self.spike_recs.push(SpikeRecorder {
            pop: pop.0,
            record: SpikeRecord::default(),
        });
        Ok(SpikeRecId(self.spike_recs.len() - 1))
    }

    /// The population spike recorder `rec` records.
    pub fn recorded_population(&self, rec: SpikeRecId) -> Result<PopId> {
        self.spike_recs
            .get(rec.0)
            .map(|r| PopId(r.pop))
            .ok_or_else(|| Error::IndexOutOfRange(format!("spike recorder {}", rec.0)))
    }

    /// States of the populations' transmission-noise streams (one per
    /// population, in order): with the neurons' state, what a saved network
    /// needs to go on drawing the same drop-outs and jitters.
    pub fn noise_rng_states(&self) -> Vec<[u64; 4]> {
        self.noise_rngs.iter().map(Rng::state).collect()
    }

    /// Restores states from [`noise_rng_states`](Network::noise_rng_states).
    ///
    /// # Errors
    /// [`Error::Shape`] for another number of states than populations,
    /// [`Error::InvalidParameter`] for the all-zero state (no stream's);
    /// nothing is changed then.
    pub fn set_noise_rng_states(&mut self, states: &[[u64; 4]]) -> Result<()> {
        if states.len() != self.noise_rngs.len() {
            return Err(Error::Shape(format!(
                "{} noise stream states for {} populations",
                states.len(),
                self.noise_rngs.len()
            )));
        }
        let rngs = states
            .iter()
            .map(|&s| Rng::from_state(s))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| Error::param("noise_rng_states", "the all-zero state is no stream's"))?;
        self.noise_rngs = rngs;
        Ok(())
    }

    /// Empties every recorder (the network state is kept).
    pub fn clear_records(&mut self) {
        for r in &mut self.spike_recs {
            r.record = SpikeRecord::default();
        }
        for r in &mut self.state_recs {
            r.record.steps.clear();
            r.record.values.clear();
        }
    }

    /// Empties spike recorder `rec` (the others keep their spikes).
    pub fn clear_spikes(&mut self, rec: SpikeRecId) -> Result<()> {
        let r = self
            .spike_recs
            .get_mut(rec.0)
            .ok_or_else(|| Error::IndexOutOfRange(format!("spike recorder {}", rec.0)))?;
        r.record = SpikeRecord::default();
        Ok(())
    }

    /// The values the state recorders will hold after `steps` more steps
    /// (one per sampled neuron every `every_steps` steps): known before a
    /// run, so a caller can refuse one that would not fit (the Python
    /// binding refuses more than [`MAX_RECORDED_STATE_VALUES`]).
    pub fn state_values_after(&self, steps: u64) -> u128 {
        let next = self.step;
        self.state_recs
            .iter()
            .map(|r| {
                // Samples at the steps `m` in `[next, next + steps)` with
                // `m % every == 0`.
                let (e, end) = (r.every as u128, next as u128 + steps as u128);
                let samples = end.div_ceil(e) - (next as u128).div_ceil(e);
                r.record.values.len() as u128 + samples * r.record.neurons.len() as u128
            })
            .sum()
    }

    /// Spikes the spike recorders did not keep because they held
    /// [`NetworkBuilder::max_recorded_spikes`] spikes (0 normally): the
    /// sum of the records' [`SpikeRecord::dropped`].
    pub fn dropped_spikes(&self) -> u64 {
        self.spike_recs.iter().map(|r| r.record.dropped).sum()
    }

    /// Runs for `duration_ms`, rounded to the nearest whole step.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a negative or non-finite duration or
    /// one of more than [`MAX_RUN_STEPS`] steps (nothing is run), and as
    /// [`run`](Network::run) when the spike recorders fill up.
    pub fn run_ms(&mut self, duration_ms: f64) -> Result<()> {
        let steps = self.steps_for_ms(duration_ms)?;
        self.run(steps)
    }

    /// The whole number of steps in `duration_ms` (checked as by
    /// [`run_ms`](Network::run_ms)).
    pub fn steps_for_ms(&self, duration_ms: f64) -> Result<u64> {
        crate::error::require_non_negative("duration_ms", duration_ms)?;
        let steps = (duration_ms / self.dt_ms).round();
        if steps > MAX_RUN_STEPS as f64 {
            return Err(Error::param(
                "duration_ms",
                format!(
                    "{duration_ms} ms is {steps:e} steps of {} ms; at most {MAX_RUN_STEPS} per call",
                    self.dt_ms
                ),
            ));
        }
        Ok(steps as u64)
    }

    /// Runs `steps` steps.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`max_recorded_spikes`) when the spike
    /// recorders filled up during the run, so that no spike is lost without
    /// a word: the run still goes to its end (the network is `steps` steps
    /// on), the spikes past the cap are not recorded and are counted in
    /// [`dropped_spikes`](Network::dropped_spikes); read the records, then
    /// [`clear_records`](Network::clear_records) to record again.
    pub fn run(&mut self, steps: u64) -> Result<()> {
        self.own_team();
        let dropped_before = self.dropped_spikes();
        let end = self.step.saturating_add(steps);
        self.stats.steps += end - self.step;
        match self.mode {
            Mode::Event => self.run_event(end),
            _ if self.window.is_some() => self.run_windowed(end),
            _ => {
                while self.step < end {
                    self.step_clock();
                }
            }
        }
        match self.dropped_spikes() - dropped_before {
            0 => Ok(()),
            dropped => Err(Error::param(
                "max_recorded_spikes",
                format!(
                    "the spike recorders are full ({} spikes held): {dropped} spikes of this run \
                     were not recorded; read the records, then clear_records() to record again",
                    self.max_recorded_spikes
                ),
            )),
        }
    }

    /// Gives a network copied into a forked child a team of its own: the
    /// child has none of its parent's helper threads, and a section handed
    /// to them would wait for ever. The parent's team is left untouched
    /// (not dropped: joining threads that do not exist here would hang),
    /// and a team that can not be started leaves the child on one thread
    /// (the results do not depend on it).
    fn own_team(&mut self) {
        if self.team.is_none() {
            return;
        }
        let pid = std::process::id();
        if self.team_pid != pid {
            let team = Team::new(self.threads).ok();
            std::mem::forget(std::mem::replace(&mut self.team, team));
            self.team_pid = pid;
        }
    }

    fn step_clock(&mut self) {
        let n = self.step;
        // 1-3. Deliver what is due now, update, threshold, reset.
        for k in 0..self.clock.len() {
            self.update_population(k, n);
        }
        self.stats.active_steps += 1;
        self.after_update(n);
        // 5. Emit into the targets' rings (noise first).
        for pre in 0..self.clock.len() {
            if !self.apply_noise(pre) {
                continue;
            }
            let noise = self.noise[pre];
            for &k in &self.outgoing[pre] {
                let proj = &self.projections[k];
                let target = &mut self.clock[proj.post];
                self.stats.populations[proj.post].events += emitted_events(proj, &self.jittered);
                if target.per_event() {
                    proj.emit_events(&self.jittered, n, target.event_ring(), None, false, None);
                    continue;
                }
                // Delay-1 synapses into an additive target (no jitter):
                // add into the state now, as delivery at step n + 1 would.
                if self.direct_delivery && noise.jitter_ms == 0.0 && proj.all_delays_one() {
                    if let Some(col) = target.additive_column(proj.channel) {
                        proj.emit_direct(&self.jittered, target.column_mut(col));
                        continue;
                    }
                }
                if let Some(queue) = &mut self.sorted_queues[proj.post] {
                    let rows = self.sorted_rows[k].as_ref().expect("built with the queue");
                    queue.push(n, rows, &self.jittered);
                    continue;
                }
                let channels = target.channels().len();
                let n_post = target.len();
                let (ring, dirty) = target.acc_ring();
                proj.mark_slots(&self.jittered, n, dirty);
                match (&self.team, &proj.layout) {
                    (Some(team), Layout::Dense)
                        if self.jittered.len() * n_post >= PARALLEL_MIN_SYNAPSE_OPS
                            && n_post >= 2 * self.threads =>
                    {
                        emit_dense_parallel(
                            proj,
                            &self.jittered,
                            n,
                            ring,
                            (self.slots, channels),
                            n_post,
                            team,
                        );
                    }
                    _ => proj.emit_accumulate(&self.jittered, n, ring, self.slots, channels),
                }
            }
        }
        self.step += 1;
    }

    /// Steps 1-3 of step `n` for clock-mode population `k`: delivery of
    /// what is due, update, threshold, reset; its spikes go to
    /// `self.spikes[k]`.
    fn update_population(&mut self, k: usize, n: u64) {
        let ctx = StepCtx {
            step: n,
            dt_ms: self.dt_ms,
        };
        let p = &mut self.clock[k];
        let spikes = &mut self.spikes[k];
        spikes.clear();
        let team = self
            .team
            .as_ref()
            .filter(|_| p.len() >= self.parallel_min_neurons);
        let mut slot = (n % self.slots as u64) as usize;
        if let Some(queue) = &mut self.sorted_queues[k] {
            let (row, dirty) = p.acc_ring();
            dirty[0] |= queue.deliver(n, row);
            slot = 0;
        } else if self.inputless[k] {
            slot = 0;
        }
        p.step(&ctx, slot, team, spikes);
        self.stats.populations[k].updates += p.len() as u64;
    }

    /// Host spikes, spike counts and recorders after the update of step `n`.
    fn after_update(&mut self, n: u64) {
        for k in 0..self.spikes.len() {
            self.after_update_population(k, n);
        }
    }

    /// [`after_update`](Self::after_update) for population `k` alone.
    fn after_update_population(&mut self, k: usize, n: u64) {
        let inj = &mut self.injected[k];
        if inj.first_key_value().is_some_and(|(&s, _)| s == n) {
            let (_, list) = inj.pop_first().expect("checked");
            self.spikes[k].extend(list);
        }
        self.stats.populations[k].spikes += self.spikes[k].len() as u64;
        // 4. Record, within the cap on the spikes held (counted only for a
        // population that has a recorder: this runs every step).
        let recorded = self.spike_recs.iter().any(|r| r.pop == k);
        let mut held: usize = if recorded {
            self.spike_recs.iter().map(|r| r.record.len()).sum()
        } else {
            0
        };
        for r in self.spike_recs.iter_mut().filter(|r| r.pop == k) {
            let spikes = &self.spikes[r.pop];
            if held + spikes.len() > self.max_recorded_spikes {
                r.record.dropped += spikes.len() as u64;
                continue;
            }
            held += spikes.len();
            for &(i, payload) in spikes {
                r.record.ids.push(i);
                r.record.steps.push(n);
                r.record.payloads.push(payload);
            }
        }
        for r in self.state_recs.iter_mut().filter(|r| r.pop == k) {
            if n % r.every == 0 {
                r.record.steps.push(n);
                match self.mode {
                    Mode::Event => {
                        let p = &self.event[r.pop];
                        r.record.values.extend(
                            r.record
                                .neurons
                                .iter()
                                .map(|&i| p.read_at(i as usize, r.var, n + 1)),
                        );
                    }
                    _ => {
                        let col = self.clock[r.pop].column(r.var);
                        r.record
                            .values
                            .extend(r.record.neurons.iter().map(|&i| col[i as usize]));
                    }
                }
            }
        }
    }

    /// The windowed run's loop ([`crate::snn::window`]): per window,
    /// population after population in topological order, each first
    /// receiving its sources' spikes of the window, then stepping through
    /// it.
    fn run_windowed(&mut self, end: u64) {
        let plan = self.window.take().expect("a windowed network");
        while self.step < end {
            let (t0, t1) = (self.step, end.min(self.step + plan.steps));
            self.window_spikes.iter_mut().for_each(WindowSpikes::clear);
            for &k in &plan.order {
                let mut items = std::mem::take(&mut self.window_items);
                let incoming = &plan.incoming[k];
                window::merge(incoming, &self.projections, &self.window_spikes, &mut items);
                self.count_window_inputs(k, &items);
                if plan.blocks[k].0 > 0 {
                    self.run_blocks(k, &items, &plan, t0..t1);
                } else {
                    for sub in window::sub_windows(t0..t1, plan.sub_steps) {
                        self.deliver_window(k, window::emitted_in(&items, sub.clone()));
                        for n in sub {
                            self.update_population(k, n);
                            self.finish_window_step(k, n);
                        }
                    }
                }
                self.window_items = items;
            }
            self.stats.active_steps += t1 - t0;
            self.step = t1;
        }
        self.window = Some(plan);
    }

    /// Steps 4-6 of step `n` for population `k` in a windowed run (its
    /// spikes in `self.spikes[k]`): host spikes, counts and recorders, then
    /// its noise, the emitted spikes kept for its targets.
    fn finish_window_step(&mut self, k: usize, n: u64) {
        self.after_update_population(k, n);
        if self.apply_noise(k) {
            self.window_spikes[k].push(n, &self.jittered);
        }
    }

    /// Counts the synaptic events of a window's inputs into population `k`.
    fn count_window_inputs(&mut self, k: usize, items: &[window::Item]) {
        for (_, q, range) in items {
            let proj = &self.projections[*q];
            let spikes = self.window_spikes[proj.pre].get(range.clone());
            self.stats.populations[k].events += emitted_events(proj, spikes);
        }
    }

    /// Population `k` (block-major ring, `block` neurons a block) through
    /// the window `steps`: each block receives its inputs and steps through
    /// the window, `sub_steps` steps at a time
    /// ([`PopulationDyn::run_window_blocks`]); then the spikes of each step
    /// are counted, recorded and passed through the noise, step by step.
    fn run_blocks(
        &mut self,
        k: usize,
        items: &[window::Item],
        plan: &WindowPlan,
        steps: Range<u64>,
    ) {
        let ((block, lanes), sub_steps) = (plan.blocks[k], plan.sub_steps);
        let target = &mut self.clock[k];
        let visits: usize = items.iter().map(|it| it.2.len()).sum::<usize>() * target.len();
        let (n, w) = (target.len(), (steps.end - steps.start) as usize);
        // Which steps find inputs in their slot: the slot flags as the
        // step-by-step run would set and clear them, the same for every
        // block (a sub-window's inputs are all marked before its steps;
        // none of them can land in a slot that one of those steps consumes
        // before its own arrival, see `crate::snn::window`).
        let mut accumulate = std::mem::take(&mut self.window_flags);
        accumulate.clear();
        {
            let slots = self.slots as u64;
            let dirty = target.acc_ring().1;
            for sub in window::sub_windows(steps.clone(), sub_steps) {
                for (step, q, range) in window::emitted_in(items, sub.clone()) {
                    let proj = &self.projections[*q];
                    proj.mark_slots(
                        self.window_spikes[proj.pre].get(range.clone()),
                        *step,
                        dirty,
                    );
                }
                for n in sub {
                    let slot = (n % slots) as usize;
                    accumulate.push(dirty[slot]);
                    dirty[slot] = false;
                }
            }
        }
        let geometry = (self.slots, lanes);
        let synapses = (&self.projections[..], &plan.tiles[..]);
        let buffers = &self.window_spikes;
        let emit = |(lo, hi): (usize, usize), cells: &mut [f64], sub: Range<u64>, first: bool| {
            let b = (lo / block, hi - lo);
            if first {
                window::prefetch_block(&plan.incoming[k], synapses.1, b.0);
            }
            let items = window::emitted_in(items, sub);
            window::emit_block(items, synapses, buffers, b, cells, geometry);
        };
        let team = self
            .team
            .as_ref()
            .filter(|_| n >= 2 * block && visits + n * w >= PARALLEL_MIN_SYNAPSE_OPS);
        let mut per_step = std::mem::take(&mut self.window_out);
        per_step.iter_mut().for_each(Vec::clear);
        per_step.resize_with(w, Vec::new);
        target.run_window_blocks(
            (steps.clone(), sub_steps),
            (self.dt_ms, &accumulate),
            team,
            &emit,
            &mut per_step[..w],
        );
        self.window_flags = accumulate;
        self.stats.populations[k].updates += (n * w) as u64;
        for (spikes, step) in per_step.iter_mut().zip(steps) {
            std::mem::swap(&mut self.spikes[k], spikes);
            self.finish_window_step(k, step);
        }
        self.window_out = per_step;
    }

    /// Adds a sub-window's inputs of population `k` into its ring, in
    /// emission order (step 6 of those steps, for `k`).
    fn deliver_window(&mut self, k: usize, items: &[window::Item]) {
        let target = &mut self.clock[k];
        let channels = target.channels().len();
        for (step, q, range) in items {
            let proj = &self.projections[*q];
            let spikes = self.window_spikes[proj.pre].get(range.clone());
            if target.per_event() {
                proj.emit_events(spikes, *step, target.event_ring(), None, false, None);
            } else {
                let (ring, dirty) = target.acc_ring();
                proj.mark_slots(spikes, *step, dirty);
                proj.emit_accumulate(spikes, *step, ring, self.slots, channels);
            }
        }
    }

    /// Passes population `pre`'s spikes through its noise into
    /// `self.jittered`; false when nothing is to be emitted.
    fn apply_noise(&mut self, pre: usize) -> bool {
        if self.spikes[pre].is_empty() || self.outgoing[pre].is_empty() {
            return false;
        }
        let noise = self.noise[pre];
        let rng = &mut self.noise_rngs[pre];
        self.jittered.clear();
        let mut dropped = 0;
        for &(i, payload) in &self.spikes[pre] {
            if noise.drop_prob > 0.0 && rng.bernoulli(noise.drop_prob) {
                dropped += 1;
                continue;
            }
            let shift = if noise.jitter_ms > 0.0 {
                let u = rng.uniform_range(-noise.jitter_ms, noise.jitter_ms);
                (u / self.dt_ms).round() as i32
            } else {
                0
            };
            let payload = quantize_significant(payload, noise.payload_bits);
            self.jittered.push((i, payload, shift));
        }
        self.stats.populations[pre].dropped += dropped;
        !self.jittered.is_empty()
    }

    /// The event mode's loop: from one step with work to the next.
    fn run_event(&mut self, end: u64) {
        while self.step < end {
            match self.next_active_step(end) {
                Some(n) => {
                    self.step = n;
                    self.step_event(n);
                    self.step = n + 1;
                }
                None => self.step = end,
            }
        }
        self.sched.set_now(self.step);
    }

    /// The first step in `[current, end)` with inputs due, a predicted
    /// spike, host spikes or a state sample.
    fn next_active_step(&mut self, end: u64) -> Option<u64> {
        let mut m = self.step;
        while m < end {
            self.sched.set_now(m);
            let horizon = end.min(m.saturating_add(self.sched_span()));
            let exact = self.next_exact_step(m).filter(|&s| s < horizon);
            let limit = exact.unwrap_or(horizon);
            let r = self.slots as u64;
            for s in m..limit {
                if self.slot_busy[(s % r) as usize] || self.sched.has(s) {
                    return Some(s);
                }
            }
            if exact.is_some() {
                return exact;
            }
            // A whole window without events: with none in flight either,
            // nothing happens before the next host spike, sample or far
            // prediction, so the run jumps there (an idle run of 10^12
            // steps is not walked step by step).
            if !self.slot_busy.iter().any(|&b| b) && self.sched.wheel_is_empty() {
                return self.next_exact_step(limit).filter(|&s| s < end);
            }
            m = limit;
        }
        None
    }

    /// The first step at or after `m` with host spikes, a state sample or a
    /// prediction beyond the wheel's horizon (`None`: none of these).
    fn next_exact_step(&self, m: u64) -> Option<u64> {
        let injected = self
            .injected
            .iter()
            .filter_map(|inj| inj.first_key_value().map(|(&s, _)| s));
        let sampled = self
            .state_recs
            .iter()
            .filter_map(|r| m.div_ceil(r.every).checked_mul(r.every));
        injected
            .chain(sampled)
            .chain(self.sched.overflow_min())
            .min()
    }

    /// How far ahead one scan may look: the wheel's horizon and one ring turn.
    fn sched_span(&self) -> u64 {
        self.slots as u64
    }

    fn step_event(&mut self, n: u64) {
        let slot = (n % self.slots as u64) as usize;
        self.slot_busy[slot] = false;
        self.sched.set_now(n);
        let mut due = std::mem::take(&mut self.due);
        self.sched.take(n, &mut due);
        // One call per run of entries of one population (order kept).
        for run in due.chunk_by(|a, b| a.0 == b.0) {
            self.event[run[0].0 as usize].push_due(run, n);
        }
        self.sched.give_back(n, due);
        // 1-3. Deliver, update, threshold, reset: only touched and due neurons.
        for (k, (p, spikes)) in self
            .event
            .iter_mut()
            .zip(self.spikes.iter_mut())
            .enumerate()
        {
            spikes.clear();
            self.stats.populations[k].updates +=
                p.process(n, slot, spikes, &mut self.sched, k as u32);
        }
        self.stats.active_steps += 1;
        self.after_update(n);
        // 5. Emit into the targets' input lists (noise first).
        let r = self.slots as u64;
        for pre in 0..self.event.len() {
            if !self.apply_noise(pre) {
                continue;
            }
            let noise = self.noise[pre];
            for &k in &self.outgoing[pre] {
                let proj = &self.projections[k];
                let target = &mut self.event[proj.post];
                self.stats.populations[proj.post].events += emitted_events(proj, &self.jittered);
                let next = ((n + 1) % r) as usize;
                let one_step = noise.jitter_ms == 0.0 && proj.all_delays_one();
                if one_step
                    && !target.per_event()
                    && target.additive_column(proj.channel).is_none()
                    && target.slot_is_empty(next)
                {
                    // Nothing waits for step n + 1 yet: sum straight into
                    // the targets (the same additions in the same order).
                    target.accumulate_for(proj, &self.jittered, n + 1);
                    self.slot_busy[next] = true;
                    continue;
                }
                let direct = self.direct_delivery
                    && one_step
                    && !target.per_event()
                    && target.additive_column(proj.channel).is_some();
                let (slots, spare) = target.slots_mut();
                proj.emit_events(
                    &self.jittered,
                    n,
                    slots,
                    Some(spare),
                    direct,
                    Some(&mut self.slot_busy),
                );
            }
        }
    }
}

/// Synaptic events the spikes make through `proj`.
fn emitted_events(proj: &Projection, spikes: &[(u32, f64, i32)]) -> u64 {
    spikes
        .iter()
        .map(|s| proj.row_len(s.0 as usize) as u64)
        .sum()
}

/// Splits the targets of a dense projection over the team: thread `t` owns
/// targets `[t w, (t + 1) w)` in every ring row, so no two threads touch
/// the same value and each value receives its additions in spike order.
fn emit_dense_parallel(
    proj: &Projection,
    spikes: &[(u32, f64, i32)],
    step: u64,
    ring: &mut [f64],
    (slots, channels): (usize, usize),
    n_post: usize,
    team: &Team,
) {
    let parts = team.threads();
    let width = n_post.div_ceil(parts);
    let mut per_part: Vec<Vec<&mut [f64]>> = (0..parts)
        .map(|_| Vec::with_capacity(slots * channels))
        .collect();
    for row in ring.chunks_mut(n_post) {
        for (t, piece) in row.chunks_mut(width).enumerate() {
            per_part[t].push(piece);
        }
    }
    team.for_each_mut(&mut per_part, |t, rows| {
        if !rows.is_empty() {
            proj.emit_dense_range(spikes, step, rows, t * width, slots, channels);
        }
    });
}
