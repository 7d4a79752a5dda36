//! Discrete linear propagation x[k+1] = Φ x[k] + Γ u[k] for one run or a batch of runs.
//!
//! This is the hot path of the linear models (exact ZOH steps and RK4 steps, see
//! [`crate::integrate`]). Design:
//!
//! * one run uses a column-oriented kernel that vectorizes across the n rows;
//! * a batch is cut into blocks of [`LANES`] runs stored structure-of-arrays (state i of the
//!   eight runs side by side), so every multiply-add works on eight runs at once; blocks are
//!   spread over the threads with rayon;
//! * the common sizes (n = 12 or 6, m = 4 or 0) get kernels specialized at compile time, and
//!   AVX-512/AVX2 versions are picked at run time;
//! * every state element is summed in the same order everywhere (no fused multiply-add): with
//!   z = [x; u] and c = [Φ[i,:], Γ[i,:]], four partial sums p_r = Σ_{j ≡ r (mod 4)} c_j z_j
//!   (j ascending, each starting from 0), then (p0 + p1) + (p2 + p3). Four independent chains
//!   keep the one-run kernel from waiting on a single chain of additions, and run r gives the
//!   same bits alone, inside any batch, at any position and for any thread count.

use crate::alloc::alloc_f64;
use crate::error::{Error, Result};
use crate::threads;
use crate::validate::{all_finite, checked_len};
use nalgebra::DMatrix;
use rayon::prelude::*;

/// Runs per structure-of-arrays block.
pub const LANES: usize = 8;

/// A discrete linear step x⁺ = Φ x + Γ u, stored for the kernels.
#[derive(Debug, Clone)]
pub struct Discrete {
    n: usize,
    m: usize,
    phi_rm: Vec<f64>,
    gam_rm: Vec<f64>,
    phi_cm: Vec<f64>,
    gam_cm: Vec<f64>,
}

impl Discrete {
    /// From Φ (n×n) and Γ (n×m); checks shapes and finiteness.
    pub fn new(phi: &DMatrix<f64>, gamma: &DMatrix<f64>) -> Result<Self> {
        let n = phi.nrows();
        if n == 0 || phi.ncols() != n {
            return Err(Error::value(
                "A",
                format!(
                    "must be square with n >= 1, got {}x{}",
                    phi.nrows(),
                    phi.ncols()
                ),
            ));
        }
        if gamma.nrows() != n {
            return Err(Error::value(
                "B",
                format!("must have n = {n} rows, got {}", gamma.nrows()),
            ));
        }
        all_finite("A", phi.as_slice())?;
        all_finite("B", gamma.as_slice())?;
        let m = gamma.ncols();
        Ok(Discrete {
            n,
            m,
            phi_rm: phi.transpose().as_slice().to_vec(),
            gam_rm: gamma.transpose().as_slice().to_vec(),
            phi_cm: phi.as_slice().to_vec(),
            gam_cm: gamma.as_slice().to_vec(),
        })
    }

    /// Number of states.
    pub fn n(&self) -> usize {
        self.n
    }
    /// Number of inputs.
    pub fn m(&self) -> usize {
        self.m
    }
}

