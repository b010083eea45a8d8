//! Projections: who connects to whom, with which weight and delay.
//!
//! A projection joins a source population to one input channel of a target
//! population. Connectivity is dense (every source to every target, stored
//! row-major by source), sparse (CSR by source row) or one-to-one. Every
//! synapse has a weight (a value added to the target's channel, times the
//! spike's payload) and an integer delay in steps, `1 <= d <= 65535`,
//! stored as `u16`. A complex weight `r e^{i theta}` on phase-coded
//! populations is the delay [`crate::snn::phase_to_delay`]`(theta / 2 pi)`
//! plus the magnitude `r`.
//!
//! Memory: a dense 4096 x 4096 projection with per-synapse delays and a
//! uniform weight takes 32 MiB (2 bytes a synapse); per-synapse weights add
//! 8 bytes a synapse.

use super::sorted::{SortedRows, SortedWeights};
use crate::error::{Error, Result};
use crate::rng::Rng;

/// A projection's synapses as `(pre, post, weight, delay)` lists.
pub(crate) type SynapseLists = (Vec<u32>, Vec<u32>, Vec<f64>, Vec<u16>);

/// Most synapses one projection's listing (`Network::projection`) holds:
/// 2^28, about 4.8 GB of lists.
pub const MAX_LISTED_SYNAPSES: usize = 1 << 28;

/// Most synapses [`Connectivity::bernoulli`] may be asked to draw (in
/// expectation): 2^32, 32 GiB of `(pre, post)` lists.
pub const MAX_RANDOM_SYNAPSES: u64 = 1 << 32;

/// Which source connects to which target.
#[derive(Debug, Clone, PartialEq)]
pub enum Connectivity {
    /// All-to-all; per-synapse arrays are row-major by source
    /// (`index = pre * n_post + post`).
    Dense,
    /// Source `i` to target `i` (the populations must have the same size);
    /// per-synapse arrays are indexed by `i`.
    OneToOne,
    /// `blocks` equal diagonal blocks: the sources of block `b` (indices
    /// `b n_pre / blocks ..`) connect all-to-all to the targets of block
    /// `b`. Per-synapse arrays describe one block, row-major
    /// (`local_pre * (n_post / blocks) + local_post`), and every block
    /// shares them: the same local wiring repeated without copies (one
    /// readout per memory tile, say).
    BlockDiagonal {
        /// Number of blocks (divides both population sizes).
        blocks: usize,
    },
    /// Explicit synapse list `(pre[k], post[k])`; per-synapse arrays follow
    /// this list's order. Stored as CSR by source, keeping the list's order
    /// within each source's row (which fixes the delivery order).
    Pairs {
        /// Source index of each synapse.
        pre: Vec<u32>,
        /// Target index of each synapse.
        post: Vec<u32>,
    },
}

