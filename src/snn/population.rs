//! Populations: neurons of one model, state as structure-of-arrays.

use spikemap_neurons::{NeuronModel, StepCtx};

use super::event::{EventPopDyn, EventPopulation};
use super::projection::Event;
use super::team::Team;
use crate::rng::Rng;

/// What the engine knows of a population in either integration mode.
pub(crate) trait PopMeta {
    fn name(&self) -> &str;
    fn len(&self) -> usize;
    fn model_name(&self) -> &'static str;
    fn channels(&self) -> &'static [&'static str];
    fn vars(&self) -> &'static [&'static str];
    fn per_event(&self) -> bool;
    /// The state column that channel `channel` adds into, for models whose
    /// input is a plain addition (see `NeuronModel::ADDITIVE_INPUT`).
    fn additive_column(&self, channel: usize) -> Option<usize>;
}

/// The engine's view of a clock-driven population, whatever its model.
pub(crate) trait PopulationDyn: PopMeta + Send + Sync {
    /// True when the model can run event-driven (and draws no random
    /// numbers per step).
    fn as_meta(&self) -> &dyn PopMeta;
    fn event_capable(&self) -> bool;
    /// True when [`Mode::Auto`](super::Mode::Auto) may run it event-driven
    /// ([`NeuronModel::AUTO_EVENT`]).
    fn auto_event(&self) -> bool;
    /// The same neurons as an event-driven population (only when
    /// [`event_capable`](PopulationDyn::event_capable)).
    fn into_event(self: Box<Self>, dt_ms: f64) -> Box<dyn EventPopDyn>;
    /// Allocates the input rings with `slots` slots.
    fn alloc_rings(&mut self, slots: usize);
    /// The accumulation ring, slot-major: `[(slot * C + c) * n + j]`, and
    /// one flag per slot that an emission into the slot must set (a clean
    /// slot is all zeros and is skipped).
    fn acc_ring(&mut self) -> (&mut [f64], &mut [bool]);
    /// The per-event ring: one list of events per slot.
    fn event_ring(&mut self) -> &mut [Vec<Event>];
    /// Windowed runs ([`super::window`]): allocates the accumulation ring
    /// block-major instead, `block` neurons a block, each block's cells
    /// contiguous, cells only for the channels some projection feeds (the
    /// `fed` ones; their lanes `u` in channel order): block `b` holds
    /// `[(slot * U + u) * block + j - b block]` for its neurons `j`. The
    /// population is then run only by
    /// [`run_window_blocks`](PopulationDyn::run_window_blocks).
    fn alloc_block_ring(&mut self, slots: usize, block: usize, fed: &[bool]);
    /// Windowed runs: steps 1-3 (delivery, update, threshold, reset) of
    /// every step of `steps`, one block of neurons after another (the
    /// blocks split over the thread team), each block `sub_steps` steps at a time:
    /// `emit((lo, hi), cells, sub, first)` adds the inputs emitted in steps
    /// `sub` (the window's first sub-window when `first`) into the cells of
    /// neurons `lo..hi`, which then step through `sub`;
    /// the block's cells stay in cache for the whole window. Step
    /// `steps.start + s` takes its slot's inputs when `accumulate[s]` (the
    /// slot flags of the step-by-step run; the caller keeps the flags).
    /// Each neuron sees the same inputs and random numbers in the same
    /// order as in [`step`](PopulationDyn::step); `per_step[s]` receives
    /// the spikes of step `steps.start + s` in index order.
    fn run_window_blocks(
        &mut self,
        steps: (std::ops::Range<u64>, u64),
        time: (f64, &[bool]),
        team: Option<&Team>,
        emit: &BlockEmit<'_>,
        per_step: &mut [Vec<(u32, f64)>],
    );
    /// Delivers slot `slot`, then updates every neuron (threshold and reset
    /// included) for step `ctx.step`, split in one contiguous chunk per
    /// thread of `team` when given; pushes spikes in index order.
    fn step(
        &mut self,
        ctx: &StepCtx,
        slot: usize,
        team: Option<&Team>,
        spikes: &mut Vec<(u32, f64)>,
    );
    fn column(&self, var: usize) -> &[f64];
    fn column_mut(&mut self, var: usize) -> &mut [f64];
    fn memory_bytes(&self) -> usize;
}

