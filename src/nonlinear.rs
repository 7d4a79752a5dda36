//! Nonlinear Newton–Euler quadcopter model: derivative, RK4, batch propagation and linearization.
//!
//! Frame, signs and ordering follow the project's conventions (README, "Conventions": NED, ZYX
//! Euler angles, thrust along body −z). State (12): `[x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r]`
//! (world position, world velocity, Euler angles, body rates). Inputs: rotor forces
//! `[F1, F2, F3, F4]` (N) or the wrench `[T, τx, τy, τz]` (N, N·m), related by the mixer
//! `[T, τ] = M F` of the layout. The equations are those of [`crate::kernel::plant::RigidBody`].
//!
//! # Numerics
//!
//! * `T/m` is computed as `T · inv_mass`, where `inv_mass` is `1/m` nudged by at most a few ulps
//!   so that `(m g) · inv_mass == g` exactly: hover (all `F = m g / 4`, thrust summed pairwise
//!   `(F1 + F2) + (F3 + F4)`) is then an exact equilibrium, and zero thrust gives `z̈ = g` exactly.
//! * sin/cos: [`crate::kernel::sincos`] (≤ 1 ulp, branch-free, vectorizable).
//! * No fused multiply-add is ever used and every operation is lane-local, so results are
//!   bit-identical for any SIMD width, any thread count and any position of a run in a batch:
//!   run i alone equals run i inside a batch of N, and [`rk4_step`] equals the batch kernel.
//!
//! # Singularities and failures
//!
//! A step is *singular* when, in any of the four RK4 stage states or in the new state,
//! `|cos θ| < SINGULAR_COS` (1e-6), or when `cos θ` does not have the same sign in all five of
//! them (θ crossed ±π/2 within the step). A step is *non-finite* when the new state has a NaN or an
//! infinity. In both cases the run is frozen at its last valid state (the state before the step),
//! its status records the 0-based index k of the failing step (the step from `x[k]` to `x[k+1]`),
//! and it is no longer integrated; other runs of the batch are unaffected.
//!
//! # Performance
//!
//! Batch propagation flies structure-of-arrays blocks of [`LANES`] runs through the one flight
//! loop of [`crate::kernel`] (open loop: inputs from arrays), one block per rayon task, the whole
//! time loop of a block in registers / L1, compiled per vector level and chosen at run time.

use crate::alloc::{alloc_f64, try_vec};
use crate::arrays::{InitialStates, InputSeries};
use crate::error::{Error, Result};
use crate::kernel::cancel::Cancel;
use crate::kernel::fleet::PlantKind;
use crate::kernel::fly::{Calm, Flight, Observer};
use crate::kernel::lanes::gather;
use crate::kernel::motors::Instant;
use crate::kernel::open_loop::{FromArrays, InputLayout};
use crate::kernel::plant::{rigid_derivative, RigidBody, State};
use crate::kernel::step::rk4;
use crate::kernel::vehicle::{clip_lanes, mix_lanes, VehicleLanes};
use crate::kernel::{fly_block, Lanes, LANES};
use crate::params::QuadParams;
use crate::threads;
use crate::validate::checked_len;
use nalgebra::DMatrix;
use rayon::prelude::*;

pub use crate::kernel::open_loop::InputKind;
pub use crate::kernel::sincos::{sincos, SINCOS_MAX};
pub use crate::kernel::status::RunStatus;
pub use crate::kernel::step::{StepStatus, SINGULAR_COS};
pub use crate::kernel::vehicle::Vehicle;

// ---------------------------------------------------------------------------------------------
// Single-run API
// ---------------------------------------------------------------------------------------------

#[inline(always)]
fn one<const N: usize>(a: &[f64; N]) -> [Lanes<1>; N] {
    a.map(|v| Lanes([v]))
}

#[inline(always)]
fn unone<const N: usize>(a: &[Lanes<1>; N]) -> [f64; N] {
    a.map(|v| v.0[0])
}

