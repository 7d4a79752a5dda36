//! The batch kernel driven by a row program: the nonzero terms of [Φ Γ], stored per state row
//! and per partial sum, applied to W runs at once (structure of arrays, W = 32, 16 or 8 by
//! vector level).
//!
//! It computes the dense kernels' sums in their order (p_r = Σ_{j ≡ r (mod 4)} c_j z_j, j
//! ascending from 0.0, then (p0 + p1) + (p2 + p3)) and skips only terms that cannot change a
//! bit while every state is finite:
//!
//! * a product c_j z_j with c_j = 0 and z_j finite is ±0, and adding ±0 to a partial sum leaves
//!   it unchanged, because a sum that starts from +0.0 is never −0.0 (round to nearest gives
//!   −0.0 only for (−0) + (−0));
//! * for the same reason an empty partial sum (+0.0) can be left out of the final additions;
//! * a lane-uniform input (shared or constant u) gives the same product γ u_k in every lane, so
//!   it is formed once per step and added to every lane.
//!
//! Inputs are finite (checked), so zero entries of Γ are always skipped. A zero entry of Φ
//! multiplies a state, which may overflow; once a state is non-finite some state stays
//! non-finite for ever (a non-finite x_j reaches every row with a nonzero in column j, and
//! columns that are entirely zero keep their terms), so a run whose final state is finite never
//! met a non-finite state and has the dense bits. Any other run is recomputed with every term
//! (the full program), which is the dense kernel's arithmetic exactly.

use super::masked::{DensePhi, Fixed, Keep, Read};
use super::patterns::{dense_phi, pattern, SIX_DOF_FREE, SIX_DOF_ROTOR, SIX_DOF_WRENCH, THREE_DOF};
use super::{InputSeries, Problem};

/// One product c · z_src of a partial sum.
#[derive(Debug, Clone, Copy)]
struct Term {
    src: usize,
    coef: f64,
}

/// The terms of every partial sum of every row, for x (Φ) and for u (Γ).
#[derive(Debug, Clone)]
pub(super) struct Program {
    x: Vec<Term>,
    u: Vec<Term>,
    /// Per row: the four partial sums' x terms are x[xr[r]..xr[r + 1]].
    xr: Vec<[usize; 5]>,
    /// Per row: the four partial sums' u terms are u[ur[r]..ur[r + 1]].
    ur: Vec<[usize; 5]>,
    /// The rows of [Φ Γ] (n × (n + m)) and which entries the program uses, for the unrolled
    /// kernels of [`super::masked`].
    coef: Vec<f64>,
    keep: Vec<bool>,
    /// Some zero entry of Φ was left out (runs that meet a non-finite state need `full`).
    pub(super) pruned: bool,
    /// The pattern of [`super::patterns::PATTERNS`] that `keep` equals, if any.
    pub(super) fixed: Option<usize>,
    /// `keep` uses every entry of Φ.
    pub(super) dense_phi: bool,
}

impl Program {
    /// The program of Φ (row-major n×n) and Γ (row-major n×m); `prune` leaves out the zero
    /// entries of Φ (except in all-zero columns), zero entries of Γ always.
    pub(super) fn new(n: usize, m: usize, phi_rm: &[f64], gam_rm: &[f64], prune: bool) -> Self {
        let zero_col: Vec<bool> = (0..n)
            .map(|j| (0..n).all(|i| phi_rm[i * n + j] == 0.0))
            .collect();
        let (mut x, mut u, mut xr, mut ur) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut pruned = false;
        let (mut coef, mut keep) = (Vec::new(), Vec::new());
        for i in 0..n {
            for j in 0..n {
                let c = phi_rm[i * n + j];
                coef.push(c);
                keep.push(c != 0.0 || !prune || zero_col[j]);
            }
            for k in 0..m {
                let c = gam_rm[i * m + k];
                coef.push(c);
                keep.push(c != 0.0);
            }
            let (mut bx, mut bu) = ([0; 5], [0; 5]);
            for r in 0..4 {
                bx[r] = x.len();
                for j in (r..n).step_by(4) {
                    let coef = phi_rm[i * n + j];
                    if coef != 0.0 || !prune || zero_col[j] {
                        x.push(Term { src: j, coef });
                    } else {
                        pruned = true;
                    }
                }
                bu[r] = u.len();
                for k in (0..m).filter(|k| (n + k) & 3 == r) {
                    let coef = gam_rm[i * m + k];
                    if coef != 0.0 {
                        u.push(Term { src: k, coef });
                    }
                }
            }
            bx[4] = x.len();
            bu[4] = u.len();
            xr.push(bx);
            ur.push(bu);
        }
        let (fixed, dense_phi) = (pattern(n, m, &keep), dense_phi(n, m, &keep));
        Program {
            x,
            u,
            xr,
            ur,
            coef,
            keep,
            pruned,
            fixed,
            dense_phi,
        }
    }

