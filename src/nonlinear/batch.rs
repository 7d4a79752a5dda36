//! Batch propagation: N runs of the open loop flown by the flight kernel, final states or
//! whole trajectories, with the vehicle's effects and the wind when they are on.
//!
//! With effects on (any of motor lag, drag, angular damping) the runs fly the plant with its
//! effects and lagged rotors; with motors the state has 16 columns (the produced forces last),
//! `x0` may give them (16 columns) or not (12: the hover forces). The wind is felt through drag
//! only; run i's turbulence draws from the stream (wind.seed, i).

use crate::alloc::{alloc_f64, try_vec};
use crate::arrays::{InitialStates, InputSeries};
use crate::error::{Error, Result};
use crate::kernel::cancel::Cancel;
use crate::kernel::fleet::PlantKind;
use crate::kernel::fly::{Calm, Flight, Nothing, Observer, Outcome};
use crate::kernel::lanes::{gather, lane_run, Lanes};
use crate::kernel::motors::{Instant, Lagged};
use crate::kernel::open_loop::{FromArrays, InputKind, InputLayout};
use crate::kernel::plant::State;
use crate::kernel::status::RunStatus;
use crate::kernel::vehicle::{Vehicle, VehicleLanes};
use crate::kernel::weather::Weather;
use crate::kernel::{fly_block, LANES};
use crate::threads;
use crate::validate::checked_len;
use crate::wind::{Filters, Wind};
use rayon::prelude::*;

/// Result of [`propagate`] / [`simulate`].
#[derive(Debug, Clone, PartialEq)]
pub struct BatchResult {
    /// Number of runs N.
    pub runs: usize,
    /// Number of steps T.
    pub steps: usize,
    /// `propagate`: final states, N × n; `simulate`: all states, N × (T+1) × n (row-major), n = 12,
    /// or 16 with lagged motors. A frozen run keeps its last valid state from the failing step on.
    pub states: Vec<f64>,
    /// Per run: number of integrated steps in which at least one rotor force was clipped.
    pub saturated_steps: Vec<u64>,
    /// Per run: ok, or singular / non-finite at a step.
    pub status: Vec<RunStatus>,
    /// Columns of a state: 12, or 16 with lagged motors.
    pub width: usize,
}

/// Writes every state of the block's runs into their rows of the trajectory array.
struct Rows<'a> {
    out: &'a mut [f64],
    row: usize,
    width: usize,
}

impl Observer<LANES> for Rows<'_> {
    #[inline(always)]
    fn state(&mut self, k: usize, x: &State<LANES>, _: &[bool; LANES]) {
        for (i, chunk) in self.out.chunks_exact_mut(self.row).enumerate() {
            for j in 0..12 {
                chunk[k * self.width + j] = x[j].0[i];
            }
        }
    }

    #[inline(always)]
    fn motors(&mut self, k: usize, f: &[Lanes<LANES>; 4]) {
        if self.width != 16 {
            return; // effects without lagged motors: no motor columns
        }
        for (i, chunk) in self.out.chunks_exact_mut(self.row).enumerate() {
            for j in 0..4 {
                chunk[k * self.width + 12 + j] = f[j].0[i];
            }
        }
    }
}

/// Validate a batch and return the number of runs N.
fn batch_size(
    x0: InitialStates,
    w0: usize,
    u: InputSeries,
    dt: f64,
    steps: usize,
) -> Result<usize> {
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
            if s.len() != w0 {
                return Err(Error::value(
                    "x0",
                    format!("expected one state of {w0} values, got {}", s.len()),
                ));
            }
            crate::validate::all_finite("x0", s)?;
            None
        }
        InitialStates::PerRun(s) => {
            if s.len() % w0 != 0 {
                return Err(Error::value(
                    "x0",
                    format!("expected N × {w0} values, got {}", s.len()),
                ));
            }
            crate::validate::all_finite("x0", s)?;
            Some(s.len() / w0)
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

/// The open-loop batch: what to fly and how.
#[derive(Debug, Clone, Copy)]
pub struct Batch<'a> {
    /// Initial states (12 columns, or 16 with lagged motors: `x0_width`).
    pub x0: InitialStates<'a>,
    /// Columns of `x0`: 12, or 16 (the produced forces last; lagged motors only).
    pub x0_width: usize,
    /// The inputs.
    pub u: InputSeries<'a>,
    /// What the inputs are.
    pub input: InputKind,
    /// Plant step, s.
    pub dt: f64,
    /// Steps T.
    pub steps: usize,
    /// The wind (felt through drag only), if any.
    pub wind: Option<&'a Wind>,
}