/// Mixer of the plant: `[T, τx, τy, τz] = M F` (the exact arithmetic of the kernels).
pub fn wrench(plant: &Vehicle, f: &[f64; 4]) -> [f64; 4] {
    unone(&mix_lanes(&VehicleLanes::<1>::splat(plant), &one(f)))
}

/// State derivative for rotor forces `f` used as given (no clipping). At a singular attitude
/// (cos θ = 0) the Euler rates are not finite; see [`derivative_checked`].
pub fn derivative(plant: &Vehicle, x: &[f64; 12], f: &[f64; 4]) -> [f64; 12] {
    derivative_wrench(plant, x, &wrench(plant, f))
}

/// State derivative for a wrench `w = [T, τx, τy, τz]`.
pub fn derivative_wrench(plant: &Vehicle, x: &[f64; 12], w: &[f64; 4]) -> [f64; 12] {
    unone(&rigid_derivative(&VehicleLanes::<1>::splat(plant), &one(x), &one(w)).0)
}

/// [`derivative`] (or, with `wrench_input`, [`derivative_wrench`]) with checks: `x` and `u`
/// finite, `|cos θ| ≥ SINGULAR_COS`. Errors name `"x"` or `"F"`.
pub fn derivative_checked(
    plant: &Vehicle,
    x: &[f64; 12],
    u: &[f64; 4],
    wrench_input: bool,
) -> Result<[f64; 12]> {
    crate::validate::all_finite("x", x)?;
    crate::validate::all_finite("F", u)?;
    let c = x[7].cos();
    if !(c.abs() >= SINGULAR_COS) {
        return Err(Error::value(
            "x",
            format!(
                "pitch θ = {} is at the Euler-angle singularity (|cos θ| < {SINGULAR_COS})",
                x[7]
            ),
        ));
    }
    Ok(if wrench_input {
        derivative_wrench(plant, x, u)
    } else {
        derivative(plant, x, u)
    })
}

/// Clip each rotor force to `[0, fmax]`; the flag says whether any was clipped.
pub fn clip_forces(plant: &Vehicle, f: &[f64; 4]) -> ([f64; 4], bool) {
    let (c, s) = clip_lanes(&VehicleLanes::<1>::splat(plant), &one(f));
    (unone(&c), s[0])
}

/// One RK4 step with rotor forces `f` held over the step, used as given (clip first with
/// [`clip_forces`] to reproduce the batch engines). `x` is updated only when the result is `Ok`.
pub fn rk4_step(plant: &Vehicle, x: &mut [f64; 12], f: &[f64; 4], dt: f64) -> StepStatus {
    let w = wrench(plant, f);
    rk4_step_wrench(plant, x, &w, dt)
}

/// One RK4 step with the wrench `w` held over the step. `x` is updated only when `Ok`.
pub fn rk4_step_wrench(plant: &Vehicle, x: &mut [f64; 12], w: &[f64; 4], dt: f64) -> StepStatus {
    let (xn, st) = rk4(
        &RigidBody,
        &VehicleLanes::<1>::splat(plant),
        &one(x),
        &one(w),
        None,
        dt,
    );
    if st[0] == StepStatus::Ok {
        *x = unone(&xn);
    }
    st[0]
}

// ---------------------------------------------------------------------------------------------
// Batch API
// ---------------------------------------------------------------------------------------------

/// Result of [`propagate`] / [`simulate`].
#[derive(Debug, Clone, PartialEq)]
pub struct BatchResult {
    /// Number of runs N.
    pub runs: usize,
    /// Number of steps T.
    pub steps: usize,
    /// `propagate`: final states, N × 12; `simulate`: all states, N × (T+1) × 12 (row-major).
    /// A frozen run keeps its last valid state from the failing step on.
    pub states: Vec<f64>,
    /// Per run: number of integrated steps in which at least one rotor force was clipped.
    pub saturated_steps: Vec<u64>,
    /// Per run: ok, or singular / non-finite at a step.
    pub status: Vec<RunStatus>,
}

/// Writes every state of the block's runs into their rows of the trajectory array.
struct Rows<'a> {
    out: &'a mut [f64],
    row: usize,
}

