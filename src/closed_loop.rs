//! Closed-loop flight: state feedback U = −K (x − x_ref) (+ feed-forward), the nominal mixer,
//! rotor saturation, and a nonlinear (Newton–Euler) or linear (the paper's 6DOF) plant.
//!
//! Per control period (zero-order hold, every `every` plant steps):
//! 1. U = −K (x − x_ref[k]) + ff[k] in the paper's inputs [U1..U4];
//! 2. F = M_nom⁻¹ (U + [m_nom g, 0, 0, 0]) with the controller's (nominal) mixer;
//! 3. each F_i clipped to [0, max_rotor_force] of the *flown* vehicle (upper limit only when set);
//! 4. one RK4 step of the plant with its own parameters and the wrench M_true F held:
//!    nonlinear, or linear ẋ = A x + B_U (M_true F − [m_true g, 0, 0, 0]).
//!
//! A run that leaves the flight envelope (|φ| or |θ| above `max_tilt`, a position coordinate
//! beyond `max_position`) at step k is frozen at x[k] and marked diverged from k on; a step
//! that would cross the Euler singularity or produce a non-finite state is not taken, and the
//! run is frozen at its last state. This kernel is shared by [`closed_loop`] and the Monte
//! Carlo engine; it works on blocks of [`LANES`] runs.

use crate::error::{all_finite, alloc_f64, checked_len, positive, Error, Result};
use crate::nonlinear::{
    apply_step, axpy, mix_lanes, rk4_accel, rk4_lanes, step_status, Plant, PlantLanes, StepStatus,
    LANES, V,
};
use crate::params::QuadParams;
use crate::simd::{simd_level, Simd};
use crate::threads;
use nalgebra::DMatrix;
use rayon::prelude::*;

/// The controller: gain, nominal inverse mixer, nominal hover thrust, control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller {
    /// K (4 × 12), row-major.
    pub k: [[f64; 12]; 4],
    /// M_nom⁻¹, row-major.
    pub minv: [[f64; 4]; 4],
    /// m_nom g_nom.
    pub thrust0: f64,
    /// Control period in plant steps (≥ 1).
    pub every: usize,
}

impl Controller {
    /// From a 4 × 12 gain (`u = −K (x − x_ref)`), the nominal vehicle and the control period.
    pub fn new(k: &DMatrix<f64>, nominal: &QuadParams, every: usize) -> Result<Self> {
        if k.nrows() != 4 || k.ncols() != 12 {
            return Err(Error::value(
                "K",
                format!("must be 4 x 12, got {} x {}", k.nrows(), k.ncols()),
            ));
        }
        all_finite("K", k.as_slice())?;
        nominal.validate()?;
        if every == 0 {
            return Err(Error::value("control_every", "must be >= 1"));
        }
        let mi = nominal.mixer_inverse();
        Ok(Controller {
            k: std::array::from_fn(|i| std::array::from_fn(|j| k[(i, j)])),
            minv: std::array::from_fn(|i| std::array::from_fn(|j| mi[(i, j)])),
            thrust0: nominal.mass * nominal.g,
            every,
        })
    }
}

/// Which plant flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlantModel {
    /// The Newton–Euler model of [`crate::nonlinear`].
    Nonlinear,
    /// The paper's (corrected) linear 6DOF model of the flown vehicle.
    Linear,
}

impl PlantModel {
    /// Parse `"nonlinear"` or `"linear"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "nonlinear" => Ok(PlantModel::Nonlinear),
            "linear" => Ok(PlantModel::Linear),
            _ => Err(Error::value(
                "plant",
                format!("unknown plant {s:?}; expected \"nonlinear\" or \"linear\""),
            )),
        }
    }
}

/// Flight envelope; `f64::INFINITY` switches a bound off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Largest |φ| and |θ|, rad.
    pub max_tilt: f64,
    /// Largest |x|, |y|, |z|, m.
    pub max_position: f64,
}

impl Envelope {
    /// No bounds (only singular or non-finite steps stop a run).
    pub const NONE: Envelope = Envelope {
        max_tilt: f64::INFINITY,
        max_position: f64::INFINITY,
    };

