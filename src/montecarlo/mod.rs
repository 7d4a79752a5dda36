//! Monte Carlo studies: dispersed vehicles and starts, per-run random streams, streaming
//! per-step statistics that are bit-identical for any thread count and any chunking.
//!
//! * Run i draws from its own ChaCha8 stream (seed, stream = i): first its vehicle (mass,
//!   Ix, Iy, Iz, arm, yaw_coeff, max_rotor_force), then its initial state (12 values), then per
//!   step its disturbance (3 world forces, 3 body torques). So run i is the same whatever N,
//!   the thread count or the chunking.
//! * Statistics are kept per block of [`STAT_BLOCK`] consecutive runs: groups of 8 runs are
//!   added in index order within units of 40 runs, which fly in parallel and are folded in
//!   order (Chan et al.); blocks are folded left in block order. A chunk of runs must start
//!   on a block boundary; then any split into chunks gives the same bits.
//! * Memory: O(N·12) for final states, O(blocks in flight · T·12) for statistics, plus the
//!   kept trajectories; never O(N·T·12).

mod draws;
mod estimation;
mod fold;
mod metrics;
mod stats;
#[cfg(target_arch = "x86_64")]
mod stats_avx512;

pub use draws::{
    draw_chunk, draw_run, stream, ChunkDraws, Dispersion, Extra, Kind, RunAir, Samples,
    SensorFactors, DISPERSION_FIELDS, PARAM_COLUMNS, SAMPLE_COLUMNS,
};
pub use estimation::{EstGather, EstStats};
pub use fold::{Fold, Partial};
pub use metrics::{final_error, Metrics, SETTLE_POSITION, SETTLE_SPEED, SETTLE_TILT};
pub use stats::Stats;

use crate::alloc::{alloc_f64, reserved};
use crate::error::{Error, Result};
use crate::kernel::cancel::Cancel;
use crate::kernel::envelope::Envelope;
use crate::kernel::estimator::{Estimating, Estimator};
use crate::kernel::feedback::{Controller, Feedback, Feedforward, Setpoint};
use crate::kernel::fleet::PlantKind;
use crate::kernel::fly::{Calm, Disturb, Flight, Observer};
use crate::kernel::lanes::{gather, lane_run, Lanes};
use crate::kernel::motors::Instant;
use crate::kernel::motors::Lagged;
use crate::kernel::plant::State;
use crate::kernel::status::RunStatus;
use crate::kernel::vehicle::VehicleLanes;
use crate::kernel::weather::{LaneAir, Weather};
use crate::kernel::{fly_block, LANES};
use crate::params::QuadParams;
use crate::threads;
use crate::validate::{all_finite, checked_len, positive};
use crate::wind::{Filters, Wind};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

/// Runs per statistics block.
pub const STAT_BLOCK: usize = 1000;

/// A study (everything but the runs to fly).
#[derive(Debug, Clone)]
pub struct Study<'a> {
    /// Nominal vehicle.
    pub nominal: QuadParams,
    /// Controller (designed on the nominal vehicle).
    pub ctrl: Controller,
    /// Plant.
    pub model: PlantKind,
    /// Setpoint: fixed (12) or series (T × 12).
    pub setpoint: Setpoint<'a>,
    /// Plant step.
    pub dt: f64,
    /// Steps T.
    pub steps: usize,
    /// Total runs N.
    pub runs: usize,
    /// Seed.
    pub seed: u64,
    /// Parameter dispersion.
    pub dispersion: Dispersion,
    /// Initial-state mean (12).
    pub x0_mean: [f64; 12],
    /// Initial-state standard deviation (12).
    pub x0_std: [f64; 12],
    /// Std of the world-frame force disturbance per axis, N (white, held per step).
    pub force_std: f64,
    /// Std of the body torque disturbance per axis, N m.
    pub torque_std: f64,
    /// Envelope.
    pub envelope: Envelope,
    /// Runs whose trajectories are kept in full (the first `keep`).
    pub keep: usize,
    /// The wind (felt through the vehicles' drag), if any; each run's turbulence draws from
    /// a generator seeded by its own stream (`kernel::weather::turbulence_rng`).
    pub wind: Option<&'a Wind>,
    /// The sensors and filter the controller acts through, if any: run i's sensor draws from
    /// the stream (seed, i) at word 2⁶⁴; the filter starts from its x0 or `x0_mean`.
    pub estimator: Option<&'a Estimator>,
    /// Feed-forward added to the controller's U (a trajectory's: [`Feedforward::Staged`]).
    pub feedforward: Feedforward<'a>,
    /// The path the runs track, if any: per-run position-error metrics against it.
    pub track: Option<Track<'a>>,
}

