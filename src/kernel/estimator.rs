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
//!
//! The extended Kalman filter ([`Estimator::extended`], current form only) keeps a covariance
//! per run. At a control instant with a measurement: S = C P⁻ Cᵀ + R, K = P⁻ Cᵀ S⁻¹,
//! x̂ = x̂⁻ + K ν, P = P⁻ − K C P⁻ (symmetrized); without one x̂ = x̂⁻, P = P⁻. After the
//! command: x̂⁻ = `every` RK4 steps of dt of the nominal rigid body under the commanded wrench
//! M_nom F (the plant's arithmetic), and P⁻ = Φ P Φᵀ + Qd with Φ = I + A h + (A h)²/2, A the
//! analytic Jacobian ∂f/∂x at (x̂, M_nom F) and h = `every` · dt. Its NEES uses its own P.

use super::feedback::{is_instant, Feedback};
use super::fly::{Command, Drive};
use super::lanes::{gather, Flags, Lanes};
use super::plant::RigidBody;
use super::plant::State;
use super::sensor::{wrap, Sensor, SensorLanes};
use super::step::rk4;
use super::vehicle::Vehicle;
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
    ekf: Option<Box<Ekf>>,
}

/// The design of an extended Kalman filter: the process noise per control period, the initial
/// covariance, the measurement noise, and the nominal vehicle it models.
#[derive(Debug, Clone)]
struct Ekf {
    qd: [[f64; 12]; 12],
    p0: [[f64; 12]; 12],
    r: [[f64; 12]; 12],
    vehicle: Vehicle,
}

type Mat = [[f64; 12]; 12];

/// The 12 × 12 array of a checked matrix.
fn arr(m: &DMatrix<f64>) -> Mat {
    let mut a = [[0.0; 12]; 12];
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            a[i][j] = m[(i, j)];
        }
    }
    a
}

/// Check a symmetric (semi)definite matrix of `n` × `n` named `name`.
fn spd(name: &str, m: &DMatrix<f64>, n: usize, definite: bool) -> Result<Mat> {
    if m.nrows() != n || m.ncols() != n {
        return Err(Error::value(
            name,
            format!("must be {n} x {n}, got {} x {}", m.nrows(), m.ncols()),
        ));
    }
    all_finite(name, m.as_slice())?;
    let asym = (m - m.transpose()).amax();
    if asym > 1e-9 * m.amax().max(f64::MIN_POSITIVE) {
        return Err(Error::value(name, "must be symmetric"));
    }
    let e = m.clone().symmetric_eigenvalues();
    let lo = e.min();
    let tol = 1e-12 * m.amax();
    if (definite && lo <= 0.0) || lo < -tol {
        let what = if definite {
            "positive definite"
        } else {
            "positive semidefinite"
        };
        return Err(Error::value(
            name,
            format!("must be {what}, smallest eigenvalue {lo}"),
        ));
    }
    Ok(arr(m))
}

/// A 12 × 12 matrix per lane.
pub type LMat<const W: usize> = [[Lanes<W>; 12]; 12];

/// The Cholesky factor of the leading `n` × `n` block of `a`, lane by lane (NaN in a lane where
/// it is not positive definite).
#[inline(always)]
fn cholesky_lanes<const W: usize>(a: &LMat<W>, n: usize) -> LMat<W> {
    let mut l = [[Lanes::splat(0.0); 12]; 12];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i][j];
            for k in 0..j {
                s = s - l[i][k] * l[j][k];
            }
            if i == j {
                l[i][i] = Lanes(s.0.map(|v| if v > 0.0 { v.sqrt() } else { f64::NAN }));
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    l
}

/// Solve (L Lᵀ) x = b in place for the leading `n` entries, lane by lane.
#[inline(always)]
fn solve_lanes<const W: usize>(l: &LMat<W>, n: usize, b: &mut [Lanes<W>; 12]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s = s - l[i][k] * b[k];
        }
        b[i] = s / l[i][i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s = s - l[k][i] * b[k];
        }
        b[i] = s / l[i][i];
    }
}