#[allow(clippy::too_many_arguments)]
fn run_batch(
    plant: &Vehicle,
    b: &Batch,
    threads: Option<usize>,
    cancel: &Cancel,
    keep_all: bool,
) -> Result<BatchResult> {
    let (x0, u, input, dt, steps) = (b.x0, b.u, b.input, b.dt, b.steps);
    let fx = &plant.effects;
    let width = if fx.has_motors() { 16 } else { 12 };
    if !(b.x0_width == 12 || b.x0_width == width) {
        return Err(Error::value(
            "x0",
            format!(
                "states have {width} columns{}, got {}",
                if width == 16 {
                    " (12 accepted: rotors at hover)"
                } else {
                    ""
                },
                b.x0_width
            ),
        ));
    }
    if let Some(w) = b.wind {
        w.validate()?;
    }
    let n = batch_size(x0, b.x0_width, u, dt, steps)?;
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
        &[n, rows, width],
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
    let effects = !fx.is_off();
    let calm = Wind::default();
    let wind = b.wind.unwrap_or(&calm);
    let filters = match (&wind.turbulence, effects) {
        (Some(t), true) => Some(Filters::new(t, &wind.mean, 1.0, dt)?),
        _ => None,
    };
    let row = rows * width;
    let w0 = b.x0_width;
    let fly_one = |blk: usize, out: &mut [f64], st: &mut [RunStatus], sa: &mut [u64]| -> bool {
        let lanes = st.len();
        let first = blk * LANES;
        let mut drive = FromArrays::new(data, layout, input, steps, first, lanes, &vl);
        let mut rows_obs = Rows { out, row, width };
        let o: Outcome<LANES> = if !effects {
            let x: State<LANES> = gather(x0s, x0_per_run, first, lanes);
            if keep_all {
                fly_block(
                    PlantKind::Nonlinear,
                    &flight,
                    &vl,
                    x,
                    lanes,
                    &mut drive,
                    &mut Calm,
                    &mut rows_obs,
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
                    &mut Nothing,
                    &mut Instant,
                );
                rows_obs.state(0, &o.x, &[true; LANES]);
                o
            }
        } else {
            let (x, f0) = gather_with_motors(x0s, w0, x0_per_run, first, lanes, &vl);
            let mut motors = Lagged::new(&vl, f0, dt);
            let mut weather = Weather::<LANES, false>::of_wind(wind, filters, first, lanes, dt);
            if keep_all {
                fly_block(
                    PlantKind::Nonlinear,
                    &flight,
                    &vl,
                    x,
                    lanes,
                    &mut drive,
                    &mut weather,
                    &mut rows_obs,
                    &mut motors,
                )
            } else {
                let o = fly_block(
                    PlantKind::Nonlinear,
                    &flight,
                    &vl,
                    x,
                    lanes,
                    &mut drive,
                    &mut weather,
                    &mut Nothing,
                    &mut motors,
                );
                rows_obs.state(0, &o.x, &[true; LANES]);
                if width == 16 {
                    rows_obs.motors(0, &o.f);
                }
                o
            }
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
                .map(|(blk, ((o, s), c))| !cancel.is_cancelled() && fly_one(blk, o, s, c))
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
        width,
    })
}

/// The block's initial states and produced rotor forces from rows of `w0` columns (16: the
/// forces are the last four; 12: the hover forces of each lane's vehicle).
pub fn gather_with_motors(
    x0: &[f64],
    w0: usize,
    per_run: bool,
    first: usize,
    lanes: usize,
    v: &VehicleLanes<LANES>,
) -> (State<LANES>, [Lanes<LANES>; 4]) {
    let mut x = [Lanes::splat(0.0); 12];
    let mut f = Lagged::hover(v);
    for i in 0..LANES {
        let r = if per_run {
            lane_run(first, lanes, i)
        } else {
            0
        };
        let row = &x0[r * w0..r * w0 + w0];
        for j in 0..12 {
            x[j].0[i] = row[j];
        }
        if w0 == 16 {
            for j in 0..4 {
                f[j].0[i] = row[12 + j];
            }
        }
    }
    (x, f)
}

/// Propagate N runs over `steps` RK4 steps of `dt` and return the final states (N × 12).
/// Memory O(N · 12). See [`InitialStates`], [`InputSeries`], [`InputKind`]; N is taken from
/// whichever of `x0` / `u` is per-run (they must agree), else 1. Errors name `"dt"`, `"x0"`,
/// `"F"`, `"steps"`; [`Error::Interrupted`] once `cancel` is cancelled.
pub fn propagate(
    plant: &Vehicle,
    batch: &Batch,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<BatchResult> {
    run_batch(plant, batch, threads, cancel, false)
}

/// Like [`propagate`] but keep every state: N × (T+1) × 12, row-major, `x[0] = x0`.
pub fn simulate(
    plant: &Vehicle,
    batch: &Batch,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<BatchResult> {
    run_batch(plant, batch, threads, cancel, true)
}
