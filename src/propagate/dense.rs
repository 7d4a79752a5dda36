//! The dense kernels: one run (column-oriented, vectorized across the n rows) and a block of
//! [`LANES`] runs (structure of arrays), specialized for the common sizes, AVX-512/AVX2 picked
//! at run time. Every coefficient is used, zero or not: these kernels define the bits.

use super::{InputSeries, Problem, LANES};

// ---- one run ---------------------------------------------------------------------------------

/// Largest n whose partial sums live on the stack (larger systems use a heap scratch).
const SMALL: usize = 16;

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn step1(
    n: usize,
    m: usize,
    phi_cm: &[f64],
    gam_cm: &[f64],
    x: &[f64],
    u: Option<&[f64]>,
    acc: &mut [f64],
    out: &mut [f64],
) {
    let (x, out, phi_cm, acc) = (&x[..n], &mut out[..n], &phi_cm[..n * n], &mut acc[..4 * n]);
    acc.fill(0.0);
    for j in 0..n {
        let xj = x[j];
        let col = &phi_cm[j * n..(j + 1) * n];
        let a = &mut acc[(j & 3) * n..((j & 3) + 1) * n];
        for i in 0..n {
            a[i] += col[i] * xj;
        }
    }
    if let Some(u) = u {
        let (u, gam_cm) = (&u[..m], &gam_cm[..n * m]);
        for k in 0..m {
            let uk = u[k];
            let col = &gam_cm[k * n..(k + 1) * n];
            let r = (n + k) & 3;
            let a = &mut acc[r * n..(r + 1) * n];
            for i in 0..n {
                a[i] += col[i] * uk;
            }
        }
    }
    for i in 0..n {
        out[i] = (acc[i] + acc[n + i]) + (acc[2 * n + i] + acc[3 * n + i]);
    }
}

#[inline(always)]
fn single_impl(n: usize, m: usize, prob: &Problem, out: &mut [f64], all: bool) {
    let sys = prob.sys;
    let (phi, gam) = (&sys.phi_cm[..], &sys.gam_cm[..]);
    let mut small = [0.0f64; 4 * SMALL];
    let mut large = Vec::new();
    let acc: &mut [f64] = if n <= SMALL {
        &mut small
    } else {
        large.resize(4 * n, 0.0);
        &mut large
    };
    if all {
        out[..n].copy_from_slice(prob.start(0));
        for k in 0..prob.steps {
            if prob.stop_at(k) {
                return;
            }
            let (done, rest) = out.split_at_mut((k + 1) * n);
            step1(n, m, phi, gam, &done[k * n..], prob.input(0, k), acc, rest);
        }
    } else {
        let mut a = prob.start(0).to_vec();
        let mut b = vec![0.0; n];
        for k in 0..prob.steps {
            if prob.stop_at(k) {
                return;
            }
            step1(n, m, phi, gam, &a, prob.input(0, k), acc, &mut b);
            std::mem::swap(&mut a, &mut b);
        }
        out[..n].copy_from_slice(&a);
    }
}

// ---- a block of LANES runs -------------------------------------------------------------------

#[inline(always)]
fn step_lanes(
    n: usize,
    m: usize,
    phi_rm: &[f64],
    gam_rm: &[f64],
    x: &[f64],
    u: &[f64],
    out: &mut [f64],
) {
    let (x, out) = (&x[..n * LANES], &mut out[..n * LANES]);
    for i in 0..n {
        let row = &phi_rm[i * n..(i + 1) * n];
        let mut acc = [[0.0f64; LANES]; 4];
        for j in 0..n {
            let a = row[j];
            let xj = &x[j * LANES..(j + 1) * LANES];
            let p = &mut acc[j & 3];
            for l in 0..LANES {
                p[l] += a * xj[l];
            }
        }
        let g = &gam_rm[i * m..(i + 1) * m];
        for k in 0..m {
            let b = g[k];
            let uk = &u[k * LANES..(k + 1) * LANES];
            let p = &mut acc[(n + k) & 3];
            for l in 0..LANES {
                p[l] += b * uk[l];
            }
        }
        let o = &mut out[i * LANES..(i + 1) * LANES];
        for l in 0..LANES {
            o[l] = (acc[0][l] + acc[1][l]) + (acc[2][l] + acc[3][l]);
        }
    }
}

