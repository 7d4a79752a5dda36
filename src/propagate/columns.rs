//! The one-run kernel for the common sizes (n = 12 or 6, m = 0, 1 or 4): the rows of
//! x⁺ = Φ x + Γ u in groups of four (one vector each), unrolled at compile time, with the
//! partial sums in registers and one branch per column of a group on whether it has a
//! nonzero entry there (with AVX2, the paper's models have their group masks fixed at compile
//! time, and the branches fold away: see [`super::patterns`]).
//!
//! One long run is a chain of dependent steps, so its speed is the latency of one step. The
//! dense kernel keeps its partial sums in memory and multiplies every column into every row,
//! while most entries of the paper's discretized models are zero (26 of 144 in Φ, 12 of 48 in
//! Γ for the f450 ZOH). This kernel computes the dense kernel's sums in the same order and
//! skips only the columns that are zero in all four rows of a group, which cannot change a bit
//! while the states are finite (see [`super::program`]): every partial sum starts from +0.0,
//! so it is never −0.0, and adding a ±0 product leaves it as it is. Columns of Φ that are zero
//! in every row are kept (in the first group), so that a non-finite state still reaches the
//! final state; a run whose final state is not finite is recomputed by the dense kernel.

use super::patterns::group_pattern;
use super::Problem;

/// Rows per group (one AVX2 register of doubles).
const G: usize = 4;

/// The column program of [Φ Γ] for one run.
#[derive(Debug, Clone)]
pub(super) struct Columns {
    n: usize,
    m: usize,
    /// Group g, column j (of n + m): the group's four coefficients (zero past row n), at
    /// `coef[g (n + m) + j]`; whether the kernel uses them is bit 16 g + j of `mask`.
    coef: Vec<[f64; G]>,
    /// Some column of a group's Φ was left out (a non-finite final state then needs the dense
    /// kernel).
    pub(super) pruned: bool,
    /// Bit 16 g + j: whether group g uses column j.
    pub(super) mask: u64,
    /// The pattern of [`super::patterns::PATTERNS`] whose group mask is `mask`, if any.
    pub(super) fixed: Option<usize>,
}

impl Columns {
    /// Whether the kernel is unrolled for n states and m inputs.
    pub(super) fn sized(n: usize, m: usize) -> bool {
        matches!((n, m), (12, 4) | (12, 1) | (12, 0) | (6, 4) | (6, 0))
    }

    /// The program of Φ (row-major n×n) and Γ (row-major n×m); empty for a size the kernel is
    /// not unrolled for (it is never run then).
    pub(super) fn new(n: usize, m: usize, phi_rm: &[f64], gam_rm: &[f64]) -> Self {
        if !Self::sized(n, m) {
            return Columns {
                n,
                m,
                coef: Vec::new(),
                pruned: false,
                mask: 0,
                fixed: None,
            };
        }
        let zero_col: Vec<bool> = (0..n)
            .map(|j| (0..n).all(|i| phi_rm[i * n + j] == 0.0))
            .collect();
        let (mut coef, mut mask, mut pruned) = (Vec::new(), 0u64, false);
        for g in 0..n.div_ceil(G) {
            for j in 0..n + m {
                let c: [f64; G] = std::array::from_fn(|l| {
                    let i = g * G + l;
                    match (i < n, j < n) {
                        (false, _) => 0.0,
                        (true, true) => phi_rm[i * n + j],
                        (true, false) => gam_rm[i * m + j - n],
                    }
                });
                let used = c.iter().any(|&v| v != 0.0) || (j < n && zero_col[j] && g == 0);
                pruned |= j < n && !used;
                coef.push(c);
                mask |= u64::from(used) << (16 * g + j);
            }
        }
        Columns {
            n,
            m,
            coef,
            pruned,
            mask,
            fixed: group_pattern(n, m, mask, G),
        }
    }
}

#[inline(always)]
fn madd(p: &mut [f64; G], c: &[f64; G], v: f64) {
    for l in 0..G {
        p[l] += c[l] * v;
    }
}

