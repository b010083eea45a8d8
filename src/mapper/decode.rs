//! The VSA-OGM grid decoder: per-class heatmaps -> occupancy probability.
//!
//! Shared by the exact and the spiking mapper (the latter runs it on its
//! spike-rate heatmaps). For each class `c` with heatmap `h_c`:
//!
//! 1. global-max normalisation `g = h_c / max(h_c)` (all zeros if
//!    `max <= 0` or not finite),
//! 2. squaring and clamping, `g <- clamp(g^2, 0, 1)` (squaring folds the
//!    negative sinc side lobes into positive values, as the reference does),
//! 3. quantisation to 256 grey levels, `v = floor(255 g)`,
//! 4. local Shannon entropy in bits over a disk of radius `r_c` cells,
//!    `H_c = -sum_b p_b log2 p_b`, `p_b = n_b / |disk|`, where `n_b` counts
//!    disk pixels inside the grid at level `b` and `|disk|` is the number of
//!    offsets with `dx^2 + dy^2 <= r^2` (cells outside the grid count for no
//!    level: zero padding, as in the reference);
//!
//! then `P_occ = sigmoid(H_occ - H_emp)` (the two-class softmax of the
//! entropies; the signed map of the reference is `2 P_occ - 1`).
//!
//! The reference clamps `p_b >= 1e-10` before the logarithm, which adds the
//! same ~1e-6 bits to both classes; it is omitted here.

use ndarray::{Array2, ArrayView2};

/// Largest supported entropy-disk radius (cells).
pub const MAX_ENTROPY_RADIUS: usize = 64;

/// Grey levels of the quantised heatmap (`floor(255 g)`, `g` in [0, 1]).
pub fn quantise(heatmap: ArrayView2<f64>) -> Array2<u8> {
    let max = heatmap.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !(max.is_finite() && max > 0.0) {
        return Array2::zeros(heatmap.raw_dim());
    }
    heatmap.mapv(|h| {
        let g = h / max;
        let g2 = (g * g).clamp(0.0, 1.0);
        // 255 g2 lies in [0, 255] (NaN cannot occur: finite max > 0, finite
        // h), so the truncating cast is the floor (and cheaper than a libm call).
        (255.0 * g2) as u8
    })
}

/// Offsets `(dx, dy)` of the disk `dx^2 + dy^2 <= r^2`.
fn disk(radius: usize) -> Vec<(isize, isize)> {
    let r = radius as isize;
    let mut out = Vec::new();
    for dx in -r..=r {
        for dy in -r..=r {
            if dx * dx + dy * dy <= r * r {
                out.push((dx, dy));
            }
        }
    }
    out
}

/// Local Shannon entropy (bits) of grey levels over a disk of `radius`
/// cells, with zero padding at the border (see module docs).
///
/// With `N = |disk|`, `n` the disk pixels inside the grid and `n_b` of them
/// at level `b`, `H = (n log2 N - sum_b n_b log2 n_b) / N`. The usual
/// radii 0, 1 and 2 (disks of 1, 5 and 13 pixels) evaluate
/// `sum_b n_b log2 n_b` as `sum_i log2 c_i`, `c_i` = number of disk pixels
/// with the level of pixel `i` (every pixel of a level-`b` group adds
/// `log2 n_b`): a few byte compares per pixel instead of a 256-bin
/// histogram and a sort. Larger disks use the histogram.
///
/// # Panics
/// If `radius > MAX_ENTROPY_RADIUS` (callers validate it).
pub fn local_entropy(levels: ArrayView2<u8>, radius: usize) -> Array2<f64> {
    assert!(radius <= MAX_ENTROPY_RADIUS, "entropy radius too large");
    let offsets = disk(radius);
    match offsets.len() {
        1 => local_entropy_pairwise::<1>(levels, &offsets),
        5 => local_entropy_pairwise::<5>(levels, &offsets),
        13 => local_entropy_pairwise::<13>(levels, &offsets),
        _ => local_entropy_histogram(levels, &offsets),
    }
}

