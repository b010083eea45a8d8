//! Query kernel of the exact VSA-OGM mapper: tile heatmaps from memories.
//!
//! The heatmap of one tile and class is
//! `out[i q_y + j] = s Re sum_k G_k conj(A_ik) conj(B_jk)` for the weighted
//! half spectrum `G_k = w_k F_k` (length `K`) of the memory, the cell
//! phasors `A` (`q_x x K`) and `B` (`q_y x K`), and `s = 1 / (D ||M||)`,
//! `||M||^2 = sum_k w_k |F_k|^2 / D` (0 for a zero memory). With
//! `L_ik = G_k conj(A_ik)` this is the real matrix product
//! `out[i][j] = s sum_t L[i][t] R[j][t]` over `2K` terms
//! (`Re L Re B + Im L Im B`). A call handles a batch of memories, chunk by
//! chunk of the `2K` terms, so the chunk of the tables is reused from L1
//! by every memory of the batch; each memory's operations are the same
//! whatever the batch.
//!
//! # Layout
//!
//! Every spectrum (`G`, the rows of `A`, `B` and `L`) is stored *packed* in
//! f32: the bins are padded with zeros to a multiple of [`BLOCK`] (16), and
//! each block of 16 bins is stored as 16 real parts followed by 16
//! imaginary parts, in 64-byte aligned memory. The product does not care in
//! which order the `2K` terms come as long as `L` and `R` agree, so this
//! order lets `L` be formed and multiplied with aligned full-width vector
//! operations only, and the zero padding adds exact zeros.
//!
//! # Precision and order of operations
//!
//! `G` (formed in f64) and the phasor tables are rounded to f32, `L` is
//! formed in f32 (one multiply and one fused multiply-add per part), the
//! products are f32.
//! Each vector lane sums at most [`LANE_TERMS`] (64) products in f32 before
//! its partial sum is added to an f64 lane accumulator; the lanes are summed
//! in f64 at the end and multiplied by `s`. Heatmaps are within ~1e-7 of the f64 values (tested to
//! 1e-5 of the maximum on every path). The blocking is fixed by the shapes,
//! so results depend only on the inputs and on the path chosen for the CPU
//! (AVX-512F, AVX2 + FMA or portable), never on the thread count.
//!
//! # Speed
//!
//! The inner dimension is cut into chunks of [`CHUNK_TERMS`] terms so that
//! the chunk of every `L` and `R` row stays in L1 while all register blocks
//! of the tile pass over it. A register block multiplies up to 4 rows of `L`
//! with up to 5 rows of `R` (AVX-512: 20 accumulators of 16 lanes; each
//! loaded vector feeds 4 or 5 fused multiply-adds).

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use crate::simd::SimdPath as Path;

/// Bins per packed block (one AVX-512 register of f32).
pub(crate) const BLOCK: usize = 16;
/// Products summed per f32 lane before the lane is flushed to f64: bounds
/// the f32 rounding error of a heatmap value to ~64 ulp of the magnitude of
/// a block's terms (the same bound as the former 8-lane, 512-term blocks).
const LANE_TERMS: usize = 64;
/// Terms of the inner dimension per cache chunk (a multiple of `2 BLOCK`).
const CHUNK_TERMS: usize = 256;

/// One 64-byte aligned block of 16 f32.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(64))]
struct Line([f32; BLOCK]);

/// A 64-byte aligned, zero-initialised f32 buffer.
#[derive(Debug, Clone)]
struct AlignedF32(Vec<Line>);

impl AlignedF32 {
    fn zeros(len: usize) -> Self {
        AlignedF32(vec![Line([0.0; BLOCK]); len.div_ceil(BLOCK)])
    }
    fn as_slice(&self) -> &[f32] {
        // SAFETY: `Line` is `repr(C)` around `[f32; 16]` with size 64 and no
        // padding, so the vector's lines are one contiguous run of f32.
        unsafe { std::slice::from_raw_parts(self.0.as_ptr().cast::<f32>(), self.0.len() * BLOCK) }
    }
    fn as_mut_slice(&mut self) -> &mut [f32] {
        // SAFETY: as in `as_slice`; the borrow is unique.
        unsafe {
            std::slice::from_raw_parts_mut(self.0.as_mut_ptr().cast::<f32>(), self.0.len() * BLOCK)
        }
    }
}

/// Packed width (f32 values) of a spectrum of `k` bins.
fn packed_width(k: usize) -> usize {
    2 * k.div_ceil(BLOCK) * BLOCK
}

/// Writes bins `(re[k], im[k])` rounded to f32 into the packed row `dst`
/// (see the module docs); padding bins are zero.
fn pack_row<T: Copy + Into<f64>>(re: &[T], im: &[T], dst: &mut [f32]) {
    pack_weighted(re, im, None, dst);
}

