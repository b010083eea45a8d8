//! Bayesian Hilbert Maps: the fast (truncated, separable) path against a
//! plain dense implementation written here, the recursive-update algebra,
//! accuracy on the standard scene, persistence, input validation and
//! determinism.

use nalgebra::{DMatrix, DVector};
use ndarray::{array, Array1, Array2};
use spikemap::geometry::{GridSpec, Scan};
use spikemap::mapper::bhm::{jj_lambda, probit_probability, sigmoid, FEATURE_TOLERANCE};
use spikemap::mapper::{Bhm, BhmConfig, Mapper};
use spikemap::metrics::roc_auc;
use spikemap::persist::StateWriter;
use spikemap::rng::Rng;
use spikemap::scene::{workloads, Scene};
use spikemap::Error;

// ---------------------------------------------------------------------------
// A plain dense reference: every feature of every point, no truncation
// unless `cutoff` is given (then a feature is zero when |dx| or |dy| exceeds
// it, the rule the fast path documents).

fn dense_phi(bhm: &Bhm, gamma: f64, x: f64, y: f64, cutoff: Option<f64>) -> Vec<f64> {
    let (hx, hy) = bhm.hinge_shape();
    let mut phi = vec![1.0];
    for i in 0..hx {
        for j in 0..hy {
            let (cx, cy) = bhm.hinge_centre(i, j);
            let (dx, dy) = (x - cx, y - cy);
            let keep = cutoff.is_none_or(|r| dx.abs() <= r && dy.abs() <= r);
            phi.push(if keep {
                (-gamma * (dx * dx + dy * dy)).exp()
            } else {
                0.0
            });
        }
    }
    phi
}

/// Full-covariance variational update (mean, precision).
fn dense_full_update(
    mean: &DVector<f64>,
    prec: &DMatrix<f64>,
    phis: &[Vec<f64>],
    y: &[u8],
    iterations: usize,
) -> (DVector<f64>, DMatrix<f64>) {
    let mut h = prec * mean;
    for (n, phi) in phis.iter().enumerate() {
        h += DVector::from_column_slice(phi) * (y[n] as f64 - 0.5);
    }
    let mut xi = vec![1.0; phis.len()];
    let mut out = (mean.clone(), prec.clone());
    for _ in 0..iterations {
        let mut p = prec.clone();
        for (n, phi) in phis.iter().enumerate() {
            let v = DVector::from_column_slice(phi);
            p += &v * v.transpose() * (2.0 * jj_lambda(xi[n]));
        }
        let cov = p.clone().try_inverse().unwrap();
        let mu = &cov * &h;
        for (n, phi) in phis.iter().enumerate() {
            let v = DVector::from_column_slice(phi);
            let m = v.dot(&mu);
            xi[n] = ((v.transpose() * &cov * &v)[0] + m * m).sqrt();
        }
        out = (mu, p);
    }
    out
}

fn random_batch(rng: &mut Rng, bounds: [f64; 4], n: usize) -> (Array2<f64>, Array1<u8>) {
    let pts = Array2::from_shape_fn((n, 2), |(_, c)| {
        if c == 0 {
            rng.uniform_range(bounds[0], bounds[1])
        } else {
            rng.uniform_range(bounds[2], bounds[3])
        }
    });
    // Occupied to the right of a slanted line, so there is structure to learn.
    let labels = Array1::from_shape_fn(n, |i| (pts[[i, 0]] + 0.3 * pts[[i, 1]] > 4.0) as u8);
    (pts, labels)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn max_rel_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / x.abs().max(y.abs()).max(1e-300))
        .fold(0.0, f64::max)
}

fn phis_of(bhm: &Bhm, gamma: f64, pts: &Array2<f64>, cutoff: Option<f64>) -> Vec<Vec<f64>> {
    pts.rows()
        .into_iter()
        .map(|r| dense_phi(bhm, gamma, r[0], r[1], cutoff))
        .collect()
}

// ---------------------------------------------------------------------------

#[test]
fn jaakkola_jordan_lambda_and_probit() {
    assert!((jj_lambda(1.0) - 0.11553).abs() < 5e-6);
    assert!((jj_lambda(1.0) - (0.5f64).tanh() / 4.0).abs() < 1e-15);
    assert_eq!(jj_lambda(0.0), 0.125);
    // Equal to the public code's form (sigmoid(xi) - 1/2) / (2 xi), even,
    // continuous across the series switch, and decreasing.
    for &xi in &[1e-3, 0.3, 1.0, 2.5, 10.0, 100.0] {
        let public = (sigmoid(xi) - 0.5) / (2.0 * xi);
        assert!((jj_lambda(xi) - public).abs() < 1e-12, "xi = {xi}");
        assert_eq!(jj_lambda(-xi), jj_lambda(xi));
    }
    assert!((jj_lambda(0.99e-4) - jj_lambda(1.01e-4)).abs() < 1e-10);
    assert!(jj_lambda(2.0) < jj_lambda(1.0) && jj_lambda(1.0) < jj_lambda(0.5));
    // Probit: no variance = plain sigmoid; variance pulls towards 1/2.
    assert_eq!(probit_probability(0.0, 5.0), 0.5);
    assert!((probit_probability(1.3, 0.0) - sigmoid(1.3)).abs() < 1e-15);
    let k = 1.0 / (1.0 + std::f64::consts::PI * 2.0 / 8.0).sqrt();
    assert!((probit_probability(2.0, 2.0) - sigmoid(2.0 * k)).abs() < 1e-15);
    assert!(probit_probability(2.0, 4.0) < probit_probability(2.0, 1.0));
}

