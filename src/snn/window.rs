//! Windowed runs: a feed-forward clock-mode network stepped one population
//! at a time over a window of steps.
//!
//! In a network whose projections form no cycle, nothing a population does
//! at step `n` can reach a population earlier in a topological order, and
//! every delay is at least one step. So the clock mode may run population
//! after population over a window of `W` steps instead of every population
//! at every step: a source runs its window, its spikes of the window (after
//! its noise) are kept, and each target takes them before it runs its own
//! window. A window is `K` sub-windows of `L = d_max + 1` steps (`d_max`
//! the longest delay plus jitter); a target takes one sub-window's inputs,
//! then steps through that sub-window, so its ring holds inputs due up to
//! `L - 1 + d_max` steps ahead: `L + d_max = 2 d_max + 1` slots. `K` (at
//! most 16) is bounded by the spikes a window could hold.
//!
//! A target whose inputs are all dense projections and which has no state
//! recorder steps block of neurons by block: its ring is block-major (one
//! block's cells contiguous, only for the channels a projection feeds) and
//! its projections' synapses are tiled by the same blocks
//! (`DenseTiles`), so a block's cells and synapses, a few hundred KiB,
//! stay in cache while it takes sub-window after sub-window and steps
//! through it; the blocks split over the thread team. Why: a dense projection
//! with spread delays writes each spike's row into random ring slots; step
//! by step that is a random access into the whole ring (tens of MiB) per
//! synaptic event, blocked it is an access into the cached block.
//!
//! Exactness: every target cell receives the same additions in the same
//! order as in the step-by-step run (by emission step, then source
//! population, then projection creation order, then spike order; blocks
//! only split the targets), the slot flags that say which steps find
//! inputs are replayed as the step-by-step run sets and clears them, each
//! population's noise stream is drawn in the same order (its own spikes,
//! step by step), recorders are per population, and host-injected spikes
//! are emitted after the population's own spikes of their step. The
//! results are bitwise those of the step-by-step run at any thread count
//! (tested on random networks of every model and on a dense delayed
//! workload at one and two threads). The delay-1 shortcut straight into a
//! state variable (`crate::snn`, step 6) acts within the step and so keeps
//! a network step by step, as do cycles and delay-sorted delivery.

use super::projection::{DenseTiles, Projection};
use std::ops::Range;

/// Ring bytes of one block of targets of a block-major ring (every slot
/// and fed channel): within the 512 KiB to 1 MiB per-core L2 of the machines
/// the engine is measured on, so a block's cells stay cached while a
/// window's spikes are added into them and the block steps through the
/// window.
const BLOCK_RING_BYTES: usize = 512 << 10;

/// How many items ahead a block's emission prefetches its spikes' synapse
/// rows (a few spikes each; enough to cover a memory access).
const PREFETCH_ITEMS: usize = 3;

/// Extra memory (bytes) a network may spend on windowed runs: the longer
/// rings first (beyond it the network runs step by step), then the tiled
/// copies of dense synapses (a target whose tiles would pass it steps
/// through the window without blocks).
pub const WINDOW_MAX_EXTRA_BYTES: usize = 512 << 20;

/// Most sub-windows per window.
const MAX_SUB_WINDOWS: u64 = 16;

/// Bound on the spikes a window may hold (bytes, if every neuron with an
/// outgoing projection spiked at every step): fewer sub-windows per window
/// where it would be exceeded.
const WINDOW_MAX_SPIKE_BYTES: usize = 1 << 30;

/// The schedule of a windowed run: read-only once built.
#[derive(Debug, Clone)]
pub(crate) struct WindowPlan {
    /// Steps per window (`W`, a whole number of sub-windows but at a run's end).
    pub steps: u64,
    /// Steps per sub-window (`L = d_max + 1`).
    pub sub_steps: u64,
    /// Populations in a topological order (sources first; ties by index).
    pub order: Vec<usize>,
    /// Per population: the projections into it in emission order (by
    /// source population, then creation order).
    pub incoming: Vec<Vec<usize>>,
    /// Per population: neurons per block of its block-major ring and the
    /// ring's lanes (fed channels), or `(0, 0)` when it steps through a
    /// window step by step (set by the builder).
    pub blocks: Vec<(usize, usize)>,
    /// Per projection into a block-major ring: its synapses by blocks.
    pub tiles: Vec<Option<DenseTiles>>,
}

impl WindowPlan {
    /// The plan for `n_pops` populations joined by `projections`, whose
    /// sources have `senders` neurons in all, with sub-windows of
    /// `sub_steps` steps; or
    /// `None` when a projection closes a cycle (a self-connection
    /// included).
    pub fn new(
        n_pops: usize,
        projections: &[Projection],
        sub_steps: u64,
        senders: usize,
    ) -> Option<WindowPlan> {
        let mut incoming: Vec<Vec<usize>> = vec![Vec::new(); n_pops];
        let mut indegree = vec![0usize; n_pops];
        let mut outgoing: Vec<Vec<usize>> = vec![Vec::new(); n_pops];
        for (k, p) in projections.iter().enumerate() {
            incoming[p.post].push(k);
            indegree[p.post] += 1;
            outgoing[p.pre].push(p.post);
        }
        for list in &mut incoming {
            // Stable: creation order within one source population.
            list.sort_by_key(|&k| projections[k].pre);
        }
        // Kahn's algorithm, smallest ready index first.
        let mut ready: std::collections::BTreeSet<usize> =
            (0..n_pops).filter(|&k| indegree[k] == 0).collect();
        let mut order = Vec::with_capacity(n_pops);
        while let Some(k) = ready.pop_first() {
            order.push(k);
            for &t in &outgoing[k] {
                indegree[t] -= 1;
                if indegree[t] == 0 {
                    ready.insert(t);
                }
            }
        }
        let worst = (senders.max(1) * sub_steps as usize * 16).max(1);
        let subs = ((WINDOW_MAX_SPIKE_BYTES / worst) as u64).clamp(1, MAX_SUB_WINDOWS);
        (order.len() == n_pops).then_some(WindowPlan {
            steps: subs * sub_steps,
            sub_steps,
            order,
            incoming,
            blocks: vec![(0, 0); n_pops],
            tiles: vec![None; projections.len()],
        })
    }
}