/// The pixels of the disk around `(ix, iy)` that lie inside the grid, in
/// offset order, written to `out`; returns how many.
#[inline]
fn gather_disk(
    levels: &ArrayView2<u8>,
    offsets: &[(isize, isize)],
    ix: usize,
    iy: usize,
    out: &mut [u8],
) -> usize {
    let (nx, ny) = levels.dim();
    let mut n = 0;
    for &(dx, dy) in offsets {
        let (x, y) = (ix as isize + dx, iy as isize + dy);
        if x < 0 || y < 0 || x >= nx as isize || y >= ny as isize {
            continue;
        }
        out[n] = levels[[x as usize, y as usize]];
        n += 1;
    }
    n
}

/// Interior cells handled together by the pairwise path.
const INTERIOR_BLOCK: usize = 32;

/// `sum_i log2 c_i` over `vals` (see [`local_entropy`]).
#[inline(always)]
fn sum_log2_counts(vals: &[u8], log2: &[f64]) -> f64 {
    let mut s = 0.0;
    for &a in vals {
        let mut same = 0usize;
        for &b in vals {
            same += usize::from(a == b);
        }
        s += log2[same];
    }
    s
}

/// [`local_entropy`] for a disk of `N` pixels.
fn local_entropy_pairwise<const N: usize>(
    levels: ArrayView2<u8>,
    offsets: &[(isize, isize)],
) -> Array2<f64> {
    debug_assert_eq!(offsets.len(), N);
    let log2: Vec<f64> = (0..=N).map(|c| (c.max(1) as f64).log2()).collect();
    let (nx, ny) = levels.dim();
    let r = offsets
        .iter()
        .map(|o| o.0.unsigned_abs())
        .max()
        .unwrap_or(0);
    // A full disk in the interior has one entropy per multiset of levels;
    // its `n log2 N` term is `N log2 N`.
    let full = N as f64 * log2[N];
    let inv_n = 1.0 / N as f64;
    // Interior pixels read the disk from a contiguous copy.
    let flat = levels.as_standard_layout();
    let flat = flat.as_slice().expect("standard layout");
    let mut out = vec![0.0f64; nx * ny];
    let mut vals = [0u8; N];
    let mut border = |out: &mut [f64], ix: usize, iy: usize| {
        let n = gather_disk(&levels, offsets, ix, iy, &mut vals);
        let s = sum_log2_counts(&vals[..n], &log2);
        out[ix * ny + iy] = ((n as f64 * log2[N] - s) * inv_n).max(0.0);
    };
    for ix in 0..nx {
        if ix < r || ix + r >= nx || ny <= 2 * r {
            for iy in 0..ny {
                border(&mut out, ix, iy);
            }
            continue;
        }
        for iy in (0..r).chain(ny - r..ny) {
            border(&mut out, ix, iy);
        }
        // Interior run iy in [r, ny - r): every disk pixel exists, and
        // pixel i of cell iy sits at `start[i] + (iy - r)` in `flat`.
        let start: [usize; N] = std::array::from_fn(|i| {
            let (dx, dy) = offsets[i];
            (ix as isize + dx) as usize * ny + (r as isize + dy) as usize
        });
        let len = ny - 2 * r;
        let mut t = 0;
        while t < len {
            let w = INTERIOR_BLOCK.min(len - t);
            let mut v = [[0u8; INTERIOR_BLOCK]; N];
            for (row, &s0) in v.iter_mut().zip(&start) {
                row[..w].copy_from_slice(&flat[s0 + t..s0 + t + w]);
            }
            // c_i = 1 + #{j != i : v_j = v_i}, pair by pair over whole lanes
            // of cells (byte compares that vectorise).
            let mut count = [[1u8; INTERIOR_BLOCK]; N];
            for i in 0..N {
                for j in i + 1..N {
                    for l in 0..INTERIOR_BLOCK {
                        let same = u8::from(v[i][l] == v[j][l]);
                        count[i][l] += same;
                        count[j][l] += same;
                    }
                }
            }
            let dst = &mut out[ix * ny + r + t..ix * ny + r + t + w];
            for (l, o) in dst.iter_mut().enumerate() {
                // Same order of terms as `sum_log2_counts`.
                let mut s = 0.0;
                for c in &count {
                    s += log2[c[l] as usize];
                }
                *o = ((full - s) * inv_n).max(0.0);
            }
            t += w;
        }
    }
    Array2::from_shape_vec((nx, ny), out).expect("nx * ny values")
}