impl Observer<LANES> for Rows<'_> {
    #[inline(always)]
    fn state(&mut self, k: usize, x: &State<LANES>, _: &[bool; LANES]) {
        for (i, chunk) in self.out.chunks_exact_mut(self.row).enumerate() {
            for j in 0..12 {
                chunk[k * 12 + j] = x[j].0[i];
            }
        }
    }
}

/// Validate a batch and return the number of runs N.
fn batch_size(x0: InitialStates, u: InputSeries, dt: f64, steps: usize) -> Result<usize> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::value(
            "dt",
            format!("must be a finite number > 0, got {dt}"),
        ));
    }
    let seq = checked_len("F", &[steps, 4])
        .map_err(|_| Error::value("steps", format!("{steps} is too large")))?;
    let nx = match x0 {
        InitialStates::One(s) => {
            if s.len() != 12 {
                return Err(Error::value(
                    "x0",
                    format!("expected one state of 12 values, got {}", s.len()),
                ));
            }
            crate::validate::all_finite("x0", s)?;
            None
        }
        InitialStates::PerRun(s) => {
            if s.len() % 12 != 0 {
                return Err(Error::value(
                    "x0",
                    format!("expected N × 12 values, got {}", s.len()),
                ));
            }
            crate::validate::all_finite("x0", s)?;
            Some(s.len() / 12)
        }
    };
    let (nf, data) = match u {
        InputSeries::None => {
            return Err(Error::value(
                "F",
                "the nonlinear model needs inputs (4 per step)",
            ))
        }
        InputSeries::Constant(f) => {
            if f.len() != 4 {
                return Err(Error::value(
                    "F",
                    format!("expected 4 values, got {}", f.len()),
                ));
            }
            (None, f)
        }
        InputSeries::Shared(f) => {
            if f.len() != seq {
                return Err(Error::value(
                    "F",
                    format!(
                        "expected steps × 4 = {steps} × 4 = {seq} values, got {}",
                        f.len()
                    ),
                ));
            }
            (None, f)
        }
        InputSeries::PerRun(f) => {
            if seq == 0 {
                return Err(Error::value(
                    "steps",
                    "must be > 0 with per-run inputs (N × steps × 4)",
                ));
            }
            if f.len() % seq != 0 {
                return Err(Error::value(
                    "F",
                    format!(
                        "expected N × steps × 4 = N × {steps} × 4 values, got {}",
                        f.len()
                    ),
                ));
            }
            (Some(f.len() / seq), f)
        }
    };
    crate::validate::all_finite("F", data)?;
    match (nx, nf) {
        (Some(a), Some(b)) if a != b => Err(Error::value(
            "F",
            format!("per-run inputs are for {b} runs but x0 has {a} runs"),
        )),
        (Some(a), _) => Ok(a),
        (None, Some(b)) => Ok(b),
        (None, None) => Ok(1),
    }
}