/// [`pack_row`] of `(w_k re[k], w_k im[k])` (`w_k = 1` for `None`; product
/// in f64, then rounded); returns `sum_k w_k (re[k]^2 + im[k]^2)` in f64
/// (16 lane sums in a fixed order). Inlined into the vector builds, where
/// the full blocks vectorise.
#[inline(always)]
fn pack_weighted<T: Copy + Into<f64>>(
    re: &[T],
    im: &[T],
    w: Option<&[f64]>,
    dst: &mut [f32],
) -> f64 {
    let k = re.len();
    let ones = [1.0; BLOCK];
    let mut energy = [0.0f64; BLOCK];
    for (b, out) in dst.chunks_exact_mut(2 * BLOCK).enumerate() {
        let (o_re, o_im) = out.split_at_mut(BLOCK);
        let k0 = b * BLOCK;
        let m = BLOCK.min(k.saturating_sub(k0));
        if m == BLOCK {
            // Full block: fixed-length loops the compiler vectorises.
            let (re, im) = (&re[k0..k0 + BLOCK], &im[k0..k0 + BLOCK]);
            let w = w.map_or(&ones[..], |w| &w[k0..k0 + BLOCK]);
            for lane in 0..BLOCK {
                let (r, i): (f64, f64) = (re[lane].into(), im[lane].into());
                energy[lane] += w[lane] * (r * r + i * i);
                o_re[lane] = (w[lane] * r) as f32;
                o_im[lane] = (w[lane] * i) as f32;
            }
            continue;
        }
        for lane in 0..m {
            let (r, i): (f64, f64) = (re[k0 + lane].into(), im[k0 + lane].into());
            let wk = w.map_or(1.0, |w| w[k0 + lane]);
            energy[lane] += wk * (r * r + i * i);
            o_re[lane] = (wk * r) as f32;
            o_im[lane] = (wk * i) as f32;
        }
        o_re[m..].fill(0.0);
        o_im[m..].fill(0.0);
    }
    energy.iter().sum()
}

/// The group-independent tables of the query: packed `A` (`q_x` rows) and
/// `B` (`q_y` rows).
#[derive(Debug, Clone)]
pub(crate) struct QueryTables {
    rows: usize,
    cols: usize,
    bins: usize,
    width: usize,
    a: AlignedF32,
    b: AlignedF32,
}

impl QueryTables {
    /// Tables from the cell encoding phases: `A_ik = e^{i px[i][k]}`,
    /// `B_jk = e^{i py[j][k]}` (`px`: `q_x` rows, `py`: `q_y` rows of `K`).
    pub(crate) fn from_phases(px: ndarray::ArrayView2<f64>, py: ndarray::ArrayView2<f64>) -> Self {
        let k = px.ncols();
        assert_eq!(py.ncols(), k, "phase tables of different lengths");
        let parts = |p: ndarray::ArrayView2<f64>| -> (Vec<f64>, Vec<f64>) {
            p.iter().map(|v| v.sin_cos()).map(|(s, c)| (c, s)).unzip()
        };
        let (a_re, a_im) = parts(px);
        let (b_re, b_im) = parts(py);
        Self::from_parts(k, &a_re, &a_im, &b_re, &b_im)
    }

    /// Tables from row-major `A` and `B` of `k` bins per row.
    pub(crate) fn from_parts(
        k: usize,
        a_re: &[f64],
        a_im: &[f64],
        b_re: &[f64],
        b_im: &[f64],
    ) -> Self {
        assert!(k > 0, "empty spectra");
        let (rows, cols) = (a_re.len() / k, b_re.len() / k);
        let width = packed_width(k);
        let pack = |re: &[f64], im: &[f64], n: usize| {
            let mut t = AlignedF32::zeros(n * width);
            for (i, dst) in t.as_mut_slice().chunks_exact_mut(width).enumerate() {
                pack_row(&re[i * k..(i + 1) * k], &im[i * k..(i + 1) * k], dst);
            }
            t
        };
        QueryTables {
            rows,
            cols,
            bins: k,
            width,
            a: pack(a_re, a_im, rows),
            b: pack(b_re, b_im, cols),
        }
    }

    /// Elementary operations of one group's query (for work splitting).
    pub(crate) fn work_per_group(&self) -> usize {
        self.rows * self.cols * self.width
    }
}

/// Per-thread scratch of [`query_groups`], grown to the batch size.
#[derive(Debug, Clone)]
pub(crate) struct QueryScratch {
    g: AlignedF32,
    lhs: AlignedF32,
    acc32: Vec<Line>,
    acc64: Vec<[f64; BLOCK]>,
    /// `1 / (D ||M||)` per group (0 for a zero memory).
    scales: Vec<f64>,
}

impl QueryScratch {
    pub(crate) fn new(tables: &QueryTables) -> Self {
        QueryScratch {
            g: AlignedF32::zeros(0),
            lhs: AlignedF32::zeros(tables.rows * CHUNK_TERMS),
            acc32: Vec::new(),
            acc64: Vec::new(),
            scales: Vec::new(),
        }
    }