/// A tracked path: the reference position at every step and the tolerance of the time-within
/// metric.
#[derive(Debug, Clone, Copy)]
pub struct Track<'a> {
    /// Reference positions at t_k, k = 0 ..= T, (T+1) × 3.
    pub positions: &'a [f64],
    /// A step counts as within tolerance when |p − p_ref| ≤ this (m, > 0).
    pub tolerance: f64,
}

/// Columns of a run's tracking metrics: the RMS and the maximum of |p − p_ref| over the states
/// it flew (x[0] included, m), and the time it spent within the tolerance (s: dt per step whose
/// end state is within it).
pub const TRACK_COLUMNS: [&str; 3] = ["rms", "max", "time_within"];

impl Study<'_> {
    /// Columns of a run's final state and kept trajectory: 16 with lagged motors (the produced
    /// rotor forces last), else 12. (The statistics cover the 12 rigid-body states.)
    pub fn width(&self) -> usize {
        if self.nominal.effects.has_motors() {
            16
        } else {
            12
        }
    }

    /// Check everything that does not depend on the runs of a chunk.
    pub fn validate(&self) -> Result<()> {
        self.nominal.validate()?;
        positive("dt", self.dt)?;
        self.envelope.validate()?;
        self.dispersion.validate(&self.nominal)?;
        if self.runs == 0 {
            return Err(Error::value("runs", "must be >= 1"));
        }
        if self.steps == 0 {
            return Err(Error::value("steps", "must be >= 1"));
        }
        if let Some(w) = self.wind {
            w.validate()?;
        }
        let d = &self.dispersion;
        let calm = self.wind.is_none_or(|w| w.mean == [0.0; 3]);
        for (name, v) in [
            ("dispersion.wind_speed", d.wind_speed),
            ("dispersion.wind_direction", d.wind_direction),
        ] {
            if v > 0.0 && calm {
                return Err(Error::value(name, "the study has no mean wind to disperse"));
            }
        }
        if d.turbulence > 0.0 && self.wind.is_none_or(|w| w.turbulence.is_none()) {
            return Err(Error::value(
                "dispersion.turbulence",
                "the study's wind has no turbulence to disperse",
            ));
        }
        if let Some(e) = self.estimator {
            e.validate(self.steps, self.ctrl.every)?;
        }
        for (name, v) in [
            ("dispersion.sensor_noise", d.sensor_noise),
            ("dispersion.sensor_bias", d.sensor_bias),
        ] {
            if v > 0.0 && self.estimator.is_none() {
                return Err(Error::value(
                    name,
                    "the study has no sensors to disperse (no estimator)",
                ));
            }
        }
        if self.ctrl.k_motors.is_some() && !self.nominal.effects.has_motors() {
            return Err(Error::value(
                "K",
                "a 4 x 16 gain feeds back the produced rotor forces, but the vehicle has no \
                 lagged motors (motor_tau = 0)",
            ));
        }
        all_finite("initial.mean", &self.x0_mean)?;
        all_finite("initial.std", &self.x0_std)?;
        if self.x0_std.iter().any(|s| *s < 0.0) {
            return Err(Error::value("initial.std", "must be >= 0"));
        }
        for (name, v) in [
            ("disturbance.force_std", self.force_std),
            ("disturbance.torque_std", self.torque_std),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(Error::value(
                    name,
                    format!("must be finite and >= 0, got {v}"),
                ));
            }
        }
        match self.feedforward {
            Feedforward::Zero => {}
            Feedforward::Staged(v)
                if v.len() == checked_len("feedforward", &[2 * self.steps + 1, 4])? =>
            {
                all_finite("feedforward", v)?
            }
            _ => {
                return Err(Error::value(
                    "feedforward",
                    "a study's feed-forward must be staged: (2T+1) x 4 values at t = j dt/2",
                ))
            }
        }
        if let Some(t) = &self.track {
            if t.positions.len() != checked_len("track", &[self.steps + 1, 3])? {
                return Err(Error::value(
                    "track",
                    format!(
                        "expected (T+1) x 3 = {} positions, got {}",
                        (self.steps + 1) * 3,
                        t.positions.len()
                    ),
                ));
            }
            all_finite("track", t.positions)?;
            positive("tolerance", t.tolerance)?;
        }
        match self.setpoint {
            Setpoint::Fixed(r) if r.len() == 12 => all_finite("reference", r)?,
            Setpoint::Series(r) if r.len() == checked_len("reference", &[self.steps, 12])? => {
                all_finite("reference", r)?
            }
            _ => {
                return Err(Error::value(
                    "reference",
                    "must be 12 values or a T x 12 series",
                ))
            }
        }
        Ok(())
    }
}

