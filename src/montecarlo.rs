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

use crate::closed_loop::{
    block_lanes, fly_dispatch, Calm, Controller, Disturb, Envelope, Fate, Fleet, Flight, Observer,
    PlantModel, Setpoint,
};
use crate::error::{all_finite, alloc_f64, checked_len, positive, Error, Result};
use crate::nonlinear::{Plant, LANES, V};
use crate::params::QuadParams;
use crate::threads;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

/// Runs per statistics block.
pub const STAT_BLOCK: usize = 1000;

static CANCEL: AtomicBool = AtomicBool::new(false);

/// Ask running chunks to stop at their next group of runs (they return [`Error::Interrupted`]).
pub fn cancel() {
    CANCEL.store(true, Ordering::SeqCst);
}

/// Clear a cancellation request (the Python runner does this when a study starts).
pub fn reset_cancel() {
    CANCEL.store(false, Ordering::SeqCst);
}

/// Shape of the dispersion distributions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// value = nominal · (1 + w · U(−1, 1)), w < 1.
    Uniform,
    /// value = nominal · (1 + s · N(0, 1)), s < 0.5, redrawn while ≤ 0.
    Normal,
}

impl Kind {
    /// Parse `"uniform"` or `"normal"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "uniform" => Ok(Kind::Uniform),
            "normal" => Ok(Kind::Normal),
            _ => Err(Error::value(
                "kind",
                format!("unknown dispersion kind {s:?}; expected \"uniform\" or \"normal\""),
            )),
        }
    }
}

/// Relative dispersion of each parameter (half-width for uniform, std for normal).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dispersion {
    /// Mass.
    pub mass: f64,
    /// Each of Ix, Iy, Iz (independently).
    pub inertia: f64,
    /// Arm.
    pub arm: f64,
    /// Yaw coefficient.
    pub yaw_coeff: f64,
    /// Maximum rotor force.
    pub max_rotor_force: f64,
    /// Distribution shape.
    pub kind: Kind,
}

impl Dispersion {
    fn validate(&self, nominal: &QuadParams) -> Result<()> {
        let limit = match self.kind {
            Kind::Uniform => 1.0,
            Kind::Normal => 0.5,
        };
        for (name, v) in [
            ("dispersion.mass", self.mass),
            ("dispersion.inertia", self.inertia),
            ("dispersion.arm", self.arm),
            ("dispersion.yaw_coeff", self.yaw_coeff),
            ("dispersion.max_rotor_force", self.max_rotor_force),
        ] {
            if !(v >= 0.0 && v < limit) {
                return Err(Error::value(
                    name,
                    format!("must be in [0, {limit}) for kind {:?}, got {v}", self.kind),
                ));
            }
        }
        if self.max_rotor_force > 0.0 && nominal.max_rotor_force.is_none() {
            return Err(Error::value(
                "dispersion.max_rotor_force",
                "the nominal vehicle has no max_rotor_force to disperse",
            ));
        }
        Ok(())
    }
}

/// Optional explicit per-run values (replacing the random draws of those quantities).
#[derive(Debug, Clone, Copy, Default)]
pub struct Samples<'a> {
    /// Mass per run (N).
    pub mass: Option<&'a [f64]>,
    /// Inertia per run (N × 3).
    pub inertia: Option<&'a [f64]>,
    /// Arm per run (N).
    pub arm: Option<&'a [f64]>,
    /// Yaw coefficient per run (N).
    pub yaw_coeff: Option<&'a [f64]>,
    /// Maximum rotor force per run (N).
    pub max_rotor_force: Option<&'a [f64]>,
    /// Initial state per run (N × 12).
    pub x0: Option<&'a [f64]>,
}

/// A study (everything but the runs to fly).
#[derive(Debug, Clone)]
pub struct Study<'a> {
    /// Nominal vehicle.
    pub nominal: QuadParams,
    /// Controller (designed on the nominal vehicle).
    pub ctrl: Controller,
    /// Plant model.
    pub model: PlantModel,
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
}

