//! Bindings of the Monte Carlo engine: a study built and validated once, its chunks (Rust-owned
//! results), and the fold that adds them up in run order.

use super::convert::{matrix, shaped, PyParams};
use super::interrupt::{detach_interruptible, CancelToken};
use crate::closed_loop::{Controller, Envelope, Feedforward, PlantKind, Setpoint};
use crate::error::Error;
use crate::montecarlo::{
    self, Chunk, Dispersion, Fold, Kind, Metrics, Samples, Stats, Study, Track, SAMPLE_COLUMNS,
};
use crate::params::QuadParams;
use crate::validate::all_finite;
use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArrayDyn, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

/// A Monte Carlo study, validated once: everything but the runs to fly.
#[pyclass(name = "Study", module = "quadrs._core", frozen)]
pub struct PyStudy {
    nominal: QuadParams,
    ctrl: Controller,
    model: PlantKind,
    reference: Vec<f64>,
    series: bool,
    dt: f64,
    steps: usize,
    runs: usize,
    seed: u64,
    dispersion: Dispersion,
    x0_mean: [f64; 12],
    x0_std: [f64; 12],
    force_std: f64,
    torque_std: f64,
    envelope: Envelope,
    /// Explicit per-run values (name, width, rows × width values) of runs `samples_start ..`.
    samples: Vec<(&'static str, usize, Vec<f64>)>,
    /// The run of the first sample row.
    samples_start: usize,
    /// The wind, if any.
    wind: Option<crate::wind::Wind>,
    /// Sample rows (0 without samples).
    sample_rows: usize,
    /// The sensors and filter, if any.
    estimator: Option<crate::kernel::estimator::Estimator>,
    /// A staged feed-forward ((2T+1) × 4), if any.
    feedforward: Option<Vec<f64>>,
    /// The tracked path's positions ((T+1) × 3) and tolerance, if any.
    track: Option<(Vec<f64>, f64)>,
}

/// The values of a (rows, cols) array, checked (the error names `arg`).
fn shaped_rows(
    arg: &str,
    a: &PyReadonlyArray2<'_, f64>,
    rows: usize,
    cols: usize,
) -> Result<Vec<f64>, Error> {
    if a.shape() != [rows, cols] {
        return Err(Error::value(
            arg,
            format!("must be ({rows}, {cols}), got {:?}", a.shape()),
        ));
    }
    Ok(a.as_array().iter().copied().collect())
}

impl PyStudy {
    fn study(&self, keep: usize) -> Study<'_> {
        Study {
            nominal: self.nominal,
            ctrl: self.ctrl,
            model: self.model,
            setpoint: if self.series {
                Setpoint::Series(&self.reference)
            } else {
                Setpoint::Fixed(&self.reference)
            },
            dt: self.dt,
            steps: self.steps,
            runs: self.runs,
            seed: self.seed,
            dispersion: self.dispersion,
            x0_mean: self.x0_mean,
            x0_std: self.x0_std,
            force_std: self.force_std,
            torque_std: self.torque_std,
            envelope: self.envelope,
            keep,
            wind: self.wind.as_ref(),
            estimator: self.estimator.as_ref(),
            feedforward: match &self.feedforward {
                Some(v) => Feedforward::Staged(v),
                None => Feedforward::Zero,
            },
            track: self.track.as_ref().map(|(positions, tolerance)| Track {
                positions,
                tolerance: *tolerance,
            }),
        }
    }

    /// The sample rows of runs `start .. start + count` (the caller checked they are held).
    fn samples(&self, start: usize, count: usize) -> Samples<'_> {
        let mut s = Samples::default();
        let at = start.saturating_sub(self.samples_start);
        for (name, w, v) in &self.samples {
            let rows = v.get(at * w..(at + count) * w);
            match *name {
                "mass" => s.mass = rows,
                "inertia" => s.inertia = rows,
                "arm" => s.arm = rows,
                "yaw_coeff" => s.yaw_coeff = rows,
                "max_rotor_force" => s.max_rotor_force = rows,
                "motor_tau" => s.motor_tau = rows,
                "drag" => s.drag = rows,
                "wind" => s.wind = rows,
                "turbulence" => s.turbulence = rows,
                _ => s.x0 = rows,
            }
        }
        s
    }
}

