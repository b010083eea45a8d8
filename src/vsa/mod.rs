//! FHRR / spatial-semantic-pointer (SSP) algebra.
//!
//! Vectors are real, of dimension `D`, and are handled through their
//! discrete Fourier spectrum `F(v)_k = sum_n v_n e^{-2 pi i k n / D}`.
//!
//! * **Axis vectors** ([`axis_phases`], [`AxisPair`]): spectra of unit
//!   phasors `F_k = e^{i phi_k}` with `phi_0 = 0`, `phi_{D-k} = -phi_k`
//!   (conjugate symmetry, so the vector is real), `phi_{D/2} = 0` for even
//!   `D` (Nyquist bin 1), and for `1 <= k < D/2` random
//!   `phi_k = s pi (eps + a (1 - 2 eps))`, `a ~ U[0, 1)`, `s = +-1`,
//!   `eps = 1e-3` (the public code's `make_good_unitary`). Unit norm
//!   (Parseval: `||v||^2 = (1/D) sum_k |F_k|^2 = 1`).
//! * **Fractional binding** (power): `S^(x) = IFFT(F(S)^x)`; for a unit
//!   phasor spectrum `F(S)^x_k = e^{i x phi_k}`.
//! * **Binding** = circular convolution `a * b = IFFT(F(a) F(b))`, so
//!   `S^(x) * S^(y) = S^(x + y)`.
//! * **Bundling** = element-wise sum; **similarity** = dot product;
//!   **inverse** = involution `v^-1_n = v_{-n mod D}` (exact inverse for
//!   unitary vectors).
//! * A point `p = (x, y)` with length scale `l` encodes as
//!   `S(p) = X^(x/l) * Y^(y/l)`, spectrum `e^{i (phi^X_k x + phi^Y_k y) / l}`,
//!   and `<S(p), S(q)> = (1/D) sum_k cos((phi^X_k dx + phi^Y_k dy)/l)`
//!   `~ sinc(dx/l) sinc(dy/l)` (normalised sinc, `sin(pi t)/(pi t)`): `l` is
//!   the kernel's first zero.
//!
//! Because the vectors are real, only the half spectrum `k = 0..=D/2`
//! (`K = D/2 + 1` bins) carries information; the mapper works there. The
//! half-spectrum phases of an axis are what [`axis_phases`] returns.

pub mod fastmath;

use crate::error::{Error, Result};
use crate::rng::Rng;
use num_complex::Complex64;
use rustfft::{Fft, FftPlanner};
use std::f64::consts::PI;
use std::sync::Arc;

/// Phases are kept this far (as a fraction of pi) away from 0 and +-pi.
pub const PHASE_EPS: f64 = 1e-3;

/// Number of half-spectrum bins `K = D/2 + 1` of a real vector of
/// dimension `dim`.
pub fn half_len(dim: usize) -> usize {
    dim / 2 + 1
}

/// Weight of half-spectrum bin `k` in full-spectrum sums over a real
/// vector: 1 for the DC bin and (even `D`) the Nyquist bin, 2 otherwise, so
/// that `sum_{k=0}^{D-1} g_k = sum_{k=0}^{K-1} w_k Re g_k` for a
/// conjugate-symmetric `g`.
pub fn half_weight(dim: usize, k: usize) -> f64 {
    if k == 0 || (dim % 2 == 0 && k == dim / 2) {
        1.0
    } else {
        2.0
    }
}

fn check_dim(dim: usize) -> Result<()> {
    if dim < 2 {
        return Err(Error::param("dim", format!("must be >= 2, got {dim}")));
    }
    Ok(())
}

/// Half-spectrum phases (length `D/2 + 1`) of a random unitary axis vector
/// drawn from `rng` (see module docs for the distribution).
///
/// # Errors
/// [`Error::InvalidParameter`] if `dim < 2`.
pub fn axis_phases(dim: usize, rng: &mut Rng) -> Result<Vec<f64>> {
    check_dim(dim)?;
    let mut phases = vec![0.0; half_len(dim)];
    // Bins 1..(D+1)/2 are free; the Nyquist bin of an even D stays 0.
    for p in phases.iter_mut().take(dim.div_ceil(2)).skip(1) {
        let a = rng.uniform();
        let sign = if rng.bernoulli(0.5) { 1.0 } else { -1.0 };
        *p = sign * PI * (PHASE_EPS + a * (1.0 - 2.0 * PHASE_EPS));
    }
    Ok(phases)
}