    /// Check the bounds are positive (or infinite).
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("max_tilt", self.max_tilt),
            ("max_position", self.max_position),
        ] {
            if !(v > 0.0) {
                return Err(Error::value(name, format!("must be > 0 (or inf), got {v}")));
            }
        }
        Ok(())
    }

    #[inline(always)]
    fn outside<const W: usize>(&self, x: &[V<W>; 12], i: usize) -> bool {
        let t = self.max_tilt;
        let p = self.max_position;
        let inside = x[6].0[i].abs() <= t
            && x[7].0[i].abs() <= t
            && x[0].0[i].abs() <= p
            && x[1].0[i].abs() <= p
            && x[2].0[i].abs() <= p;
        !inside
    }
}

/// Status of one closed-loop run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fate {
    /// Flew every step inside the envelope.
    Ok,
    /// Left the envelope at state index `step` (frozen at x[step]).
    Diverged {
        /// State index.
        step: usize,
    },
    /// Step `step` (x[step] → x[step+1]) would have crossed the Euler singularity.
    Singular {
        /// Step index.
        step: usize,
    },
    /// Step `step` would have produced a non-finite state.
    NonFinite {
        /// Step index.
        step: usize,
    },
}

impl Fate {
    /// Code for the bindings: 0 ok, 1 diverged, 2 singular, 3 non-finite.
    pub fn code(&self) -> i32 {
        match self {
            Fate::Ok => 0,
            Fate::Diverged { .. } => 1,
            Fate::Singular { .. } => 2,
            Fate::NonFinite { .. } => 3,
        }
    }
    /// The step at which the run stopped, −1 if it did not.
    pub fn step(&self) -> i64 {
        match *self {
            Fate::Ok => -1,
            Fate::Diverged { step } | Fate::Singular { step } | Fate::NonFinite { step } => {
                step as i64
            }
        }
    }
    /// True unless Ok.
    pub fn stopped(&self) -> bool {
        !matches!(self, Fate::Ok)
    }
}

