//! Dense scan updates of the exact VSA-OGM mapper by a non-uniform FFT
//! (type 3: scattered points to scattered frequencies), exact to the f32
//! rounding of the memories.
//!
//! A memory receives `F_k = sum_p e^{i (a_k x_p + b_k y_p)}` for the points
//! `p` of one slot (class and tile), tile-local `(x_p, y_p)`, and the bins'
//! rates `(a_k, b_k)`, `|a_k|, |b_k| <= S`. Within a tile of extent
//! `L_x x L_y` the sum is a band-limited function of the frequency, so it
//! is interpolated from samples on a uniform frequency grid (per axis,
//! written for x):
//!
//! * centre: `u_p = x_p - X`, `X = L_x / 2`, so `|u_p| <= X`, and
//!   `F_k = e^{i (a_k X + b_k Y)} sum_p e^{i (a_k u_p + b_k v_p)}`;
//! * grid: nodes `m h`, `|m| <= M`, spacing `h = pi / (sigma X)`
//!   (oversampling `sigma = 2`), `M = floor(S / h + w / 2)`;
//! * kernel: the "exponential of semicircle" `phi(t) = e^{beta (sqrt(1 - (2t/w)^2) - 1)}`
//!   on `|t| < w / 2` (width `w = 8` nodes, `beta = 2.30 w`, as FINUFFT), with
//!   Fourier transform `phi^(theta) = int phi(t) cos(theta t) dt`;
//! * by Poisson summation, `sum_m phi(a/h - m) e^{i m h u} = phi^(h u) e^{i a u}`
//!   plus aliases `phi^(h u + 2 pi j)`, `j != 0`, which are below `~1e-7` of
//!   `phi^(0)` for `|h u| <= pi / sigma`; hence
//!
//! `F_k ~= e^{i (a_k X + b_k Y)} sum_{m,n} phi(a_k/h_x - m) phi(b_k/h_y - n) G_{mn}`,
//! `G_{mn} = sum_p e^{i (m h_x u_p + n h_y v_p)} / (phi^(h_x u_p) phi^(h_y v_p))`.
//!
//! Step 1 (`spread`, per slot, f64): `G` as a sum of outer products of two
//! per-axis phasor rows per point (`e^{i m h u}` by repeated multiplication
//! from one `sincos`, `1 / phi^` by a Chebyshev series in `theta^2`), i.e.
//! the complex matrix product `X^T Y` of the points' rows, summed block of
//! points by block in register tiles of the grid; every grid value adds the
//! points in order, so the sums do not depend on the tiling.
//! Step 2 (`interpolate`, per bin, f32): the `w x w` window of `G` around
//! `(a_k / h_x, b_k / h_y)` for all slots at once (slots are the fastest
//! axis of the f32 grids), times the centring phasor, added to the memory.
//! Per scan this costs `~4 (2M_x + 1)(2M_y + 1)` multiply-adds per point and
//! `2 w^2` per bin and slot, against a `sincos` per bin and point (or run
//! of points) of the direct sums, so it pays off from a few tens of points
//! per slot (the mapper's threshold).
//!
//! Accuracy: the interpolation error is about `5e-8` of the slot's point
//! count (`sum_p |1| `) per bin for `w = 8`, `sigma = 2`; step 1 in f64
//! adds ~1e-15; step 2 rounds `G` to f32 and sums `w^2` f32 products, about
//! `2e-7` of the point count (tested against f64 sums in this module and in
//! `tests/vsa_ogm.rs`), the order of one f32 rounding of the memory.
//! Results depend on the slots' point lists only, not on the thread count.

use crate::simd::SimdPath;
use crate::vsa::fastmath::{sincos, sincos_with, Fused, MulAdd, Unfused};
use std::f64::consts::PI;

/// Kernel width `w` (grid nodes per axis in a bin's window).
pub(crate) const WIDTH: usize = 8;
/// `beta = 2.30 w` (FINUFFT's choice for oversampling 2).
const BETA: f64 = 2.30 * WIDTH as f64;
/// Oversampling of the frequency grid.
const SIGMA: f64 = 2.0;
/// Terms of the Chebyshev series of `1 / phi^` in `theta^2`.
const HAT_TERMS: usize = 14;
/// The series' range of `theta^2`: offsets lie in their sub-tile up to
/// rounding, `|theta| = |h u| <= pi / sigma`; 2 % margin.
const HAT_Z_MAX: f64 = (PI / SIGMA * 1.02) * (PI / SIGMA * 1.02);
/// Slots per register block of the interpolation (two accumulators of 16
/// f32 lanes each for real and imaginary parts).
const SLOT_BLOCK: usize = 16;
/// A tail of at most this many slots takes a half block: a scan's sub-tile
/// memories are often 8-12, and a whole block would leave up to half of
/// its lanes idle.
const SLOT_HALF: usize = SLOT_BLOCK / 2;

/// The interpolation's register blocks over `n` slots, `(first, lanes)`:
/// whole blocks, then a half block for a tail that fits one.
fn slot_blocks(n: usize) -> impl Iterator<Item = (usize, usize)> {
    let (whole, tail) = (n / SLOT_BLOCK, n % SLOT_BLOCK);
    let tail_lanes = if tail <= SLOT_HALF {
        SLOT_HALF
    } else {
        SLOT_BLOCK
    };
    (0..whole)
        .map(|b| (b * SLOT_BLOCK, SLOT_BLOCK))
        .chain((tail > 0).then_some((whole * SLOT_BLOCK, tail_lanes)))
}

/// Slots per node of the f32 grids: `n` rounded up to the end of its last
/// register block.
fn slot_stride(n: usize) -> usize {
    slot_blocks(n)
        .last()
        .map_or(0, |(first, lanes)| first + lanes)
}