#[test]
fn config_defaults_length_scale_and_layout() {
    let c = BhmConfig::default();
    assert_eq!(
        (
            c.gamma_per_m2,
            c.hinge_spacing_m,
            c.prior_variance,
            c.iterations,
            c.full_covariance
        ),
        (6.0, 1.0, 1e4, 1, false)
    );
    let l = BhmConfig::from_length_scale(6.0);
    assert!((l.gamma_per_m2 - 1.0 / 72.0).abs() < 1e-15);
    assert!((l.length_scale_m() - 6.0).abs() < 1e-12);
    // Non-square world: hinges per axis, at the hinge-cell centres.
    let spec = GridSpec::new([-3.0, 3.0, 10.0, 12.5], 0.5).unwrap();
    let bhm = Bhm::new(spec, BhmConfig::default()).unwrap();
    assert_eq!(bhm.hinge_shape(), (6, 3));
    assert_eq!(bhm.hinge_centre(0, 0), (-2.5, 10.5));
    assert_eq!(bhm.hinge_centre(5, 2), (2.5, 12.5));
    assert_eq!(bhm.n_features(), 19);
    assert_eq!(bhm.memory_bytes(), 2 * 19 * 8);
    // The cut-off radius drops exactly the features below the tolerance.
    let r = bhm.cutoff_radius_m();
    assert!(((-6.0 * r * r).exp() - FEATURE_TOLERANCE).abs() < 1e-18);
    let full = Bhm::new(
        spec,
        BhmConfig {
            full_covariance: true,
            ..BhmConfig::default()
        },
    )
    .unwrap();
    assert_eq!(full.memory_bytes(), (19 * 19 + 19) * 8);
    assert_eq!(full.name(), "bhm");
}

#[test]
fn bad_parameters_are_rejected() {
    let spec = GridSpec::new([0.0, 10.0, 0.0, 10.0], 1.0).unwrap();
    let bad = |c: BhmConfig, name: &str| match Bhm::new(spec, c) {
        Err(Error::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
        other => panic!("expected InvalidParameter({name}), got {other:?}"),
    };
    let d = BhmConfig::default();
    for g in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        bad(
            BhmConfig {
                gamma_per_m2: g,
                ..d
            },
            "gamma_per_m2",
        );
    }
    bad(BhmConfig::from_length_scale(0.0), "gamma_per_m2");
    for s in [0.0, -0.5, f64::NAN] {
        bad(
            BhmConfig {
                hinge_spacing_m: s,
                ..d
            },
            "hinge_spacing_m",
        );
    }
    bad(
        BhmConfig {
            hinge_spacing_m: 1e-4,
            ..d
        },
        "hinge_spacing_m",
    );
    for v in [0.0, -1.0, f64::INFINITY] {
        bad(
            BhmConfig {
                prior_variance: v,
                ..d
            },
            "prior_variance",
        );
    }
    bad(BhmConfig { iterations: 0, ..d }, "iterations");
    // A kernel far wider than the hinge grid's resolution.
    let fine = GridSpec::new([0.0, 2000.0, 0.0, 10.0], 1.0).unwrap();
    assert!(matches!(
        Bhm::new(
            fine,
            BhmConfig {
                gamma_per_m2: 1e-5,
                ..d
            }
        ),
        Err(Error::InvalidParameter {
            name: "gamma_per_m2",
            ..
        })
    ));
    bad(
        BhmConfig {
            iterations: 1_000_000,
            ..d
        },
        "iterations",
    );
    // Full covariance on a 100 m x 100 m world at 1 m: 10^4 hinges, a
    // 800 MB precision matrix: refused with an explanation.
    let big = GridSpec::new([0.0, 100.0, 0.0, 100.0], 1.0).unwrap();
    match Bhm::new(
        big,
        BhmConfig {
            full_covariance: true,
            ..d
        },
    ) {
        Err(Error::InvalidParameter { name, reason }) => {
            assert_eq!(name, "full_covariance");
            assert!(
                reason.contains("MB") && reason.contains("diagonal"),
                "{reason}"
            );
        }
        other => panic!("{other:?}"),
    }
    assert!(Bhm::new(big, d).is_ok());
}

/// A hinge spacing far beyond the world gives one hinge per axis (an axis
/// must not round to none), and that map updates and decodes.
#[test]
fn a_spacing_beyond_the_world_gives_one_hinge_per_axis() {
    let spec = GridSpec::new([0.0, 8.0, 0.0, 8.0], 1.0).unwrap();
    let config = BhmConfig {
        hinge_spacing_m: 1e11,
        ..BhmConfig::default()
    };
    let mut m = Bhm::new(spec, config).unwrap();
    assert_eq!(m.hinge_shape(), (1, 1));
    m.update(array![[2.5, 2.5]].view(), array![1u8].view())
        .unwrap();
    assert!(m.grid().iter().all(|p| (0.0..=1.0).contains(p)));
}