/// Setpoints.
#[derive(Debug, Clone, Copy)]
pub enum Setpoint<'a> {
    /// One full state (12) for every run and step.
    Fixed(&'a [f64]),
    /// A full-state series (T × 12) shared by every run.
    Series(&'a [f64]),
    /// One full state per run (N × 12).
    PerRun(&'a [f64]),
}

/// Feed-forward added to U.
#[derive(Debug, Clone, Copy)]
pub enum Feedforward<'a> {
    /// None.
    Zero,
    /// One (4) for every step.
    Fixed(&'a [f64]),
    /// A series (T × 4).
    Series(&'a [f64]),
}

/// The vehicles flown: one for every run, or one per run.
#[derive(Debug, Clone, Copy)]
pub enum Fleet<'a> {
    /// The same vehicle for every run.
    One(&'a Plant),
    /// One vehicle per run.
    PerRun(&'a [Plant]),
}

/// Random (or any) disturbances, drawn per lane per step.
pub(crate) trait Disturb<const W: usize> {
    /// True when it adds anything (else the kernel skips it at compile time).
    const ACTIVE: bool;
    /// World-frame force (N) and body torque (N m) of lane `i` at step `k`.
    fn draw(&mut self, k: usize, i: usize) -> ([f64; 3], [f64; 3]);
}

/// No disturbance.
pub(crate) struct Calm;
impl<const W: usize> Disturb<W> for Calm {
    const ACTIVE: bool = false;
    #[inline(always)]
    fn draw(&mut self, _: usize, _: usize) -> ([f64; 3], [f64; 3]) {
        ([0.0; 3], [0.0; 3])
    }
}

/// What the kernel reports as it flies.
pub(crate) trait Observer<const W: usize> {
    /// The state x[k] of every lane (after the envelope check), with the active mask.
    fn state(&mut self, k: usize, x: &[V<W>; 12], active: &[bool; W]);
    /// The input held over step k: commanded U, applied F, per-rotor saturation.
    #[inline(always)]
    fn input(&mut self, _k: usize, _u: &[V<W>; 4], _f: &[V<W>; 4], _sat: &[[bool; W]; 4]) {}
}

/// Everything one block needs besides its runs.
pub(crate) struct Flight<'a> {
    pub ctrl: &'a Controller,
    pub model: PlantModel,
    pub envelope: Envelope,
    pub setpoint: Setpoint<'a>,
    pub feedforward: Feedforward<'a>,
    pub dt: f64,
    pub steps: usize,
}

/// Per-lane outcome of a block.
pub(crate) struct LaneOutcome<const W: usize> {
    pub x: [V<W>; 12],
    pub fate: [Fate; W],
    pub sat_steps: [u64; W],
}

#[inline(always)]
fn linear_derivative<const W: usize>(
    pl: &PlantLanes<W>,
    x: &[V<W>; 12],
    w: &[V<W>; 4],
) -> [V<W>; 12] {
    [
        x[3],
        x[4],
        x[5],
        -(pl.g * x[7]),
        pl.g * x[6],
        pl.g - w[0] * pl.inv_mass,
        x[9],
        x[10],
        x[11],
        w[1] * pl.inv_inertia[0],
        w[2] * pl.inv_inertia[1],
        w[3] * pl.inv_inertia[2],
    ]
}

/// The linear plant's derivative plus an extra world-frame acceleration.
#[inline(always)]
fn linear_derivative_extra<const W: usize>(
    pl: &PlantLanes<W>,
    s: &[V<W>; 12],
    w: &[V<W>; 4],
    acc: &[V<W>; 3],
) -> [V<W>; 12] {
    let mut d = linear_derivative(pl, s, w);
    for j in 0..3 {
        d[3 + j] = d[3 + j] + acc[j];
    }
    d
}

/// Mark lanes that are active and outside the envelope as diverged at state index `k`.
#[inline(always)]
fn check_envelope<const W: usize>(
    env: &Envelope,
    x: &[V<W>; 12],
    k: usize,
    active: &mut [bool; W],
    fate: &mut [Fate; W],
) {
    for i in 0..W {
        if active[i] && env.outside(x, i) {
            active[i] = false;
            fate[i] = Fate::Diverged { step: k };
        }
    }
}

/// One RK4 step with an extra world-frame acceleration held over the step (disturbances), for
/// either plant. Statuses as [`rk4_lanes`].
#[inline(always)]
fn rk4_extra<const W: usize>(
    model: PlantModel,
    pl: &PlantLanes<W>,
    x: &[V<W>; 12],
    w: &[V<W>; 4],
    acc: &[V<W>; 3],
    dt: f64,
) -> ([V<W>; 12], [StepStatus; W]) {
    if model == PlantModel::Nonlinear {
        return rk4_accel(pl, x, w, Some(acc), dt);
    }
    let h2 = V::splat(0.5 * dt);
    let k1 = linear_derivative_extra(pl, x, w, acc);
    let k2 = linear_derivative_extra(pl, &axpy(x, h2, &k1), w, acc);
    let k3 = linear_derivative_extra(pl, &axpy(x, h2, &k2), w, acc);
    let k4 = linear_derivative_extra(pl, &axpy(x, V::splat(dt), &k3), w, acc);
    let two = V::splat(2.0);
    let dt6 = V::splat(dt / 6.0);
    let mut xn = *x;
    let mut fin = [0.0; W];
    for j in 0..12 {
        xn[j] = x[j] + dt6 * (((k1[j] + two * k2[j]) + two * k3[j]) + k4[j]);
        for i in 0..W {
            fin[i] += xn[j].0[i] * 0.0; // 0 when finite, NaN otherwise
        }
    }
    (xn, step_status(&[V::splat(1.0); 5], &fin))
}

#[inline(always)]
fn splat12<const W: usize>(r: &[f64]) -> [V<W>; 12] {
    let mut out = [V::splat(0.0); 12];
    for j in 0..12 {
        out[j] = V::splat(r[j]);
    }
    out
}

/// Fly one block of up to `W` runs from `x` for `flight.steps` steps.
///
/// `setpoint_of(lane)` gives the per-run setpoint row when the setpoint is per run.
#[inline(always)]
pub(crate) fn fly<const W: usize, O: Observer<W>, D: Disturb<W>>(
    flight: &Flight,
    pl: &PlantLanes<W>,
    x0: [V<W>; 12],
    lanes: usize,
    first_run: usize,
    disturb: &mut D,
    obs: &mut O,
) -> LaneOutcome<W> {
    let ctrl = flight.ctrl;
    let env = flight.envelope;
    let mut x = x0;
    let mut fate = [Fate::Ok; W];
    let mut active = [false; W];
    active[..lanes].iter_mut().for_each(|a| *a = true);
    let mut sat_steps = [0u64; W];
    check_envelope(&env, &x, 0, &mut active, &mut fate);
    obs.state(0, &x, &active);
    let per_run_ref: Option<[V<W>; 12]> = match flight.setpoint {
        Setpoint::PerRun(r) => Some(std::array::from_fn(|j| {
            V(std::array::from_fn(|i| {
                r[(first_run + i.min(lanes - 1)) * 12 + j]
            }))
        })),
        _ => None,
    };
    let mut u = [V::splat(0.0); 4];
    let mut f = [V::splat(0.0); 4];
    let mut sat = [[false; W]; 4];
    let mut any_sat = [false; W];
    for k in 0..flight.steps {
        if !active.iter().any(|&a| a) {
            obs.input(k, &u, &f, &sat);
            obs.state(k + 1, &x, &active);
            continue;
        }
        if k % ctrl.every == 0 {
            let r: [V<W>; 12] = match flight.setpoint {
                Setpoint::Fixed(r) => splat12(r),
                Setpoint::Series(r) => splat12(&r[k * 12..k * 12 + 12]),
                Setpoint::PerRun(_) => per_run_ref.unwrap_or([V::splat(0.0); 12]),
            };
            let ff: [f64; 4] = match flight.feedforward {
                Feedforward::Zero => [0.0; 4],
                Feedforward::Fixed(v) => [v[0], v[1], v[2], v[3]],
                Feedforward::Series(v) => [v[k * 4], v[k * 4 + 1], v[k * 4 + 2], v[k * 4 + 3]],
            };
            let mut e = [V::splat(0.0); 12];
            for j in 0..12 {
                e[j] = x[j] - r[j];
            }
            for (a, row) in ctrl.k.iter().enumerate() {
                let mut s = V::splat(0.0);
                for j in 0..12 {
                    s = s + V::splat(row[j]) * e[j];
                }
                u[a] = V::splat(ff[a]) - s;
            }
            let shifted = [u[0] + V::splat(ctrl.thrust0), u[1], u[2], u[3]];
            for (rr, row) in ctrl.minv.iter().enumerate() {
                let raw = ((V::splat(row[0]) * shifted[0] + V::splat(row[1]) * shifted[1])
                    + V::splat(row[2]) * shifted[2])
                    + V::splat(row[3]) * shifted[3];
                for i in 0..W {
                    let v = raw.0[i];
                    let c = v.max(0.0).min(pl.fmax.0[i]);
                    sat[rr][i] = c != v;
                    f[rr].0[i] = c;
                }
            }
            for i in 0..W {
                any_sat[i] = sat[0][i] || sat[1][i] || sat[2][i] || sat[3][i];
            }
        }
        obs.input(k, &u, &f, &sat);
        let mut w = mix_lanes(pl, &f);
        let (xn, code) = if D::ACTIVE {
            let mut acc = [V::splat(0.0); 3];
            for i in 0..W {
                let (force, torque) = disturb.draw(k, i);
                for j in 0..3 {
                    acc[j].0[i] = force[j] * pl.inv_mass.0[i];
                    w[1 + j].0[i] += torque[j];
                }
            }
            rk4_extra(flight.model, pl, &x, &w, &acc, flight.dt)
        } else {
            match flight.model {
                PlantModel::Nonlinear => rk4_lanes(pl, &x, &w, flight.dt),
                PlantModel::Linear => {
                    rk4_extra(flight.model, pl, &x, &w, &[V::splat(0.0); 3], flight.dt)
                }
            }
        };
        for i in 0..W {
            sat_steps[i] += (active[i] && any_sat[i]) as u64;
        }
        if apply_step(&mut x, &xn, &code, &active) {
            for i in 0..W {
                if active[i] && code[i] != StepStatus::Ok {
                    active[i] = false;
                    fate[i] = if code[i] == StepStatus::Singular {
                        Fate::Singular { step: k }
                    } else {
                        Fate::NonFinite { step: k }
                    };
                }
            }
        }
        check_envelope(&env, &x, k + 1, &mut active, &mut fate);
        obs.state(k + 1, &x, &active);
    }
    LaneOutcome { x, fate, sat_steps }
}

macro_rules! fly_versions {
    ($($name:ident = $feat:literal),*) => {$(
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feat)]
        unsafe fn $name<O: Observer<LANES>, D: Disturb<LANES>>(
            flight: &Flight,
            pl: &PlantLanes<LANES>,
            x0: [V<LANES>; 12],
            lanes: usize,
            first: usize,
            disturb: &mut D,
            obs: &mut O,
        ) -> LaneOutcome<LANES> {
            fly(flight, pl, x0, lanes, first, disturb, obs)
        }
    )*};
}
fly_versions!(fly_avx512 = "avx512f", fly_avx2 = "avx2");

/// [`fly`] compiled for the best vector level of the CPU.
pub(crate) fn fly_dispatch<O: Observer<LANES>, D: Disturb<LANES>>(
    flight: &Flight,
    pl: &PlantLanes<LANES>,
    x0: [V<LANES>; 12],
    lanes: usize,
    first: usize,
    disturb: &mut D,
    obs: &mut O,
) -> LaneOutcome<LANES> {
    #[cfg(target_arch = "x86_64")]
    match simd_level() {
        // SAFETY: simd_level() checked that the CPU has these features.
        Simd::Avx512 => return unsafe { fly_avx512(flight, pl, x0, lanes, first, disturb, obs) },
        // SAFETY: as above.
        Simd::Avx2 => return unsafe { fly_avx2(flight, pl, x0, lanes, first, disturb, obs) },
        Simd::Base => {}
    }
    fly(flight, pl, x0, lanes, first, disturb, obs)
}

/// Build the lanes of a block: plants and initial states of runs `first .. first + lanes`
/// (padding lanes repeat the last run).
pub(crate) fn block_lanes(
    fleet: Fleet,
    x0: &[f64],
    x0_per_run: bool,
    first: usize,
    lanes: usize,
) -> (PlantLanes<LANES>, [V<LANES>; 12]) {
    let run = |i: usize| first + i.min(lanes - 1);
    let pl = match fleet {
        Fleet::One(p) => PlantLanes::splat(p),
        Fleet::PerRun(ps) => {
            let mut pl = PlantLanes::splat(&ps[run(0)]);
            for i in 1..LANES {
                pl.set_lane(i, &ps[run(i)]);
            }
            pl
        }
    };
    let x: [V<LANES>; 12] = std::array::from_fn(|j| {
        V(std::array::from_fn(|i| {
            if x0_per_run {
                x0[run(i) * 12 + j]
            } else {
                x0[j]
            }
        }))
    });
    (pl, x)
}

/// A closed-loop problem.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// Controller.
    pub ctrl: &'a Controller,
    /// Plant model.
    pub model: PlantModel,
    /// Vehicles flown.
    pub fleet: Fleet<'a>,
    /// Initial states: 12 (shared) or N × 12.
    pub x0: &'a [f64],
    /// Number of runs N.
    pub runs: usize,
    /// Setpoints.
    pub setpoint: Setpoint<'a>,
    /// Feed-forward.
    pub feedforward: Feedforward<'a>,
    /// Envelope.
    pub envelope: Envelope,
    /// Plant step, s.
    pub dt: f64,
    /// Number of steps T.
    pub steps: usize,
}

