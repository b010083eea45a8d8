//! Cholesky factorisation, solves and selected inversion of the BHM
//! precision matrix, exploiting its structure.
//!
//! Two hinges share a data term only if one point's support holds both, so
//! with hinges numbered `i * hy + j` the precision has half-bandwidth
//! `bw = (k - 1) hy + (k - 1)` (`k` = most hinges per axis in a support),
//! plus a dense row and column for the bias, which touches everything.
//! Numbering the bias *last* makes the matrix "banded plus arrow", a
//! structure the Cholesky factor keeps (no fill outside it). Factorisation
//! costs about `M bw^2 / 2` flops instead of `(M+1)^3 / 3`, and the
//! covariance entries that prediction needs (those inside the same
//! profile: `phi^T Sigma phi` only pairs hinges of one support) follow from
//! the factor by the Takahashi recurrences in `M bw^2` flops, without
//! forming the dense inverse.
//!
//! Internal index `q`: hinges `0..M` in the external order (external index
//! `q + 1`), bias `M` (external index 0).

use nalgebra::DMatrix;

/// A symmetric matrix stored on the banded-plus-arrow profile, lower part:
/// `band[c * (bw + 1) + k]` = entry `(c + k, c)` for `c + k < m`,
/// `arrow[c]` = entry `(m, c)`, `corner` = entry `(m, m)`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ArrowBand {
    m: usize,
    bw: usize,
    band: Vec<f64>,
    arrow: Vec<f64>,
    corner: f64,
}

/// Internal index of external index `e` (bias first there).
#[cfg(test)]
fn internal(e: usize, m: usize) -> usize {
    if e == 0 {
        m
    } else {
        e - 1
    }
}

impl ArrowBand {
    /// Whether every entry of the dense `(m+1) x (m+1)` matrix `p`
    /// (external order) outside the profile is exactly zero.
    pub fn fits_profile(p: &DMatrix<f64>, bw: usize) -> bool {
        let d = p.nrows();
        (1..d).all(|r| (1..d).all(|c| r.abs_diff(c) <= bw || p[(r, c)] == 0.0))
    }

    /// The profile of `p` (external order; entries outside it are ignored).
    pub fn from_dense(p: &DMatrix<f64>, bw: usize) -> Self {
        let m = p.nrows() - 1;
        let bw = bw.min(m.saturating_sub(1));
        let mut band = vec![0.0; m * (bw + 1)];
        for c in 0..m {
            for k in 0..=bw.min(m - 1 - c) {
                band[c * (bw + 1) + k] = p[(c + k + 1, c + 1)];
            }
        }
        let arrow = (0..m).map(|c| p[(0, c + 1)]).collect();
        ArrowBand {
            m,
            bw,
            band,
            arrow,
            corner: p[(0, 0)],
        }
    }

    /// Entry `(i, j)` (internal indices, inside the profile).
    #[cfg(test)]
    fn get(&self, i: usize, j: usize) -> f64 {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        if i == self.m {
            if j == self.m {
                self.corner
            } else {
                self.arrow[j]
            }
        } else {
            debug_assert!(i - j <= self.bw);
            self.band[j * (self.bw + 1) + (i - j)]
        }
    }

    /// Entry `(a, b)` in external indices (inside the profile).
    #[cfg(test)]
    pub fn get_external(&self, a: usize, b: usize) -> f64 {
        self.get(internal(a, self.m), internal(b, self.m))
    }

    /// The Cholesky factor `L` (lower, `A = L L^T`) on the same profile, or
    /// `None` unless the matrix is numerically positive definite.
    pub fn cholesky(&self) -> Option<ArrowBand> {
        let (m, bw) = (self.m, self.bw);
        let w = bw + 1;
        let mut l = self.clone();
        let mut corner = l.corner;
        for c in 0..m {
            let pivot = l.band[c * w];
            if !(pivot > 0.0 && pivot.is_finite()) {
                return None;
            }
            let d = pivot.sqrt();
            let kmax = bw.min(m - 1 - c);
            l.band[c * w] = d;
            for k in 1..=kmax {
                l.band[c * w + k] /= d;
            }
            l.arrow[c] /= d;
            let lm = l.arrow[c];
            // Right-looking update of the trailing profile.
            for k1 in 1..=kmax {
                let r1 = c + k1;
                let l1 = l.band[c * w + k1];
                if l1 == 0.0 {
                    continue;
                }
                for k2 in k1..=kmax {
                    let l2 = l.band[c * w + k2];
                    l.band[r1 * w + (k2 - k1)] -= l2 * l1;
                }
                l.arrow[r1] -= lm * l1;
            }
            corner -= lm * lm;
        }
        if !(corner > 0.0 && corner.is_finite()) {
            return None;
        }
        l.corner = corner.sqrt();
        Some(l)
    }

