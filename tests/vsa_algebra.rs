//! The FHRR / SSP algebra of `spikemap::vsa`.

use spikemap::rng::Rng;
use spikemap::vsa::{
    axis_phases, bundle, half_len, inverse, norm, similarity, AxisPair, Fhrr, PHASE_EPS,
};
use std::f64::consts::PI;

fn random_vector(d: usize, rng: &mut Rng) -> Vec<f64> {
    (0..d).map(|_| rng.normal()).collect()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn sinc(t: f64) -> f64 {
    if t == 0.0 {
        1.0
    } else {
        (PI * t).sin() / (PI * t)
    }
}

#[test]
fn binding_is_circular_convolution() {
    for d in [7usize, 64] {
        let f = Fhrr::new(d).unwrap();
        let mut rng = Rng::new(3);
        let (a, b) = (random_vector(d, &mut rng), random_vector(d, &mut rng));
        let naive: Vec<f64> = (0..d)
            .map(|n| (0..d).map(|m| a[m] * b[(n + d - m) % d]).sum())
            .collect();
        let fast = f.bind(&a, &b).unwrap();
        assert!(max_abs_diff(&fast, &naive) < 1e-12, "d = {d}");
    }
}

#[test]
fn axis_vectors_are_real_unitary_with_the_documented_phases() {
    for d in [64usize, 65] {
        let phases = axis_phases(d, &mut Rng::new(11)).unwrap();
        assert_eq!(phases.len(), half_len(d));
        assert_eq!(phases[0], 0.0);
        if d % 2 == 0 {
            assert_eq!(phases[d / 2], 0.0, "Nyquist bin must be 1");
        }
        let free = &phases[1..d.div_ceil(2)];
        assert!(free
            .iter()
            .all(|p| p.abs() >= PI * PHASE_EPS && p.abs() <= PI * (1.0 - PHASE_EPS)));
        assert!(free.iter().any(|&p| p > 0.0) && free.iter().any(|&p| p < 0.0));
        let f = Fhrr::new(d).unwrap();
        let v = f.unitary(&phases, 1.0).unwrap();
        assert!((norm(&v) - 1.0).abs() < 1e-12);
        // The spectrum of the real vector is exactly e^{i phi_k}.
        let spec = f.fft(&v).unwrap();
        for (k, s) in spec.iter().enumerate().take(half_len(d)) {
            assert!((s.norm() - 1.0).abs() < 1e-12);
            assert!((s.arg() - phases[k]).abs() < 1e-9, "bin {k}");
        }
        // Fractional powers stay unit norm.
        assert!((norm(&f.unitary(&phases, 2.7).unwrap()) - 1.0).abs() < 1e-12);
    }
}

#[test]
fn fractional_binding_adds_exponents_and_power_matches_unitary() {
    let d = 128;
    let f = Fhrr::new(d).unwrap();
    let axes = AxisPair::from_seed(d, 5).unwrap();
    let (x, y) = (0.37, -1.9);
    let sx = f.unitary(&axes.x, x).unwrap();
    let sy = f.unitary(&axes.x, y).unwrap();
    let sxy = f.unitary(&axes.x, x + y).unwrap();
    assert!(max_abs_diff(&f.bind(&sx, &sy).unwrap(), &sxy) < 1e-12);
    let base = f.unitary(&axes.x, 1.0).unwrap();
    assert!(max_abs_diff(&f.power(&base, x).unwrap(), &sx) < 1e-12);
    // Point encoding = X^(x) * Y^(y).
    let p = f.encode_point(&axes, x, y).unwrap();
    let bound = f.bind(&sx, &f.unitary(&axes.y, y).unwrap()).unwrap();
    assert!(max_abs_diff(&p, &bound) < 1e-12);
    // The involution undoes binding with a unitary vector.
    let v = random_vector(d, &mut Rng::new(9));
    let back = f.bind(&f.bind(&v, &sx).unwrap(), &inverse(&sx)).unwrap();
    assert!(max_abs_diff(&back, &v) < 1e-11);
}

#[test]
fn bundle_and_similarity() {
    let a = [1.0, 2.0, 3.0];
    let b = [0.5, -1.0, 2.0];
    assert_eq!(bundle(3, &[&a, &b]).unwrap(), vec![1.5, 1.0, 5.0]);
    assert_eq!(similarity(&a, &b).unwrap(), 0.5 - 2.0 + 6.0);
    assert!(bundle(3, &[&a, &[1.0]]).is_err());
    assert!(similarity(&a, &[1.0]).is_err());
    assert!(Fhrr::new(1).is_err());
    assert!(Fhrr::new(8).unwrap().bind(&a, &b).is_err());
}

#[test]
fn similarity_kernel_is_a_product_of_sincs() {
    let d = 16000;
    let f = Fhrr::new(d).unwrap();
    let axes = AxisPair::from_seed(d, 42).unwrap();
    let l = 2.0;
    let p = (3.0, -1.0);
    let sp = f.encode_point(&axes, p.0 / l, p.1 / l).unwrap();
    // Crosstalk: the sum of D/2 random cosines has sd ~ 1/sqrt(D) (~0.008).
    let tol = 4.0 / (d as f64).sqrt();
    let mut worst: f64 = 0.0;
    for &(dx, dy) in &[
        (0.0, 0.0),
        (1.0, 0.0),
        (0.0, 1.0),
        (2.0, 0.0),
        (2.86, 0.0),
        (3.0, 0.5),
        (-1.3, 0.7),
        (0.4, -4.0),
        (6.0, 6.0),
    ] {
        let q = f
            .encode_point(&axes, (p.0 + dx) / l, (p.1 + dy) / l)
            .unwrap();
        let s = similarity(&sp, &q).unwrap();
        let want = sinc(dx / l) * sinc(dy / l);
        worst = worst.max((s - want).abs());
        assert!((s - want).abs() < tol, "({dx}, {dy}): {s} vs {want}");
    }
    // It is a real kernel, not noise: the first side lobe is clearly negative.
    let q = f.encode_point(&axes, (p.0 + 2.86) / l, p.1 / l).unwrap();
    assert!(similarity(&sp, &q).unwrap() < -0.15);
    assert!(worst < tol);
}

#[test]
fn axes_depend_on_the_seed_only() {
    let a = AxisPair::from_seed(256, 1).unwrap();
    assert_eq!(a, AxisPair::from_seed(256, 1).unwrap());
    let b = AxisPair::from_seed(256, 2).unwrap();
    assert_ne!(a.x, b.x);
    assert_ne!(a.x, a.y);
}