impl Connectivity {
    /// Random connectivity: each (pre, post) pair of `pre_range x
    /// 0..n_post` is a synapse with probability `p`, independently, drawn
    /// from `seed` (self-connections included, as in Brian2's
    /// `connect(p=...)`).
    ///
    /// Each source row has a stream of its own (`Rng::stream(seed, pre)`),
    /// so a row does not depend on the range it is drawn in. Within a row
    /// the gaps between synapses are drawn, not the pairs: the number of
    /// targets skipped before the next synapse is geometric,
    /// `P(gap = g) = (1 - p)^g p`, drawn as `floor(ln u / ln(1 - p))` from
    /// `u` uniform in `(0, 1]`, so the cost grows with the synapses, not
    /// with `sources x targets` (a million neurons at 100 synapses each
    /// draw 10^8 gaps instead of 10^12 pairs).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for `p` outside `[0, 1]`, for more than
    /// [`MAX_RANDOM_SYNAPSES`] expected synapses, or when the expected
    /// synapse lists can not be allocated; nothing is drawn then.
    pub fn bernoulli(
        pre_range: std::ops::Range<u32>,
        n_post: u32,
        p: f64,
        seed: u64,
    ) -> Result<Connectivity> {
        crate::error::require_probability("p", p)?;
        let pairs = pre_range.len() as f64 * n_post as f64;
        let expected = p * pairs;
        if expected > MAX_RANDOM_SYNAPSES as f64 {
            return Err(Error::param(
                "p",
                format!(
                    "p x sources x targets = {expected:.3e} expected synapses; at most \
                     {MAX_RANDOM_SYNAPSES} per projection"
                ),
            ));
        }
        // Room for the count's upper tail (6 standard deviations), reserved
        // up front so that a list too large for the machine is refused here
        // instead of aborting the process when a push can not grow it.
        let room = (expected + 6.0 * expected.sqrt() + 64.0).min(pairs) as usize;
        let (mut pre, mut post) = (Vec::new(), Vec::new());
        if pre.try_reserve_exact(room).is_err() || post.try_reserve_exact(room).is_err() {
            return Err(Error::param(
                "p",
                format!(
                    "{expected:.3e} expected synapses need {:.1} GiB for their lists, which \
                     could not be allocated",
                    room as f64 * 8.0 / (1u64 << 30) as f64
                ),
            ));
        }
        if p == 0.0 {
            return Ok(Connectivity::Pairs { pre, post });
        }
        // ln(1 - p): -inf for p = 1, where every gap is 0.
        let ln_q = (-p).ln_1p();
        for i in pre_range {
            let mut rng = Rng::stream(seed, i as u64);
            let mut j = 0u64;
            loop {
                let u = 1.0 - rng.uniform();
                let gap = (u.ln() / ln_q).floor();
                // Compared as f64: a gap past the row may exceed u64.
                if gap >= (n_post as u64 - j) as f64 {
                    break;
                }
                j += gap as u64;
                pre.push(i);
                post.push(j as u32);
                j += 1;
            }
        }
        Ok(Connectivity::Pairs { pre, post })
    }
}

/// Synaptic weights.
#[derive(Debug, Clone, PartialEq)]
pub enum Weights {
    /// One weight for every synapse.
    Uniform(f64),
    /// One weight per synapse, in the connectivity's order.
    PerSynapse(Vec<f64>),
}

/// Synaptic delays in steps (each `>= 1`): a spike emitted at step `n`
/// reaches the target at the start of step `n + d`.
#[derive(Debug, Clone, PartialEq)]
pub enum Delays {
    /// One delay for every synapse.
    Uniform(u64),
    /// One delay per synapse, in the connectivity's order.
    PerSynapse(Vec<u16>),
}

impl Delays {
    /// Per-synapse delays from any integer steps; fails on a delay outside
    /// `1..=65535`.
    pub fn from_steps(steps: &[u64]) -> Result<Delays> {
        let mut out = Vec::with_capacity(steps.len());
        for (k, &d) in steps.iter().enumerate() {
            if d == 0 || d > u16::MAX as u64 {
                return Err(Error::param(
                    "delays",
                    format!("delay {d} of synapse {k} is outside 1..=65535 steps"),
                ));
            }
            out.push(d as u16);
        }
        Ok(Delays::PerSynapse(out))
    }
}

#[derive(Debug, Clone)]
pub(crate) enum Layout {
    Dense,
    OneToOne,
    Blocks { pre_b: usize, post_b: usize },
    Csr { row_ptr: Vec<usize>, cols: Vec<u32> },
}

#[derive(Debug, Clone)]
pub(crate) enum StoredWeights {
    Uniform(f64),
    PerSynapse(Vec<f64>),
}

#[derive(Debug, Clone)]
pub(crate) enum StoredDelays {
    Uniform(u16),
    PerSynapse(Vec<u16>),
}

impl StoredWeights {
    #[inline(always)]
    fn get(&self, k: usize) -> f64 {
        match self {
            StoredWeights::Uniform(w) => *w,
            StoredWeights::PerSynapse(v) => v[k],
        }
    }

    fn bytes(&self) -> usize {
        match self {
            StoredWeights::Uniform(_) => 8,
            StoredWeights::PerSynapse(v) => v.len() * 8,
        }
    }
}

impl StoredDelays {
    #[inline(always)]
    fn get(&self, k: usize) -> u16 {
        match self {
            StoredDelays::Uniform(d) => *d,
            StoredDelays::PerSynapse(v) => v[k],
        }
    }

    fn bytes(&self) -> usize {
        match self {
            StoredDelays::Uniform(_) => 2,
            StoredDelays::PerSynapse(v) => v.len() * 2,
        }
    }

