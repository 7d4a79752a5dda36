//! The random draws of a run: its own ChaCha8 stream (seed, run), the dispersed vehicle and its
//! initial state, in a fixed order, so that run i is the same whatever N, threads or chunking.

use super::Study;
use crate::alloc::{alloc_f64, reserved};
use crate::error::{Error, Result};
use crate::kernel::cancel::Cancel;
use crate::kernel::vehicle::{Vehicle, VehicleLanes};
use crate::kernel::LANES;
use crate::params::QuadParams;
use crate::threads;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use std::sync::Mutex;

/// Shape of the dispersion distributions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// value = nominal · (1 + w · U(−1, 1)), w < 1.
    Uniform,
    /// value = nominal · (1 + s · N(0, 1)), s < 0.5, redrawn while ≤ 0.
    Normal,
}

impl Kind {
    /// The names, as Python spells them.
    pub const NAMES: [&'static str; 2] = ["uniform", "normal"];

    /// This kind's name.
    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// The exclusive upper limit of a relative width of this kind (uniform: a half-width below
    /// 1 keeps every value positive; normal: a std below 0.5 keeps the redraws rare).
    pub fn limit(self) -> f64 {
        match self {
            Kind::Uniform => 1.0,
            Kind::Normal => 0.5,
        }
    }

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
    /// Motor time constant (the nominal vehicle's must be > 0 to disperse it).
    pub motor_tau: f64,
    /// Each drag coefficient (kx, ky, kz, drag_quadratic, kp, kq, kr), independently.
    pub drag: f64,
    /// The mean wind's speed (relative, like the parameters).
    pub wind_speed: f64,
    /// The mean wind's direction: an absolute half-width (uniform) or std (normal) in degrees
    /// of a turn about the vertical.
    pub wind_direction: f64,
    /// The turbulence intensities σ (one relative factor for the three).
    pub turbulence: f64,
    /// Each sensor output's white-noise standard deviation (a factor per output and run).
    pub sensor_noise: f64,
    /// Each sensor output's bias, its fixed part and the std of its random part (a factor per
    /// output and run).
    pub sensor_bias: f64,
    /// Distribution shape.
    pub kind: Kind,
}

/// A run's air: its mean wind and the factor of its turbulence intensities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunAir {
    /// Mean wind, NED, m/s.
    pub mean: [f64; 3],
    /// Factor of σ (1: the study's turbulence).
    pub scale: f64,
}

/// A run's sensor factors: `[noise of outputs 0..12, bias of outputs 0..12]` (1 where not
/// dispersed).
pub type SensorFactors = [f64; 24];

impl Dispersion {
    /// No dispersion, uniform.
    pub const NONE: Dispersion = Dispersion {
        mass: 0.0,
        inertia: 0.0,
        arm: 0.0,
        yaw_coeff: 0.0,
        max_rotor_force: 0.0,
        motor_tau: 0.0,
        drag: 0.0,
        wind_speed: 0.0,
        wind_direction: 0.0,
        turbulence: 0.0,
        sensor_noise: 0.0,
        sensor_bias: 0.0,
        kind: Kind::Uniform,
    };

    /// The widths in the order of [`DISPERSION_FIELDS`].
    pub fn widths(&self) -> [f64; 12] {
        [
            self.mass,
            self.inertia,
            self.arm,
            self.yaw_coeff,
            self.max_rotor_force,
            self.motor_tau,
            self.drag,
            self.wind_speed,
            self.wind_direction,
            self.turbulence,
            self.sensor_noise,
            self.sensor_bias,
        ]
    }

    /// From widths in the order of [`DISPERSION_FIELDS`] (5 or 10 given: the others 0).
    pub fn from_widths(w: &[f64], kind: Kind) -> Result<Dispersion> {
        if !(w.len() == 5 || w.len() == 10 || w.len() == DISPERSION_FIELDS.len()) {
            return Err(Error::value(
                "dispersion",
                format!(
                    "expected the {} widths {DISPERSION_FIELDS:?}, got {}",
                    DISPERSION_FIELDS.len(),
                    w.len()
                ),
            ));
        }
        let g = |i: usize| w.get(i).copied().unwrap_or(0.0);
        Ok(Dispersion {
            mass: g(0),
            inertia: g(1),
            arm: g(2),
            yaw_coeff: g(3),
            max_rotor_force: g(4),
            motor_tau: g(5),
            drag: g(6),
            wind_speed: g(7),
            wind_direction: g(8),
            turbulence: g(9),
            sensor_noise: g(10),
            sensor_bias: g(11),
            kind,
        })
    }