/// eᵀ (L Lᵀ)⁻¹ e = ‖L⁻¹ e‖² per lane, for a lower-triangular Cholesky factor L.
#[inline(always)]
pub fn chol_nees<const W: usize>(l: &LMat<W>, e: &[Lanes<W>; 12]) -> Lanes<W> {
    let mut y = [Lanes::splat(0.0); 12];
    let mut s = Lanes::splat(0.0);
    for i in 0..12 {
        let mut v = e[i];
        for k in 0..i {
            v = v - l[i][k] * y[k];
        }
        y[i] = v / l[i][i];
        s = s + y[i] * y[i];
    }
    s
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
            ekf: None,
        })
    }

    /// An extended Kalman filter on the nominal rigid body `nominal` (current form) read by
    /// `sensor`: process noise `qd` per control period (12 × 12, symmetric positive
    /// semidefinite), initial covariance `p0` of x̂⁻[0] (12 × 12, symmetric positive definite),
    /// measurement noise `r` (m × m, symmetric positive definite), initial estimate `x0`.
    pub fn extended(
        sensor: Sensor,
        qd: &DMatrix<f64>,
        p0: &DMatrix<f64>,
        r: &DMatrix<f64>,
        x0: Option<[f64; 12]>,
        nominal: &QuadParams,
    ) -> Result<Self> {
        let m = sensor.m();
        let qd = spd("Qd", qd, 12, false)?;
        let p0 = spd("P0", p0, 12, true)?;
        let r = spd("R", r, m, true)?;
        if let Some(x) = &x0 {
            all_finite("x0", x)?;
        }
        let vehicle = Vehicle::new(nominal)?;
        let mut est = Estimator::new(
            sensor,
            Form::Current,
            &DMatrix::zeros(12, 12),
            &DMatrix::zeros(12, 4),
            &DMatrix::zeros(12, m),
            None,
            x0,
            nominal,
        )?;
        est.phi.clear();
        est.gamma.clear();
        est.gain.clear();
        est.ekf = Some(Box::new(Ekf { qd, p0, r, vehicle }));
        Ok(est)
    }

    /// Whether this is the extended Kalman filter.
    pub fn is_extended(&self) -> bool {
        self.ekf.is_some()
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
    /// The extended filter's per-lane covariances (None for the steady-state filter).
    ekf: Option<Box<EkfLanes<W>>>,
}