#[allow(clippy::too_many_arguments)]
fn run_batch(
    plant: &Vehicle,
    x0: InitialStates,
    u: InputSeries,
    input: InputKind,
    dt: f64,
    steps: usize,
    threads: Option<usize>,
    cancel: &Cancel,
    keep_all: bool,
) -> Result<BatchResult> {
    let n = batch_size(x0, u, dt, steps)?;
    let rows = if keep_all {
        steps
            .checked_add(1)
            .ok_or_else(|| Error::value("steps", format!("{steps} is too large")))?
    } else {
        1
    };
    let mut states = alloc_f64(
        if keep_all {
            "trajectories"
        } else {
            "final states"
        },
        &[n, rows, 12],
    )?;
    let mut status = try_vec("status", n, RunStatus::Ok)?;
    let mut sat = try_vec("saturated_steps", n, 0u64)?;
    let (x0s, x0_per_run) = match x0 {
        InitialStates::One(s) => (s, false),
        InitialStates::PerRun(s) => (s, true),
    };
    let (data, layout) = match u {
        InputSeries::None => return Err(Error::value("F", "the nonlinear model needs inputs")),
        InputSeries::Constant(f) => (f, InputLayout::Constant),
        InputSeries::Shared(f) => (f, InputLayout::Shared),
        InputSeries::PerRun(f) => (f, InputLayout::PerRun),
    };
    let vl = VehicleLanes::splat(plant);
    let flight = Flight {
        dt,
        steps,
        envelope: None,
        cancel,
    };
    let row = rows * 12;
    let fly_one = |b: usize, out: &mut [f64], st: &mut [RunStatus], sa: &mut [u64]| -> bool {
        let lanes = st.len();
        let first = b * LANES;
        let x: State<LANES> = gather(x0s, x0_per_run, first, lanes);
        let mut drive = FromArrays::new(data, layout, input, steps, first, lanes, &vl);
        let o = if keep_all {
            let mut rows = Rows { out, row };
            fly_block(
                PlantKind::Nonlinear,
                &flight,
                &vl,
                x,
                lanes,
                &mut drive,
                &mut Calm,
                &mut rows,
                &mut Instant,
            )
        } else {
            let o = fly_block(
                PlantKind::Nonlinear,
                &flight,
                &vl,
                x,
                lanes,
                &mut drive,
                &mut Calm,
                &mut crate::kernel::fly::Nothing,
                &mut Instant,
            );
            Rows { out, row }.state(0, &o.x, &[true; LANES]);
            o
        };
        st.copy_from_slice(&o.status[..lanes]);
        sa.copy_from_slice(&o.sat_steps[..lanes]);
        o.cancelled
    };
    if n > 0 {
        let chunk = LANES * row;
        let cancelled = threads::install(threads, || {
            states
                .par_chunks_mut(chunk)
                .zip(status.par_chunks_mut(LANES))
                .zip(sat.par_chunks_mut(LANES))
                .enumerate()
                .map(|(b, ((o, s), c))| !cancel.is_cancelled() && fly_one(b, o, s, c))
                .reduce(|| false, |a, b| a | b)
        })?;
        if cancelled || cancel.is_cancelled() {
            return Err(Error::Interrupted);
        }
    }
    Ok(BatchResult {
        runs: n,
        steps,
        states,
        saturated_steps: sat,
        status,
    })
}