    /// Check every width against its kind's limit ([`Kind::limit`]).
    pub fn validate(&self, nominal: &QuadParams) -> Result<()> {
        let limit = self.kind.limit();
        if !(self.wind_direction.is_finite() && (0.0..=180.0).contains(&self.wind_direction)) {
            return Err(Error::value(
                "dispersion.wind_direction",
                format!("must be in [0, 180] degrees, got {}", self.wind_direction),
            ));
        }
        if self.motor_tau > 0.0 && !nominal.effects.has_motors() {
            return Err(Error::value(
                "dispersion.motor_tau",
                "the nominal vehicle has no motor lag (motor_tau = 0) to disperse",
            ));
        }
        if self.drag > 0.0 && !nominal.effects.has_drag() {
            return Err(Error::value(
                "dispersion.drag",
                "the nominal vehicle has no drag coefficient to disperse",
            ));
        }
        for (name, v) in [
            ("dispersion.mass", self.mass),
            ("dispersion.inertia", self.inertia),
            ("dispersion.arm", self.arm),
            ("dispersion.yaw_coeff", self.yaw_coeff),
            ("dispersion.max_rotor_force", self.max_rotor_force),
            ("dispersion.motor_tau", self.motor_tau),
            ("dispersion.drag", self.drag),
            ("dispersion.wind_speed", self.wind_speed),
            ("dispersion.turbulence", self.turbulence),
            ("dispersion.sensor_noise", self.sensor_noise),
            ("dispersion.sensor_bias", self.sensor_bias),
        ] {
            if !(v >= 0.0 && v < limit) {
                return Err(Error::value(
                    name,
                    format!(
                        "must be in [0, {limit}) for kind '{}', got {v}",
                        self.kind.name()
                    ),
                ));
            }
        }
        if let (Kind::Uniform, Some(f)) = (self.kind, nominal.max_rotor_force) {
            // Up front: the heaviest vehicle the uniform draws can make must hover on the
            // weakest rotors they can make.
            let heaviest = nominal.mass * (1.0 + self.mass) * nominal.g;
            let weakest = 4.0 * f * (1.0 - self.max_rotor_force);
            if weakest < heaviest {
                return Err(Error::value(
                    if self.mass > 0.0 {
                        "dispersion.mass"
                    } else {
                        "dispersion.max_rotor_force"
                    },
                    format!(
                        "some runs could not hover: the heaviest vehicle ({:.4} kg) weighs more \
                         than the weakest rotors lift (4 x {:.4} N); narrow the dispersion",
                        nominal.mass * (1.0 + self.mass),
                        f * (1.0 - self.max_rotor_force)
                    ),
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

/// The dispersion widths, in order (one definition: `_core.DISPERSION_FIELDS`).
pub const DISPERSION_FIELDS: [&str; 12] = [
    "mass",
    "inertia",
    "arm",
    "yaw_coeff",
    "max_rotor_force",
    "motor_tau",
    "drag",
    "wind_speed",
    "wind_direction",
    "turbulence",
    "sensor_noise",
    "sensor_bias",
];

/// The explicit per-run values a study accepts (`samples=`), with their widths, in the order of
/// a run's parameter row (`x0` apart): mass, inertia (Ix, Iy, Iz), arm, yaw_coeff,
/// max_rotor_force (inf: none), motor_tau, drag (kx, ky, kz), wind (the mean, NED), turbulence
/// (the factor of σ), then x0.
pub const SAMPLE_COLUMNS: [(&str, usize); 10] = [
    ("mass", 1),
    ("inertia", 3),
    ("arm", 1),
    ("yaw_coeff", 1),
    ("max_rotor_force", 1),
    ("motor_tau", 1),
    ("drag", 3),
    ("wind", 3),
    ("turbulence", 1),
    ("x0", 12),
];

/// Columns of a run's parameter row (the sample columns but x0).
pub const PARAM_COLUMNS: usize = 15;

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
    /// Motor time constant per run (N).
    pub motor_tau: Option<&'a [f64]>,
    /// Rotor drag (kx, ky, kz) per run (N × 3).
    pub drag: Option<&'a [f64]>,
    /// Mean wind per run (N × 3).
    pub wind: Option<&'a [f64]>,
    /// Factor of the turbulence intensities per run (N).
    pub turbulence: Option<&'a [f64]>,
    /// Initial state per run (N × 12).
    pub x0: Option<&'a [f64]>,
}

/// A study (everything but the runs to fly).
/// The random stream of run `run`.
pub fn stream(seed: u64, run: usize) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(run as u64);
    r
}

fn disperse(rng: &mut ChaCha8Rng, nominal: f64, width: f64, kind: Kind) -> f64 {
    if nominal == 0.0 && width > 0.0 {
        return 0.0; // a zero stays zero (and a normal draw could never be > 0)
    }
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

/// Vehicle, initial state, air and sensor factors of run `run` (global index), `local` its
/// index in `samples`. After the vehicle and the start, the effect, wind and sensor draws, each
/// only when its width is > 0 (so a study without them draws what it drew before they existed);
/// the sensor factors one per output of the study's sensors, the noise ones first.
pub fn draw_run(
    study: &Study,
    samples: &Samples,
    run: usize,
    local: usize,
) -> Result<(QuadParams, [f64; 12], RunAir, SensorFactors, ChaCha8Rng)> {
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
    let e = &mut p.effects;
    if d.motor_tau > 0.0 {
        e.motor_tau = disperse(&mut rng, n.effects.motor_tau, d.motor_tau, d.kind);
    }
    if d.drag > 0.0 {
        let ne = &n.effects;
        for k in 0..3 {
            e.drag[k] = disperse(&mut rng, ne.drag[k], d.drag, d.kind);
        }
        e.drag_quadratic = disperse(&mut rng, ne.drag_quadratic, d.drag, d.kind);
        for k in 0..3 {
            e.angular_drag[k] = disperse(&mut rng, ne.angular_drag[k], d.drag, d.kind);
        }
    }
    let mut air = RunAir {
        mean: study.wind.map_or([0.0; 3], |w| w.mean),
        scale: 1.0,
    };
    if d.wind_speed > 0.0 {
        let s = disperse(&mut rng, 1.0, d.wind_speed, d.kind);
        air.mean = air.mean.map(|v| v * s);
    }
    if d.wind_direction > 0.0 {
        let z: f64 = match d.kind {
            Kind::Uniform => rng.random::<f64>() * 2.0 - 1.0,
            Kind::Normal => rng.sample(StandardNormal),
        };
        let turn = (d.wind_direction * z).to_radians();
        let (s, c) = turn.sin_cos();
        let [wn, we, wd] = air.mean;
        air.mean = [c * wn - s * we, s * wn + c * we, wd];
    }
    if d.turbulence > 0.0 {
        air.scale = disperse(&mut rng, 1.0, d.turbulence, d.kind);
    }
    let mut sensor = [1.0; 24];
    let m = study.estimator.map_or(0, |e| e.sensor.m());
    for (half, w) in [(0, d.sensor_noise), (12, d.sensor_bias)] {
        if w > 0.0 {
            for f in sensor[half..half + m].iter_mut() {
                *f = disperse(&mut rng, 1.0, w, d.kind);
            }
        }
    }
    if let Some(v) = samples.motor_tau {
        p.effects.motor_tau = v[local];
    }
    if let Some(v) = samples.drag {
        p.effects.drag = [v[local * 3], v[local * 3 + 1], v[local * 3 + 2]];
    }
    if let Some(v) = samples.wind {
        air.mean = [v[local * 3], v[local * 3 + 1], v[local * 3 + 2]];
    }
    if let Some(v) = samples.turbulence {
        air.scale = v[local];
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
        Error::Value { arg, msg } => {
            // Blame what made the value: the samples the user gave, or else the dispersion.
            let given = match arg.as_str() {
                "mass" => samples.mass.is_some(),
                "inertia" => samples.inertia.is_some(),
                "arm" => samples.arm.is_some(),
                "yaw_coeff" => samples.yaw_coeff.is_some(),
                "motor_tau" => samples.motor_tau.is_some(),
                a if a.starts_with("drag[") => samples.drag.is_some(),
                // 4 F_max < m g: blame the samples only when neither value was drawn
                "max_rotor_force" => {
                    (samples.max_rotor_force.is_some() || d.max_rotor_force == 0.0)
                        && (samples.mass.is_some() || d.mass == 0.0)
                }
                _ => false,
            };
            if given {
                Error::value(
                    format!("samples[{run}].{arg}"),
                    format!("{msg} (run {run})"),
                )
            } else {
                Error::value(
                    "dispersion",
                    format!(
                        "run {run} draws a vehicle that cannot fly ({arg}: {msg}); \
                         narrow the dispersion (mass {}, max_rotor_force {}, kind '{}')",
                        d.mass,
                        d.max_rotor_force,
                        d.kind.name()
                    ),
                )
            }
        }
        other => other,
    })?;
    if !(air.scale.is_finite() && air.scale >= 0.0) {
        return Err(Error::value(
            format!("samples[{run}].turbulence"),
            format!("must be finite and >= 0, got {}", air.scale),
        ));
    }
    if samples.motor_tau.is_some() && n.effects.has_motors() != p.effects.has_motors() {
        return Err(Error::value(
            format!("samples[{run}].motor_tau"),
            "must be > 0 when the nominal vehicle's motors lag, and 0 when they do not (the \
             study's states have one width)",
        ));
    }
    Ok((p, x0, air, sensor, rng))
}

/// What a run's flight needs besides its vehicle and start, kept only when the study uses it:
/// its air, its sensor factors, and its stream where it stands after the draws.
pub type Extra = (RunAir, SensorFactors, ChaCha8Rng);

/// The draws of a chunk of runs, in run order.
pub struct ChunkDraws {
    /// The vehicles of each group of [`LANES`] runs (the chunk's runs 8g .. 8g + 8 in group g;
    /// a short last group repeats its last run in the spare lanes).
    pub plants: Vec<VehicleLanes<LANES>>,
    /// Initial states, runs × 12.
    pub x0: Vec<f64>,
    /// Parameter rows, runs × [`PARAM_COLUMNS`].
    pub params: Vec<f64>,
    /// Per group, its runs' extras in run order when they were asked for (else every group's
    /// list is empty).
    pub extras: Vec<Vec<Extra>>,
}

/// A run's parameter row: the [`SAMPLE_COLUMNS`] but x0.
fn param_row(p: &QuadParams, air: &RunAir) -> [f64; PARAM_COLUMNS] {
    let e = &p.effects;
    [
        p.mass,
        p.inertia[0],
        p.inertia[1],
        p.inertia[2],
        p.arm,
        p.yaw_coeff,
        p.max_rotor_force.unwrap_or(f64::INFINITY),
        e.motor_tau,
        e.drag[0],
        e.drag[1],
        e.drag[2],
        air.mean[0],
        air.mean[1],
        air.mean[2],
        air.scale,
    ]
}

/// Draw runs `start .. start + count` on `threads`, a group of [`LANES`] runs per task, each
/// written straight into its place: its vehicle into the group's lanes (which the flight then
/// reads where they are), its start and parameters into their rows. (A table of whole draws in
/// between was 17 MB of fresh pages at N = 2·10⁴, read back on one thread.) The error is the
/// first failing run's, in run order, whatever the threads did first.
///
/// The caller has checked `samples` (each given column holds `count` runs' values, as
/// [`super::run_chunk`] does).
pub fn draw_chunk(
    study: &Study,
    samples: &Samples,
    start: usize,
    count: usize,
    extras: bool,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<ChunkDraws> {
    let mut x0 = alloc_f64("x0", &[count, 12])?;
    let mut params = alloc_f64("params", &[count, PARAM_COLUMNS])?;
    let groups = count.div_ceil(LANES);
    let mut plants: Vec<VehicleLanes<LANES>> = reserved("vehicles", groups)?;
    let mut kept: Vec<Vec<Extra>> = reserved("draws", groups)?;
    // A failed group's lanes hold the nominal vehicle until the error is returned.
    let nominal = Vehicle::new(&study.nominal)?;
    let first_error: Mutex<Option<(usize, Error)>> = Mutex::new(None);
    threads::install(threads, || {
        x0.par_chunks_mut(LANES * 12)
            .zip(params.par_chunks_mut(LANES * PARAM_COLUMNS))
            .enumerate()
            .map(|(g, (xs, ps))| {
                let mut pl = None;
                let lanes = xs.len() / 12;
                let mut more = Vec::with_capacity(if extras { lanes } else { 0 });
                for i in 0..lanes {
                    let l = g * LANES + i;
                    let drawn = cancel
                        .check()
                        .and_then(|()| draw_run(study, samples, start + l, l));
                    let (p, x, air, sensor, rng) = match drawn {
                        Ok(d) => d,
                        Err(e) => {
                            let mut first = first_error.lock().unwrap_or_else(|p| p.into_inner());
                            if first.as_ref().is_none_or(|(j, _)| l < *j) {
                                *first = Some((l, e));
                            }
                            break;
                        }
                    };
                    xs[i * 12..i * 12 + 12].copy_from_slice(&x);
                    ps[i * PARAM_COLUMNS..(i + 1) * PARAM_COLUMNS]
                        .copy_from_slice(&param_row(&p, &air));
                    let v = Vehicle::from_valid(&p);
                    match &mut pl {
                        None => pl = Some(VehicleLanes::splat(&v)),
                        // the spare lanes of a short group repeat its last run
                        Some(pl) => {
                            for j in if i + 1 == lanes { i..LANES } else { i..i + 1 } {
                                pl.set_lane(j, &v);
                            }
                        }
                    }
                    if extras {
                        more.push((air, sensor, rng));
                    }
                }
                (pl.unwrap_or_else(|| VehicleLanes::splat(&nominal)), more)
            })
            .unzip_into_vecs(&mut plants, &mut kept);
    })?;
    if let Some((_, e)) = first_error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    Ok(ChunkDraws {
        plants,
        x0,
        params,
        extras: kept,
    })
}
