//! Fourier-domain accumulation kernels of the exact VSA-OGM mapper.
//!
//! A memory vector is held as its half spectrum `F_k`, `k = 0..K` (f32).
//! Adding a point with tile-local coordinates `(x, y)` adds
//! `e^{i (a_k x + b_k y)}` to every bin, with `a_k = phi^X_k / l`,
//! `b_k = phi^Y_k / l`. Work is cut into fixed chunks of [`CHUNK`] bins;
//! inside a chunk every bin's sum is accumulated in input order, so results
//! do not depend on how chunks are spread over threads.
//!
//! # Ray runs ([`add_runs`], single precision)
//!
//! A run is `n` consecutive, evenly spaced points of one ray in one tile:
//! points `m_0 + (j - (n - 1)/2) s` for `j = 0..n`, with midpoint `m_0`
//! (tile-local) and ray step `s`. Its contribution to bin `k` is, exactly,
//!
//! `sum_j e^{i (theta_k + (j - (n-1)/2) delta_k)} = e^{i theta_k} U_{n-1}(cos(delta_k / 2))`
//!
//! with `theta_k = a_k m_x + b_k m_y`, `delta_k = a_k s_x + b_k s_y` and
//! `U_{n-1}(cos h) = sin(n h) / sin(h)` the Chebyshev polynomial of the
//! second kind (`U_0 = 1`, `U_1 = 2c`, `U_{m+1} = 2c U_m - U_{m-1}`): no
//! division and no singular case at `delta_k = 0 mod 2 pi`. It is evaluated
//! in Reinsch's form (see `chebyshev_u`) from `e = 1 - |cos(delta_k/2)|`
//! `= 2 min(sin^2 g, cos^2 g)`, `g = delta_k / 4`, and
//! `U_m(-c) = (-1)^m U_m(c)`: `2 (n - 1)` operations per bin, accurate near
//! `cos = +-1` too. A single point is a run of one (`U_0 = 1`). Per run and
//! bin this costs one sincos (of the midpoint's phase) plus the recurrence,
//! plus one sincos per ray with runs longer than one.
//!
//! A ray's end point usually lies one step past the last point of the run
//! before it, in the same tile, `(n + 1) h` (`h = delta_k / 2`) past that
//! run's midpoint. Its phasor is then derived without a sincos:
//! `e^{i theta_k} (T_{n+1}(cos h) + i sin h U_n(cos h))`, with the
//! Chebyshev polynomial of the first kind `T_{n+1} = D_n - e U_n` in the
//! same Reinsch variables (`D_n = U_n - U_{n-1}`) and
//! `sin h = 2 sin g cos g`.
//!
//! # Doubled end points (interpolation `M = 1`)
//!
//! With one free point per ray, `p = (o + e) / 2` for sensor origin `o`
//! and end point `e`, so in the end's tile frame `e_l = 2 p_l - v` with
//! the virtual origin `v = o + O_t' - 2 O_t` (`O_t`, `O_t'`: tile origins
//! of `p` and `e`; `v = o_l` when both share a tile), and
//!
//! `e^{i theta_e} = (e^{i theta_p})^2 e^{-i theta_v}`,
//! `(e^{i theta_p})^2 = 1 - 2 sin^2 theta_p + 2 i sin theta_p cos theta_p`.
//!
//! The rays sharing an [`Origin`] (same tiles and end slot) therefore add
//! only `sin^2 theta_p` and `sin theta_p cos theta_p` (one FMA each) to
//! per-origin f32 sums while their free point's phasor is made; after the
//! block's runs, `e^{-i theta_v} (n - 2 sum sin^2 + 2 i sum sin cos)` goes
//! to the end slot: one sincos per origin and bin instead of one per end
//! point. `theta_v` is computed in f64 and reduced to `[-pi, pi]` before
//! the f32 sincos, as its rounding is common to all the origin's rays.
//! Error: the square doubles the free point's phase error, so a doubled
//! end point carries up to `2 (|theta_p| 2^-23 + 2e-7) + 4e-7` (twice the
//! per-point bound below, `|theta_p|` within the tile bound), plus the f32
//! rounding of the sums (`t 2^-24` of their magnitude for `t` rays).
//!
//! # Precision
//!
//! Phasors and run sums are computed in f32 (16 lanes under AVX-512, in
//! blocks of 128 bins) with [`sincos32`]; per slot, up to `flush_terms`
//! consecutive terms are summed in an f32 partial sum, then added to the
//! (f32) memory, in input order. Precision contract: each term carries the
//! f32 rounding of its phase argument (`|theta| 2^-23` at most, the argument
//! being bounded by the caller to [`MAX_PHASE_F32`] via the tile size) plus
//! ~2e-7 from the sincos and `O(n)` f32 ulp from the recurrence (runs are
//! capped at [`MAX_RUN`] points); an f32 partial sum of `t` terms adds at
//! most `t 2^-24` of its magnitude, and each addition to the memory rounds
//! by at most `2^-24` of the memory's magnitude, so a memory that received
//! `f` flushes carries a relative rounding of about `sqrt(f) 2^-24`
//! (`f 2^-24` at worst).
//!
//! The loops over bins are written to vectorise: on x86-64 with AVX2 and
//! FMA the same code is compiled a second time with those features (and
//! fused multiply-adds) and picked at run time. Results are therefore
//! identical at any thread count on one machine, but may differ in the last
//! bits between machines with and without FMA. An AVX-512 build is added
//! as well when the compiler supports it (Rust >= 1.89, detected by
//! `build.rs`; the cargo feature `avx512` forces it); it gives the same
//! results as the AVX2 + FMA build (same fused operations). The `_on`
//! variants run an explicitly chosen path, so tests cover every path the
//! machine has.

