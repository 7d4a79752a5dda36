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

/// A piece of work compiled once per vector level: [`dispatch`] runs it with the best level.
///
/// `run` must be `#[inline(always)]` (and so must everything it calls on the hot path): it is
/// then compiled into each `#[target_feature]` wrapper below with that wrapper's instructions.
/// (A closure would not do: it is compiled apart, without the wrapper's features.)
pub trait Kernel {
    /// What the work returns.
    type Output;
    /// Do the work.
    fn run(self) -> Self::Output;
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn run_avx512<K: Kernel>(k: K) -> K::Output {
    k.run()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn run_avx2<K: Kernel>(k: K) -> K::Output {
    k.run()
}

/// Run `k` compiled for the vector level of [`simd_level`] (the one run-time dispatch of the
/// crate). Every level gives the same bits.
#[inline]
pub fn dispatch<K: Kernel>(k: K) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    match simd_level() {
        // SAFETY: simd_level() checked that the CPU has AVX-512F.
        Simd::Avx512 => return unsafe { run_avx512(k) },
        // SAFETY: simd_level() checked that the CPU has AVX2.
        Simd::Avx2 => return unsafe { run_avx2(k) },
        Simd::Base => {}
    }
    k.run()
}