#[test]
fn diagonal_update_equals_dense_reference() {
    // Non-square world, hinges not aligned with the cells, a wide kernel (so
    // each point touches many hinges), two sequential one-iteration updates
    // (xi = 1, so the reference is exact; re-estimated xi depends on the
    // intermediate conjugate-gradient iterates).
    let bounds = [0.0, 7.0, -1.0, 4.0];
    let spec = GridSpec::new(bounds, 0.5).unwrap();
    let gamma = 1.3;
    // (Spacings at which the features overlap enough for the conjugate
    // gradients to run, mean feature sum > 2.5.)
    for (spacing, prior_variance) in [(0.8, 1e4), (0.7, 30.0), (0.5, 5.0)] {
        let config = BhmConfig {
            gamma_per_m2: gamma,
            hinge_spacing_m: spacing,
            prior_variance,
            iterations: 1,
            full_covariance: false,
        };
        let mut bhm = Bhm::new(spec, config).unwrap();
        let d = bhm.n_features();
        let r = bhm.cutoff_radius_m();
        let mut rng = Rng::new(7);
        let l1 = jj_lambda(1.0);
        for _ in 0..2 {
            let (m0, s0) = (bhm.mean(), bhm.variances());
            let (pts, labels) = random_batch(&mut rng, bounds, 60);
            let lab = labels.as_slice().unwrap();
            bhm.update(pts.view(), labels.view()).unwrap();
            let (mean, var) = (bhm.mean(), bhm.variances());
            for cutoff in [Some(r), None] {
                let phis = phis_of(&bhm, gamma, &pts, cutoff);
                // A = Sigma0^-1 + 2 lambda sum phi phi^T, h = Sigma0^-1 mu0 +
                // sum t phi, D = its row-sum diagonal.
                let mut a =
                    DMatrix::from_diagonal(&DVector::from_iterator(d, s0.iter().map(|v| 1.0 / v)));
                let mut h: Vec<f64> = (0..d).map(|i| m0[i] / s0[i]).collect();
                let mut diag: Vec<f64> = (0..d).map(|i| 1.0 / s0[i]).collect();
                for (phi, &y) in phis.iter().zip(lab) {
                    let sum: f64 = phi.iter().sum();
                    let v = DVector::from_column_slice(phi);
                    a += 2.0 * l1 * &v * v.transpose();
                    for i in 0..d {
                        h[i] += (y as f64 - 0.5) * phi[i];
                        diag[i] += 2.0 * l1 * phi[i] * sum;
                    }
                }
                // Variances: the inverse row-sum diagonal (equal up to
                // summation order; untruncated, each dropped feature is
                // below the tolerance).
                let want: Vec<f64> = diag.iter().map(|v| 1.0 / v).collect();
                let tol = if cutoff.is_some() { 1e-12 } else { 1e-8 };
                assert!(
                    max_rel_diff(&var, &want) < tol,
                    "{}",
                    max_rel_diff(&var, &want)
                );
                // Mean: conjugate gradients from the row-sum solution
                // h / D towards the exact mode A^-1 h; their A-norm error
                // only decreases, so the mean is nearer the mode than
                // h / D is (and exactly the mode if they converged).
                let exact = a
                    .clone()
                    .cholesky()
                    .unwrap()
                    .solve(&DVector::from_column_slice(&h));
                let a_err = |w: &DVector<f64>| {
                    let e = w - &exact;
                    (e.transpose() * &a * &e)[0].sqrt()
                };
                let start = DVector::from_iterator(d, (0..d).map(|i| h[i] / diag[i]));
                let w = DVector::from_column_slice(&mean);
                let (e_cg, e_start) = (a_err(&w), a_err(&start));
                assert!(e_cg < 0.5 * e_start, "A-norm error {e_cg} from {e_start}");
            }
        }
        // The grid: probit of the dense logits at the cell centres.
        let (mean, var) = (bhm.mean(), bhm.variances());
        let grid = bhm.grid();
        let (mu_map, sd_map) = (bhm.heatmaps().occupied, bhm.heatmaps().empty);
        for ix in 0..spec.nx() {
            for iy in 0..spec.ny() {
                let (x, y) = spec.cell_centre(ix, iy);
                let phi = dense_phi(&bhm, gamma, x, y, Some(r));
                let mu: f64 = phi.iter().zip(&mean).map(|(p, m)| p * m).sum();
                let v: f64 = phi.iter().zip(&var).map(|(p, s)| p * p * s).sum();
                assert!((mu_map[[ix, iy]] - mu).abs() < 1e-9 * mu.abs().max(1.0));
                assert!((sd_map[[ix, iy]] - v.sqrt()).abs() < 1e-9 * v.sqrt());
                assert!((grid[[ix, iy]] - probit_probability(mu, v)).abs() < 1e-12);
            }
        }
        // Off-grid predictions too (including outside the world).
        let q = array![[0.13, -0.9], [3.3, 2.2], [6.9, 3.99], [8.0, 5.0]];
        let (mu_q, var_q) = bhm.predict_logit(q.view()).unwrap();
        for (k, row) in q.rows().into_iter().enumerate() {
            let phi = dense_phi(&bhm, gamma, row[0], row[1], Some(r));
            let mu: f64 = phi.iter().zip(&mean).map(|(p, m)| p * m).sum();
            let v: f64 = phi.iter().zip(&var).map(|(p, s)| p * p * s).sum();
            assert!(
                (mu_q[k] - mu).abs() < 1e-9 * mu.abs().max(1.0) && (var_q[k] - v).abs() < 1e-9 * v
            );
        }
    }
}

#[test]
fn hinges_beyond_the_kernels_reach_leave_points_without_features() {
    // gamma 6 reaches ~2.2 m; hinges 10 m apart leave most points with no
    // hinge in reach on one axis or both (the chunks' boxes are built from
    // the others). Few features per point: no conjugate gradients, so the
    // mean is the row-sum solution h / D and the variances 1 / D.
    let bounds = [0.0, 61.0, 0.0, 41.0];
    let spec = GridSpec::new(bounds, 1.0).unwrap();
    let gamma = 6.0;
    let config = BhmConfig {
        gamma_per_m2: gamma,
        hinge_spacing_m: 10.0,
        prior_variance: 10.0,
        iterations: 1,
        full_covariance: false,
    };
    let mut bhm = Bhm::new(spec, config).unwrap();
    let (d, r) = (bhm.n_features(), bhm.cutoff_radius_m());
    let l1 = jj_lambda(1.0);
    let mut rng = Rng::new(29);
    for _ in 0..2 {
        let (m0, s0) = (bhm.mean(), bhm.variances());
        // Far from the first hinges, so that the box of those that are
        // reached does not start at hinge 0 (a point that reaches none has
        // an empty span at 0).
        let (pts, labels) = random_batch(&mut rng, [32.0, 61.0, 22.0, 41.0], 2000);
        let phis = phis_of(&bhm, gamma, &pts, Some(r));
        let none = phis.iter().filter(|phi| phi[1..].iter().all(|&v| v == 0.0));
        assert!(none.count() > 1000, "most points reach no hinge");
        bhm.update(pts.view(), labels.view()).unwrap();
        let mut h: Vec<f64> = (0..d).map(|i| m0[i] / s0[i]).collect();
        let mut diag: Vec<f64> = (0..d).map(|i| 1.0 / s0[i]).collect();
        for (phi, &y) in phis.iter().zip(labels.iter()) {
            let sum: f64 = phi.iter().sum();
            for i in 0..d {
                h[i] += (y as f64 - 0.5) * phi[i];
                diag[i] += 2.0 * l1 * phi[i] * sum;
            }
        }
        let var: Vec<f64> = diag.iter().map(|v| 1.0 / v).collect();
        let mean: Vec<f64> = h.iter().zip(&diag).map(|(h, v)| h / v).collect();
        assert!(max_rel_diff(&bhm.variances(), &var) < 1e-12);
        assert!(
            max_abs_diff(&bhm.mean(), &mean)
                < 1e-12 * mean.iter().fold(1.0f64, |a, m| a.max(m.abs()))
        );
    }
    assert!(bhm.grid().iter().all(|p| p.is_finite()));
}

fn tiny_full(iterations: usize) -> (GridSpec, BhmConfig) {
    let spec = GridSpec::new([0.0, 4.0, 0.0, 3.0], 0.5).unwrap();
    let config = BhmConfig {
        gamma_per_m2: 1.5,
        hinge_spacing_m: 1.0,
        prior_variance: 100.0,
        iterations,
        full_covariance: true,
    };
    (spec, config)
}