    /// Sizes the buffers for `groups` groups of `tables` (a scratch made for
    /// other tables grows to these) and zeroes the accumulators.
    fn prepare(&mut self, tables: &QueryTables, groups: usize) {
        let pairs = groups * tables.rows * tables.cols;
        if self.g.0.len() * BLOCK < groups * tables.width {
            self.g = AlignedF32::zeros(groups * tables.width);
        }
        if self.lhs.0.len() * BLOCK < tables.rows * CHUNK_TERMS {
            self.lhs = AlignedF32::zeros(tables.rows * CHUNK_TERMS);
        }
        self.acc32.clear();
        self.acc32.resize(pairs, Line([0.0; BLOCK]));
        self.acc64.clear();
        self.acc64.resize(pairs, [0.0; BLOCK]);
        self.scales.clear();
    }
}

thread_local! {
    /// Each thread's [`QueryScratch`], kept from query to query (a grid
    /// refresh queries a few groups per step, and a scratch made for each
    /// would allocate and zero its accumulators every step).
    static THREAD_SCRATCH: std::cell::RefCell<Option<QueryScratch>> =
        const { std::cell::RefCell::new(None) };
}

/// Runs `f` with this thread's [`QueryScratch`] (made for `tables` at its
/// first use; [`query_groups`] grows it to the tables it is given).
pub(crate) fn with_thread_scratch<R>(
    tables: &QueryTables,
    f: impl FnOnce(&mut QueryScratch) -> R,
) -> R {
    let mut scratch = THREAD_SCRATCH
        .with(|c| c.borrow_mut().take())
        .unwrap_or_else(|| QueryScratch::new(tables));
    let out = f(&mut scratch);
    THREAD_SCRATCH.with(|c| *c.borrow_mut() = Some(scratch));
    out
}

/// One memory to query: its half spectrum `F = re + i im` (length `K`,
/// f32 as the mapper stores it).
#[derive(Debug, Clone, Copy)]
pub(crate) struct GroupSpectrum<'a> {
    pub re: &'a [f32],
    pub im: &'a [f32],
}

/// A vector of f32 lanes. All methods are `unsafe`: the caller must run on
/// a CPU with the vector's instruction set, and pointers must be valid for
/// `LANES` values (`load`, `store`: 64-byte aligned data is always passed).
trait Vector: Copy {
    const LANES: usize;
    /// Register block of the product: rows of `L`, rows of `R`.
    const MAX_ROWS: usize;
    const MAX_COLS: usize;
    unsafe fn zero() -> Self;
    unsafe fn load(p: *const f32) -> Self;
    unsafe fn store(self, p: *mut f32);
    unsafe fn mul(a: Self, b: Self) -> Self;
    /// `a b + c`.
    unsafe fn mul_add(a: Self, b: Self, c: Self) -> Self;
    /// `c - a b`.
    unsafe fn neg_mul_add(a: Self, b: Self, c: Self) -> Self;
    /// `acc[l] += self[l]` in f64, `l < LANES`.
    unsafe fn add_to_f64(self, acc: *mut f64);
}

// The AVX-512 intrinsics are stable since Rust 1.89; `build.rs` sets
// `vsa_avx512` only for such compilers, so the MSRV (1.85) build skips them.
#[cfg(all(target_arch = "x86_64", any(feature = "avx512", vsa_avx512)))]
#[allow(clippy::incompatible_msrv)]
impl Vector for __m512 {
    const LANES: usize = 16;
    const MAX_ROWS: usize = 4;
    const MAX_COLS: usize = 5;
    #[inline(always)]
    unsafe fn zero() -> Self {
        _mm512_setzero_ps()
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        // SAFETY: per the trait contract (valid, 64-byte aligned pointer).
        unsafe { _mm512_load_ps(p) }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        // SAFETY: per the trait contract.
        unsafe { _mm512_store_ps(p, self) }
    }
    #[inline(always)]
    unsafe fn mul(a: Self, b: Self) -> Self {
        _mm512_mul_ps(a, b)
    }
    #[inline(always)]
    unsafe fn mul_add(a: Self, b: Self, c: Self) -> Self {
        _mm512_fmadd_ps(a, b, c)
    }
    #[inline(always)]
    unsafe fn neg_mul_add(a: Self, b: Self, c: Self) -> Self {
        _mm512_fnmadd_ps(a, b, c)
    }
    #[inline(always)]
    unsafe fn add_to_f64(self, acc: *mut f64) {
        let lo = _mm512_cvtps_pd(_mm512_castps512_ps256(self));
        let hi = _mm512_cvtps_pd(_mm256_castpd_ps(_mm512_extractf64x4_pd::<1>(
            _mm512_castps_pd(self),
        )));
        // SAFETY: `acc` is valid for 16 f64 (per the trait contract; the
        // f64 accumulators are `[f64; 16]`), unaligned access is used.
        unsafe {
            _mm512_storeu_pd(acc, _mm512_add_pd(_mm512_loadu_pd(acc), lo));
            _mm512_storeu_pd(acc.add(8), _mm512_add_pd(_mm512_loadu_pd(acc.add(8)), hi));
        }
    }
}

