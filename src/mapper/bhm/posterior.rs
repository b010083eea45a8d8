//! Gaussian posteriors over the BHM weights and their variational update.
//!
//! With targets `t_n = y_n - 1/2`, local parameters `xi_n` and
//! `lambda_n = lambda(xi_n)` (see [`jj_lambda`]), one iteration computes,
//! from the prior `N(mu0, Sigma0)` (the previous posterior):
//!
//! ```text
//! full:  Sigma^-1 = Sigma0^-1 + 2 sum_n lambda_n phi_n phi_n^T
//!        mu       = Sigma (Sigma0^-1 mu0 + sum_n t_n phi_n)
//! diag:  1/s_d    = 1/s0_d + 2 sum_n lambda_n phi_nd S_n,  S_n = sum_d' phi_nd'
//!        mu       ~ A^-1 (Sigma0^-1 mu0 + sum_n t_n phi_n),
//!                   A = Sigma0^-1 + 2 sum_n lambda_n phi_n phi_n^T
//! then   xi_n^2   = phi_n^T Sigma phi_n + (phi_n^T mu)^2
//! ```
//!
//! The diagonal posterior differs from the public code's in both moments.
//! The public code keeps only the diagonal of the precision, so every
//! weight explains a point's evidence on its own: a point touching `F`
//! overlapping features moves its own logit `phi_n^T mu` by about `F` times
//! what it should, so with wide kernels on dense hinges (a 6 m length scale
//! on 1 m hinges: up to ~6000 features per point) the logits run to +-1e3
//! and the grid saturates.
//!
//! * Variances: the row sums of the full precision (bias included in
//!   `S_n`). Because `2 sum_n lambda_n phi_n phi_n^T` has non-negative
//!   entries, its row-sum diagonal bounds it from above (the difference is
//!   a weighted graph Laplacian): the separable quadratic bound of the
//!   likelihood's curvature. Where features barely overlap (`S_n ~ phi_nd`)
//!   it equals the public code's diagonal.
//! * Mean: the mode of the same fixed-`xi` objective as the full
//!   covariance's (the diagonal prior plus the exact likelihood bound), by
//!   at most [`CG_MAX_STEPS`] conjugate-gradient steps preconditioned with
//!   that row-sum diagonal, from the row-sum solution `h / D`, when the
//!   batch's features overlap (mean `S_n` above [`CG_MIN_OVERLAP`]; else
//!   the row-sum solution is the mean) (each step:
//!   one pass over the points' features to form `phi_n^T p`, one to scatter
//!   them back), stopping at a residual of [`CG_TOLERANCE`] of the
//!   right-hand side in the `D^-1` norm. The row-sum solution alone (zero
//!   steps) is a kernel smoother of the labels: it cannot saturate (a
//!   point's evidence is shared, so a region of consistent labels tends to
//!   logits of `t / (2 lambda)`, +-2.2 at `xi = 1`), but with a 6 m kernel
//!   it blurs a 2 m wide race track away (ROC AUC ~0.5 on observed cells);
//!   the conjugate gradients recover the sharper mode that the full
//!   covariance finds.
//!
//! The prior stays fixed through all iterations of one update (the public
//! code overwrites it inside the loop and so counts the batch once per
//! iteration). The first iteration uses `xi_n = 1`, as the public code does,
//! so that a one-iteration full-covariance update is a fixed-`xi` Gaussian
//! update: its precision and information vector add up, and sequential
//! one-iteration updates equal one batch update of all the data. (The
//! diagonal posterior forgets the correlations between updates, so for it
//! this holds only approximately.)

use super::band::ArrowBand;
use super::dense::{add_box, box_gather, box_scatter, support_box, HingeBox, DENSE_MIN_FILL};
use super::features::{jj_lambda, FeatureMap, PointStencils, Span};
use crate::error::{Error, Result};
use crate::simd::SimdPath;
use crate::vsa::fastmath::{Fused, MulAdd, Unfused};
use nalgebra::{DMatrix, DVector};
use ndarray::{s, ArrayView2};
use rayon::prelude::*;
use std::ops::Range;

/// Cell grids smaller than this predict on one thread: at the race car's
/// 100 x 100 cells the pool's hand-offs cost more than the two passes save
/// (BENCHMARKS.md, "On a faster host").
const PREDICT_PARALLEL_MIN_CELLS: usize = 1 << 16;

/// Below this many points `xi` is re-estimated on the calling thread.
const PARALLEL_MIN_POINTS: usize = 4096;

/// `(mu_a, var_a)` of every point, computed independently per point.
fn per_point<F>(n: usize, f: F) -> Vec<(f64, f64)>
where
    F: Fn(usize) -> (f64, f64) + Sync + Send,
{
    if n < PARALLEL_MIN_POINTS || !crate::parallel::global_pool_usable() {
        (0..n).map(f).collect()
    } else {
        (0..n).into_par_iter().with_min_len(1024).map(f).collect()
    }
}

/// `lambda(xi_n)` per point: `xi_n = 1` without moments (first iteration),
/// else `xi_n^2 = var_a + mu_a^2` from the current posterior's moments.
fn lambdas(moments: Option<&[(f64, f64)]>, n: usize) -> Vec<f64> {
    match moments {
        None => vec![jj_lambda(1.0); n],
        Some(v) => v
            .iter()
            .map(|&(mu, var)| jj_lambda((var + mu * mu).sqrt()))
            .collect(),
    }
}