/// `phi(t)`, the kernel on the grid's node spacing (0 outside `|t| < w/2`).
fn kernel(t: f64) -> f64 {
    let z = 2.0 * t / WIDTH as f64;
    if z.abs() >= 1.0 {
        0.0
    } else {
        (BETA * ((1.0 - z * z).sqrt() - 1.0)).exp()
    }
}

/// Gauss-Legendre nodes and weights on `[-1, 1]` (Newton on the Legendre
/// recurrence).
fn gauss_legendre(n: usize) -> (Vec<f64>, Vec<f64>) {
    let (mut x, mut w) = (vec![0.0; n], vec![0.0; n]);
    for i in 0..n {
        let mut z = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, z);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * z * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            dp = n as f64 * (z * p1 - p0) / (z * z - 1.0);
            let dz = p1 / dp;
            z -= dz;
            if dz.abs() < 1e-16 {
                break;
            }
        }
        x[i] = z;
        w[i] = 2.0 / ((1.0 - z * z) * dp * dp);
    }
    (x, w)
}

/// `phi^(theta) = int_{-w/2}^{w/2} phi(t) cos(theta t) dt`, with
/// `t = (w/2) sin u` (a smooth integrand in `u`), by Gauss-Legendre.
fn kernel_transform(theta: &[f64]) -> Vec<f64> {
    let (x, wq) = gauss_legendre(64);
    let half = WIDTH as f64 / 2.0;
    // u in [0, pi/2]; phi((w/2) sin u) = e^{beta (cos u - 1)}, dt = (w/2) cos u du.
    let nodes: Vec<(f64, f64)> = x
        .iter()
        .zip(&wq)
        .map(|(&xi, &wi)| {
            let u = (xi + 1.0) * PI / 4.0;
            let weight = wi * PI / 4.0 * 2.0 * half * (BETA * (u.cos() - 1.0)).exp() * u.cos();
            (half * u.sin(), weight)
        })
        .collect();
    theta
        .iter()
        .map(|&th| nodes.iter().map(|&(t, wt)| wt * (th * t).cos()).sum())
        .collect()
}

/// Chebyshev coefficients of `1 / phi^(theta)` in `z = theta^2` over
/// `[0, HAT_Z_MAX]` (interpolation at the Chebyshev points; `phi^` has no
/// zero near the range, so the series converges geometrically, to ~1e-15
/// at 14 terms, tested).
fn inverse_transform_series() -> [f64; HAT_TERMS] {
    let n = HAT_TERMS;
    let nodes: Vec<f64> = (0..n)
        .map(|i| (PI * (i as f64 + 0.5) / n as f64).cos())
        .collect();
    let thetas: Vec<f64> = nodes
        .iter()
        .map(|&x| ((x + 1.0) / 2.0 * HAT_Z_MAX).sqrt())
        .collect();
    let values = kernel_transform(&thetas);
    let mut coef = [0.0; HAT_TERMS];
    for (j, c) in coef.iter_mut().enumerate() {
        let sum: f64 = values
            .iter()
            .enumerate()
            .map(|(i, v)| (PI * j as f64 * (i as f64 + 0.5) / n as f64).cos() / v)
            .sum();
        *c = sum * if j == 0 { 1.0 } else { 2.0 } / n as f64;
    }
    coef
}

/// The frequency grid of one axis: a tile of extent `L` is cut into `n_sub`
/// sub-tiles of extent `L / n_sub` (so that the grid stays small for large
/// tiles, see the module docs), each with its own centre.
#[derive(Debug, Clone)]
pub(crate) struct AxisGrid {
    /// Node spacing `h` (rad per metre).
    step: f64,
    /// Sub-tile extent (m).
    sub_extent: f64,
    /// Sub-tiles per tile along this axis.
    n_sub: usize,
    /// `M`: nodes `-M..=M`.
    m_max: usize,
    /// Per bin, the index (`m + M`) of the window's first node.
    first: Vec<u32>,
    /// Per bin, the `WIDTH` kernel weights of its window.
    weights: Vec<f32>,
    /// Per sub-tile `i` and bin `k` (at `i K + k`), the centring phasor
    /// `e^{i a_k X_i}` (`X_i` the sub-tile's centre, tile-local), f32 real
    /// and imaginary parts.
    centre_re: Vec<f32>,
    centre_im: Vec<f32>,
    /// `1 / phi^(theta)` as a Chebyshev series in `z = theta^2` over
    /// `[0, z_max]` (see [`inverse_transform_series`]).
    inv_hat: [f64; HAT_TERMS],
}

impl AxisGrid {
    /// The grid for bins of rates `rates` (rad/m) over a tile extent of
    /// `extent_m`, in sub-tiles whose phase extent `S L / n_sub` is at most
    /// [`MAX_SUB_PHASE`] (`S` = the largest rate).
    fn new(rates: &[f64], extent_m: f64) -> Self {
        let s_max = rates.iter().fold(0.0f64, |m, r| m.max(r.abs()));
        let n_sub = ((s_max * extent_m / MAX_SUB_PHASE).ceil() as usize).max(1);
        let sub_extent = extent_m / n_sub as f64;
        let step = PI / (SIGMA * sub_extent / 2.0);
        let half = WIDTH as f64 / 2.0;
        // Windows start at floor(t - w/2) + 1 >= -floor(S/h + w/2) and end at
        // floor(t + w/2) <= floor(S/h + w/2), t = rate / h.
        let m_max = (s_max / step + half).floor() as usize;
        let mut first = Vec::with_capacity(rates.len());
        let mut weights = Vec::with_capacity(rates.len() * WIDTH);
        for &r in rates {
            let t = r / step;
            let m0 = (t - half).floor() as i64 + 1;
            first.push((m0 + m_max as i64) as u32);
            weights.extend((0..WIDTH).map(|j| kernel(t - (m0 + j as i64) as f64) as f32));
        }
        let (mut centre_re, mut centre_im) = (Vec::new(), Vec::new());
        for i in 0..n_sub {
            let x = (i as f64 + 0.5) * sub_extent;
            for &r in rates {
                let (s, c) = sincos(r * x);
                centre_re.push(c as f32);
                centre_im.push(s as f32);
            }
        }
        let inv_hat = inverse_transform_series();
        AxisGrid {
            step,
            sub_extent,
            n_sub,
            m_max,
            first,
            weights,
            centre_re,
            centre_im,
            inv_hat,
        }
    }

