//! Per-run inputs of a chunk turned to lanes, a span of steps at a time: `ub[q W + l]` is
//! value q (step q / m, input q mod m) of the span of run `first + l`. Data movement only (the
//! same bits whichever way it is done); with m = 4, eight runs' rows at a time by an in-register
//! 8 × 4 transpose with AVX-512 (four with AVX2) instead of a scattered store per value.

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
    if W >= 32 && M == 4 {
        while l0 + 8 <= count {
            let rows = std::array::from_fn(|i| src(l0 + i));
            // SAFETY: W ≥ 32 only in the kernels compiled for AVX-512 (see `program::width`),
            // so the CPU has AVX-512F.
            if !unsafe { eight_runs::<W>(rows, span, ub, l0) } {
                return false;
            }
            l0 += 8;
        }
    }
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

/// Lanes l0 … l0 + 7 of `ub` from eight runs' spans of m = 4 inputs per step (`span` steps):
/// per step, the four runs' pairs of rows in four registers, two two-source permutes each
/// way (an 8 × 4 transpose in registers); whether all of the values are finite (as in
/// [`four_runs`], four independent sums).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn eight_runs<const W: usize>(
    rows: [&[f64]; 8],
    span: usize,
    ub: &mut [f64],
    l0: usize,
) -> bool {
    use core::arch::x86_64::*;
    assert!(rows.iter().all(|r| r.len() >= span * 4) && l0 + 8 <= W && ub.len() >= span * 4 * W);
    let zero = _mm512_setzero_pd();
    let mut sums = [zero; 4];
    let src = rows.map(|r| r.as_ptr());
    let dst = ub.as_mut_ptr();
    // Pair (a, b) = [a0 a1 a2 a3 b0 b1 b2 b3]; (a, b), (c, d) → [a0 b0 c0 d0 a1 b1 c1 d1]
    // and [a2 b2 c2 d2 a3 b3 c3 d3]; then the 128-bit halves of two such give input j of all
    // eight runs.
    let even = _mm512_set_epi64(13, 9, 5, 1, 12, 8, 4, 0);
    let odd = _mm512_set_epi64(15, 11, 7, 3, 14, 10, 6, 2);
    for q in 0..span {
        // SAFETY: the assert above: values q·4 … q·4 + 3 of each row, and ub's values
        // (q·4 + j)·W + l0 … + 7, are in bounds.
        unsafe {
            let pair = |a: usize| {
                let lo = _mm256_loadu_pd(src[a].add(q * 4));
                let hi = _mm256_loadu_pd(src[a + 1].add(q * 4));
                _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(lo), hi)
            };
            let z = [pair(0), pair(2), pair(4), pair(6)];
            for i in 0..4 {
                sums[i] = _mm512_add_pd(sums[i], _mm512_mul_pd(z[i], zero));
            }
            let t0 = _mm512_permutex2var_pd(z[0], even, z[1]);
            let t1 = _mm512_permutex2var_pd(z[0], odd, z[1]);
            let t2 = _mm512_permutex2var_pd(z[2], even, z[3]);
            let t3 = _mm512_permutex2var_pd(z[2], odd, z[3]);
            let o = [
                _mm512_shuffle_f64x2::<0x44>(t0, t2),
                _mm512_shuffle_f64x2::<0xEE>(t0, t2),
                _mm512_shuffle_f64x2::<0x44>(t1, t3),
                _mm512_shuffle_f64x2::<0xEE>(t1, t3),
            ];
            for (j, v) in o.into_iter().enumerate() {
                _mm512_storeu_pd(dst.add((q * 4 + j) * W + l0), v);
            }
        }
    }
    let all = _mm512_add_pd(
        _mm512_add_pd(sums[0], sums[1]),
        _mm512_add_pd(sums[2], sums[3]),
    );
    // 0 in every position only when every value was finite
    _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(all, zero) == 0xff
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

/// Ask for the span after next of a few runs of the chunk, at step `kk` of a span (`span` steps):
/// runs `kk p … kk p + p − 1` with p = ⌈count / span⌉, every cache line of each run's span one
/// after the other. Spread over the steps, the requests never queue up, and each span is in
/// cache when its turn comes (without them the kernel waited on memory for the first reads of
/// each span); a run's lines asked together are one stretch of memory, which the memory reads
/// faster than the same lines asked run by run (5% on the f450 at N = 10⁴, T = 1000). A hint
/// only: no effect on any value.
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
        if start >= steps {
            return;
        }
        let per = count.div_ceil(span);
        let lines = (span * m).div_ceil(8);
        // Runs are steps·m values apart. The addresses are computed with wrapping arithmetic
        // and only prefetched, never read: the last lines may lie past the end of `u` (by less
        // than a span), which a prefetch ignores.
        let base = u.as_ptr().wrapping_add((first * steps + start) * m);
        for l in kk * per..((kk + 1) * per).min(count) {
            for line in 0..lines {
                let p = base.wrapping_add(l * steps * m + line * 8);
                // SAFETY: a prefetch reads nothing and cannot fault; SSE is part of x86_64.
                unsafe {
                    core::arch::x86_64::_mm_prefetch::<{ core::arch::x86_64::_MM_HINT_T0 }>(
                        p as *const i8,
                    )
                };
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (u, m, steps, first, count, k, kk, span);
}

#[cfg(test)]
mod tests {
    use super::stage;

    /// The staged lanes, value by value, and whether they are all finite.
    fn by_hand<const W: usize>(
        u: &[f64],
        (m, steps, first, count, k, span): (usize, usize, usize, usize, usize, usize),
    ) -> (Vec<f64>, bool) {
        let mut ub = vec![0.0; span * m * W];
        let mut finite = true;
        for l in 0..count {
            for q in 0..span * m {
                let v = u[((first + l) * steps + k) * m + q];
                finite &= v.is_finite();
                ub[q * W + l] = v;
            }
        }
        (ub, finite)
    }

    fn check<const W: usize>() {
        let (m, steps, runs) = (4, 37, 3 * W);
        let mut u: Vec<f64> = (0..runs * steps * m)
            .map(|i| i as f64 * 0.25 - 7.0)
            .collect();
        for (first, count, k, span) in
            [(0, W, 0, 16), (W, W - 1, 5, 16), (2 * W, W / 2 + 3, 21, 16)]
                .into_iter()
                .chain((1..=W).map(|c| (W, c, 36, 1)))
        {
            let at = (m, steps, first, count, k, span);
            let (want, _) = by_hand::<W>(&u, at);
            let mut ub = vec![f64::NAN; span * m * W];
            assert!(stage::<W, 4>(&u, m, steps, first, count, k, span, &mut ub));
            for q in 0..span * m {
                for l in 0..count {
                    assert_eq!(ub[q * W + l].to_bits(), want[q * W + l].to_bits(), "{at:?}");
                }
            }
            // One value that is not finite, in each run and place in turn: refused.
            for l in 0..count {
                for q in [0, span * m / 2, span * m - 1] {
                    let i = ((first + l) * steps + k) * m + q;
                    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                        let keep = std::mem::replace(&mut u[i], bad);
                        assert!(!by_hand::<W>(&u, at).1);
                        assert!(!stage::<W, 4>(&u, m, steps, first, count, k, span, &mut ub));
                        u[i] = keep;
                    }
                }
            }
        }
    }

    #[test]
    fn every_width_stages_the_same_lanes() {
        check::<8>();
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            check::<16>();
        }
        // (W = 32 also stages the last runs four at a time, with AVX2.)
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx2")
        {
            check::<32>();
        }
    }
}