    pub(crate) fn max(&self) -> u16 {
        match self {
            StoredDelays::Uniform(d) => *d,
            StoredDelays::PerSynapse(v) => v.iter().copied().max().unwrap_or(1),
        }
    }
}

/// A validated projection.
#[derive(Debug, Clone)]
pub(crate) struct Projection {
    pub pre: usize,
    pub post: usize,
    pub channel: usize,
    pub n_pre: usize,
    pub n_post: usize,
    pub layout: Layout,
    pub weights: StoredWeights,
    pub delays: StoredDelays,
}

/// A dense projection's synapses by blocks of targets: the synapse from
/// source `i` to target `b block + jj` at `((b n_pre) + i) block + jj`, so a
/// block's synapses lie together (a few hundred KiB that stay cached while
/// the block is emitted into sub-window after sub-window). Built by
/// [`Projection::dense_tiles`].
#[derive(Debug, Clone)]
pub(crate) struct DenseTiles {
    block: usize,
    n_pre: usize,
    /// The target channel's lane in the block-major ring.
    lane: usize,
    delays: StoredDelays,
    weights: StoredWeights,
}

impl DenseTiles {
    /// Adds the spikes into the targets `b block..b block + width` of
    /// block `b` of a block-major ring of `lanes` lanes, laid out
    /// `cells[(slot * lanes + lane) * block + jj]`. Per target the
    /// additions happen in spike order, as in
    /// [`Projection::emit_accumulate`].
    pub(crate) fn emit(
        &self,
        spikes: &[(u32, f64, i32)],
        step: u64,
        (b, width): (usize, usize),
        cells: &mut [f64],
        (slots, lanes): (usize, usize),
    ) {
        let slot_of = slot_after(step, slots);
        let (stride, offset) = (lanes * self.block, self.lane * self.block);
        let cell = |jj: usize, d: u64| slot_of(d) * stride + offset + jj;
        for &(i, payload, shift) in spikes {
            let base = (b * self.n_pre + i as usize) * self.block;
            match (&self.weights, &self.delays) {
                (StoredWeights::Uniform(w), StoredDelays::PerSynapse(dl)) => {
                    let (row, value) = (&dl[base..base + width], w * payload);
                    if shift == 0 {
                        // Without jitter every stored delay (>= 1) is the effective one.
                        add_row(cells, row, value, |jj, d| cell(jj, d as u64));
                    } else {
                        add_row(cells, row, value, |jj, d| {
                            cell(jj, effective_delay(d, shift))
                        });
                    }
                }
                _ => {
                    for jj in 0..width {
                        let k = base + jj;
                        let at = cell(jj, effective_delay(self.delays.get(k), shift));
                        cells[at] += self.weights.get(k) * payload;
                    }
                }
            }
        }
    }

    /// Prefetches the synapses from source `i` into block `b` (the next
    /// spikes' synapses: they lie in no order the hardware prefetcher
    /// follows).
    #[inline(always)]
    pub(crate) fn prefetch(&self, i: usize, b: usize) {
        let k = (b * self.n_pre + i) * self.block;
        if let StoredDelays::PerSynapse(d) = &self.delays {
            crate::simd::prefetch_read(d.as_ptr().wrapping_add(k));
        }
        if let StoredWeights::PerSynapse(w) = &self.weights {
            crate::simd::prefetch_read(w.as_ptr().wrapping_add(k));
        }
    }

    /// Prefetches every synapse of block `b`, in order.
    pub(crate) fn prefetch_tile(&self, b: usize) {
        let range = b * self.n_pre * self.block..(b + 1) * self.n_pre * self.block;
        if let StoredDelays::PerSynapse(d) = &self.delays {
            for line in d[range.clone()].chunks(32) {
                crate::simd::prefetch_read(line.as_ptr());
            }
        }
        if let StoredWeights::PerSynapse(w) = &self.weights {
            for line in w[range].chunks(8) {
                crate::simd::prefetch_read(line.as_ptr());
            }
        }
    }

    /// Bytes held by the tiled synapse arrays.
    pub(crate) fn memory_bytes(&self) -> usize {
        self.weights.bytes() + self.delays.bytes()
    }
}

