//! Fourier-domain accumulation kernels of the exact VSA-OGM mapper.
//!
//! A memory vector is held as its half spectrum `F_k`, `k = 0..K`. Adding a
//! point with tile-local coordinates `(x, y)` adds
//! `e^{i (a_k x + b_k y)}` to every bin, with `a_k = phi^X_k / l`,
//! `b_k = phi^Y_k / l`. Work is cut into fixed chunks of [`CHUNK`] bins;
//! inside a chunk every bin's sum is accumulated in input order, so results
//! do not depend on how chunks are spread over threads.
//!
//! The loops over bins are written to vectorise: on x86-64 with AVX2 and
//! FMA the same code is compiled a second time with those features (and
//! fused multiply-adds) and picked at run time. Results are therefore
//! identical at any thread count on one machine, but may differ in the last
//! bits between machines with and without FMA. An AVX-512 build is added
//! as well when the compiler supports it (Rust >= 1.89, detected by
//! `build.rs`; the cargo feature `avx512` forces it); it gives the same
//! results as the AVX2 + FMA build (same fused operations).

use crate::vsa::fastmath::{sincos_with, Fused, MulAdd, Unfused};

/// Frequency bins per work item.
pub(crate) const CHUNK: usize = 256;

/// Below this `|sin(delta/2)|` the closed-form ray sum is ill-conditioned and
/// the bin is recomputed by the stable Dirichlet-kernel form.
const SINGULAR_SIN: f64 = 1e-6;

/// One run of consecutive interpolated points `j0..=j1` of a ray that fall in
/// one tile; `slot` is the accumulator slot (class and tile) they go to.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Run {
    pub j0: u32,
    pub j1: u32,
    pub slot: u32,
}

/// A ray of a scan: point `j` sits at phase `Phi_o + j delta_k` with
/// `delta_k = a_k step[0] + b_k step[1]` (`Phi_o`, the phase of the sensor
/// origin, is applied per slot afterwards). `runs` indexes the run list;
/// `end` is the slot and index (`M + 1`) of the end point, if in the world.
#[derive(Debug, Clone)]
pub(crate) struct Ray {
    pub step: [f64; 2],
    pub runs: std::ops::Range<usize>,
    pub end: Option<(u32, u32)>,
}

macro_rules! simd_dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident / $body:ident ($($arg:ident : $ty:ty),* $(,)?)) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) {
            #[cfg(all(target_arch = "x86_64", any(feature = "avx512", vsa_avx512)))]
            {
                #[target_feature(enable = "avx512f,avx2,fma")]
                unsafe fn avx512($($arg: $ty),*) {
                    $body::<Fused>($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: the CPU supports AVX-512F and FMA, checked just above.
                    return unsafe { avx512($($arg),*) };
                }
            }
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) {
                    $body::<Fused>($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // SAFETY: the CPU supports AVX2 and FMA, checked just above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body::<Unfused>($($arg),*)
        }
    };
}

/// Accumulator layout: slot `s` holds the real parts of the chunk's bins at
/// `acc[2 s n .. 2 s n + n]` and the imaginary parts right after.
#[inline(always)]
fn slot_mut(acc: &mut [f64], slot: usize, n: usize) -> (&mut [f64], &mut [f64]) {
    acc[2 * slot * n..2 * (slot + 1) * n].split_at_mut(n)
}

#[inline(always)]
fn points_body<A: MulAdd>(
    a: &[f64],
    b: &[f64],
    points: &[[f64; 2]],
    re: &mut [f64],
    im: &mut [f64],
) {
    let n = a.len();
    let (b, re, im) = (&b[..n], &mut re[..n], &mut im[..n]);
    for p in points {
        let (x, y) = (p[0], p[1]);
        for k in 0..n {
            let (s, c) = sincos_with::<A>(A::mul_add(a[k], x, b[k] * y));
            re[k] += c;
            im[k] += s;
        }
    }
}