#[cfg(target_arch = "x86_64")]
impl Vector for __m256 {
    const LANES: usize = 8;
    const MAX_ROWS: usize = 2;
    const MAX_COLS: usize = 5;
    #[inline(always)]
    unsafe fn zero() -> Self {
        _mm256_setzero_ps()
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        // SAFETY: per the trait contract (valid, 32-byte aligned pointer).
        unsafe { _mm256_load_ps(p) }
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        // SAFETY: per the trait contract.
        unsafe { _mm256_store_ps(p, self) }
    }
    #[inline(always)]
    unsafe fn mul(a: Self, b: Self) -> Self {
        _mm256_mul_ps(a, b)
    }
    #[inline(always)]
    unsafe fn mul_add(a: Self, b: Self, c: Self) -> Self {
        _mm256_fmadd_ps(a, b, c)
    }
    #[inline(always)]
    unsafe fn neg_mul_add(a: Self, b: Self, c: Self) -> Self {
        _mm256_fnmadd_ps(a, b, c)
    }
    #[inline(always)]
    unsafe fn add_to_f64(self, acc: *mut f64) {
        let lo = _mm256_cvtps_pd(_mm256_castps256_ps128(self));
        let hi = _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(self));
        // SAFETY: `acc` is valid for 8 f64 (per the trait contract).
        unsafe {
            _mm256_storeu_pd(acc, _mm256_add_pd(_mm256_loadu_pd(acc), lo));
            _mm256_storeu_pd(acc.add(4), _mm256_add_pd(_mm256_loadu_pd(acc.add(4)), hi));
        }
    }
}

/// Portable 8-lane vector (plain, unfused arithmetic the compiler may
/// vectorise for the baseline instruction set).
#[derive(Debug, Clone, Copy)]
struct Portable([f32; 8]);

impl Vector for Portable {
    const LANES: usize = 8;
    const MAX_ROWS: usize = 2;
    const MAX_COLS: usize = 4;
    #[inline(always)]
    unsafe fn zero() -> Self {
        Portable([0.0; 8])
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self {
        // SAFETY: per the trait contract, `p` is valid for 8 f32.
        Portable(unsafe { p.cast::<[f32; 8]>().read_unaligned() })
    }
    #[inline(always)]
    unsafe fn store(self, p: *mut f32) {
        // SAFETY: per the trait contract, `p` is valid for 8 f32.
        unsafe { p.cast::<[f32; 8]>().write_unaligned(self.0) }
    }
    #[inline(always)]
    unsafe fn mul(a: Self, b: Self) -> Self {
        Portable(std::array::from_fn(|l| a.0[l] * b.0[l]))
    }
    #[inline(always)]
    unsafe fn mul_add(a: Self, b: Self, c: Self) -> Self {
        Portable(std::array::from_fn(|l| a.0[l] * b.0[l] + c.0[l]))
    }
    #[inline(always)]
    unsafe fn neg_mul_add(a: Self, b: Self, c: Self) -> Self {
        Portable(std::array::from_fn(|l| c.0[l] - a.0[l] * b.0[l]))
    }
    #[inline(always)]
    unsafe fn add_to_f64(self, acc: *mut f64) {
        for (l, v) in self.0.iter().enumerate() {
            // SAFETY: per the trait contract, `acc` is valid for 8 f64.
            unsafe { *acc.add(l) += *v as f64 };
        }
    }
}

/// Terms `start..start + n` of `L[i] = G conj(A_i)` for `rows` rows into
/// `lhs` (rows `CHUNK_TERMS` apart), packed: per block,
/// `Re L = Re G Re A + Im G Im A`, `Im L = Im G Re A - Re G Im A`.
/// Forming `L` chunk by chunk keeps it in L1 for the product.
///
/// # Safety
/// The CPU supports `V`'s instruction set; `g` has `width` values, `a`
/// `rows width`, `lhs` `rows CHUNK_TERMS`, all 64-byte aligned; `start` and
/// `n <= CHUNK_TERMS` are multiples of 32 with `start + n <= width`.
#[inline(always)]
unsafe fn form_lhs<V: Vector>(
    g: *const f32,
    a: *const f32,
    lhs: *mut f32,
    rows: usize,
    width: usize,
    start: usize,
    n: usize,
) {
    for i in 0..rows {
        let mut t = 0;
        while t < n {
            let mut s = 0;
            while s < BLOCK {
                let (o, d) = (start + t + s, i * CHUNK_TERMS + t + s);
                // SAFETY: `o + BLOCK < width` and `d + BLOCK < rows
                // CHUNK_TERMS` (`t` steps by 2 BLOCK below `n`); alignment
                // per the contract (`o`, `d` are multiples of `LANES`).
                unsafe {
                    let (gr, gi) = (V::load(g.add(o)), V::load(g.add(o + BLOCK)));
                    let ar = V::load(a.add(i * width + o));
                    let ai = V::load(a.add(i * width + o + BLOCK));
                    let re = V::mul_add(gr, ar, V::mul(gi, ai));
                    let im = V::neg_mul_add(gr, ai, V::mul(gi, ar));
                    re.store(lhs.add(d));
                    im.store(lhs.add(d + BLOCK));
                }
                s += V::LANES;
            }
            t += 2 * BLOCK;
        }
    }
}

/// Register block: `acc[a][b] += sum_t l[a][t] r[b][t]` lane-wise over `n`
/// terms (a multiple of `LANES`), for `R` rows of `l` (`CHUNK_TERMS` apart)
/// and `C` rows of `r` (`width` apart). `acc` holds the f32 lane sums of
/// pair `(a, b)` at `acc[a * acc_stride + b]`; with `flush` they are then
/// added to the f64 lane sums at the same index of `acc64` and reset to 0
/// (straight from the registers).
///
/// # Safety
/// As [`form_lhs`]; all rows valid for `n` values from the pointers.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn block<V: Vector, const R: usize, const C: usize>(
    l: *const f32,
    r: *const f32,
    width: usize,
    n: usize,
    acc: *mut Line,
    acc64: *mut [f64; BLOCK],
    acc_stride: usize,
    flush: bool,
) {
    // SAFETY: per the function contract.
    unsafe {
        let mut s = [[V::zero(); C]; R];
        for (a, row) in s.iter_mut().enumerate() {
            for (b, v) in row.iter_mut().enumerate() {
                *v = V::load(acc.add(a * acc_stride + b).cast::<f32>());
            }
        }
        let mut t = 0;
        while t < n {
            let mut rv = [V::zero(); C];
            for (b, v) in rv.iter_mut().enumerate() {
                *v = V::load(r.add(b * width + t));
            }
            for (a, row) in s.iter_mut().enumerate() {
                let lv = V::load(l.add(a * CHUNK_TERMS + t));
                for (b, v) in row.iter_mut().enumerate() {
                    *v = V::mul_add(lv, rv[b], *v);
                }
            }
            t += V::LANES;
        }
        for (a, row) in s.iter().enumerate() {
            for (b, v) in row.iter().enumerate() {
                let at = a * acc_stride + b;
                if flush {
                    v.add_to_f64(acc64.add(at).cast::<f64>());
                    V::zero().store(acc.add(at).cast::<f32>());
                } else {
                    v.store(acc.add(at).cast::<f32>());
                }
            }
        }
    }
}