fn local_entropy_histogram(levels: ArrayView2<u8>, offsets: &[(isize, isize)]) -> Array2<f64> {
    let size = offsets.len();
    let c_log_c: Vec<f64> = (0..=size)
        .map(|c| {
            if c == 0 {
                0.0
            } else {
                c as f64 * (c as f64).log2()
            }
        })
        .collect();
    let log_n = (size as f64).log2();
    let (nx, ny) = levels.dim();
    let mut counts = [0u32; 256];
    let mut touched: Vec<u8> = Vec::with_capacity(size);
    let mut vals = vec![0u8; size];
    Array2::from_shape_fn((nx, ny), |(ix, iy)| {
        let inside = gather_disk(&levels, offsets, ix, iy, &mut vals);
        for &v in &vals[..inside] {
            if counts[v as usize] == 0 {
                touched.push(v);
            }
            counts[v as usize] += 1;
        }
        // Sum in level order so the result does not depend on visit order.
        touched.sort_unstable();
        let mut s = 0.0;
        for &v in &touched {
            s += c_log_c[counts[v as usize] as usize];
            counts[v as usize] = 0;
        }
        touched.clear();
        let h = (inside as f64 * log_n - s) / size as f64;
        h.max(0.0)
    })
}

/// `P_occ = sigmoid(H_occ - H_emp)` from the raw per-class heatmaps (see
/// module docs), values in `[0, 1]`, same shape as the inputs.
///
/// # Panics
/// If the shapes differ or a radius exceeds [`MAX_ENTROPY_RADIUS`]
/// (mappers validate both before calling).
pub fn entropy_decode(
    occupied: ArrayView2<f64>,
    empty: ArrayView2<f64>,
    radius_occupied: usize,
    radius_empty: usize,
) -> Array2<f64> {
    assert_eq!(occupied.dim(), empty.dim(), "heatmap shapes differ");
    let h_occ = local_entropy(quantise(occupied).view(), radius_occupied);
    let h_emp = local_entropy(quantise(empty).view(), radius_empty);
    let mut out = h_occ;
    out.zip_mut_with(&h_emp, |o, &e| *o = 1.0 / (1.0 + (-(*o - e)).exp()));
    out
}