/// Explicit per-run values from a dict of arrays: known keys, shapes (n,) or (n, w), finite
/// (max_rotor_force may be inf), physical parameters > 0, all with `runs` rows.
fn sample_columns(
    samples: Option<&Bound<'_, PyDict>>,
    runs: usize,
) -> PyResult<Vec<(&'static str, usize, Vec<f64>)>> {
    let mut out = Vec::new();
    let Some(d) = samples else {
        return Ok(out);
    };
    for (k, _) in d.iter() {
        let k: String = k.extract()?;
        if !SAMPLE_COLUMNS.iter().any(|(n, _)| *n == k) {
            let names: Vec<&str> = SAMPLE_COLUMNS.iter().map(|(n, _)| *n).collect();
            return Err(Error::value(
                format!("samples['{k}']"),
                format!("unknown key; expected some of {names:?}"),
            )
            .into());
        }
    }
    for (name, w) in SAMPLE_COLUMNS {
        let Some(v) = d.get_item(name)? else {
            continue;
        };
        let arg = format!("samples['{name}']");
        let a: numpy::PyReadonlyArrayDyn<'_, f64> = v
            .extract()
            .map_err(|_| Error::value(&arg, "must be an array of float64 (convert it first)"))?;
        let shape = a.shape().to_vec();
        let ok = if w == 1 {
            shape.len() == 1
        } else {
            shape.len() == 2 && shape[1] == w
        };
        if !ok {
            let want = if w == 1 {
                "(N,)".to_string()
            } else {
                format!("(N, {w})")
            };
            return Err(
                Error::value(&arg, format!("must have shape {want}, got {shape:?}")).into(),
            );
        }
        if shape[0] != runs {
            return Err(
                Error::value(&arg, format!("has {} rows for {runs} runs", shape[0])).into(),
            );
        }
        let vals: Vec<f64> = a.as_array().iter().copied().collect();
        if name == "max_rotor_force" {
            if vals.iter().any(|x| x.is_nan()) {
                return Err(Error::value(&arg, "must not be NaN (inf: no limit)").into());
            }
        } else {
            all_finite(&arg, &vals)?;
        }
        let physical = !matches!(name, "x0" | "wind" | "motor_tau" | "drag" | "turbulence");
        if physical && vals.iter().any(|x| !(*x > 0.0)) {
            return Err(Error::value(&arg, "physical parameters must be > 0").into());
        }
        if matches!(name, "motor_tau" | "drag" | "turbulence") && vals.iter().any(|x| !(*x >= 0.0))
        {
            return Err(Error::value(&arg, "must be >= 0").into());
        }
        out.push((name, w, vals));
    }
    Ok(out)
}