/// One step y = Φ x + Γ u (x, y: N values; u: M values, or none).
#[inline(always)]
fn step<const N: usize, const M: usize>(c: &Columns, x: &[f64], u: Option<&[f64]>, y: &mut [f64]) {
    let width = N + M;
    let (coef, x, y) = (&c.coef[..N.div_ceil(G) * width], &x[..N], &mut y[..N]);
    each!(GI in [0 1 2] {
        if GI * G < N {
            let cg = &coef[GI * width..(GI + 1) * width];
            // Four separate accumulators: they stay in registers.
            let (mut p0, mut p1, mut p2, mut p3) = ([0.0f64; G], [0.0f64; G], [0.0f64; G], [0.0f64; G]);
            each!(J in [0 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15] {
                if J < width && (c.mask >> (16 * GI + J)) & 1 != 0 {
                    let v = if J < N { Some(x[J]) } else { u.map(|u| u[J - N]) };
                    if let Some(v) = v {
                        match J & 3 {
                            0 => madd(&mut p0, &cg[J], v),
                            1 => madd(&mut p1, &cg[J], v),
                            2 => madd(&mut p2, &cg[J], v),
                            _ => madd(&mut p3, &cg[J], v),
                        }
                    }
                }
            });
            // An empty partial sum is +0.0, and adding it changes nothing.
            let mut s = [0.0f64; G];
            for l in 0..G {
                s[l] = (p0[l] + p1[l]) + (p2[l] + p3[l]);
            }
            let rows = G.min(N - GI * G);
            y[GI * G..GI * G + rows].copy_from_slice(&s[..rows]);
        }
    });
}

/// Run 0 of `prob` (one run) into `out`: all T+1 states when `all`, else the final one.
/// Returns whether the final state is finite.
#[inline(always)]
fn run_impl<const N: usize, const M: usize>(
    c: &Columns,
    prob: &Problem,
    out: &mut [f64],
    all: bool,
) -> bool {
    if all {
        out[..N].copy_from_slice(prob.start(0));
        for k in 0..prob.steps {
            if prob.stop_at(k) {
                return true;
            }
            let (done, rest) = out.split_at_mut((k + 1) * N);
            step::<N, M>(c, &done[k * N..], prob.input(0, k), rest);
        }
        let last = prob.steps * N;
        out[last..last + N].iter().all(|v| v.is_finite())
    } else {
        let mut a = [0.0f64; N];
        a.copy_from_slice(prob.start(0));
        let mut b = [0.0f64; N];
        for k in 0..prob.steps {
            if prob.stop_at(k) {
                return true;
            }
            step::<N, M>(c, &a, prob.input(0, k), &mut b);
            a = b;
        }
        out[..N].copy_from_slice(&a);
        a.iter().all(|v| v.is_finite())
    }
}

struct Run<'a, 'p> {
    columns: &'a Columns,
    prob: &'a Problem<'p>,
    out: &'a mut [f64],
    all: bool,
}

impl crate::simd::Kernel for Run<'_, '_> {
    type Output = Option<bool>;
    #[inline(always)]
    fn run<const WIDE: usize>(self) -> Option<bool> {
        let (c, prob, out, all) = (self.columns, self.prob, self.out, self.all);
        Some(match (c.n, c.m) {
            (12, 4) => run_impl::<12, 4>(c, prob, out, all),
            (12, 1) => run_impl::<12, 1>(c, prob, out, all),
            (12, 0) => run_impl::<12, 0>(c, prob, out, all),
            (6, 4) => run_impl::<6, 4>(c, prob, out, all),
            (6, 0) => run_impl::<6, 0>(c, prob, out, all),
            _ => return None,
        })
    }
}

/// One run with the column program (in registers with AVX2, else portable): whether its final
/// state is finite, or None for a size it is not unrolled for.
pub(super) fn run(columns: &Columns, prob: &Problem, out: &mut [f64], all: bool) -> Option<bool> {
    #[cfg(target_arch = "x86_64")]
    {
        if crate::simd::simd_level() != crate::simd::Simd::Base {
            // SAFETY: simd_level found AVX2 (or AVX-512, which implies it).
            return unsafe { avx2::run(columns, prob, out, all) };
        }
    }
    run_portable(columns, prob, out, all)
}

/// [`run`] without AVX2: the portable program (also what the tests compare on a CPU that has
/// AVX2).
pub(super) fn run_portable(
    columns: &Columns,
    prob: &Problem,
    out: &mut [f64],
    all: bool,
) -> Option<bool> {
    crate::simd::dispatch_up_to(
        Run {
            columns,
            prob,
            out,
            all,
        },
        crate::simd::Simd::Base,
    )
}

#[cfg(target_arch = "x86_64")]
#[path = "columns_avx2.rs"]
mod avx2;
