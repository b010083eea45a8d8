//! Matrix products for wide kernels: the feature sums and dot products of
//! a chunk of points whose supports fill their common box of hinges.
//!
//! The features are separable, `phi_p[i, j] = u_p[i] v_p[j]` (x weights
//! `u_p`, y weights `v_p`, zero outside the point's support), so over a box
//! of `bx x by` hinges, with `U` the `n x bx` matrix of a chunk's x weights
//! and `V` the `n x by` matrix of its y weights:
//!
//! ```text
//! sum_p c_p phi_p   = (diag(c) U)^T V          (bx x by)
//! phi_p^T w         = w_0 + sum_j (U W)[p, j] V[p, j]   (W: w over the box)
//! ```
//!
//! These are the same sums as the per-point loops of `posterior` (which
//! walk each point's support), in another order: results agree to
//! rounding (tested against those loops). A 6 m kernel on 1 m hinges
//! spans the whole of a race track's world, so every point's support is
//! the box and the per-point loops are level-1 passes over ~700 hinges;
//! the products run at the machine's multiply-add rate instead. The path
//! is taken only when the supports fill at least [`DENSE_MIN_FILL`] of
//! the box, so narrow kernels (the defaults: 4 x 4 hinges per point) keep
//! the loops, which touch only the support.
//!
//! The products are `matrixmultiply`'s (through ndarray; single-threaded:
//! its threading feature is off), whose kernel is chosen for the CPU at run
//! time: as the VSA-OGM kernels, results depend on the inputs and the CPU's
//! vector path, never on the thread count (chunks are fixed, see
//! `posterior`).

use std::ops::Range;

use ndarray::linalg::general_mat_mul;
use ndarray::{s, Array2, ArrayView1, ArrayView2, CowArray, Ix2, ShapeBuilder};

use super::features::{FeatureMap, PointStencils};

/// The matrix products are used when the chunk's supports cover at least
/// this share of their bounding box (zero padding beyond it costs more
/// than the products save over the per-point loops).
pub(crate) const DENSE_MIN_FILL: f64 = 0.5;
/// Boxes of fewer hinges than this keep the per-point loops (the products'
/// packing is not repaid).
const DENSE_MIN_HINGES: usize = 64;
/// A chunk's weight matrices may hold at most this many values (8 MiB):
/// wider boxes keep the loops, whose buffers do not grow with the chunk.
pub(crate) const DENSE_MAX_WEIGHTS: usize = 1 << 20;

/// A box of hinges `x0..x0 + bx` by `y0..y0 + by`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct HingeBox {
    pub x0: usize,
    pub bx: usize,
    pub y0: usize,
    pub by: usize,
}

/// The bounding box of the non-empty supports of `points` (`None` when
/// none has one), and whether the chunk's sums are matrix products over
/// it: the supports fill at least `min_fill` of it, it has at least
/// [`DENSE_MIN_HINGES`] hinges and the chunk's weight matrices hold at
/// most [`DENSE_MAX_WEIGHTS`] values.
pub(crate) fn support_box(
    st: &PointStencils,
    points: Range<usize>,
    min_fill: f64,
) -> Option<(HingeBox, bool)> {
    let (mut x0, mut x1, mut y0, mut y1) = (usize::MAX, 0, usize::MAX, 0);
    let mut filled = 0.0f64;
    let mut rows = 0usize;
    let n = points.len();
    for p in points {
        let (sx, sy) = (st.sx[p], st.sy[p]);
        if sx.len == 0 || sy.len == 0 {
            continue;
        }
        x0 = x0.min(sx.start as usize);
        x1 = x1.max((sx.start + sx.len) as usize);
        y0 = y0.min(sy.start as usize);
        y1 = y1.max((sy.start + sy.len) as usize);
        filled += f64::from(sx.len) * f64::from(sy.len);
        rows += 1;
    }
    if rows == 0 {
        return None;
    }
    let (bx, by) = (x1 - x0, y1 - y0);
    let area = (bx * by) as f64 * rows as f64;
    // The matrices have a row for every point of the chunk.
    let weights = (bx + by) * n;
    let dense =
        bx * by >= DENSE_MIN_HINGES && weights <= DENSE_MAX_WEIGHTS && filled >= min_fill * area;
    Some((HingeBox { x0, bx, y0, by }, dense))
}

