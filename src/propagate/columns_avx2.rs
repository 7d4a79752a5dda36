//! The column program with AVX2 intrinsics: the state stays in three registers from step to
//! step, and column j of a group multiplies a broadcast of lane j mod 4 of register j / 4
//! (one in-register permute), instead of a store of the new state and a load of each entry.
//! A long run is a chain of dependent steps, so this takes the memory round trip off the
//! chain. The multiplications and additions are the portable program's, in its order: the
//! same bits.
//!
//! The helpers below are safe functions that use AVX2 intrinsics: they are sound only inlined
//! into [`run_sized`] (compiled with AVX2), their one caller; keep them private to this file.
//! They stay `inline(always)` rather than `#[target_feature]` so that the whole step is
//! compiled as one piece of straight-line code.

use core::arch::x86_64::*;

use super::{Columns, G};
use crate::propagate::patterns::{
    group_mask, SIX_DOF_FREE, SIX_DOF_ROTOR, SIX_DOF_WRENCH, THREE_DOF,
};
use crate::propagate::{InputSeries, Problem};

/// Lane `L` of `v` in every lane.
#[inline(always)]
fn lane<const L: usize>(v: __m256d) -> __m256d {
    // SAFETY (of every intrinsic here): only called from `run_impl`, compiled with AVX2.
    unsafe {
        match L % 4 {
            0 => _mm256_permute4x64_pd::<0x00>(v),
            1 => _mm256_permute4x64_pd::<0x55>(v),
            2 => _mm256_permute4x64_pd::<0xAA>(v),
            _ => _mm256_permute4x64_pd::<0xFF>(v),
        }
    }
}

/// One step: the three row groups of Φ x (+ Γ u when `U`); the columns each group uses are
/// `F` when it is not 0 (known at compile time, so the branches fold away), else `mask`.
#[inline(always)]
fn step<const N: usize, const M: usize, const U: bool, const F: u64>(
    coef: &[[f64; G]],
    mask: u64,
    x: &[__m256d; 3],
    u: &[f64],
) -> [__m256d; 3] {
    let width = N + M;
    let u = &u[..if U { M } else { 0 }];
    // SAFETY: AVX2 is enabled in the caller; loads are from in-bounds array references.
    unsafe {
        let mut y = [_mm256_setzero_pd(); 3];
        each!(GI in [0 1 2] {
            if GI * G < N {
                let cg = &coef[GI * width..(GI + 1) * width];
                let kg = ((if F != 0 { F } else { mask }) >> (16 * GI)) as u16;
                let mut p = [_mm256_setzero_pd(); 4];
                each!(J in [0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15] {
                    if J < width && (J < N || U) && kg & (1 << J) != 0 {
                        let v = if J < N {
                            lane::<J>(x[(J / G) % 3])
                        } else {
                            _mm256_broadcast_sd(&u[J.saturating_sub(N)])
                        };
                        let c = _mm256_loadu_pd(cg[J].as_ptr());
                        p[J & 3] = _mm256_add_pd(p[J & 3], _mm256_mul_pd(c, v));
                    }
                });
                y[GI] = _mm256_add_pd(_mm256_add_pd(p[0], p[1]), _mm256_add_pd(p[2], p[3]));
            }
        });
        y
    }
}

/// Store the first `N` entries of the groups `y` into `out[..N]`.
#[inline(always)]
fn store<const N: usize>(y: &[__m256d; 3], out: &mut [f64]) {
    let out = &mut out[..N];
    // SAFETY: AVX2 is enabled in the caller; each store writes inside `out`.
    unsafe {
        each!(GI in [0 1 2] {
            let rows = N.saturating_sub(GI * G).min(G);
            if rows == G {
                _mm256_storeu_pd(out[GI * G..GI * G + G].as_mut_ptr(), y[GI]);
            } else if rows == 2 {
                _mm_storeu_pd(out[GI * G..GI * G + 2].as_mut_ptr(), _mm256_castpd256_pd128(y[GI]));
            } else if rows > 0 {
                let mut s = [0.0f64; G];
                _mm256_storeu_pd(s.as_mut_ptr(), y[GI]);
                out[GI * G..GI * G + rows].copy_from_slice(&s[..rows]);
            }
        });
    }
}

