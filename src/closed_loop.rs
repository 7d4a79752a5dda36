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
//! beyond `max_position`) at step k is frozen at x[k] and marked as having left it from k on; a
//! step that would cross the Euler singularity or produce a non-finite state is not taken, and
//! the run is frozen at its last state. The loop is the kernel's ([`crate::kernel::fly`]) with
//! the [`Feedback`] policy; the Monte Carlo engine flies the same.
//!
//! With an [`Estimator`] the controller acts on the estimate x̂ of a steady-state Kalman filter
//! fed by noisy sensors ([`crate::kernel::estimator`]); run i's sensor draws from the stream
//! (sensor seed, i) at word 2⁶⁴, and the result carries x̂ beside x.

use crate::alloc::alloc_f64;
use crate::error::{Error, Result};
use crate::kernel::cancel::Cancel;
use crate::kernel::estimator::Estimating;
use crate::kernel::fleet::block_lanes;
use crate::kernel::fly::Drive;
use crate::kernel::fly::{Calm, Command, Disturb, Flight, Nothing, Observer, Outcome};
use crate::kernel::lanes::Lanes;
use crate::kernel::motors::{Instant, Lagged, Rotors};
use crate::kernel::plant::State;
use crate::kernel::vehicle::VehicleLanes;
use crate::kernel::weather::Weather;
use crate::kernel::{fly_block, LANES};
use crate::nonlinear::gather_with_motors;
use crate::threads;
use crate::validate::{all_finite, checked_len, positive};
use crate::wind::{Filters, Wind};
use rayon::prelude::*;

pub use crate::kernel::envelope::Envelope;
pub use crate::kernel::estimator::{Estimator, Form};
pub use crate::kernel::feedback::{Controller, Feedback, Feedforward, Setpoint};
pub use crate::kernel::fleet::{Fleet, PlantKind};
pub use crate::kernel::status::RunStatus;

/// A closed-loop problem.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// Controller.
    pub ctrl: &'a Controller,
    /// Plant.
    pub model: PlantKind,
    /// Vehicles flown.
    pub fleet: Fleet<'a>,
    /// Initial states: `x0_width` (shared) or N × `x0_width`.
    pub x0: &'a [f64],
    /// Columns of an initial state: 12, or 16 with lagged motors (the produced forces last).
    pub x0_width: usize,
    /// The wind (felt through drag only), if any.
    pub wind: Option<&'a Wind>,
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
    /// The sensors and the filter whose estimate the controller acts on, if any.
    pub estimator: Option<&'a Estimator>,
}

impl Problem<'_> {
    /// The vehicles flown.
    fn vehicles(&self) -> &[crate::kernel::vehicle::Vehicle] {
        match self.fleet {
            Fleet::One(v) => std::slice::from_ref(v),
            Fleet::PerRun(vs) => vs,
        }
    }

    /// True when some vehicle has an effect on (the runs then fly the plant with effects).
    pub fn effects(&self) -> bool {
        self.vehicles().iter().any(|v| !v.effects.is_off())
    }

    /// Columns of a state: 16 when some vehicle's rotors lag, else 12.
    pub fn width(&self) -> usize {
        if self.vehicles().iter().any(|v| v.effects.has_motors()) {
            16
        } else {
            12
        }
    }

    /// Check sizes and values.
    pub fn validate(&self) -> Result<()> {
        positive("dt", self.dt)?;
        self.envelope.validate()?;
        if self.runs == 0 {
            return Err(Error::value("x0", "the batch is empty (0 runs)"));
        }
        let w = self.x0_width;
        if !(w == 12 || w == self.width()) {
            return Err(Error::value(
                "x0",
                format!("states have {} columns, got {w}", self.width()),
            ));
        }
        if self.x0.len() != w && self.x0.len() != checked_len("x0", &[self.runs, w])? {
            return Err(Error::value(
                "x0",
                format!(
                    "expected {w} or N x {w} = {} values, got {}",
                    self.runs * w,
                    self.x0.len()
                ),
            ));
        }
        if self.ctrl.k_motors.is_some() && self.width() != 16 {
            return Err(Error::value(
                "K",
                "a 4 x 16 gain feeds back the produced rotor forces, but no vehicle has lagged \
                 motors (motor_tau = 0)",
            ));
        }
        if let Some(wind) = self.wind {
            wind.validate()?;
        }
        if let Some(e) = self.estimator {
            e.validate(self.steps, self.ctrl.every)?;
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
            Feedforward::Staged(v) => {
                want(
                    "feedforward",
                    v.len(),
                    checked_len("feedforward", &[2 * self.steps + 1, 4])?,
                )?;
                all_finite("feedforward", v)?;
            }
        }
        Ok(())
    }
}

