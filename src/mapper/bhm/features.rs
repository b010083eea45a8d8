//! The truncated, separable RBF feature map of the Bayesian Hilbert Map.
//!
//! Hinges lie on a regular grid, so the 2-D feature of hinge `(i, j)` at a
//! point `(x, y)` factors into two 1-D weights:
//!
//! ```text
//! phi_ij(x, y) = exp(-gamma |(x, y) - h_ij|^2)
//!              = exp(-gamma (x - hx_i)^2) * exp(-gamma (y - hy_j)^2)
//! ```
//!
//! Each 1-D weight is kept only within the cut-off radius
//! `R = sqrt(ln(1 / FEATURE_TOLERANCE) / gamma)` of the hinge; beyond it the
//! weight, and therefore every 2-D feature using it (the other factor is at
//! most 1), is below [`FEATURE_TOLERANCE`]. The support of a point is thus a
//! small square of hinges, found by index arithmetic (no search), and every
//! feature that is dropped is smaller than the tolerance.

use crate::geometry::GridSpec;
use crate::simd::SimdPath;
use crate::vsa::fastmath::{exp, Fused, MulAdd, Unfused};

/// Features below this value (the maximum of a feature is 1) are treated as
/// exactly zero. The approximation is exact to this absolute tolerance per
/// feature: a dropped feature `phi < 1e-9` changes a logit `phi^T mu` by at
/// most `1e-9 |mu_m|` per dropped hinge.
pub const FEATURE_TOLERANCE: f64 = 1e-9;

/// Number of hinges needed to cover `extent` with `spacing` (rounding
/// tolerant like the cell count of [`GridSpec`], so 10 / 0.1 gives 100).
pub(crate) fn hinges_for(extent: f64, spacing: f64) -> f64 {
    let n = extent / spacing;
    let rounded = n.round();
    if (n - rounded).abs() < 1e-9 * rounded.max(1.0) {
        rounded
    } else {
        n.ceil()
    }
}

/// One axis of the hinge grid: hinge `i` sits at `first + i * spacing`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct HingeAxis {
    pub first: f64,
    pub spacing: f64,
    pub count: usize,
}

/// The 1-D weights of one coordinate: hinges `start .. start + len`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct Span {
    pub start: u32,
    pub len: u32,
}

impl HingeAxis {
    /// Hinges at the centres of `count` hinge cells of side `spacing` laid
    /// from `min` (the world edge).
    pub fn new(min: f64, spacing: f64, count: usize) -> Self {
        HingeAxis {
            first: min + 0.5 * spacing,
            spacing,
            count,
        }
    }

    /// Position of hinge `i`.
    pub fn position(&self, i: usize) -> f64 {
        self.first + i as f64 * self.spacing
    }

    /// Writes the non-negligible weights `exp(-gamma (c - h_i)^2)` for
    /// `|c - h_i| <= radius` into `out[..len]` (at most `out.len()` of them)
    /// and returns their hinge span and the weights' sum.
    pub fn weights(&self, c: f64, k: &Kernel, out: &mut [f64]) -> (Span, f64) {
        match self.support(c, k, out.len()) {
            Some((span, d0)) => {
                let [w0, r0] = exp_args(d0, self.spacing, k).map(exp);
                let len = span.len as usize;
                (span, recur(w0, r0, k, len, &mut out[..len]))
            }
            None => (Span::default(), 0.0),
        }
    }

    /// The span of hinges within `radius` of `c` (at most `max_len` of
    /// them) and `d0 = c - h_start`; `None` for an empty span (and for a
    /// `c` that is not finite).
    #[inline(always)]
    fn support(&self, c: f64, k: &Kernel, max_len: usize) -> Option<(Span, f64)> {
        let (start, len, d0) = axis_support(c, self.axis_params(k, max_len));
        (len > 0.0).then(|| {
            let span = Span {
                start: start as u32,
                len: len as u32,
            };
            (span, d0)
        })
    }

    /// This axis's constants for [`axis_support`].
    #[inline(always)]
    fn axis_params(&self, k: &Kernel, max_len: usize) -> AxisParams {
        AxisParams {
            first: self.first,
            spacing: self.spacing,
            last: self.count as f64 - 1.0,
            radius: k.radius,
            max_len: max_len as f64,
        }
    }
}