use crate::vsa::fastmath::{sincos32, sincos_with, Fused, MulAdd, Unfused};

#[cfg(doc)]
use crate::vsa::fastmath::MAX_PHASE_F32;

/// `1 / (2 pi)`.
const FRAC_1_TAU: f64 = 1.0 / std::f64::consts::TAU;
const TAU: f64 = std::f64::consts::TAU;
/// `x + ROUND_MAGIC - ROUND_MAGIC` rounds `|x| < 2^51` to an integer.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// Frequency bins per work item.
pub(crate) const CHUNK: usize = 256;

/// Bins per inner block of the f32 run kernel: eight 16-lane vectors, so the
/// recurrence has eight independent dependency chains in flight.
const BLOCK: usize = 128;

/// Longest run [`add_runs`] is given (the mapper splits longer ones): bounds
/// the rounding of the Chebyshev recurrence (see the module docs).
pub(crate) const MAX_RUN: u32 = 32;

/// `n` consecutive points of a ray lying in one tile, centred on `mid`
/// (tile-local metres); `slot` is the accumulator slot (class and tile).
/// `n = 0` marks a single point one ray step past the last point of the
/// run before it in the same ray and tile (the ray's end point): its
/// phasor is derived from that run's (see the module docs), `mid` unused.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Run {
    pub mid: [f32; 2],
    pub n: u32,
    pub slot: u32,
}

/// A ray of a scan: its runs are `runs` (indices into the run list), its
/// points are `4 quarter_step` (metres) apart. Lone points (batch updates) are
/// runs of one in a ray whose `quarter_step` is unused.
///
/// `end_origin: Some(o)` marks a ray whose last run is a single point `p`
/// followed by an end point `2 p - v` (in the end's tile frame, with
/// `v = origins[o].v`) that is not in `runs`: it goes to origin `o`'s slot,
/// derived by doubling (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct Ray {
    pub quarter_step: [f32; 2],
    pub runs: std::ops::Range<usize>,
    pub end_origin: Option<u32>,
}

/// A virtual origin `v` (tile-local metres, see the module docs) and the
/// slot of the end points derived from it. `v` is kept in f64: its phase
/// enters every end point derived from it alike, so its rounding would not
/// average out.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Origin {
    pub v: [f64; 2],
    pub slot: u32,
}

pub(crate) use crate::simd::SimdPath;

macro_rules! simd_dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident / $on:ident / $body:ident ($($arg:ident : $ty:ty),* $(,)?)) => {
        $(#[$m])*
        #[inline]
        $vis fn $name($($arg: $ty),*) {
            $on(SimdPath::best(), $($arg),*)
        }

        /// The same on an explicit path; a path the CPU lacks runs the
        /// portable code.
        #[allow(clippy::too_many_arguments)]
        $vis fn $on(path: SimdPath, $($arg: $ty),*) {
            #[cfg(all(target_arch = "x86_64", any(feature = "avx512", vsa_avx512)))]
            if path == SimdPath::Avx512 {
                #[target_feature(enable = "avx512f,avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx512($($arg: $ty),*) {
                    $body::<Fused>($($arg),*)
                }
                if SimdPath::Avx512.supported() {
                    // SAFETY: the CPU supports AVX-512F and FMA, checked just above.
                    return unsafe { avx512($($arg),*) };
                }
            }
            #[cfg(target_arch = "x86_64")]
            if path != SimdPath::Portable {
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) {
                    $body::<Fused>($($arg),*)
                }
                if SimdPath::Avx2.supported() {
                    // SAFETY: the CPU supports AVX2 and FMA, checked just above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            let _ = path;
            $body::<Unfused>($($arg),*)
        }
    };
}

#[inline(always)]
fn points_body<A: MulAdd>(
    a: &[f64],
    b: &[f64],
    points: &[[f64; 2]],
    re: &mut [f64],
    im: &mut [f64],
) {
    let n = a.len();
    let (b, re, im) = (&b[..n], &mut re[..n], &mut im[..n]);
    for p in points {
        let (x, y) = (p[0], p[1]);
        for k in 0..n {
            let (s, c) = sincos_with::<A>(A::mul_add(a[k], x, b[k] * y));
            re[k] += c;
            im[k] += s;
        }
    }
}

simd_dispatch! {
    /// `(re, im) += sum_p e^{i (a_k x_p + b_k y_p)}`, point by point in
    /// order, in f64 (the accurate path, for phases beyond
    /// [`MAX_PHASE_F32`]).
    pub(crate) fn add_points / add_points_on / points_body(
        a: &[f64], b: &[f64], points: &[[f64; 2]], re: &mut [f64], im: &mut [f64],
    )
}