#[test]
fn full_covariance_equals_dense_reference() {
    // The tiny world (every hinge pair coupled) and a wider one where the
    // precision is banded (half-bandwidth 21 of 48 hinges at gamma 6).
    let wide = (
        GridSpec::new([0.0, 8.0, 0.0, 6.0], 1.0).unwrap(),
        BhmConfig {
            iterations: 2,
            full_covariance: true,
            ..BhmConfig::default()
        },
    );
    for (spec, config) in [tiny_full(3), wide] {
        let [x0, x1, y0, y1] = spec.bounds();
        let mut bhm = Bhm::new(spec, config).unwrap();
        let d = bhm.n_features();
        let r = bhm.cutoff_radius_m();
        let mut mean = DVector::zeros(d);
        let mut prec = DMatrix::from_diagonal_element(d, d, 1.0 / config.prior_variance);
        let mut rng = Rng::new(3);
        for _ in 0..2 {
            let (pts, labels) = random_batch(&mut rng, [x0, x1, y0, y1], 40);
            bhm.update(pts.view(), labels.view()).unwrap();
            let phis = phis_of(&bhm, config.gamma_per_m2, &pts, Some(r));
            let lab = labels.as_slice().unwrap();
            (mean, prec) = dense_full_update(&mean, &prec, &phis, lab, config.iterations);
        }
        let scale = mean.amax().max(1.0);
        assert!(max_abs_diff(&bhm.mean(), mean.as_slice()) < 1e-8 * scale);
        let p = bhm.precision_matrix().unwrap();
        let dense_p = Array2::from_shape_fn((d, d), |(i, j)| prec[(i, j)]);
        assert!(max_abs_diff(p.as_slice().unwrap(), dense_p.as_slice().unwrap()) < 1e-9);
        // Predictive variance at the cells: phi^T Sigma phi.
        let cov = prec.try_inverse().unwrap();
        let h = bhm.heatmaps();
        for ix in 0..spec.nx() {
            for iy in 0..spec.ny() {
                let (x, y) = spec.cell_centre(ix, iy);
                let v = DVector::from_vec(dense_phi(&bhm, config.gamma_per_m2, x, y, Some(r)));
                let var = (v.transpose() * &cov * &v)[0];
                assert!((h.occupied[[ix, iy]] - v.dot(&mean)).abs() < 1e-8 * scale);
                assert!((h.empty[[ix, iy]] - var.sqrt()).abs() < 1e-8 * var.sqrt().max(1.0));
            }
        }
        let var = bhm.variances();
        assert!(max_rel_diff(&var, cov.diagonal().as_slice()) < 1e-8);
    }
}

#[test]
fn sequential_one_iteration_updates_equal_the_batch_posterior() {
    let mut rng = Rng::new(11);
    let (pts, labels) = random_batch(&mut rng, [0.0, 4.0, 0.0, 3.0], 90);
    for full in [true, false] {
        let (spec, mut config) = tiny_full(1);
        config.full_covariance = full;
        let mut batch = Bhm::new(spec, config).unwrap();
        batch.update(pts.view(), labels.view()).unwrap();
        let mut seq = Bhm::new(spec, config).unwrap();
        for k in 0..3 {
            let rows = ndarray::s![k * 30..(k + 1) * 30, ..];
            seq.update(
                pts.slice(rows),
                labels.slice(ndarray::s![k * 30..(k + 1) * 30]),
            )
            .unwrap();
        }
        // Precisions add up in both; the diagonal posterior's mean forgets
        // the correlations between updates, so only the full one's mean
        // is the batch mean.
        if full {
            assert!(max_abs_diff(&seq.mean(), &batch.mean()) < 1e-9);
        }
        assert!(max_rel_diff(&seq.variances(), &batch.variances()) < 1e-11);
        if full {
            let (a, b) = (
                seq.precision_matrix().unwrap(),
                batch.precision_matrix().unwrap(),
            );
            assert!(max_abs_diff(a.as_slice().unwrap(), b.as_slice().unwrap()) < 1e-11);
        }
        // Several iterations re-estimate xi, so the data are no longer
        // weighed the same: the posterior moves.
        let mut it3 = Bhm::new(
            spec,
            BhmConfig {
                iterations: 3,
                ..config
            },
        )
        .unwrap();
        it3.update(pts.view(), labels.view()).unwrap();
        assert!(max_abs_diff(&it3.mean(), &batch.mean()) > 1e-3);
    }
}

#[test]
fn predictive_variance_shrinks_where_data_arrived() {
    for full in [true, false] {
        let (spec, mut config) = tiny_full(2);
        config.full_covariance = full;
        let mut bhm = Bhm::new(spec, config).unwrap();
        let probe = array![[1.0, 1.0], [3.6, 2.6]];
        let (_, before) = bhm.predict_logit(probe.view()).unwrap();
        assert_eq!(bhm.grid(), Array2::from_elem(spec.shape(), 0.5));
        // Data only near (1, 1).
        let pts = array![[0.9, 1.0], [1.1, 0.9], [1.0, 1.2], [0.8, 0.8]];
        bhm.update(pts.view(), array![1u8, 1, 1, 0].view()).unwrap();
        let (mu, after) = bhm.predict_logit(probe.view()).unwrap();
        assert!(
            after[0] < 0.5 * before[0],
            "full = {full}: {before} -> {after}"
        );
        // Far from the data the hinge weights learn nothing: the variance
        // drops only by the shared bias's share (about half of it here).
        assert!(
            after[1] > 0.4 * before[1],
            "full = {full}: {before} -> {after}"
        );
        assert!(after[1] > 5.0 * after[0]);
        assert!(mu[0] > 0.0);
        let g = bhm.grid();
        assert!(g[[2, 2]] > 0.5);
        assert!(g.iter().all(|&p| (0.0..=1.0).contains(&p)));
    }
}

fn drive_scans(n_rays: usize, range: f64, interpolation: usize) -> (Scene, GridSpec, Vec<Scan>) {
    let scene = Scene::standard();
    let spec = GridSpec::new(scene.bounds, 1.0).unwrap();
    let mut rng = Rng::new(1);
    let scans = Scene::standard_drive()
        .into_iter()
        .map(|p| {
            scene
                .simulate_scan(p, n_rays, range, interpolation, 0.01, &mut rng)
                .unwrap()
        })
        .collect();
    (scene, spec, scans)
}

