//! Run-time choice of the vector instruction set used by the batch kernels.

/// Which vector instructions the kernels use (detected once; `QUADRS_SIMD=base|avx2|avx512`
/// forces a level for benchmarks). Every level gives the same bits: no FMA is used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Simd {
    /// SSE2 only.
    Base,
    /// AVX2.
    Avx2,
    /// AVX-512F.
    Avx512,
}

/// The detected (or forced) vector level.
pub fn simd_level() -> Simd {
    static LEVEL: std::sync::OnceLock<Simd> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let want = std::env::var("QUADRS_SIMD").unwrap_or_default();
            if want != "base"
                && want != "avx2"
                && std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx2")
            {
                return Simd::Avx512;
            }
            if want != "base" && std::arch::is_x86_feature_detected!("avx2") {
                return Simd::Avx2;
            }
        }
        Simd::Base
    })
}

/// A piece of work compiled once per vector level: [`dispatch`] runs it with the best level.
///
/// `run` must be `#[inline(always)]` (and so must everything it calls on the hot path): it is
/// then compiled into each `#[target_feature]` wrapper below with that wrapper's instructions.
/// (A closure would not do: it is compiled apart, without the wrapper's features.) `WIDE` is the
/// width in doubles of the level it is compiled for (8 for AVX-512, 4 for AVX2, 2 for SSE2), for
/// work whose layout follows the register width.
pub trait Kernel {
    /// What the work returns.
    type Output;
    /// Do the work.
    fn run<const WIDE: usize>(self) -> Self::Output;
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn run_avx512<K: Kernel>(k: K) -> K::Output {
    k.run::<8>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn run_avx2<K: Kernel>(k: K) -> K::Output {
    k.run::<4>()
}

/// Run `k` compiled for the vector level of [`simd_level`] (the kernels' run-time dispatch; the
/// Monte Carlo statistics pick their compiled copy by the same level). Every level gives the
/// same bits.
#[inline]
pub fn dispatch<K: Kernel>(k: K) -> K::Output {
    dispatch_up_to(k, Simd::Avx512)
}

/// [`dispatch`], at most at level `widest` (for work that wider registers do not help: a chain
/// of dependent steps pays more in lane shuffles than it gains).
#[inline]
pub fn dispatch_up_to<K: Kernel>(k: K, widest: Simd) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    {
        let level = match (simd_level(), widest) {
            (Simd::Avx512, w) => w,
            (Simd::Avx2, Simd::Base) => Simd::Base,
            (l, _) => l,
        };
        match level {
            // SAFETY: simd_level() checked that the CPU has AVX-512F.
            Simd::Avx512 => return unsafe { run_avx512(k) },
            // SAFETY: simd_level() checked that the CPU has AVX2 (AVX-512 CPUs have it too).
            Simd::Avx2 => return unsafe { run_avx2(k) },
            Simd::Base => {}
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = widest;
    k.run::<2>()
}

/// A 4 × 4 transpose of doubles in AVX2 registers: `out[j]` holds entry j of each of `r[0]` …
/// `r[3]` (data movement only).
///
/// # Safety
/// The CPU must support AVX2 (a call from code compiled with AVX2 needs no `unsafe`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
pub fn transpose4(r: [core::arch::x86_64::__m256d; 4]) -> [core::arch::x86_64::__m256d; 4] {
    use core::arch::x86_64::*;
    let t0 = _mm256_unpacklo_pd(r[0], r[1]);
    let t1 = _mm256_unpackhi_pd(r[0], r[1]);
    let t2 = _mm256_unpacklo_pd(r[2], r[3]);
    let t3 = _mm256_unpackhi_pd(r[2], r[3]);
    [
        _mm256_permute2f128_pd::<0x20>(t0, t2),
        _mm256_permute2f128_pd::<0x20>(t1, t3),
        _mm256_permute2f128_pd::<0x31>(t0, t2),
        _mm256_permute2f128_pd::<0x31>(t1, t3),
    ]
}