/// One axis's constants of [`axis_support`], as floats.
#[derive(Debug, Clone, Copy)]
struct AxisParams {
    first: f64,
    spacing: f64,
    /// Index of the last hinge.
    last: f64,
    radius: f64,
    max_len: f64,
}

/// `(start, len, d0)` of the hinges within `radius` of `c`: the first
/// hinge `ceil((c - R - first) / s)` and the last `floor((c + R - first) /
/// s)`, both clamped to the grid, `len` at most `max_len` (0: none), and
/// `d0 = c - h_start`. Integer-valued floats and selects only, no branch,
/// so that a loop over coordinates vectorises; [`HingeAxis::support`] and
/// the batched stencils share it, so they agree bit for bit.
#[inline(always)]
fn axis_support(c: f64, a: AxisParams) -> (f64, f64, f64) {
    let lo = (c - a.radius - a.first) / a.spacing;
    let hi = (c + a.radius - a.first) / a.spacing;
    // `max`/`min` with 0 and `last` also map a NaN bound into the grid;
    // the comparisons below are false for NaN, so the span is empty.
    let start = lo.ceil().max(0.0);
    let end = hi.floor().min(a.last);
    let some = hi >= 0.0 && lo <= a.last && start <= end;
    let len = if some {
        (end - start + 1.0).min(a.max_len)
    } else {
        0.0
    };
    let start = if some { start } else { 0.0 };
    (start, len, c - (a.first + start * a.spacing))
}

/// The two exponents of a support's weights: `w_0 = exp(-gamma d0^2)` and
/// `r_0 = exp(2 gamma d0 s)` (see [`recur`]).
#[inline(always)]
fn exp_args(d0: f64, spacing: f64, k: &Kernel) -> [f64; 2] {
    [-k.gamma * d0 * d0, 2.0 * k.gamma * d0 * spacing]
}

/// Fills `out[..len]` with `exp(-gamma (d0 - j s)^2)`, `j = 0, 1, ...`,
/// from `w0 = exp(-gamma d0^2)` and `r0 = exp(2 gamma d0 s)`, and returns
/// their sum (in order); `out[len..]` gets values that are not to be read
/// (the loop runs over all of `out`, whose length is fixed per map, so that
/// its exit is predicted). Recurrence `w_{j+1} = w_j r_j`, `r_j = r0 step
/// q^j`, `q = step^2 = exp(-2 gamma s^2)`: two exponentials per axis
/// instead of one per hinge. (A span of two or more hinges implies
/// `s <= 2R`, so `r0 <= exp(4 gamma R^2) = 1e36`: no overflow.) Relative
/// error grows by about one rounding per step, below 1e-15 for any
/// realistic span.
#[inline(always)]
fn recur(w0: f64, r0: f64, k: &Kernel, len: usize, out: &mut [f64]) -> f64 {
    let [sum] = recur_lanes([w0], [r0], k, [len as f64], out);
    sum
}

/// [`recur`] for `L` points side by side, point `l` into
/// `out[l w..(l + 1) w]` (`w = out.len() / L`) with `len[l]` summed: the
/// same operations per point, interleaved so that a loop over the lanes
/// vectorises.
#[inline(always)]
fn recur_lanes<const L: usize>(
    w0: [f64; L],
    r0: [f64; L],
    k: &Kernel,
    len: [f64; L],
    out: &mut [f64],
) -> [f64; L] {
    let width = out.len() / L;
    let (mut w, mut r) = (w0, r0.map(|r| r * k.step));
    let q = k.step * k.step;
    let mut sum = [0.0f64; L];
    let mut jf = 0.0;
    for j in 0..width {
        for l in 0..L {
            out[l * width + j] = w[l];
            sum[l] += if jf < len[l] { w[l] } else { 0.0 };
            w[l] *= r[l];
            r[l] *= q;
        }
        jf += 1.0;
    }
    sum
}

/// The RBF precision with its cut-off radius and `step = exp(-gamma s^2)`
/// (s = hinge spacing), precomputed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Kernel {
    pub gamma: f64,
    pub radius: f64,
    pub step: f64,
}

