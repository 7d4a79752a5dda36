//! State estimation in the loop: the steady-state discrete Kalman filter (predictor and
//! current-estimate forms) and the input policy [`Estimating`], which wraps the state feedback
//! and feeds it the estimate x̂ instead of the state.
//!
//! The filter runs at the control period (`every` plant steps) on its model
//! x⁺ = Φ x + Γ U, where U = M_nom F − [m_nom g, 0, 0, 0] is the wrench of the rotor forces
//! actually commanded (after clipping). At a control instant k, with ŷ = C x̂⁻ and the
//! innovation ν = y − ŷ (an angle's innovation wrapped to (−π, π] on the nonlinear plant),
//! when a measurement y arrives:
//! * current form: x̂ = x̂⁻ + L ν; U = −K (x̂ − r); x̂⁻ ← Φ x̂ + Γ U;
//! * predictor form: x̂ = x̂⁻; U = −K (x̂ − r); x̂⁻ ← Φ x̂ + Γ U + L ν.
//!
//! Without a new measurement (between samples, or before the first delayed one arrives) ν = 0.
//! The estimate the controller used is held between control instants; it is what observers see.

use super::feedback::Feedback;
use super::fly::{Command, Drive};
use super::lanes::{gather, Lanes};
use super::plant::State;
use super::sensor::{wrap, Sensor, SensorLanes};
use super::vehicle::VehicleLanes;
use crate::error::{Error, Result};
use crate::params::QuadParams;
use crate::validate::all_finite;
use nalgebra::DMatrix;

/// Which estimate the filter gives the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Form {
    /// x̂[k|k−1]: the prediction (python-control's `dlqe` gain, L = Φ P Cᵀ (C P Cᵀ + R)⁻¹).
    Predictor,
    /// x̂[k|k]: the prediction corrected by the measurement of step k (L = P Cᵀ (C P Cᵀ + R)⁻¹).
    Current,
}

impl Form {
    /// The names, as Python spells them.
    pub const NAMES: [&'static str; 2] = ["predictor", "current"];

    /// Parse `"predictor"` or `"current"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "predictor" => Ok(Form::Predictor),
            "current" => Ok(Form::Current),
            _ => Err(Error::value(
                "estimator.form",
                format!("unknown form {s:?}; expected \"predictor\" or \"current\""),
            )),
        }
    }
}

/// A sparse row: the nonzero entries (column, value) of one row of a matrix.
type Row = Vec<(usize, f64)>;

fn rows_of(m: &DMatrix<f64>) -> Vec<Row> {
    (0..m.nrows())
        .map(|i| {
            (0..m.ncols())
                .filter(|&j| m[(i, j)] != 0.0)
                .map(|j| (j, m[(i, j)]))
                .collect()
        })
        .collect()
}

/// A steady-state Kalman filter with its sensors, built and checked once.
#[derive(Debug, Clone)]
pub struct Estimator {
    /// The sensors it reads.
    pub sensor: Sensor,
    /// Predictor or current-estimate form.
    pub form: Form,
    phi: Vec<Row>,
    gamma: Vec<Row>,
    gain: Vec<Row>,
    /// The inverse of the covariance of x − x̂ (12 × 12, row-major), when given (for the NEES).
    pub cov_inv: Option<[[f64; 12]; 12]>,
    /// The initial estimate x̂⁻[0], if given (else the caller's default).
    pub x0: Option<[f64; 12]>,
    mixer: [[f64; 4]; 4],
    thrust0: f64,
}