impl Study<'_> {
    /// Check everything that does not depend on the runs of a chunk.
    pub fn validate(&self) -> Result<()> {
        self.nominal.validate()?;
        positive("dt", self.dt)?;
        self.envelope.validate()?;
        self.dispersion.validate(&self.nominal)?;
        if self.runs == 0 {
            return Err(Error::value("runs", "must be >= 1"));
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

/// The random stream of run `run`.
pub fn stream(seed: u64, run: usize) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(run as u64);
    r
}

fn disperse(rng: &mut ChaCha8Rng, nominal: f64, width: f64, kind: Kind) -> f64 {
    match kind {
        Kind::Uniform => {
            let u: f64 = rng.random::<f64>() * 2.0 - 1.0;
            nominal * (1.0 + width * u)
        }
        Kind::Normal => loop {
            let z: f64 = rng.sample(StandardNormal);
            let v = nominal * (1.0 + width * z);
            if v > 0.0 {
                break v;
            }
        },
    }
}

/// Vehicle and initial state of run `run` (global index), `local` its index in `samples`.
pub fn draw_run(
    study: &Study,
    samples: &Samples,
    run: usize,
    local: usize,
) -> Result<(QuadParams, [f64; 12], ChaCha8Rng)> {
    let mut rng = stream(study.seed, run);
    let d = &study.dispersion;
    let n = &study.nominal;
    let mut p = *n;
    p.mass = disperse(&mut rng, n.mass, d.mass, d.kind);
    for k in 0..3 {
        p.inertia[k] = disperse(&mut rng, n.inertia[k], d.inertia, d.kind);
    }
    p.arm = disperse(&mut rng, n.arm, d.arm, d.kind);
    p.yaw_coeff = disperse(&mut rng, n.yaw_coeff, d.yaw_coeff, d.kind);
    let fmax = disperse(
        &mut rng,
        n.max_rotor_force.unwrap_or(1.0),
        d.max_rotor_force,
        d.kind,
    );
    p.max_rotor_force = n.max_rotor_force.map(|_| fmax);
    let mut x0 = [0.0; 12];
    for j in 0..12 {
        let z: f64 = rng.sample(StandardNormal);
        x0[j] = study.x0_mean[j] + study.x0_std[j] * z;
    }
    if let Some(v) = samples.mass {
        p.mass = v[local];
    }
    if let Some(v) = samples.inertia {
        p.inertia = [v[local * 3], v[local * 3 + 1], v[local * 3 + 2]];
    }
    if let Some(v) = samples.arm {
        p.arm = v[local];
    }
    if let Some(v) = samples.yaw_coeff {
        p.yaw_coeff = v[local];
    }
    if let Some(v) = samples.max_rotor_force {
        p.max_rotor_force = if v[local].is_infinite() {
            None
        } else {
            Some(v[local])
        };
    }
    if let Some(v) = samples.x0 {
        x0.copy_from_slice(&v[local * 12..local * 12 + 12]);
    }
    p.validate().map_err(|e| match e {
        Error::Value { arg, msg } => Error::value(
            format!("samples[{run}].{arg}"),
            format!("{msg} (run {run})"),
        ),
        other => other,
    })?;
    Ok((p, x0, rng))
}

/// Per-step statistics of a set of runs: count, mean, M2 (sum of squared deviations), min, max.
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    /// Steps + 1.
    pub len: usize,
    /// Active runs per step, (T+1).
    pub count: Vec<u64>,
    /// Mean, (T+1) × 12.
    pub mean: Vec<f64>,
    /// Sum of squared deviations, (T+1) × 12.
    pub m2: Vec<f64>,
    /// Minimum, (T+1) × 12 (+inf where count = 0).
    pub min: Vec<f64>,
    /// Maximum, (T+1) × 12 (−inf where count = 0).
    pub max: Vec<f64>,
}