/// One delivery of a spike through one synapse (for per-event targets).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Event {
    pub target: u32,
    pub channel: u16,
    /// A delay-1 input into an additive model, added on its own (the
    /// clock mode's direct shortcut) rather than summed with the slot.
    pub direct: bool,
    pub value: f64,
}

impl Projection {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        pre: usize,
        post: usize,
        channel: usize,
        n_pre: usize,
        n_post: usize,
        conn: Connectivity,
        weights: Weights,
        delays: Delays,
    ) -> Result<Projection> {
        let (layout, n_syn, perm) = match conn {
            Connectivity::Dense => (Layout::Dense, n_pre * n_post, None),
            Connectivity::OneToOne => {
                if n_pre != n_post {
                    return Err(Error::Shape(format!(
                        "one-to-one projection needs equal sizes, got {n_pre} -> {n_post}"
                    )));
                }
                (Layout::OneToOne, n_pre, None)
            }
            Connectivity::BlockDiagonal { blocks } => {
                if blocks == 0 || n_pre % blocks != 0 || n_post % blocks != 0 {
                    return Err(Error::Shape(format!(
                        "{blocks} diagonal blocks do not divide {n_pre} sources and {n_post} targets"
                    )));
                }
                let (pre_b, post_b) = (n_pre / blocks, n_post / blocks);
                (Layout::Blocks { pre_b, post_b }, pre_b * post_b, None)
            }
            Connectivity::Pairs { pre: pi, post: po } => {
                if pi.len() != po.len() {
                    return Err(Error::Shape(format!(
                        "pre has {} entries, post has {}",
                        pi.len(),
                        po.len()
                    )));
                }
                if let Some(&bad) = pi.iter().find(|&&i| i as usize >= n_pre) {
                    return Err(Error::IndexOutOfRange(format!(
                        "source index {bad} in a population of {n_pre}"
                    )));
                }
                if let Some(&bad) = po.iter().find(|&&j| j as usize >= n_post) {
                    return Err(Error::IndexOutOfRange(format!(
                        "target index {bad} in a population of {n_post}"
                    )));
                }
                // Counting sort by source, stable within a row.
                let mut row_ptr = vec![0usize; n_pre + 1];
                for &i in &pi {
                    row_ptr[i as usize + 1] += 1;
                }
                for i in 0..n_pre {
                    row_ptr[i + 1] += row_ptr[i];
                }
                let mut fill = row_ptr.clone();
                let mut cols = vec![0u32; pi.len()];
                let mut perm = vec![0usize; pi.len()];
                for (k, (&i, &j)) in pi.iter().zip(po.iter()).enumerate() {
                    let dst = fill[i as usize];
                    fill[i as usize] += 1;
                    cols[dst] = j;
                    perm[dst] = k;
                }
                let n = pi.len();
                (Layout::Csr { row_ptr, cols }, n, Some(perm))
            }
        };
        let weights = match weights {
            Weights::Uniform(w) => {
                if !w.is_finite() {
                    return Err(Error::NonFinite {
                        name: "weights",
                        count: 1,
                    });
                }
                StoredWeights::Uniform(w)
            }
            Weights::PerSynapse(v) => {
                if v.len() != n_syn {
                    return Err(Error::Shape(format!(
                        "{} weights for {n_syn} synapses",
                        v.len()
                    )));
                }
                let bad = v.iter().filter(|w| !w.is_finite()).count();
                if bad > 0 {
                    return Err(Error::NonFinite {
                        name: "weights",
                        count: bad,
                    });
                }
                StoredWeights::PerSynapse(match &perm {
                    Some(p) => p.iter().map(|&k| v[k]).collect(),
                    None => v,
                })
            }
        };
        let delays = match delays {
            Delays::Uniform(d) => {
                if d == 0 || d > u16::MAX as u64 {
                    return Err(Error::param(
                        "delays",
                        format!("delay {d} is outside 1..=65535 steps"),
                    ));
                }
                StoredDelays::Uniform(d as u16)
            }
            Delays::PerSynapse(v) => {
                if v.len() != n_syn {
                    return Err(Error::Shape(format!(
                        "{} delays for {n_syn} synapses",
                        v.len()
                    )));
                }
                if let Some(k) = v.iter().position(|&d| d == 0) {
                    return Err(Error::param(
                        "delays",
                        format!("delay of synapse {k} is 0; delays are >= 1 step"),
                    ));
                }
                StoredDelays::PerSynapse(match &perm {
                    Some(p) => p.iter().map(|&k| v[k]).collect(),
                    None => v,
                })
            }
        };
        Ok(Projection {
            pre,
            post,
            channel,
            n_pre,
            n_post,
            layout,
            weights,
            delays,
        })
    }

    /// Number of synapses.
    pub(crate) fn synapse_count(&self) -> usize {
        match &self.layout {
            Layout::Dense => self.n_pre * self.n_post,
            Layout::OneToOne => self.n_pre,
            Layout::Blocks { post_b, .. } => self.n_pre * post_b,
            Layout::Csr { cols, .. } => cols.len(),
        }
    }

    /// Every synapse as `(pre, post, weight, delay_steps)` lists: dense and
    /// block layouts row-major by source, one-to-one by index, sparse ones
    /// in their stored (CSR) order, which is the delivery order.
    /// Every synapse as `(pre, post, weight, delay)` lists: a dense
    /// projection stores none of them, and listing 3.6e9 synapses would
    /// take 65 GB, so at most [`MAX_LISTED_SYNAPSES`] are listed (and the
    /// lists allocated fallibly).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`projection`) above the cap or when the
    /// lists can not be allocated.
    pub(crate) fn synapses(&self) -> Result<SynapseLists> {
        let n = self.synapse_count();
        if n > MAX_LISTED_SYNAPSES {
            return Err(Error::param(
                "projection",
                format!("{n} synapses: at most {MAX_LISTED_SYNAPSES} are listed (18 bytes each)"),
            ));
        }
        let (mut pre, mut post, mut w, mut d) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let no_memory = |_| {
            Error::param(
                "projection",
                format!("no memory to list its {n} synapses (18 bytes each)"),
            )
        };
        pre.try_reserve_exact(n).map_err(no_memory)?;
        post.try_reserve_exact(n).map_err(no_memory)?;
        w.try_reserve_exact(n).map_err(no_memory)?;
        d.try_reserve_exact(n).map_err(no_memory)?;
        let mut push = |i: usize, j: usize, k: usize| {
            pre.push(i as u32);
            post.push(j as u32);
            w.push(self.weights.get(k));
            d.push(self.delays.get(k));
        };
        match &self.layout {
            Layout::Dense => {
                for i in 0..self.n_pre {
                    for j in 0..self.n_post {
                        push(i, j, i * self.n_post + j);
                    }
                }
            }
            Layout::OneToOne => (0..self.n_pre).for_each(|i| push(i, i, i)),
            Layout::Blocks { pre_b, post_b } => {
                for i in 0..self.n_pre {
                    let (b, li) = (i / pre_b, i % pre_b);
                    for lj in 0..*post_b {
                        push(i, b * post_b + lj, li * post_b + lj);
                    }
                }
            }
            Layout::Csr { row_ptr, cols } => {
                for i in 0..self.n_pre {
                    let row = row_ptr[i]..row_ptr[i + 1];
                    for (k, &j) in row.clone().zip(&cols[row]) {
                        push(i, j as usize, k);
                    }
                }
            }
        }
        Ok((pre, post, w, d))
    }

    /// Bytes held by the synapse arrays.
    pub(crate) fn memory_bytes(&self) -> usize {
        let layout = match &self.layout {
            Layout::Csr { row_ptr, cols } => row_ptr.len() * 8 + cols.len() * 4,
            _ => 0,
        };
        layout + self.weights.bytes() + self.delays.bytes()
    }

    /// Calls `f(target, synapse index)` for the synapses of source `i`, in
    /// delivery order.
    #[inline(always)]
    fn for_row(&self, i: usize, mut f: impl FnMut(usize, usize)) {
        match &self.layout {
            Layout::Dense => {
                let base = i * self.n_post;
                for j in 0..self.n_post {
                    f(j, base + j);
                }
            }
            Layout::OneToOne => f(i, i),
            Layout::Blocks { pre_b, post_b } => {
                let (b, local) = (i / pre_b, i % pre_b);
                let (first, base) = (b * post_b, local * post_b);
                for c in 0..*post_b {
                    f(first + c, base + c);
                }
            }
            Layout::Csr { row_ptr, cols } => {
                let start = row_ptr[i];
                for (off, &j) in cols[start..row_ptr[i + 1]].iter().enumerate() {
                    f(j as usize, start + off);
                }
            }
        }
    }

    /// The synapses sorted by delay within each source's row (stable), for
    /// delay-sorted delivery ([`super::sorted`]); `None` when a source
    /// reaches one target through two synapses (their order would change).
    /// Bytes [`sorted_rows`](Projection::sorted_rows) allocates: a cell
    /// (4 B) and a delay (2 B) per synapse, a weight (8 B) per synapse when
    /// they differ, a row start (8 B) per source.
    pub(crate) fn sorted_row_bytes(&self) -> usize {
        let per_synapse = 6 + 8 * matches!(self.weights, StoredWeights::PerSynapse(_)) as usize;
        self.synapse_count()
            .saturating_mul(per_synapse)
            .saturating_add(8 * (self.n_pre + 1))
    }

    pub(crate) fn sorted_rows(&self) -> Option<SortedRows> {
        let mut row_start = Vec::with_capacity(self.n_pre + 1);
        let total = self.synapse_count();
        let mut cells = Vec::with_capacity(total);
        let mut delays = Vec::with_capacity(total);
        let per_synapse = matches!(self.weights, StoredWeights::PerSynapse(_));
        let mut weights = Vec::with_capacity(if per_synapse { total } else { 0 });
        let mut row: Vec<(u16, u32, usize)> = Vec::new();
        let offset = self.channel * self.n_post;
        for i in 0..self.n_pre {
            row_start.push(cells.len());
            row.clear();
            self.for_row(i, |j, k| {
                row.push((self.delays.get(k), (offset + j) as u32, k))
            });
            row.sort_by_key(|&(d, _, _)| d); // stable: row order within a delay
            for &(d, cell, k) in &row {
                cells.push(cell);
                delays.push(d);
                if per_synapse {
                    weights.push(self.weights.get(k));
                }
            }
        }
        row_start.push(cells.len());
        Some(SortedRows {
            row_start,
            cells,
            delays,
            weights: match self.weights {
                StoredWeights::Uniform(w) => SortedWeights::Uniform(w),
                StoredWeights::PerSynapse(_) => SortedWeights::PerSynapse(weights),
            },
        })
    }

    /// Number of synapses leaving source `i`.
    pub(crate) fn row_len(&self, i: usize) -> usize {
        match &self.layout {
            Layout::Dense => self.n_post,
            Layout::OneToOne => 1,
            Layout::Blocks { post_b, .. } => *post_b,
            Layout::Csr { row_ptr, .. } => row_ptr[i + 1] - row_ptr[i],
        }
    }

    /// Adds the spikes into an accumulation ring laid out slot-major
    /// (`ring[(slot * channels + channel) * n_post + target]`).
    /// `spikes` are `(source, payload, shift)`: `shift` is the jitter added
    /// to every delay of that spike; the effective delay is clamped to
    /// `>= 1`.
    pub(crate) fn emit_accumulate(
        &self,
        spikes: &[(u32, f64, i32)],
        step: u64,
        ring: &mut [f64],
        slots: usize,
        channels: usize,
    ) {
        let n = self.n_post;
        if n == 0 {
            return;
        }
        let slot_of = slot_after(step, slots);
        for &(i, payload, shift) in spikes {
            self.for_row(i as usize, |j, k| {
                let slot = slot_of(effective_delay(self.delays.get(k), shift));
                ring[(slot * channels + self.channel) * n + j] += self.weights.get(k) * payload;
            });
        }
    }

    /// Dense emission restricted to targets `lo..lo + rows[0].len()`,
    /// where `rows[slot * channels + c]` is that target range of ring row
    /// `(slot, c)`. Per target the additions happen in spike order, as in
    /// [`emit_accumulate`](Self::emit_accumulate), so splitting the targets
    /// over threads gives bitwise the same ring.
    #[allow(clippy::needless_range_loop)]
    pub(crate) fn emit_dense_range(
        &self,
        spikes: &[(u32, f64, i32)],
        step: u64,
        rows: &mut [&mut [f64]],
        lo: usize,
        slots: usize,
        channels: usize,
    ) {
        let width = rows[0].len();
        let slot_of = slot_after(step, slots);
        let c = self.channel;
        for &(i, payload, shift) in spikes {
            let base = i as usize * self.n_post + lo;
            match (&self.weights, &self.delays) {
                (StoredWeights::Uniform(w), StoredDelays::PerSynapse(dl)) => {
                    let value = w * payload;
                    for (jj, &d) in dl[base..base + width].iter().enumerate() {
                        rows[slot_of(effective_delay(d, shift)) * channels + c][jj] += value;
                    }
                }
                _ => {
                    for jj in 0..width {
                        let k = base + jj;
                        let slot = slot_of(effective_delay(self.delays.get(k), shift));
                        rows[slot * channels + c][jj] += self.weights.get(k) * payload;
                    }
                }
            }
        }
    }

    /// The synapses of a dense projection cut into blocks of `block`
    /// targets, each block's synapses contiguous (for a windowed run's
    /// blocks, [`crate::snn::window`]), adding into lane `lane` of the
    /// target's block-major ring.
    pub(crate) fn dense_tiles(&self, block: usize, lane: usize) -> DenseTiles {
        debug_assert!(matches!(self.layout, Layout::Dense) && block > 0);
        let (n_pre, n_post) = (self.n_pre, self.n_post);
        // Synapse `i n_post + j` at ((b n_pre) + i) block + jj, `j = b block + jj`;
        // targets past the last one pad the last block.
        fn tiled<T: Copy>(
            v: &[T],
            pad: T,
            (n_pre, n_post, block): (usize, usize, usize),
        ) -> Vec<T> {
            let blocks = n_post.div_ceil(block);
            let mut out = Vec::with_capacity(blocks * n_pre * block);
            for b in 0..blocks {
                for i in 0..n_pre {
                    let row = &v[i * n_post..(i + 1) * n_post];
                    let lo = b * block;
                    let hi = (lo + block).min(n_post);
                    out.extend_from_slice(&row[lo..hi]);
                    out.resize(out.len() + lo + block - hi, pad);
                }
            }
            out
        }
        let shape = (n_pre, n_post, block);
        let delays = match &self.delays {
            StoredDelays::Uniform(d) => StoredDelays::Uniform(*d),
            StoredDelays::PerSynapse(v) => StoredDelays::PerSynapse(tiled(v, 1, shape)),
        };
        let weights = match &self.weights {
            StoredWeights::Uniform(w) => StoredWeights::Uniform(*w),
            StoredWeights::PerSynapse(v) => StoredWeights::PerSynapse(tiled(v, 0.0, shape)),
        };
        DenseTiles {
            block,
            n_pre,
            lane,
            delays,
            weights,
        }
    }

    /// Marks the ring slots these spikes can reach.
    pub(crate) fn mark_slots(&self, spikes: &[(u32, f64, i32)], step: u64, dirty: &mut [bool]) {
        let slots = dirty.len() as u64;
        match &self.delays {
            StoredDelays::Uniform(d) => {
                for &(_, _, shift) in spikes {
                    dirty[((step + effective_delay(*d, shift)) % slots) as usize] = true;
                }
            }
            StoredDelays::PerSynapse(_) => dirty.fill(true),
        }
    }

    /// True when every synapse has delay 1 step.
    pub(crate) fn all_delays_one(&self) -> bool {
        matches!(self.delays, StoredDelays::Uniform(1))
    }

    /// Adds the spikes straight into the target's state column (delay-1
    /// synapses into a model whose input is a plain addition): the same
    /// additions, in the same order, that delivery at the start of the next
    /// step would make, one ring pass fewer.
    pub(crate) fn emit_direct(&self, spikes: &[(u32, f64, i32)], column: &mut [f64]) {
        for &(i, payload, _) in spikes {
            self.for_row(i as usize, |j, k| {
                column[j] += self.weights.get(k) * payload;
            });
        }
    }

    /// The synapses of source `i` as a contiguous target range and its
    /// weights, for dense and block layouts with per-synapse weights.
    #[inline]
    pub(crate) fn contiguous_row(&self, i: usize) -> Option<(usize, &[f64])> {
        let StoredWeights::PerSynapse(w) = &self.weights else {
            return None;
        };
        match &self.layout {
            Layout::Dense => Some((0, &w[i * self.n_post..(i + 1) * self.n_post])),
            Layout::Blocks { pre_b, post_b } => {
                let (b, local) = (i / pre_b, i % pre_b);
                Some((b * post_b, &w[local * post_b..(local + 1) * post_b]))
            }
            _ => None,
        }
    }

    /// Calls `f(target, weight x payload)` for every synapse of every spike,
    /// in the order [`emit_events`](Self::emit_events) would append them.
    #[inline]
    pub(crate) fn for_each_delivery(
        &self,
        spikes: &[(u32, f64, i32)],
        mut f: impl FnMut(usize, f64),
    ) {
        for &(i, payload, _) in spikes {
            self.for_row(i as usize, |j, k| f(j, self.weights.get(k) * payload));
        }
    }

    /// Appends one event per synapse to the per-event ring; a slot whose
    /// list has no buffer yet takes one from `spare` when one is there.
    pub(crate) fn emit_events(
        &self,
        spikes: &[(u32, f64, i32)],
        step: u64,
        ring: &mut [Vec<Event>],
        mut spare: Option<&mut Vec<Vec<Event>>>,
        direct: bool,
        mut busy: Option<&mut [bool]>,
    ) {
        let slot_of = slot_after(step, ring.len());
        if let StoredDelays::Uniform(d) = self.delays {
            // One slot per spike: its list is found once, not per synapse.
            let channel = self.channel as u16;
            for &(i, payload, shift) in spikes {
                let len = self.row_len(i as usize);
                if len == 0 {
                    // No synapse: no slot is touched, as per synapse below.
                    continue;
                }
                let slot = slot_of(effective_delay(d, shift));
                if let Some(b) = busy.as_deref_mut() {
                    b[slot] = true;
                }
                let list = &mut ring[slot];
                if list.capacity() == 0 {
                    if let Some(buf) = spare.as_deref_mut().and_then(Vec::pop) {
                        *list = buf;
                    }
                }
                list.reserve(len);
                self.for_row(i as usize, |j, k| {
                    list.push(Event {
                        target: j as u32,
                        channel,
                        direct,
                        value: self.weights.get(k) * payload,
                    });
                });
            }
            return;
        }
        for &(i, payload, shift) in spikes {
            self.for_row(i as usize, |j, k| {
                let slot = slot_of(effective_delay(self.delays.get(k), shift));
                if let Some(b) = busy.as_deref_mut() {
                    b[slot] = true;
                }
                let list = &mut ring[slot];
                if list.capacity() == 0 {
                    // A drained list's buffer, if one is spare (no regrowth).
                    if let Some(buf) = spare.as_deref_mut().and_then(Vec::pop) {
                        *list = buf;
                    }
                }
                list.push(Event {
                    target: j as u32,
                    channel: self.channel as u16,
                    direct,
                    value: self.weights.get(k) * payload,
                });
            });
        }
    }
}

/// Adds `value` into `cells[at(jj, d)]` for each synapse `jj` of a row of
/// stored delays `d` (one loop, compiled once per `at`).
#[inline(always)]
fn add_row(cells: &mut [f64], row: &[u16], value: f64, at: impl Fn(usize, u16) -> usize) {
    for (jj, &d) in row.iter().enumerate() {
        cells[at(jj, d)] += value;
    }
}

/// The ring slot of an input emitted at `step` with effective delay `d`,
/// as `(step + d) mod slots`: delays plus jitter are below the ring's
/// length (the builder sizes it so), so one conditional subtraction
/// replaces a division per synapse.
#[inline(always)]
fn slot_after(step: u64, slots: usize) -> impl Fn(u64) -> usize {
    let base = (step % slots as u64) as usize;
    move |d| {
        debug_assert!((d as usize) < slots);
        let slot = base + d as usize;
        // Branch-free (a `min` compiles to a conditional move): whether a
        // delay wraps is random, and a mispredicted branch per synapse
        // costs more than the addition it guards.
        slot.min(slot.wrapping_sub(slots))
    }
}

#[inline(always)]
pub(crate) fn effective_delay(d: u16, shift: i32) -> u64 {
    (d as i64 + shift as i64).max(1) as u64
}
