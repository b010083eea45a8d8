//! Bayesian Hilbert Maps (BHM): the traditional baseline mapper.
//!
//! # Model
//!
//! Occupancy is a logistic regression on RBF features of hinge points laid
//! on a regular grid over the world, plus a constant bias feature:
//!
//! ```text
//! phi_0(x) = 1,   phi_m(x) = exp(-gamma |x - h_m|^2),  m = 1..M
//! p(y = 1 | x, w) = sigmoid(w^T phi(x))
//! ```
//!
//! The weights have a Gaussian posterior, learnt by variational Bayes with
//! the Jaakkola-Jordan bound `sigmoid(a) >= sigmoid(xi) exp((a - xi)/2 -
//! lambda(xi) (a^2 - xi^2))`, `lambda(xi) = tanh(xi / 2) / (4 xi)`
//! ([`jj_lambda`]). The covariance is diagonal by default (as in the public
//! GPU code the paper used, but with the row sums of the precision as its
//! diagonal, see below) or full.
//! Each update is a recursive Bayesian step: the previous posterior is the
//! prior, and stays the prior through all `iterations` of the update (the
//! public code's bug of overwriting it inside the loop is not copied). The
//! formulas of one iteration are in the docs of the `posterior` submodule:
//!
//! ```text
//! full:  Sigma^-1 = Sigma0^-1 + 2 sum_n lambda(xi_n) phi_n phi_n^T
//!        mu       = Sigma (Sigma0^-1 mu0 + sum_n (y_n - 1/2) phi_n)
//! diag:  variances from the precision's row sums,
//!        1/s_d = 1/s0_d + 2 sum_n lambda(xi_n) phi_nd sum_d' phi_nd',
//!        mean = the full update's mean (a diagonal prior), by
//!        preconditioned conjugate gradients
//!        xi_n^2   = phi_n^T Sigma phi_n + (phi_n^T mu)^2   (between iterations;
//!                   xi_n = 1 in the first, as in the public code)
//! ```
//!
//! The predictive probability uses the probit approximation
//! ([`probit_probability`]): with `mu_a = phi^T mu`, `var_a = phi^T Sigma
//! phi`, `p = sigmoid(mu_a / sqrt(1 + pi var_a / 8))`.
//!
//! # Layout and speed
//!
//! Hinges sit at the centres of square hinge cells of side
//! `hinge_spacing_m` tiling the world from `(x_min, y_min)` (`hx = ceil(width
//! / spacing)` along x, `hy` along y; non-square worlds are handled per
//! axis, unlike the VSA-OGM repository's square-world assumption). With
//! spacing = cell resolution they coincide with the cell centres.
//!
//! * **Truncation.** Features below [`FEATURE_TOLERANCE`] (`1e-9`; a
//!   feature's maximum is 1) are dropped: a point touches only the hinges
//!   within `R = sqrt(ln(1e9) / gamma)` along each axis (3 x 3 to 4 x 4 at
//!   the defaults), found by index arithmetic. Every dropped feature is
//!   below `1e-9`; in the posterior this moves a weight's mean by at most
//!   about `prior_variance * 1e-9 / 2` per point beyond the cut-off (the
//!   large prior variance amplifies evidence that barely reaches a hinge),
//!   and marginal variances by a relative `1e-9` or less; the tests check
//!   both against an untruncated dense implementation.
//! * **Separability.** `exp(-gamma |x - h|^2)` factors into x and y weights,
//!   so a point costs two short 1-D weight vectors (two exponentials per
//!   axis by a recurrence) and the grid query is two banded products over
//!   cached cell-centre stencils. Where a chunk of points' supports fill
//!   their box of hinges (wide kernels), the update's feature sums
//!   `sum_n c_n phi_n` and dot products `phi_n^T w` are matrix products of
//!   the chunk's x and y weights (`dense` submodule).
//! * **Full covariance.** The precision is dense in storage (`(M+1)^2`
//!   doubles, the memory the method costs), but only hinges of one support
//!   couple, so with the bias numbered last it is banded plus one dense
//!   row; its Cholesky factor keeps that structure and the covariance
//!   entries prediction needs come from the factor by selected inversion
//!   (`band` submodule): `M bw^2` flops instead of `(M+1)^3`.
//! * **Threads.** Per-point and per-cell work runs on the ambient rayon
//!   pool as pure maps over fixed chunks; every sum over points is taken
//!   serially in point order, so results are bitwise identical at any
//!   thread count.
//!
//! The public code's diagonal approximation keeps only the diagonal of the
//! precision, so each weight fits a point's evidence as if it alone had to
//! explain it: fine where features overlap little (`gamma s^2` of order 1 or
//! more, as at the defaults), but with wide kernels (a 6 m length scale on
//! 1 m hinges, ~6000 overlapping features per point) it counts the data
//! thousands of times over and every logit saturates (cells near 1e-266
//! after 20 race-car scans). Here the variances come from the precision's
//! row sums (a point's evidence is shared among its features) and the mean
//! is the mode of the full fixed-`xi` objective, by conjugate gradients (see
//! the `posterior` submodule); at narrow kernels both are close to the
//! public code's. The full covariance needs no such approximation.
//!
//! Weight order (for [`Bhm::mean`]): index 0 is the bias, hinge `(i, j)` is
//! `1 + i * hy + j`.

