//! Branch-free `sin`/`cos` for the Fourier-domain kernels, and `exp` for
//! the BHM's feature stencils.
//!
//! The mapper evaluates millions of phasors `e^{i theta}` per scan, one per
//! (point, frequency bin). `f64::sin_cos` is a libm call that blocks
//! vectorisation, so this module provides [`sincos`], written with
//! arithmetic and bit operations only, so that loops over frequency bins
//! compile to SIMD code. Accuracy: a few ulp (absolute error < 1e-15) for
//! `|x| <= 1e6`; beyond that the Cody-Waite reduction degrades (callers
//! bound their phases, see [`MAX_PHASE`]).
//!
//! [`sincos32`] is the single-precision counterpart (twice the SIMD lanes):
//! Cody-Waite reduction `x = n pi/2 + r`, `|r| <= pi/4`, with pi/2 split in
//! three f32 parts of which the first two have 16 significant bits (so
//! `n * part` is exact for `|n| <= 256`), then Taylor polynomials to `r^9`
//! (sin) and `r^8` (cos), truncation error < 3e-8. Absolute error against
//! the exact `sin`/`cos` of the f32 argument: < 2e-7 for
//! `|x| <= MAX_PHASE_F32` (tested); beyond that the reduction is wrong.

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

/// Largest phase magnitude (rad) for which [`sincos32`] keeps its accuracy
/// (`|n| <= 256` quadrants).
pub const MAX_PHASE_F32: f32 = 400.0;

const FRAC_2_PI_F32: f32 = std::f32::consts::FRAC_2_PI;
const PIO2_A_F32: f32 = 1.570_770_3; // 16 significant bits
const PIO2_B_F32: f32 = 2.606_306_2e-5; // 16 significant bits
const PIO2_C_F32: f32 = 6.077_094_4e-11;
/// 1.5 * 2^23, the f32 counterpart of `ROUND_MAGIC`.
const ROUND_MAGIC_F32: f32 = 12_582_912.0;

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

/// `(sin x, cos x)` in single precision with the multiply-adds evaluated
/// by `A` (see the module docs; `|x| <= MAX_PHASE_F32`).
#[inline(always)]
pub fn sincos32<A: MulAdd>(x: f32) -> (f32, f32) {
    let f = A::mul_add32;
    let t = f(x, FRAC_2_PI_F32, ROUND_MAGIC_F32);
    let quadrant = t.to_bits();
    let n = t - ROUND_MAGIC_F32;
    // x - n PIO2_A is exact (Sterbenz), the two smaller parts round once each.
    let r = f(-n, PIO2_C_F32, f(-n, PIO2_B_F32, f(-n, PIO2_A_F32, x)));
    let z = r * r;
    let ps = f(
        z,
        f(z, f(z, 1.0 / 362_880.0, -1.0 / 5040.0), 1.0 / 120.0),
        -1.0 / 6.0,
    );
    let s = f(r * z, ps, r);
    let pc = f(
        z,
        f(z, f(z, 1.0 / 40_320.0, -1.0 / 720.0), 1.0 / 24.0),
        -0.5,
    );
    let c = f(z, pc, 1.0);
    let odd = quadrant & 1;
    let hi = (quadrant >> 1) & 1;
    let swap = 0u32.wrapping_sub(odd);
    let (sb, cb) = (s.to_bits(), c.to_bits());
    let sin_bits = ((cb & swap) | (sb & !swap)) ^ (hi << 31);
    let cos_bits = ((sb & swap) | (cb & !swap)) ^ ((odd ^ hi) << 31);
    (f32::from_bits(sin_bits), f32::from_bits(cos_bits))
}

