//! Binding of the stepper: a fleet advanced one step per call, its states in a NumPy array that
//! the stepper owns and returns (the same array, updated in place, no copy).

use super::convert::{matrix, PyParams};
use crate::error::Error;
use crate::kernel::envelope::Envelope;
use crate::kernel::fleet::fleet_from_table;
use crate::kernel::open_loop::InputKind;
use crate::kernel::vehicle::Vehicle;
use crate::stepper::{episode_uniforms as episode_uniforms_core, Stepper};
use numpy::ndarray::Array1;
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyReadonlyArray1,
    PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

/// A fleet of vehicles stepped one step per call (see ``quadrs.Stepper``).
#[pyclass(name = "Stepper", module = "quadrs._core")]
pub struct PyStepper {
    inner: Stepper,
    x: Py<PyArray2<f64>>,
    /// What `step` returns (the states, or a view of them); default the states.
    ret: Option<Py<PyAny>>,
    /// Worker threads for large fleets.
    threads: Option<usize>,
}

fn states(x0: &PyReadonlyArray2<'_, f64>, n: usize) -> PyResult<Vec<f64>> {
    if x0.shape()[1] != n {
        return Err(Error::value("x0", format!("must be (N, {n}), got {:?}", x0.shape())).into());
    }
    let v: Vec<f64> = x0.as_array().iter().copied().collect();
    crate::validate::all_finite("x0", &v)?;
    Ok(v)
}

fn owned<'py>(py: Python<'py>, v: Vec<f64>, n: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows = v.len() / n;
    numpy::ndarray::Array2::from_shape_vec((rows, n), v)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| Error::Numerical(e.to_string()).into())
}