/// Points per chunk of [`scatter`]: fixed, so the sums' rounding does not
/// depend on the thread count.
const SUM_CHUNK_POINTS: usize = 4096;
/// Conjugate-gradient steps per update and iteration of the diagonal
/// posterior's mean, at most (see [`DiagPosterior::update_into`]).
pub(crate) const CG_MAX_STEPS: usize = 64;
/// The conjugate gradients run only when a batch's mean feature sum `S_n`
/// (bias included) exceeds this: below it features barely overlap (at the
/// defaults, gamma 6 on 1 m hinges, `S_n` lies in [1, 2]) and the row-sum
/// solution is kept, at the cost of one update's passes instead of up to
/// `2 CG_MAX_STEPS` more.
pub(crate) const CG_MIN_OVERLAP: f64 = 2.5;
/// The conjugate gradients stop once the preconditioned residual norm
/// `sqrt(r^T D^-1 r)` is below this fraction of the right-hand side's
/// `sqrt(h^T D^-1 h)`.
pub(crate) const CG_TOLERANCE: f64 = 1e-4;

/// One fixed chunk of a batch's points ([`SUM_CHUNK_POINTS`]) and how its
/// sums run.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Chunk {
    points: Range<usize>,
    /// The box of hinges its supports touch (`None`: no point has one).
    hinges: Option<HingeBox>,
    /// Whether its sums are matrix products over the box (see
    /// [`super::dense`]), else loops over each point's support.
    dense: bool,
}

/// The chunks of a batch; the supports do not change between an update's
/// passes over them, so this is computed once per update. `min_fill`: the
/// share of its box a chunk's supports must fill for the matrix products
/// (`f64::INFINITY`: never; tests compare the two paths).
pub(crate) fn plan_chunks(st: &PointStencils, min_fill: f64) -> Vec<Chunk> {
    let n = st.len();
    (0..n.div_ceil(SUM_CHUNK_POINTS))
        .map(|c| {
            let points = c * SUM_CHUNK_POINTS..((c + 1) * SUM_CHUNK_POINTS).min(n);
            let found = support_box(st, points.clone(), min_fill);
            Chunk {
                points,
                hinges: found.map(|(b, _)| b),
                dense: found.is_some_and(|(_, dense)| dense),
            }
        })
        .collect()
}

/// Work of one chunk for [`crate::parallel::map_items`]: ~1 ns per feature
/// and point.
fn chunk_work(fm: &FeatureMap) -> usize {
    SUM_CHUNK_POINTS * fm.max_span * fm.max_span
}

/// Supports of at most this many hinges per axis (the defaults' 4) get
/// fixed-width rows in [`scatter`].
const SMALL_SPAN: usize = 4;

/// Adds `c[j] phi_p` of point `p` to each box-shaped partial sum
/// `parts[j]` (row-major over the box `b`, [`SMALL_SPAN`] values of
/// padding at the end). `fixed_width` (for stencils of `k ==
/// SMALL_SPAN` values per axis) adds whole rows of `SMALL_SPAN` terms,
/// those past the span as zeros (`c` is finite): the same bits as the
/// loop over the span (a partial sum from +0.0 is never -0.0, and a zero
/// changes no other value), in loops the compiler vectorises.
#[inline(always)]
fn add_point<const K: usize>(
    st: &PointStencils,
    p: usize,
    b: &HingeBox,
    c: &[f64; K],
    parts: &mut [Vec<f64>; K],
    fixed_width: bool,
) {
    let k = st.k;
    let (sx, sy) = (st.sx[p], st.sy[p]);
    // A point with no hinge within reach on an axis (hinges farther apart
    // than the kernel's support) has no features, and its span lies
    // outside the box, which `support_box` builds from the others.
    if sx.len == 0 || sy.len == 0 {
        return;
    }
    let wx = &st.wx[p * k..p * k + sx.len as usize];
    let first = (sx.start as usize - b.x0) * b.by + (sy.start as usize - b.y0);
    if fixed_width {
        let wy: &[f64; SMALL_SPAN] = st.wy[p * k..(p + 1) * k]
            .try_into()
            .expect("stencils of SMALL_SPAN values");
        // Zero past the span: `cu * 0.0` is a zero, and adding a zero of
        // either sign to a partial sum (never -0.0) changes nothing, so the
        // rows need no per-lane select and vectorise.
        let wy: [f64; SMALL_SPAN] =
            std::array::from_fn(|j| if j < sy.len as usize { wy[j] } else { 0.0 });
        for (a, &u) in wx.iter().enumerate() {
            let o = first + a * b.by;
            for (part, &c) in parts.iter_mut().zip(c) {
                let cu = c * u;
                let row: &mut [f64; SMALL_SPAN] = (&mut part[o..o + SMALL_SPAN])
                    .try_into()
                    .expect("the padding holds a row past the box");
                for j in 0..SMALL_SPAN {
                    row[j] += cu * wy[j];
                }
            }
        }
    } else {
        let wy = &st.wy[p * k..p * k + sy.len as usize];
        for (a, &u) in wx.iter().enumerate() {
            let o = first + a * b.by;
            for (part, &c) in parts.iter_mut().zip(c) {
                let cu = c * u;
                for (d, &v) in part[o..o + wy.len()].iter_mut().zip(wy) {
                    *d += cu * v;
                }
            }
        }
    }
}

simd_dispatch! {
    /// [`add_point`] for the points `first..` with coefficients `coefs`
    /// (`parts.len()` of 1 or 2 per point, in point order), in the build
    /// for the fastest SIMD path the CPU has (same bits on every path: no
    /// fused operations), so that a fixed-width row is one vector add.
    fn add_points / add_points_on / add_points_body(
        st: &PointStencils,
        first: usize,
        b: &HingeBox,
        coefs: &[f64],
        parts: &mut [Vec<f64>],
        fixed_width: bool,
    )
}