fn observed_auc(bhm: &mut Bhm, scene: &Scene, scans: &[Scan]) -> f64 {
    let spec = *bhm.grid_spec();
    for s in scans {
        bhm.update_scan(s).unwrap();
    }
    let grid = bhm.grid();
    let truth = scene.ground_truth(&spec);
    let seen = Scene::observed_cells(&spec, scans);
    let (mut scores, mut labels) = (Vec::new(), Vec::new());
    for ((g, t), s) in grid.iter().zip(&truth).zip(&seen) {
        if *s {
            scores.push(*g);
            labels.push(*t == 1);
        }
    }
    roc_auc(&scores, &labels).unwrap()
}

#[test]
fn standard_scene_is_mapped_accurately() {
    let (scene, spec, scans) = drive_scans(180, 12.0, 10);
    let run = |c: BhmConfig| observed_auc(&mut Bhm::new(spec, c).unwrap(), &scene, &scans);
    let d = BhmConfig::default();
    // Defaults (the paper's MarsExplorer reading: gamma 6, 1 m hinges).
    let diag = run(d);
    // Full covariance at the same settings (1600 hinges: the structured
    // factorisation keeps this fast).
    let full = run(BhmConfig {
        full_covariance: true,
        ..d
    });
    // Coarser hinges (2 m, gamma scaled to keep gamma s^2 = 6).
    let diag_coarse = run(BhmConfig {
        gamma_per_m2: 1.5,
        hinge_spacing_m: 2.0,
        ..d
    });
    let diag_3 = run(BhmConfig { iterations: 3, ..d });
    // The race-car reading "length scale 6 m" (gamma = 1/72): very smooth.
    let ls6 = run(BhmConfig::from_length_scale(6.0));
    eprintln!(
        "BHM AUC on observed cells: diag default {diag:.4}, diag 3 iterations {diag_3:.4}, \
         diag 2 m {diag_coarse:.4}, full {full:.4}, length scale 6 m (diag) {ls6:.4}"
    );
    assert!(diag >= 0.95, "{diag}");
    assert!(diag_3 >= 0.95, "{diag_3}");
    assert!(full >= 0.95, "{full}");
    assert!(diag_coarse >= 0.9, "{diag_coarse}");
    // A 6 m kernel on this scene's 1-2 m walls (see BENCHMARKS.md): the
    // diagonal's conjugate gradients stop short of the full mode, near
    // chance; what is checked is that the grid still marks walls (the
    // saturated grid of the public code's diagonal marked none).
    let mut bhm = Bhm::new(spec, BhmConfig::from_length_scale(6.0)).unwrap();
    for s in &scans {
        bhm.update_scan(s).unwrap();
    }
    let (g, truth, seen) = (
        bhm.grid(),
        scene.ground_truth(&spec),
        Scene::observed_cells(&spec, &scans),
    );
    let walls: Vec<f64> = g
        .iter()
        .zip(&truth)
        .zip(&seen)
        .filter(|((_, &t), &s)| s && t == 1)
        .map(|((&p, _), _)| p)
        .collect();
    let marked = walls.iter().filter(|&&p| p > 0.5).count() as f64 / walls.len() as f64;
    eprintln!("length scale 6 m (diag): {marked:.3} of observed walls marked");
    assert!(marked > 0.2, "{marked} ({ls6})");
}

/// `update_scan` (the scan's points built in reused buffers) is `update` of
/// `scan.points()`, bit for bit, over a sequence of scans of different
/// sizes.
#[test]
fn update_scan_equals_update_of_the_scan_points() {
    let (spec, mars) = workloads::mars_explorer();
    let (_, race) = workloads::race_car();
    let mut by_scan = Bhm::new(spec, BhmConfig::default()).unwrap();
    let mut by_points = by_scan.clone();
    for scan in [&mars, &race, &mars] {
        let a = by_scan.update_scan(scan).unwrap();
        let (p, l) = scan.points();
        let b = by_points.update(p.view(), l.view()).unwrap();
        assert_eq!(
            (a.accepted, a.dropped_outside),
            (b.accepted, b.dropped_outside)
        );
        assert_eq!(by_scan.mean(), by_points.mean());
        assert_eq!(by_scan.variances(), by_points.variances());
    }
}

/// Points in any memory layout (a column-major copy, every other row of a
/// larger array) give the same posterior as the contiguous batch, bit for
/// bit.
#[test]
fn points_in_any_layout_update_the_same() {
    let (spec, scan) = workloads::race_car();
    let (p, l) = scan.points();
    let mut contiguous = Bhm::new(spec, BhmConfig::default()).unwrap();
    contiguous.update(p.view(), l.view()).unwrap();
    let column_major = {
        let mut f = Array2::zeros(ndarray::ShapeBuilder::f(p.raw_dim()));
        f.assign(&p);
        f
    };
    let mut doubled = Array2::zeros((2 * p.nrows(), 2));
    doubled.slice_mut(ndarray::s![..;2, ..]).assign(&p);
    for view in [column_major.view(), doubled.slice(ndarray::s![..;2, ..])] {
        assert!(view.as_slice().is_none());
        let mut other = Bhm::new(spec, BhmConfig::default()).unwrap();
        other.update(view, l.view()).unwrap();
        assert_eq!(other.mean(), contiguous.mean());
        assert_eq!(other.variances(), contiguous.variances());
    }
}