    /// Number of products per run and step (x terms, u terms).
    pub(super) fn terms(&self) -> (usize, usize) {
        (self.x.len(), self.u.len())
    }
}

/// The inputs of one step for the W lanes.
#[derive(Clone, Copy)]
pub(super) enum Step<'a> {
    /// No input terms.
    None,
    /// The same m inputs in every lane.
    Uniform(&'a [f64]),
    /// m rows of W lanes.
    Lanes(&'a [f64]),
}

#[inline(always)]
fn lanes<const W: usize>(v: &[f64], row: usize) -> &[f64; W] {
    v[row * W..row * W + W].try_into().unwrap()
}

#[inline(always)]
fn acc_lanes<const W: usize>(a: &mut [f64; W], terms: &[Term], z: &[f64]) {
    for t in terms {
        let (c, s) = (t.coef, lanes::<W>(z, t.src));
        for l in 0..W {
            a[l] += c * s[l];
        }
    }
}

#[inline(always)]
fn acc_uniform<const W: usize>(a: &mut [f64; W], terms: &[Term], u: &[f64]) {
    for t in terms {
        let p = t.coef * u[t.src];
        for l in 0..W {
            a[l] += p;
        }
    }
}

#[inline(always)]
fn add<const W: usize>(a: &[f64; W], b: &[f64; W]) -> [f64; W] {
    let mut o = [0.0; W];
    for l in 0..W {
        o[l] = a[l] + b[l];
    }
    o
}

/// Partial sum r of row `i` into `a` (which starts at +0.0); whether it has any term.
#[inline(always)]
fn partial<const W: usize>(
    a: &mut [f64; W],
    prog: &Program,
    i: usize,
    r: usize,
    x: &[f64],
    u: Step,
) -> bool {
    let (xr, ur) = (&prog.xr[i], &prog.ur[i]);
    acc_lanes(a, &prog.x[xr[r]..xr[r + 1]], x);
    let ut = &prog.u[ur[r]..ur[r + 1]];
    let with_u = match u {
        Step::None => false,
        Step::Uniform(u) => {
            acc_uniform(a, ut, u);
            !ut.is_empty()
        }
        Step::Lanes(u) => {
            acc_lanes(a, ut, u);
            !ut.is_empty()
        }
    };
    xr[r + 1] > xr[r] || with_u
}

/// One step y = Φ x + Γ u of W lanes (x, y: n rows of W lanes).
#[inline(always)]
fn step<const W: usize>(prog: &Program, n: usize, x: &[f64], u: Step, y: &mut [f64]) {
    for i in 0..n {
        // Four separate accumulators (not an array indexed by r): they stay in registers.
        let (mut p0, mut p1, mut p2, mut p3) = ([0.0f64; W], [0.0f64; W], [0.0f64; W], [0.0f64; W]);
        let h0 = partial(&mut p0, prog, i, 0, x, u);
        let h1 = partial(&mut p1, prog, i, 1, x, u);
        let h2 = partial(&mut p2, prog, i, 2, x, u);
        let h3 = partial(&mut p3, prog, i, 3, x, u);
        // An empty partial sum is +0.0 and adding it changes nothing (see the module docs).
        let left = match (h0, h1) {
            (true, true) => add(&p0, &p1),
            (false, true) => p1,
            _ => p0,
        };
        let right = match (h2, h3) {
            (true, true) => add(&p2, &p3),
            (false, true) => p3,
            _ => p2,
        };
        let o: &mut [f64; W] = (&mut y[i * W..i * W + W]).try_into().unwrap();
        *o = match (h0 || h1, h2 || h3) {
            (true, true) => add(&left, &right),
            (false, true) => right,
            _ => left,
        };
    }
}

/// Steps of per-run inputs transposed at a time: the lanes' buffer (SPAN m W values, 8 KiB for
/// m = 4 and 16 lanes) and the spans read and asked for stay in L1 with the states.
const SPAN: usize = 16;

/// A zeroed f64 buffer whose start is aligned to 64 bytes (whole cache lines per vector).
struct Aligned {
    v: Vec<f64>,
    len: usize,
}

impl Aligned {
    fn new(len: usize) -> Self {
        Aligned {
            v: vec![0.0; len + 8],
            len,
        }
    }
    fn get(&mut self) -> &mut [f64] {
        let off = self.v.as_ptr().align_offset(64).min(8);
        &mut self.v[off..off + self.len]
    }
}

/// Runs `first .. first + count` (count ≤ W) of `prob` with `prog`, writing their rows of
/// `out` (all states when `all`, else the final ones). Returns whether every final state is
/// finite, or None (and stops) on meeting a non-finite per-run input.
#[inline(always)]
fn chunk<const W: usize, const N: usize, const M: usize, K: Keep>(
    keep: K,
    prog: &Program,
    prob: &Problem,
    first: usize,
    count: usize,
    out: &mut [f64],
    all: bool,
) -> Option<bool> {
    let (n, m, steps) = (prob.sys.n, prob.sys.m, prob.steps);
    let (mut xb, mut yb) = (Aligned::new(n * W), Aligned::new(n * W));
    let (x, y) = (xb.get(), yb.get());
    let (mut x, mut y) = (&mut x[..], &mut y[..]);
    // Per-run inputs, transposed to lanes SPAN steps at a time (each run's inputs are read
    // front to back; one scattered copy per value).
    let per_run = matches!(prob.u, InputSeries::PerRun(_));
    let mut ubb = Aligned::new(if per_run { SPAN * m * W } else { 0 });
    let ub = ubb.get();
    for l in 0..count {
        let s = prob.start(first + l);
        for i in 0..n {
            x[i * W + l] = s[i];
        }
    }
    let record = |out: &mut [f64], k: usize, x: &[f64]| {
        for l in 0..count {
            let at = (l * (steps + 1) + k) * n;
            for i in 0..n {
                out[at + i] = x[i * W + l];
            }
        }
    };
    if all {
        record(out, 0, x);
    }
    for k in 0..steps {
        if prob.stop_at(k) {
            break;
        }
        let u = match prob.u {
            InputSeries::None => Step::None,
            InputSeries::Constant(u) => Step::Uniform(u),
            InputSeries::Shared(u) => Step::Uniform(&u[k * m..(k + 1) * m]),
            InputSeries::PerRun(u) => {
                let kk = k % SPAN;
                if kk == 0 {
                    let span = SPAN.min(steps - k);
                    if !super::stage::stage::<W, M>(u, m, steps, first, count, k, span, ub) {
                        return None;
                    }
                }
                super::stage::ask_ahead(u, m, steps, first, count, k, kk, SPAN);
                Step::Lanes(&ub[kk * m * W..(kk + 1) * m * W])
            }
        };
        if N > 0 {
            super::masked::step::<N, M, W, K>(&prog.coef, keep, x, u, y);
        } else {
            step::<W>(prog, n, x, u, y);
        }
        std::mem::swap(&mut x, &mut y);
        if all {
            record(out, k + 1, x);
        }
    }
    if !all {
        for l in 0..count {
            for i in 0..n {
                out[l * n + i] = x[i * W + l];
            }
        }
    }
    Some((0..n).all(|i| x[i * W..i * W + count].iter().all(|v| v.is_finite())))
}

/// Runs per chunk at the current vector level.
pub(super) fn width() -> usize {
    match crate::simd::simd_level() {
        crate::simd::Simd::Avx512 => 32,
        crate::simd::Simd::Avx2 => 16,
        crate::simd::Simd::Base => 8,
    }
}

/// [`chunk`] with W lanes, unrolled for the common sizes.
#[inline(always)]
fn sized<const W: usize>(
    prog: &Program,
    prob: &Problem,
    first: usize,
    count: usize,
    out: &mut [f64],
    all: bool,
) -> Option<bool> {
    let a = (prog, prob, first, count, out, all);
    let read = Read(&prog.keep);
    let dense = DensePhi(&prog.keep);
    match (prob.sys.n, prob.sys.m, prog.fixed) {
        (12, 4, Some(SIX_DOF_WRENCH)) => {
            chunk::<W, 12, 4, _>(Fixed::<SIX_DOF_WRENCH>, a.0, a.1, a.2, a.3, a.4, a.5)
        }
        (12, 4, Some(SIX_DOF_ROTOR)) => {
            chunk::<W, 12, 4, _>(Fixed::<SIX_DOF_ROTOR>, a.0, a.1, a.2, a.3, a.4, a.5)
        }
        (12, 0, Some(SIX_DOF_FREE)) => {
            chunk::<W, 12, 0, _>(Fixed::<SIX_DOF_FREE>, a.0, a.1, a.2, a.3, a.4, a.5)
        }
        (6, 4, Some(THREE_DOF)) => {
            chunk::<W, 6, 4, _>(Fixed::<THREE_DOF>, a.0, a.1, a.2, a.3, a.4, a.5)
        }
        (12, 4, _) if prog.dense_phi => chunk::<W, 12, 4, _>(dense, a.0, a.1, a.2, a.3, a.4, a.5),
        (12, 1, _) if prog.dense_phi => chunk::<W, 12, 1, _>(dense, a.0, a.1, a.2, a.3, a.4, a.5),
        (12, 0, _) if prog.dense_phi => chunk::<W, 12, 0, _>(dense, a.0, a.1, a.2, a.3, a.4, a.5),
        (12, 4, _) => chunk::<W, 12, 4, _>(read, a.0, a.1, a.2, a.3, a.4, a.5),
        (12, 1, _) => chunk::<W, 12, 1, _>(read, a.0, a.1, a.2, a.3, a.4, a.5),
        (12, 0, _) => chunk::<W, 12, 0, _>(read, a.0, a.1, a.2, a.3, a.4, a.5),
        (6, 4, _) => chunk::<W, 6, 4, _>(read, a.0, a.1, a.2, a.3, a.4, a.5),
        (6, 0, _) => chunk::<W, 6, 0, _>(read, a.0, a.1, a.2, a.3, a.4, a.5),
        _ => chunk::<W, 0, 0, _>(read, a.0, a.1, a.2, a.3, a.4, a.5),
    }
}

struct Run<'a, 'p> {
    prog: &'a Program,
    prob: &'a Problem<'p>,
    first: usize,
    count: usize,
    out: &'a mut [f64],
    all: bool,
}

impl crate::simd::Kernel for Run<'_, '_> {
    type Output = Option<bool>;
    #[inline(always)]
    fn run<const WIDE: usize>(self) -> Option<bool> {
        let (prog, prob, first, count, out, all) = (
            self.prog, self.prob, self.first, self.count, self.out, self.all,
        );
        // Four registers of lanes per chunk: 32, 16 or 8 runs ([`width`]).
        match WIDE {
            8 => sized::<32>(prog, prob, first, count, out, all),
            4 => sized::<16>(prog, prob, first, count, out, all),
            _ => sized::<8>(prog, prob, first, count, out, all),
        }
    }
}

/// [`chunk`] with W = [`width`], compiled for the current vector level (the arithmetic is the
/// same at every level: no FMA).
pub(super) fn run(
    prog: &Program,
    prob: &Problem,
    first: usize,
    count: usize,
    out: &mut [f64],
    all: bool,
) -> Option<bool> {
    crate::simd::dispatch(Run {
        prog,
        prob,
        first,
        count,
        out,
        all,
    })
}