/// `U_m(c) = U_m(1 - e)` per lane from `m2e = -2e`, `0 <= e <= 1`, by
/// Reinsch's form of the recurrence: with `D_k = U_k - U_{k-1}`,
/// `D_{k+1} = D_k - 2e U_k`, `U_{k+1} = U_k + D_{k+1}` (`U_0 = D_0 = 1`).
/// Near `c = 1` (small `e`, where `U_m` is most sensitive to `c`) this
/// keeps the rounding at `O(m)` ulp; the plain `2c U_k - U_{k-1}` would
/// lose `O(m^3)` ulp to the rounding of `c` itself.
/// Returns `(U_m, D_m)`.
#[inline(always)]
fn chebyshev_u<A: MulAdd, const W: usize>(m2e: &[f32; W], m: u32) -> ([f32; W], [f32; W]) {
    let mut u = [1.0f32; W];
    let mut d = [1.0f32; W];
    for _ in 0..m {
        for i in 0..W {
            d[i] = A::mul_add32(m2e[i], u[i], d[i]);
            u[i] += d[i];
        }
    }
    (u, d)
}

/// Bins per block of the tail of a chunk that does not fill a [`BLOCK`]
/// (one 16-lane vector), so that e.g. the single last bin of `K = 2049`
/// does not cost a whole block.
const TAIL_BLOCK: usize = 16;

/// Per-slot f32 partial sums of one block and their term counts, and per
/// origin the f32 sums `sum sin^2 theta_p`, `sum sin theta_p cos theta_p`
/// over the points before its end points, and their count.
///
/// All zeros between blocks: a block ends by flushing every slot that
/// holds terms (a slot's sums change only with its term count) and by
/// clearing every origin's sums, so the buffers are reused from call to
/// call (one set per thread, [`PARTIALS`]) without being zeroed again.
#[derive(Default)]
struct Partials {
    acc: Vec<f32>,
    terms: Vec<u32>,
    squares: Vec<f32>,
    doubled: Vec<u32>,
}

thread_local! {
    /// Each thread's [`Partials`]: [`add_runs`] runs once per chunk of bins,
    /// several times per scan, and would otherwise allocate four zeroed
    /// buffers each time.
    static PARTIALS: std::cell::RefCell<Partials> = std::cell::RefCell::default();
}

impl Partials {
    /// Sizes the (all-zero) buffers for `slots` slots and `origins` origins.
    fn size_for(&mut self, slots: usize, origins: usize) {
        debug_assert!(self.is_clear(), "partial sums left between calls");
        self.acc.resize(2 * BLOCK * slots, 0.0);
        self.terms.resize(slots, 0);
        self.squares.resize(2 * BLOCK * origins, 0.0);
        self.doubled.resize(origins, 0);
    }

    fn is_clear(&self) -> bool {
        self.acc.iter().chain(&self.squares).all(|&v| v == 0.0)
            && self.terms.iter().chain(&self.doubled).all(|&n| n == 0)
    }

    /// Adds slot `s`'s partial sums (block width `W`, `w` valid bins from
    /// bin `start`) to the memory and clears them.
    #[inline(always)]
    fn flush<const W: usize>(&mut self, s: usize, start: usize, w: usize, out: &mut [&mut [f32]]) {
        let (ar, ai) = self.acc[2 * s * W..2 * (s + 1) * W].split_at_mut(W);
        for (d, v) in out[2 * s][start..start + w].iter_mut().zip(&ar[..w]) {
            *d += *v;
        }
        for (d, v) in out[2 * s + 1][start..start + w].iter_mut().zip(&ai[..w]) {
            *d += *v;
        }
        ar.fill(0.0);
        ai.fill(0.0);
        self.terms[s] = 0;
    }

    /// Counts a term added to slot `s`, flushing after `flush_terms`.
    #[inline(always)]
    fn count_term<const W: usize>(
        &mut self,
        s: usize,
        flush_terms: u32,
        start: usize,
        w: usize,
        out: &mut [&mut [f32]],
    ) {
        self.terms[s] += 1;
        if self.terms[s] >= flush_terms {
            self.flush::<W>(s, start, w, out);
        }
    }
}

/// Adds the phasor `e^{i theta}` of the point `mid` to `(ar, ai)`.
#[inline(always)]
fn add_point<A: MulAdd, const W: usize>(
    ab: &[f32; W],
    bb: &[f32; W],
    [mx, my]: [f32; 2],
    ar: &mut [f32],
    ai: &mut [f32],
) {
    let (ar, ai) = (&mut ar[..W], &mut ai[..W]);
    for i in 0..W {
        let (s, c) = sincos32::<A>(A::mul_add32(ab[i], mx, bb[i] * my));
        ar[i] += c;
        ai[i] += s;
    }
}