impl Stats {
    /// Empty statistics for `len` = T+1 steps.
    pub fn new(len: usize) -> Result<Self> {
        let n = checked_len("statistics", &[len, 12])?;
        let mut min = alloc_f64("statistics", &[n])?;
        let mut max = alloc_f64("statistics", &[n])?;
        min.fill(f64::INFINITY);
        max.fill(f64::NEG_INFINITY);
        Ok(Stats {
            len,
            count: vec![0; len],
            mean: alloc_f64("statistics", &[n])?,
            m2: alloc_f64("statistics", &[n])?,
            min,
            max,
        })
    }

    /// Back to empty (no allocation).
    pub fn reset(&mut self) {
        self.count.fill(0);
        self.mean.fill(0.0);
        self.m2.fill(0.0);
        self.min.fill(f64::INFINITY);
        self.max.fill(f64::NEG_INFINITY);
    }

    /// Add the active lanes of a group of runs at step k: the group's own mean and squared
    /// deviations (lanes in order), then one Chan update.
    #[inline(always)]
    fn push_group(&mut self, k: usize, x: &[V<LANES>; 12], active: &[bool; LANES], lanes: usize) {
        let na = active[..lanes].iter().filter(|&&a| a).count();
        if na == 0 {
            return;
        }
        let nb = na as f64;
        // Lane-major copy, so that the twelve states go together in vectors; the active lanes
        // are added one after the other, in lane order.
        let mut t = [[0.0f64; 16]; LANES];
        for j in 0..12 {
            for i in 0..LANES {
                t[i][j] = x[j].0[i];
            }
        }
        let on = |i: usize| i < lanes && active[i];
        let mut sum = [0.0f64; 16];
        let mut lo = [f64::INFINITY; 16];
        let mut hi = [f64::NEG_INFINITY; 16];
        for (i, row) in t.iter().enumerate() {
            if on(i) {
                for j in 0..16 {
                    sum[j] += row[j];
                    lo[j] = lo[j].min(row[j]);
                    hi[j] = hi[j].max(row[j]);
                }
            }
        }
        let mut mean = [0.0f64; 16];
        for j in 0..16 {
            mean[j] = sum[j] / nb;
        }
        let mut m2 = [0.0f64; 16];
        for (i, row) in t.iter().enumerate() {
            if on(i) {
                for j in 0..16 {
                    let d = row[j] - mean[j];
                    m2[j] += d * d;
                }
            }
        }
        let o = k * 12;
        let prior = self.count[k];
        let w = ChanWeights::new(prior, na as u64);
        for j in 0..12 {
            let (m, q) = w.apply(self.mean[o + j], self.m2[o + j], mean[j], m2[j]);
            self.mean[o + j] = m;
            self.m2[o + j] = q;
            self.min[o + j] = self.min[o + j].min(lo[j]);
            self.max[o + j] = self.max[o + j].max(hi[j]);
        }
        self.count[k] = prior + na as u64;
    }

    /// Fold `b` (the statistics of later runs) into `self` (Chan et al.).
    pub fn merge(&mut self, b: &Stats) -> Result<()> {
        if b.len != self.len {
            return Err(Error::value(
                "stats",
                format!(
                    "cannot merge statistics of {} and {} steps",
                    self.len, b.len
                ),
            ));
        }
        for k in 0..self.len {
            let (na, nb) = (self.count[k], b.count[k]);
            if nb == 0 {
                continue;
            }
            let o = k * 12;
            let w = ChanWeights::new(na, nb);
            for j in 0..12 {
                let (m, q) = w.apply(self.mean[o + j], self.m2[o + j], b.mean[o + j], b.m2[o + j]);
                self.mean[o + j] = m;
                self.m2[o + j] = q;
            }
            for j in 0..12 {
                self.min[o + j] = self.min[o + j].min(b.min[o + j]);
                self.max[o + j] = self.max[o + j].max(b.max[o + j]);
            }
            self.count[k] = na + nb;
        }
        Ok(())
    }
}

/// Chan et al.: mean and M2 of the union of a set of `na` values and a later one of `nb`; the
/// weights depend on the counts only, so they are computed once for all twelve states.
#[derive(Clone, Copy)]
struct ChanWeights {
    /// None when the first set is empty (the union is the second set).
    w: Option<(f64, f64)>,
}