/// One parallel chunk: its slices of every state column and input channel.
type ChunkWork<'a> = (Vec<&'a mut [f64]>, Vec<&'a mut [f64]>);

/// Adds the inputs emitted in a range of steps into one block's cells (see
/// [`PopulationDyn::run_window_blocks`]).
pub(crate) type BlockEmit<'a> =
    dyn Fn((usize, usize), &mut [f64], std::ops::Range<u64>, bool) + Sync + 'a;

/// Most input channels a block-major ring serves (every model has at most
/// two).
pub(crate) const MAX_BLOCK_CHANNELS: usize = 4;

/// One thread's share of a block-major window step: its neurons' slices of
/// every state column, of the ring, of the random streams and draws.
struct BlockPart<'a> {
    cols: Vec<&'a mut [f64]>,
    acc: &'a mut [f64],
    rngs: &'a mut [Rng],
    uniforms: &'a mut [f64],
}

/// `v` cut into `parts` pieces of `width` (empty pieces when `v` is).
fn pieces<T>(v: &mut [T], width: usize, parts: usize) -> Vec<&mut [T]> {
    let mut out: Vec<&mut [T]> = v.chunks_mut(width.max(1)).collect();
    out.resize_with(parts, Default::default);
    out
}

pub(crate) struct Population<M: NeuronModel> {
    name: String,
    model: M,
    n: usize,
    cols: Vec<Vec<f64>>,
    acc: Vec<f64>,
    /// Neurons per block of a block-major ring (0: slot-major).
    block: usize,
    /// Block-major ring: per channel, whether it has cells (a lane).
    fed: Vec<bool>,
    dirty: Vec<bool>,
    events: Vec<Vec<Event>>,
    rngs: Vec<Rng>,
    uniforms: Vec<f64>,
    chunk_spikes: Vec<Vec<(u32, f64)>>,
}

impl<M: NeuronModel> Population<M> {
    /// `model` must be prepared already.
    pub(crate) fn new(name: &str, n: usize, model: M, seed: u64) -> Self {
        let states: Vec<M::State> = (0..n).map(|i| model.initial_state(i)).collect();
        let cols = (0..M::STATE_VARS.len())
            .map(|k| states.iter().map(|s| M::read(s, k)).collect())
            .collect();
        let (rngs, uniforms) = if M::USES_RANDOM {
            (
                (0..n as u64).map(|i| Rng::stream(seed, i)).collect(),
                vec![0.0; n],
            )
        } else {
            (Vec::new(), Vec::new())
        };
        Population {
            name: name.to_string(),
            model,
            n,
            cols,
            acc: Vec::new(),
            block: 0,
            fed: Vec::new(),
            dirty: Vec::new(),
            events: Vec::new(),
            rngs,
            uniforms,
            chunk_spikes: Vec::new(),
        }
    }

    fn gather(&self, j: usize) -> M::State {
        let mut s = M::State::default();
        for (k, col) in self.cols.iter().enumerate() {
            M::write(&mut s, k, col[j]);
        }
        s
    }

    fn scatter(&mut self, j: usize, s: &M::State) {
        for (k, col) in self.cols.iter_mut().enumerate() {
            col[j] = M::read(s, k);
        }
    }
}

impl<M: NeuronModel> PopMeta for Population<M> {
    fn name(&self) -> &str {
        &self.name
    }
    fn len(&self) -> usize {
        self.n
    }
    fn model_name(&self) -> &'static str {
        M::NAME
    }
    fn channels(&self) -> &'static [&'static str] {
        M::CHANNELS
    }
    fn vars(&self) -> &'static [&'static str] {
        M::STATE_VARS
    }
    fn per_event(&self) -> bool {
        M::PER_EVENT
    }
    fn additive_column(&self, channel: usize) -> Option<usize> {
        M::ADDITIVE_INPUT.get(channel).copied()
    }
}

