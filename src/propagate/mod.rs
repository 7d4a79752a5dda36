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
use crate::kernel::cancel::Cancel;
use crate::threads;
use crate::validate::{all_finite, checked_len};
use nalgebra::DMatrix;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;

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
    /// The batch kernel's programs (pruned, and full when pruning left something out), built
    /// on first use.
    programs: OnceLock<(Program, Option<Program>)>,
    /// The one-run kernel's column program, built on first use.
    columns: OnceLock<Columns>,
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
            programs: OnceLock::new(),
            columns: OnceLock::new(),
        })
    }

    fn programs(&self) -> (&Program, Option<&Program>) {
        let (sparse, full) = self.programs.get_or_init(|| {
            let (n, m) = (self.n, self.m);
            let sparse = Program::new(n, m, &self.phi_rm, &self.gam_rm, true);
            let full = sparse
                .pruned
                .then(|| Program::new(n, m, &self.phi_rm, &self.gam_rm, false));
            (sparse, full)
        });
        (sparse, full.as_ref())
    }

    fn columns(&self) -> &Columns {
        self.columns
            .get_or_init(|| Columns::new(self.n, self.m, &self.phi_rm, &self.gam_rm))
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

pub use crate::arrays::{InitialStates, InputSeries};

/// A propagation problem: a system, starts, inputs, sizes.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// The step.
    pub sys: &'a Discrete,
    /// Initial state(s).
    pub x0: InitialStates<'a>,
    /// Inputs.
    pub u: InputSeries<'a>,
    /// Number of runs N ≥ 1.
    pub runs: usize,
    /// Number of steps T.
    pub steps: usize,
    /// Polled every [`CANCEL_EVERY`] steps of every run; the call then ends with
    /// [`Error::Interrupted`].
    pub cancel: Option<&'a Cancel>,
}

/// Steps between two polls of a problem's cancellation token.
pub const CANCEL_EVERY: usize = 4096;

impl Problem<'_> {
    /// True when step `k` polls the token and finds it cancelled.
    #[inline(always)]
    pub fn stop_at(&self, k: usize) -> bool {
        k.is_multiple_of(CANCEL_EVERY) && self.cancel.is_some_and(|c| c.is_cancelled())
    }

    fn interrupted(&self) -> Result<()> {
        match self.cancel {
            Some(c) => c.check(),
            None => Ok(()),
        }
    }

    /// Check sizes and finiteness of everything.
    pub fn validate(&self) -> Result<()> {
        self.check(true)
    }

    /// [`Problem::validate`]; per-run inputs are checked for finiteness only with `per_run_u`
    /// (the batch kernel checks them as it reads them, instead of a separate pass).
    fn check(&self, per_run_u: bool) -> Result<()> {
        self.check_shapes()?;
        self.check_inputs(per_run_u)
    }

    /// The sizes of everything and the finiteness of the initial states.
    fn check_shapes(&self) -> Result<()> {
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
            InitialStates::One(x) => expect("x0", x.len(), &[n], "n")?,
            InitialStates::PerRun(x) => expect("x0", x.len(), &[self.runs, n], "N x n")?,
        }
        match self.u {
            InputSeries::None => {}
            InputSeries::Constant(u) => expect("u", u.len(), &[m], "m")?,
            InputSeries::Shared(u) => expect("u", u.len(), &[self.steps, m], "T x m")?,
            InputSeries::PerRun(u) => {
                expect("u", u.len(), &[self.runs, self.steps, m], "N x T x m")?
            }
        }
        match self.x0 {
            InitialStates::One(x) | InitialStates::PerRun(x) => all_finite("x0", x)?,
        }
        Ok(())
    }

    /// The finiteness part of [`Problem::check`] for the inputs (sizes checked already).
    fn check_inputs(&self, per_run_u: bool) -> Result<()> {
        match self.u {
            InputSeries::None => {}
            InputSeries::Constant(u) | InputSeries::Shared(u) => all_finite("u", u)?,
            InputSeries::PerRun(u) => {
                if per_run_u {
                    all_finite("u", u)?
                }
            }
        }
        Ok(())
    }

    fn start(&self, run: usize) -> &[f64] {
        let n = self.sys.n;
        match self.x0 {
            InitialStates::One(x) => x,
            InitialStates::PerRun(x) => &x[run * n..(run + 1) * n],
        }
    }

    /// Input of `run` at step `k` (None when u = 0).
    #[inline(always)]
    fn input(&self, run: usize, k: usize) -> Option<&[f64]> {
        let m = self.sys.m;
        match self.u {
            InputSeries::None => None,
            InputSeries::Constant(u) => Some(u),
            InputSeries::Shared(u) => Some(&u[k * m..(k + 1) * m]),
            InputSeries::PerRun(u) => {
                let at = (run * self.steps + k) * m;
                Some(&u[at..at + m])
            }
        }
    }
}

/// All states: a flat runs × (steps + 1) × n array (row-major).
pub fn simulate(prob: &Problem, threads: Option<usize>) -> Result<Vec<f64>> {
    prob.check_shapes()?;
    let n = prob.sys.n;
    let per_run = checked_len("x", &[prob.steps + 1, n])?;
    let mut out = alloc_f64("x", &[prob.runs, prob.steps + 1, n])?;
    checked_run(prob, threads, &mut out, per_run, true)?;
    Ok(out)
}