/// [`add_point`], and adds `sin^2 theta` and `sin theta cos theta` to the
/// halves of `squares` (see the module docs on doubled end points).
#[inline(always)]
fn add_point_and_square<A: MulAdd, const W: usize>(
    ab: &[f32; W],
    bb: &[f32; W],
    [mx, my]: [f32; 2],
    ar: &mut [f32],
    ai: &mut [f32],
    squares: &mut [f32],
) {
    let (ar, ai) = (&mut ar[..W], &mut ai[..W]);
    let (ss, sc) = squares.split_at_mut(W);
    let (ss, sc) = (&mut ss[..W], &mut sc[..W]);
    for i in 0..W {
        let (s, c) = sincos32::<A>(A::mul_add32(ab[i], mx, bb[i] * my));
        ar[i] += c;
        ai[i] += s;
        ss[i] = A::mul_add32(s, s, ss[i]);
        sc[i] = A::mul_add32(s, c, sc[i]);
    }
}

/// One block of `W` bins (`w <= W` valid, from bin `start`) of [`add_runs`].
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn block_body<A: MulAdd, const W: usize>(
    a: &[f32],
    b: &[f32],
    start: usize,
    rays: &[Ray],
    runs: &[Run],
    origins: &[Origin],
    flush_terms: u32,
    partials: &mut Partials,
    out: &mut [&mut [f32]],
) {
    let w = W.min(a.len() - start);
    let (mut ab, mut bb) = ([0.0f32; W], [0.0f32; W]);
    ab[..w].copy_from_slice(&a[start..start + w]);
    bb[..w].copy_from_slice(&b[start..start + w]);
    // Per lane, for the current ray: `-2e` with `e = 1 - |cos(delta/2)|`,
    // the sign of `cos(delta/2)` and `sin(delta/2)`.
    let (mut m2e, mut sign, mut sin_h) = ([0.0f32; W], [1.0f32; W], [0.0f32; W]);
    // The phasor of a derived end point (`n = 0`), made with the run before it.
    let (mut end_re, mut end_im) = ([0.0f32; W], [0.0f32; W]);
    for ray in rays {
        let ray_runs = &runs[ray.runs.clone()];
        let last = ray_runs.len().wrapping_sub(1);
        if ray_runs.iter().all(|r| r.n == 1) {
            // Single points (and maybe a doubled end) need no step phase:
            // kept apart from the general loop below, whose set-up the
            // compiler would otherwise run for every ray.
            for (idx, run) in ray_runs.iter().enumerate() {
                let s = run.slot as usize;
                let (ar, ai) = partials.acc[2 * s * W..2 * (s + 1) * W].split_at_mut(W);
                match ray.end_origin.filter(|_| idx == last) {
                    Some(o) => {
                        let o = o as usize;
                        let sq = &mut partials.squares[2 * W * o..2 * W * (o + 1)];
                        add_point_and_square::<A, W>(&ab, &bb, run.mid, ar, ai, sq);
                        partials.doubled[o] += 1;
                    }
                    None => add_point::<A, W>(&ab, &bb, run.mid, ar, ai),
                }
                partials.count_term::<W>(s, flush_terms, start, w, out);
            }
            continue;
        }
        let [qx, qy] = ray.quarter_step;
        for i in 0..W {
            // g = delta/4: cos(delta/2) = 1 - 2 sin^2 g = 2 cos^2 g - 1,
            // so e = 2 min(sin^2 g, cos^2 g) without cancellation.
            let (sg, cg) = sincos32::<A>(A::mul_add32(ab[i], qx, bb[i] * qy));
            let (s2, c2) = (sg * sg, cg * cg);
            // (A plain compare: `f32::min`'s NaN rules cost extra
            // instructions, and the squares are finite.)
            let cos_positive = c2 >= s2;
            m2e[i] = -4.0 * if cos_positive { s2 } else { c2 };
            sign[i] = if cos_positive { 1.0 } else { -1.0 };
            sin_h[i] = 2.0 * sg * cg;
        }
        for (idx, run) in ray_runs.iter().enumerate() {
            let s = run.slot as usize;
            let (ar, ai) = partials.acc[2 * s * W..2 * (s + 1) * W].split_at_mut(W);
            let derive_next = ray_runs.get(idx + 1).is_some_and(|r| r.n == 0);
            let doubled = ray.end_origin.filter(|_| idx == last);
            debug_assert!(doubled.is_none() || run.n == 1, "doubling needs one point");
            // The loops add the term straight to the partial sums where they
            // can: the block's arrays do not fit in registers, so every extra
            // pass over them costs loads and stores.
            if run.n == 0 {
                for i in 0..W {
                    ar[i] += end_re[i];
                    ai[i] += end_im[i];
                }
            } else if let (Some(o), 1) = (doubled, run.n) {
                let o = o as usize;
                let sq = &mut partials.squares[2 * W * o..2 * W * (o + 1)];
                add_point_and_square::<A, W>(&ab, &bb, run.mid, ar, ai, sq);
                partials.doubled[o] += 1;
            } else if run.n == 1 && !derive_next {
                add_point::<A, W>(&ab, &bb, run.mid, ar, ai);
            } else {
                let [mx, my] = run.mid;
                let (mut re, mut im) = ([0.0f32; W], [0.0f32; W]);
                for i in 0..W {
                    let (s, c) = sincos32::<A>(A::mul_add32(ab[i], mx, bb[i] * my));
                    re[i] = c;
                    im[i] = s;
                }
                // U_m(-c) = (-1)^m U_m(c), likewise T_m.
                let m = run.n - 1;
                let (mut u, d) = chebyshev_u::<A, W>(&m2e, m);
                if derive_next {
                    // The next point sits (n + 1) h past the midpoint
                    // (h = delta/2): e^{i (n+1) h} = T_{n+1}(c) + i sin h U_n(c),
                    // with U_n = U_{n-1} + D_n, D_n = D_{n-1} - 2e U_{n-1},
                    // T_{n+1}(1 - e) = D_n - e U_n.
                    for i in 0..W {
                        let dn = A::mul_add32(m2e[i], u[i], d[i]);
                        let un = u[i] + dn;
                        let t = A::mul_add32(0.5 * m2e[i], un, dn);
                        // sign^(n+1) on T, sign^n on U.
                        let (t, un) = if m % 2 == 0 {
                            (t, un * sign[i])
                        } else {
                            (t * sign[i], un)
                        };
                        let fi = sin_h[i] * un;
                        end_re[i] = A::mul_add32(re[i], t, -(im[i] * fi));
                        end_im[i] = A::mul_add32(re[i], fi, im[i] * t);
                    }
                }
                if m % 2 == 1 {
                    for i in 0..W {
                        u[i] *= sign[i];
                    }
                }
                for i in 0..W {
                    ar[i] += re[i] * u[i];
                    ai[i] += im[i] * u[i];
                }
            }
            partials.count_term::<W>(s, flush_terms, start, w, out);
        }
    }
    for s in 0..partials.terms.len() {
        if partials.terms[s] > 0 {
            partials.flush::<W>(s, start, w, out);
        }
    }
    // The doubled end points: e^{-i theta_v} sum_p (e^{i theta_p})^2 per origin.
    let sums = partials.squares.chunks_exact_mut(2 * W);
    for ((origin, sq), count) in origins.iter().zip(sums).zip(&mut partials.doubled) {
        let [vx, vy] = origin.v;
        let n = *count as f32;
        *count = 0;
        let (ss, sc) = sq.split_at_mut(W);
        let (mut re, mut im) = ([0.0f32; W], [0.0f32; W]);
        // theta_v in f64, reduced to [-pi, pi] there (round to nearest by
        // the 1.5 2^52 trick), so its f32 argument rounds by 2e-7 at most.
        let mut reduced = [0.0f32; W];
        for i in 0..W {
            let theta = A::mul_add(ab[i] as f64, vx, bb[i] as f64 * vy);
            let turns = A::mul_add(theta, FRAC_1_TAU, ROUND_MAGIC) - ROUND_MAGIC;
            reduced[i] = A::mul_add(-turns, TAU, theta) as f32;
        }
        for i in 0..W {
            let sr = A::mul_add32(-2.0, ss[i], n);
            let si = 2.0 * sc[i];
            let (s, c) = sincos32::<A>(reduced[i]);
            re[i] = A::mul_add32(sr, c, si * s);
            im[i] = A::mul_add32(si, c, -(sr * s));
        }
        let slot = origin.slot as usize;
        for (d, v) in out[2 * slot][start..start + w].iter_mut().zip(&re[..w]) {
            *d += *v;
        }
        for (d, v) in out[2 * slot + 1][start..start + w].iter_mut().zip(&im[..w]) {
            *d += *v;
        }
        ss.fill(0.0);
        sc.fill(0.0);
    }
}

