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

struct Dense {
    mean: Vec<f64>,
    var: Vec<f64>,
}

/// Diagonal variational update, as in the docs: fixed prior, xi = 1 in the
/// first iteration, re-estimated from the current posterior afterwards.
fn dense_diag_update(prior: &Dense, phis: &[Vec<f64>], y: &[u8], iterations: usize) -> Dense {
    let d = prior.mean.len();
    let mut xi = vec![1.0; phis.len()];
    let mut post = Dense {
        mean: prior.mean.clone(),
        var: prior.var.clone(),
    };
    for _ in 0..iterations {
        for k in 0..d {
            let mut a = 0.0;
            let mut b = 0.0;
            for (n, phi) in phis.iter().enumerate() {
                a += jj_lambda(xi[n]) * phi[k] * phi[k];
                b += (y[n] as f64 - 0.5) * phi[k];
            }
            post.var[k] = 1.0 / (1.0 / prior.var[k] + 2.0 * a);
            post.mean[k] = post.var[k] * (prior.mean[k] / prior.var[k] + b);
        }
        for (n, phi) in phis.iter().enumerate() {
            let mu: f64 = phi.iter().zip(&post.mean).map(|(p, m)| p * m).sum();
            let s: f64 = phi.iter().zip(&post.var).map(|(p, v)| p * p * v).sum();
            xi[n] = (s + mu * mu).sqrt();
        }
    }
    post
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

#[test]
fn diagonal_update_equals_dense_reference() {
    // Non-square world, hinges not aligned with the cells, a wide kernel (so
    // each point touches many hinges) and several iterations (so xi is
    // re-estimated), two sequential updates.
    let bounds = [0.0, 7.0, -1.0, 4.0];
    let spec = GridSpec::new(bounds, 0.5).unwrap();
    let gamma = 1.3;
    for (spacing, prior_variance, iterations) in [(0.8, 1e4, 3), (1.0, 30.0, 1), (0.5, 5.0, 4)] {
        let config = BhmConfig {
            gamma_per_m2: gamma,
            hinge_spacing_m: spacing,
            prior_variance,
            iterations,
            full_covariance: false,
        };
        let mut bhm = Bhm::new(spec, config).unwrap();
        let d = bhm.n_features();
        let r = bhm.cutoff_radius_m();
        let mut rng = Rng::new(7);
        let mut cut = Dense {
            mean: vec![0.0; d],
            var: vec![prior_variance; d],
        };
        let mut exact = Dense {
            mean: vec![0.0; d],
            var: vec![prior_variance; d],
        };
        let mut n_total = 0;
        for _ in 0..2 {
            let (pts, labels) = random_batch(&mut rng, bounds, 60);
            n_total += 60;
            let lab = labels.as_slice().unwrap();
            bhm.update(pts.view(), labels.view()).unwrap();
            cut = dense_diag_update(&cut, &phis_of(&bhm, gamma, &pts, Some(r)), lab, iterations);
            exact = dense_diag_update(&exact, &phis_of(&bhm, gamma, &pts, None), lab, iterations);
        }
        let (mean, var) = (bhm.mean(), bhm.variances());
        // Same truncation rule: equal up to summation order.
        assert!(
            max_abs_diff(&mean, &cut.mean) < 1e-10,
            "{}",
            max_abs_diff(&mean, &cut.mean)
        );
        assert!(max_rel_diff(&var, &cut.var) < 1e-12);
        // Untruncated: each dropped feature is < tol, and a weight's mean moves
        // by at most prior_variance * tol / 2 per point (the prior variance
        // amplifies weak evidence where data barely reach).
        let bound = prior_variance * FEATURE_TOLERANCE * n_total as f64;
        assert!(max_abs_diff(&mean, &exact.mean) < bound);
        assert!(max_rel_diff(&var, &exact.var) < 1e-8);
        // The grid: probit of the dense logits at the cell centres.
        let grid = bhm.grid();
        let (mu_map, sd_map) = (bhm.heatmaps().occupied, bhm.heatmaps().empty);
        for ix in 0..spec.nx() {
            for iy in 0..spec.ny() {
                let (x, y) = spec.cell_centre(ix, iy);
                let phi = dense_phi(&bhm, gamma, x, y, Some(r));
                let mu: f64 = phi.iter().zip(&cut.mean).map(|(p, m)| p * m).sum();
                let v: f64 = phi.iter().zip(&cut.var).map(|(p, s)| p * p * s).sum();
                assert!((mu_map[[ix, iy]] - mu).abs() < 1e-10);
                assert!((sd_map[[ix, iy]] - v.sqrt()).abs() < 1e-9 * v.sqrt());
                assert!((grid[[ix, iy]] - probit_probability(mu, v)).abs() < 1e-12);
            }
        }
        // Off-grid predictions too (including outside the world).
        let q = array![[0.13, -0.9], [3.3, 2.2], [6.9, 3.99], [8.0, 5.0]];
        let (mu_q, var_q) = bhm.predict_logit(q.view()).unwrap();
        for (k, row) in q.rows().into_iter().enumerate() {
            let phi = dense_phi(&bhm, gamma, row[0], row[1], Some(r));
            let mu: f64 = phi.iter().zip(&cut.mean).map(|(p, m)| p * m).sum();
            let v: f64 = phi.iter().zip(&cut.var).map(|(p, s)| p * p * s).sum();
            assert!((mu_q[k] - mu).abs() < 1e-10 && (var_q[k] - v).abs() < 1e-9 * v);
        }
    }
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
        assert!(
            max_abs_diff(&seq.mean(), &batch.mean()) < 1e-9,
            "full = {full}"
        );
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
    assert!(ls6 > 0.6, "{ls6}");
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
    let (pts, labels) = scan.points();
    let run = |threads: usize, config: BhmConfig| {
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
    ] {
        let one = run(1, config);
        assert_eq!(one, run(2, config));
        assert_eq!(one, run(1, config));
        assert!(one.0.iter().any(|&p| p > 0.7) && one.0.iter().any(|&p| p < 0.3));
    }
}