mod band;
mod dense;
mod features;
mod posterior;

pub use features::{jj_lambda, probit_probability, sigmoid, FEATURE_TOLERANCE};

use self::features::{hinges_for, probit_into, FeatureMap, PointStencils};
use self::posterior::{DiagBuffers, DiagPosterior, FullPosterior};
use super::{validate_batch_into, Heatmaps, Mapper, UpdateReport, ValidatedBatch};
use crate::error::{require_positive, Error, Result};
use crate::geometry::{GridSpec, Scan};
use crate::persist::{expect_eq, StateReader, StateWriter};
use nalgebra::{DMatrix, DVector};
use ndarray::{Array, Array1, Array2, ArrayView1, ArrayView2};

/// The paper's race-car BHM length scale (m), see [`BhmConfig::race_car`].
pub const RACE_CAR_LENGTH_SCALE_M: f64 = 6.0;

/// Hinges (diagonal covariance) above which [`Bhm::new`] refuses: 2^26,
/// the cell limit of [`GridSpec`] (1 GiB of mean and variance).
pub const MAX_HINGES_DIAG: usize = 1 << 26;
/// Hinges above which the full covariance is refused: its `(M+1)^2`
/// precision costs `8 (M+1)^2` bytes (134 MB at 4096 hinges, 800 MB for the
/// 100 x 100 race-car world), copied once per update and iteration.
pub const MAX_HINGES_FULL: usize = 4096;
/// Most hinges per axis one point's support may span (a kernel this wide
/// makes every point touch a million features; widen the spacing instead).
pub const MAX_SUPPORT_PER_AXIS: usize = 1024;
/// Most variational iterations per update accepted.
pub const MAX_ITERATIONS: usize = 1000;
/// Smallest weight variance (prior or loaded posterior) accepted: updates
/// add precision `1 / var`, which must stay far from overflow (a variance of
/// 5e-324 has an infinite precision and turns cells into NaN after one
/// update). A posterior this certain needs ~1e150 points.
pub const MIN_VARIANCE: f64 = 1e-150;
/// Largest weight variance accepted (`1 / MIN_VARIANCE`), so that the
/// precision stays far from underflow.
pub const MAX_VARIANCE: f64 = 1e150;
/// Largest |posterior mean| a loaded state may hold: far beyond any logit
/// weight an update produces, and small enough that `mean / var` is finite.
pub const MAX_ABS_MEAN: f64 = 1e100;

/// Checks a weight variance against [`MIN_VARIANCE`] and [`MAX_VARIANCE`].
fn variance_in_range(v: f64) -> bool {
    (MIN_VARIANCE..=MAX_VARIANCE).contains(&v)
}