/// `(start, len)` of `ceil(n / max)` consecutive blocks of near-equal size
/// (the first `n mod count` one longer) covering `0..n`.
fn split(n: usize, max: usize) -> impl Iterator<Item = (usize, usize)> {
    let count = n.div_ceil(max);
    let (base, extra) = (n / count.max(1), n % count.max(1));
    (0..count).map(move |c| (c * base + c.min(extra), base + usize::from(c < extra)))
}

/// Calls `block::<V, r, c>` for run-time `r <= 4`, `c <= 5`.
macro_rules! block_dispatch {
    ($v:ty, $r:expr, $c:expr, $args:tt) => {
        block_dispatch!(@rows $v, $r, $c, $args, [1, 2, 3, 4])
    };
    (@rows $v:ty, $r:expr, $c:expr, $args:tt, [$($rr:literal),*]) => {
        match $r {
            $($rr => block_dispatch!(@cols $v, $rr, $c, $args, [1, 2, 3, 4, 5]),)*
            _ => unreachable!("row block too large"),
        }
    };
    (@cols $v:ty, $rr:literal, $c:expr, $args:tt, [$($cc:literal),*]) => {
        match $c {
            $($cc => block::<$v, $rr, $cc> $args,)*
            _ => unreachable!("column block too large"),
        }
    };
}