    /// Solves `A x = h` with `self` the Cholesky factor of `A`; `h` and the
    /// result in external order.
    pub fn solve(&self, h: &[f64]) -> Vec<f64> {
        let (m, bw) = (self.m, self.bw);
        let w = bw + 1;
        let mut y: Vec<f64> = (0..=m).map(|q| h[if q == m { 0 } else { q + 1 }]).collect();
        // Forward: L y = h (column oriented).
        for c in 0..m {
            y[c] /= self.band[c * w];
            let yc = y[c];
            for k in 1..=bw.min(m - 1 - c) {
                y[c + k] -= self.band[c * w + k] * yc;
            }
            y[m] -= self.arrow[c] * yc;
        }
        y[m] /= self.corner;
        // Backward: L^T x = y.
        y[m] /= self.corner;
        for c in (0..m).rev() {
            let mut s = y[c] - self.arrow[c] * y[m];
            for k in 1..=bw.min(m - 1 - c) {
                s -= self.band[c * w + k] * y[c + k];
            }
            y[c] = s / self.band[c * w];
        }
        let mut x = vec![0.0; m + 1];
        x[0] = y[m];
        x[1..].copy_from_slice(&y[..m]);
        x
    }

    /// The entries of `A^-1` on the profile, from `self` = the Cholesky
    /// factor of `A` (Takahashi recurrences, from the last index down):
    ///
    /// ```text
    /// S_ij = -(1 / L_jj) sum_{k in N(j)} L_kj S_ik        (i in N(j))
    /// S_jj = 1 / L_jj^2 - (1 / L_jj) sum_{k in N(j)} L_kj S_kj
    /// ```
    ///
    /// with `N(j)` the rows below `j` in column `j`'s profile; every `S_ik`
    /// used lies in the profile and was computed before.
    pub fn selected_inverse(&self) -> ArrowBand {
        let (m, bw) = (self.m, self.bw);
        let w = bw + 1;
        let mut s = ArrowBand {
            m,
            bw,
            band: vec![0.0; self.band.len()],
            arrow: vec![0.0; m],
            corner: 1.0 / (self.corner * self.corner),
        };
        for j in (0..m).rev() {
            let ljj = self.band[j * w];
            let kmax = bw.min(m - 1 - j);
            // L_{j+b, j} for b = 1..=kmax, and the arrow entry L_{m, j}.
            let lcol = &self.band[j * w + 1..j * w + 1 + kmax];
            let lm = self.arrow[j];
            let mut diag_sum = 0.0;
            for a in 1..=kmax {
                let i = j + a;
                let mut acc = lm * s.arrow[i];
                // k = j + b below i: S_ik = entry (i, k) of column k.
                for b in 1..a {
                    acc += lcol[b - 1] * s.band[(j + b) * w + (a - b)];
                }
                // k = j + b at or after i: column i, contiguous.
                let col_i = &s.band[i * w..i * w + (kmax - a) + 1];
                acc += lcol[a - 1..]
                    .iter()
                    .zip(col_i)
                    .map(|(l, v)| l * v)
                    .sum::<f64>();
                let sij = -acc / ljj;
                s.band[j * w + a] = sij;
                diag_sum += lcol[a - 1] * sij;
            }
            // i = m (the bias).
            let mut acc = lm * s.corner;
            for b in 1..=kmax {
                acc += lcol[b - 1] * s.arrow[j + b];
            }
            let smj = -acc / ljj;
            s.arrow[j] = smj;
            diag_sum += lm * smj;
            s.band[j * w] = 1.0 / (ljj * ljj) - diag_sum / ljj;
        }
        s
    }