/// The extended filter's state of one block: per lane the covariance of the estimate in use,
/// of the prediction, and the Cholesky factor of the first (for the NEES).
struct EkfLanes<const W: usize> {
    p: LMat<W>,
    pp: LMat<W>,
    chol: LMat<W>,
    vl: VehicleLanes<W>,
    dt: f64,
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
        dt: f64,
    ) -> Self {
        let xp: State<W> = gather(x0, per_run, first, lanes);
        let ekf = est.ekf.as_ref().map(|e| {
            Box::new(EkfLanes {
                p: e.p0.map(|r| r.map(Lanes::splat)),
                pp: e.p0.map(|r| r.map(Lanes::splat)),
                chol: cholesky_lanes(&e.p0.map(|r| r.map(Lanes::splat)), 12),
                vl: VehicleLanes::splat(&e.vehicle),
                dt,
            })
        });
        Estimating {
            inner,
            est,
            sensors: SensorLanes::new(&est.sensor, seed, first, lanes, nonlinear),
            every,
            xp,
            xhat: xp,
            ekf,
        }
    }

    /// With its runs' sensor factors (`factors` of the block whose lane 0 is run `first` of
    /// them, `lanes` real; empty: none): each lane's noise std and bias scaled
    /// ([`SensorLanes::scale`]).
    pub fn with_factors(mut self, factors: &[[f64; 24]], first: usize, lanes: usize) -> Self {
        if !factors.is_empty() {
            self.sensors.scale(factors, first, lanes);
        }
        self
    }

    /// The extended filter's update of every lane (`nu`: the innovations, if a measurement came).
    #[inline(always)]
    fn ekf_correct(&mut self, nu: Option<&[Lanes<W>; 12]>) {
        let est = self.est;
        let (Some(e), Some(design)) = (self.ekf.as_deref_mut(), est.ekf.as_deref()) else {
            return;
        };
        let rows = &est.sensor.rows;
        let m = rows.len();
        let pp = &e.pp;
        let mut p = *pp;
        if let Some(nu) = nu {
            let z = Lanes::splat(0.0);
            let mut s = [[z; 12]; 12];
            for a in 0..m {
                for b in 0..m {
                    s[a][b] = pp[rows[a]][rows[b]] + Lanes::splat(design.r[a][b]);
                }
            }
            let l = cholesky_lanes(&s, m);
            // Kᵀ = S⁻¹ C P⁻ (m × 12), column by column.
            let mut kt = [[z; 12]; 12];
            for j in 0..12 {
                let mut col = [z; 12];
                for a in 0..m {
                    col[a] = pp[rows[a]][j];
                }
                solve_lanes(&l, m, &mut col);
                for a in 0..m {
                    kt[a][j] = col[a];
                }
            }
            for j in 0..12 {
                let mut dx = z;
                for a in 0..m {
                    dx = dx + kt[a][j] * nu[a];
                }
                self.xhat[j] = self.xhat[j] + dx;
                // The upper triangle, mirrored (exactly symmetric).
                for c in j..12 {
                    let mut d = z;
                    for a in 0..m {
                        d = d + kt[a][j] * pp[rows[a]][c];
                    }
                    p[j][c] = pp[j][c] - d;
                    p[c][j] = p[j][c];
                }
            }
        }
        e.p = p;
        e.chol = cholesky_lanes(&p, 12);
    }

    /// The extended filter's prediction of every lane from x̂ under the commanded forces `f`.
    #[inline(always)]
    fn ekf_predict(&mut self, f: &[Lanes<W>; 4]) {
        let est = self.est;
        let (Some(e), Some(design)) = (self.ekf.as_deref_mut(), est.ekf.as_deref()) else {
            return;
        };
        let mut w = [Lanes::splat(0.0); 4];
        for (a, row) in est.mixer.iter().enumerate() {
            w[a] = ((Lanes::splat(row[0]) * f[0] + Lanes::splat(row[1]) * f[1])
                + Lanes::splat(row[2]) * f[2])
                + Lanes::splat(row[3]) * f[3];
        }
        let h = self.every as f64 * e.dt;
        let z = Lanes::splat(0.0);
        // A h per lane, and its structural pattern (nonzero in some lane).
        let mut ah = [[z; 12]; 12];
        let mut an = [[false; 12]; 12];
        for i in 0..W {
            let x: [f64; 12] = std::array::from_fn(|j| self.xhat[j].0[i]);
            let a = crate::nonlinear::jacobian::rigid_a(&design.vehicle, &x, w[0].0[i]);
            for r in 0..12 {
                for c in 0..12 {
                    ah[r][c].0[i] = a[r][c] * h;
                    an[r][c] |= a[r][c] != 0.0;
                }
            }
        }
        // Φ = I + A h + (A h)²/2, with the pattern of its nonzero columns per row.
        let half = Lanes::splat(0.5);
        let mut phi = ah;
        let mut pn = an;
        for r in 0..12 {
            let mut sq = [z; 12];
            let mut sn = [false; 12];
            for k in 0..12 {
                if an[r][k] {
                    for c in 0..12 {
                        if an[k][c] {
                            sq[c] = sq[c] + ah[r][k] * ah[k][c];
                            sn[c] = true;
                        }
                    }
                }
            }
            for c in 0..12 {
                phi[r][c] = ah[r][c] + half * sq[c];
                pn[r][c] |= sn[c];
            }
            phi[r][r] = phi[r][r] + Lanes::splat(1.0);
            pn[r][r] = true;
        }
        let mut nz = [[0u8; 12]; 12];
        let mut cnt = [0usize; 12];
        for r in 0..12 {
            for k in 0..12 {
                if pn[r][k] {
                    nz[r][cnt[r]] = k as u8;
                    cnt[r] += 1;
                }
            }
        }
        let p = &e.p;
        let mut fp = [[z; 12]; 12];
        for r in 0..12 {
            for &k in &nz[r][..cnt[r]] {
                let a = phi[r][k as usize];
                let pk = &p[k as usize];
                for j in 0..12 {
                    fp[r][j] = fp[r][j] + a * pk[j];
                }
            }
        }
        // P⁻ = Φ P Φᵀ + Qd: the upper triangle, mirrored (exactly symmetric).
        let pp = &mut e.pp;
        for r in 0..12 {
            for c in r..12 {
                let mut s = z;
                for &k in &nz[c][..cnt[c]] {
                    s = s + fp[r][k as usize] * phi[c][k as usize];
                }
                let v = Lanes::splat(design.qd[r][c]) + s;
                pp[r][c] = v;
                pp[c][r] = v;
            }
        }
        let mut x = self.xhat;
        for _ in 0..self.every {
            x = rk4(&RigidBody, &e.vl, &x, &w, None, e.dt).0;
        }
        self.xp = x;
    }

    /// At a control instant: measure, correct (current form), and set x̂.
    #[inline(always)]
    fn correct(&mut self, k: usize, x: &State<W>) -> [Lanes<W>; 12] {
        let est = self.est;
        let mut nu = [Lanes::splat(0.0); 12];
        let y = self.sensors.measure(k, x).copied();
        if let Some(y) = y {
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
        if self.ekf.is_some() {
            self.ekf_correct(y.is_some().then_some(&nu));
            return nu;
        }
        if est.form == Form::Current {
            apply(&est.gain, &nu, &mut self.xhat);
        }
        nu
    }

    /// After the command: the next prediction from x̂, the commanded forces and ν.
    #[inline(always)]
    fn predict(&mut self, nu: &[Lanes<W>; 12], f: &[Lanes<W>; 4]) {
        if self.ekf.is_some() {
            self.ekf_predict(f);
            return;
        }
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
    ) -> ([Lanes<W>; 4], Flags<W>) {
        if !is_instant(k, self.every) {
            return self.inner.command(k, &self.xhat, v);
        }
        let nu = self.correct(k, x);
        let out = self.inner.command(k, &self.xhat, v);
        let f = *self.inner.forces();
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
    ) -> ([Lanes<W>; 4], Flags<W>) {
        if !is_instant(k, self.every) {
            return self.inner.rotors(k, &self.xhat, produced, v);
        }
        let nu = self.correct(k, x);
        let out = self.inner.rotors(k, &self.xhat, produced, v);
        self.predict(&nu, &out.0);
        out
    }

    /// A staged feed-forward (tracking): the feedback on x̂ held from the control instant, the
    /// feed-forward at the stage times of every step; the filter's prediction takes the forces
    /// commanded at the control instant.
    #[inline(always)]
    fn staged(
        &mut self,
        k: usize,
        x: &State<W>,
        produced: Option<&[Lanes<W>; 4]>,
        v: &VehicleLanes<W>,
    ) -> Option<([[Lanes<W>; 4]; 3], Flags<W>)> {
        if !self.inner.is_staged() {
            return None;
        }
        if !is_instant(k, self.every) {
            return self.inner.staged(k, &self.xhat, produced, v);
        }
        let nu = self.correct(k, x);
        let out = self.inner.staged(k, &self.xhat, produced, v);
        let f = *self.inner.forces();
        self.predict(&nu, &f);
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
    fn cov_factor(&self) -> Option<&LMat<W>> {
        self.ekf.as_deref().map(|e| &e.chol)
    }

    #[inline(always)]
    fn finish(&mut self, k: usize, x: &State<W>) {
        if is_instant(k, self.every) {
            self.correct(k, x);
        }
    }
}