#[pymethods]
impl PyStudy {
    /// Build and validate a study. ``reference``: (1, 12) or (T, 12); ``dispersion``: the
    /// widths of DISPERSION_FIELDS (the first five alone: the others 0).
    #[new]
    #[pyo3(signature = (*, params, gain, plant, reference, dt, steps, runs, seed, dispersion, kind,
                        initial_mean, initial_std, force_std, torque_std, max_tilt, max_position,
                        control_every, samples=None, samples_start=0, wind=None, estimator=None,
                        feedforward=None, track=None, tolerance=0.1))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        params: PyParams,
        gain: PyReadonlyArray2<'_, f64>,
        plant: &str,
        reference: PyReadonlyArray2<'_, f64>,
        dt: f64,
        steps: usize,
        runs: usize,
        seed: u64,
        dispersion: Vec<f64>,
        kind: &str,
        initial_mean: [f64; 12],
        initial_std: [f64; 12],
        force_std: f64,
        torque_std: f64,
        max_tilt: f64,
        max_position: f64,
        control_every: usize,
        samples: Option<Bound<'_, PyDict>>,
        samples_start: usize,
        wind: Option<super::wind::PyWind>,
        estimator: Option<PyRef<'_, super::estimation::PyEstimator>>,
        feedforward: Option<PyReadonlyArray2<'_, f64>>,
        track: Option<PyReadonlyArray2<'_, f64>>,
        tolerance: f64,
    ) -> PyResult<Self> {
        let sample_rows = match &samples {
            Some(d) if !d.is_empty() => {
                let (k, v) = d.iter().next().expect("not empty");
                let rows = v.len().map_err(|_| {
                    Error::value(format!("samples[{k}]"), "must be an array of float64")
                })?;
                if rows == 0 {
                    return Err(Error::value(
                        format!("samples[{k}]"),
                        "the batch is empty (0 runs)",
                    )
                    .into());
                }
                rows
            }
            _ => 0,
        };
        if sample_rows > 0
            && samples_start
                .checked_add(sample_rows)
                .is_none_or(|e| e > runs)
        {
            return Err(Error::value(
                "samples",
                format!(
                    "rows of runs {samples_start}..{} for a study of {runs} runs",
                    samples_start.saturating_add(sample_rows)
                ),
            )
            .into());
        }
        let nominal = params.to_params()?;
        let ctrl = Controller::new(&matrix(&gain), &nominal, control_every)?;
        let rows = reference.shape()[0];
        if reference.shape()[1] != 12 || (rows != 1 && rows != steps) {
            return Err(Error::value(
                "reference",
                format!(
                    "must be (1, 12) or (T = {steps}, 12), got {:?}",
                    reference.shape()
                ),
            )
            .into());
        }
        let me = PyStudy {
            nominal,
            ctrl,
            model: PlantKind::parse(plant)?,
            reference: reference.as_array().iter().copied().collect(),
            series: rows != 1,
            dt,
            steps,
            runs,
            seed,
            dispersion: Dispersion::from_widths(&dispersion, Kind::parse(kind)?)?,
            x0_mean: initial_mean,
            x0_std: initial_std,
            force_std,
            torque_std,
            envelope: Envelope {
                max_tilt,
                max_position,
            },
            samples: sample_columns(samples.as_ref(), sample_rows)?,
            samples_start,
            sample_rows,
            wind: wind.map(|w| w.to_wind()).transpose()?,
            estimator: estimator.map(|e| e.est.clone()),
            feedforward: feedforward
                .map(|f| shaped_rows("feedforward", &f, 2 * steps + 1, 4))
                .transpose()?,
            track: track
                .map(|t| shaped_rows("track", &t, steps + 1, 3).map(|v| (v, tolerance)))
                .transpose()?,
        };
        me.study(0).validate()?;
        Ok(me)
    }

    /// Number of runs N.
    #[getter]
    fn runs(&self) -> usize {
        self.runs
    }

    /// Number of steps T.
    #[getter]
    fn steps(&self) -> usize {
        self.steps
    }

    /// Fly runs ``start .. start + count`` (``start`` a multiple of STAT_BLOCK); keep the
    /// trajectories of runs below ``keep``. Ctrl-C, or ``cancel.cancel()`` from another thread,
    /// stops it with KeyboardInterrupt.
    #[pyo3(signature = (start, count, threads=None, keep=0, cancel=None))]
    fn chunk(
        &self,
        py: Python<'_>,
        start: usize,
        count: usize,
        threads: Option<usize>,
        keep: usize,
        cancel: Option<PyRef<'_, CancelToken>>,
    ) -> PyResult<PyChunk> {
        montecarlo::check_chunk(self.runs, start, count)?;
        if !self.samples.is_empty()
            && (start < self.samples_start || start + count > self.samples_start + self.sample_rows)
        {
            return Err(Error::value(
                "start",
                format!(
                    "this study holds the samples of runs {}..{} only",
                    self.samples_start,
                    self.samples_start + self.sample_rows
                ),
            )
            .into());
        }
        let token = cancel.map(|c| c.inner.clone()).unwrap_or_default();
        let study = self.study(keep);
        let samples = self.samples(start, count);
        let size = count as u128 * self.steps as u128;
        let ch = detach_interruptible(py, size, &token, || {
            montecarlo::run_chunk(&study, &samples, start, count, threads, &token)
        })?;
        Ok(PyChunk {
            len: self.steps + 1,
            chunk: ch,
            compact: false,
        })
    }
}

/// The result of one chunk: its fold part (block statistics, metrics) and per-run arrays.
#[pyclass(name = "Chunk", module = "quadrs._core", frozen)]
pub struct PyChunk {
    /// Steps + 1.
    pub(super) len: usize,
    /// The chunk.
    pub(super) chunk: Chunk,
    /// True when the per-run arrays were dropped (only the fold part and kept runs remain).
    pub(super) compact: bool,
}

fn f64s<'py>(py: Python<'py>, v: &[f64], shape: &[usize]) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    shaped(py, v.to_vec(), shape)
}