/// The result of one chunk of runs.
#[derive(Debug, Clone)]
pub struct Chunk {
    /// What the chunk contributes to the fold: first run, runs, block statistics, metrics.
    pub partial: Partial,
    /// Final states, runs × n (n = 12, or 16 with lagged motors: the produced forces last).
    pub final_x: Vec<f64>,
    /// Per run: how it ended.
    pub status: Vec<RunStatus>,
    /// Per run: steps with a rotor saturated.
    pub sat_steps: Vec<u64>,
    /// Per run: largest max(|φ|, |θ|) seen (including the state it was frozen at).
    pub max_tilt: Vec<f64>,
    /// Per run: vehicle parameters used [mass, Ix, Iy, Iz, arm, yaw_coeff, max_rotor_force (inf: none)].
    pub params: Vec<f64>,
    /// Per run: initial state, runs × 12.
    pub x0: Vec<f64>,
    /// Kept trajectories of the chunk's runs with index < keep: kept × (T+1) × n.
    pub kept: Vec<f64>,
    /// Number of kept runs in this chunk.
    pub kept_runs: usize,
    /// Columns of a final state and of a kept one (12, or 16 with lagged motors).
    pub width: usize,
    /// With an estimator: per run, the RMS of x − x̂ over the steps flown, runs × 12 (else empty).
    pub est_rms: Vec<f64>,
    /// With an estimator: the kept runs' estimates, kept × (T+1) × 12 (else empty).
    pub kept_est: Vec<f64>,
    /// With a tracked path: per run, [`TRACK_COLUMNS`], runs × 3 (else empty).
    pub track: Vec<f64>,
    /// With the sensors dispersed: per run, the noise then the bias factor of each of the m
    /// outputs, runs × 2m (else empty).
    pub sensor_factors: Vec<f64>,
}

/// Per lane, the position error against a tracked path: sum of squares, maximum, steps within
/// the tolerance, steps flown.
struct TrackGather<'a> {
    track: Track<'a>,
    sq: [f64; LANES],
    max: [f64; LANES],
    within: [u64; LANES],
    n: [u64; LANES],
}

impl TrackGather<'_> {
    #[inline(always)]
    fn state(&mut self, k: usize, x: &State<LANES>, active: &[bool; LANES], lanes: usize) {
        let r = &self.track.positions[k * 3..k * 3 + 3];
        for i in 0..lanes {
            if active[i] {
                let d: [f64; 3] = std::array::from_fn(|j| x[j].0[i] - r[j]);
                let d2 = (d[0] * d[0] + d[1] * d[1]) + d[2] * d[2];
                let e = d2.sqrt();
                self.sq[i] += d2;
                self.max[i] = self.max[i].max(e);
                // the time within: the steps ending within the tolerance (k ≥ 1)
                self.within[i] += (k > 0 && e <= self.track.tolerance) as u64;
                self.n[i] += 1;
            }
        }
    }

    /// [`TRACK_COLUMNS`] of lane i (NaN RMS and maximum for a run that never flew).
    fn metrics(&self, i: usize, dt: f64) -> [f64; 3] {
        let flew = self.n[i] > 0;
        [
            (self.sq[i] / self.n[i] as f64).sqrt(),
            if flew { self.max[i] } else { f64::NAN },
            self.within[i] as f64 * dt,
        ]
    }
}

struct Noise {
    rngs: Vec<ChaCha8Rng>,
    force: f64,
    torque: f64,
}