impl ChanWeights {
    #[inline(always)]
    fn new(na: u64, nb: u64) -> Self {
        if na == 0 {
            return ChanWeights { w: None };
        }
        let n = (na + nb) as f64;
        let (fa, fb) = (na as f64, nb as f64);
        ChanWeights {
            w: Some((fb / n, fa * fb / n)),
        }
    }

    /// (mean, M2) of the union from (mean_a, m2_a) and (mean_b, m2_b).
    #[inline(always)]
    fn apply(&self, mean_a: f64, m2_a: f64, mean_b: f64, m2_b: f64) -> (f64, f64) {
        match self.w {
            None => (mean_b, m2_b),
            Some((wb, wab)) => {
                let d = mean_b - mean_a;
                (mean_a + d * wb, m2_a + m2_b + d * d * wab)
            }
        }
    }
}

/// The result of one chunk of runs.
#[derive(Debug, Clone)]
pub struct Chunk {
    /// First run (global index).
    pub start: usize,
    /// Runs in the chunk.
    pub runs: usize,
    /// Statistics of each block of the chunk, in block order.
    pub blocks: Vec<Stats>,
    /// Final states, runs × 12.
    pub final_x: Vec<f64>,
    /// Per run: fate.
    pub fate: Vec<Fate>,
    /// Per run: steps with a rotor saturated.
    pub sat_steps: Vec<u64>,
    /// Per run: largest max(|φ|, |θ|) seen (including the state it was frozen at).
    pub max_tilt: Vec<f64>,
    /// Per run: vehicle parameters used [mass, Ix, Iy, Iz, arm, yaw_coeff, max_rotor_force (inf: none)].
    pub params: Vec<f64>,
    /// Per run: initial state, runs × 12.
    pub x0: Vec<f64>,
    /// Kept trajectories of the chunk's runs with index < keep: kept × (T+1) × 12.
    pub kept: Vec<f64>,
    /// Number of kept runs in this chunk.
    pub kept_runs: usize,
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
}

impl Observer<LANES> for Gather<'_> {
    #[inline(always)]
    fn state(&mut self, k: usize, x: &[V<LANES>; 12], active: &[bool; LANES]) {
        self.stats.push_group(k, x, active, self.lanes);
        for i in 0..self.lanes {
            let tilt = x[6].0[i].abs().max(x[7].0[i].abs());
            if active[i] && tilt > self.max_tilt[i] {
                self.max_tilt[i] = tilt;
            }
        }
        for i in 0..self.kept_lanes {
            let at = (i * (self.steps + 1) + k) * 12;
            for j in 0..12 {
                self.kept[at + j] = x[j].0[i];
            }
        }
    }
}

/// Runs per parallel work unit inside a statistics block (a multiple of [`LANES`] dividing
/// [`STAT_BLOCK`]).
const SUB: usize = 40;

/// The runs of one work unit and where their results go.
struct Unit<'a> {
    first: usize,
    final_x: &'a mut [f64],
    fate: &'a mut [Fate],
    sat_steps: &'a mut [u64],
    max_tilt: &'a mut [f64],
    kept: &'a mut [f64],
    rngs: Vec<ChaCha8Rng>,
}

