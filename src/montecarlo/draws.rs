//! The random draws of a run: its own ChaCha8 stream (seed, run), the dispersed vehicle and its
//! initial state, in a fixed order, so that run i is the same whatever N, threads or chunking.

use super::Study;
use crate::error::{Error, Result};
use crate::params::QuadParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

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
    /// Distribution shape.
    pub kind: Kind,
}

impl Dispersion {
    /// Check every width against its kind's limit ([`Kind::limit`]).
    pub fn validate(&self, nominal: &QuadParams) -> Result<()> {
        let limit = self.kind.limit();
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

/// The explicit per-run values a study accepts (`samples=`), with their widths, in the order of
/// a run's parameter row (`x0` apart): mass, inertia (Ix, Iy, Iz), arm, yaw_coeff,
/// max_rotor_force (inf: none), then x0.
pub const SAMPLE_COLUMNS: [(&str, usize); 6] = [
    ("mass", 1),
    ("inertia", 3),
    ("arm", 1),
    ("yaw_coeff", 1),
    ("max_rotor_force", 1),
    ("x0", 12),
];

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