/// [`add_points`]'s code (`A` unused, as in the stencils' `fill_chunk`).
#[inline(always)]
#[allow(clippy::extra_unused_type_parameters)]
fn add_points_body<A: MulAdd>(
    st: &PointStencils,
    first: usize,
    b: &HingeBox,
    coefs: &[f64],
    parts: &mut [Vec<f64>],
    fixed_width: bool,
) {
    // Inlined, so that it is built for the caller's SIMD path.
    #[inline(always)]
    fn each<const K: usize>(
        st: &PointStencils,
        first: usize,
        b: &HingeBox,
        coefs: &[f64],
        parts: &mut [Vec<f64>; K],
        fixed_width: bool,
    ) {
        for (i, c) in coefs.chunks_exact(K).enumerate() {
            let c: &[f64; K] = c.try_into().expect("K coefficients per point");
            add_point(st, first + i, b, c, parts, fixed_width);
        }
    }
    if let Ok(parts) = <&mut [Vec<f64>; 1]>::try_from(&mut *parts) {
        each(st, first, b, coefs, parts, fixed_width);
    } else if let Ok(parts) = <&mut [Vec<f64>; 2]>::try_from(&mut *parts) {
        each(st, first, b, coefs, parts, fixed_width);
    } else {
        unreachable!("scatter sums one or two coefficients per point");
    }
}

/// `sum_n c_n[j] phi_n` for each of the `K` coefficients `c_n = coef(n)`
/// (length `d` each, bias included), in one pass over the points' features.
/// Points are summed in order within the fixed chunks of [`plan_chunks`],
/// each into its own partial sums over the box of hinges its supports
/// touch (by matrix products where the chunk is dense); the chunks (in
/// parallel when worth it) are then added in chunk order, so results are
/// identical at any thread count, and each sum has the bits it would have
/// alone.
fn scatter<const K: usize>(
    fm: &FeatureMap,
    st: &PointStencils,
    chunks: &[Chunk],
    d: usize,
    coef: impl Fn(usize) -> [f64; K] + Sync,
) -> [Vec<f64>; K] {
    let mut out = std::array::from_fn(|_| Vec::new());
    scatter_into(fm, st, chunks, d, coef, &mut out);
    out
}

/// [`scatter`] into `out`'s buffers (resized to `d`; an update that reuses
/// them allocates, and page-faults, none of them).
fn scatter_into<const K: usize>(
    fm: &FeatureMap,
    st: &PointStencils,
    chunks: &[Chunk],
    d: usize,
    coef: impl Fn(usize) -> [f64; K] + Sync,
    out: &mut [Vec<f64>; K],
) {
    let chunk = |c: usize| {
        let Chunk {
            points,
            hinges,
            dense,
        } = &chunks[c];
        // From +0.0 in point order, as the loops below add it.
        let bias_of = |points: Range<usize>| {
            let mut bias = [0.0; K];
            for p in points {
                for (b, c) in bias.iter_mut().zip(coef(p)) {
                    *b += c;
                }
            }
            bias
        };
        let Some(b) = hinges else {
            return (
                None,
                bias_of(points.clone()),
                std::array::from_fn(|_| Vec::new()),
            );
        };
        let mut bias = [0.0; K];
        // Row-major over the box: `(i - x0) by + (j - y0)` for hinge `(i, j)`.
        let mut parts: [Vec<f64>; K] = std::array::from_fn(|_| vec![0.0; b.bx * b.by + SMALL_SPAN]);
        if *dense {
            bias = bias_of(points.clone());
            let sums = box_scatter(st, points.clone(), b, &coef);
            for (j, part) in parts.iter_mut().enumerate() {
                let block = sums.slice(s![.., j * b.by..(j + 1) * b.by]);
                for (x, &v) in part.iter_mut().zip(block.iter()) {
                    *x += v;
                }
            }
        } else {
            let coefs: Vec<[f64; K]> = points.clone().map(&coef).collect();
            for c in &coefs {
                for j in 0..K {
                    bias[j] += c[j];
                }
            }
            add_points(
                st,
                points.start,
                b,
                coefs.as_flattened(),
                &mut parts,
                st.k == SMALL_SPAN,
            );
        }
        (Some(*b), bias, parts)
    };
    for out in out.iter_mut() {
        out.clear();
        out.resize(d, 0.0);
    }
    for (b, bias, parts) in crate::parallel::map_items(chunks.len(), chunk_work(fm), chunk) {
        for ((out, part), bias) in out.iter_mut().zip(&parts).zip(bias) {
            out[0] += bias;
            if let Some(b) = &b {
                let part = ArrayView2::from_shape((b.bx, b.by), &part[..b.bx * b.by])
                    .expect("a box's partial sums are bx x by");
                add_box(fm, b, part, 0, out);
            }
        }
    }
}

/// `phi_p^T v` (bias included) of batch point `p`.
fn gather(fm: &FeatureMap, st: &PointStencils, p: usize, v: &[f64]) -> f64 {
    let mut s = v[0];
    st.for_each_row(fm, p, |row, u, wy| {
        let dot: f64 = wy
            .iter()
            .zip(&v[row..row + wy.len()])
            .map(|(a, b)| a * b)
            .sum();
        s += u * dot;
    });
    s
}

/// [`gather`] of every batch point, in the chunks of [`plan_chunks`] (by
/// one matrix product where a chunk is dense; each point's value depends
/// only on its chunk, so not on the thread count).
fn gather_all(fm: &FeatureMap, st: &PointStencils, chunks: &[Chunk], v: &[f64]) -> Vec<f64> {
    let chunk = |c: usize| {
        let ch = &chunks[c];
        match (&ch.hinges, ch.dense) {
            (Some(b), true) => box_gather(fm, st, ch.points.clone(), b, v),
            _ => ch.points.clone().map(|p| gather(fm, st, p, v)).collect(),
        }
    };
    crate::parallel::map_items(chunks.len(), chunk_work(fm), chunk).concat()
}

