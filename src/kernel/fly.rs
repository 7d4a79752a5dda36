//! The one flight loop: a block of up to `W` runs flown for a number of steps, whatever the
//! plant, the source of its inputs and what is recorded.
//!
//! Per step k, for the lanes still flying:
//! 1. the [`Drive`] gives the command held over the step (inputs read from arrays for an open
//!    loop, state feedback for a closed loop) and the wrench it makes;
//! 2. the [`Disturb`] adds a world force and a body torque per lane (if it is active);
//! 3. one RK4 step of the [`Plant`]; a lane whose step fails (singular, non-finite) is stopped
//!    and frozen at its last state;
//! 4. with an envelope, a lane whose new state is outside is stopped (it was checked at k = 0 too);
//! 5. the [`Observer`] sees the command and the new state.
//!
//! An estimating drive ([`Drive::ESTIMATES`]) also reports its estimate x̂[k] once it has made
//! the command of step k (and x̂[T] at the end, [`Drive::finish`]); the observer sees it after
//! x[k] ([`Observer::estimate`]). Other drives compile to the loop without it.
//!
//! Stopped lanes keep their state; the observer still sees every step, so a recorder writes
//! frozen states to the end. The [`Cancel`] token is polled every [`CANCEL_EVERY`] steps.

use super::cancel::Cancel;
use super::envelope::Envelope;
use super::lanes::{Flags, Lanes};
use super::motors::Rotors;
use super::plant::{Plant, State};
use super::status::RunStatus;
use super::step::{apply_step, rk4, rk4_staged, StepStatus};
use super::vehicle::{mix_lanes, VehicleLanes};

/// Steps between two polls of the cancellation token inside one block.
pub const CANCEL_EVERY: usize = 256;

/// The command held over one step, in full (what a recorder of inputs sees).
#[derive(Debug, Clone, Copy)]
pub struct Command<const W: usize> {
    /// What was commanded: the controller's U (closed loop) or the input read (open loop).
    pub u: [Lanes<W>; 4],
    /// The rotor forces applied after clipping (open loop with a wrench input: the wrench).
    pub f: [Lanes<W>; 4],
    /// Per rotor and lane: was the force clipped (under a staged feed-forward: at any of the
    /// step's three stage times).
    pub sat: [[bool; W]; 4],
}

impl<const W: usize> Default for Command<W> {
    fn default() -> Self {
        Command {
            u: [Lanes::splat(0.0); 4],
            f: [Lanes::splat(0.0); 4],
            sat: [[false; W]; 4],
        }
    }
}

/// Where the inputs come from.
pub trait Drive<const W: usize> {
    /// Whether a step that fails still counts as a saturated step (closed loop: yes, the
    /// command was applied; open loop: no, only taken steps count).
    const COUNT_FAILED_STEPS: bool;
    /// The wrench `[T, τx, τy, τz]` held over step `k` from state `x`, and per lane 1 if any
    /// rotor force was clipped (else 0).
    fn command(&mut self, k: usize, x: &State<W>, v: &VehicleLanes<W>)
        -> ([Lanes<W>; 4], Flags<W>);
    /// The last command in full (asked only by observers that record inputs).
    fn last(&self, v: &VehicleLanes<W>) -> Command<W>;
    /// The rotor forces commanded over step `k` (clipped, as the wrench of [`Drive::command`]
    /// is made of) and per lane 1 if any was clipped, for lagged motors; `produced` are the
    /// rotors' forces at the start of the step (state feedback may read them).
    fn rotors(
        &mut self,
        k: usize,
        x: &State<W>,
        produced: &[Lanes<W>; 4],
        v: &VehicleLanes<W>,
    ) -> ([Lanes<W>; 4], Flags<W>);
    /// The clipped rotor forces at the three RK4 stage times of step `k` (t_k, t_k + dt/2,
    /// t_k + dt) and per lane 1 if any was clipped at any stage, when the drive's command
    /// varies within the step (a staged feed-forward); `None` (the default) when it holds one
    /// command over the step.
    #[inline(always)]
    fn staged(
        &mut self,
        _k: usize,
        _x: &State<W>,
        _produced: Option<&[Lanes<W>; 4]>,
        _v: &VehicleLanes<W>,
    ) -> Option<([[Lanes<W>; 4]; 3], Flags<W>)> {
        None
    }
    /// True when the drive acts on an estimate of the state (else the loop never asks for it).
    const ESTIMATES: bool = false;
    /// The estimate x̂ of the last command (estimating drives only).
    #[inline(always)]
    fn estimate(&self) -> Option<&State<W>> {
        None
    }
    /// The Cholesky factor L (P = L Lᵀ, lower triangular) of the covariance of x − x̂ per lane,
    /// when the drive's filter keeps its own (the extended Kalman filter; for the NEES).
    #[inline(always)]
    fn cov_factor(&self) -> Option<&[[Lanes<W>; 12]; 12]> {
        None
    }
    /// After the last step T: bring the estimate to x̂[T] from the state x[T].
    #[inline(always)]
    fn finish(&mut self, _k: usize, _x: &State<W>) {}
}