/// The two axis vectors X and Y of a 2-D SSP space, as half-spectrum
/// phases, derived deterministically from one seed (X from
/// `Rng::stream(seed, 0)`, Y from `Rng::stream(seed, 1)`), so every mapper
/// (exact or spiking) built with the same seed shares the same axes.
#[derive(Debug, Clone, PartialEq)]
pub struct AxisPair {
    /// Dimension `D`.
    pub dim: usize,
    /// Half-spectrum phases of X (rad), length `D/2 + 1`.
    pub x: Vec<f64>,
    /// Half-spectrum phases of Y (rad), length `D/2 + 1`.
    pub y: Vec<f64>,
}

impl AxisPair {
    /// The axes for `seed`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if `dim < 2`.
    pub fn from_seed(dim: usize, seed: u64) -> Result<Self> {
        Ok(AxisPair {
            dim,
            x: axis_phases(dim, &mut Rng::stream(seed, 0))?,
            y: axis_phases(dim, &mut Rng::stream(seed, 1))?,
        })
    }
}

/// Full conjugate-symmetric spectrum `e^{i phi_k}` from half-spectrum
/// phases, each multiplied by `exponent` (fractional power of a unitary
/// vector).
pub fn phasor_spectrum(dim: usize, half_phases: &[f64], exponent: f64) -> Vec<Complex64> {
    let mut spec = vec![Complex64::new(0.0, 0.0); dim];
    for (k, s) in spec.iter_mut().enumerate() {
        let (kk, sign) = if k < half_phases.len() {
            (k, 1.0)
        } else {
            (dim - k, -1.0)
        };
        *s = Complex64::from_polar(1.0, sign * exponent * half_phases[kk]);
    }
    spec
}

/// FFT plans for one dimension, built once and shared (plans are `Arc`s,
/// so the algebra is cheap to clone and `Send + Sync`).
#[derive(Clone)]
pub struct Fhrr {
    dim: usize,
    forward: Arc<dyn Fft<f64>>,
    inverse: Arc<dyn Fft<f64>>,
}

impl std::fmt::Debug for Fhrr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Fhrr").field("dim", &self.dim).finish()
    }
}

impl Fhrr {
    /// Plans for dimension `dim`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if `dim < 2`.
    pub fn new(dim: usize) -> Result<Self> {
        check_dim(dim)?;
        let mut planner = FftPlanner::new();
        Ok(Fhrr {
            dim,
            forward: planner.plan_fft_forward(dim),
            inverse: planner.plan_fft_inverse(dim),
        })
    }