/// The sum of `values` in four interleaved partial sums (a fixed order:
/// the same bits on every run, without one chain of dependent additions).
fn lane_sum(values: impl Iterator<Item = f64>) -> f64 {
    let mut acc = [0.0f64; 4];
    for (i, v) in values.enumerate() {
        acc[i % 4] += v;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The mean of the fixed-`xi` Gaussian update, the solution of
/// `A w = h` with `A = Sigma0^-1 + 2 sum_n lambda_n phi_n phi_n^T` (the
/// full precision; `Sigma0` the diagonal prior), by conjugate gradients
/// preconditioned with the row-sum diagonal `diag` from `w` (the
/// row-sum solution `h / diag`, or the previous iteration's mean), over the
/// touched weights only, for at most [`CG_MAX_STEPS`] steps or until the
/// residual falls below [`CG_TOLERANCE`] (see the `posterior` module docs).
#[allow(clippy::too_many_arguments)]
fn solve_mean(
    fm: &FeatureMap,
    st: &PointStencils,
    chunks: &[Chunk],
    lambda: &[f64],
    prior_precision: &[f64],
    diag: &[f64],
    touched: &[bool],
    h: &[f64],
    mut w: Vec<f64>,
) -> Vec<f64> {
    let d = w.len();
    // A v over the touched weights (zero elsewhere).
    let apply = |v: &[f64]| {
        let g = gather_all(fm, st, chunks, v);
        let [mut av] = scatter(fm, st, chunks, d, |p| [2.0 * lambda[p] * g[p]]);
        for i in 0..d {
            av[i] = if touched[i] {
                av[i] + prior_precision[i] * v[i]
            } else {
                0.0
            };
        }
        av
    };
    let masked = |v: &mut Vec<f64>| {
        for (x, &t) in v.iter_mut().zip(touched) {
            if !t {
                *x = 0.0;
            }
        }
    };
    let mut x = w.clone();
    masked(&mut x);
    let ax = apply(&x);
    let mut r: Vec<f64> = (0..d)
        .map(|i| if touched[i] { h[i] - ax[i] } else { 0.0 })
        .collect();
    let scale: f64 = (0..d)
        .filter(|&i| touched[i])
        .map(|i| h[i] * h[i] / diag[i])
        .sum();
    let mut z: Vec<f64> = (0..d).map(|i| r[i] / diag[i]).collect();
    let mut rz = dot(&r, &z);
    let mut p = z.clone();
    for _ in 0..CG_MAX_STEPS {
        // (Also stops on NaN.)
        let limit = CG_TOLERANCE * CG_TOLERANCE * scale;
        if rz.partial_cmp(&limit) != Some(std::cmp::Ordering::Greater) {
            break;
        }
        let q = apply(&p);
        let pq = dot(&p, &q);
        if pq.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            break;
        }
        let alpha = rz / pq;
        for i in 0..d {
            x[i] += alpha * p[i];
            r[i] -= alpha * q[i];
            z[i] = r[i] / diag[i];
        }
        let rz_next = dot(&r, &z);
        let beta = rz_next / rz;
        rz = rz_next;
        for i in 0..d {
            p[i] = z[i] + beta * p[i];
        }
    }
    for i in 0..d {
        if touched[i] {
            w[i] = x[i];
        }
    }
    w
}

/// The per-weight vectors of [`DiagPosterior::update_into`], kept between
/// updates (not state: what they hold is overwritten by each update).
#[derive(Debug, Default)]
pub(crate) struct DiagBuffers {
    /// `b = sum_n t_n phi_n` and `a = sum_n lambda_n phi_n S_n`.
    sums: [Vec<f64>; 2],
    prior_precision: Vec<f64>,
    h: Vec<f64>,
    touched: Vec<bool>,
    diag: Vec<f64>,
}

/// Mean and marginal variances of a diagonal Gaussian over the `M + 1`
/// weights (index 0 = bias).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct DiagPosterior {
    pub mean: Vec<f64>,
    pub var: Vec<f64>,
}

impl DiagPosterior {
    pub fn prior(d: usize, variance: f64) -> Self {
        DiagPosterior {
            mean: vec![0.0; d],
            var: vec![variance; d],
        }
    }

    /// Back to [`DiagPosterior::prior`] in place (the same values, in the
    /// buffers the updates reuse).
    pub fn reset_to_prior(&mut self, variance: f64) {
        self.mean.fill(0.0);
        self.var.fill(variance);
    }