/// The hinge grid with its kernel and the cached stencils of the cell
/// centres (they depend only on the grid, so they are computed once).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FeatureMap {
    pub x: HingeAxis,
    pub y: HingeAxis,
    pub kernel: Kernel,
    /// Upper bound of hinges per axis in one support.
    pub max_span: usize,
    /// Per cell column `ix`: span and weights along x (`max_span` stride).
    pub cell_x: Vec<Span>,
    pub cell_wx: Vec<f64>,
    /// Per cell row `iy`.
    pub cell_y: Vec<Span>,
    pub cell_wy: Vec<f64>,
}

impl FeatureMap {
    pub fn new(spec: &GridSpec, hx: usize, hy: usize, spacing: f64, gamma: f64) -> Self {
        let [x_min, _, y_min, _] = spec.bounds();
        let x = HingeAxis::new(x_min, spacing, hx);
        let y = HingeAxis::new(y_min, spacing, hy);
        let radius = ((1.0 / FEATURE_TOLERANCE).ln() / gamma).sqrt();
        // An interval of length 2R holds at most floor(2R/s) + 1 grid points.
        // Should rounding of the two ends admit one more, `weights` drops the
        // far end, which then lies at R (1 - O(1e-15)): a feature equal to
        // the tolerance to 15 digits. (This bound fixes the precision's
        // bandwidth, whose square the full covariance's cost scales with.)
        let per_axis = (2.0 * radius / spacing).floor() + 1.0;
        let max_span = (per_axis.min(hx.max(hy) as f64) as usize).max(1);
        let mut fm = FeatureMap {
            x,
            y,
            kernel: Kernel {
                gamma,
                radius,
                step: (-gamma * spacing * spacing).exp(),
            },
            max_span,
            cell_x: Vec::new(),
            cell_wx: Vec::new(),
            cell_y: Vec::new(),
            cell_wy: Vec::new(),
        };
        let res = spec.resolution_m();
        let (cx, wx) = fm.axis_stencils(&fm.x, x_min, res, spec.nx());
        let (cy, wy) = fm.axis_stencils(&fm.y, y_min, res, spec.ny());
        fm.cell_x = cx;
        fm.cell_wx = wx;
        fm.cell_y = cy;
        fm.cell_wy = wy;
        fm
    }

    fn axis_stencils(
        &self,
        axis: &HingeAxis,
        min: f64,
        res: f64,
        n: usize,
    ) -> (Vec<Span>, Vec<f64>) {
        let k = self.max_span;
        let mut spans = Vec::with_capacity(n);
        let mut w = vec![0.0; n * k];
        for (i, out) in w.chunks_exact_mut(k).enumerate() {
            let c = min + (i as f64 + 0.5) * res;
            spans.push(axis.weights(c, &self.kernel, out).0);
        }
        (spans, w)
    }

    /// Number of hinges `M` (features without the bias).
    pub fn hinges(&self) -> usize {
        self.x.count * self.y.count
    }

    /// Feature index of hinge `(i, j)`; index 0 is the bias.
    #[inline]
    pub fn index(&self, i: usize, j: usize) -> usize {
        1 + i * self.y.count + j
    }
}

/// Per-point supports of a batch: spans and weights along both axes,
/// `max_span` values per point per axis, and each point's feature sum.
#[derive(Debug, Clone, Default)]
pub(crate) struct PointStencils {
    pub k: usize,
    pub sx: Vec<Span>,
    pub wx: Vec<f64>,
    pub sy: Vec<Span>,
    pub wy: Vec<f64>,
    /// `S_p` of [`PointStencils::feature_sum`].
    sums: Vec<f64>,
}

/// Below this many points the stencils are computed on the calling thread.
const PARALLEL_MIN_POINTS: usize = 4096;
/// Fixed chunk of points per parallel task (the result does not depend on
/// it: each point's stencil is computed independently).
const CHUNK_POINTS: usize = 1024;

simd_dispatch! {
    /// The stencils of one chunk of at most [`CHUNK_POINTS`] points (see
    /// [`PointStencils::compute_into`]), in the build for the fastest SIMD
    /// path the CPU has (same bits on every path: [`exp`] and the
    /// recurrences use no fused operations). The stencils' two
    /// exponentials per point and axis, were they libm calls, would be a
    /// third of a default BHM update; this `exp` vectorises.
    fn fill_chunk / fill_chunk_on / fill_chunk_body(
        fm: &FeatureMap,
        xy: &[f64],
        sx: &mut [Span],
        wx: &mut [f64],
        sy: &mut [Span],
        wy: &mut [f64],
        sums: &mut [f64],
    )
}