    /// The dimension `D`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    fn check_len(&self, what: &str, n: usize) -> Result<()> {
        if n == self.dim {
            Ok(())
        } else {
            Err(Error::Shape(format!(
                "{what} has length {n}, expected dimension {}",
                self.dim
            )))
        }
    }

    /// Spectrum `F(v)` (unnormalised forward DFT).
    ///
    /// # Errors
    /// [`Error::Shape`] if `v.len() != D`.
    pub fn fft(&self, v: &[f64]) -> Result<Vec<Complex64>> {
        self.check_len("vector", v.len())?;
        let mut buf: Vec<Complex64> = v.iter().map(|&x| Complex64::new(x, 0.0)).collect();
        self.forward.process(&mut buf);
        Ok(buf)
    }

    /// Real part of the inverse DFT, `v_n = (1/D) Re sum_k F_k e^{2 pi i k n/D}`.
    ///
    /// # Errors
    /// [`Error::Shape`] if `spectrum.len() != D`.
    pub fn ifft_real(&self, spectrum: &[Complex64]) -> Result<Vec<f64>> {
        self.check_len("spectrum", spectrum.len())?;
        let mut buf = spectrum.to_vec();
        self.inverse.process(&mut buf);
        let scale = 1.0 / self.dim as f64;
        Ok(buf.iter().map(|c| c.re * scale).collect())
    }

    /// The unitary vector with half-spectrum phases `half_phases`, raised to
    /// the fractional power `exponent`: `IFFT(e^{i exponent phi_k})`.
    ///
    /// # Errors
    /// [`Error::Shape`] if `half_phases.len() != D/2 + 1`.
    pub fn unitary(&self, half_phases: &[f64], exponent: f64) -> Result<Vec<f64>> {
        if half_phases.len() != half_len(self.dim) {
            return Err(Error::Shape(format!(
                "half-spectrum phases have length {}, expected {}",
                half_phases.len(),
                half_len(self.dim)
            )));
        }
        self.ifft_real(&phasor_spectrum(self.dim, half_phases, exponent))
    }

    /// The encoding of point `(x, y)` (already divided by the length scale):
    /// `S = X^(x) * Y^(y) = IFFT(e^{i (phi^X_k x + phi^Y_k y)})`.
    ///
    /// # Errors
    /// [`Error::Shape`] if the axes are of another dimension.
    pub fn encode_point(&self, axes: &AxisPair, x: f64, y: f64) -> Result<Vec<f64>> {
        let k = half_len(self.dim);
        if axes.dim != self.dim || axes.x.len() != k || axes.y.len() != k {
            return Err(Error::Shape(format!(
                "axes of dimension {}, expected {}",
                axes.dim, self.dim
            )));
        }
        let sx = phasor_spectrum(self.dim, &axes.x, x);
        let sy = phasor_spectrum(self.dim, &axes.y, y);
        let prod: Vec<Complex64> = sx.iter().zip(&sy).map(|(a, b)| a * b).collect();
        self.ifft_real(&prod)
    }

    /// Fractional power of any real vector, `IFFT(F(v)^x)` with the
    /// principal branch (`F^x = |F|^x e^{i x arg F}`); the imaginary
    /// residue a non-unitary DC or Nyquist bin can leave is dropped.
    ///
    /// # Errors
    /// [`Error::Shape`] if `v.len() != D`.
    pub fn power(&self, v: &[f64], exponent: f64) -> Result<Vec<f64>> {
        let spec: Vec<Complex64> = self
            .fft(v)?
            .into_iter()
            .map(|f| {
                if f.norm() == 0.0 {
                    f
                } else {
                    Complex64::from_polar(f.norm().powf(exponent), exponent * f.arg())
                }
            })
            .collect();
        self.ifft_real(&spec)
    }

    /// Binding: circular convolution `(a * b)_n = sum_m a_m b_{(n - m) mod D}`.
    ///
    /// # Errors
    /// [`Error::Shape`] if a length differs from `D`.
    pub fn bind(&self, a: &[f64], b: &[f64]) -> Result<Vec<f64>> {
        let fa = self.fft(a)?;
        let fb = self.fft(b)?;
        let prod: Vec<Complex64> = fa.iter().zip(&fb).map(|(x, y)| x * y).collect();
        self.ifft_real(&prod)
    }
}

/// Bundling: the element-wise sum of equally long vectors (a zero vector
/// of length `dim` for an empty list).
///
/// # Errors
/// [`Error::Shape`] if a vector's length differs from `dim`.
pub fn bundle(dim: usize, vectors: &[&[f64]]) -> Result<Vec<f64>> {
    let mut out = vec![0.0; dim];
    for v in vectors {
        if v.len() != dim {
            return Err(Error::Shape(format!(
                "bundle: vector of length {} among dimension {dim}",
                v.len()
            )));
        }
        out.iter_mut().zip(v.iter()).for_each(|(o, x)| *o += x);
    }
    Ok(out)
}

/// Similarity: the dot product `<a, b>`.
///
/// # Errors
/// [`Error::Shape`] if the lengths differ.
pub fn similarity(a: &[f64], b: &[f64]) -> Result<f64> {
    if a.len() != b.len() {
        return Err(Error::Shape(format!(
            "similarity of vectors of lengths {} and {}",
            a.len(),
            b.len()
        )));
    }
    Ok(a.iter().zip(b).map(|(x, y)| x * y).sum())
}

/// Involution `v^-1_n = v_{(-n) mod D}`: the exact binding inverse of a
/// unitary vector (its spectrum is the complex conjugate).
pub fn inverse(v: &[f64]) -> Vec<f64> {
    let d = v.len();
    (0..d).map(|n| v[(d - n) % d]).collect()
}

/// Euclidean norm.
pub fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}