#[inline(always)]
fn block_impl(
    n: usize,
    m: usize,
    prob: &Problem,
    first: usize,
    count: usize,
    out: &mut [f64],
    all: bool,
) {
    let sys = prob.sys;
    let steps = prob.steps;
    let mut x = vec![0.0; n * LANES];
    let mut y = vec![0.0; n * LANES];
    let mut u = vec![0.0; m * LANES];
    for l in 0..count {
        let s = prob.start(first + l);
        for i in 0..n {
            x[i * LANES + l] = s[i];
        }
    }
    let has_u = !matches!(prob.u, InputSeries::None);
    let m_eff = if has_u { m } else { 0 };
    let record = |out: &mut [f64], k: usize, x: &[f64]| {
        for l in 0..count {
            let at = (l * (steps + 1) + k) * n;
            for i in 0..n {
                out[at + i] = x[i * LANES + l];
            }
        }
    };
    if all {
        record(out, 0, &x);
    }
    for k in 0..steps {
        if prob.stop_at(k) {
            return;
        }
        if has_u {
            for l in 0..count {
                if let Some(uk) = prob.input(first + l, k) {
                    for j in 0..m {
                        u[j * LANES + l] = uk[j];
                    }
                }
            }
        }
        step_lanes(n, m_eff, &sys.phi_rm, &sys.gam_rm, &x, &u, &mut y);
        std::mem::swap(&mut x, &mut y);
        if all {
            record(out, k + 1, &x);
        }
    }
    if !all {
        for l in 0..count {
            for i in 0..n {
                out[l * n + i] = x[i * LANES + l];
            }
        }
    }
}

/// Call `$f(n, m, args…)` with n and m as compile-time constants for the common sizes.
macro_rules! specialize {
    ($f:ident, $n:expr, $m:expr, $($arg:expr),*) => {
        match ($n, $m) {
            (12, 4) => $f(12, 4, $($arg),*),
            (12, 0) => $f(12, 0, $($arg),*),
            (6, 4) => $f(6, 4, $($arg),*),
            (6, 0) => $f(6, 0, $($arg),*),
            (n, m) => $f(n, m, $($arg),*),
        }
    };
}

#[inline(always)]
fn single_dispatch(prob: &Problem, out: &mut [f64], all: bool) {
    specialize!(single_impl, prob.sys.n, prob.sys.m, prob, out, all)
}

#[inline(always)]
fn block_dispatch(prob: &Problem, first: usize, count: usize, out: &mut [f64], all: bool) {
    specialize!(block_impl, prob.sys.n, prob.sys.m, prob, first, count, out, all)
}

struct Single<'a, 'p> {
    prob: &'a Problem<'p>,
    out: &'a mut [f64],
    all: bool,
}

impl crate::simd::Kernel for Single<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn run<const WIDE: usize>(self) {
        single_dispatch(self.prob, self.out, self.all)
    }
}

struct Block<'a, 'p> {
    prob: &'a Problem<'p>,
    first: usize,
    count: usize,
    out: &'a mut [f64],
    all: bool,
}

impl crate::simd::Kernel for Block<'_, '_> {
    type Output = ();
    #[inline(always)]
    fn run<const WIDE: usize>(self) {
        block_dispatch(self.prob, self.first, self.count, self.out, self.all)
    }
}

/// One run, compiled for the CPU's vector level, at most AVX2: the one-run kernel is a chain of
/// dependent steps, and there AVX-512's wider registers cost more in lane shuffles than they
/// save (measured: W1 27 ms with AVX2, 40 ms with AVX-512). The arithmetic is the same (no FMA).
pub(super) fn single(prob: &Problem, out: &mut [f64], all: bool) {
    crate::simd::dispatch_up_to(Single { prob, out, all }, crate::simd::Simd::Avx2)
}

/// A block of [`LANES`] runs, compiled for the CPU's vector level.
pub(super) fn block(prob: &Problem, first: usize, count: usize, out: &mut [f64], all: bool) {
    crate::simd::dispatch(Block {
        prob,
        first,
        count,
        out,
        all,
    })
}