/// The whole query of a batch of groups on vector type `V` (see the module
/// docs): chunk by chunk of the inner dimension, every group of the batch
/// in turn, so the chunk of `A` and `B` stays in L1 for all groups. The
/// operations applied to one group do not depend on the other groups.
///
/// # Safety
/// The CPU supports `V`'s instruction set; `scratch` is prepared for the
/// groups; shapes are checked.
#[inline(always)]
unsafe fn query_body<V: Vector>(
    tables: &QueryTables,
    weights: &[f64],
    dim: f64,
    spectra: &[GroupSpectrum],
    scratch: &mut QueryScratch,
    out: &mut [f64],
) {
    let (rows, cols, width) = (tables.rows, tables.cols, tables.width);
    let groups = spectra.len();
    for (spec, dst) in spectra
        .iter()
        .zip(scratch.g.as_mut_slice().chunks_exact_mut(width))
    {
        // ||M||^2 = sum_k w_k |F_k|^2 / D; the heatmap is scaled by
        // 1 / (D ||M||) in f64 at the end.
        let n2 = pack_weighted(spec.re, spec.im, Some(weights), dst);
        let norm = (n2 / dim).sqrt();
        let ok = norm > 0.0 && norm.is_finite();
        scratch
            .scales
            .push(if ok { 1.0 / (dim * norm) } else { 0.0 });
    }
    let pairs = rows * cols;
    let (g, a) = (scratch.g.as_slice().as_ptr(), tables.a.as_slice().as_ptr());
    let l = scratch.lhs.as_mut_slice().as_mut_ptr();
    let r = tables.b.as_slice().as_ptr();
    let acc = scratch.acc32.as_mut_ptr();
    let acc64 = scratch.acc64.as_mut_ptr();
    let flush_every = LANE_TERMS * V::LANES;
    let (mut start, mut since_flush) = (0, 0);
    while start < width {
        let n = CHUNK_TERMS.min(width - start);
        // Flush after this chunk if the next one would pass `LANE_TERMS`
        // terms per lane, and after the last one.
        let flush = since_flush + n + CHUNK_TERMS > flush_every || start + n == width;
        for grp in 0..groups {
            // SAFETY: the packed buffers have `width` values per row (`lhs`:
            // `CHUNK_TERMS`), 64-byte aligned rows, `width` a multiple of 32
            // (`packed_width`), so is `start`; `g` holds `groups` rows; the
            // CPU supports `V`.
            unsafe { form_lhs::<V>(g.add(grp * width), a, l, rows, width, start, n) };
            for (i0, rb) in split(rows, V::MAX_ROWS) {
                for (j0, cb) in split(cols, V::MAX_COLS) {
                    // SAFETY: rows `i0..i0 + rb` of `L`, `j0..j0 + cb` of
                    // `R` and the accumulators of pairs `(i0.., j0..)` of
                    // group `grp` exist; the chunk `start..start + n` lies
                    // within a row; the CPU supports `V`.
                    unsafe {
                        block_dispatch!(
                            V,
                            rb,
                            cb,
                            (
                                l.add(i0 * CHUNK_TERMS),
                                r.add(j0 * width + start),
                                width,
                                n,
                                acc.add(grp * pairs + i0 * cols + j0),
                                acc64.add(grp * pairs + i0 * cols + j0),
                                cols,
                                flush
                            )
                        )
                    };
                }
            }
        }
        start += n;
        since_flush = if flush { 0 } else { since_flush + n };
    }
    let pairs_of = scratch.acc64.chunks_exact(pairs);
    for ((o, a64), &scale) in out
        .chunks_exact_mut(pairs)
        .zip(pairs_of)
        .zip(&scratch.scales)
    {
        for (o, a) in o.iter_mut().zip(a64) {
            // A zero memory gives 0 (not 0 times a non-finite sum).
            *o = if scale == 0.0 {
                0.0
            } else {
                a[..V::LANES].iter().sum::<f64>() * scale
            };
        }
    }
}

/// [`query_groups`] on a given path (which the CPU must support).
///
/// # Panics
/// If the CPU lacks `path`'s instruction set, or on mismatched shapes.
pub(crate) fn query_groups_on(
    path: Path,
    tables: &QueryTables,
    weights: &[f64],
    dim: f64,
    spectra: &[GroupSpectrum],
    scratch: &mut QueryScratch,
    out: &mut [f64],
) {
    let k = tables.bins;
    assert!(
        weights.len() == k
            && spectra.iter().all(|g| g.re.len() == k && g.im.len() == k)
            && out.len() == spectra.len() * tables.rows * tables.cols,
        "query shapes"
    );
    assert!(path.supported(), "path not supported here");
    scratch.prepare(tables, spectra.len());
    match path {
        #[cfg(all(target_arch = "x86_64", any(feature = "avx512", vsa_avx512)))]
        Path::Avx512 => {
            #[target_feature(enable = "avx512f")]
            #[allow(clippy::incompatible_msrv)]
            unsafe fn run(
                t: &QueryTables,
                w: &[f64],
                d: f64,
                g: &[GroupSpectrum],
                s: &mut QueryScratch,
                out: &mut [f64],
            ) {
                // SAFETY: this function is compiled for AVX-512F; `s` is
                // prepared for `g`.
                unsafe { query_body::<__m512>(t, w, d, g, s, out) }
            }
            // SAFETY: the CPU supports AVX-512F (asserted above).
            unsafe { run(tables, weights, dim, spectra, scratch, out) }
        }
        #[cfg(target_arch = "x86_64")]
        Path::Avx2 => {
            #[target_feature(enable = "avx2,fma")]
            unsafe fn run(
                t: &QueryTables,
                w: &[f64],
                d: f64,
                g: &[GroupSpectrum],
                s: &mut QueryScratch,
                out: &mut [f64],
            ) {
                // SAFETY: this function is compiled for AVX2 and FMA; `s`
                // is prepared for `g`.
                unsafe { query_body::<__m256>(t, w, d, g, s, out) }
            }
            // SAFETY: the CPU supports AVX2 and FMA (asserted above).
            unsafe { run(tables, weights, dim, spectra, scratch, out) }
        }
        // Paths this build lacks are never `supported()` (asserted above).
        #[cfg(not(all(target_arch = "x86_64", any(feature = "avx512", vsa_avx512))))]
        Path::Avx512 => unreachable!("AVX-512 is not built in"),
        #[cfg(not(target_arch = "x86_64"))]
        Path::Avx2 => unreachable!("AVX2 needs x86-64"),
        // SAFETY: portable code needs no special instructions; `scratch` is
        // prepared for `spectra`.
        Path::Portable => unsafe {
            query_body::<Portable>(tables, weights, dim, spectra, scratch, out)
        },
    }
}