    /// Nodes per axis, `2 M + 1`.
    fn nodes(&self) -> usize {
        2 * self.m_max + 1
    }

    /// The sub-tile of tile-local coordinate `x` (m) and `x` relative to
    /// its centre.
    #[inline(always)]
    fn locate(&self, x: f64) -> (usize, f64) {
        // (Truncation: `as` maps the slightly negative quotients of
        // rounded offsets, like all negatives, to 0. One sub-tile, as on
        // the race car, needs no division: the index is 0 either way.)
        let i = if self.n_sub == 1 {
            0
        } else {
            ((x / self.sub_extent) as usize).min(self.n_sub - 1)
        };
        (i, x - (i as f64 + 0.5) * self.sub_extent)
    }

    /// `1 / phi^(theta)` from the Chebyshev series (Clenshaw).
    #[inline(always)]
    fn correction<A: MulAdd>(&self, theta: f64) -> f64 {
        // z in [0, z_max] mapped to [-1, 1].
        let x = A::mul_add(theta * theta, 2.0 / HAT_Z_MAX, -1.0);
        let (mut b1, mut b2) = (0.0, 0.0);
        for &c in self.inv_hat[1..].iter().rev() {
            let b0 = A::mul_add(2.0 * x, b1, c - b2);
            b2 = b1;
            b1 = b0;
        }
        A::mul_add(x, b1, self.inv_hat[0] - b2)
    }
}

/// Largest phase extent `S L_sub` (rad) of a sub-tile: larger tiles are cut
/// so that a point's grid row stays at most `2 (MAX_SUB_PHASE / (2 pi)) +
/// w + 3` nodes long per axis.
const MAX_SUB_PHASE: f64 = 4.0 * PI;

/// The plan-level tables of the non-uniform FFT (read-only, shared).
#[derive(Debug, Clone)]
pub(crate) struct NufftTables {
    x: AxisGrid,
    y: AxisGrid,
    /// Per chunk of `chunk` bins, its bins ordered by window (so that
    /// consecutive bins read overlapping grid nodes).
    order: Vec<u32>,
    chunk: usize,
    bins: usize,
}

impl NufftTables {
    /// Tables for bins of rates `rate_x`, `rate_y` (rad/m) over tiles of
    /// `extent_x_m x extent_y_m`; bins are visited in chunks of `chunk`.
    pub fn new(
        rate_x: &[f64],
        rate_y: &[f64],
        extent_x_m: f64,
        extent_y_m: f64,
        chunk: usize,
    ) -> Self {
        let x = AxisGrid::new(rate_x, extent_x_m);
        let y = AxisGrid::new(rate_y, extent_y_m);
        let bins = rate_x.len();
        let mut order: Vec<u32> = (0..bins as u32).collect();
        for part in order.chunks_mut(chunk.max(1)) {
            part.sort_by_key(|&b| (x.first[b as usize], y.first[b as usize], b));
        }
        NufftTables {
            x,
            y,
            order,
            chunk,
            bins,
        }
    }

    /// Grid nodes `(2 M_x + 1)(2 M_y + 1)` of one sub-tile.
    pub fn nodes(&self) -> usize {
        self.x.nodes() * self.y.nodes()
    }

    /// Sub-tiles per tile, `(n_x, n_y)`.
    pub fn sub_tiles(&self) -> (usize, usize) {
        (self.x.n_sub, self.y.n_sub)
    }

    /// The sub-tile `(i, j)` of a tile-local point and its offsets from
    /// that sub-tile's centre (m).
    #[inline]
    pub fn locate(&self, x: f64, y: f64) -> (SubTile, [f64; 2]) {
        let (i, u) = self.x.locate(x);
        let (j, v) = self.y.locate(y);
        ((i, j), [u, v])
    }

    /// f32 multiply-add equivalents of [`spread`] per point (f64 counts
    /// twice) and of [`interpolate`] per bin and sub-tile memory, for the
    /// mapper's choice between this and the direct sums.
    pub fn costs(&self) -> (usize, usize) {
        (
            8 * (self.x.m_max + 1) * self.y.nodes(),
            2 * WIDTH * WIDTH + 12,
        )
    }

    /// The chunk length the bin order was sorted in.
    pub fn chunk(&self) -> usize {
        self.chunk
    }
}

/// Points per pass of [`spread`] over the grid: their rows are made first,
/// then every register tile of the grid sums all of them, so that the grid
/// is loaded and stored once per block and the tiles' accumulators stay in
/// registers (the sum over points is a complex matrix product).
const POINT_BLOCK: usize = 32;
/// Points per [`half_rows`] call (lanes of its recurrences).
const ROW_LANES: usize = 4;
/// f64 lanes per grid vector of a register tile.
const TILE_LANES: usize = 4;

/// Scratch rows of [`spread`] for a block of points: the x half rows
/// (value `m` of point `p` at `[m * POINT_BLOCK + p]`), the y half rows of
/// [`ROW_LANES`] points, and the full y rows (`2 M_y + 1`, padded to a
/// multiple of 4, point-major).
pub(crate) struct SpreadScratch {
    xr: Vec<f64>,
    xi: Vec<f64>,
    hr: Vec<f64>,
    hi: Vec<f64>,
    yr: Vec<f64>,
    yi: Vec<f64>,
}

