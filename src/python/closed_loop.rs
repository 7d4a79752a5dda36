//! Binding of the closed loop.

use super::convert::{matrix, shaped, PyParams};
use super::interrupt::detach_interruptible;
use crate::closed_loop::{
    self as cl, Controller, Envelope, Feedforward, Fleet, PlantKind, Setpoint,
};
use crate::error::Error;
use crate::kernel::cancel::Cancel;
use crate::kernel::fleet::fleet_from_table;
use crate::kernel::vehicle::Vehicle;
use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// Fly the closed loop. Returns a dict with x, u, F, saturated (when `full`), sat_steps,
/// status, status_step.
#[pyfunction(name = "closed_loop")]
#[pyo3(signature = (k, nominal, p_true, plant, x0, reference, reference_per_run, feedforward, dt, steps, control_every, max_tilt, max_position, full, threads=None, wind=None, estimator=None))]
#[allow(clippy::too_many_arguments)]
fn py_closed_loop<'py>(
    py: Python<'py>,
    k: PyReadonlyArray2<'py, f64>,
    nominal: PyParams,
    p_true: Option<PyReadonlyArray2<'py, f64>>,
    plant: &str,
    x0: PyReadonlyArray2<'py, f64>,
    reference: PyReadonlyArray2<'py, f64>,
    reference_per_run: bool,
    feedforward: Option<PyReadonlyArray2<'py, f64>>,
    dt: f64,
    steps: usize,
    control_every: usize,
    max_tilt: f64,
    max_position: f64,
    full: bool,
    threads: Option<usize>,
    wind: Option<super::wind::PyWind>,
    estimator: Option<PyRef<'py, super::estimation::PyEstimator>>,
) -> PyResult<Bound<'py, PyDict>> {
    let nominal = nominal.to_params()?;
    let wind = wind.map(|w| w.to_wind()).transpose()?;
    let ctrl = Controller::new(&matrix(&k), &nominal, control_every)?;
    let model = PlantKind::parse(plant)?;
    let nominal_plant = Vehicle::new(&nominal)?;
    let fleet_vec = match &p_true {
        Some(arr) => Some(fleet_from_table(
            "p_true",
            arr.as_slice()
                .map_err(|_| Error::value("p_true", "must be C-contiguous"))?,
            nominal.layout,
        )?),
        None => None,
    };
    let x0s = x0
        .as_slice()
        .map_err(|_| Error::value("x0", "must be C-contiguous"))?;
    let runs = x0.shape()[0];
    let rs = reference
        .as_slice()
        .map_err(|_| Error::value("reference", "must be C-contiguous"))?;
    let setpoint = if reference_per_run {
        Setpoint::PerRun(rs)
    } else if reference.shape()[0] == 1 {
        Setpoint::Fixed(rs)
    } else {
        Setpoint::Series(rs)
    };
    let ffs = match &feedforward {
        Some(a) => Some(
            a.as_slice()
                .map_err(|_| Error::value("feedforward", "must be C-contiguous"))?,
        ),
        None => None,
    };
    let ff = match (ffs, &feedforward) {
        (Some(v), Some(a)) if a.shape()[0] == 1 => Feedforward::Fixed(v),
        // (2T+1) rows: at every half step, evaluated at the RK4 stage times (a trajectory's)
        (Some(v), Some(a)) if steps > 0 && a.shape()[0] == 2 * steps + 1 => Feedforward::Staged(v),
        (Some(v), Some(_)) => Feedforward::Series(v),
        _ => Feedforward::Zero,
    };
    let fleet = match &fleet_vec {
        Some(v) => Fleet::PerRun(v),
        None => Fleet::One(&nominal_plant),
    };
    let prob = cl::Problem {
        ctrl: &ctrl,
        model,
        fleet,
        x0: x0s,
        x0_width: x0.shape()[1],
        wind: wind.as_ref(),
        runs,
        setpoint,
        feedforward: ff,
        envelope: Envelope {
            max_tilt,
            max_position,
        },
        dt,
        steps,
        estimator: estimator.as_ref().map(|e| &e.est),
    };
    let cancel = Cancel::new();
    let size = runs as u128 * steps as u128;
    let out = detach_interruptible(py, size, &cancel, || {
        cl::closed_loop(&prob, full, threads, &cancel)
    })?;
    let d = PyDict::new(py);
    let w = out.width;
    if full {
        d.set_item("x", shaped(py, out.x, &[runs, steps + 1, w])?)?;
        d.set_item("u", shaped(py, out.u, &[runs, steps, 4])?)?;
        d.set_item("F", shaped(py, out.f, &[runs, steps, 4])?)?;
        let s = numpy::ndarray::ArrayD::from_shape_vec(
            numpy::ndarray::IxDyn(&[runs, steps, 4]),
            out.saturated,
        )
        .map_err(|e| Error::Numerical(e.to_string()))?;
        d.set_item("saturated", s.into_pyarray(py))?;
    } else {
        d.set_item("x", shaped(py, out.x, &[runs, w])?)?;
    }
    if !out.xhat.is_empty() {
        let shape: &[usize] = if full {
            &[runs, steps + 1, 12]
        } else {
            &[runs, 12]
        };
        d.set_item("xhat", shaped(py, out.xhat, shape)?)?;
    }
    d.set_item("sat_steps", Array1::from(out.sat_steps).into_pyarray(py))?;
    d.set_item(
        "status",
        Array1::from_iter(out.status.iter().map(|f| f.code() as i32)).into_pyarray(py),
    )?;
    d.set_item(
        "status_step",
        Array1::from_iter(out.status.iter().map(|f| f.step())).into_pyarray(py),
    )?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(py_closed_loop, m)?)?;
    Ok(())
}