#[pymethods]
impl PyStepper {
    /// A linear fleet: x⁺ = Φ x + Γ u from Φ (n, n), Γ (n, m) and the states x0 (N, n).
    #[staticmethod]
    fn linear(
        py: Python<'_>,
        phi: PyReadonlyArray2<'_, f64>,
        gamma: PyReadonlyArray2<'_, f64>,
        x0: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Self> {
        let inner = Stepper::linear(&matrix(&phi), &matrix(&gamma), x0.shape()[0])?;
        let x = owned(py, states(&x0, inner.n_states())?, inner.n_states())?;
        Ok(PyStepper {
            inner,
            x: x.unbind(),
            ret: None,
            threads: None,
        })
    }

    /// A nonlinear fleet: one vehicle for all (``params``) or one per run (``table`` (N, 8) in
    /// the columns of FLEET_COLUMNS), states x0 (N, 12), step dt; ``wrench``: inputs are
    /// [T, τx, τy, τz] (else rotor forces, clipped and counted); ``envelope``: (max_tilt,
    /// max_position), a vehicle leaving it stops there.
    #[staticmethod]
    #[pyo3(signature = (params, x0, dt, wrench, table=None, envelope=None))]
    fn nonlinear(
        py: Python<'_>,
        params: PyParams,
        x0: PyReadonlyArray2<'_, f64>,
        dt: f64,
        wrench: bool,
        table: Option<PyReadonlyArray2<'_, f64>>,
        envelope: Option<(f64, f64)>,
    ) -> PyResult<Self> {
        let nominal = params.to_params()?;
        let runs = x0.shape()[0];
        let vehicles = match &table {
            Some(t) => {
                let vs = fleet_from_table(
                    "params",
                    t.as_slice()
                        .map_err(|_| Error::value("params", "must be C-contiguous"))?,
                    nominal.layout,
                )?;
                if vs.len() != runs {
                    return Err(Error::value(
                        "params",
                        format!("{} vehicles for {runs} initial states", vs.len()),
                    )
                    .into());
                }
                vs
            }
            None => vec![Vehicle::new(&nominal)?; runs],
        };
        let kind = if wrench {
            InputKind::Wrench
        } else {
            InputKind::RotorForces
        };
        let mut inner = Stepper::nonlinear(&vehicles, kind, dt)?;
        inner.set_envelope(envelope.map(|(max_tilt, max_position)| Envelope {
            max_tilt,
            max_position,
        }))?;
        let x = owned(py, states(&x0, 12)?, 12)?;
        Ok(PyStepper {
            inner,
            x: x.unbind(),
            ret: None,
            threads: None,
        })
    }

    /// Advance one step with the inputs ``u`` ((m,) for every vehicle, or (N, m)) and return
    /// the states: the stepper's own array, updated in place.
    fn step<'py>(&mut self, py: Python<'py>, u: &Bound<'py, PyAny>) -> PyResult<Py<PyAny>> {
        let arr: Bound<'py, PyArrayDyn<f64>> = match u.cast::<PyArrayDyn<f64>>() {
            Ok(a) if a.is_c_contiguous() => a.clone(),
            _ => {
                let np = py.import("numpy")?;
                let kind: String = np
                    .call_method1("asarray", (u,))?
                    .getattr("dtype")?
                    .getattr("kind")?
                    .extract()?;
                if !"biuf".contains(kind.as_str()) || kind.is_empty() {
                    return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                        "u: must be real numbers, got dtype kind {kind:?}"
                    )));
                }
                np.call_method1("ascontiguousarray", (u, "float64"))?
                    .cast_into::<PyArrayDyn<f64>>()?
            }
        };
        // Copied first: ``u`` may be (a view of) the states themselves. A few values go to the
        // stack, more to the heap.
        let mut small = [0.0f64; 16];
        let mut large = Vec::new();
        let mut dims = [0usize; 2];
        let nd = arr.ndim();
        for (d, v) in dims.iter_mut().zip(arr.shape()) {
            *d = *v;
        }
        // SAFETY: the values are read (copied) right here with the GIL held, so no Python code
        // can change them meanwhile; `arr` is C-contiguous (checked above).
        let src =
            unsafe { arr.as_slice() }.map_err(|_| Error::value("u", "must be C-contiguous"))?;
        let us: &[f64] = if src.len() <= small.len() {
            small[..src.len()].copy_from_slice(src);
            &small[..src.len()]
        } else {
            large.extend_from_slice(src);
            &large
        };
        let (runs, m) = (self.inner.runs(), self.inner.n_inputs());
        let per_run = match (nd, dims) {
            (1, [k, _]) if k == m => false,
            (2, [r, k]) if r == runs && k == m => true,
            _ => {
                return Err(Error::value(
                    "u",
                    format!("must be ({m},) or ({runs}, {m}), got {:?}", arr.shape()),
                )
                .into())
            }
        };
        let x = self.x.bind(py).clone();
        // SAFETY: reading the flags of a live array object.
        let writeable =
            unsafe { (*x.as_array_ptr()).flags } & numpy::npyffi::NPY_ARRAY_WRITEABLE != 0;
        if !writeable || !x.is_c_contiguous() {
            return Err(
                Error::value("x", "the state array must stay writeable and C-contiguous").into(),
            );
        }
        let (inner, threads) = (&mut self.inner, self.threads);
        if inner.runs() >= crate::stepper::PARALLEL_FROM {
            // The GIL is released: borrow the states through rust-numpy's checks.
            let mut xw = x
                .try_readwrite()
                .map_err(|_| Error::value("x", "the state array is borrowed elsewhere"))?;
            let xs = xw
                .as_slice_mut()
                .map_err(|_| Error::value("x", "the state array must stay C-contiguous"))?;
            py.detach(|| inner.step(xs, us, per_run, threads))?;
        } else {
            // SAFETY: the GIL is held for the whole step, so no Python code runs meanwhile and
            // nothing else can touch the stepper's own array; it is writeable and C-contiguous
            // (checked above), and `us` is a copy, so it cannot overlap.
            let xs = unsafe { x.as_slice_mut() }
                .map_err(|_| Error::value("x", "the state array must stay C-contiguous"))?;
            inner.step(xs, us, per_run, threads)?;
        }
        Ok(match &self.ret {
            Some(r) => r.clone_ref(py),
            None => x.into_any().unbind(),
        })
    }

    /// Set what ``step`` returns (a view of the states) and the worker threads of large fleets.
    #[pyo3(signature = (returned, threads=None))]
    fn configure(&mut self, returned: Py<PyAny>, threads: Option<usize>) -> PyResult<()> {
        crate::threads::resolve(threads)?;
        self.ret = Some(returned);
        self.threads = threads;
        Ok(())
    }

    /// Back to step 0 from the states ``x0`` (N, n), written into the same array.
    fn reset(&mut self, py: Python<'_>, x0: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        let v = states(&x0, self.inner.n_states())?;
        if v.len() != self.inner.runs() * self.inner.n_states() {
            return Err(Error::value(
                "x0",
                format!(
                    "must have {} vehicles, got {}",
                    self.inner.runs(),
                    x0.shape()[0]
                ),
            )
            .into());
        }
        let x = self.x.bind(py);
        let mut xw = x.try_readwrite().map_err(|_| {
            Error::value("x", "the state array must stay writeable and not borrowed")
        })?;
        xw.as_slice_mut()
            .map_err(|_| Error::value("x", "the state array must stay C-contiguous"))?
            .copy_from_slice(&v);
        self.inner.reset();
        Ok(())
    }

    /// Back to the states ``x0`` (k, n) for the vehicles ``runs`` (k,) only, their statuses and
    /// saturation counts cleared; the others and the step count are untouched.
    fn reset_runs(
        &mut self,
        py: Python<'_>,
        runs: PyReadonlyArray1<'_, u64>,
        x0: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<()> {
        let n = self.inner.n_states();
        let v = states(&x0, n)?;
        let idx: Vec<usize> = runs.as_array().iter().map(|&i| i as usize).collect();
        if idx.len() * n != v.len() {
            return Err(Error::value(
                "x0",
                format!(
                    "must have {} rows (one per vehicle reset), got {}",
                    idx.len(),
                    x0.shape()[0]
                ),
            )
            .into());
        }
        self.inner.reset_runs(&idx)?;
        let x = self.x.bind(py);
        let mut xw = x.try_readwrite().map_err(|_| {
            Error::value("x", "the state array must stay writeable and not borrowed")
        })?;
        let xs = xw
            .as_slice_mut()
            .map_err(|_| Error::value("x", "the state array must stay C-contiguous"))?;
        for (r, &i) in idx.iter().enumerate() {
            xs[i * n..(i + 1) * n].copy_from_slice(&v[r * n..(r + 1) * n]);
        }
        Ok(())
    }

    /// The states (N, n), updated in place by every step.
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        self.x.bind(py).clone()
    }

    /// Steps taken since the start (or the last reset).
    #[getter]
    fn steps(&self) -> usize {
        self.inner.steps
    }

    /// Status codes per vehicle (see STATUS_NAMES).
    #[getter]
    fn status<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i32>> {
        Array1::from_iter(self.inner.status.iter().map(|s| s.code() as i32)).into_pyarray(py)
    }

    /// The step at which each vehicle stopped, −1 if it did not.
    #[getter]
    fn status_step<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        Array1::from_iter(self.inner.status.iter().map(|s| s.step())).into_pyarray(py)
    }

    /// Steps per vehicle with a rotor force clipped.
    #[getter]
    fn saturated_steps<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        Array1::from(self.inner.saturated_steps.clone()).into_pyarray(py)
    }
}