impl<M: NeuronModel> PopulationDyn for Population<M> {
    fn as_meta(&self) -> &dyn PopMeta {
        self
    }

    fn event_capable(&self) -> bool {
        M::EVENT_DRIVEN && !M::USES_RANDOM
    }

    fn auto_event(&self) -> bool {
        self.event_capable() && M::AUTO_EVENT
    }

    fn into_event(self: Box<Self>, dt_ms: f64) -> Box<dyn EventPopDyn> {
        debug_assert!(self.event_capable());
        let states = (0..self.n).map(|j| self.gather(j)).collect();
        Box::new(EventPopulation::new(self.name, self.model, states, dt_ms))
    }

    fn alloc_rings(&mut self, slots: usize) {
        if M::CHANNELS.is_empty() {
            return;
        }
        if M::PER_EVENT {
            self.events = vec![Vec::new(); slots];
        } else {
            self.acc = vec![0.0; slots * M::CHANNELS.len() * self.n];
            advise_huge_pages(&mut self.acc);
            self.dirty = vec![false; slots];
        }
    }

    fn acc_ring(&mut self) -> (&mut [f64], &mut [bool]) {
        (&mut self.acc, &mut self.dirty)
    }

    fn event_ring(&mut self) -> &mut [Vec<Event>] {
        &mut self.events
    }

    fn alloc_block_ring(&mut self, slots: usize, block: usize, fed: &[bool]) {
        let c = M::CHANNELS.len();
        debug_assert!(!M::PER_EVENT && (1..=MAX_BLOCK_CHANNELS).contains(&c) && block > 0);
        debug_assert_eq!(fed.len(), c);
        let lanes = fed.iter().filter(|&&f| f).count();
        self.block = block;
        self.fed = fed.to_vec();
        self.acc = vec![0.0; self.n.div_ceil(block) * slots * lanes * block];
        advise_huge_pages(&mut self.acc);
        self.dirty = vec![false; slots];
    }