fn stats_arrays<'py>(py: Python<'py>, s: &Stats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("count", Array1::from(s.count.clone()).into_pyarray(py))?;
    for (k, v) in [
        ("mean", &s.mean),
        ("m2", &s.m2),
        ("min", &s.min),
        ("max", &s.max),
    ] {
        d.set_item(k, f64s(py, v, &[s.len, 12])?)?;
    }
    if let Some(e) = &s.est {
        let err = stats_arrays(py, &e.err)?;
        d.set_item("err", err)?;
        d.set_item(
            "nees_count",
            Array1::from(e.nees_count.clone()).into_pyarray(py),
        )?;
        d.set_item("nees_mean", f64s(py, &e.nees_mean, &[s.len])?)?;
    }
    Ok(d)
}

fn metrics_dict<'py>(py: Python<'py>, m: &Metrics) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("runs", m.runs)?;
    d.set_item("diverged", m.diverged)?;
    d.set_item("singular", m.singular)?;
    d.set_item("nonfinite", m.nonfinite)?;
    d.set_item("settled", m.settled)?;
    d.set_item("saturated_runs", m.saturated_runs)?;
    d.set_item("sat_steps", m.sat_steps)?;
    d.set_item("tilt_max", m.tilt_max)?;
    d.set_item("final_error_max", m.final_error_max)?;
    Ok(d)
}

fn no_runs() -> PyErr {
    Error::value("chunk", "this compact chunk has no per-run arrays").into()
}

#[pymethods]
impl PyChunk {
    /// First run of the chunk.
    #[getter]
    fn start(&self) -> usize {
        self.chunk.partial.start
    }

    /// Runs in the chunk.
    #[getter]
    fn count(&self) -> usize {
        self.chunk.partial.runs
    }

    /// The chunk's metrics (counts and maxima) as a dict.
    #[getter]
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        metrics_dict(py, &self.chunk.partial.metrics)
    }

    /// Final states (n, 12).
    #[getter]
    fn final_states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        if self.compact {
            return Err(no_runs());
        }
        f64s(py, &self.chunk.final_x, &[self.count(), self.chunk.width])
    }

    /// Initial states flown (n, 12).
    #[getter]
    fn x0<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        if self.compact {
            return Err(no_runs());
        }
        f64s(py, &self.chunk.x0, &[self.count(), 12])
    }

    /// Vehicle parameters flown (n, 7): mass, Ix, Iy, Iz, arm, yaw_coeff, max_rotor_force.
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        if self.compact {
            return Err(no_runs());
        }
        f64s(
            py,
            &self.chunk.params,
            &[self.count(), crate::montecarlo::PARAM_COLUMNS],
        )
    }

    /// Status codes (n,) (see STATUS_NAMES).
    #[getter]
    fn status<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<i32>>> {
        if self.compact {
            return Err(no_runs());
        }
        Ok(Array1::from_iter(self.chunk.status.iter().map(|s| s.code() as i32)).into_pyarray(py))
    }

    /// The step at which each run stopped, −1 if it did not (n,).
    #[getter]
    fn status_step<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<i64>>> {
        if self.compact {
            return Err(no_runs());
        }
        Ok(Array1::from_iter(self.chunk.status.iter().map(|s| s.step())).into_pyarray(py))
    }

    /// Saturated steps per run (n,).
    #[getter]
    fn saturated_steps<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<u64>>> {
        if self.compact {
            return Err(no_runs());
        }
        Ok(Array1::from(self.chunk.sat_steps.clone()).into_pyarray(py))
    }

    /// Largest max(|φ|, |θ|) per run (n,).
    #[getter]
    fn max_tilt<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        if self.compact {
            return Err(no_runs());
        }
        f64s(py, &self.chunk.max_tilt, &[self.count()])
    }

    /// Kept trajectories (k, T+1, 12).
    #[getter]
    fn kept<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        f64s(
            py,
            &self.chunk.kept,
            &[self.chunk.kept_runs, self.len, self.chunk.width],
        )
    }

    /// With an estimator: per run, the RMS of x − x̂ over the steps flown (n, 12); else (0, 12).
    #[getter]
    fn est_rms<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        if self.compact {
            return Err(no_runs());
        }
        f64s(
            py,
            &self.chunk.est_rms,
            &[self.chunk.est_rms.len() / 12, 12],
        )
    }

    /// With a tracked path: per run, the RMS and maximum position error (m) and the time within
    /// the tolerance (s), (n, 3); else (0, 3).
    #[getter]
    fn track<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        if self.compact {
            return Err(no_runs());
        }
        f64s(py, &self.chunk.track, &[self.chunk.track.len() / 3, 3])
    }

    /// With the sensors dispersed: per run, the noise then the bias factor of each of the m
    /// outputs (n, 2m); else (0, 0).
    #[getter]
    fn sensor_factors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        if self.compact {
            return Err(no_runs());
        }
        let n = self.chunk.status.len();
        let w = self.chunk.sensor_factors.len().checked_div(n).unwrap_or(0);
        f64s(
            py,
            &self.chunk.sensor_factors,
            &[if w == 0 { 0 } else { n }, w],
        )
    }

    /// With an estimator: the kept runs' estimates (k, T+1, 12); else (0, T+1, 12).
    #[getter]
    fn kept_estimates<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let k = self.chunk.kept_est.len() / (self.len * 12);
        f64s(py, &self.chunk.kept_est, &[k, self.len, 12])
    }

    /// True when the per-run arrays were dropped ([`PyChunk::compact`]).
    #[getter]
    fn is_compact(&self) -> bool {
        self.compact
    }

    /// The same chunk without its per-run arrays (what a cluster sends back with
    /// ``keep_final=False``): the fold part and the kept runs.
    fn compact(&self) -> PyChunk {
        let c = &self.chunk;
        PyChunk {
            len: self.len,
            chunk: Chunk {
                partial: c.partial.clone(),
                final_x: Vec::new(),
                status: Vec::new(),
                sat_steps: Vec::new(),
                max_tilt: Vec::new(),
                params: Vec::new(),
                x0: Vec::new(),
                kept: c.kept.clone(),
                kept_runs: c.kept_runs,
                width: c.width,
                est_rms: Vec::new(),
                kept_est: c.kept_est.clone(),
                track: Vec::new(),
                sensor_factors: Vec::new(),
            },
            compact: true,
        }
    }

    /// Pickling (a chunk travels from a Dask worker to the client): the state as plain arrays.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let state = super::chunk_state::to_state(py, slf.get())?;
        let ctor = py.import("quadrs._core")?.getattr("_chunk_from_state")?;
        PyTuple::new(py, [ctor, PyTuple::new(py, [state])?.into_any()])
    }
}

