//! The statistics of a full group of eight runs (every lane active), with AVX-512 intrinsics:
//! the same operations, in the same order, as [`super::stats`]'s portable body, with the
//! group's transposed rows, moments and the merged row kept in registers.
//!
//! The portable body, inlined for AVX-512, stored the transposed rows and the group's moments
//! to the stack and read them back, and rebuilt the rows of states 8–11 with a dozen extra
//! shuffles; this one is 12 loads, 36 shuffles, the arithmetic, and the row's loads and stores.
//!
//! Every operation is one of the portable body's, on the same operands:
//! * sum: `0 + v₀ + v₁ + … + v₇` left to right; mean: `sum · (1/8)` (= `sum / 8` exactly);
//! * min: `if v < lo { v } else { lo }` from +∞, which is `vminpd(v, lo)`; max likewise;
//! * M2: `0 + d₀² + … + d₇²`, `dₗ = vₗ − mean`;
//! * Chan's update `mean + d·wb`, `(m2 + m2_g) + (d·d)·wab`, `d = mean_g − mean`;
//! * the row's minimum `f64::min(min, lo_g)`, which compiles to `lo_g < min ? lo_g : min`
//!   plus a fix-up for a NaN `min`. A statistics row filled by pushes never holds a NaN (it
//!   starts at ±∞ and takes only minima and maxima of finite states), so the fix-up is left
//!   out here; the result is the same, ties of ±0 included.

use crate::kernel::plant::State;
use crate::kernel::LANES;
use std::arch::x86_64::*;

/// The merged row of one step: mean, M2, min and max of twelve states, updated in place.
pub struct RowRefs<'a> {
    pub mean: &'a mut [f64; 12],
    pub m2: &'a mut [f64; 12],
    pub min: &'a mut [f64; 12],
    pub max: &'a mut [f64; 12],
}

