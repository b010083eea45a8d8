//! Which SIMD instruction set the hand-vectorised kernels run on.
//!
//! The exact VSA-OGM kernels (`mapper::vsa_kernels`, `mapper::vsa_query`)
//! are compiled several times, for AVX-512F, for AVX2 + FMA and for the
//! build's baseline target, and pick a path at run time. Results are
//! deterministic for a given path and thread count, but differ in the last
//! bits between paths (fused against unfused multiply-adds, lane counts of
//! partial sums). The environment variable `SPIKEMAP_SIMD` caps the path:
//! `avx512` (the default: the fastest the CPU has), `avx2` or `portable`.
//! Capping lets runs on different CPU families produce the same bits, and
//! lets a benchmark measure what AVX-512 costs its neighbours (wide vector
//! units lower the clock on some CPUs). An unknown value is reported once on
//! stderr and ignored.

use std::sync::OnceLock;

/// A kernel build, fastest first (the order of the discriminants).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SimdPath {
    /// AVX-512F + FMA, 16 f32 lanes (only in builds with cfg `vsa_avx512`,
    /// set by `build.rs` for Rust >= 1.89, or the cargo feature `avx512`).
    Avx512,
    /// AVX2 + FMA, 8 f32 lanes.
    Avx2,
    /// The build's baseline target, unfused multiply-adds.
    Portable,
}

impl SimdPath {
    /// Whether this build has the path and this CPU can run it.
    pub fn supported(self) -> bool {
        match self {
            SimdPath::Avx512 => avx512_built() && cpu_has_avx512_fma(),
            SimdPath::Avx2 => cpu_has_avx2_fma(),
            SimdPath::Portable => true,
        }
    }

    /// The path kernels use: the fastest supported one, capped by
    /// `SPIKEMAP_SIMD` (read once per process).
    #[inline]
    pub fn best() -> SimdPath {
        static BEST: OnceLock<SimdPath> = OnceLock::new();
        *BEST.get_or_init(|| {
            let cap = std::env::var("SPIKEMAP_SIMD")
                .ok()
                .and_then(|v| match SimdPath::parse(&v) {
                    Some(p) => Some(p),
                    None => {
                        eprintln!(
                            "spikemap: ignoring SPIKEMAP_SIMD={v:?} \
                             (expected avx512, avx2 or portable)"
                        );
                        None
                    }
                })
                .unwrap_or(SimdPath::Avx512);
            SimdPath::available()
                .into_iter()
                .find(|&p| p >= cap)
                .unwrap_or(SimdPath::Portable)
        })
    }

    /// Every supported path, fastest first (tests run each of them).
    pub fn available() -> Vec<SimdPath> {
        [SimdPath::Avx512, SimdPath::Avx2, SimdPath::Portable]
            .into_iter()
            .filter(|p| p.supported())
            .collect()
    }

    /// The path named `avx512`, `avx2` or `portable` (case-insensitive).
    pub fn parse(name: &str) -> Option<SimdPath> {
        match name.trim().to_ascii_lowercase().as_str() {
            "avx512" => Some(SimdPath::Avx512),
            "avx2" => Some(SimdPath::Avx2),
            "portable" => Some(SimdPath::Portable),
            _ => None,
        }
    }

    /// The name [`SimdPath::parse`] reads.
    pub fn name(self) -> &'static str {
        match self {
            SimdPath::Avx512 => "avx512",
            SimdPath::Avx2 => "avx2",
            SimdPath::Portable => "portable",
        }
    }
}

fn avx512_built() -> bool {
    cfg!(all(
        target_arch = "x86_64",
        any(feature = "avx512", vsa_avx512)
    ))
}

#[cfg(target_arch = "x86_64")]
fn cpu_has_avx512_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("fma")
}

#[cfg(target_arch = "x86_64")]
fn cpu_has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

#[cfg(not(target_arch = "x86_64"))]
fn cpu_has_avx512_fma() -> bool {
    false
}

#[cfg(not(target_arch = "x86_64"))]
fn cpu_has_avx2_fma() -> bool {
    false
}

/// Asks the CPU for the cache line holding `p` (a hint for reads whose
/// address pattern the hardware prefetcher does not follow); a no-op off
/// x86-64.
#[inline(always)]
pub(crate) fn prefetch_read<T>(p: *const T) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is a hint; it never faults, whatever the address.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(p as *const i8)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_paths_are_ordered_fastest_first() {
        for p in [SimdPath::Avx512, SimdPath::Avx2, SimdPath::Portable] {
            assert_eq!(SimdPath::parse(p.name()), Some(p));
        }
        assert_eq!(SimdPath::parse(" AVX2 "), Some(SimdPath::Avx2));
        assert_eq!(SimdPath::parse("sse"), None);
        let available = SimdPath::available();
        assert_eq!(available.last(), Some(&SimdPath::Portable));
        assert!(available.windows(2).all(|w| w[0] < w[1]));
        assert!(available.contains(&SimdPath::best()));
        if std::env::var_os("SPIKEMAP_SIMD").is_none() {
            assert_eq!(SimdPath::best(), available[0]);
        }
    }
}