    /// The posterior after `iterations` variational iterations on one batch,
    /// with `self` as the prior, into `post` (overwritten), with the
    /// per-weight vectors in `buf`: an update that reuses both allocates,
    /// and page-faults, nothing of size `M`.
    pub fn update_into(
        &self,
        fm: &FeatureMap,
        st: &PointStencils,
        targets: &[f64],
        iterations: usize,
        buf: &mut DiagBuffers,
        post: &mut DiagPosterior,
    ) {
        let d = self.mean.len();
        let n = targets.len();
        let chunks = plan_chunks(st, DENSE_MIN_FILL);
        // The first iteration's `xi_n = 1`, the same for every point.
        let lambda_1 = jj_lambda(1.0);
        let DiagBuffers {
            sums,
            prior_precision,
            h,
            touched,
            diag,
        } = buf;
        scatter_into(
            fm,
            st,
            &chunks,
            d,
            |p| [targets[p], lambda_1 * st.feature_sum(p)],
            sums,
        );
        let [b, a] = sums;
        prior_precision.clear();
        prior_precision.extend(self.var.iter().map(|v| 1.0 / v));
        // h = Sigma0^-1 mu0 + b, the same in every iteration.
        h.clear();
        h.extend(
            prior_precision
                .iter()
                .zip(&self.mean)
                .zip(&*b)
                .map(|((pp, m), b)| pp * m + b),
        );
        let overlap = lane_sum((0..n).map(|p| st.feature_sum(p))) / n.max(1) as f64;
        let solve = overlap > CG_MIN_OVERLAP;
        let mut lambda = Vec::new();
        post.mean.clone_from(&self.mean);
        post.var.clone_from(&self.var);
        touched.clear();
        touched.resize(d, false);
        diag.clear();
        diag.resize(d, 0.0);
        for it in 0..iterations {
            if it > 0 {
                let moments = per_point(n, |p| post.point_moments(fm, st, p));
                lambda = lambdas(Some(&moments), n);
                scatter_into(
                    fm,
                    st,
                    &chunks,
                    d,
                    |p| [lambda[p] * st.feature_sum(p)],
                    std::array::from_mut(a),
                );
            } else if solve {
                lambda = vec![lambda_1; n];
            }
            // The row-sum solution: the mean without conjugate gradients,
            // and their start in the first iteration. Weights no point
            // touches keep their prior bit for bit.
            let row_sum_mean = it == 0 || !solve;
            let weights = touched
                .iter_mut()
                .zip(diag.iter_mut())
                .zip(post.var.iter_mut().zip(&mut post.mean))
                .zip(a.iter().zip(&*b).zip(prior_precision.iter().zip(&*h)));
            for (((t, dg), (var, mean)), ((&a, &b), (&pp, &h))) in weights {
                *t = a > 0.0 || b != 0.0;
                *dg = pp + 2.0 * a;
                if *t {
                    *var = 1.0 / *dg;
                    if row_sum_mean {
                        *mean = h / *dg;
                    }
                }
            }
            if solve {
                post.mean = solve_mean(
                    fm,
                    st,
                    &chunks,
                    &lambda,
                    prior_precision,
                    diag,
                    touched,
                    h,
                    std::mem::take(&mut post.mean),
                );
            }
        }
    }

    /// `(phi^T mu, phi^T diag(s) phi)` of batch point `p`.
    fn point_moments(&self, fm: &FeatureMap, st: &PointStencils, p: usize) -> (f64, f64) {
        let (mut mu, mut var) = (self.mean[0], self.var[0]);
        st.for_each(fm, p, |i, phi| {
            mu += phi * self.mean[i];
            var += phi * phi * self.var[i];
        });
        (mu, var)
    }

    /// Logit mean and variance at every point of `st`.
    pub fn predict(&self, fm: &FeatureMap, st: &PointStencils) -> Vec<(f64, f64)> {
        per_point(st.len(), |p| self.point_moments(fm, st, p))
    }

    /// Logit mean and variance at every cell centre, each `nx * ny` in
    /// `[ix, iy]` row-major order. The features are separable, so this is a
    /// banded product along y and then along x:
    /// `mu_a[ix, iy] = mu_0 + sum_i wx[ix, i] sum_j wy[iy, j] mu[i, j]`
    /// (and likewise with squared weights for the variance).
    pub fn predict_cells(&self, fm: &FeatureMap, nx: usize, ny: usize) -> (Vec<f64>, Vec<f64>) {
        let hx = fm.x.count;
        let k = fm.max_span;
        // Pass 1: along y, for every hinge column i and cell row iy.
        let mut t_mu = vec![0.0; hx * ny];
        let mut t_var = vec![0.0; hx * ny];
        let along_y = |i: usize, tm: &mut [f64], tv: &mut [f64]| {
            let row = fm.index(i, 0);
            for iy in 0..ny {
                let s = fm.cell_y[iy];
                let w = &fm.cell_wy[iy * k..iy * k + s.len as usize];
                let base = row + s.start as usize;
                let (mut m, mut v) = (0.0, 0.0);
                for (b, &wb) in w.iter().enumerate() {
                    m += wb * self.mean[base + b];
                    v += wb * wb * self.var[base + b];
                }
                tm[iy] = m;
                tv[iy] = v;
            }
        };
        if nx * ny < PREDICT_PARALLEL_MIN_CELLS || !crate::parallel::global_pool_usable() {
            for (i, (tm, tv)) in t_mu.chunks_mut(ny).zip(t_var.chunks_mut(ny)).enumerate() {
                along_y(i, tm, tv);
            }
        } else {
            t_mu.par_chunks_mut(ny)
                .zip(t_var.par_chunks_mut(ny))
                .enumerate()
                .for_each(|(i, (tm, tv))| along_y(i, tm, tv));
        }
        // Pass 2: along x, for every cell (ix, iy).
        let mut mu = vec![0.0; nx * ny];
        let mut var = vec![0.0; nx * ny];
        // Row by row (the same additions per cell, in the same order, as
        // a loop over the taps per cell; whole rows vectorise).
        let along_x = |ix: usize, mo: &mut [f64], vo: &mut [f64]| {
            let s = fm.cell_x[ix];
            let w = &fm.cell_wx[ix * k..ix * k + s.len as usize];
            mo.fill(self.mean[0]);
            vo.fill(self.var[0]);
            for (a, &wa) in w.iter().enumerate() {
                let at = (s.start as usize + a) * ny;
                let (tm, tv) = (&t_mu[at..at + ny], &t_var[at..at + ny]);
                for ((m, v), (&tm, &tv)) in mo.iter_mut().zip(vo.iter_mut()).zip(tm.iter().zip(tv))
                {
                    *m += wa * tm;
                    *v += wa * wa * tv;
                }
            }
        };
        if nx * ny < PREDICT_PARALLEL_MIN_CELLS || !crate::parallel::global_pool_usable() {
            for (ix, (mo, vo)) in mu.chunks_mut(ny).zip(var.chunks_mut(ny)).enumerate() {
                along_x(ix, mo, vo);
            }
        } else {
            mu.par_chunks_mut(ny)
                .zip(var.par_chunks_mut(ny))
                .enumerate()
                .for_each(|(ix, (mo, vo))| along_x(ix, mo, vo));
        }
        (mu, var)
    }
}