impl Estimator {
    /// From the filter's model Φ (12 × 12) and Γ (12 × 4) at the control period, its gain
    /// L (12 × m), the covariance P of x − x̂ (12 × 12, symmetric positive definite; optional),
    /// an initial estimate, and the nominal vehicle whose mixer turns forces into U.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        sensor: Sensor,
        form: Form,
        phi: &DMatrix<f64>,
        gamma: &DMatrix<f64>,
        gain: &DMatrix<f64>,
        cov: Option<&DMatrix<f64>>,
        x0: Option<[f64; 12]>,
        nominal: &QuadParams,
    ) -> Result<Self> {
        let m = sensor.m();
        for (name, a, r, c) in [
            ("estimator.Phi", phi, 12, 12),
            ("estimator.Gamma", gamma, 12, 4),
            ("estimator.L", gain, 12, m),
        ] {
            if a.nrows() != r || a.ncols() != c {
                return Err(Error::value(
                    name,
                    format!(
                        "must be {r} x {c} (12 states, {m} outputs), got {} x {}",
                        a.nrows(),
                        a.ncols()
                    ),
                ));
            }
            all_finite(name, a.as_slice())?;
        }
        let cov_inv = match cov {
            None => None,
            Some(p) => {
                if p.nrows() != 12 || p.ncols() != 12 {
                    return Err(Error::value(
                        "estimator.P",
                        format!("must be 12 x 12, got {} x {}", p.nrows(), p.ncols()),
                    ));
                }
                all_finite("estimator.P", p.as_slice())?;
                let asym = (p - p.transpose()).amax();
                if asym > 1e-9 * p.amax().max(f64::MIN_POSITIVE) {
                    return Err(Error::value("estimator.P", "must be symmetric"));
                }
                let ch = nalgebra::Cholesky::new(p.clone()).ok_or_else(|| {
                    Error::value("estimator.P", "must be positive definite (for the NEES)")
                })?;
                let inv = ch.inverse();
                Some(std::array::from_fn(|i| {
                    std::array::from_fn(|j| 0.5 * (inv[(i, j)] + inv[(j, i)]))
                }))
            }
        };
        if let Some(x) = &x0 {
            all_finite("estimator.x0", x)?;
        }
        nominal.validate()?;
        let mx = nominal.mixer();
        Ok(Estimator {
            sensor,
            form,
            phi: rows_of(phi),
            gamma: rows_of(gamma),
            gain: rows_of(gain),
            cov_inv,
            x0,
            mixer: std::array::from_fn(|i| std::array::from_fn(|j| mx[(i, j)])),
            thrust0: nominal.mass * nominal.g,
        })
    }

    /// Check the sensors against the run length and the control period (a sample must fall on
    /// a control instant).
    pub fn validate(&self, steps: usize, control_every: usize) -> Result<()> {
        self.sensor.validate(steps)?;
        if !self.sensor.every.is_multiple_of(control_every) {
            return Err(Error::value(
                "sensors.every",
                format!(
                    "the sample period ({} steps) must be a multiple of the control period \
                     ({control_every} steps): the filter runs at control instants",
                    self.sensor.every
                ),
            ));
        }
        Ok(())
    }

    /// The NEES (x − x̂)ᵀ P⁻¹ (x − x̂) per lane (zero without a covariance).
    #[inline(always)]
    pub fn nees<const W: usize>(&self, e: &State<W>) -> Lanes<W> {
        let Some(pi) = &self.cov_inv else {
            return Lanes::splat(0.0);
        };
        let mut s = Lanes::splat(0.0);
        for i in 0..12 {
            let mut r = Lanes::splat(0.0);
            for j in 0..12 {
                r = r + Lanes::splat(pi[i][j]) * e[j];
            }
            s = s + e[i] * r;
        }
        s
    }
}

#[inline(always)]
fn apply<const W: usize, const N: usize>(rows: &[Row], v: &[Lanes<W>; N], out: &mut [Lanes<W>]) {
    for (o, row) in out.iter_mut().zip(rows) {
        let mut s = *o;
        for &(j, a) in row {
            s = s + Lanes::splat(a) * v[j];
        }
        *o = s;
    }
}

/// Output feedback for one block: the sensors, the filter, and the state feedback fed x̂.
pub struct Estimating<'a, const W: usize> {
    inner: Feedback<'a, W>,
    est: &'a Estimator,
    sensors: SensorLanes<'a, W>,
    every: usize,
    /// x̂⁻: the prediction for the next control instant.
    xp: State<W>,
    /// The estimate the controller used last.
    xhat: State<W>,
}

