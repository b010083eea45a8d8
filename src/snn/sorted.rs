//! Delay-sorted delivery: the clock mode's way into a target whose delay
//! ring is far larger than the caches.
//!
//! The ring path adds each synapse's `weight x payload` at emission into
//! ring cell `(n + d) mod R` of its target: for a dense projection with
//! delays spread over a cycle, every synaptic event is a read-modify-write
//! of a random cache line in a ring of `R x C x n_post` values (64 MiB for
//! 4096 resonators over 1000-step cycles), so the run is bound by memory
//! latency. Here each source's synapses are stored sorted by delay
//! (stable: row order within one delay); an emitted spike walks its row in
//! order and appends each run of synapses that share an effective delay
//! (their target cells and one value) to the bucket of the step that run
//! is due; at the start of that step the bucket is read once, in order,
//! into the one ring row the target keeps. Every access is sequential but
//! the additions into that row, which stays in cache.
//!
//! Exactness: a target cell receives the same additions in the same order
//! as on the ring (by emission step, then projection creation order, then
//! spike order), each starting from the cleared row, so the sums are
//! bitwise those of the ring. Jitter shifts every delay of a spike by the
//! same number of steps, and the effective delay `max(d + shift, 1)` is
//! non-decreasing in `d`, so the runs keep delivery order. A target uses
//! this path only for all of its ring inputs (mixing the two would change
//! the addition order) and only when no source reaches one target twice
//! through one projection (sorting by delay would reorder those two);
//! delay-1 projections on the direct shortcut stay direct.

use super::projection::effective_delay;

/// A ring larger than this (bytes) makes [`Delivery::Auto`] use delay-sorted
/// delivery: beyond the caches of the machines the engine targets, where the
/// ring's random writes go to memory.
pub const SORTED_MIN_RING_BYTES: usize = 16 << 20;

/// How the clock mode delivers delayed inputs into a population's ring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Delivery {
    /// Delay-sorted delivery where a target's ring (`slots x channels x
    /// neurons x 8` bytes) is at least [`SORTED_MIN_RING_BYTES`], the ring
    /// elsewhere; a windowed run ([`super::window`]) takes its own rings.
    #[default]
    Auto,
    /// Every input through the accumulation ring (the plain path).
    Ring,
    /// Delay-sorted delivery for every population with delayed inputs.
    Sorted,
}

impl Delivery {
    /// The name (`auto`, `ring`, `sorted`).
    pub fn name(self) -> &'static str {
        match self {
            Delivery::Auto => "auto",
            Delivery::Ring => "ring",
            Delivery::Sorted => "sorted",
        }
    }

    /// Parses [`Delivery::name`].
    ///
    /// # Errors
    /// [`crate::Error::InvalidParameter`] for another name.
    pub fn from_name(name: &str) -> crate::Result<Delivery> {
        match name {
            "auto" => Ok(Delivery::Auto),
            "ring" => Ok(Delivery::Ring),
            "sorted" => Ok(Delivery::Sorted),
            _ => Err(crate::Error::param(
                "delivery",
                format!("must be \"auto\", \"ring\" or \"sorted\", got {name:?}"),
            )),
        }
    }
}

/// A projection's synapses sorted by delay within each source's row.
#[derive(Debug, Clone)]
pub(crate) struct SortedRows {
    /// Source `i`'s synapses are `row_start[i]..row_start[i + 1]`.
    pub row_start: Vec<usize>,
    /// Index into the target's one-row ring: `channel * n_post + target`.
    pub cells: Vec<u32>,
    pub delays: Vec<u16>,
    /// Per-synapse weights in sorted order, or one for all.
    pub weights: SortedWeights,
}

#[derive(Debug, Clone)]
pub(crate) enum SortedWeights {
    Uniform(f64),
    PerSynapse(Vec<f64>),
}

impl SortedRows {
    pub(crate) fn memory_bytes(&self) -> usize {
        self.row_start.len() * 8
            + self.cells.len() * 4
            + self.delays.len() * 2
            + match &self.weights {
                SortedWeights::Uniform(_) => 0,
                SortedWeights::PerSynapse(w) => w.len() * 8,
            }
    }
}

/// Marks a run whose synapses carry their own weights (`cell, weight`
/// pairs) rather than sharing one value. Run lengths stay below it: a
/// row holds at most one synapse per target (< `MAX_POPULATION` x
/// channels).
const PER_SYNAPSE: u32 = 1 << 31;