#[inline(always)]
fn run_impl<const N: usize, const M: usize, const U: bool, const F: u64>(
    c: &Columns,
    prob: &Problem,
    out: &mut [f64],
    all: bool,
) -> bool {
    let width = N + M;
    let coef = &c.coef[..N.div_ceil(G) * width];
    let mask = c.mask;
    let (u, stride): (&[f64], usize) = match prob.u {
        InputSeries::None => (&[], 0),
        InputSeries::Constant(u) => (u, 0),
        // One run: run 0 of a per-run series starts where a shared one does.
        InputSeries::Shared(u) | InputSeries::PerRun(u) => (u, M),
    };
    let mut padded = [0.0f64; 3 * G];
    padded[..N].copy_from_slice(prob.start(0));
    // SAFETY: AVX2 is enabled in the caller; the loads read `padded`.
    let mut x: [__m256d; 3] =
        std::array::from_fn(|g| unsafe { _mm256_loadu_pd(padded[g * G..].as_ptr()) });
    if all {
        out[..N].copy_from_slice(prob.start(0));
    }
    for k in 0..prob.steps {
        if prob.stop_at(k) {
            return true;
        }
        let uk = if U {
            &u[k * stride..k * stride + M]
        } else {
            &[]
        };
        x = step::<N, M, U, F>(coef, mask, &x, uk);
        if all {
            store::<N>(&x, &mut out[(k + 1) * N..]);
        }
    }
    if !all {
        store::<N>(&x, out);
    }
    let last = if all { prob.steps * N } else { 0 };
    out[last..last + N].iter().all(|v| v.is_finite())
}

/// [`run_impl`] for the columns `F` (0: read from `c`), with or without inputs.
#[target_feature(enable = "avx2")]
fn run_sized<const N: usize, const M: usize, const F: u64>(
    c: &Columns,
    prob: &Problem,
    out: &mut [f64],
    all: bool,
) -> bool {
    if matches!(prob.u, InputSeries::None) {
        run_impl::<N, M, false, F>(c, prob, out, all)
    } else {
        run_impl::<N, M, true, F>(c, prob, out, all)
    }
}

const WRENCH: u64 = group_mask(SIX_DOF_WRENCH, G);
const ROTOR: u64 = group_mask(SIX_DOF_ROTOR, G);
const FREE: u64 = group_mask(SIX_DOF_FREE, G);
const THREE: u64 = group_mask(THREE_DOF, G);

/// [`super::run`] with AVX2, for a CPU that has it.
///
/// # Safety
/// The CPU must support AVX2.
pub(super) unsafe fn run(c: &Columns, prob: &Problem, out: &mut [f64], all: bool) -> Option<bool> {
    // SAFETY: the caller guarantees AVX2.
    unsafe {
        Some(match (c.n, c.m, c.fixed) {
            (12, 4, Some(SIX_DOF_WRENCH)) => run_sized::<12, 4, WRENCH>(c, prob, out, all),
            (12, 4, Some(SIX_DOF_ROTOR)) => run_sized::<12, 4, ROTOR>(c, prob, out, all),
            (12, 0, Some(SIX_DOF_FREE)) => run_sized::<12, 0, FREE>(c, prob, out, all),
            (6, 4, Some(THREE_DOF)) => run_sized::<6, 4, THREE>(c, prob, out, all),
            (12, 4, _) => run_sized::<12, 4, 0>(c, prob, out, all),
            (12, 1, _) => run_sized::<12, 1, 0>(c, prob, out, all),
            (12, 0, _) => run_sized::<12, 0, 0>(c, prob, out, all),
            (6, 4, _) => run_sized::<6, 4, 0>(c, prob, out, all),
            (6, 0, _) => run_sized::<6, 0, 0>(c, prob, out, all),
            _ => return None,
        })
    }
}
