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
            if want != "base" && want != "avx2" && std::arch::is_x86_feature_detected!("avx512f") {
                return Simd::Avx512;
            }
            if want != "base" && std::arch::is_x86_feature_detected!("avx2") {
                return Simd::Avx2;
            }
        }
        Simd::Base
    })
}