impl<'a, const W: usize> Estimating<'a, W> {
    /// Wrap `inner` (the block whose lane 0 is run `first`, `lanes` of them real): sensors drawing
    /// from `Sensor::stream(seed, run)`, the initial prediction `x0` (12 shared or N × 12 per run:
    /// `per_run`), angles wrapped on the `nonlinear` plant; `every` is the control period.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        inner: Feedback<'a, W>,
        est: &'a Estimator,
        seed: u64,
        first: usize,
        lanes: usize,
        x0: &[f64],
        per_run: bool,
        nonlinear: bool,
        every: usize,
    ) -> Self {
        let xp: State<W> = gather(x0, per_run, first, lanes);
        Estimating {
            inner,
            est,
            sensors: SensorLanes::new(&est.sensor, seed, first, lanes, nonlinear),
            every,
            xp,
            xhat: xp,
        }
    }

    /// At a control instant: measure, correct (current form), and set x̂.
    #[inline(always)]
    fn correct(&mut self, k: usize, x: &State<W>) -> [Lanes<W>; 12] {
        let est = self.est;
        let mut nu = [Lanes::splat(0.0); 12];
        if let Some(y) = self.sensors.measure(k, x).copied() {
            for (o, &r) in est.sensor.rows.iter().enumerate() {
                let d = y[o] - self.xp[r];
                nu[o] = if self.sensors.wraps(o) {
                    Lanes(d.0.map(wrap))
                } else {
                    d
                };
            }
        }
        self.xhat = self.xp;
        if est.form == Form::Current {
            apply(&est.gain, &nu, &mut self.xhat);
        }
        nu
    }

    /// After the command: the next prediction from x̂, the commanded forces and ν.
    #[inline(always)]
    fn predict(&mut self, nu: &[Lanes<W>; 12], f: &[Lanes<W>; 4]) {
        let est = self.est;
        let mut u = [Lanes::splat(0.0); 4];
        for (a, row) in est.mixer.iter().enumerate() {
            u[a] = ((Lanes::splat(row[0]) * f[0] + Lanes::splat(row[1]) * f[1])
                + Lanes::splat(row[2]) * f[2])
                + Lanes::splat(row[3]) * f[3];
        }
        u[0] = u[0] - Lanes::splat(est.thrust0);
        let mut xp = [Lanes::splat(0.0); 12];
        apply(&est.phi, &self.xhat, &mut xp);
        apply(&est.gamma, &u, &mut xp);
        if est.form == Form::Predictor {
            apply(&est.gain, nu, &mut xp);
        }
        self.xp = xp;
    }
}

impl<const W: usize> Drive<W> for Estimating<'_, W> {
    const COUNT_FAILED_STEPS: bool = true;
    const ESTIMATES: bool = true;

    #[inline(always)]
    fn command(
        &mut self,
        k: usize,
        x: &State<W>,
        v: &VehicleLanes<W>,
    ) -> ([Lanes<W>; 4], [bool; W]) {
        if !k.is_multiple_of(self.every) {
            return self.inner.command(k, &self.xhat, v);
        }
        let nu = self.correct(k, x);
        let out = self.inner.command(k, &self.xhat, v);
        let f = self.inner.last(v).f;
        self.predict(&nu, &f);
        out
    }

    #[inline(always)]
    fn rotors(
        &mut self,
        k: usize,
        x: &State<W>,
        produced: &[Lanes<W>; 4],
        v: &VehicleLanes<W>,
    ) -> ([Lanes<W>; 4], [bool; W]) {
        if !k.is_multiple_of(self.every) {
            return self.inner.rotors(k, &self.xhat, produced, v);
        }
        let nu = self.correct(k, x);
        let out = self.inner.rotors(k, &self.xhat, produced, v);
        self.predict(&nu, &out.0);
        out
    }

    fn last(&self, v: &VehicleLanes<W>) -> Command<W> {
        self.inner.last(v)
    }

    #[inline(always)]
    fn estimate(&self) -> Option<&State<W>> {
        Some(&self.xhat)
    }

    #[inline(always)]
    fn finish(&mut self, k: usize, x: &State<W>) {
        if k.is_multiple_of(self.every) {
            self.correct(k, x);
        }
    }
}