/// One population's emitted spikes (after its noise) over a window.
#[derive(Debug, Clone, Default)]
pub(crate) struct WindowSpikes {
    /// `(source, payload, shift)` of every emitted spike, by step.
    spikes: Vec<(u32, f64, i32)>,
    /// `(step, end of its spikes in spikes)` for each step with spikes.
    steps: Vec<(u64, usize)>,
}

impl WindowSpikes {
    pub fn clear(&mut self) {
        self.spikes.clear();
        self.steps.clear();
    }

    /// Appends the spikes emitted at `step` (after the earlier steps').
    pub fn push(&mut self, step: u64, spikes: &[(u32, f64, i32)]) {
        self.spikes.extend_from_slice(spikes);
        self.steps.push((step, self.spikes.len()));
    }

    pub fn get(&self, range: Range<usize>) -> &[(u32, f64, i32)] {
        &self.spikes[range]
    }

    pub fn memory_bytes(&self) -> usize {
        self.spikes.capacity() * 16 + self.steps.capacity() * 16
    }
}

/// One step's spikes through one projection: `(step, projection, range in
/// its source's WindowSpikes)`.
pub(crate) type Item = (u64, usize, Range<usize>);

/// The items of `items` (in step order) emitted in `steps`.
pub(crate) fn emitted_in(items: &[Item], steps: Range<u64>) -> &[Item] {
    let from = items.partition_point(|it| it.0 < steps.start);
    let to = items.partition_point(|it| it.0 < steps.end);
    &items[from..to]
}

/// The sub-windows of `steps`: `sub_steps` steps each, the last cut at the end.
pub(crate) fn sub_windows(steps: Range<u64>, sub_steps: u64) -> impl Iterator<Item = Range<u64>> {
    let end = steps.end;
    steps
        .step_by(sub_steps as usize)
        .map(move |a| a..end.min(a + sub_steps))
}

/// The inputs of one target over a window in emission order: by step, then
/// `incoming` order.
pub(crate) fn merge(
    incoming: &[usize],
    projections: &[Projection],
    buffers: &[WindowSpikes],
    out: &mut Vec<Item>,
) {
    out.clear();
    let mut cursor = vec![0usize; incoming.len()];
    loop {
        let next = incoming
            .iter()
            .zip(&cursor)
            .filter_map(|(&k, &c)| buffers[projections[k].pre].steps.get(c).map(|s| s.0))
            .min();
        let Some(step) = next else { break };
        for (&k, c) in incoming.iter().zip(cursor.iter_mut()) {
            let steps = &buffers[projections[k].pre].steps;
            if let Some(&(s, end)) = steps.get(*c) {
                if s == step {
                    let start = if *c == 0 { 0 } else { steps[*c - 1].1 };
                    out.push((step, k, start..end));
                    *c += 1;
                }
            }
        }
    }
}

/// Neurons per block of a block-major ring with `slots` slots and
/// `channels` fed channels: as many as keep a block's cells within
/// [`BLOCK_RING_BYTES`], in whole cache lines.
pub(crate) fn block_neurons(slots: usize, channels: usize) -> usize {
    const LINE_VALUES: usize = 64 / 8;
    (BLOCK_RING_BYTES / (slots * channels * 8)).max(LINE_VALUES) / LINE_VALUES * LINE_VALUES
}

/// Asks for the tiled synapses of block `b` of the projections
/// `incoming`, in order, before the block's first, random-order pass over
/// them in a window.
pub(crate) fn prefetch_block(incoming: &[usize], tiles: &[Option<DenseTiles>], b: usize) {
    for t in incoming.iter().filter_map(|&k| tiles[k].as_ref()) {
        t.prefetch_tile(b);
    }
}

/// The inputs emitted in a range of steps through dense projections (their
/// synapses tiled by `tiles`) into block `b` of `width` targets of a
/// block-major ring, in the order of `items`, each spike's synapses asked
/// for a few items ahead.
pub(crate) fn emit_block(
    items: &[Item],
    (projections, tiles): (&[Projection], &[Option<DenseTiles>]),
    buffers: &[WindowSpikes],
    (b, width): (usize, usize),
    cells: &mut [f64],
    (slots, lanes): (usize, usize),
) {
    let tile = |k: usize| {
        tiles[k]
            .as_ref()
            .expect("a projection into a block-major ring")
    };
    for (m, (step, k, range)) in items.iter().enumerate() {
        if let Some((_, k, range)) = items.get(m + PREFETCH_ITEMS) {
            for &(i, _, _) in buffers[projections[*k].pre].get(range.clone()) {
                tile(*k).prefetch(i as usize, b);
            }
        }
        let spikes = buffers[projections[*k].pre].get(range.clone());
        tile(*k).emit(spikes, *step, (b, width), cells, (slots, lanes));
    }
}