/// The grid of a mapper with per-class heatmaps: 0.5 everywhere (nothing
/// known) until it holds data, then [`entropy_decode`] of `heatmaps()` with
/// the `[occupied, empty]` disk radii.
pub fn decode_grid(
    has_data: bool,
    shape: (usize, usize),
    radii_cells: [usize; 2],
    heatmaps: impl FnOnce() -> super::Heatmaps,
) -> Array2<f64> {
    if !has_data {
        return Array2::from_elem(shape, 0.5);
    }
    let h = heatmaps();
    entropy_decode(
        h.occupied.view(),
        h.empty.view(),
        radii_cells[0],
        radii_cells[1],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn quantisation_normalises_squares_and_floors() {
        let h = array![[2.0, 1.0], [-1.0, 0.0]];
        // g = [1, .5, -.5, 0] -> g^2 = [1, .25, .25, 0] -> floor(255 g^2)
        assert_eq!(quantise(h.view()), array![[255u8, 63], [63, 0]]);
        let neg = array![[-1.0, -2.0]];
        assert_eq!(quantise(neg.view()), array![[0u8, 0]]);
        // Side lobes beyond -max clamp to 255.
        assert_eq!(quantise(array![[1.0, -1.5]].view()), array![[255u8, 255]]);
    }

    #[test]
    fn entropy_of_uniform_and_mixed_disks() {
        // radius 1 -> 5-pixel cross.
        let flat = Array2::<u8>::from_elem((5, 5), 7);
        let h = local_entropy(flat.view(), 1);
        assert_eq!(h[[2, 2]], 0.0);
        // corner: 3 of 5 pixels inside, one level: -(3/5) log2(3/5)
        let want = -(0.6f64) * 0.6f64.log2();
        assert!((h[[0, 0]] - want).abs() < 1e-12);
        let mut mixed = flat.clone();
        mixed[[2, 3]] = 9;
        mixed[[2, 1]] = 200;
        let h = local_entropy(mixed.view(), 1);
        // centre: levels {7 x3, 9, 200}: -(.6 log .6 + 2 * .2 log .2)
        let want = -(0.6f64 * 0.6f64.log2() + 0.4 * 0.2f64.log2());
        assert!((h[[2, 2]] - want).abs() < 1e-12);
        assert_eq!(disk(2).len(), 13);
    }

    /// Straight from the definition: a 256-bin histogram per pixel.
    fn local_entropy_plain(levels: ArrayView2<u8>, radius: usize) -> Array2<f64> {
        let (nx, ny) = levels.dim();
        let r = radius as isize;
        let size = disk(radius).len() as f64;
        Array2::from_shape_fn((nx, ny), |(ix, iy)| {
            let mut counts = [0usize; 256];
            for dx in -r..=r {
                for dy in -r..=r {
                    let (x, y) = (ix as isize + dx, iy as isize + dy);
                    let inside = x >= 0 && y >= 0 && x < nx as isize && y < ny as isize;
                    if dx * dx + dy * dy <= r * r && inside {
                        counts[levels[[x as usize, y as usize]] as usize] += 1;
                    }
                }
            }
            -counts
                .iter()
                .filter(|&&c| c > 0)
                .map(|&c| (c as f64 / size) * (c as f64 / size).log2())
                .sum::<f64>()
        })
    }

    #[test]
    fn both_entropy_paths_equal_the_plain_definition() {
        let mut rng = crate::rng::Rng::new(7);
        for &(nx, ny) in &[(1usize, 1usize), (2, 7), (9, 4), (23, 31), (6, 75)] {
            for &levels_used in &[2u64, 5, 256] {
                let levels = Array2::from_shape_fn((nx, ny), |_| rng.below(levels_used) as u8);
                // Radii 0..=2 take the pairwise path, 3 and 4 the histogram.
                for radius in 0..=4 {
                    let got = local_entropy(levels.view(), radius);
                    let want = local_entropy_plain(levels.view(), radius);
                    for (g, w) in got.iter().zip(&want) {
                        assert!((g - w).abs() < 1e-12, "{nx}x{ny} r={radius}: {g} vs {w}");
                    }
                }
                // A non-standard layout (transposed view) reads the same pixels.
                let t = levels.t();
                let got = local_entropy(t, 1);
                let want = local_entropy_plain(t, 1);
                assert!(got.iter().zip(&want).all(|(g, w)| (g - w).abs() < 1e-12));
            }
        }
    }

    #[test]
    fn decoder_prefers_the_class_with_more_local_structure() {
        let mut occ = Array2::<f64>::zeros((6, 6));
        let emp = Array2::<f64>::zeros((6, 6));
        occ[[3, 3]] = 1.0;
        occ[[3, 2]] = 0.6;
        let p = entropy_decode(occ.view(), emp.view(), 1, 1);
        assert!(p[[3, 3]] > 0.5 && p.iter().all(|&v| (0.0..=1.0).contains(&v)));
        assert_eq!(p[[0, 5]], 0.5);
    }
}