impl<const W: usize> Disturb<W> for Noise {
    const ACTIVE: bool = true;
    #[inline(always)]
    fn draw(&mut self, _k: usize, i: usize) -> ([f64; 3], [f64; 3]) {
        let r = &mut self.rngs[i];
        let mut f = [0.0; 3];
        let mut t = [0.0; 3];
        for v in f.iter_mut() {
            let z: f64 = r.sample(StandardNormal);
            *v = self.force * z;
        }
        for v in t.iter_mut() {
            let z: f64 = r.sample(StandardNormal);
            *v = self.torque * z;
        }
        (f, t)
    }
}

struct Gather<'a> {
    stats: &'a mut Stats,
    lanes: usize,
    max_tilt: [f64; LANES],
    kept: &'a mut [f64],
    kept_lanes: usize,
    steps: usize,
    /// Columns of a kept state (12, or 16 with lagged motors).
    width: usize,
    est: Option<EstGather<'a>>,
    track: Option<TrackGather<'a>>,
}

impl Observer<LANES> for Gather<'_> {
    #[inline(always)]
    fn estimate(
        &mut self,
        k: usize,
        xhat: &State<LANES>,
        cov_factor: Option<&[[Lanes<LANES>; 12]; 12]>,
    ) {
        if let Some(e) = &mut self.est {
            e.estimate(k, xhat, cov_factor);
        }
    }
    #[inline(always)]
    fn state(&mut self, k: usize, x: &State<LANES>, active: &[bool; LANES]) {
        if let Some(e) = &mut self.est {
            e.x = *x;
            e.active = *active;
        }
        self.stats.push_group(k, x, active, self.lanes);
        if let Some(t) = &mut self.track {
            t.state(k, x, active, self.lanes);
        }
        // (All lanes, branch-free: the padding lanes are never active.)
        for i in 0..LANES {
            let tilt = x[6].0[i].abs().max(x[7].0[i].abs());
            let m = self.max_tilt[i];
            self.max_tilt[i] = if active[i] && tilt > m { tilt } else { m };
        }
        for i in 0..self.kept_lanes {
            let at = (i * (self.steps + 1) + k) * self.width;
            for j in 0..12 {
                self.kept[at + j] = x[j].0[i];
            }
        }
    }
    #[inline(always)]
    fn motors(&mut self, k: usize, f: &[Lanes<LANES>; 4]) {
        if self.width != 16 {
            return;
        }
        for i in 0..self.kept_lanes {
            let at = (i * (self.steps + 1) + k) * 16 + 12;
            for j in 0..4 {
                self.kept[at + j] = f[j].0[i];
            }
        }
    }
}

/// Runs per parallel work unit inside a statistics block (a multiple of [`LANES`] dividing
/// [`STAT_BLOCK`]).
const SUB: usize = 40;
const _: () = assert!(SUB.is_multiple_of(LANES) && STAT_BLOCK.is_multiple_of(SUB));

/// The runs of one work unit and where their results go.
struct Unit<'a> {
    first: usize,
    final_x: &'a mut [f64],
    status: &'a mut [RunStatus],
    sat_steps: &'a mut [u64],
    max_tilt: &'a mut [f64],
    kept: &'a mut [f64],
    rngs: Vec<ChaCha8Rng>,
    est_rms: &'a mut [f64],
    kept_est: &'a mut [f64],
    track: &'a mut [f64],
    /// The study's index of the unit's first run (its sensors' streams).
    run0: usize,
}