/// Result of [`closed_loop`].
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoop {
    /// States: N × (T+1) × n (or N × n when only final states were asked for), n = 12, or 16
    /// with lagged motors.
    pub x: Vec<f64>,
    /// Commanded inputs U held over each step: N × T × 4 (empty when final only).
    pub u: Vec<f64>,
    /// Applied rotor forces: N × T × 4 (empty when final only).
    pub f: Vec<f64>,
    /// Per-rotor saturation: N × T × 4 (empty when final only).
    pub saturated: Vec<bool>,
    /// Per run: steps with any rotor clipped.
    pub sat_steps: Vec<u64>,
    /// Per run: how it ended.
    pub status: Vec<RunStatus>,
    /// Columns of a state (12 or 16).
    pub width: usize,
    /// With an estimator: the estimates x̂, N × (T+1) × 12 (N × 12 when final only); else empty.
    pub xhat: Vec<f64>,
}

struct Recorder<'a> {
    steps: usize,
    lanes: usize,
    width: usize,
    x: &'a mut [f64],
    u: &'a mut [f64],
    f: &'a mut [f64],
    s: &'a mut [bool],
    xhat: &'a mut [f64],
}

impl<const W: usize> Observer<W> for Recorder<'_> {
    #[inline(always)]
    fn estimate(&mut self, k: usize, e: &State<W>, _cov_factor: Option<&[[Lanes<W>; 12]; 12]>) {
        if self.xhat.is_empty() {
            return;
        }
        for i in 0..self.lanes {
            let at = (i * (self.steps + 1) + k) * 12;
            for j in 0..12 {
                self.xhat[at + j] = e[j].0[i];
            }
        }
    }
    const INPUTS: bool = true;
    #[inline(always)]
    fn state(&mut self, k: usize, x: &State<W>, _: &[bool; W]) {
        for i in 0..self.lanes {
            let at = (i * (self.steps + 1) + k) * self.width;
            for j in 0..12 {
                self.x[at + j] = x[j].0[i];
            }
        }
    }
    #[inline(always)]
    fn motors(&mut self, k: usize, f: &[Lanes<W>; 4]) {
        if self.width != 16 {
            return; // effects without lagged motors: no motor columns
        }
        for i in 0..self.lanes {
            let at = (i * (self.steps + 1) + k) * self.width + 12;
            for j in 0..4 {
                self.x[at + j] = f[j].0[i];
            }
        }
    }
    #[inline(always)]
    fn input(&mut self, k: usize, cmd: &Command<W>) {
        for i in 0..self.lanes {
            let at = (i * self.steps + k) * 4;
            for j in 0..4 {
                self.u[at + j] = cmd.u[j].0[i];
                self.f[at + j] = cmd.f[j].0[i];
                self.s[at + j] = cmd.sat[j][i];
            }
        }
    }
}