    /// `phi^T S phi` for the bias (feature 1) plus the separable hinge
    /// features `u[a] v[b]` of hinges `(sx + a, sy + b)` (internal index
    /// `i * hy + j`), with `self` = `S` on the profile:
    ///
    /// ```text
    /// S_mm + 2 sum_c phi_c S_mc + sum_c phi_c (phi_c S_cc + 2 sum_{r > c} phi_r S_rc)
    /// ```
    ///
    /// The rows `r > c` of one hinge column `a` are contiguous in column
    /// `c`'s band, so the inner sums are dot products of runs.
    pub fn quadratic_form(&self, hy: usize, sx: usize, u: &[f64], sy: usize, v: &[f64]) -> f64 {
        let w = self.bw + 1;
        let (mut cross, mut hinge) = (0.0, 0.0);
        for (a2, &u2) in u.iter().enumerate() {
            for (b2, &v2) in v.iter().enumerate() {
                let c = (sx + a2) * hy + sy + b2;
                let phi_c = u2 * v2;
                cross += phi_c * self.arrow[c];
                let col = &self.band[c * w..(c + 1) * w];
                // Same hinge column, rows below in y.
                let mut below = u2
                    * v[b2 + 1..]
                        .iter()
                        .zip(&col[1..])
                        .map(|(vb, sc)| vb * sc)
                        .sum::<f64>();
                // Later hinge columns: rows (sx + a1) * hy + sy + b, offset
                // (a1 - a2) hy - b2 + b from c (at most bw).
                for (a1, &u1) in u.iter().enumerate().skip(a2 + 1) {
                    let off = (a1 - a2) * hy - b2;
                    let run = &col[off..off + v.len()];
                    below += u1 * v.iter().zip(run).map(|(vb, sc)| vb * sc).sum::<f64>();
                }
                hinge += phi_c * (phi_c * col[0] + 2.0 * below);
            }
        }
        self.corner + 2.0 * cross + hinge
    }

    /// The diagonal, external order.
    pub fn diagonal_external(&self) -> Vec<f64> {
        let w = self.bw + 1;
        let mut d = vec![self.corner];
        d.extend((0..self.m).map(|c| self.band[c * w]));
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// A random SPD matrix with the profile, in external order: `L L^T`
    /// for a random lower factor on the profile.
    fn random_spd(m: usize, bw: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = Rng::new(seed);
        let d = m + 1;
        let mut l = DMatrix::zeros(d, d);
        for c in 0..d {
            for r in c..d {
                if r == c {
                    l[(r, c)] = 1.0 + rng.uniform();
                } else if r - c <= bw || r == m {
                    l[(r, c)] = rng.uniform_range(-1.0, 1.0);
                }
            }
        }
        let a = &l * l.transpose();
        // Internal (bias last) to external (bias first).
        let ext = |e: usize| internal(e, m);
        DMatrix::from_fn(d, d, |r, c| a[(ext(r), ext(c))])
    }

    #[test]
    fn factor_solve_and_selected_inverse_match_dense_algebra() {
        for (m, bw, seed) in [(12, 3, 1), (30, 7, 2), (5, 4, 3), (1, 0, 4), (20, 0, 5)] {
            let a = random_spd(m, bw, seed);
            assert!(ArrowBand::fits_profile(&a, bw));
            let chol = ArrowBand::from_dense(&a, bw).cholesky().unwrap();
            let h: Vec<f64> = (0..=m).map(|i| (i as f64 * 0.37).sin()).collect();
            let x = chol.solve(&h);
            let dense = a.clone().cholesky().unwrap();
            let xd = dense.solve(&DMatrix::from_column_slice(m + 1, 1, &h));
            for i in 0..=m {
                assert!(
                    (x[i] - xd[i]).abs() < 1e-9 * xd.amax().max(1.0),
                    "m {m} i {i}"
                );
            }
            let s = chol.selected_inverse();
            let inv = a.clone().try_inverse().unwrap();
            for r in 0..=m {
                for c in 0..=m {
                    let in_profile = r == 0 || c == 0 || r.abs_diff(c) <= bw;
                    if in_profile {
                        let e = (s.get_external(r, c) - inv[(r, c)]).abs();
                        assert!(e < 1e-9 * inv.amax(), "m {m} ({r}, {c}): {e}");
                    }
                }
            }
            let diag = s.diagonal_external();
            for (i, v) in diag.iter().enumerate() {
                assert!((v - inv[(i, i)]).abs() < 1e-9 * inv.amax());
            }
        }
    }

    #[test]
    fn detects_structure_violations_and_indefinite_matrices() {
        let mut a = random_spd(10, 2, 9);
        assert!(!ArrowBand::fits_profile(&a, 1));
        a[(1, 5)] = 0.1;
        assert!(!ArrowBand::fits_profile(&a, 2));
        let mut b = random_spd(10, 2, 9);
        b[(3, 3)] = -1.0;
        assert!(ArrowBand::from_dense(&b, 2).cholesky().is_none());
        b[(3, 3)] = f64::NAN;
        assert!(ArrowBand::from_dense(&b, 2).cholesky().is_none());
    }
}