#[inline(always)]
fn runs_body<A: MulAdd>(
    a: &[f32],
    b: &[f32],
    rays: &[Ray],
    runs: &[Run],
    origins: &[Origin],
    flush_terms: u32,
    out: &mut [&mut [f32]],
) {
    let n = a.len();
    let b = &b[..n];
    let n_slots = out.len() / 2;
    // Taken for the call (a panic inside leaves a fresh set behind).
    let mut partials = PARTIALS.with(|p| std::mem::take(&mut *p.borrow_mut()));
    partials.size_for(n_slots, origins.len());
    let mut start = 0;
    while start + BLOCK <= n {
        block_body::<A, BLOCK>(
            a,
            b,
            start,
            rays,
            runs,
            origins,
            flush_terms,
            &mut partials,
            out,
        );
        start += BLOCK;
    }
    while start < n {
        block_body::<A, TAIL_BLOCK>(
            a,
            b,
            start,
            rays,
            runs,
            origins,
            flush_terms,
            &mut partials,
            out,
        );
        start += TAIL_BLOCK;
    }
    debug_assert!(partials.is_clear(), "a block left partial sums behind");
    PARTIALS.with(|p| *p.borrow_mut() = partials);
}

simd_dispatch! {
    /// Adds the runs of `rays` (see the module docs) to the chunk's memory
    /// slices: `out[2 s]`, `out[2 s + 1]` are the real and imaginary parts
    /// of slot `s` for the bins of `a`, `b` (f32 rates). Ray by ray, run by
    /// run, in order; per slot, up to `flush_terms` (>= 1) consecutive terms
    /// are summed in a partial sum before being added to the memory (1:
    /// every term goes straight to the memory, so splitting a batch changes
    /// nothing).
    /// `origins` are the virtual origins the rays' `end_origin` fields
    /// index; their end points are added after the block's runs.
    pub(crate) fn add_runs / add_runs_on / runs_body(
        a: &[f32],
        b: &[f32],
        rays: &[Ray],
        runs: &[Run],
        origins: &[Origin],
        flush_terms: u32,
        out: &mut [&mut [f32]],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct f64 sum of the run's points `mid + (j - (n-1)/2) 4 quarter`.
    fn direct(a: f64, b: f64, mid: [f64; 2], quarter: [f64; 2], n: u32) -> (f64, f64) {
        let (mut re, mut im) = (0.0, 0.0);
        for j in 0..n {
            let o = 2.0 * (2.0 * j as f64 - (n - 1) as f64);
            let ph = a * (mid[0] + o * quarter[0]) + b * (mid[1] + o * quarter[1]);
            re += ph.cos();
            im += ph.sin();
        }
        (re, im)
    }

    #[test]
    fn run_sums_match_direct_f64_sums_on_every_path() {
        // Rates chosen so that the step phase delta = 4 (a qx + b qy) hits
        // 0, tiny values, and +-2 pi k (exactly and nearly), and generic values.
        use std::f64::consts::PI;
        let quarter = [0.125f32, -0.0625f32];
        let mut deltas = vec![0.0, 1e-7, -3e-5, 1e-3, 0.3, -2.9, PI, -PI];
        for k in 1..=3 {
            let k = k as f64 * 2.0 * PI;
            deltas.extend([k, -k, k + 1e-6, k - 2e-4, k + 0.05]);
        }
        // a = delta / (2 hx) with b = 0; plus bins with b != 0.
        let mut a: Vec<f32> = deltas.iter().map(|d| (d / 0.5) as f32).collect();
        let mut b: Vec<f32> = vec![0.0; a.len()];
        for k in 0..120 {
            a.push((k as f32 * 0.77).sin() * 3.0);
            b.push((k as f32 * 1.31).cos() * 3.0);
        }
        // 141 bins: one full block, then a full and a partial tail block.
        let n_bins = a.len();
        assert!(n_bins > BLOCK && (n_bins - BLOCK) % TAIL_BLOCK != 0);
        let mid = [1.3f32, 0.45f32];
        let theta_of = |k: usize| (a[k] * mid[0]).abs() as f64 + (b[k] * mid[1]).abs() as f64;
        for path in SimdPath::available() {
            let (mut worst, mut worst_end): (f64, f64) = (0.0, 0.0);
            for n in 1..=21u32 {
                // The run, then a derived end point one step past it (slot 0).
                let runs = [
                    Run { mid, n, slot: 1 },
                    Run {
                        mid: [f32::NAN; 2],
                        n: 0,
                        slot: 0,
                    },
                ];
                let rays = [Ray {
                    quarter_step: quarter,
                    runs: 0..2,
                    end_origin: None,
                }];
                let mut mem = vec![vec![0.5f32; n_bins]; 4];
                {
                    let mut out: Vec<&mut [f32]> = mem.iter_mut().map(|v| &mut v[..]).collect();
                    add_runs_on(path, &a, &b, &rays, &runs, &[], 1, &mut out);
                }
                for k in 0..n_bins {
                    let (re, im) = direct(
                        a[k] as f64,
                        b[k] as f64,
                        [mid[0] as f64, mid[1] as f64],
                        [quarter[0] as f64, quarter[1] as f64],
                        n,
                    );
                    // The end point: index n of the run's spacing.
                    let o = 2.0 * (n + 1) as f64;
                    let f = |v: f32| v as f64;
                    let ph = f(a[k]) * (f(mid[0]) + o * f(quarter[0]))
                        + f(b[k]) * (f(mid[1]) + o * f(quarter[1]));
                    let end_err = (mem[0][k] as f64 - 0.5 - ph.cos())
                        .abs()
                        .max((mem[1][k] as f64 - 0.5 - ph.sin()).abs());
                    let end_tol = 2e-7 + theta_of(k) * 1.2e-7 + 1e-8 * (n * n) as f64;
                    assert!(
                        end_err < end_tol,
                        "{path:?} end after n {n} bin {k}: err {end_err} > {end_tol}"
                    );
                    worst_end = worst_end.max(end_err);
                    // Error model (module docs): per point the f32 rounding
                    // of the phase (<= |theta| 2^-23) and the sincos (2e-7),
                    // plus O(n) ulp of the sum from the recurrence.
                    let theta = theta_of(k);
                    let tol = n as f64 * (2e-7 + theta * 1.2e-7) + 1e-8 * (n * n) as f64;
                    let err = (mem[2][k] as f64 - 0.5 - re)
                        .abs()
                        .max((mem[3][k] as f64 - 0.5 - im).abs());
                    assert!(err < tol, "{path:?} n {n} bin {k}: err {err} > {tol}");
                    worst = worst.max(err / n as f64);
                }
            }
            println!("{path:?}: worst error per point {worst:.2e}, derived end {worst_end:.2e}");
        }
    }

    #[test]
    fn runs_go_to_their_slots_in_order_on_every_path() {
        // Two rays, several slots, single points and runs; against f64
        // point-by-point sums. A slot that receives nothing stays as it was.
        let n_bins = 200;
        let a: Vec<f32> = (0..n_bins).map(|k| (k as f32 * 0.37).sin() * 3.1).collect();
        let b: Vec<f32> = (0..n_bins).map(|k| (k as f32 * 1.91).cos() * 3.1).collect();
        let runs = vec![
            Run {
                mid: [0.5, 0.25],
                n: 4,
                slot: 0,
            },
            Run {
                mid: [2.0, 1.0],
                n: 1,
                slot: 2,
            },
            Run {
                mid: [0.1, 0.2],
                n: 1,
                slot: 0,
            },
            Run {
                mid: [3.0, 0.5],
                n: 7,
                slot: 2,
            },
        ];
        let rays = vec![
            Ray {
                quarter_step: [0.1, 0.05],
                runs: 0..2,
                end_origin: None,
            },
            Ray {
                quarter_step: [-0.2, 0.15],
                runs: 2..4,
                end_origin: None,
            },
        ];
        for (path, flush) in SimdPath::available()
            .into_iter()
            .flat_map(|p| [(p, 1), (p, 2), (p, 64)])
        {
            let mut mem = vec![vec![0.0f32; n_bins]; 6];
            {
                let mut out: Vec<&mut [f32]> = mem.iter_mut().map(|v| &mut v[..]).collect();
                add_runs_on(path, &a, &b, &rays, &runs, &[], flush, &mut out);
            }
            let mut want = vec![vec![0.0; n_bins]; 6];
            for ray in &rays {
                for run in &runs[ray.runs.clone()] {
                    for k in 0..n_bins {
                        let f = |v: [f32; 2]| [v[0] as f64, v[1] as f64];
                        let (re, im) = direct(
                            a[k] as f64,
                            b[k] as f64,
                            f(run.mid),
                            f(ray.quarter_step),
                            run.n,
                        );
                        want[2 * run.slot as usize][k] += re;
                        want[2 * run.slot as usize + 1][k] += im;
                    }
                }
            }
            assert!(mem[2].iter().chain(&mem[3]).all(|&v| v == 0.0));
            for (g, w) in mem.iter().flatten().zip(want.iter().flatten()) {
                assert!(
                    (*g as f64 - w).abs() < 2e-5,
                    "{path:?}, flush {flush}: {g} vs {w}"
                );
            }
        }
    }

    #[test]
    fn doubled_end_points_match_direct_f64_sums_on_every_path() {
        // Rays of a sensor at world `o` with one free point p = o + s and
        // end e = o + 2 s (interpolation M = 1) in 2 m tiles: e = 2 p_l - v
        // in the end's tile frame, v = o + O_t' - 2 O_t (`O`: tile origins,
        // t / t' the tiles of p / e). Against direct f64 sums of the points;
        // the error bound of a doubled end is twice its free point's.
        let n_bins = 141;
        let a: Vec<f32> = (0..n_bins).map(|k| (k as f32 * 0.77).sin() * 9.0).collect();
        let b: Vec<f32> = (0..n_bins).map(|k| (k as f32 * 1.31).cos() * 9.0).collect();
        let tile = 2.0f64;
        let tile_of = |p: [f64; 2]| [(p[0] / tile).floor(), (p[1] / tile).floor()];
        let local = |p: [f64; 2], t: [f64; 2]| [p[0] - t[0] * tile, p[1] - t[1] * tile];
        let sensors: [([f64; 2], Vec<[f64; 2]>); 3] = [
            // Origin inside the tile of the points and ends; the last ray
            // keeps a plain end point (a run of one), into a doubled slot.
            (
                [0.5, 0.25],
                vec![[0.3, 0.4], [0.5, -0.1], [-0.2, 0.6], [0.1, 0.1]],
            ),
            // Origin outside the points' tile, ends one tile further (t != t').
            ([1.9, 0.5], vec![[1.2, 0.2], [1.3, 0.6], [1.25, -0.1]]),
            // Origin far away, points and ends in diagonal neighbours.
            ([-3.1, 5.3], vec![[2.3, -1.1], [2.25, -1.15], [2.2, -1.2]]),
        ];
        let (mut rays, mut runs, mut origins) = (Vec::new(), Vec::new(), Vec::new());
        let mut keys: Vec<([i64; 4], u32)> = Vec::new();
        // Per slot, the f64 points (tile-local) it should hold and their
        // error bounds (module docs: 2e-7 + |theta| 2^-23 per phasor; a
        // doubled end twice its free point's, plus 4e-7 for its origin's).
        let mut want: Vec<Vec<([f64; 2], f64)>> = vec![Vec::new(); 4];
        let (mut crossing, mut outside) = (0, 0);
        for (si, (o, steps)) in sensors.iter().enumerate() {
            for (r, step) in steps.iter().enumerate() {
                let p = [o[0] + step[0], o[1] + step[1]];
                let e = [o[0] + 2.0 * step[0], o[1] + 2.0 * step[1]];
                let (tp, te) = (tile_of(p), tile_of(e));
                crossing += usize::from(tp != te);
                outside += usize::from(tile_of(*o) != tp);
                let f = |x: [f64; 2]| [x[0] as f32 as f64, x[1] as f32 as f64];
                let pl = f(local(p, tp));
                let v = [
                    o[0] + (te[0] - 2.0 * tp[0]) * tile,
                    o[1] + (te[1] - 2.0 * tp[1]) * tile,
                ];
                // The end, exactly, from the kernel's f32 inputs.
                let el = [2.0 * pl[0] - v[0], 2.0 * pl[1] - v[1]];
                let el_direct = local(e, te);
                assert!((el[0] - el_direct[0]).abs() + (el[1] - el_direct[1]).abs() < 1e-6);
                let (free_slot, end_slot) = ((si % 2) as u32, 2 + (r % 2) as u32);
                let eps = |p: [f64; 2]| {
                    let theta = (a.iter().map(|x| x.abs()).fold(0.0, f32::max) as f64)
                        * (p[0].abs() + p[1].abs());
                    2e-7 + theta * 1.2e-7
                };
                let first = runs.len();
                runs.push(Run {
                    mid: [pl[0] as f32, pl[1] as f32],
                    n: 1,
                    slot: free_slot,
                });
                want[free_slot as usize].push((pl, eps(pl)));
                let end_origin = if si == 0 && r == 3 {
                    runs.push(Run {
                        mid: [el[0] as f32, el[1] as f32],
                        n: 1,
                        slot: end_slot,
                    });
                    want[end_slot as usize].push((el, eps(el)));
                    None
                } else {
                    let key = [si as i64, tp[0] as i64, tp[1] as i64, end_slot as i64];
                    let o = match keys.iter().find(|k| k.0 == key) {
                        Some(k) => k.1,
                        None => {
                            origins.push(Origin { v, slot: end_slot });
                            keys.push((key, origins.len() as u32 - 1));
                            origins.len() as u32 - 1
                        }
                    };
                    // (theta_v: f64, reduced, then 2e-7 + 2e-7 in f32.)
                    want[end_slot as usize].push((el, 2.0 * eps(pl) + 5e-7));
                    Some(o)
                };
                rays.push(Ray {
                    quarter_step: [f32::NAN; 2],
                    runs: first..runs.len(),
                    end_origin,
                });
            }
        }
        assert!(crossing >= 4 && outside >= 6, "{crossing} {outside}");
        assert!(origins.len() < rays.len() - 1, "origins are shared");
        for path in SimdPath::available() {
            for flush in [1, 2, 64] {
                let mut mem = vec![vec![0.25f32; n_bins]; 8];
                {
                    let mut out: Vec<&mut [f32]> = mem.iter_mut().map(|v| &mut v[..]).collect();
                    add_runs_on(path, &a, &b, &rays, &runs, &origins, flush, &mut out);
                }
                let mut worst: f64 = 0.0;
                for k in 0..n_bins {
                    let phase = |p: [f64; 2]| a[k] as f64 * p[0] + b[k] as f64 * p[1];
                    for (slot, points) in want.iter().enumerate() {
                        let (mut re, mut im, mut tol) = (0.0, 0.0, 0.0);
                        for &(p, eps) in points {
                            re += phase(p).cos();
                            im += phase(p).sin();
                            tol += eps;
                        }
                        // The f32 sums: t terms, at most t 2^-24 each.
                        tol += (points.len() * points.len()) as f64 * 6e-8;
                        let err = (mem[2 * slot][k] as f64 - 0.25 - re)
                            .abs()
                            .max((mem[2 * slot + 1][k] as f64 - 0.25 - im).abs());
                        assert!(
                            err < tol,
                            "{path:?} flush {flush} slot {slot} bin {k}: {err} > {tol}"
                        );
                        worst = worst.max(err);
                    }
                }
                println!("{path:?} flush {flush}: worst error {worst:.2e}");
            }
        }
    }

    #[test]
    fn f64_points_match_libm_on_every_path() {
        let n = 37;
        let a: Vec<f64> = (0..n).map(|k| (k as f64 * 0.77).sin() * 3.0).collect();
        let b: Vec<f64> = (0..n).map(|k| (k as f64 * 1.31).cos() * 3.0).collect();
        let pts = [[0.3, 7.5], [-120.0, 44.0], [1e4, -3e3]];
        for path in SimdPath::available() {
            let (mut re, mut im) = (vec![1.0; n], vec![0.0; n]);
            add_points_on(path, &a, &b, &pts, &mut re, &mut im);
            for k in 0..n {
                let (mut wr, mut wi) = (1.0, 0.0);
                for p in &pts {
                    let ph = a[k] * p[0] + b[k] * p[1];
                    wr += ph.cos();
                    wi += ph.sin();
                }
                assert!(
                    (re[k] - wr).abs() < 1e-10 && (im[k] - wi).abs() < 1e-10,
                    "{path:?}"
                );
            }
        }
    }
}
