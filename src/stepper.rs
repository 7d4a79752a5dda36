//! Stepping a fleet one step at a time: for loops that decide each input as they go (a
//! controller of the user's own, an MPC, a reinforcement-learning environment).
//!
//! A [`Stepper`] owns nothing but the plant; the states live in the caller's buffer (N × n,
//! row-major) and are advanced in place. Every step gives the same bits as the batch calls:
//! a linear step sums `[Φ Γ] [x; u]` in the order of [`crate::propagate`] (four partial sums by
//! column index mod 4, then `(p0 + p1) + (p2 + p3)`), and a nonlinear step is one step of the
//! flight kernel. A nonlinear vehicle whose step fails (singular attitude, non-finite state)
//! keeps its state and its status until it is reset; a linear vehicle that reaches a non-finite
//! state is reported (status non-finite, from that step) and stepped on, as the batch calls do.

use crate::error::{Error, Result};
use crate::kernel::cancel::Cancel;
use crate::kernel::envelope::Envelope;
use crate::kernel::fleet::PlantKind;
use crate::kernel::fly::{Calm, Flight, Nothing};
use crate::kernel::lanes::gather;
use crate::kernel::motors::Instant;
use crate::kernel::open_loop::{FromArrays, InputKind, InputLayout};
use crate::kernel::plant::State;
use crate::kernel::status::RunStatus;
use crate::kernel::vehicle::{Vehicle, VehicleLanes};
use crate::kernel::{fly_block, LANES};
use crate::threads;
use crate::validate::all_finite;
use nalgebra::DMatrix;
use rayon::prelude::*;

/// One block of a nonlinear step: its index, states, statuses and saturation counts.
type BlockOut<'a> = (usize, (&'a mut [f64], (&'a mut [RunStatus], &'a mut [u64])));

/// Below this many vehicles a step runs on the calling thread (no pool dispatch).
pub const PARALLEL_FROM: usize = 512;

/// What a stepper steps.
#[derive(Debug, Clone)]
pub enum StepPlant {
    /// x⁺ = Φ x + Γ u (n states, m inputs); `coef` is `[Φ Γ]`, n × (n + m), row-major.
    Linear {
        /// States.
        n: usize,
        /// Inputs.
        m: usize,
        /// `[Φ Γ]`, row-major.
        coef: Vec<f64>,
    },
    /// One RK4 step of the rigid body with inputs held; one lane block per [`LANES`] vehicles.
    Nonlinear {
        /// The vehicles of each block (padding lanes repeat the last vehicle).
        blocks: Vec<VehicleLanes<LANES>>,
        /// Rotor forces (clipped, counted) or wrenches.
        kind: InputKind,
        /// Step, s.
        dt: f64,
        /// The envelope: a vehicle whose new state leaves it stops there (status left the
        /// envelope), as in a closed loop; None: no bounds.
        envelope: Option<Envelope>,
    },
}

/// A fleet of `runs` vehicles stepped together.
#[derive(Debug, Clone)]
pub struct Stepper {
    plant: StepPlant,
    runs: usize,
    /// Per vehicle: how it ended (Ok while it flies).
    pub status: Vec<RunStatus>,
    /// Per vehicle: steps taken with a rotor force clipped.
    pub saturated_steps: Vec<u64>,
    /// Steps taken.
    pub steps: usize,
}

impl Stepper {
    /// A linear stepper of `runs` vehicles from Φ (n × n) and Γ (n × m).
    pub fn linear(phi: &DMatrix<f64>, gamma: &DMatrix<f64>, runs: usize) -> Result<Self> {
        let n = phi.nrows();
        if n == 0 || phi.ncols() != n {
            return Err(Error::value("A", "must be square with n >= 1"));
        }
        if gamma.nrows() != n {
            return Err(Error::value("B", format!("must have n = {n} rows")));
        }
        all_finite("A", phi.as_slice())?;
        all_finite("B", gamma.as_slice())?;
        let m = gamma.ncols();
        let mut coef = Vec::with_capacity(n * (n + m));
        for i in 0..n {
            coef.extend((0..n).map(|j| phi[(i, j)]));
            coef.extend((0..m).map(|k| gamma[(i, k)]));
        }
        Self::new(StepPlant::Linear { n, m, coef }, runs)
    }

    /// A nonlinear stepper: one vehicle per run (`vehicles.len()` runs), step `dt`.
    pub fn nonlinear(vehicles: &[Vehicle], kind: InputKind, dt: f64) -> Result<Self> {
        crate::validate::positive("dt", dt)?;
        if vehicles.iter().any(|v| !v.effects.is_off()) {
            return Err(crate::Error::value(
                "params",
                "the stepper flies the ideal rigid body: vehicle effects (motor_tau, drag, \
                 angular_drag) are flown by simulate, propagate, closed_loop and MonteCarlo",
            ));
        }
        let runs = vehicles.len();
        let blocks = vehicles
            .chunks(LANES)
            .map(|c| {
                let mut v = VehicleLanes::splat(&c[0]);
                for i in 1..LANES {
                    v.set_lane(i, &c[i.min(c.len() - 1)]);
                }
                v
            })
            .collect();
        Self::new(
            StepPlant::Nonlinear {
                blocks,
                kind,
                dt,
                envelope: None,
            },
            runs,
        )
    }