/// Disturbances drawn per lane per step.
pub trait Disturb<const W: usize> {
    /// True when it adds anything (else the loop skips it at compile time).
    const ACTIVE: bool;
    /// True when it blows a wind (else the plant sees still air).
    const WIND: bool = false;
    /// World-frame force (N) and body torque (N m) of lane `i` at step `k`.
    fn draw(&mut self, k: usize, i: usize) -> ([f64; 3], [f64; 3]);
    /// The wind's world velocity per lane over step `k` (asked after the step's draws).
    #[inline(always)]
    fn wind(&mut self, _k: usize) -> [Lanes<W>; 3] {
        [Lanes::splat(0.0); 3]
    }
}

/// No disturbance.
pub struct Calm;

impl<const W: usize> Disturb<W> for Calm {
    const ACTIVE: bool = false;
    #[inline(always)]
    fn draw(&mut self, _: usize, _: usize) -> ([f64; 3], [f64; 3]) {
        ([0.0; 3], [0.0; 3])
    }
}

/// What the loop reports as it flies.
pub trait Observer<const W: usize> {
    /// True when [`Observer::input`] records anything (else the loop never builds a command).
    const INPUTS: bool = false;
    /// True when it must see every step, also once every lane has stopped (a recorder of
    /// trajectories); false lets the loop end early.
    const EVERY_STEP: bool = true;
    /// The state x[k] of every lane (after the envelope check), with the active mask.
    fn state(&mut self, k: usize, x: &State<W>, active: &[bool; W]);
    /// The command held over step k.
    #[inline(always)]
    fn input(&mut self, _k: usize, _cmd: &Command<W>) {}
    /// The produced rotor forces at step k (lagged motors only; after [`Observer::state`]).
    #[inline(always)]
    fn motors(&mut self, _k: usize, _f: &[Lanes<W>; 4]) {}
    /// The estimate x̂[k] of an estimating drive (after [`Observer::state`] of the same k).
    #[inline(always)]
    fn estimate(
        &mut self,
        _k: usize,
        _xhat: &State<W>,
        _cov_factor: Option<&[[Lanes<W>; 12]; 12]>,
    ) {
    }
}

/// Records nothing.
pub struct Nothing;

impl<const W: usize> Observer<W> for Nothing {
    const EVERY_STEP: bool = false;
    #[inline(always)]
    fn state(&mut self, _: usize, _: &State<W>, _: &[bool; W]) {}
}

/// Per-lane outcome of a block.
#[derive(Debug, Clone, Copy)]
pub struct Outcome<const W: usize> {
    /// Final states (a stopped lane: its frozen state).
    pub x: State<W>,
    /// Per lane: how it ended.
    pub status: [RunStatus; W],
    /// Per lane: steps with any rotor clipped.
    pub sat_steps: [u64; W],
    /// True when the token was cancelled before the last step (the outcome is incomplete).
    pub cancelled: bool,
    /// Final produced rotor forces (lagged motors; else zero).
    pub f: [Lanes<W>; 4],
}