/// Push a full group (all [`LANES`] lanes active) into `row`. `w` are Chan's weights
/// `(nb / n, na · nb / n)` of the union, or `None` when the row is empty (`na = 0`).
///
/// # Safety
/// The CPU must have AVX-512F.
#[target_feature(enable = "avx512f")]
#[inline]
pub unsafe fn push_full(x: &State<LANES>, w: Option<(f64, f64)>, row: RowRefs) {
    const _: () = assert!(LANES == 8);
    // Every `Lanes` is 64-byte aligned: whole-register loads.
    let r: [__m512d; 12] = std::array::from_fn(|j| _mm512_load_pd(x[j].0.as_ptr()));
    // States 0–7: an 8 × 8 transpose; v[l] = states 0–7 of lane l.
    let mut t = [_mm512_setzero_pd(); 8];
    for p in 0..4 {
        t[2 * p] = _mm512_unpacklo_pd(r[2 * p], r[2 * p + 1]);
        t[2 * p + 1] = _mm512_unpackhi_pd(r[2 * p], r[2 * p + 1]);
    }
    let mut s = [_mm512_setzero_pd(); 8];
    for q in 0..2 {
        let (a0, a1, b0, b1) = (t[4 * q], t[4 * q + 1], t[4 * q + 2], t[4 * q + 3]);
        s[4 * q] = _mm512_shuffle_f64x2::<0x88>(a0, b0);
        s[4 * q + 1] = _mm512_shuffle_f64x2::<0x88>(a1, b1);
        s[4 * q + 2] = _mm512_shuffle_f64x2::<0xDD>(a0, b0);
        s[4 * q + 3] = _mm512_shuffle_f64x2::<0xDD>(a1, b1);
    }
    let mut v = [_mm512_setzero_pd(); 8];
    for c in 0..4 {
        v[c] = _mm512_shuffle_f64x2::<0x88>(s[c], s[4 + c]);
        v[c + 4] = _mm512_shuffle_f64x2::<0xDD>(s[c], s[4 + c]);
    }
    // States 8–11: h[l] = states 8–11 of lane l (pairs of lanes, then halves).
    let a0 = _mm512_unpacklo_pd(r[8], r[9]); // lanes 0, 2, 4, 6 of states 8, 9
    let a1 = _mm512_unpackhi_pd(r[8], r[9]); // lanes 1, 3, 5, 7
    let b0 = _mm512_unpacklo_pd(r[10], r[11]);
    let b1 = _mm512_unpackhi_pd(r[10], r[11]);
    // (element indices: 0–7 from the first operand, 8–15 from the second)
    let first = _mm512_set_epi64(11, 10, 3, 2, 9, 8, 1, 0);
    let second = _mm512_set_epi64(15, 14, 7, 6, 13, 12, 5, 4);
    let pairs = [
        _mm512_permutex2var_pd(a0, first, b0),  // lanes 0 | 2
        _mm512_permutex2var_pd(a1, first, b1),  // lanes 1 | 3
        _mm512_permutex2var_pd(a0, second, b0), // lanes 4 | 6
        _mm512_permutex2var_pd(a1, second, b1), // lanes 5 | 7
    ];
    let mut h = [_mm256_setzero_pd(); 8];
    for (i, &p) in pairs.iter().enumerate() {
        let (l0, l1) = [(0, 2), (1, 3), (4, 6), (5, 7)][i];
        h[l0] = _mm512_castpd512_pd256(p);
        h[l1] = _mm512_extractf64x4_pd::<1>(p);
    }

    // The group's moments.
    let mut sum = _mm512_setzero_pd();
    let mut sum_h = _mm256_setzero_pd();
    let mut lo = _mm512_set1_pd(f64::INFINITY);
    let mut lo_h = _mm256_set1_pd(f64::INFINITY);
    let mut hi = _mm512_set1_pd(f64::NEG_INFINITY);
    let mut hi_h = _mm256_set1_pd(f64::NEG_INFINITY);
    for l in 0..LANES {
        sum = _mm512_add_pd(sum, v[l]);
        sum_h = _mm256_add_pd(sum_h, h[l]);
        lo = _mm512_min_pd(v[l], lo);
        lo_h = _mm256_min_pd(h[l], lo_h);
        hi = _mm512_max_pd(v[l], hi);
        hi_h = _mm256_max_pd(h[l], hi_h);
    }
    let eighth = 1.0 / LANES as f64;
    let g_mean = _mm512_mul_pd(sum, _mm512_set1_pd(eighth));
    let g_mean_h = _mm256_mul_pd(sum_h, _mm256_set1_pd(eighth));
    let mut g_m2 = _mm512_setzero_pd();
    let mut g_m2_h = _mm256_setzero_pd();
    for l in 0..LANES {
        let d = _mm512_sub_pd(v[l], g_mean);
        g_m2 = _mm512_add_pd(g_m2, _mm512_mul_pd(d, d));
        let d = _mm256_sub_pd(h[l], g_mean_h);
        g_m2_h = _mm256_add_pd(g_m2_h, _mm256_mul_pd(d, d));
    }

    // Chan's update of the row.
    let (mean, m2) = (row.mean.as_mut_ptr(), row.m2.as_mut_ptr());
    let (min, max) = (row.min.as_mut_ptr(), row.max.as_mut_ptr());
    let (nm, nm_h, nq, nq_h) = match w {
        None => (g_mean, g_mean_h, g_m2, g_m2_h),
        Some((wb, wab)) => {
            let (wb8, wab8) = (_mm512_set1_pd(wb), _mm512_set1_pd(wab));
            let (wb4, wab4) = (_mm256_set1_pd(wb), _mm256_set1_pd(wab));
            let (m, m_h) = (_mm512_loadu_pd(mean), _mm256_loadu_pd(mean.add(8)));
            let (q, q_h) = (_mm512_loadu_pd(m2), _mm256_loadu_pd(m2.add(8)));
            let d = _mm512_sub_pd(g_mean, m);
            let d_h = _mm256_sub_pd(g_mean_h, m_h);
            (
                _mm512_add_pd(m, _mm512_mul_pd(d, wb8)),
                _mm256_add_pd(m_h, _mm256_mul_pd(d_h, wb4)),
                _mm512_add_pd(
                    _mm512_add_pd(q, g_m2),
                    _mm512_mul_pd(_mm512_mul_pd(d, d), wab8),
                ),
                _mm256_add_pd(
                    _mm256_add_pd(q_h, g_m2_h),
                    _mm256_mul_pd(_mm256_mul_pd(d_h, d_h), wab4),
                ),
            )
        }
    };
    _mm512_storeu_pd(mean, nm);
    _mm256_storeu_pd(mean.add(8), nm_h);
    _mm512_storeu_pd(m2, nq);
    _mm256_storeu_pd(m2.add(8), nq_h);
    _mm512_storeu_pd(min, _mm512_min_pd(lo, _mm512_loadu_pd(min)));
    _mm256_storeu_pd(min.add(8), _mm256_min_pd(lo_h, _mm256_loadu_pd(min.add(8))));
    _mm512_storeu_pd(max, _mm512_max_pd(hi, _mm512_loadu_pd(max)));
    _mm256_storeu_pd(max.add(8), _mm256_max_pd(hi_h, _mm256_loadu_pd(max.add(8))));
}