simd_dispatch! {
    /// `(re, im) += sum_p e^{i (a_k x_p + b_k y_p)}`, point by point in order.
    pub(crate) fn add_points / points_body(
        a: &[f64], b: &[f64], points: &[[f64; 2]], re: &mut [f64], im: &mut [f64],
    )
}

#[inline(always)]
fn phasors_into<A: MulAdd>(delta: &[f64], factor: f64, re: &mut [f64], im: &mut [f64]) {
    let n = delta.len();
    let (re, im) = (&mut re[..n], &mut im[..n]);
    for k in 0..n {
        let (s, c) = sincos_with::<A>(factor * delta[k]);
        re[k] = c;
        im[k] = s;
    }
}

/// Stable `sum_{j=j0}^{j1} e^{i j delta} = e^{i (j0 + j1) delta / 2} D_n(delta/2)`
/// with the Dirichlet kernel `D_n(h) = sin(n h) / sin(h)`, `n = j1 - j0 + 1`,
/// evaluated after reducing `h` modulo pi (exact at `sin h = 0`).
fn run_sum_stable(delta: f64, j0: u32, j1: u32) -> (f64, f64) {
    let n = (j1 - j0 + 1) as f64;
    let h = 0.5 * delta;
    let m = (h / std::f64::consts::PI).round();
    let hr = h - m * std::f64::consts::PI;
    // sin(n (hr + m pi)) / sin(hr + m pi) = (-1)^{m (n - 1)} sin(n hr) / sin(hr)
    let odd = (m.abs() as u64 % 2 == 1) && ((j1 - j0) % 2 == 1);
    let sign = if odd { -1.0 } else { 1.0 };
    let dirichlet = if hr == 0.0 {
        sign * n
    } else {
        sign * (n * hr).sin() / hr.sin()
    };
    let (s, c) = (0.5 * (j0 + j1) as f64 * delta).sin_cos();
    (c * dirichlet, s * dirichlet)
}

/// Sets `buf`, which holds `r^cur`, to `r^j`: by one complex multiplication
/// with `r` when `j = cur + 1` and `r` is known (rounding ~1 ulp, cheaper
/// than a sincos), else by `e^{i j delta}`. Returns whether `buf` now holds
/// `r` itself (`j = 1`).
#[inline(always)]
fn step_to<A: MulAdd>(
    delta: &[f64],
    j: u32,
    cur: Option<u32>,
    r: Option<&[[f64; CHUNK]; 2]>,
    buf: &mut [[f64; CHUNK]; 2],
) -> bool {
    let n = delta.len();
    let [re, im] = buf;
    match (cur, r) {
        (Some(c), Some([rr, ri])) if c + 1 == j => {
            let (re, im, rr, ri) = (&mut re[..n], &mut im[..n], &rr[..n], &ri[..n]);
            for k in 0..n {
                let (x, y) = (re[k], im[k]);
                re[k] = x * rr[k] - y * ri[k];
                im[k] = x * ri[k] + y * rr[k];
            }
        }
        _ => phasors_into::<A>(delta, j as f64, re, im),
    }
    j == 1
}