/// The fixed part of a flight: step, number of steps, envelope, token.
#[derive(Debug, Clone, Copy)]
pub struct Flight<'a> {
    /// Plant step, s.
    pub dt: f64,
    /// Number of steps T.
    pub steps: usize,
    /// The envelope, if runs are stopped when they leave it.
    pub envelope: Option<Envelope>,
    /// Polled every [`CANCEL_EVERY`] steps.
    pub cancel: &'a Cancel,
}

/// Fly one block: lanes `0 .. lanes` from `x0` (the others are padding and do not fly), with
/// the rotors `motors` (instant, or lagged with their produced forces).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub fn fly<
    const W: usize,
    P: Plant<W>,
    D: Drive<W>,
    X: Disturb<W>,
    O: Observer<W>,
    M: Rotors<W>,
>(
    flight: &Flight,
    plant: &P,
    v: &VehicleLanes<W>,
    x0: State<W>,
    lanes: usize,
    drive: &mut D,
    disturb: &mut X,
    obs: &mut O,
    motors: &mut M,
) -> Outcome<W> {
    let mut x = x0;
    let mut status = [RunStatus::Ok; W];
    let mut active = [false; W];
    active[..lanes].iter_mut().for_each(|a| *a = true);
    let mut sat_steps = [0u64; W];
    if let Some(env) = &flight.envelope {
        env.check(&x, 0, &mut active, &mut status);
    }
    obs.state(0, &x, &active);
    if M::LAG {
        obs.motors(0, motors.produced());
    }
    let mut cancelled = false;
    for k in 0..flight.steps {
        if k.is_multiple_of(CANCEL_EVERY) && flight.cancel.is_cancelled() {
            cancelled = true;
            break;
        }
        if !active.iter().any(|&a| a) {
            if !O::EVERY_STEP {
                break;
            }
            if O::INPUTS {
                obs.input(k, &drive.last(v));
            }
            report_estimate(drive, obs, k);
            obs.state(k + 1, &x, &active);
            if M::LAG {
                obs.motors(k + 1, motors.produced());
            }
            continue;
        }
        if M::LAG {
            // Lagged rotors: the exact produced forces at the stage times, their wrenches,
            // the disturbance torque added to each, the wind held over the step.
            let (f, any_sat) = match drive.staged(k, &x, Some(motors.produced()), v) {
                Some((fc, sat)) => (motors.stages_of(&fc), sat),
                None => {
                    let (fc, sat) = drive.rotors(k, &x, motors.produced(), v);
                    (motors.stages(&fc), sat)
                }
            };
            report_estimate(drive, obs, k);
            if O::INPUTS {
                obs.input(k, &drive.last(v));
            }
            let (w, acc) = stage_wrenches(v, &f, disturb, k);
            let wind = if X::WIND {
                disturb.wind(k)
            } else {
                [Lanes::splat(0.0); 3]
            };
            let extra = if X::ACTIVE { Some(&acc) } else { None };
            let (xn, code) =
                rk4_staged(plant, v, &x, [&w[0], &w[1], &w[2]], extra, &wind, flight.dt);
            count_saturated::<W, D>(&mut sat_steps, &active, &code, &any_sat);
            let mut take = [false; W];
            for i in 0..W {
                take[i] = active[i] && code[i] == StepStatus::Ok;
            }
            motors.take(&f[2], &take);
            finish_step(&mut x, &xn, &code, &mut active, &mut status, k);
            if let Some(env) = &flight.envelope {
                env.check(&x, k + 1, &mut active, &mut status);
            }
            obs.state(k + 1, &x, &active);
            obs.motors(k + 1, motors.produced());
            continue;
        }
        if let Some((f, sat)) = drive.staged(k, &x, None, v) {
            // A command that varies within the step: its wrench at each RK4 stage time.
            report_estimate(drive, obs, k);
            if O::INPUTS {
                obs.input(k, &drive.last(v));
            }
            let (w, acc) = stage_wrenches(v, &f, disturb, k);
            let calm = [Lanes::splat(0.0); 3];
            let extra = if X::ACTIVE { Some(&acc) } else { None };
            let (xn, code) =
                rk4_staged(plant, v, &x, [&w[0], &w[1], &w[2]], extra, &calm, flight.dt);
            count_saturated::<W, D>(&mut sat_steps, &active, &code, &sat);
            finish_step(&mut x, &xn, &code, &mut active, &mut status, k);
            if let Some(env) = &flight.envelope {
                env.check(&x, k + 1, &mut active, &mut status);
            }
            obs.state(k + 1, &x, &active);
            continue;
        }
        let (wrench, any_sat) = drive.command(k, &x, v);
        report_estimate(drive, obs, k);
        if O::INPUTS {
            obs.input(k, &drive.last(v));
        }
        let (xn, code) = if X::ACTIVE {
            let mut w = wrench;
            let mut acc = [Lanes::splat(0.0); 3];
            for i in 0..W {
                let (force, torque) = disturb.draw(k, i);
                for j in 0..3 {
                    acc[j].0[i] = force[j] * v.inv_mass.0[i];
                    w[1 + j].0[i] += torque[j];
                }
            }
            rk4(plant, v, &x, &w, Some(&acc), flight.dt)
        } else {
            rk4(plant, v, &x, &wrench, None, flight.dt)
        };
        count_saturated::<W, D>(&mut sat_steps, &active, &code, &any_sat);
        finish_step(&mut x, &xn, &code, &mut active, &mut status, k);
        if let Some(env) = &flight.envelope {
            env.check(&x, k + 1, &mut active, &mut status);
        }
        obs.state(k + 1, &x, &active);
    }
    if D::ESTIMATES && !cancelled {
        drive.finish(flight.steps, &x);
        report_estimate(drive, obs, flight.steps);
    }
    Outcome {
        x,
        status,
        sat_steps,
        cancelled,
        f: *motors.produced(),
    }
}