/// Fly the runs of a unit, lane group by lane group, into `stats` (empty on entry).
#[allow(clippy::too_many_arguments)]
fn fly_unit(
    study: &Study,
    flight: &Flight,
    plants: &[VehicleLanes<LANES>],
    x0: &[f64],
    len: usize,
    noisy: bool,
    air: Option<&[LaneAir]>,
    sensors: &[SensorFactors],
    unit: Unit,
    stats: &mut Stats,
) -> Result<()> {
    let n = unit.status.len();
    let nx = study.width();
    let kept_lanes_total = unit.kept.len() / (len * nx);
    let mut rg = unit.rngs.into_iter();
    let mut est_stats = stats.est.take();
    if study.estimator.is_some() && est_stats.is_none() {
        est_stats = Some(Box::new(EstStats::new(len)?));
    }
    let xhat0 = study.estimator.and_then(|e| e.x0).unwrap_or(study.x0_mean);
    let nonlinear = study.model == PlantKind::Nonlinear;
    for g in 0..n.div_ceil(LANES) {
        flight.cancel.check()?;
        let first = unit.first + g * LANES;
        let lanes = (n - g * LANES).min(LANES);
        let mut drive = Feedback::new(&study.ctrl, study.setpoint, study.feedforward, first, lanes);
        // the chunk's groups of LANES runs start at multiples of LANES (units and blocks do)
        let pl = &plants[first / LANES];
        let xs = gather(x0, true, first, lanes);
        let kept_here = kept_lanes_total.saturating_sub(g * LANES).min(lanes);
        let kslice = &mut unit.kept[(g * LANES).min(kept_lanes_total) * len * nx..];
        let est = match (study.estimator, est_stats.as_deref_mut()) {
            (Some(est), Some(st)) => Some(EstGather {
                est,
                stats: st,
                x: xs,
                active: [false; LANES],
                sq: [[0.0; 12]; LANES],
                n: [0; LANES],
                kept: &mut unit.kept_est[(g * LANES).min(kept_lanes_total) * len * 12..],
                kept_lanes: kept_here,
                steps: len - 1,
                lanes,
            }),
            _ => None,
        };
        let mut obs = Gather {
            stats: &mut *stats,
            lanes,
            max_tilt: [0.0; LANES],
            kept: kslice,
            kept_lanes: kept_here,
            steps: len - 1,
            width: nx,
            est,
            track: study.track.map(|track| TrackGather {
                track,
                sq: [0.0; LANES],
                max: [0.0; LANES],
                within: [0; LANES],
                n: [0; LANES],
            }),
        };
        // State feedback, or output feedback through the sensors and the filter.
        macro_rules! fly {
            ($disturb:expr, $motors:expr) => {
                match study.estimator {
                    None => fly_block(
                        study.model,
                        flight,
                        pl,
                        xs,
                        lanes,
                        &mut drive,
                        $disturb,
                        &mut obs,
                        $motors,
                    ),
                    Some(est) => {
                        let mut d = Estimating::new(
                            drive,
                            est,
                            study.seed,
                            unit.run0 + g * LANES,
                            lanes,
                            &xhat0,
                            false,
                            nonlinear,
                            study.ctrl.every,
                            flight.dt,
                        )
                        .with_factors(sensors, first, lanes);
                        fly_block(
                            study.model,
                            flight,
                            pl,
                            xs,
                            lanes,
                            &mut d,
                            $disturb,
                            &mut obs,
                            $motors,
                        )
                    }
                }
            };
        }
        let mut lane_rngs: Vec<ChaCha8Rng> = rg.by_ref().take(lanes).collect();
        let out = if let Some(air) = air {
            // Vehicle effects on: lagged rotors (from hover) and the weather of each run.
            while lane_rngs.len() < LANES {
                lane_rngs.push(lane_rngs[0].clone());
            }
            let gusts = study.wind.map_or(&[][..], |w| &w.gusts[..]);
            let lanes_air: [LaneAir; LANES] =
                std::array::from_fn(|i| air[lane_run(first, lanes, i)]);
            let mut motors = Lagged::new(pl, Lagged::hover(pl), study.dt);
            if noisy {
                let mut weather = Weather::<LANES, true>::new(
                    lane_rngs,
                    study.force_std,
                    study.torque_std,
                    lanes_air,
                    gusts,
                    study.dt,
                );
                fly!(&mut weather, &mut motors)
            } else {
                let mut weather = Weather::<LANES, false>::new(
                    lane_rngs,
                    study.force_std,
                    study.torque_std,
                    lanes_air,
                    gusts,
                    study.dt,
                );
                fly!(&mut weather, &mut motors)
            }
        } else if noisy {
            while lane_rngs.len() < LANES {
                lane_rngs.push(lane_rngs[0].clone());
            }
            let mut noise = Noise {
                rngs: lane_rngs,
                force: study.force_std,
                torque: study.torque_std,
            };
            fly!(&mut noise, &mut Instant)
        } else {
            fly!(&mut Calm, &mut Instant)
        };
        if out.cancelled {
            return Err(Error::Interrupted);
        }
        let tilt = obs.max_tilt;
        if let Some(e) = &obs.est {
            for i in 0..lanes {
                let r = g * LANES + i;
                unit.est_rms[r * 12..r * 12 + 12].copy_from_slice(&e.rms(i));
            }
        }
        if let Some(t) = &obs.track {
            for i in 0..lanes {
                let r = g * LANES + i;
                unit.track[r * 3..r * 3 + 3].copy_from_slice(&t.metrics(i, study.dt));
            }
        }
        for i in 0..lanes {
            let r = g * LANES + i;
            for j in 0..12 {
                unit.final_x[r * nx + j] = out.x[j].0[i];
            }
            if nx == 16 {
                for j in 0..4 {
                    unit.final_x[r * nx + 12 + j] = out.f[j].0[i];
                }
            }
            unit.status[r] = out.status[i];
            unit.sat_steps[r] = out.sat_steps[i];
            // include the state a run was frozen at (it may be the one that left the envelope)
            unit.max_tilt[r] = tilt[i].max(out.x[6].0[i].abs()).max(out.x[7].0[i].abs());
        }
    }
    stats.est = est_stats;
    Ok(())
}

