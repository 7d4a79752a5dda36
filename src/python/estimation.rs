//! Bindings of sensors and estimators: `_core.Estimator` (built and checked once, then handed to
//! the closed loop and to Monte Carlo studies), the standard normals a run's sensor draws, and
//! the names of the outputs and forms.

use super::convert::{matrix, PyParams};
use crate::kernel::estimator::{Estimator, Form};
use crate::kernel::sensor::{sensor_normals, Sensor, OUTPUT_NAMES};
use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

/// A steady-state Kalman filter with its sensors (y = C x + b + v), validated once.
#[pyclass(name = "Estimator", module = "quadrs._core", frozen)]
pub struct PyEstimator {
    pub(super) est: Estimator,
}

#[pymethods]
impl PyEstimator {
    /// ``rows``: the state index of each output; ``noise``, ``bias``, ``bias_std``: one value
    /// per output; ``every``: sample period in plant steps; ``delay``: samples; ``form``:
    /// "predictor" or "current"; ``Phi`` (12, 12), ``Gamma`` (12, 4): the filter's model at the
    /// control period; ``L`` (12, m); ``P`` (12, 12) the covariance of x − x̂ (for the NEES).
    #[new]
    #[pyo3(signature = (*, rows, noise, bias, bias_std, every, delay, seed, form, Phi, Gamma, L, params, P=None, x0=None))]
    #[allow(clippy::too_many_arguments, non_snake_case)]
    fn new(
        rows: Vec<usize>,
        noise: Vec<f64>,
        bias: Vec<f64>,
        bias_std: Vec<f64>,
        every: usize,
        delay: usize,
        seed: u64,
        form: &str,
        Phi: PyReadonlyArray2<'_, f64>,
        Gamma: PyReadonlyArray2<'_, f64>,
        L: PyReadonlyArray2<'_, f64>,
        params: PyParams,
        P: Option<PyReadonlyArray2<'_, f64>>,
        x0: Option<[f64; 12]>,
    ) -> PyResult<Self> {
        let sensor = Sensor {
            rows,
            noise,
            bias,
            bias_std,
            every,
            delay,
            seed,
        };
        sensor.validate(usize::MAX)?;
        let nominal = params.to_params()?;
        let p = P.as_ref().map(matrix);
        let est = Estimator::new(
            sensor,
            Form::parse(form)?,
            &matrix(&Phi),
            &matrix(&Gamma),
            &matrix(&L),
            p.as_ref(),
            x0,
            &nominal,
        )?;
        Ok(PyEstimator { est })
    }

    /// An extended Kalman filter on the nominal rigid body ``params`` (current form): ``Qd``
    /// (12, 12) process noise per control period, ``P0`` (12, 12) initial covariance, ``R``
    /// (m, m) measurement noise, ``x0`` the initial estimate.
    #[staticmethod]
    #[pyo3(signature = (*, rows, noise, bias, bias_std, every, delay, seed, Qd, P0, R, params, x0=None))]
    #[allow(clippy::too_many_arguments, non_snake_case)]
    fn extended(
        rows: Vec<usize>,
        noise: Vec<f64>,
        bias: Vec<f64>,
        bias_std: Vec<f64>,
        every: usize,
        delay: usize,
        seed: u64,
        Qd: PyReadonlyArray2<'_, f64>,
        P0: PyReadonlyArray2<'_, f64>,
        R: PyReadonlyArray2<'_, f64>,
        params: PyParams,
        x0: Option<[f64; 12]>,
    ) -> PyResult<Self> {
        let sensor = Sensor {
            rows,
            noise,
            bias,
            bias_std,
            every,
            delay,
            seed,
        };
        sensor.validate(usize::MAX)?;
        let nominal = params.to_params()?;
        let est = Estimator::extended(
            sensor,
            &matrix(&Qd),
            &matrix(&P0),
            &matrix(&R),
            x0,
            &nominal,
        )?;
        Ok(PyEstimator { est })
    }

    /// Outputs m.
    #[getter]
    fn outputs(&self) -> usize {
        self.est.sensor.m()
    }
}

/// The first ``count`` standard normals of run ``run``'s sensor stream (seed, run) from word
/// 2**64: one per output for the bias, then one per output at each sample, in output order.
#[pyfunction(name = "sensor_normals")]
fn py_sensor_normals<'py>(
    py: Python<'py>,
    seed: u64,
    run: usize,
    count: usize,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    crate::validate::checked_len("count", &[count, 8])?;
    let v = py.detach(|| sensor_normals(seed, run, count));
    Ok(Array1::from(v).into_pyarray(py))
}

/// The measured states of a sensor suite: (x, y, z, φ, θ, ψ), then the gyro (p, q, r) and the
/// velocities when asked for.
#[pyfunction]
fn sensor_rows(gyro: bool, velocity: bool) -> Vec<usize> {
    Sensor::outputs(gyro, velocity)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEstimator>()?;
    m.add_function(wrap_pyfunction!(py_sensor_normals, m)?)?;
    m.add_function(wrap_pyfunction!(sensor_rows, m)?)?;
    m.add("OUTPUT_NAMES", OUTPUT_NAMES.to_vec())?;
    m.add("ESTIMATOR_FORMS", Form::NAMES.to_vec())?;
    Ok(())
}