/// A full-covariance Gaussian over the `M + 1` weights, kept as mean and
/// precision (dense, external order). The covariance entries prediction
/// needs are derived on demand from the structured Cholesky factor (see
/// [`ArrowBand`]) and cached.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FullPosterior {
    pub mean: DVector<f64>,
    pub precision: DMatrix<f64>,
    /// Half-bandwidth of the hinge block (see [`ArrowBand`]).
    bw: usize,
    /// Caches: the Cholesky factor of the precision (kept from the update)
    /// and the covariance on the profile.
    factor: Option<ArrowBand>,
    covariance: Option<ArrowBand>,
}

fn numerical_failure() -> Error {
    Error::param(
        "prior_variance",
        "the posterior precision lost positive definiteness (numerical breakdown); \
         use a smaller prior_variance or the diagonal covariance",
    )
}

/// Half-bandwidth of the precision's hinge block: two hinges of one
/// support differ by at most `k - 1` along each axis.
pub(crate) fn bandwidth(fm: &FeatureMap) -> usize {
    let k = fm.max_span.saturating_sub(1);
    (k * fm.y.count + k).min(fm.hinges().saturating_sub(1))
}

/// `prec += c phi_p phi_p^T` for batch point `p` (bias included).
///
/// The hinge features are `u_a v_b` (x weights `u`, y weights `v`), so the
/// block of hinge columns `(i_a1, .)` and `(i_a2, .)` is
/// `c u_a1 u_a2 v v^T`: for each `(a1, a2, b2)` one contiguous run of the
/// (column-major) matrix gets an axpy. Each entry is computed as
/// `(c (u_a1 u_a2)) (v_b1 v_b2)`; products commute bit for bit, so entry
/// `(r, s)` equals entry `(s, r)` exactly and the matrix stays symmetric.
fn add_outer_product(
    prec: &mut DMatrix<f64>,
    fm: &FeatureMap,
    st: &PointStencils,
    p: usize,
    c: f64,
) {
    let d = prec.nrows();
    let (sx, sy) = (st.sx[p], st.sy[p]);
    let u = &st.wx[p * st.k..p * st.k + sx.len as usize];
    let v = &st.wy[p * st.k..p * st.k + sy.len as usize];
    let data = prec.as_mut_slice();
    data[0] += c;
    for (a2, &u2) in u.iter().enumerate() {
        let col0 = fm.index(sx.start as usize + a2, sy.start as usize);
        for (b2, &v2) in v.iter().enumerate() {
            let col = col0 + b2;
            // Bias row and column.
            let phi = u2 * v2;
            data[col] += c * phi;
            data[col * d] += c * phi;
            for (a1, &u1) in u.iter().enumerate() {
                let cu = c * (u1 * u2);
                let row0 = fm.index(sx.start as usize + a1, sy.start as usize);
                let run = &mut data[col * d + row0..col * d + row0 + v.len()];
                for (x, &v1) in run.iter_mut().zip(v) {
                    *x += cu * (v1 * v2);
                }
            }
        }
    }
}

impl FullPosterior {
    pub fn prior(fm: &FeatureMap, variance: f64) -> Self {
        let d = fm.hinges() + 1;
        FullPosterior {
            mean: DVector::zeros(d),
            precision: DMatrix::from_diagonal_element(d, d, 1.0 / variance),
            bw: bandwidth(fm),
            factor: None,
            covariance: None,
        }
    }

    /// A posterior from stored mean and precision; `None` unless the
    /// precision has the structure the features produce and is positive
    /// definite.
    pub fn from_parts(
        fm: &FeatureMap,
        mean: DVector<f64>,
        precision: DMatrix<f64>,
    ) -> Option<Self> {
        let bw = bandwidth(fm);
        if !ArrowBand::fits_profile(&precision, bw) {
            return None;
        }
        let factor = ArrowBand::from_dense(&precision, bw).cholesky()?;
        Some(FullPosterior {
            mean,
            precision,
            bw,
            factor: Some(factor),
            covariance: None,
        })
    }