/// Initial state(s).
#[derive(Debug, Clone, Copy)]
pub enum Start<'a> {
    /// One state (n) shared by every run.
    One(&'a [f64]),
    /// One state per run (runs × n, row-major).
    PerRun(&'a [f64]),
}

/// Input sequence(s).
#[derive(Debug, Clone, Copy)]
pub enum Drive<'a> {
    /// u = 0 (or m = 0).
    Zero,
    /// One constant input (m) for every step and run.
    Const(&'a [f64]),
    /// One sequence (steps × m) shared by every run.
    Shared(&'a [f64]),
    /// One sequence per run (runs × steps × m).
    PerRun(&'a [f64]),
}

/// A propagation problem: a system, starts, inputs, sizes.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// The step.
    pub sys: &'a Discrete,
    /// Initial state(s).
    pub x0: Start<'a>,
    /// Inputs.
    pub u: Drive<'a>,
    /// Number of runs N ≥ 1.
    pub runs: usize,
    /// Number of steps T.
    pub steps: usize,
}

impl Problem<'_> {
    /// Check sizes and finiteness of everything.
    pub fn validate(&self) -> Result<()> {
        let (n, m) = (self.sys.n, self.sys.m);
        if self.runs == 0 {
            return Err(Error::value("x0", "the batch is empty (0 runs)"));
        }
        let expect = |arg: &str, got: usize, dims: &[usize], shape: &str| -> Result<()> {
            let want = checked_len(arg, dims)?;
            if got != want {
                return Err(Error::value(
                    arg,
                    format!("expected {want} values ({shape}), got {got}"),
                ));
            }
            Ok(())
        };
        match self.x0 {
            Start::One(x) => expect("x0", x.len(), &[n], "n")?,
            Start::PerRun(x) => expect("x0", x.len(), &[self.runs, n], "N x n")?,
        }
        match self.u {
            Drive::Zero => {}
            Drive::Const(u) => expect("u", u.len(), &[m], "m")?,
            Drive::Shared(u) => expect("u", u.len(), &[self.steps, m], "T x m")?,
            Drive::PerRun(u) => expect("u", u.len(), &[self.runs, self.steps, m], "N x T x m")?,
        }
        match self.x0 {
            Start::One(x) | Start::PerRun(x) => all_finite("x0", x)?,
        }
        match self.u {
            Drive::Zero => {}
            Drive::Const(u) | Drive::Shared(u) | Drive::PerRun(u) => all_finite("u", u)?,
        }
        Ok(())
    }

    fn start(&self, run: usize) -> &[f64] {
        let n = self.sys.n;
        match self.x0 {
            Start::One(x) => x,
            Start::PerRun(x) => &x[run * n..(run + 1) * n],
        }
    }

    /// Input of `run` at step `k` (None when u = 0).
    #[inline(always)]
    fn input(&self, run: usize, k: usize) -> Option<&[f64]> {
        let m = self.sys.m;
        match self.u {
            Drive::Zero => None,
            Drive::Const(u) => Some(u),
            Drive::Shared(u) => Some(&u[k * m..(k + 1) * m]),
            Drive::PerRun(u) => {
                let at = (run * self.steps + k) * m;
                Some(&u[at..at + m])
            }
        }
    }
}

/// All states: a flat runs × (steps + 1) × n array (row-major).
pub fn simulate(prob: &Problem, threads: Option<usize>) -> Result<Vec<f64>> {
    prob.validate()?;
    let n = prob.sys.n;
    let per_run = checked_len("x", &[prob.steps + 1, n])?;
    let mut out = alloc_f64("x", &[prob.runs, prob.steps + 1, n])?;
    if prob.runs == 1 && out.len() >= 1 << 20 {
        // One long run is a chain of dependent steps on one core; meanwhile another core has
        // the kernel fault in (and zero) the output pages ahead of it. With one thread the
        // second task runs after the first and finds every page present.
        let (addr, bytes) = (out.as_mut_ptr() as usize, out.len() * 8);
        threads::install(threads, || {
            rayon::join(
                || single(prob, &mut out, true),
                || crate::alloc::populate(addr, bytes),
            )
        })?;
        return Ok(out);
    }
    run_all(prob, threads, &mut out, per_run, true)?;
    Ok(out)
}

/// Final states only: a flat runs × n array; memory O(N n).
pub fn propagate(prob: &Problem, threads: Option<usize>) -> Result<Vec<f64>> {
    prob.validate()?;
    let n = prob.sys.n;
    let mut out = alloc_f64("x", &[prob.runs, n])?;
    run_all(prob, threads, &mut out, n, false)?;
    Ok(out)
}

fn run_all(
    prob: &Problem,
    threads: Option<usize>,
    out: &mut [f64],
    per_run: usize,
    all: bool,
) -> Result<()> {
    if prob.runs == 1 {
        single(prob, out, all);
        return Ok(());
    }
    threads::install(threads, || {
        out.par_chunks_mut(LANES * per_run)
            .enumerate()
            .for_each(|(b, chunk)| {
                let first = b * LANES;
                let count = chunk.len() / per_run;
                block(prob, first, count, chunk, all);
            })
    })
}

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
            let (done, rest) = out.split_at_mut((k + 1) * n);
            step1(n, m, phi, gam, &done[k * n..], prob.input(0, k), acc, rest);
        }
    } else {
        let mut a = prob.start(0).to_vec();
        let mut b = vec![0.0; n];
        for k in 0..prob.steps {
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
    let has_u = !matches!(prob.u, Drive::Zero);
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

/// Generate a function that runs `$inner` compiled for wider vector units when the CPU has them.
/// The arithmetic is the same (no FMA), so every version gives the same bits.
/// `$widest` caps the level: the one-run kernel is a chain of dependent steps, and there
/// AVX-512's wider registers cost more in lane shuffles than they save (measured: W1 27 ms with
/// AVX2, 40 ms with AVX-512).
macro_rules! multiversion {
    ($name:ident, $inner:ident, $widest:expr, ($($arg:ident: $ty:ty),*)) => {
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512($($arg: $ty),*) { $inner($($arg),*) }
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) { $inner($($arg),*) }
                let level = crate::simd::simd_level();
                let level = if level == crate::simd::Simd::Avx512 { $widest } else { level };
                match level {
                    // SAFETY: simd_level() checked that the CPU supports AVX-512F.
                    crate::simd::Simd::Avx512 => return unsafe { avx512($($arg),*) },
                    // SAFETY: simd_level() checked that the CPU supports AVX2.
                    crate::simd::Simd::Avx2 => return unsafe { avx2($($arg),*) },
                    crate::simd::Simd::Base => {}
                }
            }
            $inner($($arg),*)
        }
    };
}