/// [`fill_chunk`]'s code (`A` unused: no fused operations, so every path
/// gives the same bits). Four passes over the chunk, each a loop the
/// compiler vectorises: per axis the supports and the exponents of `w_0`
/// and `r_0` ([`axis_support`], [`exp_args`]), the exponentials, per axis
/// the recurrences of 4 points side by side ([`recur`]'s steps per lane),
/// and the spans and sums.
#[inline(always)]
#[allow(clippy::extra_unused_type_parameters)]
fn fill_chunk_body<A: MulAdd>(
    fm: &FeatureMap,
    xy: &[f64],
    sx: &mut [Span],
    wx: &mut [f64],
    sy: &mut [Span],
    wy: &mut [f64],
    sums: &mut [f64],
) {
    const LANES: usize = 4;
    let (k, kernel) = (fm.max_span, &fm.kernel);
    let m = xy.len() / 2;
    for (a, (axis, spans, w)) in [(&fm.x, &mut *sx, &mut *wx), (&fm.y, &mut *sy, &mut *wy)]
        .into_iter()
        .enumerate()
    {
        // Per point: start, length, and the exponents of w0 and r0 (zero
        // for an empty span, whose weights are not read).
        let mut start = [0.0f64; CHUNK_POINTS];
        let mut len = [0.0f64; CHUNK_POINTS];
        let mut e = [[0.0f64; CHUNK_POINTS]; 2];
        let mut coord = [0.0f64; CHUNK_POINTS];
        let mut sum = [0.0f64; CHUNK_POINTS];
        let params = axis.axis_params(kernel, k);
        for (c, xy) in coord[..m].iter_mut().zip(xy.chunks_exact(2)) {
            *c = xy[a];
        }
        let [e0, e1] = &mut e;
        for p in 0..m {
            let (s, l, d0) = axis_support(coord[p], params);
            let [x0, x1] = exp_args(d0, axis.spacing, kernel);
            start[p] = s;
            len[p] = l;
            (e0[p], e1[p]) = if l > 0.0 { (x0, x1) } else { (0.0, 0.0) };
        }
        for x in &mut e0[..m] {
            *x = exp(*x);
        }
        for x in &mut e1[..m] {
            *x = exp(*x);
        }
        // The recurrences, 4 points side by side.
        let w = &mut w[..m * k];
        let groups = m / LANES * LANES;
        for (g, out) in w[..groups * k].chunks_exact_mut(LANES * k).enumerate() {
            let g = g * LANES;
            let lane = |v: &[f64]| -> [f64; LANES] { std::array::from_fn(|l| v[g + l]) };
            let sl = recur_lanes(lane(e0), lane(e1), kernel, lane(&len), out);
            sum[g..g + LANES].copy_from_slice(&sl);
        }
        for p in groups..m {
            sum[p] = recur(
                e0[p],
                e1[p],
                kernel,
                len[p] as usize,
                &mut w[p * k..(p + 1) * k],
            );
        }
        for p in 0..m {
            spans[p] = Span {
                start: start[p] as u32,
                len: len[p] as u32,
            };
        }
        // S_p = 1 + u v, from the x sum kept in `sums`.
        for (s, &u) in sums[..m].iter_mut().zip(&sum) {
            *s = if a == 0 { u } else { 1.0 + *s * u };
        }
    }
}

impl PointStencils {
    /// Stencils of the points `xy` (a flat `x0, y0, x1, y1, ...` list).
    pub fn compute(fm: &FeatureMap, xy: &[f64]) -> Self {
        let mut s = PointStencils::default();
        s.compute_into(fm, xy);
        s
    }

