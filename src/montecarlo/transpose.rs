//! A group's state, twelve rows of [`LANES`] runs, turned lane-major: row i holds run i's twelve
//! states and four zeros. This is data movement only (no arithmetic), so every way of doing it
//! gives the same bits; with AVX-512 it is 40 register shuffles (with AVX2, 48) instead of 96
//! scalar stores that the vector loads of the statistics then wait for.

use crate::kernel::plant::State;
use crate::kernel::LANES;

/// Run-major rows of a group: `t[i][j]` = state j of lane i (j < 12), 0.0 for j ≥ 12.
pub type Rows = [[f64; 16]; LANES];

/// The rows of `x`, with AVX-512 or AVX2 when the CPU has it (and the kernels use it).
#[inline(always)]
pub fn rows(x: &State<LANES>) -> Rows {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::simd_level() == crate::simd::Simd::Avx512 {
            // SAFETY: the CPU has AVX-512F (simd_level detected it).
            return unsafe { rows_avx512(x) };
        }
        if crate::simd::simd_level() == crate::simd::Simd::Avx2 {
            // SAFETY: the CPU has AVX2 (simd_level detected it).
            return unsafe { rows_avx2(x) };
        }
    }
    rows_portable(x)
}

/// The same rows, element by element.
#[inline(always)]
pub fn rows_portable(x: &State<LANES>) -> Rows {
    let mut t = [[0.0f64; 16]; LANES];
    for j in 0..12 {
        for i in 0..LANES {
            t[i][j] = x[j].0[i];
        }
    }
    t
}

/// The rows by an 8 × 8 transpose of states 0–7 and an 8 × 4 one of states 8–11, in registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn rows_avx512(x: &State<LANES>) -> Rows {
    use std::arch::x86_64::*;
    const _: () = assert!(LANES == 8);
    // Every `Lanes` is 64-byte aligned: whole-register loads.
    let r: [__m512d; 12] = std::array::from_fn(|j| _mm512_load_pd(x[j].0.as_ptr()));
    let z = _mm512_setzero_pd();
    // Pairs of states: t[2p] = (a_0 b_0 a_2 b_2 …), t[2p+1] = (a_1 b_1 a_3 b_3 …).
    let mut t = [z; 12];
    for p in 0..6 {
        t[2 * p] = _mm512_unpacklo_pd(r[2 * p], r[2 * p + 1]);
        t[2 * p + 1] = _mm512_unpackhi_pd(r[2 * p], r[2 * p + 1]);
    }
    // Quads of states, as 128-bit pieces: s[4q + c] holds lanes c and c + 4 of states
    // 4q … 4q + 3 (c = 0, 1 from the low halves of the pairs, c = 2, 3 from the high halves).
    let mut s = [z; 12];
    for q in 0..3 {
        let (a0, a1, b0, b1) = (t[4 * q], t[4 * q + 1], t[4 * q + 2], t[4 * q + 3]);
        s[4 * q] = _mm512_shuffle_f64x2::<0x88>(a0, b0);
        s[4 * q + 1] = _mm512_shuffle_f64x2::<0x88>(a1, b1);
        s[4 * q + 2] = _mm512_shuffle_f64x2::<0xDD>(a0, b0);
        s[4 * q + 3] = _mm512_shuffle_f64x2::<0xDD>(a1, b1);
    }
    let mut out = [[0.0f64; 16]; LANES];
    for c in 0..4 {
        // Lanes c and c + 4: states 0–7 from quads 0 and 1, states 8–11 (then zeros) from quad 2.
        let lo_c = _mm512_shuffle_f64x2::<0x88>(s[c], s[4 + c]);
        let lo_c4 = _mm512_shuffle_f64x2::<0xDD>(s[c], s[4 + c]);
        let hi_c = _mm512_shuffle_f64x2::<0x08>(s[8 + c], z);
        let hi_c4 = _mm512_shuffle_f64x2::<0x0D>(s[8 + c], z);
        _mm512_storeu_pd(out[c].as_mut_ptr(), lo_c);
        _mm512_storeu_pd(out[c].as_mut_ptr().add(8), hi_c);
        _mm512_storeu_pd(out[c + 4].as_mut_ptr(), lo_c4);
        _mm512_storeu_pd(out[c + 4].as_mut_ptr().add(8), hi_c4);
    }
    out
}

/// The rows by six 4 × 4 transposes (states 4s … 4s + 3 of lanes 4b … 4b + 3), in registers.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn rows_avx2(x: &State<LANES>) -> Rows {
    use std::arch::x86_64::*;
    const _: () = assert!(LANES == 8);
    let mut out = [[0.0f64; 16]; LANES];
    for b in 0..2 {
        for s in 0..3 {
            let r: [__m256d; 4] =
                std::array::from_fn(|q| _mm256_loadu_pd(x[4 * s + q].0[4 * b..].as_ptr()));
            let o = crate::simd::transpose4(r);
            for (i, v) in o.into_iter().enumerate() {
                _mm256_storeu_pd(out[4 * b + i][4 * s..].as_mut_ptr(), v);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Lanes;

    #[test]
    fn every_way_gives_the_same_rows() {
        let x: State<LANES> =
            std::array::from_fn(|j| Lanes(std::array::from_fn(|i| (j * 10 + i) as f64 + 0.5)));
        let want = rows_portable(&x);
        for i in 0..LANES {
            for j in 0..16 {
                let v = if j < 12 {
                    (j * 10 + i) as f64 + 0.5
                } else {
                    0.0
                };
                assert_eq!(want[i][j].to_bits(), v.to_bits());
            }
        }
        assert_eq!(rows(&x), want);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            assert_eq!(unsafe { rows_avx512(&x) }, want);
        }
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            assert_eq!(unsafe { rows_avx2(&x) }, want);
        }
    }
}