    /// The posterior after `iterations` variational iterations on one batch,
    /// with `self` as the prior.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if the Cholesky factorisation fails
    /// (only on numerical breakdown; the precision is positive definite in
    /// exact arithmetic).
    pub fn updated(
        &self,
        fm: &FeatureMap,
        st: &PointStencils,
        targets: &[f64],
        iterations: usize,
    ) -> Result<FullPosterior> {
        let d = self.mean.len();
        let n = targets.len();
        let [info] = scatter(
            fm,
            st,
            &plan_chunks(st, DENSE_MIN_FILL),
            d,
            |p| [targets[p]],
        );
        let info = DVector::from_vec(info);
        let h = &self.precision * &self.mean + info;
        let mut moments: Option<Vec<(f64, f64)>> = None;
        let mut result = None;
        for it in 0..iterations {
            let lambda = lambdas(moments.as_deref(), n);
            let mut prec = self.precision.clone();
            for (p, &l) in lambda.iter().enumerate() {
                add_outer_product(&mut prec, fm, st, p, 2.0 * l);
            }
            let chol = ArrowBand::from_dense(&prec, self.bw)
                .cholesky()
                .ok_or_else(numerical_failure)?;
            let mean = DVector::from_vec(chol.solve(h.as_slice()));
            let mut post = FullPosterior {
                mean,
                precision: prec,
                bw: self.bw,
                factor: None,
                covariance: None,
            };
            if it + 1 < iterations {
                post.covariance = Some(chol.selected_inverse());
                moments = Some(post.predict(fm, st));
            } else {
                post.factor = Some(chol);
            }
            result = Some(post);
        }
        Ok(result.expect("iterations >= 1"))
    }

    /// The covariance on the precision's profile, computed once per
    /// posterior.
    pub fn covariance(&mut self) -> &ArrowBand {
        if self.covariance.is_none() {
            let factor = self.factor.get_or_insert_with(|| {
                ArrowBand::from_dense(&self.precision, self.bw)
                    .cholesky()
                    .expect("precision checked positive definite when it was built")
            });
            self.covariance = Some(factor.selected_inverse());
        }
        self.covariance.as_ref().expect("just computed")
    }

    /// `(phi^T mu, phi^T Sigma phi)` for the bias plus the separable hinge
    /// features `u[a] v[b]` of hinges `(sx + a, sy + b)`.
    fn moments(
        &self,
        fm: &FeatureMap,
        cov: &ArrowBand,
        sx: Span,
        u: &[f64],
        sy: Span,
        v: &[f64],
    ) -> (f64, f64) {
        let mut mu = self.mean[0];
        for (a, &ua) in u.iter().enumerate() {
            let row = fm.index(sx.start as usize + a, sy.start as usize);
            let m = &self.mean.as_slice()[row..row + v.len()];
            mu += ua * v.iter().zip(m).map(|(vb, mb)| vb * mb).sum::<f64>();
        }
        let var = cov.quadratic_form(fm.y.count, sx.start as usize, u, sy.start as usize, v);
        (mu, var)
    }

    /// Logit mean and variance at every point of `st` (needs the covariance
    /// to be cached, see [`FullPosterior::covariance`]).
    pub fn predict(&self, fm: &FeatureMap, st: &PointStencils) -> Vec<(f64, f64)> {
        let cov = self.covariance.as_ref().expect("covariance cached");
        let k = st.k;
        per_point(st.len(), |p| {
            let (sx, sy) = (st.sx[p], st.sy[p]);
            let u = &st.wx[p * k..p * k + sx.len as usize];
            let v = &st.wy[p * k..p * k + sy.len as usize];
            self.moments(fm, cov, sx, u, sy, v)
        })
    }

