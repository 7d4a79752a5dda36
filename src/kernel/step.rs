//! One step: classic RK4 (the only one of the crate), the per-lane step status, and the rule
//! that takes a step only in the lanes where it succeeded.
//!
//! A step is *singular* when, in any of the four RK4 stage states or in the new state, the
//! plant's regularity (cos θ for the rigid body) is below [`SINGULAR_COS`] in magnitude or
//! changes sign (θ crossed ±π/2 within the step), or when the step leaps too far to tell (the
//! rigid body's pitch moved by more than π/2: it may have crossed ±π/2 and come back to the same
//! sign of cos θ). A step is *non-finite* when the new state has
//! a NaN or an infinity. In both cases the step is not taken.

use super::lanes::Lanes;
use super::plant::{Plant, State};
use super::vehicle::VehicleLanes;

/// Threshold of the Euler-kinematics singularity: a step is singular when `|cos θ|` falls below
/// this value in any RK4 stage (|θ ∓ π/2| < 1e-6 rad), or when `cos θ` changes sign in the step.
pub const SINGULAR_COS: f64 = 1e-6;

/// Outcome of one RK4 step of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepStatus {
    /// The step was taken.
    Ok,
    /// The Euler kinematics were (near-)singular in the step; the state was left unchanged.
    Singular,
    /// The new state would not be finite; the state was left unchanged.
    NonFinite,
}

/// The loops over the twelve components of a state below are written out with `each!`:
/// rolled, LLVM vectorized them *across* components, with a gather of eight strided values per
/// operand (on Zen 5 it made the nonlinear step half as fast); written out, each component's
/// lane operation is one vector instruction.
macro_rules! each_component {
    ($j:ident => $body:block) => {
        each!($j in [0 1 2 3 4 5 6 7 8 9 10 11] $body)
    };
}

/// `x + h k`, lane by lane (an RK4 stage state).
#[inline(always)]
pub fn axpy<const W: usize>(x: &State<W>, h: Lanes<W>, k: &State<W>) -> State<W> {
    let mut y = [Lanes::splat(0.0); 12];
    each_component!(J => {
        y[J] = x[J] + h * k[J];
    });
    y
}

/// One classic RK4 step of `plant` under the wrench `w` held over the step, with an optional
/// extra world-frame acceleration held too (added to v̇ in every stage). Returns the new state
/// (not applied) and per lane the status (`Ok`, `Singular`, `NonFinite`; singular first).
#[inline(always)]
pub fn rk4<const W: usize, P: Plant<W>>(
    plant: &P,
    pl: &VehicleLanes<W>,
    x: &State<W>,
    w: &[Lanes<W>; 4],
    extra: Option<&[Lanes<W>; 3]>,
    dt: f64,
) -> (State<W>, [StepStatus; W]) {
    let calm = [Lanes::splat(0.0); 3];
    rk4_staged(plant, pl, x, [w, w, w], extra, &calm, dt)
}

/// [`rk4`] with a wrench per stage time (`w[0]` at t = 0, `w[1]` at dt/2 for stages 2 and 3,
/// `w[2]` at dt: a lagged motor's exact forces) and the wind held over the step.
#[inline(always)]
pub fn rk4_staged<const W: usize, P: Plant<W>>(
    plant: &P,
    pl: &VehicleLanes<W>,
    x: &State<W>,
    w: [&[Lanes<W>; 4]; 3],
    extra: Option<&[Lanes<W>; 3]>,
    wind: &[Lanes<W>; 3],
    dt: f64,
) -> (State<W>, [StepStatus; W]) {
    let two = Lanes::splat(2.0);
    // The sum ((k1 + 2 k2) + 2 k3) + k4 is accumulated stage by stage (same operation order).
    let (mut k, c1) = plant.derivative(pl, x, w[0], extra, wind);
    let mut acc = k;
    let mut cos = [c1; 5];
    // Stages 2..4 as a loop that is not unrolled (an opaque trip count): one copy of the stage
    // code keeps the kernel small enough for the CPU's decoded-instruction cache.
    let h = [0.5 * dt, 0.5 * dt, dt];
    let stages = std::hint::black_box(3usize).min(3);
    for s in 0..stages {
        if s > 0 {
            each_component!(J => {
                acc[J] = acc[J] + two * k[J];
            });
        }
        // stages 2 and 3 (s = 0, 1) at t + dt/2, stage 4 at t + dt
        let ws = if s == 2 { w[2] } else { w[1] };
        let (kn, c) = plant.derivative(pl, &axpy(x, Lanes::splat(h[s]), &k), ws, extra, wind);
        k = kn;
        cos[s + 1] = c;
    }
    let dt6 = Lanes::splat(dt / 6.0);
    let mut xn = [Lanes::splat(0.0); 12];
    // Per lane: is every component of the new state finite (|v| < ∞ is false for NaN too).
    let mut finite = [true; W];
    each_component!(J => {
        xn[J] = x[J] + dt6 * (acc[J] + k[J]);
        for i in 0..W {
            finite[i] &= xn[J].0[i].abs() < f64::INFINITY;
        }
    });
    cos[4] = plant.regularity(&xn);
    let mut status = step_status(&cos, &finite);
    let leaps = plant.leaps(x, &xn);
    for i in 0..W {
        if leaps[i] && status[i] == StepStatus::Ok {
            status[i] = StepStatus::Singular;
        }
    }
    (xn, status)
}

/// Take the new state `xn` in the lanes that are active and whose step is `Ok`; the others keep
/// `x`. Returns true when some active lane failed (the caller then records and stops it).
#[inline(always)]
pub fn apply_step<const W: usize>(
    x: &mut State<W>,
    xn: &State<W>,
    code: &[StepStatus; W],
    active: &[bool; W],
) -> bool {
    let mut take = [false; W];
    let mut failed = false;
    for i in 0..W {
        take[i] = active[i] && code[i] == StepStatus::Ok;
        failed |= active[i] && code[i] != StepStatus::Ok;
    }
    if take.iter().all(|&t| t) {
        // The common case: every lane steps. Copied component by component: as one 768-byte
        // assignment it was a call of `memcpy`, around which every live vector register of the
        // flight loop was saved and restored.
        each_component!(J => {
            x[J] = xn[J];
        });
    } else {
        for j in 0..12 {
            for i in 0..W {
                x[j].0[i] = if take[i] { xn[j].0[i] } else { x[j].0[i] };
            }
        }
    }
    failed
}

/// Status of an RK4 step per lane from the cos θ of its four stages and of the new state, and
/// `finite` (true where every component of the new state is finite). Singular: some |cos θ|
/// below [`SINGULAR_COS`] (or NaN), or a sign change of cos θ within the step (θ crossed ±π/2).
#[inline(always)]
pub fn step_status<const W: usize>(cos: &[Lanes<W>; 5], finite: &[bool; W]) -> [StepStatus; W] {
    let c1 = cos[0];
    let mut regular = [true; W];
    for c in cos {
        for i in 0..W {
            regular[i] &= (c.0[i].abs() >= SINGULAR_COS) & (c1.0[i] * c.0[i] > 0.0);
        }
    }
    let mut status = [StepStatus::Ok; W];
    for i in 0..W {
        status[i] = if !regular[i] {
            StepStatus::Singular
        } else if !finite[i] {
            StepStatus::NonFinite
        } else {
            StepStatus::Ok
        };
    }
    status
}