    /// Like [`PointStencils::compute`], reusing this value's buffers (a
    /// mapper updated every step then allocates, and page-faults, nothing).
    /// The same values as [`HingeAxis::weights`] per point and axis, in
    /// three passes per chunk so that the exponentials vectorise: supports
    /// and exponents, the exponentials, the recurrences.
    pub fn compute_into(&mut self, fm: &FeatureMap, xy: &[f64]) {
        use rayon::prelude::*;
        let n = xy.len() / 2;
        let k = fm.max_span;
        self.k = k;
        // Stale values past each point's span are never read.
        self.sx.resize(n, Span::default());
        self.sy.resize(n, Span::default());
        self.wx.resize(n * k, 0.0);
        self.wy.resize(n * k, 0.0);
        self.sums.resize(n, 0.0);
        let fill = |xy: &[f64],
                    sx: &mut [Span],
                    wx: &mut [f64],
                    sy: &mut [Span],
                    wy: &mut [f64],
                    sums: &mut [f64]| fill_chunk(fm, xy, sx, wx, sy, wy, sums);
        if n < PARALLEL_MIN_POINTS || !crate::parallel::global_pool_usable() {
            for (c, xy) in xy.chunks(2 * CHUNK_POINTS).enumerate() {
                let r = c * CHUNK_POINTS..c * CHUNK_POINTS + xy.len() / 2;
                fill(
                    xy,
                    &mut self.sx[r.clone()],
                    &mut self.wx[r.start * k..r.end * k],
                    &mut self.sy[r.clone()],
                    &mut self.wy[r.start * k..r.end * k],
                    &mut self.sums[r],
                );
            }
        } else {
            xy.par_chunks(2 * CHUNK_POINTS)
                .zip(self.sx.par_chunks_mut(CHUNK_POINTS))
                .zip(self.wx.par_chunks_mut(CHUNK_POINTS * k))
                .zip(self.sy.par_chunks_mut(CHUNK_POINTS))
                .zip(self.wy.par_chunks_mut(CHUNK_POINTS * k))
                .zip(self.sums.par_chunks_mut(CHUNK_POINTS))
                .for_each(|(((((xy, sx), wx), sy), wy), sums)| fill(xy, sx, wx, sy, wy, sums));
        }
    }

    pub fn len(&self) -> usize {
        self.sx.len()
    }

    /// `S_p = 1 + sum_m phi_m` of point `p`: the sum of all its features,
    /// the bias included (`(sum_a u_a) (sum_b v_b)` for the hinges, the
    /// features being separable).
    #[inline]
    pub fn feature_sum(&self, p: usize) -> f64 {
        self.sums[p]
    }

    /// Calls `f(feature_index, phi)` for every hinge feature of point `p`
    /// (the bias, always 1, is not included).
    #[inline]
    pub fn for_each(&self, fm: &FeatureMap, p: usize, mut f: impl FnMut(usize, f64)) {
        self.for_each_row(fm, p, |row, u, wy| {
            for (b, &v) in wy.iter().enumerate() {
                f(row + b, u * v);
            }
        });
    }

    /// Calls `f(first_index, u, wy)` once per hinge column of point `p`'s
    /// support: the features `first_index + b` are `u * wy[b]`.
    #[inline]
    pub fn for_each_row(&self, fm: &FeatureMap, p: usize, mut f: impl FnMut(usize, f64, &[f64])) {
        let (sx, sy) = (self.sx[p], self.sy[p]);
        let wx = &self.wx[p * self.k..p * self.k + sx.len as usize];
        let wy = &self.wy[p * self.k..p * self.k + sy.len as usize];
        for (a, &u) in wx.iter().enumerate() {
            f(fm.index(sx.start as usize + a, sy.start as usize), u, wy);
        }
    }
}

/// The Jaakkola-Jordan coefficient `lambda(xi) = tanh(xi / 2) / (4 xi)`
/// `= (sigmoid(xi) - 1/2) / (2 xi)`, with its limit `1/8` at `xi -> 0`
/// (series `1/8 - xi^2 / 96` below `1e-4`). Even in `xi`.
pub fn jj_lambda(xi: f64) -> f64 {
    let a = xi.abs();
    if a < 1e-4 {
        0.125 - a * a / 96.0
    } else {
        (0.5 * a).tanh() / (4.0 * a)
    }
}

/// The probit (MacKay) approximation of the predictive probability of a
/// logistic model whose logit is Gaussian with mean `mu_a` and variance
/// `var_a`: `p = sigmoid(mu_a / sqrt(1 + pi var_a / 8))`.
#[inline(always)]
pub fn probit_probability(mu_a: f64, var_a: f64) -> f64 {
    let kappa = 1.0 / (1.0 + std::f64::consts::PI * var_a / 8.0).sqrt();
    sigmoid(kappa * mu_a)
}