/// Heatmaps of a batch of tiles and classes: for memory `g` with half
/// spectrum `F_g` (length `K`) and half-spectrum weights `w`,
/// `out[g q_x q_y + i q_y + j] = Re sum_k w_k F_gk conj(A_ik) conj(B_jk) / (D ||M_g||)`,
/// `||M_g||^2 = sum_k w_k |F_gk|^2 / D`, and 0 for a zero (or
/// non-finite) memory; on the fastest path of this CPU (see the module
/// docs for the precision). Each group's result does not depend on the
/// rest of the batch.
pub(crate) fn query_groups(
    tables: &QueryTables,
    weights: &[f64],
    dim: f64,
    spectra: &[GroupSpectrum],
    scratch: &mut QueryScratch,
    out: &mut [f64],
) {
    query_groups_on(Path::best(), tables, weights, dim, spectra, scratch, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic test data: `F`, weights, `A`, `B` and the f64
    /// reference heatmap.
    struct Case {
        k: usize,
        dim: f64,
        f_re: Vec<f32>,
        f_im: Vec<f32>,
        weights: Vec<f64>,
        tables: QueryTables,
        want: Vec<f64>,
    }

    impl Case {
        fn spectrum(&self) -> GroupSpectrum<'_> {
            GroupSpectrum {
                re: &self.f_re,
                im: &self.f_im,
            }
        }
    }

    fn case(k: usize, qx: usize, qy: usize) -> Case {
        let wave = |i: usize, f: f64| (i as f64 * f).sin();
        let f_re: Vec<f32> = (0..k).map(|i| (wave(i, 0.37) * 30.0) as f32).collect();
        let f_im: Vec<f32> = (0..k).map(|i| (wave(i, 1.91) * 30.0) as f32).collect();
        let (fr, fi) = (|i: usize| f_re[i] as f64, |i: usize| f_im[i] as f64);
        let a_re: Vec<f64> = (0..qx * k).map(|i| wave(i, 0.53)).collect();
        let a_im: Vec<f64> = (0..qx * k).map(|i| wave(i, 2.17)).collect();
        let b_re: Vec<f64> = (0..qy * k).map(|i| wave(i, 0.71)).collect();
        let b_im: Vec<f64> = (0..qy * k).map(|i| wave(i, 1.13)).collect();
        // Half-spectrum weights of an even dimension D = 2 (K - 1).
        let weights: Vec<f64> = (0..k)
            .map(|i| if i == 0 || i + 1 == k { 1.0 } else { 2.0 })
            .collect();
        let dim = (2 * k.max(2) - 2) as f64;
        let n2: f64 = (0..k)
            .map(|i| weights[i] * (fr(i) * fr(i) + fi(i) * fi(i)))
            .sum();
        let scale = 1.0 / (dim * (n2 / dim).sqrt());
        let mut want = vec![0.0; qx * qy];
        for i in 0..qx {
            for j in 0..qy {
                // Re sum_k w_k F_k conj(A_ik) conj(B_jk) / (D ||M||), in f64.
                for kk in 0..k {
                    let (gr, gi) = (weights[kk] * fr(kk), weights[kk] * fi(kk));
                    let (ar, ai) = (a_re[i * k + kk], -a_im[i * k + kk]);
                    let (br, bi) = (b_re[j * k + kk], -b_im[j * k + kk]);
                    let (pr, pi) = (gr * ar - gi * ai, gr * ai + gi * ar);
                    want[i * qy + j] += (pr * br - pi * bi) * scale;
                }
            }
        }
        let tables = QueryTables::from_parts(k, &a_re, &a_im, &b_re, &b_im);
        Case {
            k,
            dim,
            f_re,
            f_im,
            weights,
            tables,
            want,
        }
    }

    fn worst_error(got: &[f64], want: &[f64]) -> (f64, f64) {
        let worst = got
            .iter()
            .zip(want)
            .map(|(g, w)| (g - w).abs())
            .fold(0.0, f64::max);
        (worst, want.iter().map(|w| w.abs()).fold(0.0, f64::max))
    }

    #[test]
    fn the_thread_scratch_serves_tables_of_any_size_in_turn() {
        // Small, larger (more rows and a longer spectrum: the scratch made
        // for the first must grow), small again: each query equals one with
        // a scratch of its own, bit for bit.
        let cases = [
            case(33, 2, 3),
            case(700, 13, 5),
            case(33, 2, 3),
            case(129, 4, 6),
        ];
        for c in &cases {
            let spectra = [c.spectrum()];
            let run = |scratch: &mut QueryScratch| {
                let mut out = vec![0.0; c.want.len()];
                query_groups(&c.tables, &c.weights, c.dim, &spectra, scratch, &mut out);
                out
            };
            let fresh = run(&mut QueryScratch::new(&c.tables));
            let reused = with_thread_scratch(&c.tables, run);
            assert_eq!(
                fresh.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                reused.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                "K = {}",
                c.k
            );
            let (worst, scale) = worst_error(&reused, &c.want);
            assert!(worst < 1e-5 * scale, "worst {worst} against {scale}");
        }
    }

    #[test]
    fn f32_query_matches_f64_products_for_all_block_shapes() {
        // K = 700: 2K = 1400 spans several chunks and flush blocks and ends
        // in a padded block; q_x = 5, q_y = 12 give row blocks of 3 + 2 and
        // column blocks of 4 + 4 + 4 (AVX-512), 5 + 5 + 2 (AVX2).
        let c = case(700, 5, 12);
        let mut out = vec![0.0; 5 * 12];
        let mut scratch = QueryScratch::new(&c.tables);
        let spectra = [c.spectrum()];
        query_groups(
            &c.tables,
            &c.weights,
            c.dim,
            &spectra,
            &mut scratch,
            &mut out,
        );
        let (worst, scale) = worst_error(&out, &c.want);
        assert!(scale > 1e-3, "degenerate test data");
        assert!(worst < 1e-5 * scale, "worst {worst} against {scale}");
    }

    #[test]
    fn every_available_path_matches_the_f64_reference() {
        let paths = Path::available();
        assert!(paths.contains(&Path::Portable));
        #[cfg(all(target_arch = "x86_64", any(feature = "avx512", vsa_avx512)))]
        if std::arch::is_x86_feature_detected!("avx512f") {
            assert!(paths.contains(&Path::Avx512));
        }
        // Shapes: every row-block size 1..=4 and column-block size 1..=5 of
        // each path occurs; K = 33 is mostly padding, K = 2049 the
        // MarsExplorer spectrum (several flushes of 64 terms per lane).
        for (k, qx, qy) in [
            (2049, 10, 10),
            (33, 13, 13),
            (300, 1, 1),
            (300, 3, 7),
            (129, 4, 6),
            (129, 9, 9),
            (64, 2, 3),
        ] {
            let c = case(k, qx, qy);
            let cells = qx * qy;
            let mut scratch = QueryScratch::new(&c.tables);
            for &path in &paths {
                let mut out = vec![f64::NAN; cells];
                let spectra = [c.spectrum()];
                query_groups_on(
                    path,
                    &c.tables,
                    &c.weights,
                    c.dim,
                    &spectra,
                    &mut scratch,
                    &mut out,
                );
                let (worst, scale) = worst_error(&out, &c.want);
                assert!(scale > 1e-4, "degenerate test data for {k} {qx} {qy}");
                assert!(
                    worst <= 1e-5 * scale,
                    "{path:?} K {k} {qx}x{qy}: worst {worst} against {scale}"
                );
                // In a batch, after a zero and a doubled spectrum (which
                // normalises to the same heatmap, exactly: scaling by 2 is
                // exact) and with a reused scratch, the group gives
                // bitwise the same result.
                let zero = vec![0.0f32; k];
                let (re2, im2): (Vec<f32>, Vec<f32>) = c
                    .f_re
                    .iter()
                    .zip(&c.f_im)
                    .map(|(r, i)| (2.0 * r, 2.0 * i))
                    .unzip();
                let batch = [
                    GroupSpectrum {
                        re: &zero,
                        im: &zero,
                    },
                    GroupSpectrum { re: &re2, im: &im2 },
                    c.spectrum(),
                ];
                let mut again = vec![f64::NAN; 3 * cells];
                query_groups_on(
                    path,
                    &c.tables,
                    &c.weights,
                    c.dim,
                    &batch,
                    &mut scratch,
                    &mut again,
                );
                assert!(
                    again[..cells].iter().all(|&v| v == 0.0),
                    "{path:?} zero memory"
                );
                assert_eq!(&again[cells..2 * cells], &out[..], "{path:?} doubled");
                assert_eq!(
                    &again[2 * cells..],
                    &out[..],
                    "{path:?} depends on the batch"
                );
            }
            assert_eq!(c.k, k);
        }
    }

    #[test]
    fn blocks_split_rows_evenly_and_cover_them() {
        for n in 1..30 {
            for max in 1..6 {
                let blocks: Vec<_> = split(n, max).collect();
                assert_eq!(blocks.len(), n.div_ceil(max));
                let mut next = 0;
                for &(start, len) in &blocks {
                    assert_eq!(start, next);
                    assert!((1..=max).contains(&len));
                    next += len;
                }
                assert_eq!(next, n);
                let (lo, hi) = (
                    blocks.iter().map(|b| b.1).min().unwrap(),
                    blocks.iter().map(|b| b.1).max().unwrap(),
                );
                assert!(hi - lo <= 1, "{n} {max}: {blocks:?}");
            }
        }
    }

    #[test]
    fn packing_puts_parts_in_blocks_and_zero_pads() {
        let re: Vec<f64> = (0..20).map(|k| k as f64).collect();
        let im: Vec<f64> = (0..20).map(|k| -(k as f64)).collect();
        let mut dst = vec![7.0f32; packed_width(20)];
        pack_row(&re, &im, &mut dst);
        assert_eq!(dst.len(), 64);
        assert_eq!(dst[3], 3.0);
        assert_eq!(dst[16 + 3], -3.0);
        assert_eq!(dst[32 + 1], 17.0);
        assert_eq!(dst[48 + 1], -17.0);
        assert!(dst[32 + 4..48]
            .iter()
            .chain(&dst[48 + 4..])
            .all(|&v| v == 0.0));
    }
}