impl SpreadScratch {
    pub fn new(t: &NufftTables) -> Self {
        let (nx, nh, ny) = (t.x.m_max + 1, t.y.m_max + 1, t.row_len());
        SpreadScratch {
            xr: vec![0.0; POINT_BLOCK * nx],
            xi: vec![0.0; POINT_BLOCK * nx],
            hr: vec![0.0; ROW_LANES * nh],
            hi: vec![0.0; ROW_LANES * nh],
            yr: vec![0.0; POINT_BLOCK * ny],
            yi: vec![0.0; POINT_BLOCK * ny],
        }
    }
}

/// The rows `e^{i m h u} / phi^(h u)`, `m = 0..=M`, of [`ROW_LANES`] points
/// `us` (offsets from their sub-tile centres, m; `live` of them, the rest
/// get zero rows): value `m` of point `p` at `[m * stride + p]`. Two chains
/// of steps `e^{2 i h u}` (even and odd `m`) per point.
#[inline(always)]
fn half_rows<A: MulAdd>(
    axis: &AxisGrid,
    us: &[f64; ROW_LANES],
    live: usize,
    re: &mut [f64],
    im: &mut [f64],
    stride: usize,
) {
    const P: usize = ROW_LANES;
    let mut scale = [0.0f64; P];
    let (mut s1, mut c1) = ([0.0f64; P], [0.0f64; P]);
    for p in 0..P {
        let theta = axis.step * us[p];
        let on = if p < live { 1.0 } else { 0.0 };
        scale[p] = on * axis.correction::<A>(theta);
        (s1[p], c1[p]) = sincos_with::<A>(theta);
    }
    let (mut er, mut ei, mut or, mut oi) = ([0.0; P], [0.0; P], [0.0; P], [0.0; P]);
    let (mut c2, mut s2) = ([0.0; P], [0.0; P]);
    for p in 0..P {
        c2[p] = c1[p] * c1[p] - s1[p] * s1[p];
        s2[p] = 2.0 * s1[p] * c1[p];
        er[p] = scale[p];
        or[p] = scale[p] * c1[p];
        oi[p] = scale[p] * s1[p];
    }
    let n = axis.m_max + 1;
    let mut m = 0;
    while m < n {
        re[m * stride..m * stride + P].copy_from_slice(&er);
        im[m * stride..m * stride + P].copy_from_slice(&ei);
        if m + 1 < n {
            re[(m + 1) * stride..(m + 1) * stride + P].copy_from_slice(&or);
            im[(m + 1) * stride..(m + 1) * stride + P].copy_from_slice(&oi);
        }
        for p in 0..P {
            let r = er[p] * c2[p] - ei[p] * s2[p];
            ei[p] = er[p] * s2[p] + ei[p] * c2[p];
            er[p] = r;
            let r = or[p] * c2[p] - oi[p] * s2[p];
            oi[p] = or[p] * s2[p] + oi[p] * c2[p];
            or[p] = r;
        }
        m += 2;
    }
}

/// The rows of one block of points, as [`spread_tile`] reads them.
struct BlockRows<'a> {
    xr: &'a [f64],
    xi: &'a [f64],
    yr: &'a [f64],
    yi: &'a [f64],
    /// Points of the block, rounded up to [`ROW_LANES`] (the extra lanes
    /// have zero rows).
    lanes: usize,
    /// Length of a grid row and of a y row.
    ny: usize,
}

/// Adds the block's points to the register tile of grid rows `m..m + R`
/// and columns `o..o + C TILE_LANES`: `G_mn += x_m(p) y_n(p)` for every
/// point `p` in order, each value by the same two multiply-adds per point
/// (so the sum is the same, bit for bit, whatever the tiling).
#[inline(always)]
fn spread_tile<A: MulAdd, const R: usize, const C: usize>(
    rows: &BlockRows,
    m: usize,
    o: usize,
    g_re: &mut [f64],
    g_im: &mut [f64],
) {
    const L: usize = TILE_LANES;
    let ny = rows.ny;
    let (mut r, mut i) = ([[[0.0f64; L]; C]; R], [[[0.0f64; L]; C]; R]);
    for a in 0..R {
        for c in 0..C {
            let at = (m + a) * ny + o + c * L;
            r[a][c].copy_from_slice(&g_re[at..at + L]);
            i[a][c].copy_from_slice(&g_im[at..at + L]);
        }
    }
    for p in 0..rows.lanes {
        let yr = &rows.yr[p * ny + o..][..C * L];
        let yi = &rows.yi[p * ny + o..][..C * L];
        for a in 0..R {
            let at = (m + a) * POINT_BLOCK + p;
            let (ar, ai) = (rows.xr[at], rows.xi[at]);
            for c in 0..C {
                for l in 0..L {
                    let (vr, vi) = (yr[c * L + l], yi[c * L + l]);
                    r[a][c][l] = A::mul_add(ar, vr, A::mul_add(-ai, vi, r[a][c][l]));
                    i[a][c][l] = A::mul_add(ar, vi, A::mul_add(ai, vr, i[a][c][l]));
                }
            }
        }
    }
    for a in 0..R {
        for c in 0..C {
            let at = (m + a) * ny + o + c * L;
            g_re[at..at + L].copy_from_slice(&r[a][c]);
            g_im[at..at + L].copy_from_slice(&i[a][c]);
        }
    }
}

/// [`spread_tile`] over the grid rows `m..m + R`, all columns.
#[inline(always)]
fn spread_rows<A: MulAdd, const R: usize>(
    rows: &BlockRows,
    m: usize,
    g_re: &mut [f64],
    g_im: &mut [f64],
) {
    let mut o = 0;
    while o + 2 * TILE_LANES <= rows.ny {
        spread_tile::<A, R, 2>(rows, m, o, g_re, g_im);
        o += 2 * TILE_LANES;
    }
    if o < rows.ny {
        // Rows are padded to a multiple of TILE_LANES: one vector is left.
        spread_tile::<A, R, 1>(rows, m, o, g_re, g_im);
    }
}