/// Fly the runs of a unit, lane group by lane group, into `stats` (empty on entry).
#[allow(clippy::too_many_arguments)]
fn fly_unit(
    study: &Study,
    flight: &Flight,
    plants: &[Plant],
    x0: &[f64],
    len: usize,
    noisy: bool,
    unit: Unit,
    stats: &mut Stats,
) -> Result<()> {
    let n = unit.fate.len();
    let kept_lanes_total = unit.kept.len() / (len * 12);
    let mut rg = unit.rngs.into_iter();
    for g in 0..n.div_ceil(LANES) {
        if CANCEL.load(Ordering::Relaxed) {
            return Err(Error::Interrupted);
        }
        let first = unit.first + g * LANES;
        let lanes = (n - g * LANES).min(LANES);
        let (pl, xs) = block_lanes(Fleet::PerRun(plants), x0, true, first, lanes);
        let kept_here = kept_lanes_total.saturating_sub(g * LANES).min(lanes);
        let kslice = &mut unit.kept[(g * LANES).min(kept_lanes_total) * len * 12..];
        let mut obs = Gather {
            stats: &mut *stats,
            lanes,
            max_tilt: [0.0; LANES],
            kept: kslice,
            kept_lanes: kept_here,
            steps: len - 1,
        };
        let mut lane_rngs: Vec<ChaCha8Rng> = rg.by_ref().take(lanes).collect();
        let out = if noisy {
            while lane_rngs.len() < LANES {
                lane_rngs.push(lane_rngs[0].clone());
            }
            let mut noise = Noise {
                rngs: lane_rngs,
                force: study.force_std,
                torque: study.torque_std,
            };
            fly_dispatch(flight, &pl, xs, lanes, first, &mut noise, &mut obs)
        } else {
            fly_dispatch(flight, &pl, xs, lanes, first, &mut Calm, &mut obs)
        };
        let tilt = obs.max_tilt;
        for i in 0..lanes {
            let r = g * LANES + i;
            for j in 0..12 {
                unit.final_x[r * 12 + j] = out.x[j].0[i];
            }
            unit.fate[r] = out.fate[i];
            unit.sat_steps[r] = out.sat_steps[i];
            // include the state a run was frozen at (it may be the one that left the envelope)
            unit.max_tilt[r] = tilt[i].max(out.x[6].0[i].abs()).max(out.x[7].0[i].abs());
        }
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
) -> Result<Chunk> {
    study.validate()?;
    if !start.is_multiple_of(STAT_BLOCK) {
        return Err(Error::value(
            "start",
            format!("a chunk must start at a multiple of {STAT_BLOCK} runs, got {start}"),
        ));
    }
    if count == 0 || start.checked_add(count).is_none_or(|e| e > study.runs) {
        return Err(Error::value(
            "count",
            format!(
                "runs {start}..{} are outside the study of {} runs",
                start.saturating_add(count),
                study.runs
            ),
        ));
    }
    for (name, v, w) in [
        ("samples.mass", samples.mass, 1),
        ("samples.inertia", samples.inertia, 3),
        ("samples.arm", samples.arm, 1),
        ("samples.yaw_coeff", samples.yaw_coeff, 1),
        ("samples.max_rotor_force", samples.max_rotor_force, 1),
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
    // Draw every run's vehicle and start (cheap, sequential per run, parallel over runs).
    let drawn: Vec<Result<(QuadParams, [f64; 12], ChaCha8Rng)>> =
        threads::install(threads, || {
            (0..count)
                .into_par_iter()
                .map(|l| {
                    if CANCEL.load(Ordering::Relaxed) {
                        return Err(Error::Interrupted);
                    }
                    draw_run(study, samples, start + l, l)
                })
                .collect()
        })?;
    let mut plants = Vec::with_capacity(count);
    let mut x0 = alloc_f64("x0", &[count, 12])?;
    let mut params = alloc_f64("params", &[count, 7])?;
    let mut rngs = Vec::with_capacity(count);
    for (l, d) in drawn.into_iter().enumerate() {
        let (p, x, r) = d?;
        plants.push(Plant::new(&p)?);
        x0[l * 12..l * 12 + 12].copy_from_slice(&x);
        params[l * 7..l * 7 + 7].copy_from_slice(&[
            p.mass,
            p.inertia[0],
            p.inertia[1],
            p.inertia[2],
            p.arm,
            p.yaw_coeff,
            p.max_rotor_force.unwrap_or(f64::INFINITY),
        ]);
        rngs.push(r);
    }
    let kept_runs = study.keep.saturating_sub(start).min(count);
    let mut kept = alloc_f64("trajectories", &[kept_runs, len, 12])?;
    let mut final_x = alloc_f64("final", &[count, 12])?;
    let mut fate = vec![Fate::Ok; count];
    let mut sat_steps = vec![0u64; count];
    let mut max_tilt = vec![0.0f64; count];
    let nblocks = count.div_ceil(STAT_BLOCK);
    let flight = Flight {
        ctrl: &study.ctrl,
        model: study.model,
        envelope: study.envelope,
        setpoint: study.setpoint,
        feedforward: crate::closed_loop::Feedforward::Zero,
        dt: study.dt,
        steps,
    };
    let noisy = study.force_std > 0.0 || study.torque_std > 0.0;
    // Work unit: a sub-block of SUB runs. A block's statistics are its units' statistics folded
    // in unit order, so they do not depend on the thread count or on which thread flew a unit
    // (and blocks do not depend on the chunking). With enough blocks to keep every thread busy,
    // each thread flies whole blocks (no barrier per block, one scratch buffer per block);
    // otherwise the units of one block fly in parallel.
    let mut rng_iter = rngs.into_iter();
    let mut block_units: Vec<Vec<Unit>> = Vec::with_capacity(nblocks);
    let kept_len = len * 12;
    {
        let mut fx = &mut final_x[..];
        let mut fa = &mut fate[..];
        let mut ss = &mut sat_steps[..];
        let mut mt = &mut max_tilt[..];
        let mut kp = &mut kept[..];
        for b in 0..nblocks {
            let base = b * STAT_BLOCK;
            let n = (count - base).min(STAT_BLOCK);
            let kb = kept_runs.saturating_sub(base).min(n);
            let subs = n.div_ceil(SUB);
            let mut units: Vec<Unit> = Vec::with_capacity(subs);
            for u in 0..subs {
                let m = (n - u * SUB).min(SUB);
                let km = kb.saturating_sub(u * SUB).min(m);
                let (a, r1) = std::mem::take(&mut fx).split_at_mut(m * 12);
                let (c, r2) = std::mem::take(&mut fa).split_at_mut(m);
                let (d, r3) = std::mem::take(&mut ss).split_at_mut(m);
                let (e, r4) = std::mem::take(&mut mt).split_at_mut(m);
                let (k, r5) = std::mem::take(&mut kp).split_at_mut(km * kept_len);
                (fx, fa, ss, mt, kp) = (r1, r2, r3, r4, r5);
                let rngs: Vec<ChaCha8Rng> = rng_iter.by_ref().take(m).collect();
                units.push(Unit {
                    first: base + u * SUB,
                    final_x: a,
                    fate: c,
                    sat_steps: d,
                    max_tilt: e,
                    kept: k,
                    rngs,
                });
            }
            block_units.push(units);
        }
    }
    let fly = |unit: Unit, stats: &mut Stats| {
        fly_unit(study, &flight, &plants, &x0, len, noisy, unit, stats)
    };
    let blocks: Vec<Stats> = threads::install(threads, || {
        if nblocks >= 2 * rayon::current_num_threads() {
            block_units
                .into_par_iter()
                .map(|units| {
                    let mut block = Stats::new(len)?;
                    let mut part = Stats::new(len)?;
                    for unit in units {
                        part.reset();
                        fly(unit, &mut part)?;
                        block.merge(&part)?;
                    }
                    Ok(block)
                })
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
    Ok(Chunk {
        start,
        runs: count,
        blocks,
        final_x,
        fate,
        sat_steps,
        max_tilt,
        params,
        x0,
        kept,
        kept_runs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretize::{discretize, Method};
    use crate::model::{model_6dof, Inputs};
    use crate::riccati::dlqr;
    use nalgebra::DMatrix;

    fn study(runs: usize, keep: usize) -> Study<'static> {
        let p = QuadParams::preset("f450").unwrap();
        let d = discretize(&model_6dof(&p, Inputs::Wrench), 2e-3, Method::Zoh).unwrap();
        let k = dlqr(
            &d.a,
            &d.b,
            &DMatrix::identity(12, 12),
            &DMatrix::identity(4, 4),
        )
        .unwrap()
        .k;
        let mut std = [0.0; 12];
        std[0] = 0.3;
        std[6] = 0.1;
        Study {
            nominal: p,
            ctrl: Controller::new(&k, &p, 1).unwrap(),
            model: PlantModel::Nonlinear,
            setpoint: Setpoint::Fixed(&[0.0; 12]),
            dt: 2e-3,
            steps: 50,
            runs,
            seed: 11,
            dispersion: Dispersion {
                mass: 0.1,
                inertia: 0.1,
                arm: 0.0,
                yaw_coeff: 0.0,
                max_rotor_force: 0.0,
                kind: Kind::Uniform,
            },
            x0_mean: [0.0; 12],
            x0_std: std,
            force_std: 0.01,
            torque_std: 1e-4,
            envelope: Envelope {
                max_tilt: 1.4,
                max_position: 100.0,
            },
            keep,
        }
    }

    fn fold(chunks: &[Chunk]) -> Stats {
        let mut total = Stats::new(chunks[0].blocks[0].len).unwrap();
        for c in chunks {
            for b in &c.blocks {
                total.merge(b).unwrap();
            }
        }
        total
    }

    #[test]
    fn chunking_and_threads_do_not_change_bits() {
        let s = study(2500, 3);
        let none = Samples::default();
        let whole = run_chunk(&s, &none, 0, 2500, Some(1)).unwrap();
        let parts = [
            run_chunk(&s, &none, 0, 1000, Some(2)).unwrap(),
            run_chunk(&s, &none, 1000, 1500, Some(2)).unwrap(),
        ];
        assert_eq!(fold(std::slice::from_ref(&whole)), fold(&parts));
        assert_eq!(&whole.final_x[..1000 * 12], &parts[0].final_x[..]);
        assert_eq!(&whole.final_x[1000 * 12..], &parts[1].final_x[..]);
        assert_eq!(whole.kept_runs, 3);
        // run i is the same in a smaller study
        let small = study(10, 0);
        let few = run_chunk(&small, &none, 0, 10, None).unwrap();
        assert_eq!(&few.final_x[..], &whole.final_x[..120]);
        assert!(run_chunk(&s, &none, 500, 100, None).is_err());
        assert!(run_chunk(&s, &none, 2000, 1000, None).is_err());
    }

    #[test]
    fn statistics_match_a_direct_computation() {
        let s = study(1200, 0);
        let c = run_chunk(&s, &Samples::default(), 0, 1200, None).unwrap();
        let st = fold(std::slice::from_ref(&c));
        let n = st.count[50] as usize;
        assert_eq!(n, c.fate.iter().filter(|f| !f.stopped()).count());
        for j in 0..12 {
            let vals: Vec<f64> = (0..1200)
                .filter(|&r| !c.fate[r].stopped())
                .map(|r| c.final_x[r * 12 + j])
                .collect();
            let mean = vals.iter().sum::<f64>() / n as f64;
            let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
            let scale = 1e-300f64.max(mean.abs()).max(var.sqrt());
            assert!(
                (st.mean[50 * 12 + j] - mean).abs() <= 1e-12 * scale,
                "mean {j}"
            );
            assert!(
                (st.m2[50 * 12 + j] / n as f64 - var).abs() <= 1e-12 * var.max(1e-300),
                "var {j}"
            );
        }
    }

    #[test]
    fn bad_dispersions_are_rejected() {
        let mut s = study(10, 0);
        s.dispersion.mass = 1.0;
        assert!(run_chunk(&s, &Samples::default(), 0, 10, None)
            .unwrap_err()
            .to_string()
            .contains("dispersion.mass"));
        let mut s = study(10, 0);
        s.dispersion.max_rotor_force = 0.1;
        assert!(run_chunk(&s, &Samples::default(), 0, 10, None).is_err());
        let s = study(10, 0);
        let m = [1.0; 9];
        let smp = Samples {
            mass: Some(&m),
            ..Samples::default()
        };
        assert!(run_chunk(&s, &smp, 0, 10, None)
            .unwrap_err()
            .to_string()
            .contains("samples.mass"));
    }
}