impl Problem<'_> {
    /// Check sizes and values.
    pub fn validate(&self) -> Result<()> {
        positive("dt", self.dt)?;
        self.envelope.validate()?;
        if self.runs == 0 {
            return Err(Error::value("x0", "the batch is empty (0 runs)"));
        }
        if self.x0.len() != 12 && self.x0.len() != checked_len("x0", &[self.runs, 12])? {
            return Err(Error::value(
                "x0",
                format!(
                    "expected 12 or N x 12 = {} values, got {}",
                    self.runs * 12,
                    self.x0.len()
                ),
            ));
        }
        all_finite("x0", self.x0)?;
        if let Fleet::PerRun(ps) = self.fleet {
            if ps.len() != self.runs {
                return Err(Error::value(
                    "params",
                    format!("expected {} vehicles, got {}", self.runs, ps.len()),
                ));
            }
        }
        let want = |arg: &str, got: usize, n: usize| -> Result<()> {
            if got != n {
                return Err(Error::value(arg, format!("expected {n} values, got {got}")));
            }
            Ok(())
        };
        match self.setpoint {
            Setpoint::Fixed(r) => want("reference", r.len(), 12)?,
            Setpoint::Series(r) => want(
                "reference",
                r.len(),
                checked_len("reference", &[self.steps, 12])?,
            )?,
            Setpoint::PerRun(r) => want(
                "reference",
                r.len(),
                checked_len("reference", &[self.runs, 12])?,
            )?,
        }
        match self.setpoint {
            Setpoint::Fixed(r) | Setpoint::Series(r) | Setpoint::PerRun(r) => {
                all_finite("reference", r)?
            }
        }
        match self.feedforward {
            Feedforward::Zero => {}
            Feedforward::Fixed(v) => {
                want("feedforward", v.len(), 4)?;
                all_finite("feedforward", v)?;
            }
            Feedforward::Series(v) => {
                want(
                    "feedforward",
                    v.len(),
                    checked_len("feedforward", &[self.steps, 4])?,
                )?;
                all_finite("feedforward", v)?;
            }
        }
        Ok(())
    }

    fn flight(&self) -> Flight<'_> {
        Flight {
            ctrl: self.ctrl,
            model: self.model,
            envelope: self.envelope,
            setpoint: self.setpoint,
            feedforward: self.feedforward,
            dt: self.dt,
            steps: self.steps,
        }
    }
}

