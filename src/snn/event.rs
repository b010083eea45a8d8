//! The event-driven integration mode: populations that are touched only
//! when an input reaches a neuron or a spike is due.
//!
//! Every model here is [`NeuronModel::EVENT_DRIVEN`]: its input-free state
//! has a closed form ([`NeuronModel::advance`]) and its next spike can be
//! predicted ([`NeuronModel::next_spike`]). A neuron's state is stored as
//! it was at the start of step `last[i]`; when an input arrives at step
//! `n` or its predicted spike falls due, it is advanced to `n`, receives,
//! is stepped with the model's own step function and rescheduled. Inputs
//! wait in the same ring of delay slots as in the clock mode (keyed by
//! delivery step), as sparse lists; predicted spikes wait in a timing
//! wheel of buckets keyed by step, with a heap for spikes beyond the
//! wheel's horizon. The run loop jumps from one step with work to the
//! next, so the cost grows with the synaptic events and spikes, not with
//! neurons x steps.
//!
//! The order of operations within a step is the clock mode's (see
//! [`crate::snn`]), so both modes give the same spikes: inputs of a slot
//! are received in ring order (per-event models) or summed per target and
//! channel in ring order (accumulated models, after the delay-1 direct
//! additions, each on its own, as the clock mode's shortcut adds them);
//! the stepped neurons' spikes are pushed in index order.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use spikemap_neurons::{NeuronModel, StepCtx};

use super::population::PopMeta;
use super::projection::{Event, Projection};

/// "No spike scheduled".
const NONE: u64 = u64::MAX;
/// Drained input lists kept per population for reuse (bounds the pool's
/// memory to `SPARE_LISTS x SPARE_MAX_EVENTS x 16` bytes, 2 MiB).
const SPARE_LISTS: usize = 4;
/// Largest list capacity (events) kept for reuse; larger buffers are freed.
const SPARE_MAX_EVENTS: usize = 1 << 15;

/// Predicted spikes: a wheel of per-step buckets (`2^k` of them) plus a
/// min-heap for spikes beyond the wheel's horizon.
pub(crate) struct Scheduler {
    buckets: Vec<Vec<(u32, u32)>>,
    mask: u64,
    overflow: BinaryHeap<Reverse<(u64, u32, u32)>>,
    /// Steps before `now` have been run.
    now: u64,
}

impl Scheduler {
    pub(crate) fn new(min_horizon: usize) -> Self {
        let size = min_horizon.max(256).next_power_of_two();
        Scheduler {
            buckets: vec![Vec::new(); size],
            mask: size as u64 - 1,
            overflow: BinaryHeap::new(),
            now: 0,
        }
    }

    fn horizon(&self) -> u64 {
        self.now.saturating_add(self.mask + 1)
    }

    /// Schedules neuron `idx` of population `pop` to fire at `step` (>= now).
    #[inline]
    pub(crate) fn push(&mut self, step: u64, pop: u32, idx: u32) {
        if step < self.horizon() {
            self.buckets[(step & self.mask) as usize].push((pop, idx));
        } else {
            self.overflow.push(Reverse((step, pop, idx)));
        }
    }

    /// Moves the heap's entries that are now inside the horizon to the wheel.
    pub(crate) fn set_now(&mut self, now: u64) {
        self.now = now;
        let h = self.horizon();
        while let Some(&Reverse((s, p, i))) = self.overflow.peek() {
            if s >= h {
                break;
            }
            self.overflow.pop();
            self.buckets[(s & self.mask) as usize].push((p, i));
        }
    }

    /// True when the bucket of `step` (within the horizon) holds entries.
    #[inline]
    pub(crate) fn has(&self, step: u64) -> bool {
        !self.buckets[(step & self.mask) as usize].is_empty()
    }

    /// True when no bucket of the wheel holds an entry.
    pub(crate) fn wheel_is_empty(&self) -> bool {
        self.buckets.iter().all(Vec::is_empty)
    }

    /// The earliest step held by the heap.
    pub(crate) fn overflow_min(&self) -> Option<u64> {
        self.overflow.peek().map(|r| r.0 .0)
    }

    /// Takes the bucket of `step`.
    pub(crate) fn take(&mut self, step: u64, out: &mut Vec<(u32, u32)>) {
        out.clear();
        std::mem::swap(out, &mut self.buckets[(step & self.mask) as usize]);
    }