/// Check that runs `start .. start + count` are a chunk of a study of `runs` runs: `start` a
/// multiple of [`STAT_BLOCK`], at least one run, all inside the study.
pub fn check_chunk(runs: usize, start: usize, count: usize) -> Result<()> {
    if !start.is_multiple_of(STAT_BLOCK) {
        return Err(Error::value(
            "start",
            format!("a chunk must start at a multiple of {STAT_BLOCK} runs, got {start}"),
        ));
    }
    if count == 0 || start.checked_add(count).is_none_or(|e| e > runs) {
        return Err(Error::value(
            "count",
            format!(
                "runs {start}..{} are outside the study of {runs} runs",
                start.saturating_add(count)
            ),
        ));
    }
    Ok(())
}

/// Fly runs `start .. start + count` of `study`. `start` must be a multiple of [`STAT_BLOCK`]
/// (so that block boundaries are global) unless it is 0. `samples` hold the chunk's rows.
pub fn run_chunk(
    study: &Study,
    samples: &Samples,
    start: usize,
    count: usize,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<Chunk> {
    study.validate()?;
    check_chunk(study.runs, start, count)?;
    for (name, v, w) in [
        ("samples.mass", samples.mass, 1),
        ("samples.inertia", samples.inertia, 3),
        ("samples.arm", samples.arm, 1),
        ("samples.yaw_coeff", samples.yaw_coeff, 1),
        ("samples.max_rotor_force", samples.max_rotor_force, 1),
        ("samples.motor_tau", samples.motor_tau, 1),
        ("samples.drag", samples.drag, 3),
        ("samples.wind", samples.wind, 3),
        ("samples.turbulence", samples.turbulence, 1),
        ("samples.x0", samples.x0, 12),
    ] {
        if let Some(v) = v {
            if v.len() != count * w {
                return Err(Error::value(
                    name,
                    format!(
                        "expected {} values for {count} runs, got {}",
                        count * w,
                        v.len()
                    ),
                ));
            }
            if name != "samples.max_rotor_force" {
                all_finite(name, v)?;
            } else if v.iter().any(|x| x.is_nan()) {
                return Err(Error::value(name, "must not be NaN"));
            }
        }
    }
    let steps = study.steps;
    let len = steps + 1;
    checked_len("statistics", &[len, 12, 5])?;
    let m = study.estimator.map_or(0, |e| e.sensor.m());
    let disp = &study.dispersion;
    let sensor_dispersed = disp.sensor_noise > 0.0 || disp.sensor_bias > 0.0;
    let noisy = study.force_std > 0.0 || study.torque_std > 0.0;
    // With vehicle effects on, every run flies the plant with them in its own air (the
    // study's wind, dispersed or given per run; shared filters when the air is the same).
    // Decided once per study (not per chunk): the nominal vehicle's effects, or effect samples.
    let effects =
        !study.nominal.effects.is_off() || samples.motor_tau.is_some() || samples.drag.is_some();
    // Every run's vehicle and start (cheap, parallel over groups of LANES runs); its air,
    // sensor factors and stream only when the flight uses them.
    let keep_extras = noisy || effects || sensor_dispersed;
    let ChunkDraws {
        plants,
        x0,
        params,
        extras,
    } = draw_chunk(study, samples, start, count, keep_extras, threads, cancel)?;
    let kept_extras = if keep_extras { count } else { 0 };
    let mut rngs: Vec<ChaCha8Rng> = reserved("random streams", kept_extras)?;
    let mut airs: Vec<RunAir> = reserved("air", kept_extras)?;
    let mut sensors: Vec<SensorFactors> =
        reserved("sensor factors", if sensor_dispersed { count } else { 0 })?;
    let mut sensor_factors = alloc_f64(
        "sensor_factors",
        &[if sensor_dispersed { count } else { 0 }, 2 * m],
    )?;
    for (l, (air, sf, r)) in extras.into_iter().flatten().enumerate() {
        if sensor_dispersed {
            sensor_factors[l * 2 * m..l * 2 * m + m].copy_from_slice(&sf[..m]);
            sensor_factors[l * 2 * m + m..(l + 1) * 2 * m].copy_from_slice(&sf[12..12 + m]);
            sensors.push(sf);
        }
        rngs.push(r);
        airs.push(air);
    }
    // (the noisy and effect flights take their streams from `rngs`, the effects their air)
    debug_assert_eq!(rngs.len(), kept_extras);
    let kept_runs = study.keep.saturating_sub(start).min(count);
    let nx = study.width();
    let mut kept = alloc_f64("trajectories", &[kept_runs, len, nx])?;
    let mut final_x = alloc_f64("final", &[count, nx])?;
    let mut status = vec![RunStatus::Ok; count];
    let mut sat_steps = vec![0u64; count];
    let mut max_tilt = vec![0.0f64; count];
    let estimating = study.estimator.is_some();
    let mut est_rms = alloc_f64("est_rms", &[if estimating { count } else { 0 }, 12])?;
    let mut kept_est = alloc_f64(
        "trajectories",
        &[if estimating { kept_runs } else { 0 }, len, 12],
    )?;
    let tw = if study.track.is_some() { 3 } else { 0 };
    let mut track = alloc_f64("track", &[count, tw])?;
    let nblocks = count.div_ceil(STAT_BLOCK);
    let flight = Flight {
        dt: study.dt,
        steps,
        envelope: Some(study.envelope),
        cancel,
    };
    let air: Option<Vec<LaneAir>> = if !effects {
        None
    } else {
        let turb = study.wind.and_then(|w| w.turbulence);
        let mut out: Vec<LaneAir> = Vec::with_capacity(count);
        let mut last: Option<(RunAir, LaneAir)> = None;
        for (l, a) in airs.iter().enumerate() {
            let lane = match last {
                Some((prev, la)) if prev == *a => la,
                _ => LaneAir {
                    mean: a.mean,
                    turbulence: match &turb {
                        Some(t) => Some(Filters::new(t, &a.mean, a.scale, study.dt).map_err(
                            |e| match e {
                                Error::Value { msg, .. } if samples.wind.is_some() => {
                                    Error::value(format!("samples[{}].wind", start + l), msg)
                                }
                                other => other,
                            },
                        )?),
                        None => None,
                    },
                },
            };
            last = Some((*a, lane));
            out.push(lane);
        }
        Some(out)
    };
    // Work unit: a sub-block of SUB runs. A block's statistics are its units' statistics folded
    // in unit order, so they do not depend on the thread count or on which thread flew a unit
    // (and blocks do not depend on the chunking). With enough blocks to keep every thread busy,
    // each thread flies whole blocks (no barrier per block, one scratch buffer per block);
    // otherwise the units of one block fly in parallel.
    let mut rng_iter = rngs.into_iter();
    let mut block_units: Vec<Vec<Unit>> = Vec::with_capacity(nblocks);
    let kept_len = len * nx;
    let est_len = len * 12;
    {
        let mut fx = &mut final_x[..];
        let mut fa = &mut status[..];
        let mut ss = &mut sat_steps[..];
        let mut mt = &mut max_tilt[..];
        let mut kp = &mut kept[..];
        let mut er = &mut est_rms[..];
        let mut ke = &mut kept_est[..];
        let mut tr = &mut track[..];
        let (erw, kew) = if estimating { (12, est_len) } else { (0, 0) };
        for b in 0..nblocks {
            let base = b * STAT_BLOCK;
            let n = (count - base).min(STAT_BLOCK);
            let kb = kept_runs.saturating_sub(base).min(n);
            let subs = n.div_ceil(SUB);
            let mut units: Vec<Unit> = Vec::with_capacity(subs);
            for u in 0..subs {
                let m = (n - u * SUB).min(SUB);
                let km = kb.saturating_sub(u * SUB).min(m);
                let (a, r1) = std::mem::take(&mut fx).split_at_mut(m * nx);
                let (c, r2) = std::mem::take(&mut fa).split_at_mut(m);
                let (d, r3) = std::mem::take(&mut ss).split_at_mut(m);
                let (e, r4) = std::mem::take(&mut mt).split_at_mut(m);
                let (k, r5) = std::mem::take(&mut kp).split_at_mut(km * kept_len);
                (fx, fa, ss, mt, kp) = (r1, r2, r3, r4, r5);
                let (g, r6) = std::mem::take(&mut er).split_at_mut(m * erw);
                let (h, r7) = std::mem::take(&mut ke).split_at_mut(km * kew);
                let (tk, r8) = std::mem::take(&mut tr).split_at_mut(m * tw);
                (er, ke, tr) = (r6, r7, r8);
                let rngs: Vec<ChaCha8Rng> = rng_iter.by_ref().take(m).collect();
                units.push(Unit {
                    first: base + u * SUB,
                    final_x: a,
                    status: c,
                    sat_steps: d,
                    max_tilt: e,
                    kept: k,
                    rngs,
                    est_rms: g,
                    kept_est: h,
                    track: tk,
                    run0: start + base + u * SUB,
                });
            }
            block_units.push(units);
        }
    }
    let fly = |unit: Unit, stats: &mut Stats| {
        fly_unit(
            study,
            &flight,
            &plants,
            &x0,
            len,
            noisy,
            air.as_deref(),
            &sensors,
            unit,
            stats,
        )
    };
    let blocks: Vec<Stats> = threads::install(threads, || {
        if nblocks >= 2 * rayon::current_num_threads() {
            // One scratch `part` per rayon job, not per block: each is (T+1) × 12 × 4 values,
            // and fresh ones cost page faults (the f450 engine at N = 2·10⁴ took 36k page
            // faults per run with them, 29k without). `reset` empties it for every unit, so
            // which blocks share one does not matter.
            block_units
                .into_par_iter()
                .map_init(
                    || None,
                    |scratch: &mut Option<Stats>, units| {
                        let part = match scratch {
                            Some(p) => p,
                            None => scratch.insert(Stats::new(len)?),
                        };
                        let mut block = Stats::new(len)?;
                        for unit in units {
                            part.reset();
                            fly(unit, part)?;
                            block.merge(part)?;
                        }
                        Ok(block)
                    },
                )
                .collect::<Result<Vec<Stats>>>()
        } else {
            let mut blocks = Vec::with_capacity(nblocks);
            for units in block_units {
                let parts: Vec<Result<Stats>> = units
                    .into_par_iter()
                    .map(|unit| {
                        let mut part = Stats::new(len)?;
                        fly(unit, &mut part)?;
                        Ok(part)
                    })
                    .collect();
                let mut block = Stats::new(len)?;
                for part in parts {
                    block.merge(&part?)?;
                }
                blocks.push(block);
            }
            Ok(blocks)
        }
    })??;
    // The final reference: the setpoint's last, or a tracked path's position at t_T.
    let mut tracked_end = [0.0; 12];
    let last = match (study.track, study.setpoint) {
        (Some(t), _) => {
            tracked_end[..3].copy_from_slice(&t.positions[t.positions.len() - 3..]);
            &tracked_end[..]
        }
        (None, Setpoint::Fixed(r)) => r,
        (None, Setpoint::Series(r) | Setpoint::PerRun(r)) => &r[r.len() - 12..],
    };
    let metrics = Metrics::of_runs(&final_x, nx, &status, &sat_steps, &max_tilt, last);
    Ok(Chunk {
        partial: Partial {
            start,
            runs: count,
            blocks,
            metrics,
        },
        final_x,
        status,
        sat_steps,
        max_tilt,
        params,
        x0,
        kept,
        kept_runs,
        width: nx,
        est_rms,
        kept_est,
        track,
        sensor_factors,
    })
}

#[cfg(test)]
mod tests;
mod transpose;
