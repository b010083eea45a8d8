//! Branch-free `sin`/`cos` for the Fourier-domain kernels.
//!
//! The mapper evaluates millions of phasors `e^{i theta}` per scan, one per
//! (point, frequency bin). `f64::sin_cos` is a libm call that blocks
//! vectorisation, so this module provides [`sincos`], written with
//! arithmetic and bit operations only, so that loops over frequency bins
//! compile to SIMD code. Accuracy: a few ulp (absolute error < 1e-15) for
//! `|x| <= 1e6`; beyond that the Cody-Waite reduction degrades (callers
//! bound their phases, see [`MAX_PHASE`]).

/// Largest phase magnitude (rad) for which [`sincos`] keeps its accuracy.
pub const MAX_PHASE: f64 = 1.0e6;

const FRAC_2_PI: f64 = std::f64::consts::FRAC_2_PI;
// pi/2 split in three parts (Cody-Waite): the first has 33 significant bits,
// so `n * PIO2_A` is exact for |n| < 2^20.
const PIO2_A: f64 = 1.570_796_326_734_125_6;
const PIO2_B: f64 = 6.077_100_506_303_966e-11;
const PIO2_C: f64 = 2.022_266_248_795_950_6e-21;
/// 1.5 * 2^52: adding and subtracting it rounds to the nearest integer and
/// leaves that integer in the low mantissa bits.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

// Taylor coefficients; on |r| <= pi/4 the truncation error is < 5e-17.
const S3: f64 = -1.0 / 6.0;
const S5: f64 = 1.0 / 120.0;
const S7: f64 = -1.0 / 5040.0;
const S9: f64 = 1.0 / 362_880.0;
const S11: f64 = -1.0 / 39_916_800.0;
const S13: f64 = 1.0 / 6_227_020_800.0;
const S15: f64 = -1.0 / 1_307_674_368_000.0;
const C2: f64 = -0.5;
const C4: f64 = 1.0 / 24.0;
const C6: f64 = -1.0 / 720.0;
const C8: f64 = 1.0 / 40_320.0;
const C10: f64 = -1.0 / 3_628_800.0;
const C12: f64 = 1.0 / 479_001_600.0;
const C14: f64 = -1.0 / 87_178_291_200.0;
const C16: f64 = 1.0 / 20_922_789_888_000.0;

/// How a kernel evaluates `a * b + c`: fused (one rounding, needs the FMA
/// instruction to be fast) or as a separate multiply and add.
pub trait MulAdd {
    /// `a * b + c`.
    fn mul_add(a: f64, b: f64, c: f64) -> f64;
    /// `a * b + c` in single precision.
    fn mul_add32(a: f32, b: f32, c: f32) -> f32;
}

/// `a * b + c` with one rounding (use only where FMA is enabled).
#[derive(Debug, Clone, Copy)]
pub struct Fused;

/// `a * b + c` as two IEEE operations.
#[derive(Debug, Clone, Copy)]
pub struct Unfused;

impl MulAdd for Fused {
    #[inline(always)]
    fn mul_add(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
    #[inline(always)]
    fn mul_add32(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

impl MulAdd for Unfused {
    #[inline(always)]
    fn mul_add(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
    #[inline(always)]
    fn mul_add32(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

/// `(sin x, cos x)` without branches or library calls (see module docs).
#[inline(always)]
pub fn sincos(x: f64) -> (f64, f64) {
    sincos_with::<Unfused>(x)
}

/// [`sincos`] with the multiply-adds evaluated by `A`.
#[inline(always)]
pub fn sincos_with<A: MulAdd>(x: f64) -> (f64, f64) {
    let f = A::mul_add;
    // x = n * pi/2 + r, |r| <= pi/4.
    let t = f(x, FRAC_2_PI, ROUND_MAGIC);
    let quadrant = t.to_bits();
    let n = t - ROUND_MAGIC;
    let r = f(-n, PIO2_C, f(-n, PIO2_B, f(-n, PIO2_A, x)));
    let z = r * r;
    let ps = f(
        z,
        f(z, f(z, f(z, f(z, f(z, S15, S13), S11), S9), S7), S5),
        S3,
    );
    let s = f(r * z, ps, r);
    let pc = f(
        z,
        f(
            z,
            f(z, f(z, f(z, f(z, f(z, C16, C14), C12), C10), C8), C6),
            C4,
        ),
        C2,
    );
    let c = f(z, pc, 1.0);
    // Quadrant q = n mod 4 (low bits of the rounded value):
    // sin x = [s, c, -s, -c][q], cos x = [c, -s, -c, s][q].
    let odd = quadrant & 1;
    let hi = (quadrant >> 1) & 1;
    let swap = 0u64.wrapping_sub(odd);
    let (sb, cb) = (s.to_bits(), c.to_bits());
    let sin_bits = ((cb & swap) | (sb & !swap)) ^ (hi << 63);
    let cos_bits = ((sb & swap) | (cb & !swap)) ^ ((odd ^ hi) << 63);
    (f64::from_bits(sin_bits), f64::from_bits(cos_bits))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_libm_over_a_wide_range() {
        let mut worst: f64 = 0.0;
        let mut x = -2.0e4;
        while x < 2.0e4 {
            let (s, c) = sincos(x);
            worst = worst.max((s - x.sin()).abs()).max((c - x.cos()).abs());
            x += 0.012_345_6;
        }
        assert!(worst < 2e-15, "worst abs error {worst}");
        let fused = sincos_with::<Fused>(1234.5678);
        assert!((fused.0 - 1234.5678f64.sin()).abs() < 1e-14);
        for x in [
            0.0,
            -0.0,
            1e-300,
            std::f64::consts::FRAC_PI_4,
            1e5 + 0.3,
            -9.9e5,
        ] {
            let (s, c) = sincos(x);
            assert!(
                (s - x.sin()).abs() < 1e-13 && (c - x.cos()).abs() < 1e-13,
                "{x}"
            );
        }
    }
}
