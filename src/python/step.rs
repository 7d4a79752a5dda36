//! A discrete linear step (Φ, Γ) held by the core across calls, and the small-call paths of
//! `StateSpace.simulate` / `propagate` for one run whose arrays are already float64, contiguous
//! and of the right shapes: no conversions, no matrix copies, no thread pool, no GIL release.
//! Anything else (or anything wrong) answers None and the caller takes the general path, which
//! also words the errors; the results are those of the general path, bit for bit.

use crate::propagate::{self, Discrete, InitialStates, InputSeries, Problem};
use crate::validate::all_finite;
use numpy::ndarray::{Array1, Array2};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use super::convert::matrix;

/// Most values in a result that the small-call path takes (larger runs gain nothing from it).
const SMALL: usize = 1 << 16;

/// The one-run trajectory: (t, x, a copy of u).
type Run<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
);

/// x⁺ = Φ x + Γ u, checked once.
#[pyclass(name = "LinearStep", module = "quadrs._core", frozen)]
pub struct PyLinearStep {
    sys: Discrete,
}

/// The data of a float64 array of `ndim` dimensions that is C-contiguous and holds at most
/// `most` values, with its shape (nothing is copied for a larger one).
fn data(arr: &Bound<'_, PyAny>, ndim: usize, most: usize) -> Option<(Vec<usize>, Vec<f64>)> {
    match ndim {
        1 => {
            let a = arr.cast::<PyArray1<f64>>().ok()?;
            if a.len() > most {
                return None;
            }
            let a = a.try_readonly().ok()?;
            let s = a.as_slice().ok()?;
            Some((vec![s.len()], s.to_vec()))
        }
        _ => {
            let a = arr.cast::<PyArray2<f64>>().ok()?;
            // as_slice takes Fortran order too: only C order is the (T, m) layout.
            if !a.is_c_contiguous() || a.len() > most {
                return None;
            }
            let a = a.try_readonly().ok()?;
            let shape = a.as_array().shape().to_vec();
            Some((shape, a.as_slice().ok()?.to_vec()))
        }
    }
}

impl PyLinearStep {
    /// Check `u` (T, m) and `x0` ((n,) or None) and run; None if they are not that.
    fn one(&self, u: &Bound<'_, PyAny>, x0: &Bound<'_, PyAny>, all: bool) -> Option<RunData> {
        let (n, m) = (self.sys.n(), self.sys.m());
        let (ushape, us) = data(u, 2, SMALL)?;
        let steps = ushape[0];
        if ushape[1] != m || m == 0 || (steps + 1).checked_mul(n)? > SMALL {
            return None;
        }
        let xs = if x0.is_none() {
            vec![0.0; n]
        } else {
            let (xshape, xs) = data(x0, 1, n)?;
            if xshape[0] != n {
                return None;
            }
            xs
        };
        all_finite("x0", &xs).ok()?;
        all_finite("u", &us).ok()?;
        let prob = Problem {
            sys: &self.sys,
            x0: InitialStates::One(&xs),
            u: InputSeries::Shared(&us),
            runs: 1,
            steps,
            cancel: None,
        };
        let x = if all {
            propagate::simulate(&prob, Some(1)).ok()?
        } else {
            propagate::propagate(&prob, Some(1)).ok()?
        };
        Some(RunData { steps, x, u: us })
    }
}

struct RunData {
    steps: usize,
    x: Vec<f64>,
    u: Vec<f64>,
}

#[pymethods]
impl PyLinearStep {
    #[new]
    fn new(phi: PyReadonlyArray2<'_, f64>, gamma: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        Ok(PyLinearStep {
            sys: Discrete::new(&matrix(&phi), &matrix(&gamma))?,
        })
    }

    /// One run of `u` (T, m) from `x0` ((n,) or None for zeros) with steps of `dt`:
    /// (t (T+1,), x (T+1, n), a copy of u), or None when the arguments are not exactly that.
    fn simulate_one<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        x0: &Bound<'py, PyAny>,
        dt: f64,
    ) -> PyResult<Option<Run<'py>>> {
        let Some(r) = self.one(u, x0, true) else {
            return Ok(None);
        };
        let (n, m) = (self.sys.n(), self.sys.m());
        let t = Array1::from_shape_fn(r.steps + 1, |k| k as f64 * dt).into_pyarray(py);
        let x = Array2::from_shape_vec((r.steps + 1, n), r.x).map_err(internal)?;
        let u = Array2::from_shape_vec((r.steps, m), r.u).map_err(internal)?;
        Ok(Some((t, x.into_pyarray(py), u.into_pyarray(py))))
    }

    /// The final state (n,) of one run of `u` (T, m) from `x0`, or None as `simulate_one`.
    fn propagate_one<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
        x0: &Bound<'py, PyAny>,
    ) -> Option<Bound<'py, PyArray1<f64>>> {
        self.one(u, x0, false)
            .map(|r| Array1::from_vec(r.x).into_pyarray(py))
    }
}

fn internal(e: impl std::fmt::Display) -> PyErr {
    pyo3::exceptions::PyValueError::new_err(format!("internal shape error: {e}"))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyLinearStep>()
}