/// Final states only: a flat runs × n array; memory O(N n).
pub fn propagate(prob: &Problem, threads: Option<usize>) -> Result<Vec<f64>> {
    prob.check_shapes()?;
    let n = prob.sys.n;
    let mut out = alloc_f64("x", &[prob.runs, n])?;
    checked_run(prob, threads, &mut out, n, false)?;
    Ok(out)
}

/// The inputs' check and the run (shapes checked already): a long run checks its inputs beside
/// the kernel, anything else before it; then the cancellation token.
fn checked_run(
    prob: &Problem,
    threads: Option<usize>,
    out: &mut [f64],
    per_run: usize,
    all: bool,
) -> Result<()> {
    if prob.runs == 1 && prob.steps >= LONG_RUN {
        long_run(prob, threads, out, all)?;
    } else {
        prob.check_inputs(prob.runs == 1)?;
        run_all(prob, threads, out, per_run, all)?;
    }
    prob.interrupted()
}

/// Steps from which one run is a "long run" (a second core pays for itself).
const LONG_RUN: usize = 1 << 16;

/// One long run is a chain of dependent steps on one core; meanwhile another core checks the
/// inputs and (for all states) faults in the output pages ahead of the kernel. With one thread
/// the second task runs after the first. Non-finite inputs are reported as by the other paths
/// (the states computed from them are dropped).
fn long_run(prob: &Problem, threads: Option<usize>, out: &mut [f64], all: bool) -> Result<()> {
    let (addr, bytes) = (out.as_mut_ptr() as usize, out.len() * 8);
    let (_, inputs) = threads::install(threads, || {
        rayon::join(
            || single(prob, out, all),
            || {
                if all {
                    crate::alloc::populate(addr, bytes);
                }
                prob.check_inputs(true)
            },
        )
    })?;
    inputs
}

/// [`propagate`] (`all` false) or [`simulate`] (`all` true) with the dense block kernel for
/// every batch, the kernel that defines the bits: for tests and benchmarks.
#[doc(hidden)]
pub fn run_dense(prob: &Problem, threads: Option<usize>, all: bool) -> Result<Vec<f64>> {
    prob.validate()?;
    let n = prob.sys.n;
    let per_run = if all {
        checked_len("x", &[prob.steps + 1, n])?
    } else {
        n
    };
    let mut out = alloc_f64("x", &[prob.runs, per_run])?;
    threads::install(threads, || {
        out.par_chunks_mut(LANES * per_run)
            .enumerate()
            .for_each(|(b, chunk)| block(prob, b * LANES, chunk.len() / per_run, chunk, all))
    })?;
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
    let (sparse, full) = prob.sys.programs();
    let w = program::width();
    let bad_input = AtomicBool::new(false);
    let chunk = |(b, chunk): (usize, &mut [f64])| {
        let (first, count) = (b * w, chunk.len() / per_run);
        match program::run(sparse, prob, first, count, chunk, all) {
            Some(true) => {}
            Some(false) => {
                if let Some(full) = full {
                    program::run(full, prob, first, count, chunk, all);
                }
            }
            None => bad_input.store(true, Ordering::Relaxed),
        }
    };
    let (xt, ut) = sparse.terms();
    let ut = if matches!(prob.u, InputSeries::None) {
        0
    } else {
        ut
    };
    let work = (prob.runs as f64) * (prob.steps as f64) * ((xt + ut + prob.sys.n) as f64);
    if work < PARALLEL_WORK {
        out.chunks_mut(w * per_run).enumerate().for_each(chunk);
    } else {
        threads::install(threads, || {
            out.par_chunks_mut(w * per_run).enumerate().for_each(chunk)
        })?;
    }
    match prob.u {
        // A chunk met a non-finite per-run input: name the first one.
        InputSeries::PerRun(u) if bad_input.load(Ordering::Relaxed) => all_finite("u", u),
        _ => Ok(()),
    }
}

/// Multiply-adds below which a batch runs on the calling thread: a pool's dispatch costs more
/// than a second thread saves. Measured on the shared 2-core VM (f450 ZOH, shared u, T = 100):
/// 2 threads were no faster than 1 up to N = 64 (3.2e5 terms: 84 vs 64 µs) and gained at
/// best 15% at N = 128 (6.4e5: 108 vs 127 µs).
const PARALLEL_WORK: f64 = 1e6;

/// One run: the column program for the common sizes, the dense kernel for the others and
/// when the run met a non-finite state (and the column program left something out).
fn single(prob: &Problem, out: &mut [f64], all: bool) {
    let c = prob.sys.columns();
    match columns::run(c, prob, out, all) {
        Some(true) => {}
        Some(false) if !c.pruned => {}
        _ => dense::single(prob, out, all),
    }
}

mod columns;
mod dense;
mod masked;
mod patterns;
mod program;
mod stage;
#[cfg(test)]
mod tests;

use columns::Columns;
use dense::block;
use program::Program;