#[test]
fn bad_input_leaves_the_state_unchanged() {
    let (spec, scan) = workloads::mars_explorer();
    let mut bhm = Bhm::new(spec, BhmConfig::default()).unwrap();
    bhm.update_scan(&scan).unwrap();
    let outside = array![[-1.0, 3.0], [50.0, 50.0], [3.0, 3.0]];
    let rep = bhm
        .update(outside.view(), array![1u8, 0, 1].view())
        .unwrap();
    assert_eq!((rep.accepted, rep.dropped_outside), (1, 2));
    assert_eq!(bhm.dropped_points(), 2);
    let before = (bhm.grid(), bhm.mean(), bhm.variances());
    let pts = array![[1.0, 2.0], [3.0, 4.0]];
    let errs = [
        bhm.update(Array2::<f64>::zeros((2, 3)).view(), array![1u8, 0].view()),
        bhm.update(pts.view(), array![1u8].view()),
        bhm.update(
            array![[1.0, f64::NAN], [3.0, 4.0]].view(),
            array![1u8, 0].view(),
        ),
        bhm.update(pts.view(), array![1u8, 3].view()),
    ];
    assert!(matches!(errs[0], Err(Error::Shape(_))));
    assert!(matches!(errs[1], Err(Error::Shape(_))));
    assert!(matches!(errs[2], Err(Error::NonFinite { count: 1, .. })));
    assert!(matches!(errs[3], Err(Error::InvalidLabel { index: 1, .. })));
    assert_eq!((bhm.grid(), bhm.mean(), bhm.variances()), before);
    assert_eq!(bhm.dropped_points(), 2);
    assert!(matches!(
        bhm.predict_logit(Array2::<f64>::zeros((1, 3)).view()),
        Err(Error::Shape(_))
    ));
    assert!(matches!(
        bhm.predict_logit(array![[f64::INFINITY, 0.0]].view()),
        Err(Error::NonFinite { .. })
    ));
    // An empty batch changes nothing.
    bhm.update(
        Array2::<f64>::zeros((0, 2)).view(),
        Array1::<u8>::zeros(0).view(),
    )
    .unwrap();
    assert_eq!(bhm.mean(), before.1);
    bhm.reset();
    assert_eq!(bhm.grid(), Array2::from_elem(spec.shape(), 0.5));
    assert_eq!(bhm.dropped_points(), 0);
    assert!(bhm.variances().iter().all(|&v| v == 1e4));
}

fn saved(bhm: &Bhm) -> Vec<u8> {
    let mut out = Vec::new();
    bhm.save(&mut out).unwrap();
    out
}

#[test]
fn save_load_round_trip_and_rejection() {
    let (spec, scan) = workloads::mars_explorer();
    for config in [
        BhmConfig::default(),
        BhmConfig {
            gamma_per_m2: 1.5,
            hinge_spacing_m: 2.0,
            iterations: 2,
            full_covariance: true,
            ..BhmConfig::default()
        },
    ] {
        let mut bhm = Bhm::new(spec, config).unwrap();
        bhm.update_scan(&scan).unwrap();
        bhm.update(array![[-5.0, 1.0]].view(), array![1u8].view())
            .unwrap();
        let bytes = saved(&bhm);
        let mut back = Bhm::load(&mut bytes.as_slice()).unwrap();
        assert_eq!(back.config(), &config);
        assert_eq!(back.dropped_points(), 1);
        assert_eq!(back.mean(), bhm.mean());
        assert_eq!(back.grid(), bhm.grid());
        assert_eq!(saved(&back), bytes);
        // Continuing from the loaded state equals continuing the original.
        bhm.update_scan(&scan).unwrap();
        back.update_scan(&scan).unwrap();
        assert_eq!(back.grid(), bhm.grid());

        // Corrupt, truncated, foreign.
        let mut flipped = bytes.clone();
        let mid = bytes.len() / 2;
        flipped[mid] ^= 0x10;
        for bad in [&flipped[..], &bytes[..bytes.len() - 5], b"not a state file"] {
            assert!(matches!(
                Bhm::load(&mut &bad[..]),
                Err(Error::StateFormat(_))
            ));
        }
    }
    // A well-formed file of another kind.
    let mut other = Vec::new();
    StateWriter::new()
        .u64(1)
        .finish("VsaOgm", 1, &mut other)
        .unwrap();
    assert!(
        matches!(Bhm::load(&mut other.as_slice()), Err(Error::StateFormat(m)) if m.contains("VsaOgm"))
    );
    // Well-formed Bhm files with inconsistent contents.
    let craft = |d_mean: usize, var: f64, gamma: f64| {
        let mut w = StateWriter::new();
        for b in [0.0, 4.0, 0.0, 4.0, 1.0] {
            w.f64(b);
        }
        w.f64(gamma).f64(1.0).f64(1e4).u64(1).u64(0).u64(0);
        w.f64s(&vec![0.0; d_mean]).f64s(&[var; 17]);
        let mut out = Vec::new();
        w.finish("Bhm", 1, &mut out).unwrap();
        out
    };
    assert!(Bhm::load(&mut craft(17, 1e4, 6.0).as_slice()).is_ok());
    for (bytes, what) in [
        (craft(16, 1e4, 6.0), "mean length"),
        (craft(17, -1.0, 6.0), "variances"),
        (craft(17, 1e4, -6.0), "gamma"),
    ] {
        match Bhm::load(&mut bytes.as_slice()) {
            Err(Error::StateFormat(m)) => assert!(m.contains(what), "{m}"),
            other => panic!("{what}: {other:?}"),
        }
    }
    // Full covariance: a precision the features cannot produce (coupling
    // hinges further apart than any support) or one that is not positive
    // definite.
    let craft_full = |entry: f64, diag: f64| {
        let mut w = StateWriter::new();
        for b in [0.0, 8.0, 0.0, 2.0, 1.0] {
            w.f64(b);
        }
        w.f64(6.0).f64(1.0).f64(1e4).u64(1).u64(1).u64(0);
        let d = 17;
        let mut p = vec![0.0; d * d];
        for i in 0..d {
            p[i * d + i] = diag;
        }
        // Hinges (0, 0) and (7, 1): feature indices 1 and 16.
        p[d + 16] = entry;
        p[16 * d + 1] = entry;
        w.f64s(&vec![0.0; d]).f64s(&p);
        let mut out = Vec::new();
        w.finish("Bhm", 1, &mut out).unwrap();
        out
    };
    let ok = Bhm::load(&mut craft_full(0.0, 1e-4).as_slice()).unwrap();
    assert_eq!(ok.hinge_shape(), (8, 2));
    for (bytes, what) in [
        (craft_full(1e-6, 1e-4), "band"),
        (craft_full(0.0, -1e-4), "positive definite"),
    ] {
        match Bhm::load(&mut bytes.as_slice()) {
            Err(Error::StateFormat(m)) => assert!(m.contains(what), "{m}"),
            other => panic!("{what}: {other:?}"),
        }
    }
}