#[inline(always)]
fn spread_body<A: MulAdd>(
    t: &NufftTables,
    points: &[[f64; 2]],
    scratch: &mut SpreadScratch,
    g_re: &mut [f64],
    g_im: &mut [f64],
) {
    let (mx, my, ny) = (t.x.m_max, t.y.m_max, t.row_len());
    let SpreadScratch {
        xr,
        xi,
        hr,
        hi,
        yr,
        yi,
    } = scratch;
    for block in points.chunks(POINT_BLOCK) {
        for (q, part) in block.chunks(ROW_LANES).enumerate() {
            let p0 = q * ROW_LANES;
            let (mut ux, mut uy) = ([0.0; ROW_LANES], [0.0; ROW_LANES]);
            for (p, point) in part.iter().enumerate() {
                ux[p] = point[0];
                uy[p] = point[1];
            }
            half_rows::<A>(
                &t.x,
                &ux,
                part.len(),
                &mut xr[p0..],
                &mut xi[p0..],
                POINT_BLOCK,
            );
            half_rows::<A>(&t.y, &uy, part.len(), hr, hi, ROW_LANES);
            // The y rows for n = -M..=M, point-major (n >= 0 directly, n < 0
            // conjugated; the padding stays zero).
            for n in 0..=my {
                for p in 0..ROW_LANES {
                    let (r, i) = (hr[n * ROW_LANES + p], hi[n * ROW_LANES + p]);
                    let row = (p0 + p) * ny;
                    yr[row + my + n] = r;
                    yi[row + my + n] = i;
                    yr[row + my - n] = r;
                    yi[row + my - n] = -i;
                }
            }
        }
        let rows = BlockRows {
            xr,
            xi,
            yr,
            yi,
            lanes: block.len().next_multiple_of(ROW_LANES),
            ny,
        };
        // Rows m = 0..=M (the rest follow by symmetry, see `SlotGrids`), two
        // at a time.
        let mut m = 0;
        while m < mx {
            spread_rows::<A, 2>(&rows, m, g_re, g_im);
            m += 2;
        }
        if m == mx {
            spread_rows::<A, 1>(&rows, m, g_re, g_im);
        }
    }
}

simd_dispatch! {
    /// Step 1: adds the rows `m = 0..=M_x` of `G_{mn}` (`m`-major, rows of
    /// `2 M_y + 1`, see the module docs) of `points` (offsets from their
    /// sub-tile's centre, m) to `g_re`, `g_im`.
    pub(crate) fn spread / spread_on / spread_body(
        t: &NufftTables,
        points: &[[f64; 2]],
        scratch: &mut SpreadScratch,
        g_re: &mut [f64],
        g_im: &mut [f64],
    )
}

impl NufftTables {
    /// Values of the half grid [`spread`] fills: rows `m = 0..=M_x` of
    /// [`Self::row_len`].
    pub fn half_nodes(&self) -> usize {
        (self.x.m_max + 1) * self.row_len()
    }

    /// Length of a grid row in [`spread`]'s half grid: `2 M_y + 1` rounded
    /// up to a multiple of 4 (f64 lanes; the padding stays zero).
    fn row_len(&self) -> usize {
        self.y.nodes().next_multiple_of(4)
    }
}

/// A sub-tile `(i, j)` of a tile (see [`NufftTables::locate`]).
pub(crate) type SubTile = (usize, usize);

/// The points of one memory slot in one sub-tile (offsets from the
/// sub-tile's centre, m), as [`spread`] takes them.
pub(crate) struct PointGroup {
    pub slot: u32,
    pub sub: SubTile,
    pub points: Vec<[f64; 2]>,
}

/// A sub-tile memory of an update: its grid (the half rows [`spread`]
/// filled), the memory slot it adds to and its sub-tile.
pub(crate) struct SubGrid {
    pub re: Vec<f64>,
    pub im: Vec<f64>,
    pub slot: u32,
    pub sub: SubTile,
}

/// The f32 grids of all sub-tile memories of an update, slot-minor: node
/// `i`, memory `s` at `i * stride + s` (`stride` = memories rounded up to
/// [`SLOT_BLOCK`]), with the rows `m < 0` filled by the symmetry
/// `G_{-m,-n} = conj(G_{mn})` (the points' weights are real).
pub(crate) struct SlotGrids {
    re: Vec<f32>,
    im: Vec<f32>,
    stride: usize,
    slot: Vec<u32>,
    sub: Vec<SubTile>,
}

impl SlotGrids {
    pub fn new(t: &NufftTables, grids: &[SubGrid]) -> Self {
        let n = grids.len();
        let stride = slot_stride(n);
        let (mx, ny, my, row) = (t.x.m_max, t.y.nodes(), t.y.m_max, t.row_len());
        let nodes = t.nodes();
        let (mut re, mut im) = (vec![0.0f32; nodes * stride], vec![0.0f32; nodes * stride]);
        for (s, g) in grids.iter().enumerate() {
            for m in 0..=mx {
                for j in 0..ny {
                    let (r, i) = (g.re[m * row + j] as f32, g.im[m * row + j] as f32);
                    let at = ((mx + m) * ny + j) * stride + s;
                    re[at] = r;
                    im[at] = i;
                    if m > 0 {
                        let mirror = ((mx - m) * ny + (2 * my - j)) * stride + s;
                        re[mirror] = r;
                        im[mirror] = -i;
                    }
                }
            }
        }
        SlotGrids {
            re,
            im,
            stride,
            slot: grids.iter().map(|g| g.slot).collect(),
            sub: grids.iter().map(|g| g.sub).collect(),
        }
    }
}

