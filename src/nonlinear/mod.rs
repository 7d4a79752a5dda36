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

use crate::error::{Error, Result};
use crate::kernel::plant::{rigid_derivative, Plant, RigidAero, RigidBody};
use crate::kernel::step::rk4;
use crate::kernel::vehicle::{clip_lanes, mix_lanes, VehicleLanes};
use crate::kernel::Lanes;

mod batch;
pub(crate) mod jacobian;

pub use crate::kernel::open_loop::InputKind;
pub use crate::kernel::sincos::{sincos, SINCOS_MAX};
pub use crate::kernel::status::RunStatus;
pub use crate::kernel::step::{StepStatus, SINGULAR_COS};
pub use crate::kernel::vehicle::Vehicle;
pub use batch::{gather_with_motors, propagate, simulate, Batch, BatchResult};
pub use jacobian::{linearize, linearize_effects, linearize_wrench};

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

/// The derivative with the vehicle's effects: `x` of 12 states, or 16 with lagged motors (the
/// produced forces last; then `Ḟ = (u − F) / τ` and the wrench is that of the produced forces),
/// under the rotor forces (or, with `wrench_input`, the wrench) `u` used as given, in the wind
/// `wind` (felt through drag). Checks as [`derivative_checked`]; errors name `"x"`, `"F"`,
/// `"wind"`.
pub fn derivative_effects(
    plant: &Vehicle,
    x: &[f64],
    u: &[f64; 4],
    wrench_input: bool,
    wind: &[f64; 3],
) -> Result<Vec<f64>> {
    let motors = plant.effects.has_motors();
    let n = if motors { 16 } else { 12 };
    if x.len() != n {
        return Err(Error::value(
            "x",
            format!("must have {n} states, got {}", x.len()),
        ));
    }
    crate::validate::all_finite("wind", wind)?;
    let x12: [f64; 12] = std::array::from_fn(|j| x[j]);
    derivative_checked(plant, &x12, u, wrench_input)?;
    crate::validate::all_finite("x", x)?;
    let vl = VehicleLanes::<1>::splat(plant);
    let fc: [f64; 4] = if wrench_input {
        std::array::from_fn(|r| {
            let m = &plant.mixer_inv[r];
            (m[0] * u[0] + m[1] * u[1]) + (m[2] * u[2] + m[3] * u[3])
        })
    } else {
        *u
    };
    let w = if motors {
        wrench(plant, &[x[12], x[13], x[14], x[15]])
    } else if wrench_input {
        *u
    } else {
        wrench(plant, u)
    };
    let (d, _) = RigidAero.derivative(&vl, &one(&x12), &one(&w), None, &one(wind));
    let mut out = unone(&d).to_vec();
    if motors {
        for j in 0..4 {
            out.push((fc[j] - x[12 + j]) / plant.effects.motor_tau);
        }
    }
    Ok(out)
}

/// Clip each rotor force to `[0, fmax]`; the flag says whether any was clipped.
pub fn clip_forces(plant: &Vehicle, f: &[f64; 4]) -> ([f64; 4], bool) {
    let (c, s) = clip_lanes(&VehicleLanes::<1>::splat(plant), &one(f));
    (unone(&c), s[0] != 0)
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

#[cfg(test)]
mod tests;