const STATE_KIND: &str = "Bhm";
const STATE_VERSION: u32 = 1;

/// Parameters of a [`Bhm`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BhmConfig {
    /// RBF precision `gamma` in `exp(-gamma |x - h|^2)` (1/m^2); length
    /// scale `1 / sqrt(2 gamma)`.
    pub gamma_per_m2: f64,
    /// Distance between neighbouring hinges (m).
    pub hinge_spacing_m: f64,
    /// Variance of the initial prior `N(0, prior_variance I)` of every
    /// weight, bias included.
    pub prior_variance: f64,
    /// Variational iterations per update, `1..=1000`. The first uses
    /// `xi_n = 1` (as the public code), each further one re-estimates `xi`
    /// from the previous iteration's posterior; the prior (the previous
    /// update's posterior) stays fixed throughout.
    pub iterations: usize,
    /// Full covariance (O(M^2) memory, small worlds) instead of diagonal.
    pub full_covariance: bool,
}

impl Default for BhmConfig {
    /// The paper's MarsExplorer setting as the public code reads it:
    ///
    /// * `gamma_per_m2 = 6`: the paper's "bandwidth 6" is taken to be the
    ///   public code's `gamma` argument, which its docstrings call the "RBF
    ///   bandwidth" (the VSA-OGM repository's BHM configs use 6.71). It is an
    ///   inverse squared length (length scale 0.29 m). The other reading, a
    ///   length scale of 6 m, is `BhmConfig::from_length_scale(6.0)`.
    /// * `hinge_spacing_m = 1`: one hinge per 1 m cell, as the VSA-OGM
    ///   repository's BHM (hinge resolution = cell resolution).
    /// * `prior_variance = 1e4`: the public diagonal code's `sigma = 10000`
    ///   (SBHM's `Sigma^-1 = 1e-4 I` is the same prior).
    /// * `iterations = 1`: the public code after the first scan, and the
    ///   VSA-OGM repository's one E-step per scan.
    /// * `full_covariance = false`: the diagonal variant the paper timed.
    fn default() -> Self {
        BhmConfig {
            gamma_per_m2: 6.0,
            hinge_spacing_m: 1.0,
            prior_variance: 1e4,
            iterations: 1,
            full_covariance: false,
        }
    }
}

impl BhmConfig {
    /// The defaults with `gamma = 1 / (2 l^2)`, so that the kernel
    /// `exp(-|x - h|^2 / (2 l^2))` has standard deviation `l =
    /// length_scale_m` (the paper's race-car "length scale 6" is
    /// `from_length_scale(6.0)`, gamma = 1/72 per m^2). A non-positive length
    /// is rejected later by [`Bhm::new`].
    pub fn from_length_scale(length_scale_m: f64) -> Self {
        BhmConfig {
            gamma_per_m2: 1.0 / (2.0 * length_scale_m * length_scale_m),
            ..BhmConfig::default()
        }
    }

    /// The paper's race-car setting: "length scale 6" read as a kernel
    /// standard deviation of 6 m (`from_length_scale(6.0)`).
    pub fn race_car() -> Self {
        BhmConfig::from_length_scale(RACE_CAR_LENGTH_SCALE_M)
    }