/// The wrenches of the rotor forces `f` at the three stage times of step `k`, each with the
/// lane's disturbance torque added, and the disturbance's world acceleration (zero when the
/// disturbance is not active).
#[inline(always)]
fn stage_wrenches<const W: usize, X: Disturb<W>>(
    v: &VehicleLanes<W>,
    f: &[[Lanes<W>; 4]; 3],
    disturb: &mut X,
    k: usize,
) -> ([[Lanes<W>; 4]; 3], [Lanes<W>; 3]) {
    let mut w = [
        mix_lanes(v, &f[0]),
        mix_lanes(v, &f[1]),
        mix_lanes(v, &f[2]),
    ];
    let mut acc = [Lanes::splat(0.0); 3];
    if X::ACTIVE {
        for i in 0..W {
            let (force, torque) = disturb.draw(k, i);
            for j in 0..3 {
                acc[j].0[i] = force[j] * v.inv_mass.0[i];
                for ws in w.iter_mut() {
                    ws[1 + j].0[i] += torque[j];
                }
            }
        }
    }
    (w, acc)
}

/// Hand an estimating drive's estimate of step `k` to the observer.
#[inline(always)]
fn report_estimate<const W: usize, D: Drive<W>, O: Observer<W>>(drive: &D, obs: &mut O, k: usize) {
    if D::ESTIMATES {
        if let Some(e) = drive.estimate() {
            obs.estimate(k, e, drive.cov_factor());
        }
    }
}

/// Count the step as saturated in the lanes whose command clipped a rotor (and that flew it).
#[inline(always)]
fn count_saturated<const W: usize, D: Drive<W>>(
    sat_steps: &mut [u64; W],
    active: &[bool; W],
    code: &[StepStatus; W],
    any_sat: &Flags<W>,
) {
    for i in 0..W {
        let counted = if D::COUNT_FAILED_STEPS {
            active[i]
        } else {
            active[i] & (code[i] == StepStatus::Ok)
        };
        sat_steps[i] += counted as u64 & any_sat[i];
    }
}

/// Take the step where it succeeded; stop (and record) the active lanes where it failed.
#[inline(always)]
fn finish_step<const W: usize>(
    x: &mut State<W>,
    xn: &State<W>,
    code: &[StepStatus; W],
    active: &mut [bool; W],
    status: &mut [RunStatus; W],
    k: usize,
) {
    if apply_step(x, xn, code, active) {
        for i in 0..W {
            if active[i] && code[i] != StepStatus::Ok {
                active[i] = false;
                status[i] = RunStatus::failed(code[i], k);
            }
        }
    }
}