    /// Returns a drained bucket's allocation.
    pub(crate) fn give_back(&mut self, step: u64, mut buf: Vec<(u32, u32)>) {
        let b = &mut self.buckets[(step & self.mask) as usize];
        if b.is_empty() {
            buf.clear();
            *b = buf;
        }
    }

    pub(crate) fn memory_bytes(&self) -> usize {
        self.buckets.iter().map(|b| b.capacity() * 8).sum::<usize>() + self.overflow.len() * 16
    }
}

/// The engine's view of an event-driven population, whatever its model.
pub(crate) trait EventPopDyn: PopMeta + Send + Sync {
    fn as_meta(&self) -> &dyn PopMeta;
    /// Allocates `slots` input lists.
    fn alloc_slots(&mut self, slots: usize);
    /// The input lists, one per ring slot, and the spare buffers of
    /// drained lists for empty slots to take.
    fn slots_mut(&mut self) -> (&mut [Vec<Event>], &mut Vec<Vec<Event>>);
    /// Schedules every neuron's first spike at or after `from`.
    fn schedule_all(&mut self, from: u64, sched: &mut Scheduler, pop: u32);
    /// Marks the neurons `due` (entries `(pop, idx)` of this population)
    /// due at the step being processed, in order (each ignored when its
    /// schedule has moved since).
    fn push_due(&mut self, due: &[(u32, u32)], step: u64);
    /// Delivers slot `slot` and steps every touched or due neuron at step
    /// `n`; pushes spikes in index order. Returns the neurons stepped.
    fn process(
        &mut self,
        n: u64,
        slot: usize,
        spikes: &mut Vec<(u32, f64)>,
        sched: &mut Scheduler,
        pop: u32,
    ) -> u64;
    /// True when no input waits in ring slot `slot`.
    fn slot_is_empty(&self, slot: usize) -> bool;
    /// Adds the spikes of a delay-1, jitter-free projection into this
    /// (accumulated) population's per-target sums for step `n`, touching
    /// the targets at `n`: the additions that delivering its events from
    /// an otherwise empty slot would make, in the same order, without
    /// storing the events.
    fn accumulate_for(&mut self, proj: &Projection, spikes: &[(u32, f64, i32)], n: u64);
    /// Variable `var` of neuron `i` at the start of step `n` (no spike
    /// may be due before `n`); the stored state is left as it is, so a
    /// read never changes what the neuron will do.
    fn read_at(&self, i: usize, var: usize, n: u64) -> f64;
    /// Writes `values` into variable `var` of neurons `first..`, at the
    /// start of step `n`, and reschedules them.
    fn write_range(
        &mut self,
        var: usize,
        first: usize,
        values: &[f64],
        n: u64,
        sched: &mut Scheduler,
        pop: u32,
    );
    fn memory_bytes(&self) -> usize;
}

/// Neurons of one event-driven model (state as an array of structures:
/// an event touches one neuron's whole state).
pub(crate) struct EventPopulation<M: NeuronModel> {
    name: String,
    model: M,
    /// Each neuron's state with its bookkeeping, side by side: an event
    /// touches one neuron, so one cache line serves it.
    cells: Vec<Cell<M::State>>,
    slots: Vec<Vec<Event>>,
    /// Buffers of drained slot lists, at most [`SPARE_LISTS`] of at most
    /// [`SPARE_MAX_EVENTS`] events each, for empty slots to take.
    spare: Vec<Vec<Event>>,
    /// Neurons put on the list of the step being processed.
    touched: Vec<u32>,
    /// Per-channel sums of accumulated inputs (`acc[j * C + c]`) and the
    /// neurons that hold sums this step.
    acc: Vec<f64>,
    summed: Vec<u32>,
    /// `(step, first, len)` of the last contiguous row whose targets
    /// [`EventPopDyn::accumulate_for`] marked: the rows of one block (every
    /// source of a block-diagonal projection) share their targets, which
    /// are then marked for that step already.
    marked_row: (u64, usize, usize),
    dt_ms: f64,
}

/// One neuron of an [`EventPopulation`].
#[derive(Clone, Copy)]
struct Cell<S> {
    /// The state at the start of step `last`.
    s: S,
    last: u64,
    /// The step of its predicted spike (`NONE`: none).
    sched: u64,
    /// The step at which it was last put on `touched`.
    mark: u64,
    /// The step at which it was last put on `summed`.
    sum_mark: u64,
}