/// The x weights (`n x bx`) and y weights (`n x by`) of `points` over the
/// box, zero outside each support: views of the stencils' own rows when
/// every support of the chunk is the whole box (a kernel wider than the
/// world: no copy), else matrices filled from them.
fn weight_matrices<'a>(
    st: &'a PointStencils,
    points: Range<usize>,
    b: &HingeBox,
) -> (CowArray<'a, f64, Ix2>, CowArray<'a, f64, Ix2>) {
    let n = points.len();
    let whole = points.clone().all(|p| {
        let (sx, sy) = (st.sx[p], st.sy[p]);
        (
            sx.start as usize,
            sx.len as usize,
            sy.start as usize,
            sy.len as usize,
        ) == (b.x0, b.bx, b.y0, b.by)
    });
    if whole && n > 0 {
        let rows = |w: &'a [f64], len: usize| {
            let flat = &w[points.start * st.k..(points.end - 1) * st.k + len];
            ArrayView2::from_shape((n, len).strides((st.k, 1)), flat)
                .expect("rows of k values hold len <= k weights")
        };
        return (rows(&st.wx, b.bx).into(), rows(&st.wy, b.by).into());
    }
    let mut u = Array2::zeros((n, b.bx));
    let mut v = Array2::zeros((n, b.by));
    for (r, p) in points.enumerate() {
        let (sx, sy) = (st.sx[p], st.sy[p]);
        if sx.len == 0 || sy.len == 0 {
            continue;
        }
        let wx = &st.wx[p * st.k..p * st.k + sx.len as usize];
        let wy = &st.wy[p * st.k..p * st.k + sy.len as usize];
        let ox = sx.start as usize - b.x0;
        let oy = sy.start as usize - b.y0;
        u.row_mut(r)
            .slice_mut(s![ox..ox + wx.len()])
            .assign(&ArrayView1::from(wx));
        v.row_mut(r)
            .slice_mut(s![oy..oy + wy.len()])
            .assign(&ArrayView1::from(wy));
    }
    (u.into(), v.into())
}

/// `sum_p coef(p)[j] phi_p` over the box for each of the `K`
/// coefficients, side by side (`bx x K by`, the bias left out): `U^T
/// [diag(c_0) V | diag(c_1) V | ...]`, one product (the x weights are
/// packed once); each column's sum runs over the points in the same order
/// as a product of its block alone, so each block has the bits it would
/// have alone.
pub(crate) fn box_scatter<const K: usize>(
    st: &PointStencils,
    points: Range<usize>,
    b: &HingeBox,
    coef: impl Fn(usize) -> [f64; K],
) -> Array2<f64> {
    let first = points.start;
    let (u, v) = weight_matrices(st, points, b);
    // The scaled copies of V in one pass over it.
    let mut cv = Array2::zeros((v.nrows(), K * b.by));
    for (r, (mut row, vr)) in cv.rows_mut().into_iter().zip(v.rows()).enumerate() {
        let c = coef(first + r);
        for (j, &cj) in c.iter().enumerate() {
            row.slice_mut(s![j * b.by..(j + 1) * b.by])
                .zip_mut_with(&vr, |x, &y| *x = cj * y);
        }
    }
    let mut out = Array2::zeros((b.bx, K * b.by));
    general_mat_mul(1.0, &u.t(), &cv, 0.0, &mut out);
    out
}

/// `phi_p^T w` (bias included) of every point of `points`, whose supports
/// lie in the box: `w_0 + rowsum((U W) o V)`.
pub(crate) fn box_gather(
    fm: &FeatureMap,
    st: &PointStencils,
    points: Range<usize>,
    b: &HingeBox,
    w: &[f64],
) -> Vec<f64> {
    let n = points.len();
    let (u, v) = weight_matrices(st, points, b);
    let mut wbox = Array2::zeros((b.bx, b.by));
    for ((i, j), x) in wbox.indexed_iter_mut() {
        *x = w[fm.index(b.x0 + i, b.y0 + j)];
    }
    let mut t = Array2::zeros((n, b.by));
    general_mat_mul(1.0, &u, &wbox, 0.0, &mut t);
    t.rows()
        .into_iter()
        .zip(v.rows())
        .map(|(tr, vr)| {
            let (tr, vr) = (
                tr.to_slice()
                    .expect("rows of an owned matrix are contiguous"),
                vr.to_slice().expect("weight rows are contiguous"),
            );
            w[0] + dot4(tr, vr)
        })
        .collect()
}

/// `a^T b` in four interleaved partial sums (a fixed order, so the same
/// bits on every run; a single running sum would make each gather row a
/// chain of dependent additions).
fn dot4(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let rest: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    ((acc[0] + acc[1]) + (acc[2] + acc[3])) + rest
}

/// Adds the box sums `part` into the flat feature vector slice `out`,
/// whose first element is feature `lo`.
pub(crate) fn add_box(
    fm: &FeatureMap,
    b: &HingeBox,
    part: ArrayView2<f64>,
    lo: usize,
    out: &mut [f64],
) {
    for (i, row) in part.rows().into_iter().enumerate() {
        let first = fm.index(b.x0 + i, b.y0) - lo;
        for (x, &s) in out[first..first + b.by].iter_mut().zip(row) {
            *x += s;
        }
    }
}