#[test]
fn results_are_bitwise_identical_at_one_and_two_threads() {
    let (spec, scan) = workloads::race_car();
    let (all_pts, all_labels) = scan.points();
    // The paper's 6 m kernel (supports of 77 x 77 hinges: the matrix
    // products) on the first 9000 points, the narrow defaults on all.
    let wide = BhmConfig::from_length_scale(6.0);
    let run = |threads: usize, config: BhmConfig| {
        let n = if config == wide {
            9000
        } else {
            all_labels.len()
        };
        let pts = all_pts.slice(ndarray::s![..n, ..]);
        let labels = all_labels.slice(ndarray::s![..n]);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut bhm = Bhm::new(spec, config).unwrap();
            bhm.update(pts.view(), labels.view()).unwrap();
            bhm.update(pts.view(), labels.view()).unwrap();
            (bhm.grid(), bhm.mean(), bhm.variances())
        })
    };
    for config in [
        BhmConfig::default(),
        BhmConfig {
            iterations: 2,
            ..BhmConfig::default()
        },
        wide,
    ] {
        let one = run(1, config);
        assert_eq!(one, run(2, config));
        assert_eq!(one, run(1, config));
        // A graded grid (not a constant one).
        let lo = one.0.iter().copied().fold(1.0, f64::min);
        let hi = one.0.iter().copied().fold(0.0, f64::max);
        assert!(hi - lo > 0.1, "grid in [{lo}, {hi}]");
    }
}

// ---------------------------------------------------------------------------
// The paper's race-car setting (length scale 6 m on 1 m hinges) on LiDAR
// drives over race tracks.

mod racecar_drive {
    use super::*;
    use spikemap::envs::racecar::*;
    use spikemap::geometry::{scan_to_points, AngleConvention};
    use std::path::PathBuf;

    /// Steers towards the farthest beam ahead, away from the nearer wall.
    fn driver(car: &RaceCar) -> f64 {
        let (mut best, mut best_a) = (0.0, 0.0);
        let (mut left, mut right) = (f64::INFINITY, f64::INFINITY);
        for (&r, &a) in car.ranges().iter().zip(car.lidar().angles()) {
            if a.abs() < 0.7 && r > best {
                best = r;
                best_a = a;
            }
            if (0.6..2.0).contains(&a) {
                left = left.min(r);
            }
            if (-2.0..-0.6).contains(&a) {
                right = right.min(r);
            }
        }
        let want = 0.4 * best_a + 0.6 * (left - right) / (left + right);
        (-want / 0.21).clamp(-1.0, 1.0)
    }

    /// `scans` scans of 1080 beams (M = 20 free points per ray, 5 % range
    /// noise: the env's defaults), one every `every` physics steps of a
    /// simple driver (restarting at random spots after a crash), with the
    /// world the Python env maps (the drivable
    /// bounds plus 1 m, on 1 m cells) and the ground truth per cell
    /// (occupied = cell centre not drivable).
    pub fn drive(track: Track, scans: usize, every: usize) -> (GridSpec, Vec<Scan>, Vec<bool>) {
        let [x0, x1, y0, y1] = track.drivable_bounds_m();
        let bounds = [
            (x0 - 1.0).floor(),
            (x1 + 1.0).ceil(),
            (y0 - 1.0).floor(),
            (y1 + 1.0).ceil(),
        ];
        let spec = GridSpec::new(bounds, 1.0).unwrap();
        let mut car = RaceCar::new(
            track,
            VehicleParams::default(),
            LidarParams::default(),
            RaceCarConfig::default(),
            3,
        )
        .unwrap();
        let mut out = Vec::new();
        let max_range = car.lidar().params().max_range_m;
        let mut step = 0;
        while out.len() < scans {
            step += 1;
            assert!(step < 100 * scans * every, "the drive makes no progress");
            let o = car.step(driver(&car), 0.3).unwrap();
            if o.terminated || o.truncated {
                // (A crash or a finished lap: go on from a random start.)
                car.reset(Some(step as u64), StartMode::Random).unwrap();
                continue;
            }
            if step % every == 0 {
                let scan = scan_to_points(
                    car.ranges(),
                    car.lidar().angles(),
                    max_range,
                    20,
                    car.sensor_pose(),
                    AngleConvention::Standard,
                )
                .unwrap();
                out.push(scan);
            }
        }
        let (nx, ny) = spec.shape();
        let track = car.track();
        let truth = (0..nx * ny)
            .map(|c| {
                let (x, y) = spec.cell_centre(c / ny, c % ny);
                !track.is_drivable(x, y)
            })
            .collect();
        (spec, out, truth)
    }

    /// The cells (`[ix, iy]` row-major) that received a scan point.
    pub fn seen_cells(spec: &GridSpec, scans: &[Scan]) -> Vec<bool> {
        let ny = spec.ny();
        let mut seen = vec![false; spec.nx() * ny];
        for s in scans {
            let (pts, _) = s.points();
            for r in pts.rows() {
                if let Some((ix, iy)) = spec.cell_of(r[0], r[1]) {
                    seen[ix * ny + iy] = true;
                }
            }
        }
        seen
    }

    /// ROC AUC of the grid on the cells that received a scan point.
    pub fn observed_auc(
        grid: &Array2<f64>,
        spec: &GridSpec,
        scans: &[Scan],
        truth: &[bool],
    ) -> f64 {
        let seen = seen_cells(spec, scans);
        let (mut scores, mut labels) = (Vec::new(), Vec::new());
        for (c, g) in grid.iter().enumerate() {
            if seen[c] {
                scores.push(*g);
                labels.push(truth[c]);
            }
        }
        roc_auc(&scores, &labels).unwrap()
    }

    /// Maps `scans` with `config`; returns the grid's AUC on observed cells
    /// and the share of the observed occupied cells it marks occupied
    /// (`p > 0.5`; 0 for the saturated, empty grid of the public code's
    /// diagonal).
    pub fn map(config: BhmConfig, spec: GridSpec, scans: &[Scan], truth: &[bool]) -> (f64, f64) {
        let mut bhm = Bhm::new(spec, config).unwrap();
        for s in scans {
            bhm.update_scan(s).unwrap();
        }
        let grid = bhm.grid();
        let seen = seen_cells(&spec, scans);
        let walls: Vec<f64> = (0..grid.len())
            .filter(|&c| seen[c] && truth[c])
            .map(|c| grid.as_slice().unwrap()[c])
            .collect();
        let marked = walls.iter().filter(|&&p| p > 0.5).count() as f64 / walls.len() as f64;
        (observed_auc(&grid, &spec, scans, truth), marked)
    }