    /// Logit mean and variance at every cell centre (`[ix, iy]` row-major).
    pub fn predict_cells(&mut self, fm: &FeatureMap, nx: usize, ny: usize) -> (Vec<f64>, Vec<f64>) {
        self.covariance();
        let cov = self.covariance.as_ref().expect("covariance cached");
        let k = fm.max_span;
        let cell = |c: usize| {
            let (ix, iy) = (c / ny, c % ny);
            let (sx, sy) = (fm.cell_x[ix], fm.cell_y[iy]);
            let u = &fm.cell_wx[ix * k..ix * k + sx.len as usize];
            let v = &fm.cell_wy[iy * k..iy * k + sy.len as usize];
            self.moments(fm, cov, sx, u, sy, v)
        };
        let all: Vec<(f64, f64)> = if crate::parallel::global_pool_usable() {
            (0..nx * ny)
                .into_par_iter()
                .with_min_len(256)
                .map(cell)
                .collect()
        } else {
            (0..nx * ny).map(cell).collect()
        };
        all.into_iter().unzip()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::GridSpec;
    use crate::rng::Rng;

    /// Largest difference of `a` and `b` relative to the largest `|a|`.
    fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
        let scale = a.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        a.iter()
            .zip(b)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    /// The matrix products equal the per-point loops: with a kernel wider
    /// than the world (every support the whole box: views of the stencils),
    /// one that covers part of it (filled matrices), and points off the
    /// world (empty supports, bias only).
    #[test]
    fn matrix_products_equal_the_per_point_loops() {
        let spec = GridSpec::new([-4.0, 21.0, -3.0, 17.0], 1.0).unwrap();
        let mut rng = Rng::new(11);
        for &(gamma, off_world) in &[(1.0 / 72.0, false), (0.1, false), (1.0 / 72.0, true)] {
            let fm = FeatureMap::new(&spec, 25, 20, 1.0, gamma);
            let n = 2 * SUM_CHUNK_POINTS + 123;
            let xy: Vec<f64> = (0..n)
                .flat_map(|p| {
                    let far = off_world && p % 97 == 0;
                    let x = if far {
                        500.0
                    } else {
                        rng.uniform_range(-4.0, 21.0)
                    };
                    [x, rng.uniform_range(-3.0, 17.0)]
                })
                .collect();
            let st = PointStencils::compute(&fm, &xy);
            let d = fm.hinges() + 1;
            let whole = (0..n).all(|p| st.sx[p].len == 25 && st.sy[p].len == 20);
            assert_eq!(
                whole,
                gamma < 0.05 && !off_world,
                "support shapes of the case"
            );
            let (by_loops, by_products) = (
                plan_chunks(&st, f64::INFINITY),
                plan_chunks(&st, DENSE_MIN_FILL),
            );
            assert!(
                by_products.iter().all(|c| c.dense),
                "gamma {gamma}: the products are taken"
            );
            assert!(by_loops.iter().all(|c| !c.dense));
            let coef: Vec<f64> = (0..n).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
            let coef2: Vec<f64> = (0..n).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
            let [loops, loops2] = scatter(&fm, &st, &by_loops, d, |p| [coef[p], coef2[p]]);
            let [products, products2] = scatter(&fm, &st, &by_products, d, |p| [coef[p], coef2[p]]);
            assert!(rel_diff(&loops, &products) < 1e-12, "scatter {gamma}");
            assert!(rel_diff(&loops2, &products2) < 1e-12, "scatter {gamma}");
            assert_eq!(
                loops[0], products[0],
                "the bias sums the same terms in order"
            );
            // Each of a pass's sums has the bits it has alone.
            for (c, both) in [(&coef, &loops), (&coef2, &loops2)] {
                assert_eq!(&scatter(&fm, &st, &by_loops, d, |p| [c[p]])[0], both);
            }
            let [alone] = scatter(&fm, &st, &by_products, d, |p| [coef2[p]]);
            assert_eq!(alone, products2);
            let v: Vec<f64> = (0..d).map(|_| rng.uniform_range(-1.0, 1.0)).collect();
            let g_loops = gather_all(&fm, &st, &by_loops, &v);
            let g_products = gather_all(&fm, &st, &by_products, &v);
            let direct: Vec<f64> = (0..n).map(|p| gather(&fm, &st, p, &v)).collect();
            assert_eq!(g_loops, direct);
            assert!(rel_diff(&g_loops, &g_products) < 1e-12, "gather {gamma}");
        }
    }

    #[test]
    fn fixed_width_rows_equal_the_span_loops_bitwise() {
        // The defaults' 4 hinges per axis, with points near and past the
        // world's edges (shorter spans) and coefficients of both signs
        // (products of -0.0 past the spans).
        let spec = GridSpec::new([-4.0, 21.0, -3.0, 17.0], 1.0).unwrap();
        let fm = FeatureMap::new(&spec, 25, 20, 1.0, 6.0);
        assert_eq!(fm.max_span, SMALL_SPAN);
        let mut rng = Rng::new(19);
        let n = 3000;
        let xy: Vec<f64> = (0..2 * n).map(|_| rng.uniform_range(-7.0, 24.0)).collect();
        let st = PointStencils::compute(&fm, &xy);
        assert!((0..n).any(|p| (1..SMALL_SPAN as u32).contains(&st.sy[p].len)));
        let b = HingeBox {
            x0: 0,
            bx: 25,
            y0: 0,
            by: 20,
        };
        let coef: Vec<[f64; 2]> = (0..n)
            .map(|_| {
                [
                    rng.uniform_range(-1.0, 1.0),
                    -rng.uniform_range(0.0, 1e-300),
                ]
            })
            .collect();
        let sums = |fixed_width: bool| {
            let mut parts = std::array::from_fn(|_| vec![0.0; b.bx * b.by + SMALL_SPAN]);
            for (p, c) in coef.iter().enumerate() {
                add_point(&st, p, &b, c, &mut parts, fixed_width);
            }
            parts
        };
        let (fixed, spans) = (sums(true), sums(false));
        for (f, s) in fixed.iter().zip(&spans) {
            let bits = |v: &[f64]| {
                v[..b.bx * b.by]
                    .iter()
                    .map(|x| x.to_bits())
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(f), bits(s));
            assert!(s.iter().any(|&x| x != 0.0));
        }
    }

    /// Narrow kernels (the defaults: a few hinges per point over a chunk
    /// spread across the world) keep the per-point loops.
    #[test]
    fn narrow_kernels_keep_the_loops() {
        let spec = GridSpec::new([0.0, 40.0, 0.0, 40.0], 1.0).unwrap();
        let fm = FeatureMap::new(&spec, 40, 40, 1.0, 6.0);
        let mut rng = Rng::new(3);
        let xy: Vec<f64> = (0..2 * SUM_CHUNK_POINTS)
            .map(|_| rng.uniform_range(0.0, 40.0))
            .collect();
        let st = PointStencils::compute(&fm, &xy);
        assert!(plan_chunks(&st, DENSE_MIN_FILL).iter().all(|c| !c.dense));
    }

    /// A kernel so wide that a chunk's weight matrices would pass
    /// `DENSE_MAX_WEIGHTS` keeps the loops, whose buffers do not grow
    /// with the chunk; a narrower chunk of the same points takes the
    /// products.
    #[test]
    fn boxes_beyond_the_weight_cap_keep_the_loops() {
        let spec = GridSpec::new([0.0, 300.0, 0.0, 300.0], 1.0).unwrap();
        let fm = FeatureMap::new(&spec, 300, 300, 1.0, 1e-5);
        let mut rng = Rng::new(5);
        let xy: Vec<f64> = (0..SUM_CHUNK_POINTS)
            .flat_map(|_| [rng.uniform_range(0.0, 300.0), rng.uniform_range(0.0, 300.0)])
            .collect();
        let st = PointStencils::compute(&fm, &xy);
        const { assert!(600 * SUM_CHUNK_POINTS > super::super::dense::DENSE_MAX_WEIGHTS) };
        assert_eq!(
            support_box(&st, 0..SUM_CHUNK_POINTS, DENSE_MIN_FILL).map(|(_, dense)| dense),
            Some(false)
        );
        assert_eq!(
            support_box(&st, 0..1024, DENSE_MIN_FILL).map(|(_, dense)| dense),
            Some(true)
        );
    }
}