/// Result of [`closed_loop`].
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoop {
    /// States: N × (T+1) × 12 (or N × 12 when only final states were asked for).
    pub x: Vec<f64>,
    /// Commanded inputs U held over each step: N × T × 4 (empty when final only).
    pub u: Vec<f64>,
    /// Applied rotor forces: N × T × 4 (empty when final only).
    pub f: Vec<f64>,
    /// Per-rotor saturation: N × T × 4 (empty when final only).
    pub saturated: Vec<bool>,
    /// Per run: steps with any rotor clipped.
    pub sat_steps: Vec<u64>,
    /// Per run: its fate.
    pub fate: Vec<Fate>,
}

struct Recorder<'a> {
    steps: usize,
    lanes: usize,
    x: &'a mut [f64],
    u: &'a mut [f64],
    f: &'a mut [f64],
    s: &'a mut [bool],
}

impl<const W: usize> Observer<W> for Recorder<'_> {
    #[inline(always)]
    fn state(&mut self, k: usize, x: &[V<W>; 12], _: &[bool; W]) {
        for i in 0..self.lanes {
            let at = (i * (self.steps + 1) + k) * 12;
            for j in 0..12 {
                self.x[at + j] = x[j].0[i];
            }
        }
    }
    #[inline(always)]
    fn input(&mut self, k: usize, u: &[V<W>; 4], f: &[V<W>; 4], sat: &[[bool; W]; 4]) {
        for i in 0..self.lanes {
            let at = (i * self.steps + k) * 4;
            for j in 0..4 {
                self.u[at + j] = u[j].0[i];
                self.f[at + j] = f[j].0[i];
                self.s[at + j] = sat[j][i];
            }
        }
    }
}