/// The inputs waiting for a target population, one bucket per ring slot.
///
/// A bucket is a list of runs, each the synapses of one spike that share an
/// effective delay: `[len, value as two words, cell x len]`, or with
/// [`PER_SYNAPSE`] set in `len`, `[len, payload as two words, (cell,
/// weight as two words) x len]`. Runs are appended in emission order and
/// read once, in order, when their slot is due.
#[derive(Debug, Default)]
pub(crate) struct SortedQueue {
    buckets: Vec<Vec<u32>>,
}

fn push_f64(bucket: &mut Vec<u32>, x: f64) {
    let bits = x.to_bits();
    bucket.push(bits as u32);
    bucket.push((bits >> 32) as u32);
}

/// Asks for the cache line after a bucket's end: the bucket's next append
/// comes with the next spike, one row's runs later, and without the hint
/// it would wait for that line from memory (one append stream per ring
/// slot is more than the hardware prefetcher follows).
#[inline(always)]
fn prefetch_tail(bucket: &[u32]) {
    crate::simd::prefetch_read(bucket.as_ptr().wrapping_add(bucket.len() + 16));
}

#[inline(always)]
fn read_f64(bucket: &[u32], at: usize) -> f64 {
    f64::from_bits(bucket[at] as u64 | (bucket[at + 1] as u64) << 32)
}

impl SortedQueue {
    /// A queue with one bucket per ring slot.
    pub(crate) fn new(slots: usize) -> SortedQueue {
        SortedQueue {
            buckets: vec![Vec::new(); slots],
        }
    }

    /// Files the spikes `(source, payload, shift)` emitted at step `step`
    /// through `rows` into the buckets of their delivery steps.
    pub(crate) fn push(&mut self, step: u64, rows: &SortedRows, spikes: &[(u32, f64, i32)]) {
        let slots = self.buckets.len();
        let base = (step % slots as u64) as usize;
        for &(i, payload, shift) in spikes {
            let (mut k, end) = (rows.row_start[i as usize], rows.row_start[i as usize + 1]);
            while k < end {
                let eff = effective_delay(rows.delays[k], shift);
                let mut stop = k + 1;
                while stop < end && effective_delay(rows.delays[stop], shift) == eff {
                    stop += 1;
                }
                // eff < slots: the ring's slot count covers the longest delay.
                let mut slot = base + eff as usize;
                if slot >= slots {
                    slot -= slots;
                }
                let bucket = &mut self.buckets[slot];
                let len = (stop - k) as u32;
                match &rows.weights {
                    SortedWeights::Uniform(w) => {
                        bucket.push(len);
                        push_f64(bucket, w * payload);
                        bucket.extend_from_slice(&rows.cells[k..stop]);
                    }
                    SortedWeights::PerSynapse(w) => {
                        bucket.push(len | PER_SYNAPSE);
                        push_f64(bucket, payload);
                        for (&cell, &weight) in rows.cells[k..stop].iter().zip(&w[k..stop]) {
                            bucket.push(cell);
                            push_f64(bucket, weight);
                        }
                    }
                }
                prefetch_tail(bucket);
                k = stop;
            }
        }
    }

    /// Adds every input due at step `step` into `row` (the target's
    /// one-row ring, cleared) and empties that bucket; returns whether
    /// anything was added.
    pub(crate) fn deliver(&mut self, step: u64, row: &mut [f64]) -> bool {
        let slot = (step % self.buckets.len() as u64) as usize;
        let bucket = &mut self.buckets[slot];
        let mut at = 0;
        while at < bucket.len() {
            let head = bucket[at];
            let x = read_f64(bucket, at + 1);
            at += 3;
            if head & PER_SYNAPSE == 0 {
                let len = head as usize;
                for &cell in &bucket[at..at + len] {
                    row[cell as usize] += x;
                }
                at += len;
            } else {
                let len = (head & !PER_SYNAPSE) as usize;
                for _ in 0..len {
                    row[bucket[at] as usize] += read_f64(bucket, at + 1) * x;
                    at += 3;
                }
            }
        }
        let any = !bucket.is_empty();
        bucket.clear();
        any
    }

    pub(crate) fn memory_bytes(&self) -> usize {
        self.buckets.iter().map(|b| 24 + b.capacity() * 4).sum()
    }
}