impl<M: NeuronModel> EventPopulation<M> {
    pub(crate) fn new(name: String, model: M, states: Vec<M::State>, dt_ms: f64) -> Self {
        let n = states.len();
        let acc = if M::PER_EVENT {
            Vec::new()
        } else {
            vec![0.0; n * M::CHANNELS.len()]
        };
        let cells = states
            .into_iter()
            .map(|s| Cell {
                s,
                last: 0,
                sched: NONE,
                mark: NONE,
                sum_mark: NONE,
            })
            .collect();
        EventPopulation {
            name,
            model,
            cells,
            slots: Vec::new(),
            spare: Vec::new(),
            touched: Vec::new(),
            acc,
            summed: Vec::new(),
            marked_row: (NONE, 0, 0),
            dt_ms,
        }
    }

    #[inline]
    fn touch(&mut self, j: usize, n: u64) {
        let cell = &mut self.cells[j];
        if cell.mark != n {
            cell.mark = n;
            self.touched.push(j as u32);
            if cell.last < n {
                self.model.advance(&mut cell.s, j, cell.last, n);
                cell.last = n;
            }
        }
    }

    /// Touches neuron `j` at `n` and puts it on the list of neurons that
    /// hold input sums for `n`.
    #[inline]
    fn touch_summed(&mut self, j: usize, n: u64) {
        self.touch(j, n);
        if self.cells[j].sum_mark != n {
            self.cells[j].sum_mark = n;
            self.summed.push(j as u32);
        }
    }

    #[inline]
    fn reschedule(&mut self, j: usize, from: u64, sched: &mut Scheduler, pop: u32) {
        let next = self
            .model
            .next_spike(&self.cells[j].s, j, from)
            .unwrap_or(NONE);
        self.cells[j].sched = next;
        if next != NONE {
            sched.push(next, pop, j as u32);
        }
    }
}