#[inline(always)]
fn rays_body<A: MulAdd>(a: &[f64], b: &[f64], rays: &[Ray], runs: &[Run], acc: &mut [f64]) {
    let n = a.len();
    let b = &b[..n];
    let mut delta = [0.0f64; CHUNK];
    let mut f_re = [0.0f64; CHUNK];
    let mut f_im = [0.0f64; CHUNK];
    // Double buffer of boundary phasors r^j: `bufs[cur_buf]` holds r^cur.
    let mut bufs = [[[0.0f64; CHUNK]; 2]; 2];
    // `r = e^{i delta}` of the current ray, once known (`have_r`).
    let mut r_buf = [[0.0f64; CHUNK]; 2];
    for ray in rays {
        let mut have_r = false;
        let delta = &mut delta[..n];
        for k in 0..n {
            delta[k] = A::mul_add(a[k], ray.step[0], b[k] * ray.step[1]);
        }
        let ray_runs = &runs[ray.runs.clone()];
        let mut singular = false;
        let mut cur: Option<u32> = None;
        let mut cur_buf = 0usize;
        // Runs of one point are added directly; only longer runs need the
        // closed-form factor, derived from r = e^{i delta}:
        // sum_{j0}^{j1} r^j = (r^{j0} - r^{j1+1}) / (1 - r),
        // 1 / (1 - r) = 1/2 + (i/2) cot(delta/2), cot(delta/2) = (1 + cos delta) / sin delta.
        if ray_runs.iter().any(|r| r.j1 > r.j0) {
            let [re1, im1] = &mut bufs[0];
            phasors_into::<A>(delta, 1.0, re1, im1);
            r_buf[0][..n].copy_from_slice(&re1[..n]);
            r_buf[1][..n].copy_from_slice(&im1[..n]);
            have_r = true;
            cur = Some(1);
            let (f_re, f_im) = (&mut f_re[..n], &mut f_im[..n]);
            let (re1, im1) = (&re1[..n], &im1[..n]);
            for k in 0..n {
                let (s, c) = (im1[k], re1[k]);
                let ok = s.abs() > SINGULAR_SIN;
                let mask = if ok { 0.5 } else { 0.0 };
                f_re[k] = mask;
                f_im[k] = mask * (1.0 + c) / if ok { s } else { 1.0 };
            }
            singular = f_re.contains(&0.0);
        }
        for run in ray_runs {
            if cur != Some(run.j0) {
                let r = have_r.then_some(&r_buf);
                if step_to::<A>(delta, run.j0, cur, r, &mut bufs[cur_buf]) && !have_r {
                    r_buf = bufs[cur_buf];
                    have_r = true;
                }
            }
            if run.j1 == run.j0 {
                let [pr, pi] = &bufs[cur_buf];
                let (re, im) = slot_mut(acc, run.slot as usize, n);
                for k in 0..n {
                    re[k] += pr[k];
                    im[k] += pi[k];
                }
                cur = Some(run.j0);
                continue;
            }
            let next = 1 - cur_buf;
            {
                let [re, im] = &mut bufs[next];
                phasors_into::<A>(delta, (run.j1 + 1) as f64, re, im);
            }
            let [pr, pi] = &bufs[cur_buf];
            let [qr, qi] = &bufs[next];
            let (re, im) = slot_mut(acc, run.slot as usize, n);
            let (fr, fi) = (&f_re[..n], &f_im[..n]);
            let (pr, pi, qr, qi) = (&pr[..n], &pi[..n], &qr[..n], &qi[..n]);
            for k in 0..n {
                let (dr, di) = (pr[k] - qr[k], pi[k] - qi[k]);
                re[k] += dr * fr[k] - di * fi[k];
                im[k] += dr * fi[k] + di * fr[k];
            }
            cur_buf = next;
            cur = Some(run.j1 + 1);
        }
        if singular {
            for k in 0..n {
                if f_re[k] != 0.0 {
                    continue;
                }
                for run in ray_runs.iter().filter(|r| r.j1 > r.j0) {
                    let (sr, si) = run_sum_stable(delta[k], run.j0, run.j1);
                    let (re, im) = slot_mut(acc, run.slot as usize, n);
                    re[k] += sr;
                    im[k] += si;
                }
            }
        }
        if let Some((slot, j)) = ray.end {
            if cur != Some(j) {
                step_to::<A>(delta, j, cur, have_r.then_some(&r_buf), &mut bufs[cur_buf]);
            }
            let [pr, pi] = &bufs[cur_buf];
            let (re, im) = slot_mut(acc, slot as usize, n);
            for k in 0..n {
                re[k] += pr[k];
                im[k] += pi[k];
            }
        }
    }
}