/// Row r: the first ``count`` uniforms in [0, 1) of episode ``episodes[r]`` of vehicle
/// ``runs[r]`` under seed ``seeds[r]`` (the vehicle's own stream, see
/// ``stepper::episode_uniforms``), shape (k, count).
#[pyfunction]
fn episode_uniforms<'py>(
    py: Python<'py>,
    seeds: PyReadonlyArray1<'py, u64>,
    runs: PyReadonlyArray1<'py, u64>,
    episodes: PyReadonlyArray1<'py, u64>,
    count: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (s, r, e) = (seeds.as_array(), runs.as_array(), episodes.as_array());
    let k = s.len();
    if r.len() != k || e.len() != k {
        return Err(Error::value(
            "runs",
            format!(
                "seeds, runs and episodes must have one length, got {k}, {}, {}",
                r.len(),
                e.len()
            ),
        )
        .into());
    }
    if count == 0 {
        return Err(Error::value("count", "must be ≥ 1, got 0").into());
    }
    crate::validate::checked_len("count", &[k, count, 8])?;
    let rows: Vec<(u64, u64, u64)> = (0..k).map(|i| (s[i], r[i], e[i])).collect();
    let v = py.detach(|| -> crate::error::Result<Vec<f64>> {
        let mut out = Vec::with_capacity(k * count);
        for (seed, run, ep) in rows {
            out.extend(episode_uniforms_core(seed, run as usize, ep, count)?);
        }
        Ok(out)
    })?;
    owned(py, v, count)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyStepper>()?;
    m.add_function(wrap_pyfunction!(episode_uniforms, m)?)?;
    Ok(())
}
