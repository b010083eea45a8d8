//! The network builder and the run loop.

use spikemap_neurons::{NeuronModel, StepCtx};

use super::noise::Noise;
use super::population::{Population, PopulationDyn};
use super::projection::{Connectivity, Delays, Layout, Projection, Weights};
use super::recorder::{SpikeRecord, SpikeRecorder, StateRecord, StateRecorder};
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

/// Below this many synapse visits in one step a dense emission stays on one
/// thread (thread hand-off costs more than it saves).
const PARALLEL_MIN_SYNAPSE_OPS: usize = 1 << 16;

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
/// net.run(1000);
/// assert!(!net.spikes(rec).is_empty());
/// ```
pub struct NetworkBuilder {
    dt_ms: f64,
    seed: u64,
    threads: usize,
    max_delay_steps: u64,
    parallel_min_neurons: usize,
    direct_delivery: bool,
    pops: Vec<Box<dyn PopulationDyn>>,
    projections: Vec<Projection>,
    noise: Vec<Noise>,
    spike_recs: Vec<SpikeRecorder>,
    state_recs: Vec<StateRecorder>,
}

impl NetworkBuilder {
    /// A builder for a network stepped at `dt_ms` (> 0).
    pub fn new(dt_ms: f64) -> Result<Self> {
        require_positive("dt_ms", dt_ms)?;
        Ok(NetworkBuilder {
            dt_ms,
            seed: 0,
            threads: 1,
            max_delay_steps: u16::MAX as u64,
            parallel_min_neurons: 8192,
            direct_delivery: true,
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

    /// Size of the rayon pool (>= 1; default 1). Results do not depend on it.
    pub fn threads(&mut self, threads: usize) -> Result<&mut Self> {
        if threads == 0 {
            return Err(Error::param("threads", "must be >= 1"));
        }
        self.threads = threads;
        Ok(self)
    }

    /// Populations with fewer neurons than this are updated on one thread
    /// (default 8192). Results do not depend on it.
    pub fn parallel_min_neurons(&mut self, n: usize) -> &mut Self {
        self.parallel_min_neurons = n.max(1);
        self
    }

    /// Enables (default) or disables the delay-1 shortcut into additive
    /// models (see [`crate::snn`], step 6); disabled, every input goes
    /// through the ring (the plain path, for comparisons).
    pub fn direct_delivery(&mut self, on: bool) -> &mut Self {
        self.direct_delivery = on;
        self
    }

    /// Caps the delay ring: a projection with a longer delay (plus jitter)
    /// is refused. At most (and by default) 65535 steps. The ring actually
    /// allocated has `max delay used + 1` slots.
    pub fn max_delay_steps(&mut self, steps: u64) -> Result<&mut Self> {
        if steps == 0 || steps > u16::MAX as u64 {
            return Err(Error::param(
                "max_delay_steps",
                format!("must lie in 1..=65535, got {steps}"),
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
            .map(|p| p.delays.max() as u64 + self.noise[p.pre].jitter_steps as u64)
            .max()
    }

    /// Adds `n` neurons of `model` (validated and prepared for `dt_ms`).
    /// Models with per-neuron parameters (sources) must describe `n` neurons.
    pub fn add_population<M: NeuronModel>(
        &mut self,
        name: &str,
        n: usize,
        mut model: M,
    ) -> Result<PopId> {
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
        let longest = proj.delays.max() as u64 + self.noise[pre.0].jitter_steps as u64;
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
        let longest = self
            .projections
            .iter()
            .filter(|p| p.pre == pop.0)
            .map(|p| p.delays.max() as u64)
            .max()
            .unwrap_or(0)
            + noise.jitter_steps as u64;
        if longest > self.max_delay_steps {
            return Err(Error::param(
                "jitter_steps",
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
        let var = var_index(p.as_ref(), var)?;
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

    /// Allocates the delay rings and the thread pool.
    pub fn build(self) -> Result<Network> {
        let longest = self.max_delay_in_use().unwrap_or(1).max(1);
        let slots = longest as usize + 1;
        let mut pops = self.pops;
        for p in pops.iter_mut() {
            p.alloc_rings(slots);
        }
        let pool = if self.threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(self.threads)
                    .build()
                    .map_err(|e| Error::param("threads", e))?,
            )
        } else {
            None
        };
        let noise_rngs = (0..pops.len() as u64)
            .map(|i| Rng::stream(self.seed ^ 0x0015_E0F5_91CE, i))
            .collect();
        let n = pops.len();
        let mut outgoing = vec![Vec::new(); n];
        for (k, p) in self.projections.iter().enumerate() {
            outgoing[p.pre].push(k);
        }
        Ok(Network {
            dt_ms: self.dt_ms,
            step: 0,
            slots,
            threads: self.threads,
            parallel_min_neurons: self.parallel_min_neurons,
            direct_delivery: self.direct_delivery,
            pool,
            pops,
            projections: self.projections,
            outgoing,
            noise: self.noise,
            noise_rngs,
            spike_recs: self.spike_recs,
            state_recs: self.state_recs,
            spikes: vec![Vec::new(); n],
            jittered: Vec::new(),
            synaptic_events: 0,
        })
    }
}

fn var_index(p: &dyn PopulationDyn, var: &str) -> Result<usize> {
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

fn set_column(p: &mut dyn PopulationDyn, var: &str, values: &[f64]) -> Result<()> {
    let k = var_index(p, var)?;
    if values.len() != p.len() {
        return Err(Error::Shape(format!(
            "{} values for population `{}` of {}",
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
    pool: Option<rayon::ThreadPool>,
    pops: Vec<Box<dyn PopulationDyn>>,
    projections: Vec<Projection>,
    outgoing: Vec<Vec<usize>>,
    noise: Vec<Noise>,
    noise_rngs: Vec<Rng>,
    spike_recs: Vec<SpikeRecorder>,
    state_recs: Vec<StateRecorder>,
    spikes: Vec<Vec<(u32, f64)>>,
    jittered: Vec<(u32, f64, i32)>,
    synaptic_events: u64,
}

impl Network {
    /// The time step (ms).
    pub fn dt_ms(&self) -> f64 {
        self.dt_ms
    }

    /// Steps run so far (the index of the next step).
    pub fn current_step(&self) -> u64 {
        self.step
    }

    /// Slots of the delay rings (longest delay + 1).
    pub fn ring_slots(&self) -> usize {
        self.slots
    }

    /// Size of the thread pool.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Synapse visits so far (one per spike per outgoing synapse delivered).
    pub fn synaptic_events(&self) -> u64 {
        self.synaptic_events
    }

    /// Number of synapses of every projection.
    pub fn synapse_count(&self) -> usize {
        self.projections.iter().map(|p| p.synapse_count()).sum()
    }

    /// Bytes held by states, rings and synapses.
    pub fn memory_bytes(&self) -> usize {
        self.pops.iter().map(|p| p.memory_bytes()).sum::<usize>()
            + self
                .projections
                .iter()
                .map(|p| p.memory_bytes())
                .sum::<usize>()
    }

    /// Number of populations.
    pub fn population_count(&self) -> usize {
        self.pops.len()
    }

    /// A summary of population `pop`.
    pub fn population(&self, pop: PopId) -> Result<PopulationInfo> {
        let p = self.pop(pop)?;
        Ok(PopulationInfo {
            name: p.name().to_string(),
            len: p.len(),
            model: p.model_name(),
            state_vars: p.vars(),
            channels: p.channels(),
        })
    }

    fn pop(&self, pop: PopId) -> Result<&dyn PopulationDyn> {
        self.pops.get(pop.0).map(|p| p.as_ref()).ok_or_else(|| {
            Error::IndexOutOfRange(format!(
                "population {} (the network has {})",
                pop.0,
                self.pops.len()
            ))
        })
    }

    /// Current values of state variable `var` of every neuron of `pop`.
    pub fn state(&self, pop: PopId, var: &str) -> Result<&[f64]> {
        let p = self.pop(pop)?;
        let k = var_index(p, var)?;
        Ok(p.column(k))
    }

    /// Overwrites state variable `var` of every neuron of `pop`.
    pub fn set_state(&mut self, pop: PopId, var: &str, values: &[f64]) -> Result<()> {
        self.pop(pop)?;
        set_column(self.pops[pop.0].as_mut(), var, values)
    }

    /// What spike recorder `rec` holds.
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

    /// Runs for `duration_ms`, rounded to the nearest whole step.
    pub fn run_ms(&mut self, duration_ms: f64) -> Result<()> {
        crate::error::require_non_negative("duration_ms", duration_ms)?;
        self.run((duration_ms / self.dt_ms).round() as u64);
        Ok(())
    }

    /// Runs `steps` steps.
    pub fn run(&mut self, steps: u64) {
        for _ in 0..steps {
            self.step_once();
        }
    }

    fn step_once(&mut self) {
        let n = self.step;
        let slot = (n % self.slots as u64) as usize;
        let ctx = StepCtx {
            step: n,
            dt_ms: self.dt_ms,
        };
        // 1-3. Deliver what is due now, update, threshold, reset.
        for (p, spikes) in self.pops.iter_mut().zip(self.spikes.iter_mut()) {
            spikes.clear();
            let chunks = match &self.pool {
                Some(_) if p.len() >= self.parallel_min_neurons => 2 * self.threads,
                _ => 1,
            };
            p.step(&ctx, slot, self.pool.as_ref(), chunks, spikes);
        }
        // 4. Record.
        for r in &mut self.spike_recs {
            for &(i, payload) in &self.spikes[r.pop] {
                r.record.ids.push(i);
                r.record.steps.push(n);
                r.record.payloads.push(payload);
            }
        }
        for r in &mut self.state_recs {
            if n % r.every == 0 {
                let col = self.pops[r.pop].column(r.var);
                r.record.steps.push(n);
                r.record
                    .values
                    .extend(r.record.neurons.iter().map(|&i| col[i as usize]));
            }
        }
        // 5. Emit into the targets' rings (noise first).
        for pre in 0..self.pops.len() {
            if self.spikes[pre].is_empty() || self.outgoing[pre].is_empty() {
                continue;
            }
            let noise = self.noise[pre];
            let rng = &mut self.noise_rngs[pre];
            self.jittered.clear();
            for &(i, payload) in &self.spikes[pre] {
                if noise.drop_prob > 0.0 && rng.bernoulli(noise.drop_prob) {
                    continue;
                }
                let shift = if noise.jitter_steps > 0 {
                    let j = noise.jitter_steps as u64;
                    rng.below(2 * j + 1) as i32 - j as i32
                } else {
                    0
                };
                self.jittered.push((i, payload, shift));
            }
            for &k in &self.outgoing[pre] {
                let proj = &self.projections[k];
                let target = &mut self.pops[proj.post];
                let ops: usize = self
                    .jittered
                    .iter()
                    .map(|s| proj.row_len(s.0 as usize))
                    .sum();
                self.synaptic_events += ops as u64;
                if target.per_event() {
                    proj.emit_events(&self.jittered, n, target.event_ring());
                    continue;
                }
                // Delay-1 synapses into an additive target (no jitter):
                // add into the state now, as delivery at step n + 1 would.
                if self.direct_delivery && noise.jitter_steps == 0 && proj.all_delays_one() {
                    if let Some(col) = target.additive_column(proj.channel) {
                        proj.emit_direct(&self.jittered, target.column_mut(col));
                        continue;
                    }
                }
                let channels = target.channels().len();
                let n_post = target.len();
                let (ring, dirty) = target.acc_ring();
                proj.mark_slots(&self.jittered, n, dirty);
                match (&self.pool, &proj.layout) {
                    (Some(pool), Layout::Dense)
                        if ops >= PARALLEL_MIN_SYNAPSE_OPS && n_post >= 2 * self.threads =>
                    {
                        emit_dense_parallel(
                            proj,
                            &self.jittered,
                            n,
                            ring,
                            self.slots,
                            channels,
                            n_post,
                            pool,
                            self.threads,
                        );
                    }
                    _ => proj.emit_accumulate(&self.jittered, n, ring, self.slots, channels),
                }
            }
        }
        self.step += 1;
    }
}

/// Splits the targets of a dense projection over the pool: thread `t` owns
/// targets `[t w, (t + 1) w)` in every ring row, so no two threads touch
/// the same value and each value receives its additions in spike order.
#[allow(clippy::too_many_arguments)]
fn emit_dense_parallel(
    proj: &Projection,
    spikes: &[(u32, f64, i32)],
    step: u64,
    ring: &mut [f64],
    slots: usize,
    channels: usize,
    n_post: usize,
    pool: &rayon::ThreadPool,
    threads: usize,
) {
    use rayon::prelude::*;
    let parts = threads;
    let width = n_post.div_ceil(parts);
    let mut per_part: Vec<Vec<&mut [f64]>> = (0..parts)
        .map(|_| Vec::with_capacity(slots * channels))
        .collect();
    for row in ring.chunks_mut(n_post) {
        for (t, piece) in row.chunks_mut(width).enumerate() {
            per_part[t].push(piece);
        }
    }
    pool.install(|| {
        per_part.par_iter_mut().enumerate().for_each(|(t, rows)| {
            if !rows.is_empty() {
                proj.emit_dense_range(spikes, step, rows, t * width, slots, channels);
            }
        });
    });
}