/// The logistic function `1 / (1 + e^-z)`, with the crate's [`exp`]
/// (within 2 ulp of libm's, the same bits on every CPU, and vectorised in
/// loops such as [`probit_into`]).
#[inline(always)]
pub fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + exp(-z))
}

simd_dispatch! {
    /// `out[i] = probit_probability(mu[i], var[i])` over equal-length
    /// slices, in the build for the fastest SIMD path the CPU has (the
    /// same bits as the scalar function on every path: no fused
    /// operations); a grid's probabilities in one vectorised pass.
    pub(crate) fn probit_into / probit_into_on / probit_body(mu: &[f64], var: &[f64], out: &mut [f64])
}

/// [`probit_into`]'s code (`A` unused, as in [`fill_chunk_body`]).
#[inline(always)]
#[allow(clippy::extra_unused_type_parameters)]
fn probit_body<A: MulAdd>(mu: &[f64], var: &[f64], out: &mut [f64]) {
    for ((o, &m), &v) in out.iter_mut().zip(mu).zip(var) {
        *o = probit_probability(m, v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn weights_are_the_exact_kernel_on_the_cut_off_support() {
        let mut rng = Rng::new(5);
        for &(gamma, spacing) in &[(6.0, 1.0), (0.02, 0.5), (1.5, 2.0), (40.0, 0.3)] {
            let axis = HingeAxis::new(-3.0, spacing, 25);
            let radius = ((1.0 / FEATURE_TOLERANCE).ln() / gamma).sqrt();
            let kernel = Kernel {
                gamma,
                radius,
                step: (-gamma * spacing * spacing).exp(),
            };
            let mut out = vec![0.0; 200];
            for _ in 0..200 {
                let c = rng.uniform_range(-6.0, 30.0);
                let (span, _) = axis.weights(c, &kernel, &mut out);
                for i in 0..axis.count {
                    let d = c - axis.position(i);
                    let exact = (-gamma * d * d).exp();
                    let k = i.wrapping_sub(span.start as usize);
                    if k < span.len as usize {
                        assert!(d.abs() <= radius * (1.0 + 1e-12));
                        assert!(
                            (out[k] - exact).abs() <= 1e-13 * exact,
                            "{} vs {exact}",
                            out[k]
                        );
                    } else {
                        // Everything left out is below the tolerance.
                        assert!(exact < FEATURE_TOLERANCE * (1.0 + 1e-9), "{exact}");
                    }
                }
            }
        }
    }

    #[test]
    fn a_coordinate_that_is_not_finite_has_no_support() {
        let axis = HingeAxis::new(-3.0, 1.0, 25);
        let kernel = Kernel {
            gamma: 6.0,
            radius: ((1.0 / FEATURE_TOLERANCE).ln() / 6.0).sqrt(),
            step: (-6.0f64).exp(),
        };
        let mut out = vec![0.0; 4];
        for c in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(
                axis.weights(c, &kernel, &mut out),
                (Span::default(), 0.0),
                "{c}"
            );
        }
        // At the grid's ends the span is clipped, not empty.
        let (span, _) = axis.weights(-3.4, &kernel, &mut out);
        assert_eq!((span.start, span.len), (0, 1));
        let (span, _) = axis.weights(21.9, &kernel, &mut out);
        assert_eq!((span.start, span.start + span.len), (23, 25));
    }

    #[test]
    fn batched_stencils_equal_the_per_point_weights_bitwise() {
        let spec = GridSpec::new([-2.0, 30.0, -5.0, 20.0], 0.5).unwrap();
        let mut rng = Rng::new(3);
        for &(spacing, gamma) in &[(1.0, 6.0), (1.0, 1.0 / 72.0), (0.5, 40.0)] {
            let hx = hinges_for(32.0, spacing) as usize;
            let hy = hinges_for(25.0, spacing) as usize;
            let fm = FeatureMap::new(&spec, hx, hy, spacing, gamma);
            // Across several chunks, with points outside the hinge grid.
            let xy: Vec<f64> = (0..2 * 5000)
                .map(|_| rng.uniform_range(-8.0, 36.0))
                .collect();
            for threads in [1, 2] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let st = pool.install(|| PointStencils::compute(&fm, &xy));
                let k = fm.max_span;
                let mut out = vec![0.0; k];
                for (p, c) in xy.chunks_exact(2).enumerate() {
                    let (sx, u) = fm.x.weights(c[0], &fm.kernel, &mut out);
                    assert_eq!(st.sx[p], sx);
                    assert_eq!(
                        &st.wx[p * k..p * k + sx.len as usize],
                        &out[..sx.len as usize]
                    );
                    let (sy, v) = fm.y.weights(c[1], &fm.kernel, &mut out);
                    assert_eq!(st.sy[p], sy);
                    assert_eq!(
                        &st.wy[p * k..p * k + sy.len as usize],
                        &out[..sy.len as usize]
                    );
                    assert_eq!(st.feature_sum(p).to_bits(), (1.0 + u * v).to_bits());
                }
            }
            // Every SIMD path's build of a chunk gives the same bits.
            let st = PointStencils::compute(&fm, &xy);
            let (m, k) = (CHUNK_POINTS, fm.max_span);
            for path in SimdPath::available() {
                let (mut sx, mut sy) = (vec![Span::default(); m], vec![Span::default(); m]);
                let (mut wx, mut wy) = (vec![0.0; m * k], vec![0.0; m * k]);
                let mut sums = vec![0.0; m];
                let xy = &xy[2 * m..4 * m];
                fill_chunk_on(path, &fm, xy, &mut sx, &mut wx, &mut sy, &mut wy, &mut sums);
                assert_eq!(&st.sx[m..2 * m], &sx[..], "{path:?}");
                assert_eq!(&st.sy[m..2 * m], &sy[..], "{path:?}");
                for p in 0..m {
                    let (lx, ly) = (sx[p].len as usize, sy[p].len as usize);
                    assert_eq!(
                        &st.wx[(m + p) * k..(m + p) * k + lx],
                        &wx[p * k..p * k + lx]
                    );
                    assert_eq!(
                        &st.wy[(m + p) * k..(m + p) * k + ly],
                        &wy[p * k..p * k + ly]
                    );
                    assert_eq!(st.feature_sum(m + p).to_bits(), sums[p].to_bits());
                }
            }
        }
    }

    #[test]
    fn probit_paths_agree_bitwise_and_with_libm() {
        let mut rng = Rng::new(23);
        let mut mu: Vec<f64> = (0..4000).map(|_| rng.uniform_range(-60.0, 60.0)).collect();
        let mut var: Vec<f64> = (0..4000).map(|_| rng.uniform_range(0.0, 1e4)).collect();
        mu.extend([0.0, -0.0, 1e300, -1e300, 800.0, -800.0, f64::NAN, 1.0]);
        var.extend([0.0, 1e-300, 0.0, 0.0, 0.0, 0.0, 1.0, f64::INFINITY]);
        let scalar: Vec<f64> = mu
            .iter()
            .zip(&var)
            .map(|(&m, &v)| probit_probability(m, v))
            .collect();
        for path in SimdPath::available() {
            let mut out = vec![0.0; mu.len()];
            probit_into_on(path, &mu, &var, &mut out);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&out), bits(&scalar), "{path:?}");
        }
        for ((&m, &v), &p) in mu.iter().zip(&var).zip(&scalar) {
            let kappa = 1.0 / (1.0 + std::f64::consts::PI * v / 8.0).sqrt();
            let libm = 1.0 / (1.0 + (-(kappa * m)).exp());
            if libm.is_nan() {
                assert!(p.is_nan());
            } else {
                assert!(
                    (p - libm).abs() <= 4.0 * f64::EPSILON * libm,
                    "{m} {v}: {p} vs {libm}"
                );
            }
        }
    }

    #[test]
    fn lambda_limit_and_probit_bounds() {
        assert_eq!(jj_lambda(0.0), 0.125);
        assert!((jj_lambda(1e-5) - 0.125).abs() < 1e-11);
        assert_eq!(probit_probability(0.0, 1e6), 0.5);
        assert!(probit_probability(-50.0, 0.0) > 0.0 && probit_probability(50.0, 0.0) <= 1.0);
    }
}