/// Running totals of a study's chunks, added in run order: statistics and metrics.
#[pyclass(name = "Fold", module = "quadrs._core")]
pub struct PyFold {
    fold: Fold,
}

#[pymethods]
impl PyFold {
    /// An empty fold for a study of ``steps`` steps.
    #[new]
    fn new(steps: usize) -> PyResult<Self> {
        let len = steps
            .checked_add(1)
            .ok_or_else(|| Error::value("steps", format!("{steps} is too large")))?;
        Ok(PyFold {
            fold: Fold::new(len)?,
        })
    }

    /// Add the next chunk (it must start where the previous one ended).
    fn add(&mut self, chunk: PyRef<'_, PyChunk>) -> PyResult<()> {
        if chunk.len != self.fold.stats.len {
            return Err(Error::value(
                "chunk",
                format!(
                    "a chunk of {} steps cannot be added to a fold of {}",
                    chunk.len - 1,
                    self.fold.stats.len - 1
                ),
            )
            .into());
        }
        self.fold.add(&chunk.chunk.partial).map_err(Into::into)
    }

    /// The run the next chunk must start at (= the runs folded so far).
    #[getter]
    fn next(&self) -> usize {
        self.fold.next
    }

    /// Statistics so far: count (T+1,), mean, m2, min, max (T+1, 12).
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        stats_arrays(py, &self.fold.stats)
    }

    /// Metrics so far (counts and maxima).
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        metrics_dict(py, &self.fold.metrics)
    }
}

/// Runs per statistics block (chunks start on multiples of it).
#[pyfunction]
fn mc_block() -> usize {
    montecarlo::STAT_BLOCK
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyStudy>()?;
    m.add_class::<PyChunk>()?;
    m.add_class::<PyFold>()?;
    m.add_class::<CancelToken>()?;
    m.add_function(wrap_pyfunction!(super::chunk_state::_chunk_from_state, m)?)?;
    m.add_function(wrap_pyfunction!(mc_block, m)?)?;
    Ok(())
}
