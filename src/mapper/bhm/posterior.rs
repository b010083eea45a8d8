//! Gaussian posteriors over the BHM weights and their variational update.
//!
//! With targets `t_n = y_n - 1/2`, local parameters `xi_n` and
//! `lambda_n = lambda(xi_n)` (see [`jj_lambda`]), one iteration computes,
//! from the prior `N(mu0, Sigma0)` (the previous posterior):
//!
//! ```text
//! full:  Sigma^-1 = Sigma0^-1 + 2 sum_n lambda_n phi_n phi_n^T
//!        mu       = Sigma (Sigma0^-1 mu0 + sum_n t_n phi_n)
//! diag:  1/s_d    = 1/s0_d + 2 sum_n lambda_n phi_nd^2
//!        mu_d     = s_d (mu0_d / s0_d + sum_n t_n phi_nd)
//! then   xi_n^2   = phi_n^T Sigma phi_n + (phi_n^T mu)^2
//! ```
//!
//! The prior stays fixed through all iterations of one update (the public
//! code overwrites it inside the loop and so counts the batch once per
//! iteration). The first iteration uses `xi_n = 1`, as the public code does,
//! so that a one-iteration update is a fixed-`xi` Gaussian update: its
//! precision and information vector add up, and sequential one-iteration
//! updates equal one batch update of all the data.

use super::band::ArrowBand;
use super::features::{jj_lambda, FeatureMap, PointStencils, Span};
use crate::error::{Error, Result};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Below this many points `xi` is re-estimated on the calling thread.
const PARALLEL_MIN_POINTS: usize = 4096;

/// `(mu_a, var_a)` of every point, computed independently per point.
fn per_point<F>(n: usize, f: F) -> Vec<(f64, f64)>
where
    F: Fn(usize) -> (f64, f64) + Sync + Send,
{
    if n < PARALLEL_MIN_POINTS {
        (0..n).map(f).collect()
    } else {
        (0..n).into_par_iter().with_min_len(1024).map(f).collect()
    }
}

/// Sum over points of `t_n phi_n` (information added by the batch, the same
/// in every iteration). Serial in point order, so the sums are reproducible.
fn information(fm: &FeatureMap, st: &PointStencils, targets: &[f64], d: usize) -> Vec<f64> {
    let mut b = vec![0.0; d];
    for (p, &t) in targets.iter().enumerate() {
        b[0] += t;
        st.for_each(fm, p, |i, phi| b[i] += t * phi);
    }
    b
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

    /// The posterior after `iterations` variational iterations on one batch,
    /// with `self` as the prior.
    pub fn updated(
        &self,
        fm: &FeatureMap,
        st: &PointStencils,
        targets: &[f64],
        iterations: usize,
    ) -> DiagPosterior {
        let d = self.mean.len();
        let n = targets.len();
        // First iteration (xi = 1): the information vector b (the same in
        // every iteration) and the precision increments a in one pass.
        let mut b = vec![0.0; d];
        let mut a = vec![0.0; d];
        let l1 = jj_lambda(1.0);
        for (p, &t) in targets.iter().enumerate() {
            b[0] += t;
            a[0] += l1;
            st.for_each_row(fm, p, |row, u, wy| {
                let end = row + wy.len();
                for ((bi, ai), &v) in b[row..end].iter_mut().zip(&mut a[row..end]).zip(wy) {
                    let phi = u * v;
                    *bi += t * phi;
                    *ai += l1 * (phi * phi);
                }
            });
        }
        let mut post = self.clone();
        for it in 0..iterations {
            if it > 0 {
                let moments = per_point(n, |p| post.point_moments(fm, st, p));
                let lambda = lambdas(Some(&moments), n);
                a.iter_mut().for_each(|v| *v = 0.0);
                for (p, &l) in lambda.iter().enumerate() {
                    a[0] += l;
                    st.for_each_row(fm, p, |row, u, wy| {
                        for (ai, &v) in a[row..row + wy.len()].iter_mut().zip(wy) {
                            let phi = u * v;
                            *ai += l * (phi * phi);
                        }
                    });
                }
            }
            for i in 0..d {
                // Weights no point touches keep their prior bit for bit.
                if a[i] > 0.0 || b[i] != 0.0 {
                    let var = 1.0 / (1.0 / self.var[i] + 2.0 * a[i]);
                    post.var[i] = var;
                    post.mean[i] = var * (self.mean[i] / self.var[i] + b[i]);
                }
            }
        }
        post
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
        if nx * ny < 1 << 16 {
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
        let along_x = |ix: usize, mo: &mut [f64], vo: &mut [f64]| {
            let s = fm.cell_x[ix];
            let w = &fm.cell_wx[ix * k..ix * k + s.len as usize];
            for iy in 0..ny {
                let (mut m, mut v) = (self.mean[0], self.var[0]);
                for (a, &wa) in w.iter().enumerate() {
                    let at = (s.start as usize + a) * ny + iy;
                    m += wa * t_mu[at];
                    v += wa * wa * t_var[at];
                }
                mo[iy] = m;
                vo[iy] = v;
            }
        };
        if nx * ny < 1 << 16 {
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
        let info = DVector::from_vec(information(fm, st, targets, d));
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
        let all: Vec<(f64, f64)> = (0..nx * ny)
            .into_par_iter()
            .with_min_len(256)
            .map(cell)
            .collect();
        all.into_iter().unzip()
    }
}