    /// The kernel's length scale `1 / sqrt(2 gamma)` (m).
    pub fn length_scale_m(&self) -> f64 {
        1.0 / (2.0 * self.gamma_per_m2).sqrt()
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Posterior {
    Diag(DiagPosterior),
    Full(FullPosterior),
}

/// A Bayesian Hilbert Map over a [`GridSpec`] world; see the module docs.
///
/// ```
/// use ndarray::array;
/// use spikemap::geometry::GridSpec;
/// use spikemap::mapper::{Bhm, BhmConfig, Mapper};
///
/// let spec = GridSpec::new([0.0, 4.0, 0.0, 4.0], 1.0)?;
/// let mut bhm = Bhm::new(spec, BhmConfig::default())?;
/// assert_eq!(bhm.grid()[[2, 1]], 0.5); // nothing known yet
/// // A hit at (2.5, 1.5) and a free point at (0.5, 1.5).
/// bhm.update(array![[2.5, 1.5], [0.5, 1.5]].view(), array![1u8, 0].view())?;
/// let grid = bhm.grid();
/// assert!(grid[[2, 1]] > 0.5 && grid[[0, 1]] < 0.5);
/// # Ok::<(), spikemap::Error>(())
/// ```
#[derive(Debug, Clone)]
pub struct Bhm {
    spec: GridSpec,
    config: BhmConfig,
    features: FeatureMap,
    posterior: Posterior,
    dropped: u64,
    scratch: Scratch,
}

/// Buffers reused across updates (not state: never saved, and a clone
/// starts with empty ones).
#[derive(Debug, Default)]
struct Scratch {
    /// A scan's point cloud (`update_scan`).
    points: Array2<f64>,
    labels: Array1<u8>,
    batch: ValidatedBatch,
    xy: Vec<f64>,
    targets: Vec<f64>,
    stencils: PointStencils,
    /// The diagonal update's vectors and the posterior it builds aside
    /// (swapped with the committed one).
    diag: DiagBuffers,
    next_diag: Option<DiagPosterior>,
}

impl Clone for Scratch {
    fn clone(&self) -> Self {
        Scratch::default()
    }
}

/// `probit_probability(mu, var)` element by element, in one vectorised
/// pass ([`probit_into`]); `mu` and `var` are new (contiguous) arrays of
/// one shape.
fn probabilities<D: ndarray::Dimension>(mu: &Array<f64, D>, var: &Array<f64, D>) -> Array<f64, D> {
    let mut p = Array::zeros(mu.raw_dim());
    let contiguous = "a new array is contiguous";
    probit_into(
        mu.as_slice().expect(contiguous),
        var.as_slice().expect(contiguous),
        p.as_slice_mut().expect(contiguous),
    );
    p
}

fn hinge_counts(spec: &GridSpec, spacing: f64) -> Result<(usize, usize)> {
    let [x_min, x_max, y_min, y_max] = spec.bounds();
    // At least one hinge per axis: an axis far below the spacing must not
    // round to 0 and so slip a huge other axis past the cap.
    let hx = hinges_for(x_max - x_min, spacing).max(1.0);
    let hy = hinges_for(y_max - y_min, spacing).max(1.0);
    // `max` also maps a NaN count (NaN spacing, rejected later) to 1.
    if hx * hy > MAX_HINGES_DIAG as f64 {
        return Err(Error::param(
            "hinge_spacing_m",
            format!("{hx} x {hy} hinges is too many; use a coarser spacing"),
        ));
    }
    Ok((hx as usize, hy as usize))
}

impl Bhm {
    /// An empty map (prior `N(0, prior_variance I)`, every cell 0.5).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a non-positive or non-finite gamma,
    /// spacing or prior variance, `iterations` outside `1..=1000`, more than
    /// [`MAX_HINGES_DIAG`] hinges, a kernel support of more than
    /// [`MAX_SUPPORT_PER_AXIS`] hinges per axis, or full covariance with more than
    /// [`MAX_HINGES_FULL`] hinges (its memory is `8 (M+1)^2` bytes).
    pub fn new(spec: GridSpec, config: BhmConfig) -> Result<Self> {
        require_positive("gamma_per_m2", config.gamma_per_m2)?;
        require_positive("hinge_spacing_m", config.hinge_spacing_m)?;
        require_positive("prior_variance", config.prior_variance)?;
        if !variance_in_range(config.prior_variance) {
            return Err(Error::param(
                "prior_variance",
                format!(
                    "must lie in [{MIN_VARIANCE:e}, {MAX_VARIANCE:e}], got {:e}",
                    config.prior_variance
                ),
            ));
        }
        if !(1..=MAX_ITERATIONS).contains(&config.iterations) {
            return Err(Error::param(
                "iterations",
                format!(
                    "must lie in 1..={MAX_ITERATIONS}, got {}",
                    config.iterations
                ),
            ));
        }
        let (hx, hy) = hinge_counts(&spec, config.hinge_spacing_m)?;
        let m = hx * hy;
        if config.full_covariance && m > MAX_HINGES_FULL {
            let mb = ((m + 1) as f64).powi(2) * 8.0 / 1e6;
            return Err(Error::param(
                "full_covariance",
                format!(
                    "{hx} x {hy} = {m} hinges would need a {}^2 precision matrix \
                     ({mb:.0} MB); full covariance allows at most \
                     {MAX_HINGES_FULL} hinges: use a coarser hinge_spacing_m or the \
                     diagonal covariance",
                    m + 1
                ),
            ));
        }
        let features = FeatureMap::new(&spec, hx, hy, config.hinge_spacing_m, config.gamma_per_m2);
        if features.max_span > MAX_SUPPORT_PER_AXIS {
            return Err(Error::param(
                "gamma_per_m2",
                format!(
                    "the kernel reaches {:.3} m, {} hinges per axis at a spacing of {} m \
                     (at most {MAX_SUPPORT_PER_AXIS}); use a larger gamma or hinge spacing",
                    features.kernel.radius, features.max_span, config.hinge_spacing_m
                ),
            ));
        }
        let posterior = Self::prior(&config, &features);
        Ok(Bhm {
            spec,
            config,
            features,
            posterior,
            dropped: 0,
            scratch: Scratch::default(),
        })
    }

    fn prior(config: &BhmConfig, features: &FeatureMap) -> Posterior {
        if config.full_covariance {
            Posterior::Full(FullPosterior::prior(features, config.prior_variance))
        } else {
            let d = features.hinges() + 1;
            Posterior::Diag(DiagPosterior::prior(d, config.prior_variance))
        }
    }

    /// The parameters.
    pub fn config(&self) -> &BhmConfig {
        &self.config
    }

    /// Hinges along x and y, `(hx, hy)`; `M = hx * hy`.
    pub fn hinge_shape(&self) -> (usize, usize) {
        (self.features.x.count, self.features.y.count)
    }

    /// Position of hinge `(i, j)` in metres.
    pub fn hinge_centre(&self, i: usize, j: usize) -> (f64, f64) {
        (self.features.x.position(i), self.features.y.position(j))
    }

    /// Number of weights `M + 1` (hinges plus the bias).
    pub fn n_features(&self) -> usize {
        self.features.hinges() + 1
    }

    /// Cut-off distance per axis beyond which features are dropped (m):
    /// `sqrt(ln(1 / FEATURE_TOLERANCE) / gamma)`.
    pub fn cutoff_radius_m(&self) -> f64 {
        self.features.kernel.radius
    }

    /// Posterior mean of the weights (bias first; see the module docs for
    /// the order).
    pub fn mean(&self) -> Vec<f64> {
        match &self.posterior {
            Posterior::Diag(p) => p.mean.clone(),
            Posterior::Full(p) => p.mean.as_slice().to_vec(),
        }
    }

    /// Posterior marginal variances of the weights (the diagonal of
    /// `Sigma`; for the full covariance it comes from the selected inverse
    /// of the precision's Cholesky factor, computed once per posterior).
    pub fn variances(&mut self) -> Vec<f64> {
        match &mut self.posterior {
            Posterior::Diag(p) => p.var.clone(),
            Posterior::Full(p) => p.covariance().diagonal_external(),
        }
    }

    /// The posterior precision matrix `Sigma^-1`, `(M+1) x (M+1)`, for the
    /// full covariance; `None` for the diagonal one.
    pub fn precision_matrix(&self) -> Option<Array2<f64>> {
        match &self.posterior {
            Posterior::Diag(_) => None,
            Posterior::Full(p) => {
                let d = p.precision.nrows();
                Some(Array2::from_shape_fn((d, d), |(r, c)| p.precision[(r, c)]))
            }
        }
    }

    /// Logit mean `mu_a` and variance `var_a` of the posterior predictive at
    /// arbitrary points `(N, 2)` (m), inside the world or not.
    ///
    /// # Errors
    /// [`Error::Shape`] unless the shape is `(N, 2)`, [`Error::NonFinite`]
    /// for NaN or infinite coordinates.
    pub fn predict_logit(&mut self, points: ArrayView2<f64>) -> Result<(Array1<f64>, Array1<f64>)> {
        if points.ncols() != 2 {
            return Err(Error::Shape(format!(
                "points must have shape (N, 2), got ({}, {})",
                points.nrows(),
                points.ncols()
            )));
        }
        let bad = points.iter().filter(|v| !v.is_finite()).count();
        if bad > 0 {
            return Err(Error::NonFinite {
                name: "points",
                count: bad,
            });
        }
        let xy: Vec<f64> = points
            .rows()
            .into_iter()
            .flat_map(|r| [r[0], r[1]])
            .collect();
        let st = PointStencils::compute(&self.features, &xy);
        let m = match &mut self.posterior {
            Posterior::Diag(p) => p.predict(&self.features, &st),
            Posterior::Full(p) => {
                p.covariance();
                p.predict(&self.features, &st)
            }
        };
        let (mu, var): (Vec<f64>, Vec<f64>) = m.into_iter().unzip();
        Ok((Array1::from(mu), Array1::from(var)))
    }

    /// Predictive occupancy probability at arbitrary points (probit
    /// approximation); errors as [`Bhm::predict_logit`].
    pub fn predict_probability(&mut self, points: ArrayView2<f64>) -> Result<Array1<f64>> {
        let (mu, var) = self.predict_logit(points)?;
        Ok(probabilities(&mu, &var))
    }

    /// Logit mean and variance at every cell centre, each `(nx, ny)`.
    pub fn cell_logits(&mut self) -> (Array2<f64>, Array2<f64>) {
        let (nx, ny) = self.spec.shape();
        let (mu, var) = match &mut self.posterior {
            Posterior::Diag(p) => p.predict_cells(&self.features, nx, ny),
            Posterior::Full(p) => p.predict_cells(&self.features, nx, ny),
        };
        (
            Array2::from_shape_vec((nx, ny), mu).expect("nx * ny values"),
            Array2::from_shape_vec((nx, ny), var).expect("nx * ny values"),
        )
    }

    /// Reads a state written by [`Mapper::save`].
    ///
    /// # Errors
    /// [`Error::StateFormat`] for a corrupt, truncated or foreign file, or
    /// one whose parameters or arrays are inconsistent; [`Error::Io`] for
    /// read failures.
    pub fn load(r: &mut dyn std::io::Read) -> Result<Self> {
        let mut rd = StateReader::open(r, STATE_KIND, STATE_VERSION)?;
        let bounds = [rd.f64()?, rd.f64()?, rd.f64()?, rd.f64()?];
        let resolution = rd.f64()?;
        let spec = GridSpec::new(bounds, resolution)
            .map_err(|e| Error::StateFormat(format!("stored world: {e}")))?;
        let config = BhmConfig {
            gamma_per_m2: rd.f64()?,
            hinge_spacing_m: rd.f64()?,
            prior_variance: rd.f64()?,
            iterations: usize::try_from(rd.u64()?).unwrap_or(usize::MAX),
            full_covariance: match rd.u64()? {
                0 => false,
                1 => true,
                v => return Err(Error::StateFormat(format!("bad covariance flag {v}"))),
            },
        };
        let dropped = rd.u64()?;
        let mean = rd.f64s()?;
        // Precision (full) or variances (diagonal).
        let second = rd.f64s()?;
        rd.finish()?;
        // The arrays must have the sizes the parameters imply before the
        // parameters size anything: a few bytes of header must not make
        // `Bhm::new` allocate a large posterior.
        let (hx, hy) = hinge_counts(&spec, config.hinge_spacing_m)
            .map_err(|e| Error::StateFormat(format!("stored parameters: {e}")))?;
        let d = hx * hy + 1;
        expect_eq("mean length", mean.len(), d)?;
        if config.full_covariance {
            expect_eq("precision length", second.len() as u128, (d as u128).pow(2))?;
        } else {
            expect_eq("variance length", second.len(), d)?;
        }
        let mut bhm = Bhm::new(spec, config)
            .map_err(|e| Error::StateFormat(format!("stored parameters: {e}")))?;
        expect_eq("mean length", mean.len(), bhm.n_features())?;
        if mean.iter().any(|v| v.is_nan() || v.abs() > MAX_ABS_MEAN) {
            return Err(Error::StateFormat(format!(
                "posterior mean outside [-{MAX_ABS_MEAN:e}, {MAX_ABS_MEAN:e}] or not finite"
            )));
        }
        let bad_variances = || {
            Error::StateFormat(format!(
                "posterior variances must lie in [{MIN_VARIANCE:e}, {MAX_VARIANCE:e}]"
            ))
        };
        bhm.posterior = if config.full_covariance {
            let prec = second;
            let m = DMatrix::from_row_slice(d, d, &prec);
            if !prec.iter().all(|v| v.abs() <= 1.0 / MIN_VARIANCE) || m != m.transpose() {
                return Err(Error::StateFormat(format!(
                    "precision matrix is not symmetric with entries in \
                     [-{:e}, {:e}]",
                    1.0 / MIN_VARIANCE,
                    1.0 / MIN_VARIANCE
                )));
            }
            let mut p = FullPosterior::from_parts(&bhm.features, DVector::from_vec(mean), m)
                .ok_or_else(|| {
                    Error::StateFormat(
                        "precision matrix is not positive definite or has entries \
                         outside the band the features can produce"
                            .into(),
                    )
                })?;
            // The marginal variances obey the same range as the diagonal
            // posterior's (a tiny precision pivot means an infinite variance).
            if !p
                .covariance()
                .diagonal_external()
                .into_iter()
                .all(variance_in_range)
            {
                return Err(bad_variances());
            }
            Posterior::Full(p)
        } else {
            let var = second;
            if !var.iter().all(|&v| variance_in_range(v)) {
                return Err(bad_variances());
            }
            Posterior::Diag(DiagPosterior { mean, var })
        };
        bhm.dropped = dropped;
        Ok(bhm)
    }
}

impl Mapper for Bhm {
    fn name(&self) -> &'static str {
        "bhm"
    }

    fn grid_spec(&self) -> &GridSpec {
        &self.spec
    }

    /// One recursive Bayesian update with the in-world points (see the
    /// module docs).
    fn update(&mut self, points: ArrayView2<f64>, labels: ArrayView1<u8>) -> Result<UpdateReport> {
        let mut batch = std::mem::take(&mut self.scratch.batch);
        validate_batch_into(&self.spec, points, labels, &mut batch)?;
        let report = UpdateReport {
            accepted: batch.occupied.len() + batch.empty.len(),
            dropped_outside: batch.dropped_outside,
        };
        if report.accepted > 0 {
            let Scratch {
                xy,
                targets,
                stencils,
                diag,
                next_diag,
                ..
            } = &mut self.scratch;
            xy.clear();
            let rows = batch.occupied.iter().chain(&batch.empty);
            match points.as_slice() {
                // From the contiguous buffer (4x faster than indexing the
                // view per coordinate on the race car's 22,680 points).
                Some(flat) => xy.extend(rows.flat_map(|&i| [flat[2 * i], flat[2 * i + 1]])),
                None => xy.extend(rows.flat_map(|&i| [points[[i, 0]], points[[i, 1]]])),
            }
            targets.clear();
            targets.resize(batch.occupied.len(), 0.5);
            targets.resize(report.accepted, -0.5);
            stencils.compute_into(&self.features, xy);
            let iters = self.config.iterations;
            // Build the new posterior aside and commit only on success.
            match &mut self.posterior {
                Posterior::Diag(p) => {
                    let mut next = next_diag.take().unwrap_or_else(|| p.clone());
                    p.update_into(&self.features, stencils, targets, iters, diag, &mut next);
                    *next_diag = Some(std::mem::replace(p, next));
                }
                Posterior::Full(p) => {
                    *p = p.updated(&self.features, stencils, targets, iters)?;
                }
            }
        }
        self.dropped = self.dropped.saturating_add(batch.dropped_outside as u64);
        self.scratch.batch = batch;
        Ok(report)
    }

    /// [`Mapper::update`] with the scan's point cloud, built in reused
    /// buffers.
    fn update_scan(&mut self, scan: &Scan) -> Result<UpdateReport> {
        scan.validate()?;
        let mut points = std::mem::take(&mut self.scratch.points);
        let mut labels = std::mem::take(&mut self.scratch.labels);
        scan.points_into(&mut points, &mut labels);
        let report = self.update(points.view(), labels.view());
        self.scratch.points = points;
        self.scratch.labels = labels;
        report
    }

    /// Predictive probability (probit approximation) at every cell centre;
    /// exactly 0.5 before any data (prior mean 0).
    fn grid(&mut self) -> Array2<f64> {
        let (mu, var) = self.cell_logits();
        probabilities(&mu, &var)
    }

    /// `occupied` = posterior mean of the logit `mu_a` at each cell centre
    /// (> 0 favours occupied; `grid()` is `sigmoid(mu_a / sqrt(1 + pi
    /// sigma_a^2 / 8))`), `empty` = its posterior standard deviation
    /// `sigma_a` (the uncertainty: large where no data arrived). Together
    /// they show what the probit squashing hides: a cell near 0.5 may be
    /// unknown (large `sigma_a`) or contested (small `sigma_a`, `mu_a ~ 0`).
    fn heatmaps(&mut self) -> Heatmaps {
        let (mu, var) = self.cell_logits();
        Heatmaps {
            occupied: mu,
            empty: var.mapv(f64::sqrt),
        }
    }

    fn reset(&mut self) {
        match &mut self.posterior {
            Posterior::Diag(p) => p.reset_to_prior(self.config.prior_variance),
            Posterior::Full(_) => self.posterior = Self::prior(&self.config, &self.features),
        }
        self.dropped = 0;
    }

    /// Bytes of the posterior: diagonal `2 (M+1) 8` (mean and variances),
    /// full `((M+1)^2 + (M+1)) 8` (precision and mean; the covariance is a
    /// cache rebuilt from the precision).
    fn memory_bytes(&self) -> usize {
        let d = self.n_features();
        let f = std::mem::size_of::<f64>();
        match &self.posterior {
            Posterior::Diag(_) => 2 * d * f,
            Posterior::Full(_) => (d * d + d) * f,
        }
    }

    fn dropped_points(&self) -> u64 {
        self.dropped
    }

    fn save(&self, w: &mut dyn std::io::Write) -> Result<()> {
        let mut s = StateWriter::new();
        for b in self.spec.bounds() {
            s.f64(b);
        }
        s.f64(self.spec.resolution_m());
        let c = &self.config;
        s.f64(c.gamma_per_m2)
            .f64(c.hinge_spacing_m)
            .f64(c.prior_variance)
            .u64(c.iterations as u64)
            .u64(c.full_covariance as u64)
            .u64(self.dropped);
        match &self.posterior {
            Posterior::Diag(p) => {
                s.f64s(&p.mean).f64s(&p.var);
            }
            Posterior::Full(p) => {
                let d = p.precision.nrows();
                let mut rows = Vec::with_capacity(d * d);
                for r in 0..d {
                    for c in 0..d {
                        rows.push(p.precision[(r, c)]);
                    }
                }
                s.f64s(p.mean.as_slice()).f64s(&rows);
            }
        }
        s.finish(STATE_KIND, STATE_VERSION, w)
    }
}