    fn run_window_blocks(
        &mut self,
        (steps, sub_steps): (std::ops::Range<u64>, u64),
        (dt_ms, accumulate): (f64, &[bool]),
        team: Option<&Team>,
        emit: &BlockEmit<'_>,
        per_step: &mut [Vec<(u32, f64)>],
    ) {
        let n = self.n;
        let (c, block, slots) = (M::CHANNELS.len(), self.block, self.dirty.len());
        let lanes = self.fed.iter().filter(|&&f| f).count();
        debug_assert!(block > 0 && per_step.len() as u64 == steps.end - steps.start);
        debug_assert_eq!(accumulate.len(), per_step.len());
        if n == 0 {
            return;
        }
        let region = slots * lanes * block;
        let nblocks = n.div_ceil(block);
        let threads = team.map_or(1, Team::threads);
        // Whole blocks per thread.
        let width = nblocks.div_ceil(threads.min(nblocks)) * block;
        let parts = n.div_ceil(width);
        let Population {
            model,
            cols,
            acc,
            rngs,
            uniforms,
            fed,
            ..
        } = self;
        let fed = &fed[..];
        let mut col_parts: Vec<Vec<&mut [f64]>> = (0..parts).map(|_| Vec::new()).collect();
        for col in cols.iter_mut() {
            for (w, piece) in col_parts.iter_mut().zip(col.chunks_mut(width)) {
                w.push(piece);
            }
        }
        let mut work: Vec<BlockPart<'_>> = col_parts
            .into_iter()
            .zip(acc.chunks_mut(width / block * region))
            .zip(pieces(rngs, width, parts))
            .zip(pieces(uniforms, width, parts))
            .map(|(((cols, acc), rngs), uniforms)| BlockPart {
                cols,
                acc,
                rngs,
                uniforms,
            })
            .collect();
        let model = &*model;
        let run = |t: usize, part: &mut BlockPart<'_>, out: &mut [Vec<(u32, f64)>]| {
            let first = t * width;
            // The inputs of channels no projection feeds: always zero.
            let mut zeros = vec![0.0; (c - lanes) * block];
            for (b, cells) in part.acc.chunks_mut(region).enumerate() {
                // The block's cells, asked for in order before its first,
                // random-order pass (they come from memory once a window).
                for line in cells.chunks(8) {
                    crate::simd::prefetch_read(line.as_ptr());
                }
                let lo = first + b * block;
                let (hi, off) = ((lo + block).min(n), b * block);
                let bw = hi - lo;
                let mut block_cols: Vec<&mut [f64]> = part
                    .cols
                    .iter_mut()
                    .map(|col| &mut col[off..off + bw])
                    .collect();
                let mut per_step = out.iter_mut().zip(accumulate);
                for sub in super::window::sub_windows(steps.clone(), sub_steps) {
                    emit((lo, hi), cells, sub.clone(), sub.start == steps.start);
                    for (step, (out, &accumulate)) in sub.zip(&mut per_step) {
                        let slot = (step % slots as u64) as usize;
                        if M::USES_RANDOM {
                            for (u, r) in part.uniforms[off..off + bw]
                                .iter_mut()
                                .zip(&mut part.rngs[off..off + bw])
                            {
                                *u = r.uniform();
                            }
                        }
                        let row = &mut cells[slot * lanes * block..(slot + 1) * lanes * block];
                        {
                            let mut rows = row.chunks_mut(block);
                            let mut unfed = zeros.chunks_mut(block);
                            let mut inputs: [&mut [f64]; MAX_BLOCK_CHANNELS] =
                                std::array::from_fn(|ci| {
                                    let next = match fed.get(ci) {
                                        Some(true) => rows.next(),
                                        Some(false) => unfed.next(),
                                        None => None,
                                    };
                                    match next {
                                        Some(r) if accumulate => &mut r[..bw],
                                        _ => Default::default(),
                                    }
                                });
                            let us = if M::USES_RANDOM {
                                &part.uniforms[off..off + bw]
                            } else {
                                &[][..]
                            };
                            let ctx = StepCtx { step, dt_ms };
                            let inputs = &mut inputs[..if accumulate { c } else { 0 }];
                            model.step_columns(&mut block_cols, inputs, us, lo, bw, &ctx, out);
                        }
                        if accumulate && !M::CLEARS_INPUTS {
                            row.fill(0.0);
                        }
                    }
                }
            }
        };
        match team {
            Some(team) if parts > 1 => {
                let mut outs: Vec<_> = work
                    .iter_mut()
                    .map(|part| (part, vec![Vec::<(u32, f64)>::new(); per_step.len()]))
                    .collect();
                team.for_each_mut(&mut outs, |t, (part, out)| run(t, part, out));
                let outs = outs.into_iter().map(|(_, out)| out);
                // Blocks in index order: step by step, part after part.
                for out in outs {
                    for (dst, src) in per_step.iter_mut().zip(out) {
                        dst.extend(src);
                    }
                }
            }
            _ => {
                for (t, part) in work.iter_mut().enumerate() {
                    run(t, part, per_step);
                }
            }
        }
    }

    fn step(
        &mut self,
        ctx: &StepCtx,
        slot: usize,
        team: Option<&Team>,
        spikes: &mut Vec<(u32, f64)>,
    ) {
        let n = self.n;
        if n == 0 {
            return;
        }
        // 1. Per-event delivery, in ring order (the handlers read the state).
        if M::PER_EVENT && !self.events.is_empty() {
            let events = std::mem::take(&mut self.events[slot]);
            for ev in &events {
                let j = ev.target as usize;
                let mut s = self.gather(j);
                self.model
                    .receive(&mut s, j, ev.channel as usize, ev.value, ctx);
                self.scatter(j, &s);
            }
            // Keep the allocation for the next cycle.
            let mut events = events;
            events.clear();
            self.events[slot] = events;
        }
        // 2. Random numbers from per-neuron streams (thread-count independent).
        if M::USES_RANDOM {
            for (u, r) in self.uniforms.iter_mut().zip(self.rngs.iter_mut()) {
                *u = r.uniform();
            }
        }
        // 3. Update, threshold, reset over the columns.
        let c = M::CHANNELS.len();
        let accumulate = !M::PER_EVENT && c > 0 && self.dirty[slot];
        let Population {
            model,
            cols,
            acc,
            dirty,
            uniforms,
            chunk_spikes,
            ..
        } = self;
        let mut inputs: Vec<&mut [f64]> = if accumulate {
            acc[slot * c * n..(slot + 1) * c * n]
                .chunks_mut(n)
                .collect()
        } else {
            Vec::new()
        };
        match team {
            Some(team) if team.threads() > 1 => {
                let size = n.div_ceil(team.threads());
                let nchunks = n.div_ceil(size);
                let mut work: Vec<ChunkWork<'_>> =
                    (0..nchunks).map(|_| (Vec::new(), Vec::new())).collect();
                for col in cols.iter_mut() {
                    for (w, part) in work.iter_mut().zip(col.chunks_mut(size)) {
                        w.0.push(part);
                    }
                }
                for input in inputs.iter_mut() {
                    for (w, part) in work.iter_mut().zip(input.chunks_mut(size)) {
                        w.1.push(part);
                    }
                }
                chunk_spikes.resize_with(nchunks, Vec::new);
                let model = &*model;
                let uniforms = &uniforms[..];
                let mut parts: Vec<_> = work.iter_mut().zip(chunk_spikes.iter_mut()).collect();
                team.for_each_mut(&mut parts, |ci, ((chunk_cols, chunk_inputs), out)| {
                    out.clear();
                    let first = ci * size;
                    let len = size.min(n - first);
                    let us = if M::USES_RANDOM {
                        &uniforms[first..first + len]
                    } else {
                        &[][..]
                    };
                    model.step_columns(chunk_cols, chunk_inputs, us, first, len, ctx, out);
                });
                for out in chunk_spikes.iter() {
                    spikes.extend_from_slice(out);
                }
            }
            _ => {
                let mut refs: Vec<&mut [f64]> = cols.iter_mut().map(|c| c.as_mut_slice()).collect();
                model.step_columns(&mut refs, &mut inputs, uniforms, 0, n, ctx, spikes);
            }
        }
        // 4. The slot has been consumed: clear it for step + slots.
        if accumulate {
            if !M::CLEARS_INPUTS {
                acc[slot * c * n..(slot + 1) * c * n].fill(0.0);
            }
            dirty[slot] = false;
        }
    }

    fn column(&self, var: usize) -> &[f64] {
        &self.cols[var]
    }

    fn column_mut(&mut self, var: usize) -> &mut [f64] {
        &mut self.cols[var]
    }

    fn memory_bytes(&self) -> usize {
        (self.cols.len() * self.n + self.acc.len() + self.uniforms.len()) * 8
            + self.rngs.len() * 32
            + self.events.iter().map(|e| e.capacity() * 16).sum::<usize>()
    }
}

/// Asks Linux to back a large ring with transparent huge pages: a delayed
/// dense projection writes each spike's row to random slots, so with 4 KiB
/// pages nearly every synapse visit is a TLB miss. Advice only; a no-op
/// elsewhere or when refused.
fn advise_huge_pages(buf: &mut [f64]) {
    #[cfg(target_os = "linux")]
    {
        const HUGE: usize = 2 << 20;
        let bytes = std::mem::size_of_val(buf);
        if bytes < 2 * HUGE {
            return;
        }
        let start = buf.as_mut_ptr() as usize;
        let aligned = start.div_ceil(HUGE) * HUGE;
        let end = (start + bytes) / HUGE * HUGE;
        if end > aligned {
            // SAFETY: the range lies inside `buf`, which we own; MADV_HUGEPAGE
            // changes no contents, only how the pages are backed.
            unsafe {
                libc::madvise(
                    aligned as *mut libc::c_void,
                    end - aligned,
                    libc::MADV_HUGEPAGE,
                );
            }
        }
    }
    #[cfg(not(target_os = "linux"))]
    let _ = buf;
}