    pub fn tracks_dir() -> Option<PathBuf> {
        let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/tracks");
        d.is_dir().then_some(d)
    }
}

/// Scans of a drive (one every `DRIVE_EVERY` physics steps): enough of
/// the track that the evaluation holds walls as well as free cells (20
/// scans 10 steps apart saw 36 cells of treitlstrasse, 2 of them walls,
/// which made its AUC a coin of two cells).
const DRIVE_SCANS: usize = 40;
const DRIVE_EVERY: usize = 200;

/// The race-car kernel (6 m) diagonal and full (3 m hinges) on `track`:
/// `(diagonal AUC, walls marked, full AUC)`, after checking that the
/// drive's observed cells hold enough walls and free cells to score.
fn race_car_setting_on(name: &str, track: spikemap::envs::racecar::Track) -> (f64, f64, f64) {
    let (spec, scans, truth) = racecar_drive::drive(track, DRIVE_SCANS, DRIVE_EVERY);
    let seen = racecar_drive::seen_cells(&spec, &scans);
    let walls = (0..seen.len()).filter(|&c| seen[c] && truth[c]).count();
    let free = (0..seen.len()).filter(|&c| seen[c] && !truth[c]).count();
    assert!(
        walls >= 15 && free >= 50,
        "{name}: {walls} walls, {free} free cells observed"
    );
    let ls6 = BhmConfig::from_length_scale(6.0);
    let (auc, marked) = racecar_drive::map(ls6, spec, &scans, &truth);
    // Full covariance with the same kernel on 3 m hinges (on 1 m hinges its
    // dense precision costs ~1e10 multiply-adds per scan).
    let full = BhmConfig {
        hinge_spacing_m: 3.0,
        full_covariance: true,
        ..ls6
    };
    let (auc_full, marked_full) = racecar_drive::map(full, spec, &scans, &truth);
    eprintln!(
        "{name} ({walls} wall, {free} free cells observed), length scale 6 m: diagonal AUC \
         {auc:.4} ({marked:.3} of observed walls marked), full (3 m hinges) AUC {auc_full:.4} \
         ({marked_full:.3} marked)"
    );
    (auc, marked, auc_full)
}

/// Recorded in BENCHMARKS.md. The public code's diagonal put every cell at
/// ~1e-266 here (none marked); this one does not saturate, but with a 6 m
/// kernel it does not separate a 2 m track's walls from its free cells
/// either (AUC near 0.5): the goal of 0.9 is not met by it.
#[test]
fn race_car_setting_does_not_saturate_on_the_procedural_track() {
    use spikemap::envs::racecar::{procedural, ProceduralParams};
    let track = procedural::generate(0, &ProceduralParams::default()).unwrap();
    let (_auc, marked, auc_full) = race_car_setting_on("procedural-0", track);
    assert!(marked > 0.2, "walls marked: {marked}");
    assert!(auc_full >= 0.8, "{auc_full}");
}

#[test]
fn race_car_setting_maps_the_real_tracks() {
    let Some(dir) = racecar_drive::tracks_dir() else {
        eprintln!("skipped: ../shared/data/tracks not found");
        return;
    };
    use spikemap::envs::racecar::mapfile;
    for name in ["austria", "treitlstrasse"] {
        let track = mapfile::load_map_yaml(
            &dir.join(format!("{name}.yaml")),
            spikemap::geometry::Pose::new(0.0, 0.0, 0.0),
        )
        .unwrap();
        let (_auc, marked, auc_full) = race_car_setting_on(name, track);
        assert!(marked > 0.2, "{name}: walls marked {marked}");
        assert!(auc_full >= 0.8, "{name}: {auc_full}");
    }
}

/// Prints the "Kernel width against posterior" table of BENCHMARKS.md
/// (BHM at the race-car setting): observed-cell ROC AUC after the drive, per kernel and
/// posterior, on the procedural track and (when `../shared` is there) two
/// real ones. A measurement, not a check (minutes):
/// `cargo test --release --test bhm race_car_auc_by_kernel -- --ignored --nocapture`
#[test]
#[ignore]
fn race_car_auc_by_kernel() {
    use spikemap::envs::racecar::{mapfile, procedural, ProceduralParams};
    let mut tracks = vec![(
        "procedural-0".to_string(),
        procedural::generate(0, &ProceduralParams::default()).unwrap(),
    )];
    if let Some(dir) = racecar_drive::tracks_dir() {
        for name in ["austria", "treitlstrasse"] {
            let path = dir.join(format!("{name}.yaml"));
            let origin = spikemap::geometry::Pose::new(0.0, 0.0, 0.0);
            tracks.push((
                name.to_string(),
                mapfile::load_map_yaml(&path, origin).unwrap(),
            ));
        }
    }
    let full3 = |l: f64| BhmConfig {
        hinge_spacing_m: 3.0,
        full_covariance: true,
        ..BhmConfig::from_length_scale(l)
    };
    let configs = [
        (
            "diagonal, gamma 6 (l 0.29 m), 1 m hinges",
            BhmConfig::default(),
        ),
        (
            "diagonal, l 0.5 m, 1 m hinges",
            BhmConfig::from_length_scale(0.5),
        ),
        (
            "diagonal, l 1 m, 1 m hinges",
            BhmConfig::from_length_scale(1.0),
        ),
        (
            "diagonal, l 2 m, 1 m hinges",
            BhmConfig::from_length_scale(2.0),
        ),
        (
            "diagonal, l 6 m, 1 m hinges",
            BhmConfig::from_length_scale(6.0),
        ),
        ("full, l 2 m, 3 m hinges", full3(2.0)),
        ("full, l 6 m, 3 m hinges", full3(6.0)),
    ];
    println!("| track | posterior, kernel | AUC | walls marked | ms / scan |");
    println!("|---|---|---|---|---|");
    for (name, track) in tracks {
        let (spec, scans, truth) = racecar_drive::drive(track, DRIVE_SCANS, DRIVE_EVERY);
        for (label, cfg) in configs {
            let t0 = std::time::Instant::now();
            let (auc, marked) = racecar_drive::map(cfg, spec, &scans, &truth);
            let ms = t0.elapsed().as_secs_f64() * 1e3 / scans.len() as f64;
            println!("| {name} | {label} | {auc:.4} | {marked:.3} | {ms:.1} |");
        }
    }
}