/// The window sums of the `L` slots from `block` (the first `live` of them
/// kept) for the bins `c0..c1`, into `res[(block + s) * (c1 - c0) + k - c0]`.
/// Every lane runs the same multiply-adds whatever `L` is, so the sums do
/// not depend on the blocking.
#[inline(always)]
fn window_sums<A: MulAdd, const L: usize>(
    t: &NufftTables,
    grids: &SlotGrids,
    c0: usize,
    c1: usize,
    block: usize,
    live: usize,
    (res_re, res_im): (&mut [f32], &mut [f32]),
) {
    let ny = t.y.nodes();
    let stride = grids.stride;
    let len = c1 - c0;
    for &k in &t.order[c0..c1] {
        let k = k as usize;
        let (i0, j0) = (t.x.first[k] as usize, t.y.first[k] as usize);
        let wx = &t.x.weights[k * WIDTH..(k + 1) * WIDTH];
        let wy = &t.y.weights[k * WIDTH..(k + 1) * WIDTH];
        // Two accumulator sets (even and odd window rows) for more
        // independent multiply-add chains.
        let (mut er, mut ei) = ([0.0f32; L], [0.0f32; L]);
        let (mut or, mut oi) = ([0.0f32; L], [0.0f32; L]);
        for i in (0..WIDTH).step_by(2) {
            let (we, wo) = (wx[i], wx[i + 1]);
            let row_e = ((i0 + i) * ny + j0) * stride + block;
            let row_o = row_e + ny * stride;
            for (j, &wyj) in wy.iter().enumerate() {
                let (ge, go) = (row_e + j * stride, row_o + j * stride);
                let (gre, gie) = (&grids.re[ge..ge + L], &grids.im[ge..ge + L]);
                let (gro, gio) = (&grids.re[go..go + L], &grids.im[go..go + L]);
                let (w_e, w_o) = (we * wyj, wo * wyj);
                for s in 0..L {
                    er[s] = A::mul_add32(w_e, gre[s], er[s]);
                    ei[s] = A::mul_add32(w_e, gie[s], ei[s]);
                    or[s] = A::mul_add32(w_o, gro[s], or[s]);
                    oi[s] = A::mul_add32(w_o, gio[s], oi[s]);
                }
            }
        }
        let local = k - c0;
        for s in 0..live {
            res_re[(block + s) * len + local] = er[s] + or[s];
            res_im[(block + s) * len + local] = ei[s] + oi[s];
        }
    }
}

#[inline(always)]
fn interpolate_body<A: MulAdd>(
    t: &NufftTables,
    grids: &SlotGrids,
    c0: usize,
    c1: usize,
    out: &mut [&mut [f32]],
) {
    let n = grids.slot.len();
    let len = c1 - c0;
    // The window sums per sub-tile memory and bin (`[g * len + k - c0]`).
    let (mut res_re, mut res_im) = (vec![0.0f32; n * len], vec![0.0f32; n * len]);
    for (block, lanes) in slot_blocks(n) {
        let live = lanes.min(n - block);
        let sums = (&mut res_re[..], &mut res_im[..]);
        if lanes == SLOT_BLOCK {
            window_sums::<A, SLOT_BLOCK>(t, grids, c0, c1, block, live, sums);
        } else {
            window_sums::<A, SLOT_HALF>(t, grids, c0, c1, block, live, sums);
        }
    }
    // Times the centring phasors, into the memories, sub-tile memory by
    // sub-tile memory.
    for g in 0..n {
        let (sx, sy) = grids.sub[g];
        let slot = grids.slot[g] as usize;
        let (x0, y0) = (sx * t.bins + c0, sy * t.bins + c0);
        let (xr, xi) = (&t.x.centre_re[x0..x0 + len], &t.x.centre_im[x0..x0 + len]);
        let (yr, yi) = (&t.y.centre_re[y0..y0 + len], &t.y.centre_im[y0..y0 + len]);
        let (ar, ai) = (
            &res_re[g * len..(g + 1) * len],
            &res_im[g * len..(g + 1) * len],
        );
        let (out_re, rest) = out[2 * slot..].split_first_mut().expect("slot in range");
        let (out_re, out_im) = (&mut out_re[..len], &mut rest[0][..len]);
        for b in 0..len {
            let cr = A::mul_add32(xr[b], yr[b], -(xi[b] * yi[b]));
            let ci = A::mul_add32(xr[b], yi[b], xi[b] * yr[b]);
            out_re[b] += A::mul_add32(cr, ar[b], -(ci * ai[b]));
            out_im[b] += A::mul_add32(cr, ai[b], ci * ar[b]);
        }
    }
}