multiversion!(single, single_dispatch, crate::simd::Simd::Avx2, (prob: &Problem, out: &mut [f64], all: bool));
multiversion!(
    block,
    block_dispatch,
    crate::simd::Simd::Avx512,
    (prob: &Problem, first: usize, count: usize, out: &mut [f64], all: bool)
);

#[cfg(test)]
mod tests {
    use super::*;

    fn random(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
            })
            .collect()
    }

    fn system(n: usize, m: usize) -> Discrete {
        let mut phi = DMatrix::from_vec(n, n, random(n * n, 1)) * (0.9 / n as f64);
        for i in 0..n {
            phi[(i, i)] += 0.5;
        }
        Discrete::new(&phi, &DMatrix::from_vec(n, m, random(n * m, 2))).unwrap()
    }

    /// Plain reference loop.
    fn naive(sys: &Discrete, x0: &[f64], u: &[f64], steps: usize) -> Vec<f64> {
        let (n, m) = (sys.n, sys.m);
        let mut x = x0.to_vec();
        let mut out = x.clone();
        for k in 0..steps {
            let xn: Vec<f64> = (0..n)
                .map(|i| {
                    let mut p = [0.0; 4];
                    for j in 0..n {
                        p[j % 4] += sys.phi_rm[i * n + j] * x[j];
                    }
                    for q in 0..m {
                        p[(n + q) % 4] += sys.gam_rm[i * m + q] * u[k * m + q];
                    }
                    (p[0] + p[1]) + (p[2] + p[3])
                })
                .collect();
            x = xn;
            out.extend_from_slice(&x);
        }
        out
    }

    #[test]
    fn batch_equals_singles_bitwise() {
        for (n, m) in [(12, 4), (6, 4), (5, 3), (12, 0), (1, 1)] {
            let sys = system(n, m);
            let runs = 19;
            let steps = 37;
            let x0 = random(runs * n, 3);
            let u = random(runs * steps * m, 4);
            let drive = if m == 0 {
                Drive::Zero
            } else {
                Drive::PerRun(&u)
            };
            let prob = Problem {
                sys: &sys,
                x0: Start::PerRun(&x0),
                u: drive,
                runs,
                steps,
            };
            let all = simulate(&prob, Some(2)).unwrap();
            let fin = propagate(&prob, Some(1)).unwrap();
            for r in 0..runs {
                let ur = if m == 0 {
                    vec![0.0; steps * m]
                } else {
                    u[r * steps * m..(r + 1) * steps * m].to_vec()
                };
                let want = naive(&sys, &x0[r * n..(r + 1) * n], &ur, steps);
                let got = &all[r * (steps + 1) * n..(r + 1) * (steps + 1) * n];
                assert_eq!(got, &want[..], "n={n} m={m} run {r}");
                assert_eq!(
                    &fin[r * n..(r + 1) * n],
                    &want[steps * n..],
                    "final n={n} run {r}"
                );
                let one = Problem {
                    sys: &sys,
                    x0: Start::One(&x0[r * n..(r + 1) * n]),
                    u: if m == 0 {
                        Drive::Zero
                    } else {
                        Drive::Shared(&ur)
                    },
                    runs: 1,
                    steps,
                };
                assert_eq!(simulate(&one, None).unwrap(), want);
                assert_eq!(propagate(&one, None).unwrap(), &want[steps * n..]);
            }
        }
    }

    #[test]
    fn long_single_run_with_page_prefault_is_exact() {
        // Long enough (≥ 2^20 values) for the output to be faulted in by a second thread.
        let (n, m, steps) = (12, 4, 100_000);
        let sys = system(n, m);
        let x0 = random(n, 3);
        let u = random(steps * m, 4);
        let want = naive(&sys, &x0, &u, steps);
        for threads in [1, 2] {
            let prob = Problem {
                sys: &sys,
                x0: Start::One(&x0),
                u: Drive::Shared(&u),
                runs: 1,
                steps,
            };
            assert_eq!(
                simulate(&prob, Some(threads)).unwrap(),
                want,
                "threads {threads}"
            );
        }
    }

    #[test]
    fn validation_names_arguments() {
        let sys = system(3, 2);
        let x0 = [0.0; 3];
        let bad = Problem {
            sys: &sys,
            x0: Start::One(&x0[..2]),
            u: Drive::Zero,
            runs: 1,
            steps: 3,
        };
        assert!(simulate(&bad, None)
            .unwrap_err()
            .to_string()
            .starts_with("x0"));
        let u = [0.0, f64::NAN];
        let bad = Problem {
            sys: &sys,
            x0: Start::One(&x0),
            u: Drive::Const(&u),
            runs: 1,
            steps: 3,
        };
        assert!(propagate(&bad, None)
            .unwrap_err()
            .to_string()
            .starts_with("u"));
        let huge = Problem {
            sys: &sys,
            x0: Start::One(&x0),
            u: Drive::Zero,
            runs: usize::MAX / 2,
            steps: 10,
        };
        assert!(matches!(simulate(&huge, None), Err(Error::Memory { .. })));
    }
}