impl<M: NeuronModel> PopMeta for EventPopulation<M> {
    fn name(&self) -> &str {
        &self.name
    }
    fn len(&self) -> usize {
        self.cells.len()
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

impl<M: NeuronModel> EventPopDyn for EventPopulation<M> {
    fn as_meta(&self) -> &dyn PopMeta {
        self
    }

    fn alloc_slots(&mut self, slots: usize) {
        if !M::CHANNELS.is_empty() {
            self.slots = vec![Vec::new(); slots];
        }
    }

    fn slots_mut(&mut self) -> (&mut [Vec<Event>], &mut Vec<Vec<Event>>) {
        (&mut self.slots, &mut self.spare)
    }

    fn schedule_all(&mut self, from: u64, sched: &mut Scheduler, pop: u32) {
        for j in 0..self.cells.len() {
            self.cells[j].last = from;
            self.reschedule(j, from, sched, pop);
        }
    }

    fn push_due(&mut self, due: &[(u32, u32)], step: u64) {
        for &(_, idx) in due {
            let j = idx as usize;
            if self.cells[j].sched == step {
                self.touch(j, step);
            }
        }
    }

    fn process(
        &mut self,
        n: u64,
        slot: usize,
        spikes: &mut Vec<(u32, f64)>,
        sched: &mut Scheduler,
        pop: u32,
    ) -> u64 {
        let ctx = StepCtx {
            step: n,
            dt_ms: self.dt_ms,
        };
        // 1. Deliver the slot's inputs (accumulated models: after the sums
        // that emission already made for this step).
        let has_events = !self.slots.is_empty() && !self.slots[slot].is_empty();
        if has_events || !self.summed.is_empty() {
            let events = std::mem::take(&mut self.slots[slot]);
            if M::PER_EVENT {
                for ev in &events {
                    let j = ev.target as usize;
                    self.touch(j, n);
                    self.model.receive(
                        &mut self.cells[j].s,
                        j,
                        ev.channel as usize,
                        ev.value,
                        &ctx,
                    );
                }
            } else {
                let c = M::CHANNELS.len();
                // Delay-1 direct additions first, one by one (the clock
                // mode adds them at the end of the emitting step).
                for ev in events.iter().filter(|e| e.direct) {
                    let j = ev.target as usize;
                    self.touch(j, n);
                    self.model.receive(
                        &mut self.cells[j].s,
                        j,
                        ev.channel as usize,
                        ev.value,
                        &ctx,
                    );
                }
                for ev in events.iter().filter(|e| !e.direct) {
                    let j = ev.target as usize;
                    self.touch_summed(j, n);
                    self.acc[j * c + ev.channel as usize] += ev.value;
                }
                let mut summed = std::mem::take(&mut self.summed);
                // Channel sums in channel order, as the clock mode adds them.
                for &j in &summed {
                    let j = j as usize;
                    for ch in 0..c {
                        let x = std::mem::replace(&mut self.acc[j * c + ch], 0.0);
                        if x != 0.0 {
                            self.model.receive(&mut self.cells[j].s, j, ch, x, &ctx);
                        }
                    }
                }
                summed.clear();
                self.summed = summed;
            }
            // The drained list's buffer goes to a bounded pool, not back
            // to its slot: a burst (all points of a cycle fanning out at
            // once) must not leave every ring slot holding its high-water
            // capacity, and the next slot to fill reuses it instead of
            // growing a new list.
            let mut events = events;
            if self.spare.len() < SPARE_LISTS && events.capacity() <= SPARE_MAX_EVENTS {
                events.clear();
                self.spare.push(events);
            }
        }
        // 2-4. Step the touched and due neurons in index order.
        if self.touched.is_empty() {
            return 0;
        }
        // Neurons are independent within a step: step them in touch order
        // and put only the spikes in index order.
        let mut touched = std::mem::take(&mut self.touched);
        let first = spikes.len();
        for &j in &touched {
            let j = j as usize;
            if let Some(p) = self.model.step(&mut self.cells[j].s, j, 0.0, &ctx) {
                spikes.push((j as u32, p));
            }
            self.cells[j].last = n + 1;
            self.reschedule(j, n + 1, sched, pop);
        }
        if !spikes[first..].is_sorted_by_key(|s| s.0) {
            spikes[first..].sort_unstable_by_key(|s| s.0);
        }
        let stepped = touched.len() as u64;
        touched.clear();
        self.touched = touched;
        stepped
    }

    fn slot_is_empty(&self, slot: usize) -> bool {
        self.slots.get(slot).is_none_or(|l| l.is_empty())
    }

    fn accumulate_for(&mut self, proj: &Projection, spikes: &[(u32, f64, i32)], n: u64) {
        debug_assert!(!M::PER_EVENT && proj.all_delays_one());
        let (c, ch) = (M::CHANNELS.len(), proj.channel);
        for &(i, payload, shift) in spikes {
            if let Some((first, w)) = proj.contiguous_row(i as usize) {
                // A contiguous row: mark its targets (unless the row before
                // marked the same ones for this step), then one tight loop
                // of additions (the same values in the same order).
                if self.marked_row != (n, first, w.len()) {
                    for j in first..first + w.len() {
                        self.touch_summed(j, n);
                    }
                    self.marked_row = (n, first, w.len());
                }
                if c == 1 {
                    let acc = &mut self.acc[first..first + w.len()];
                    for (a, &wk) in acc.iter_mut().zip(w) {
                        *a += wk * payload;
                    }
                } else {
                    for (off, &wk) in w.iter().enumerate() {
                        self.acc[(first + off) * c + ch] += wk * payload;
                    }
                }
                continue;
            }
            proj.for_each_delivery(&[(i, payload, shift)], |j, value| {
                self.touch_summed(j, n);
                self.acc[j * c + ch] += value;
            });
        }
    }

    fn read_at(&self, i: usize, var: usize, n: u64) -> f64 {
        let cell = &self.cells[i];
        let mut s = cell.s;
        if cell.last < n {
            self.model.advance(&mut s, i, cell.last, n);
        }
        M::read(&s, var)
    }

    fn write_range(
        &mut self,
        var: usize,
        first: usize,
        values: &[f64],
        n: u64,
        sched: &mut Scheduler,
        pop: u32,
    ) {
        for (off, &v) in values.iter().enumerate() {
            let j = first + off;
            let cell = &mut self.cells[j];
            if cell.last < n {
                self.model.advance(&mut cell.s, j, cell.last, n);
                cell.last = n;
            }
            M::write(&mut cell.s, var, v);
            self.reschedule(j, n, sched, pop);
        }
    }

    fn memory_bytes(&self) -> usize {
        self.cells.len() * std::mem::size_of::<Cell<M::State>>()
            + self.acc.len() * 8
            + self
                .slots
                .iter()
                .chain(&self.spare)
                .map(|e| e.capacity() * 16)
                .sum::<usize>()
    }
}