    /// Stop each nonlinear vehicle whose state leaves `envelope` (checked before and after
    /// every step, as the closed loop checks it); None switches the bounds off. Errors name
    /// `"envelope"` (a linear plant has none) or the bound.
    pub fn set_envelope(&mut self, envelope: Option<Envelope>) -> Result<()> {
        if let Some(e) = &envelope {
            e.validate()?;
        }
        match &mut self.plant {
            StepPlant::Nonlinear { envelope: env, .. } => {
                *env = envelope;
                Ok(())
            }
            StepPlant::Linear { .. } if envelope.is_none() => Ok(()),
            StepPlant::Linear { .. } => Err(Error::value(
                "envelope",
                "only a nonlinear plant has a flight envelope",
            )),
        }
    }

    fn new(plant: StepPlant, runs: usize) -> Result<Self> {
        if runs == 0 {
            return Err(Error::value("x0", "the fleet is empty (0 vehicles)"));
        }
        Ok(Stepper {
            plant,
            runs,
            status: vec![RunStatus::Ok; runs],
            saturated_steps: vec![0; runs],
            steps: 0,
        })
    }

    /// Vehicles.
    pub fn runs(&self) -> usize {
        self.runs
    }

    /// States per vehicle.
    pub fn n_states(&self) -> usize {
        match &self.plant {
            StepPlant::Linear { n, .. } => *n,
            StepPlant::Nonlinear { .. } => 12,
        }
    }

    /// Inputs per vehicle.
    pub fn n_inputs(&self) -> usize {
        match &self.plant {
            StepPlant::Linear { m, .. } => *m,
            StepPlant::Nonlinear { .. } => 4,
        }
    }

    /// Back to step 0: statuses and counts cleared (the caller resets the states).
    pub fn reset(&mut self) {
        self.status.fill(RunStatus::Ok);
        self.saturated_steps.fill(0);
        self.steps = 0;
    }

    /// Clear the status and saturation count of the vehicles `runs` only (their states are the
    /// caller's to write; the step count is kept): the reset of one vehicle of a fleet whose
    /// episodes end at different steps. Errors name `"runs"`.
    pub fn reset_runs(&mut self, runs: &[usize]) -> Result<()> {
        let n = self.runs();
        if let Some(&i) = runs.iter().find(|&&i| i >= n) {
            return Err(Error::value(
                "runs",
                format!("vehicle {i} out of range for a fleet of {n}"),
            ));
        }
        for &i in runs {
            self.status[i] = RunStatus::Ok;
            self.saturated_steps[i] = 0;
        }
        Ok(())
    }