/// Propagate N runs over `steps` RK4 steps of `dt` and return the final states (N × 12).
/// Memory O(N · 12). See [`InitialStates`], [`InputSeries`], [`InputKind`]; N is taken from
/// whichever of `x0` / `u` is per-run (they must agree), else 1. Errors name `"dt"`, `"x0"`,
/// `"F"`, `"steps"`; [`Error::Interrupted`] once `cancel` is cancelled.
#[allow(clippy::too_many_arguments)]
pub fn propagate(
    plant: &Vehicle,
    x0: InitialStates,
    u: InputSeries,
    input: InputKind,
    dt: f64,
    steps: usize,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<BatchResult> {
    run_batch(plant, x0, u, input, dt, steps, threads, cancel, false)
}

/// Like [`propagate`] but keep every state: N × (T+1) × 12, row-major, `x[0] = x0`.
#[allow(clippy::too_many_arguments)]
pub fn simulate(
    plant: &Vehicle,
    x0: InitialStates,
    u: InputSeries,
    input: InputKind,
    dt: f64,
    steps: usize,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<BatchResult> {
    run_batch(plant, x0, u, input, dt, steps, threads, cancel, true)
}

// ---------------------------------------------------------------------------------------------
// Linearization
// ---------------------------------------------------------------------------------------------

/// Analytic Jacobian (A = ∂f/∂x, 12 × 12; B = ∂f/∂u, 12 × 4) at `(x_eq, f_eq)` with respect to the
/// rotor forces (clipping ignored: the smooth model). `B = B_wrench · M`. At hover (state 0,
/// all F = m g / 4) this is exactly the linear 6DOF model with rotor inputs (`model_6dof(p, Rotor)`).
/// Errors: non-finite input, or `|cos θ| < SINGULAR_COS` (names `"x_eq"` / `"f_eq"`).
pub fn linearize(
    p: &QuadParams,
    x_eq: &[f64; 12],
    f_eq: &[f64; 4],
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let plant = Vehicle::new(p)?;
    crate::validate::all_finite("f_eq", f_eq)?;
    let w = wrench(&plant, f_eq);
    let (a, bw) = jacobian(&plant, x_eq, &w)?;
    let m = DMatrix::from_fn(4, 4, |i, j| plant.mixer[i][j]);
    Ok((a, bw * m))
}

/// Analytic Jacobian with respect to the wrench `[T, τx, τy, τz]` (B is 12 × 4, B_U of the
/// linear model is this B at hover: only T enters as `T − m g`, with the same derivative).
pub fn linearize_wrench(
    p: &QuadParams,
    x_eq: &[f64; 12],
    w_eq: &[f64; 4],
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let plant = Vehicle::new(p)?;
    crate::validate::all_finite("w_eq", w_eq)?;
    jacobian(&plant, x_eq, w_eq)
}

fn jacobian(plant: &Vehicle, x: &[f64; 12], w: &[f64; 4]) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    crate::validate::all_finite("x_eq", x)?;
    let (sf, cf) = sincos(x[6]);
    let (st, ct) = sincos(x[7]);
    let (ss, cs) = sincos(x[8]);
    if !(ct.abs() >= SINGULAR_COS) {
        return Err(Error::value(
            "x_eq",
            format!(
                "pitch θ = {} is at the Euler-angle singularity (|cos θ| < {SINGULAR_COS})",
                x[7]
            ),
        ));
    }
    let (p, q, r) = (x[9], x[10], x[11]);
    let a = w[0] * plant.inv_mass;
    let mut am = DMatrix::zeros(12, 12);
    let mut bm = DMatrix::zeros(12, 4);
    for i in 0..3 {
        am[(i, i + 3)] = 1.0;
    }
    // v̇ = g e3 − a c3, c3 = R e3.
    let c3 = [cs * st * cf + ss * sf, ss * st * cf - cs * sf, ct * cf];
    let dphi = [-cs * st * sf + ss * cf, -ss * st * sf - cs * cf, -ct * sf];
    let dth = [cs * ct * cf, ss * ct * cf, -st * cf];
    let dpsi = [-ss * st * cf + cs * sf, cs * st * cf + ss * sf, 0.0];
    for i in 0..3 {
        am[(3 + i, 6)] = -a * dphi[i];
        am[(3 + i, 7)] = -a * dth[i];
        am[(3 + i, 8)] = -a * dpsi[i];
        bm[(3 + i, 0)] = -c3[i] * plant.inv_mass;
    }
    // Euler kinematics.
    let u = sf * q + cf * r;
    let v = cf * q - sf * r;
    let tt = st / ct;
    let ic = 1.0 / ct;
    am[(6, 6)] = tt * v;
    am[(6, 7)] = u * ic * ic;
    am[(6, 9)] = 1.0;
    am[(6, 10)] = tt * sf;
    am[(6, 11)] = tt * cf;
    am[(7, 6)] = -u;
    am[(7, 10)] = cf;
    am[(7, 11)] = -sf;
    am[(8, 6)] = v * ic;
    am[(8, 7)] = u * st * ic * ic;
    am[(8, 10)] = sf * ic;
    am[(8, 11)] = cf * ic;
    // Euler's equations.
    let [ix, iy, iz] = plant.inv_inertia;
    let [g0, g1, g2] = plant.gyro;
    am[(9, 10)] = -g0 * r * ix;
    am[(9, 11)] = -g0 * q * ix;
    am[(10, 9)] = -g1 * r * iy;
    am[(10, 11)] = -g1 * p * iy;
    am[(11, 9)] = -g2 * q * iz;
    am[(11, 10)] = -g2 * p * iz;
    bm[(9, 1)] = ix;
    bm[(10, 2)] = iy;
    bm[(11, 3)] = iz;
    Ok((am, bm))
}

#[cfg(test)]
#[path = "nonlinear_tests.rs"]
mod tests;