simd_dispatch! {
    /// Adds the rays' points (without the origin phase) to the slots of `acc`
    /// (layout of `slot_mut`), ray by ray, run by run.
    pub(crate) fn add_rays / rays_body(
        a: &[f64], b: &[f64], rays: &[Ray], runs: &[Run], acc: &mut [f64],
    )
}

#[inline(always)]
fn rotate_add_body<A: MulAdd>(
    a: &[f64],
    b: &[f64],
    origin: [f64; 2],
    src_re: &[f64],
    src_im: &[f64],
    re: &mut [f64],
    im: &mut [f64],
) {
    let n = a.len();
    let (b, src_re, src_im, re, im) = (
        &b[..n],
        &src_re[..n],
        &src_im[..n],
        &mut re[..n],
        &mut im[..n],
    );
    for k in 0..n {
        let (s, c) = sincos_with::<A>(A::mul_add(a[k], origin[0], b[k] * origin[1]));
        re[k] += c * src_re[k] - s * src_im[k];
        im[k] += c * src_im[k] + s * src_re[k];
    }
}

simd_dispatch! {
    /// `(re, im) += e^{i (a_k o_x + b_k o_y)} (src_re + i src_im)`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn rotate_add / rotate_add_body(
        a: &[f64], b: &[f64], origin: [f64; 2], src_re: &[f64], src_im: &[f64], re: &mut [f64], im: &mut [f64],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_run_sums_match_direct_sums_including_singular_steps() {
        for &delta in &[
            0.3,
            -2.9,
            0.0,
            2.0 * std::f64::consts::PI,
            4.0 * std::f64::consts::PI + 1e-9,
            1e-8,
        ] {
            for &(j0, j1) in &[(1u32, 1u32), (1, 20), (3, 8), (5, 6)] {
                let (sr, si) = run_sum_stable(delta, j0, j1);
                let (mut dr, mut di) = (0.0, 0.0);
                for j in j0..=j1 {
                    dr += (j as f64 * delta).cos();
                    di += (j as f64 * delta).sin();
                }
                assert!(
                    (sr - dr).abs() < 1e-9 && (si - di).abs() < 1e-9,
                    "{delta} {j0} {j1}"
                );
            }
        }
    }

    #[test]
    fn ray_kernel_equals_point_by_point_sums() {
        let n = 37;
        let a: Vec<f64> = (0..n).map(|k| (k as f64 * 0.77).sin() * 3.0).collect();
        let b: Vec<f64> = (0..n).map(|k| (k as f64 * 1.31).cos() * 3.0).collect();
        // bins 0 and 5 get a zero step: singular everywhere there.
        let mut a2 = a.clone();
        a2[0] = 0.0;
        let mut b2 = b.clone();
        b2[0] = 0.0;
        let runs = vec![
            Run {
                j0: 1,
                j1: 4,
                slot: 0,
            },
            Run {
                j0: 5,
                j1: 9,
                slot: 1,
            },
            Run {
                j0: 11,
                j1: 12,
                slot: 1,
            },
        ];
        let rays = vec![Ray {
            step: [0.21, -0.13],
            runs: 0..3,
            end: Some((0, 13)),
        }];
        let mut acc = vec![0.0; 2 * 2 * n];
        add_rays(&a2, &b2, &rays, &runs, &mut acc);
        let mut want = vec![0.0; 2 * 2 * n];
        for (slot, js) in [
            (0usize, vec![1, 2, 3, 4, 13]),
            (1, vec![5, 6, 7, 8, 9, 11, 12]),
        ] {
            for k in 0..n {
                for &j in &js {
                    let ph = j as f64 * (a2[k] * 0.21 - b2[k] * 0.13);
                    want[2 * slot * n + k] += ph.cos();
                    want[2 * slot * n + n + k] += ph.sin();
                }
            }
        }
        for (g, w) in acc.iter().zip(&want) {
            assert!((g - w).abs() < 1e-10, "{g} vs {w}");
        }
    }
}