    /// Advance every flying vehicle one step in place: `x` is N × n, `u` is m values for every
    /// vehicle (`per_run` false) or N × m. Errors name `"x"` or `"u"`.
    pub fn step(
        &mut self,
        x: &mut [f64],
        u: &[f64],
        per_run: bool,
        threads: Option<usize>,
    ) -> Result<()> {
        let (n, m, runs) = (self.n_states(), self.n_inputs(), self.runs);
        if x.len() != runs * n {
            return Err(Error::value(
                "x",
                format!("expected {runs} × {n} states, got {}", x.len()),
            ));
        }
        let want = if per_run { runs * m } else { m };
        if u.len() != want {
            return Err(Error::value(
                "u",
                format!("expected {want} values, got {}", u.len()),
            ));
        }
        all_finite("u", u)?;
        let k = self.steps;
        let parallel = runs >= PARALLEL_FROM;
        match &self.plant {
            StepPlant::Linear { coef, .. } => {
                let run = |(r, xr): (usize, &mut [f64])| {
                    let ur = if per_run { &u[r * m..(r + 1) * m] } else { u };
                    linear_step(n, m, coef, xr, ur);
                };
                if parallel {
                    threads::install(threads, || x.par_chunks_mut(n).enumerate().for_each(run))?;
                } else {
                    x.chunks_mut(n).enumerate().for_each(run);
                }
                // A linear step cannot be singular; a non-finite state is reported, not frozen.
                for (r, xr) in x.chunks(n).enumerate() {
                    if self.status[r] == RunStatus::Ok && xr.iter().any(|v| !v.is_finite()) {
                        self.status[r] = RunStatus::NonFinite { step: k };
                    }
                }
            }
            StepPlant::Nonlinear {
                blocks,
                kind,
                dt,
                envelope,
            } => {
                let flight = Flight {
                    dt: *dt,
                    steps: 1,
                    envelope: *envelope,
                    cancel: &Cancel::new(),
                };
                let layout = if per_run {
                    InputLayout::PerRun
                } else {
                    InputLayout::Constant
                };
                let status = &self.status;
                let fly = |(b, (xb, (st, sat))): BlockOut<'_>| {
                    let first = b * LANES;
                    let lanes = st.len();
                    let v = &blocks[b];
                    let x0: State<LANES> = gather(xb, true, 0, lanes);
                    let mut drive = FromArrays::new(u, layout, *kind, 1, first, lanes, v);
                    let o = fly_block(
                        PlantKind::Nonlinear,
                        &flight,
                        v,
                        x0,
                        lanes,
                        &mut drive,
                        &mut Calm,
                        &mut Nothing,
                        &mut Instant,
                    );
                    for i in 0..lanes {
                        if status[first + i] != RunStatus::Ok {
                            continue; // stopped earlier: keeps its state and status
                        }
                        for j in 0..12 {
                            xb[i * 12 + j] = o.x[j].0[i];
                        }
                        sat[i] += o.sat_steps[i];
                        st[i] = match o.status[i] {
                            RunStatus::Singular { .. } => RunStatus::Singular { step: k },
                            RunStatus::NonFinite { .. } => RunStatus::NonFinite { step: k },
                            // checked at x[k] (s = 0) and x[k + 1] (s = 1)
                            RunStatus::LeftEnvelope { step: s } => {
                                RunStatus::LeftEnvelope { step: k + s }
                            }
                            other => other,
                        };
                    }
                };
                let mut new_status = self.status.clone();
                let sat = &mut self.saturated_steps;
                if parallel {
                    threads::install(threads, || {
                        x.par_chunks_mut(LANES * 12)
                            .zip(
                                new_status
                                    .par_chunks_mut(LANES)
                                    .zip(sat.par_chunks_mut(LANES)),
                            )
                            .enumerate()
                            .for_each(fly)
                    })?;
                } else {
                    x.chunks_mut(LANES * 12)
                        .zip(new_status.chunks_mut(LANES).zip(sat.chunks_mut(LANES)))
                        .enumerate()
                        .for_each(fly);
                }
                self.status = new_status;
            }
        }
        self.steps += 1;
        Ok(())
    }
}

/// The word of a run's stream (seed, run) where the draws of its episodes start (2⁶⁵: beyond
/// the vehicle, start and disturbance draws from word 0 and the sensor's from 2⁶⁴).
pub const EPISODE_WORD: u128 = 1 << 65;

/// The words of the stream given to one episode (2²⁰ words: 2¹⁹ uniforms).
pub const EPISODE_WORDS: u128 = 1 << 20;

/// The largest episode index whose words stay inside a ChaCha8 stream (2⁶⁸ words).
pub const MAX_EPISODE: u64 = (((1u128 << 68) - EPISODE_WORD) / EPISODE_WORDS - 1) as u64;

/// The first `count` uniforms in [0, 1) of episode `episode` of vehicle `run`: the run's own
/// ChaCha8 stream (seed, run), as Monte Carlo derives it, read from word
/// `EPISODE_WORD + episode · EPISODE_WORDS`. Errors name `"episode"` and `"count"`.
pub fn episode_uniforms(seed: u64, run: usize, episode: u64, count: usize) -> Result<Vec<f64>> {
    use rand::Rng;
    if episode > MAX_EPISODE {
        return Err(Error::value(
            "episode",
            format!("must be ≤ {MAX_EPISODE}, got {episode}"),
        ));
    }
    if count as u128 * 2 > EPISODE_WORDS {
        return Err(Error::value(
            "count",
            format!("must be ≤ {}, got {count}", EPISODE_WORDS / 2),
        ));
    }
    let mut r = crate::montecarlo::stream(seed, run);
    r.set_word_pos(EPISODE_WORD + episode as u128 * EPISODE_WORDS);
    Ok((0..count).map(|_| r.random::<f64>()).collect())
}

/// x ← Φ x + Γ u for one vehicle, summed as the batch kernels sum it.
#[inline]
fn linear_step(n: usize, m: usize, coef: &[f64], x: &mut [f64], u: &[f64]) {
    const SMALL: usize = 16;
    let mut out = [0.0f64; SMALL];
    let mut big = Vec::new();
    let out: &mut [f64] = if n <= SMALL {
        &mut out[..n]
    } else {
        big.resize(n, 0.0);
        &mut big
    };
    for (i, o) in out.iter_mut().enumerate() {
        let row = &coef[i * (n + m)..(i + 1) * (n + m)];
        let mut p = [0.0f64; 4];
        for j in 0..n {
            p[j & 3] += row[j] * x[j];
        }
        for k in 0..m {
            p[(n + k) & 3] += row[n + k] * u[k];
        }
        *o = (p[0] + p[1]) + (p[2] + p[3]);
    }
    x.copy_from_slice(out);
}