/// `e^x` to within 2 ulp for finite `x` whose result is a normal number
/// (results below `2^-1022` lose precision gradually to 0; above
/// `f64::MAX` they are infinite; NaN stays NaN).
///
/// Written with `+`, `*` and bit operations only, no libm call and no
/// fused multiply-add, so that it gives the same bits on every CPU and in
/// every vector width, and loops of it vectorise (the BHM's feature
/// stencils). Method: `n = round(x / ln 2)`, `r = x - n ln 2`
/// (Cody-Waite, `ln 2` split in a high part with 21 trailing zero bits and
/// a low part), `e^r` by its Taylor series to `r^13 / 13!` (`|r| <=
/// ln 2 / 2`: truncation below 5e-18), times `2^n` in two factors so that
/// no exponent field overflows before the product does.
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    const LOG2_E: f64 = std::f64::consts::LOG2_E;
    // ln 2 = LN2_HI + LN2_LO, the high part with 21 trailing zero bits (so
    // that n LN2_HI is exact for |n| < 2^21).
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const ROUND: f64 = ROUND_MAGIC;
    // 1 / j! for j = 13 down to 0.
    const TAYLOR: [f64; 14] = [
        1.0 / 6_227_020_800.0,
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        1.0 / 2.0,
        1.0,
        1.0,
    ];
    // Beyond +-1400 the result is 0 or infinite either way; the clamp keeps
    // both factors of 2^n below in the exponent field's range.
    let x = x.clamp(-1400.0, 1400.0);
    let n = (x * LOG2_E + ROUND) - ROUND;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let mut p = TAYLOR[0];
    for c in &TAYLOR[1..] {
        p = p * r + c;
    }
    // 2^e for an integer-valued e in [-1022, 1023]: e + 1023 in the
    // exponent field.
    let pow2 = |e: f64| f64::from_bits((e + (1023.0 + ROUND)).to_bits() << 52);
    let half = (n * 0.5 + ROUND) - ROUND;
    p * pow2(half) * pow2(n - half)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_is_within_two_ulp_of_libm() {
        let ulp = |v: f64| f64::from_bits(v.to_bits() + 1) - v;
        let mut rng = crate::rng::Rng::new(11);
        let mut xs: Vec<f64> = (0..200_000)
            .map(|_| rng.uniform_range(-708.0, 709.0))
            .collect();
        xs.extend((0..100_000).map(|_| rng.uniform_range(-1.0, 1.0)));
        xs.extend([
            0.0,
            -0.0,
            1.0,
            -1.0,
            1e-300,
            -1e-300,
            0.5 * std::f64::consts::LN_2,
        ]);
        for x in xs {
            let (got, want) = (exp(x), x.exp());
            assert!(
                (got - want).abs() <= 2.0 * ulp(want),
                "exp({x:e}) = {got:e}, libm {want:e}"
            );
        }
        assert_eq!(exp(0.0), 1.0);
        // Outside the normal range: gradual underflow to 0, overflow to inf.
        assert!(exp(-730.0) > 0.0 && (exp(-730.0) - (-730.0f64).exp()).abs() < 1e-320);
        assert_eq!(exp(-746.0), 0.0);
        assert_eq!(exp(-1e300), 0.0);
        assert_eq!(exp(710.0), f64::INFINITY);
        assert_eq!(exp(1e300), f64::INFINITY);
        assert!(exp(f64::NAN).is_nan());
    }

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

    fn worst_f32_error<A: MulAdd>() -> f64 {
        let mut worst: f64 = 0.0;
        let mut check = |x: f32| {
            let (s, c) = sincos32::<A>(x);
            let xd = x as f64;
            worst = worst
                .max((s as f64 - xd.sin()).abs())
                .max((c as f64 - xd.cos()).abs());
        };
        // A uniform grid over [-MAX, MAX] (quadrant boundaries included at
        // this density) and bit patterns (dense near zero).
        let n = 600_000;
        for i in -n..=n {
            check(MAX_PHASE_F32 * (i as f32 / n as f32));
        }
        let top = MAX_PHASE_F32.to_bits();
        for bits in (0..=top).step_by(4099) {
            check(f32::from_bits(bits));
            check(-f32::from_bits(bits));
        }
        for x in [
            MAX_PHASE_F32,
            -MAX_PHASE_F32,
            std::f32::consts::FRAC_PI_4,
            1e-30,
        ] {
            check(x);
        }
        worst
    }

    #[test]
    fn single_precision_matches_libm_over_the_allowed_range() {
        for (name, worst) in [
            ("unfused", worst_f32_error::<Unfused>()),
            ("fused", worst_f32_error::<Fused>()),
        ] {
            println!("{name}: worst abs error {worst:.3e}");
            assert!(worst < 2e-7, "{name}: worst abs error {worst}");
        }
    }
}
