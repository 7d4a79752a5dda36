//! Per-run inputs of a chunk turned to lanes, a span of steps at a time: `ub[q W + l]` is
//! value q (step q / m, input q mod m) of the span of run `first + l`. Data movement only (the
//! same bits whichever way it is done); with AVX2 and m = 4, four runs' rows at a time by an
//! in-register 4 × 4 transpose instead of a scattered store per value.

/// Stage the span of `span` steps from step `k` of runs `first .. first + count` (count ≤ W)
/// into `ub`, checking that it is finite: false if some value is not (the staged values are
/// then incomplete, and the caller stops).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn stage<const W: usize, const M: usize>(
    u: &[f64],
    m: usize,
    steps: usize,
    first: usize,
    count: usize,
    k: usize,
    span: usize,
    ub: &mut [f64],
) -> bool {
    let len = span * m;
    let at = |l: usize| ((first + l) * steps + k) * m;
    let src = |l: usize| &u[at(l)..at(l) + len];
    let ub = &mut ub[..len * W];
    let mut l0 = 0;
    #[cfg(target_arch = "x86_64")]
    if W >= 16 && M == 4 {
        while l0 + 4 <= count {
            let rows = [src(l0), src(l0 + 1), src(l0 + 2), src(l0 + 3)];
            // SAFETY: W ≥ 16 only in the kernels compiled for AVX2 or AVX-512 (see
            // `program::width`), so the CPU has AVX2.
            if !unsafe { four_runs::<W>(rows, span, ub, l0) } {
                return false;
            }
            l0 += 4;
        }
    }
    for l in l0..count {
        let row = src(l);
        if !finite(row) {
            return false;
        }
        for (q, &v) in row.iter().enumerate() {
            ub[q * W + l] = v;
        }
    }
    true
}

/// Lanes l0 … l0 + 3 of `ub` from four runs' spans of m = 4 inputs per step (`span` steps),
/// by in-register 4 × 4 transposes; whether all of the values are finite (each row's `v · 0`
/// summed, 0 for finite values and NaN otherwise, four independent sums).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn four_runs<const W: usize>(
    rows: [&[f64]; 4],
    span: usize,
    ub: &mut [f64],
    l0: usize,
) -> bool {
    use core::arch::x86_64::*;
    assert!(rows.iter().all(|r| r.len() >= span * 4) && l0 + 4 <= W && ub.len() >= span * 4 * W);
    let zero = _mm256_setzero_pd();
    let mut sums = [zero; 4];
    let src = rows.map(|r| r.as_ptr());
    let dst = ub.as_mut_ptr();
    for q in 0..span {
        // SAFETY: the assert above: values q·4 … q·4 + 3 of each row, and ub's values
        // (q·4 + j)·W + l0 … + 3, are in bounds.
        unsafe {
            let r = [
                _mm256_loadu_pd(src[0].add(q * 4)),
                _mm256_loadu_pd(src[1].add(q * 4)),
                _mm256_loadu_pd(src[2].add(q * 4)),
                _mm256_loadu_pd(src[3].add(q * 4)),
            ];
            for i in 0..4 {
                sums[i] = _mm256_add_pd(sums[i], _mm256_mul_pd(r[i], zero));
            }
            let o = crate::simd::transpose4(r);
            for (j, v) in o.into_iter().enumerate() {
                _mm256_storeu_pd(dst.add((q * 4 + j) * W + l0), v);
            }
        }
    }
    let all = _mm256_add_pd(
        _mm256_add_pd(sums[0], sums[1]),
        _mm256_add_pd(sums[2], sums[3]),
    );
    // 0 in every position (an all-true mask) only when every value was finite
    _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_EQ_OQ>(all, zero)) == 0xf
}

/// Whether every value is finite (x · 0 is 0 for finite x and NaN otherwise; eight
/// independent sums, so that the check vectorizes).
#[inline(always)]
fn finite(v: &[f64]) -> bool {
    let mut a = [0.0f64; 8];
    let mut c = v.chunks_exact(8);
    for w in &mut c {
        for l in 0..8 {
            a[l] += w[l] * 0.0;
        }
    }
    for (l, r) in c.remainder().iter().enumerate() {
        a[l] += r * 0.0;
    }
    a.iter().sum::<f64>() == 0.0
}

/// Ask for line `kk` of the span after next of every run of the chunk, at step `kk` of a span
/// (`span` steps): spread over the steps, the requests never queue up, and each span is in cache
/// when its turn comes (without them the kernel waited on memory for the first reads of each
/// span). A hint only: no effect on any value.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn ask_ahead(
    u: &[f64],
    m: usize,
    steps: usize,
    first: usize,
    count: usize,
    k: usize,
    kk: usize,
    span: usize,
) {
    #[cfg(target_arch = "x86_64")]
    {
        let start = k - kk + 2 * span;
        if kk * 8 >= span * m || start >= steps {
            return;
        }
        for l in 0..count {
            let at = ((first + l) * steps + start) * m + kk * 8;
            if let Some(v) = u.get(at) {
                // SAFETY: a prefetch of an address inside a live slice; SSE is part of x86_64.
                unsafe {
                    core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(
                        v as *const f64 as *const i8,
                    )
                };
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (u, m, steps, first, count, k, kk, span);
}