simd_dispatch! {
    /// Step 2: adds the interpolated sums of every sub-tile memory of
    /// `grids`, times its centring phasor, to the memory slices `out[2 s]`,
    /// `out[2 s + 1]` (real, imaginary) of its slot `s`, for the bins
    /// `c0..c1` (one chunk of the tables' chunking), sub-tile memories in
    /// order.
    pub(crate) fn interpolate / interpolate_on / interpolate_body(
        t: &NufftTables,
        grids: &SlotGrids,
        c0: usize,
        c1: usize,
        out: &mut [&mut [f32]],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn kernel_transform_matches_a_fine_trapezoid_rule() {
        let n = 200_000;
        let h = WIDTH as f64 / n as f64;
        for theta in [0.0, 0.7, 1.5] {
            let trap: f64 = (0..=n)
                .map(|i| {
                    let t = -(WIDTH as f64) / 2.0 + i as f64 * h;
                    let w = if i == 0 || i == n { 0.5 } else { 1.0 };
                    w * kernel(t) * (theta * t).cos() * h
                })
                .sum();
            let gl = kernel_transform(&[theta])[0];
            assert!((gl - trap).abs() < 1e-9, "theta {theta}: {gl} vs {trap}");
        }
    }

    #[test]
    fn inverse_transform_series_matches_quadrature() {
        let axis = AxisGrid::new(&[1.0, -2.0], 3.0);
        let thetas: Vec<f64> = (0..=200)
            .map(|i| i as f64 / 200.0 * HAT_Z_MAX.sqrt())
            .collect();
        for (th, v) in thetas.iter().zip(kernel_transform(&thetas)) {
            let c = axis.correction::<crate::vsa::fastmath::Unfused>(*th);
            assert!((c * v - 1.0).abs() < 1e-12, "theta {th}: {}", c * v - 1.0);
        }
    }

    /// `k` random rate pairs within +-pi (a length scale of 1 m).
    fn random_rates(rng: &mut Rng, k: usize) -> (Vec<f64>, Vec<f64>) {
        let mut rate = || (rng.uniform() * 2.0 - 1.0) * PI;
        let a: Vec<f64> = (0..k).map(|_| rate()).collect();
        let b: Vec<f64> = (0..k).map(|_| rate()).collect();
        (a, b)
    }

    #[test]
    fn sums_match_direct_f64_sums_on_every_path() {
        // Random rates within +-pi (l = 1 m), tiles of 3 x 4 m (one sub-tile)
        // and 13 x 9 m (4 x 3 sub-tiles), two slots of random points (one
        // with a point on each tile corner).
        let mut rng = Rng::new(5);
        let k = 700;
        let (a, b) = random_rates(&mut rng, k);
        for (lx, ly) in [(3.0, 4.0), (13.0, 9.0)] {
            check_tile(&a, &b, lx, ly, &mut rng);
        }
    }

    /// The grid of plain per-point sums: each point's rows alone (one live
    /// lane), added value by value with the same two multiply-adds.
    fn plain_spread<A: MulAdd>(t: &NufftTables, points: &[[f64; 2]]) -> (Vec<f64>, Vec<f64>) {
        let (mx, my, ny) = (t.x.m_max, t.y.m_max, t.row_len());
        let (mut g_re, mut g_im) = (vec![0.0; t.half_nodes()], vec![0.0; t.half_nodes()]);
        let (mut xr, mut xi) = (vec![0.0; mx + 1], vec![0.0; mx + 1]);
        let (mut hr, mut hi) = (vec![0.0; my + 1], vec![0.0; my + 1]);
        for point in points {
            let one = |axis: &AxisGrid, u: f64, re: &mut [f64], im: &mut [f64]| {
                let n = re.len();
                let (mut lr, mut li) = (vec![0.0; n * ROW_LANES], vec![0.0; n * ROW_LANES]);
                let mut us = [0.0; ROW_LANES];
                us[0] = u;
                half_rows::<A>(axis, &us, 1, &mut lr, &mut li, ROW_LANES);
                for m in 0..n {
                    (re[m], im[m]) = (lr[m * ROW_LANES], li[m * ROW_LANES]);
                }
            };
            one(&t.x, point[0], &mut xr, &mut xi);
            one(&t.y, point[1], &mut hr, &mut hi);
            for m in 0..=mx {
                for j in 0..2 * my + 1 {
                    let (n, sign) = if j >= my {
                        (j - my, 1.0)
                    } else {
                        (my - j, -1.0)
                    };
                    let (vr, vi) = (hr[n], sign * hi[n]);
                    let (r, i) = (&mut g_re[m * ny + j], &mut g_im[m * ny + j]);
                    *r = A::mul_add(xr[m], vr, A::mul_add(-xi[m], vi, *r));
                    *i = A::mul_add(xr[m], vi, A::mul_add(xi[m], vr, *i));
                }
            }
        }
        (g_re, g_im)
    }

    #[test]
    fn spread_equals_plain_per_point_sums_bit_for_bit_on_every_path() {
        // Point counts around the row lanes (4) and the block (32), on one
        // sub-tile and on tiles cut in several (other row lengths).
        let mut rng = Rng::new(9);
        let k = 64;
        let (a, b) = random_rates(&mut rng, k);
        for (lx, ly, rate) in [(3.0, 4.0, 1.0), (13.0, 9.0, 1.0), (5.0, 7.0, 0.37)] {
            let (a, b): (Vec<f64>, Vec<f64>) = (
                a.iter().map(|r| r * rate).collect(),
                b.iter().map(|r| r * rate).collect(),
            );
            let t = NufftTables::new(&a, &b, lx, ly, 32);
            for n in [1usize, 3, 4, 5, 31, 32, 33, 70] {
                let points: Vec<[f64; 2]> = (0..n)
                    .map(|_| {
                        let (_, uv) = t.locate(rng.uniform() * lx, rng.uniform() * ly);
                        uv
                    })
                    .collect();
                for path in SimdPath::available() {
                    let mut scratch = SpreadScratch::new(&t);
                    // Two calls into one grid: a grid already holding sums.
                    let (mut re, mut im) = (vec![0.0; t.half_nodes()], vec![0.0; t.half_nodes()]);
                    let (first, second) = points.split_at(n / 2);
                    spread_on(path, &t, first, &mut scratch, &mut re, &mut im);
                    spread_on(path, &t, second, &mut scratch, &mut re, &mut im);
                    let (want_re, want_im) = match path {
                        SimdPath::Portable => plain_spread::<Unfused>(&t, &points),
                        _ => plain_spread::<Fused>(&t, &points),
                    };
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(
                        bits(&re),
                        bits(&want_re),
                        "{path:?}, {lx} x {ly}, {n} points"
                    );
                    assert_eq!(
                        bits(&im),
                        bits(&want_im),
                        "{path:?}, {lx} x {ly}, {n} points"
                    );
                    assert!(re.iter().any(|&v| v != 0.0));
                }
            }
        }
    }

    #[test]
    fn slot_blocks_cover_every_slot_once() {
        for n in 0..80 {
            let mut next = 0;
            let blocks: Vec<(usize, usize)> = slot_blocks(n).collect();
            for (b, &(first, lanes)) in blocks.iter().enumerate() {
                assert_eq!(first, next, "{n}: blocks {blocks:?}");
                let last = b + 1 == blocks.len();
                assert!(lanes == SLOT_BLOCK || (lanes == SLOT_HALF && last), "{n}");
                next += lanes;
            }
            // Every slot is in a block, no block is wholly idle, and a tail
            // of at most a half block's slots takes a half block.
            let last_lanes = blocks.last().map_or(0, |b| b.1);
            assert!(
                next >= n && (n == 0 || next - n < last_lanes),
                "{n}: {blocks:?}"
            );
            let tail = n % SLOT_BLOCK;
            assert_eq!(
                last_lanes == SLOT_HALF,
                tail > 0 && tail <= SLOT_HALF,
                "{n}"
            );
            assert_eq!(slot_stride(n), next);
        }
    }

    #[test]
    fn window_sums_do_not_depend_on_the_slot_blocking() {
        // n slots at once (whole blocks and a half or whole tail) against
        // each slot alone (one half block): the same bits on every path.
        let mut rng = Rng::new(11);
        let k = 300;
        let (a, b) = random_rates(&mut rng, k);
        let t = NufftTables::new(&a, &b, 3.0, 4.0, 128);
        let h = t.half_nodes();
        for n in [1usize, 5, 8, 9, 13, 16, 21, 27] {
            let subs: Vec<SubGrid> = (0..n)
                .map(|g| SubGrid {
                    re: (0..h).map(|_| rng.uniform() - 0.5).collect(),
                    im: (0..h).map(|_| rng.uniform() - 0.5).collect(),
                    slot: g as u32,
                    sub: (0, 0),
                })
                .collect();
            for path in SimdPath::available() {
                let run = |grids: &SlotGrids, slots: usize| {
                    let mut mem = vec![vec![0.25f32; k]; 2 * slots];
                    for c0 in (0..k).step_by(t.chunk()) {
                        let c1 = (c0 + t.chunk()).min(k);
                        let mut out: Vec<&mut [f32]> =
                            mem.iter_mut().map(|v| &mut v[c0..c1]).collect();
                        interpolate_on(path, &t, grids, c0, c1, &mut out);
                    }
                    mem
                };
                let together = run(&SlotGrids::new(&t, &subs), n);
                for (g, sub) in subs.iter().enumerate() {
                    let alone = SubGrid {
                        re: sub.re.clone(),
                        im: sub.im.clone(),
                        slot: 0,
                        sub: (0, 0),
                    };
                    let mem = run(&SlotGrids::new(&t, &[alone]), 1);
                    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
                    assert_eq!(
                        bits(&together[2 * g]),
                        bits(&mem[0]),
                        "{path:?} n {n} slot {g}"
                    );
                    assert_eq!(
                        bits(&together[2 * g + 1]),
                        bits(&mem[1]),
                        "{path:?} n {n} slot {g}"
                    );
                }
            }
        }
    }

    fn check_tile(a: &[f64], b: &[f64], lx: f64, ly: f64, rng: &mut Rng) {
        let k = a.len();
        let chunk = 256;
        let t = NufftTables::new(a, b, lx, ly, chunk);
        println!(
            "{lx} x {ly} m: sub-tiles {:?}, nodes {}",
            t.sub_tiles(),
            t.nodes()
        );
        let mut slots: Vec<Vec<[f64; 2]>> = vec![Vec::new(); 2];
        for (s, n) in [(0usize, 400usize), (1, 37)] {
            for _ in 0..n {
                slots[s].push([rng.uniform() * lx, rng.uniform() * ly]);
            }
        }
        slots[1].extend([[0.0, 0.0], [lx, ly], [0.0, ly], [lx, 0.0]]);
        for path in SimdPath::available() {
            let mut scratch = SpreadScratch::new(&t);
            let mut subs: Vec<SubGrid> = Vec::new();
            for (s, pts) in slots.iter().enumerate() {
                // Group by sub-tile, in order of first appearance.
                let mut by_sub: Vec<PointGroup> = Vec::new();
                for p in pts {
                    let (sub, uv) = t.locate(p[0], p[1]);
                    match by_sub.iter_mut().find(|e| e.sub == sub) {
                        Some(e) => e.points.push(uv),
                        None => by_sub.push(PointGroup {
                            slot: s as u32,
                            sub,
                            points: vec![uv],
                        }),
                    }
                }
                for PointGroup {
                    sub, points: uv, ..
                } in by_sub
                {
                    let (mut re, mut im) = (vec![0.0; t.half_nodes()], vec![0.0; t.half_nodes()]);
                    spread_on(path, &t, &uv, &mut scratch, &mut re, &mut im);
                    subs.push(SubGrid {
                        re,
                        im,
                        slot: s as u32,
                        sub,
                    });
                }
            }
            let grids = SlotGrids::new(&t, &subs);
            let mut mem = vec![vec![0.5f32; k]; 4];
            for c0 in (0..k).step_by(chunk) {
                let c1 = (c0 + chunk).min(k);
                let mut out: Vec<&mut [f32]> = mem.iter_mut().map(|v| &mut v[c0..c1]).collect();
                interpolate_on(path, &t, &grids, c0, c1, &mut out);
            }
            let mut worst: f64 = 0.0;
            for (s, pts) in slots.iter().enumerate() {
                for bin in 0..k {
                    let (mut re, mut im) = (0.0, 0.0);
                    for p in pts {
                        let (sn, cs) = (a[bin] * p[0] + b[bin] * p[1]).sin_cos();
                        re += cs;
                        im += sn;
                    }
                    let n = pts.len() as f64;
                    let err = (mem[2 * s][bin] as f64 - 0.5 - re)
                        .abs()
                        .max((mem[2 * s + 1][bin] as f64 - 0.5 - im).abs())
                        / n;
                    worst = worst.max(err);
                }
            }
            println!("{path:?}: worst error {worst:.2e} of the point count");
            assert!(worst < 5e-7, "{path:?}: {worst}");
        }
    }
}