struct Nothing;
impl<const W: usize> Observer<W> for Nothing {
    #[inline(always)]
    fn state(&mut self, _: usize, _: &[V<W>; 12], _: &[bool; W]) {}
}

/// Fly the closed loop for every run; `full`: record trajectories, else final states only
/// (memory O(N)).
pub fn closed_loop(prob: &Problem, full: bool, threads: Option<usize>) -> Result<ClosedLoop> {
    prob.validate()?;
    let (n, t) = (prob.runs, prob.steps);
    let mut x = if full {
        alloc_f64("x", &[n, t + 1, 12])?
    } else {
        alloc_f64("x", &[n, 12])?
    };
    let mut u = if full {
        alloc_f64("u", &[n, t, 4])?
    } else {
        Vec::new()
    };
    let mut f = if full {
        alloc_f64("F", &[n, t, 4])?
    } else {
        Vec::new()
    };
    let mut s: Vec<bool> = Vec::new();
    if full {
        let len = checked_len("saturated", &[n, t, 4])?;
        s.try_reserve_exact(len).map_err(|_| Error::Memory {
            what: "saturated".into(),
            bytes: Some(len as u128),
        })?;
        s.resize(len, false);
    }
    let mut sat_steps = vec![0u64; n];
    let mut fate = vec![Fate::Ok; n];
    let per_run = prob.x0.len() != 12;
    let flight = prob.flight();
    let xs = if full { (t + 1) * 12 } else { 12 };
    let us = if full { t * 4 } else { 0 };
    threads::install(threads, || {
        let xc = x.par_chunks_mut(LANES * xs);
        let uc = chunks(&mut u, LANES * us, n.div_ceil(LANES));
        let fc = chunks(&mut f, LANES * us, n.div_ceil(LANES));
        let sc = chunks(&mut s, LANES * us, n.div_ceil(LANES));
        xc.zip(uc)
            .zip(fc)
            .zip(sc)
            .zip(sat_steps.par_chunks_mut(LANES))
            .zip(fate.par_chunks_mut(LANES))
            .enumerate()
            .for_each(|(b, (((((xb, ub), fb), sb), satb), fateb))| {
                let first = b * LANES;
                let lanes = fateb.len();
                let (pl, x0) = block_lanes(prob.fleet, prob.x0, per_run, first, lanes);
                let out = if full {
                    let mut rec = Recorder {
                        steps: t,
                        lanes,
                        x: xb,
                        u: ub,
                        f: fb,
                        s: sb,
                    };
                    fly_dispatch(&flight, &pl, x0, lanes, first, &mut Calm, &mut rec)
                } else {
                    let o = fly_dispatch(&flight, &pl, x0, lanes, first, &mut Calm, &mut Nothing);
                    for i in 0..lanes {
                        for j in 0..12 {
                            xb[i * 12 + j] = o.x[j].0[i];
                        }
                    }
                    o
                };
                satb.copy_from_slice(&out.sat_steps[..lanes]);
                fateb.copy_from_slice(&out.fate[..lanes]);
            });
    })?;
    Ok(ClosedLoop {
        x,
        u,
        f,
        saturated: s,
        sat_steps,
        fate,
    })
}