/// Fly the closed loop for every run; `full`: record trajectories, else final states only
/// (memory O(N)). [`Error::Interrupted`] once `cancel` is cancelled.
pub fn closed_loop(
    prob: &Problem,
    full: bool,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<ClosedLoop> {
    prob.validate()?;
    let (n, t) = (prob.runs, prob.steps);
    let width = prob.width();
    let mut x = if full {
        alloc_f64("x", &[n, t + 1, width])?
    } else {
        alloc_f64("x", &[n, width])?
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
    let mut xhat = match (prob.estimator, full) {
        (None, _) => Vec::new(),
        (Some(_), true) => alloc_f64("xhat", &[n, t + 1, 12])?,
        (Some(_), false) => alloc_f64("xhat", &[n, 12])?,
    };
    let mut sat_steps = vec![0u64; n];
    let mut status = vec![RunStatus::Ok; n];
    let w0 = prob.x0_width;
    let per_run = prob.x0.len() != w0;
    // The filter's initial prediction: the estimator's, else each run's own start.
    let xhat0: Vec<f64> = match prob.estimator.and_then(|e| e.x0) {
        Some(x) => x.to_vec(),
        None if prob.estimator.is_some() => {
            prob.x0.chunks(w0).flat_map(|r| r[..12].to_vec()).collect()
        }
        None => Vec::new(),
    };
    let xhat0_per_run = xhat0.len() > 12;
    let flight = Flight {
        dt: prob.dt,
        steps: prob.steps,
        envelope: Some(prob.envelope),
        cancel,
    };
    let effects = prob.effects();
    let calm = Wind::default();
    let wind = prob.wind.unwrap_or(&calm);
    let filters = match (&wind.turbulence, effects) {
        (Some(tb), true) => Some(Filters::new(tb, &wind.mean, 1.0, prob.dt)?),
        _ => None,
    };
    let xs = if full { (t + 1) * width } else { width };
    let us = if full { t * 4 } else { 0 };
    let cancelled = threads::install(threads, || {
        let xc = x.par_chunks_mut(LANES * xs);
        let uc = chunks(&mut u, LANES * us, n.div_ceil(LANES));
        let fc = chunks(&mut f, LANES * us, n.div_ceil(LANES));
        let sc = chunks(&mut s, LANES * us, n.div_ceil(LANES));
        let es = if full { (t + 1) * 12 } else { 12 };
        let ec = chunks(&mut xhat, LANES * es, n.div_ceil(LANES));
        xc.zip(uc)
            .zip(fc)
            .zip(sc)
            .zip(ec)
            .zip(sat_steps.par_chunks_mut(LANES))
            .zip(status.par_chunks_mut(LANES))
            .enumerate()
            .map(|(b, ((((((xb, ub), fb), sb), eb), satb), stb))| {
                if cancel.is_cancelled() {
                    return true;
                }
                let first = b * LANES;
                let lanes = stb.len();
                let drive = Feedback::new(prob.ctrl, prob.setpoint, prob.feedforward, first, lanes);
                let mut rec = Recorder {
                    steps: t,
                    lanes,
                    width,
                    x: xb,
                    u: ub,
                    f: fb,
                    s: sb,
                    xhat: if full { eb } else { &mut [] },
                };
                let out = match prob.estimator {
                    None => {
                        let mut d = drive;
                        fly_blk(
                            prob, &flight, wind, filters, effects, full, w0, per_run, first, lanes,
                            &mut d, &mut rec,
                        )
                    }
                    Some(est) => {
                        let mut d = Estimating::new(
                            drive,
                            est,
                            est.sensor.seed,
                            first,
                            lanes,
                            &xhat0,
                            xhat0_per_run,
                            prob.model == PlantKind::Nonlinear,
                            prob.ctrl.every,
                            prob.dt,
                        );
                        let o = fly_blk(
                            prob, &flight, wind, filters, effects, full, w0, per_run, first, lanes,
                            &mut d, &mut rec,
                        );
                        if !full {
                            let e = d.estimate().expect("an estimating drive");
                            for i in 0..lanes {
                                for j in 0..12 {
                                    eb[i * 12 + j] = e[j].0[i];
                                }
                            }
                        }
                        o
                    }
                };
                satb.copy_from_slice(&out.sat_steps[..lanes]);
                stb.copy_from_slice(&out.status[..lanes]);
                out.cancelled
            })
            .reduce(|| false, |a, b| a | b)
    })?;
    if cancelled || cancel.is_cancelled() {
        return Err(Error::Interrupted);
    }
    Ok(ClosedLoop {
        x,
        u,
        f,
        saturated: s,
        sat_steps,
        status,
        width,
        xhat,
    })
}

/// Fly one block of the closed loop with the drive `drive` (state or output feedback).
#[allow(clippy::too_many_arguments)]
fn fly_blk<D: Drive<LANES>>(
    prob: &Problem,
    flight: &Flight,
    wind: &Wind,
    filters: Option<Filters>,
    effects: bool,
    full: bool,
    w0: usize,
    per_run: bool,
    first: usize,
    lanes: usize,
    drive: &mut D,
    rec: &mut Recorder,
) -> Outcome<LANES> {
    if effects {
        let (pl, _) = block_lanes(prob.fleet, &[0.0; 12], false, first, lanes);
        let (x0, f0) = gather_with_motors(prob.x0, w0, per_run, first, lanes, &pl);
        let mut motors = Lagged::new(&pl, f0, prob.dt);
        let mut weather = Weather::<LANES, false>::of_wind(wind, filters, first, lanes, prob.dt);
        let blk = Blk {
            prob,
            flight,
            pl: &pl,
            x0,
            lanes,
        };
        blk.fly(drive, &mut weather, &mut motors, rec, full)
    } else {
        let (pl, x0) = block_lanes(prob.fleet, prob.x0, per_run, first, lanes);
        let blk = Blk {
            prob,
            flight,
            pl: &pl,
            x0,
            lanes,
        };
        blk.fly(drive, &mut Calm, &mut Instant, rec, full)
    }
}

/// One block of the closed loop, flown with a disturbance and rotors.
struct Blk<'a, 'b> {
    prob: &'a Problem<'a>,
    flight: &'a Flight<'b>,
    pl: &'a VehicleLanes<LANES>,
    x0: State<LANES>,
    lanes: usize,
}

impl Blk<'_, '_> {
    /// Fly, recording trajectories (`full`) or only the final states into the recorder's rows.
    fn fly<D: Drive<LANES>, X: Disturb<LANES>, M: Rotors<LANES>>(
        self,
        drive: &mut D,
        disturb: &mut X,
        motors: &mut M,
        rec: &mut Recorder,
        full: bool,
    ) -> Outcome<LANES> {
        let Blk {
            prob,
            flight,
            pl,
            x0,
            lanes,
        } = self;
        if full {
            return fly_block(
                prob.model, flight, pl, x0, lanes, drive, disturb, rec, motors,
            );
        }
        let o = fly_block(
            prob.model,
            flight,
            pl,
            x0,
            lanes,
            drive,
            disturb,
            &mut Nothing,
            motors,
        );
        let w = rec.width;
        for i in 0..lanes {
            for j in 0..12 {
                rec.x[i * w + j] = o.x[j].0[i];
            }
            if w == 16 {
                for j in 0..4 {
                    rec.x[i * w + 12 + j] = o.f[j].0[i];
                }
            }
        }
        o
    }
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
    use crate::kernel::vehicle::Vehicle;
    use crate::model::{model_6dof, Inputs};
    use crate::params::QuadParams;
    use crate::riccati::dlqr;
    use nalgebra::DMatrix;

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
        plant: &'a Vehicle,
        x0: &'a [f64],
        runs: usize,
        model: PlantKind,
    ) -> Problem<'a> {
        Problem {
            ctrl,
            model,
            fleet: Fleet::One(plant),
            x0,
            x0_width: 12,
            wind: None,
            runs,
            setpoint: Setpoint::Fixed(&[0.0; 12]),
            feedforward: Feedforward::Zero,
            envelope: Envelope::NONE,
            dt: 2e-3,
            steps: 400,
            estimator: None,
        }
    }

    #[test]
    fn hover_is_an_equilibrium_and_offsets_converge() {
        let p = QuadParams::preset("f450").unwrap();
        let ctrl = Controller::new(&gain(&p, 2e-3), &p, 1).unwrap();
        let plant = Vehicle::new(&p).unwrap();
        for model in [PlantKind::Nonlinear, PlantKind::Linear] {
            let out = closed_loop(
                &problem(&ctrl, &plant, &[0.0; 12], 1, model),
                false,
                None,
                &Cancel::new(),
            )
            .unwrap();
            assert!(
                out.x.iter().all(|v| v.abs() < 1e-12),
                "{model:?}: {:?}",
                out.x
            );
            let mut x0 = [0.0; 12];
            x0[0] = 0.3;
            let mut prob = problem(&ctrl, &plant, &x0, 1, model);
            prob.steps = 5000;
            let out = closed_loop(&prob, false, None, &Cancel::new()).unwrap();
            assert!(out.x[0].abs() < 1e-3, "{model:?}: x = {}", out.x[0]);
            assert_eq!(out.status[0], RunStatus::Ok);
        }
    }

    #[test]
    fn batch_equals_singles_and_threads_agree() {
        let p = QuadParams::preset("crazyflie").unwrap();
        let ctrl = Controller::new(&gain(&p, 2e-3), &p, 2).unwrap();
        let plant = Vehicle::new(&p).unwrap();
        let runs = 21;
        let x0: Vec<f64> = (0..runs * 12)
            .map(|i| ((i * 37 % 101) as f64 / 101.0 - 0.5) * 0.4)
            .collect();
        let prob = problem(&ctrl, &plant, &x0, runs, PlantKind::Nonlinear);
        let all = closed_loop(&prob, true, Some(2), &Cancel::new()).unwrap();
        let fin = closed_loop(&prob, false, Some(1), &Cancel::new()).unwrap();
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
                    PlantKind::Nonlinear,
                ),
                true,
                None,
                &Cancel::new(),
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
        let plant = Vehicle::new(&p).unwrap();
        let mut x0 = [0.0; 12];
        x0[6] = 0.5;
        let mut prob = problem(&ctrl, &plant, &x0, 1, PlantKind::Nonlinear);
        prob.envelope = Envelope {
            max_tilt: 0.4,
            max_position: f64::INFINITY,
        };
        let out = closed_loop(&prob, true, None, &Cancel::new()).unwrap();
        assert_eq!(out.status[0], RunStatus::LeftEnvelope { step: 0 });
        assert!(out.x.chunks(12).all(|s| s == &x0[..]));
        assert!(Controller::new(&DMatrix::zeros(3, 12), &p, 1).is_err());
        assert!(Controller::new(&DMatrix::zeros(4, 12), &p, 0).is_err());
        prob.dt = 0.0;
        assert!(closed_loop(&prob, false, None, &Cancel::new()).is_err());
    }
}