/// Split `v` into `count` chunks of `size` (all empty when `v` is empty).
fn chunks<T: Send>(v: &mut [T], size: usize, count: usize) -> rayon::vec::IntoIter<&mut [T]> {
    let mut out: Vec<&mut [T]> = Vec::with_capacity(count);
    if v.is_empty() || size == 0 {
        for _ in 0..count {
            out.push(&mut []);
        }
    } else {
        out.extend(v.chunks_mut(size));
    }
    out.into_par_iter()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretize::{discretize, Method};
    use crate::model::{model_6dof, Inputs};
    use crate::riccati::dlqr;

    fn gain(p: &QuadParams, dt: f64) -> DMatrix<f64> {
        let d = discretize(&model_6dof(p, Inputs::Wrench), dt, Method::Zoh).unwrap();
        dlqr(
            &d.a,
            &d.b,
            &DMatrix::identity(12, 12),
            &DMatrix::identity(4, 4),
        )
        .unwrap()
        .k
    }

    fn problem<'a>(
        ctrl: &'a Controller,
        plant: &'a Plant,
        x0: &'a [f64],
        runs: usize,
        model: PlantModel,
    ) -> Problem<'a> {
        Problem {
            ctrl,
            model,
            fleet: Fleet::One(plant),
            x0,
            runs,
            setpoint: Setpoint::Fixed(&[0.0; 12]),
            feedforward: Feedforward::Zero,
            envelope: Envelope::NONE,
            dt: 2e-3,
            steps: 400,
        }
    }

    #[test]
    fn hover_is_an_equilibrium_and_offsets_converge() {
        let p = QuadParams::preset("f450").unwrap();
        let ctrl = Controller::new(&gain(&p, 2e-3), &p, 1).unwrap();
        let plant = Plant::new(&p).unwrap();
        for model in [PlantModel::Nonlinear, PlantModel::Linear] {
            let out =
                closed_loop(&problem(&ctrl, &plant, &[0.0; 12], 1, model), false, None).unwrap();
            assert!(
                out.x.iter().all(|v| v.abs() < 1e-12),
                "{model:?}: {:?}",
                out.x
            );
            let mut x0 = [0.0; 12];
            x0[0] = 0.3;
            let mut prob = problem(&ctrl, &plant, &x0, 1, model);
            prob.steps = 5000;
            let out = closed_loop(&prob, false, None).unwrap();
            assert!(out.x[0].abs() < 1e-3, "{model:?}: x = {}", out.x[0]);
            assert_eq!(out.fate[0], Fate::Ok);
        }
    }

    #[test]
    fn batch_equals_singles_and_threads_agree() {
        let p = QuadParams::preset("crazyflie").unwrap();
        let ctrl = Controller::new(&gain(&p, 2e-3), &p, 2).unwrap();
        let plant = Plant::new(&p).unwrap();
        let runs = 21;
        let x0: Vec<f64> = (0..runs * 12)
            .map(|i| ((i * 37 % 101) as f64 / 101.0 - 0.5) * 0.4)
            .collect();
        let prob = problem(&ctrl, &plant, &x0, runs, PlantModel::Nonlinear);
        let all = closed_loop(&prob, true, Some(2)).unwrap();
        let fin = closed_loop(&prob, false, Some(1)).unwrap();
        assert!(
            all.sat_steps.iter().any(|&s| s > 0),
            "the crazyflie should saturate"
        );
        for r in 0..runs {
            let one = closed_loop(
                &problem(
                    &ctrl,
                    &plant,
                    &x0[r * 12..r * 12 + 12],
                    1,
                    PlantModel::Nonlinear,
                ),
                true,
                None,
            )
            .unwrap();
            let per = 401 * 12;
            assert_eq!(&all.x[r * per..(r + 1) * per], &one.x[..], "run {r}");
            assert_eq!(&fin.x[r * 12..r * 12 + 12], &one.x[per - 12..], "run {r}");
            assert_eq!(all.sat_steps[r], one.sat_steps[0]);
        }
    }

    #[test]
    fn envelope_stops_runs() {
        let p = QuadParams::preset("f450").unwrap();
        let ctrl = Controller::new(&gain(&p, 2e-3), &p, 1).unwrap();
        let plant = Plant::new(&p).unwrap();
        let mut x0 = [0.0; 12];
        x0[6] = 0.5;
        let mut prob = problem(&ctrl, &plant, &x0, 1, PlantModel::Nonlinear);
        prob.envelope = Envelope {
            max_tilt: 0.4,
            max_position: f64::INFINITY,
        };
        let out = closed_loop(&prob, true, None).unwrap();
        assert_eq!(out.fate[0], Fate::Diverged { step: 0 });
        assert!(out.x.chunks(12).all(|s| s == &x0[..]));
        assert!(Controller::new(&DMatrix::zeros(3, 12), &p, 1).is_err());
        assert!(Controller::new(&DMatrix::zeros(4, 12), &p, 0).is_err());
        prob.dt = 0.0;
        assert!(closed_loop(&prob, false, None).is_err());
    }
}
