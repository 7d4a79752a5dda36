//! Bindings of the Riccati solvers, LQR design and the closed loop.

use super::convert::{matrix, shaped, to_numpy, PyParams};
use crate::closed_loop::{
    self as cl, Controller, Envelope, Feedforward, Fleet, PlantModel, Setpoint,
};
use crate::error::Error;
use crate::nonlinear::Plant;
use crate::params::QuadParams;
use crate::riccati;
use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

type Design<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
);

fn mats4(
    a: &PyReadonlyArray2<'_, f64>,
    b: &PyReadonlyArray2<'_, f64>,
    q: &PyReadonlyArray2<'_, f64>,
    r: &PyReadonlyArray2<'_, f64>,
) -> [nalgebra::DMatrix<f64>; 4] {
    [matrix(a), matrix(b), matrix(q), matrix(r)]
}

/// Stabilizing solution S of the continuous (`discrete = false`) or discrete algebraic Riccati
/// equation.
#[pyfunction]
fn solve_are<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    q: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray2<'py, f64>,
    discrete: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let [a, b, q, r] = mats4(&a, &b, &q, &r);
    let s = py.detach(|| {
        if discrete {
            riccati::dare(&a, &b, &q, &r)
        } else {
            riccati::care(&a, &b, &q, &r)
        }
    })?;
    Ok(to_numpy(py, &s))
}

/// Continuous (discrete = false) or discrete LQR: (K, S, Re E, Im E).
#[pyfunction]
fn lqr_design<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    q: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray2<'py, f64>,
    discrete: bool,
) -> PyResult<Design<'py>> {
    let [a, b, q, r] = mats4(&a, &b, &q, &r);
    let d = py.detach(|| {
        if discrete {
            riccati::dlqr(&a, &b, &q, &r)
        } else {
            riccati::lqr(&a, &b, &q, &r)
        }
    })?;
    Ok((
        to_numpy(py, &d.k),
        to_numpy(py, &d.s),
        Array1::from(d.poles_re).into_pyarray(py),
        Array1::from(d.poles_im).into_pyarray(py),
    ))
}

/// The generalized CARE (`discrete = false`) or DARE with optional cross term `s` and
/// descriptor `e`, stabilizing or anti-stabilizing: (X, K, Re L, Im L).
#[pyfunction]
#[pyo3(signature = (a, b, q, r, s, e, discrete, stabilizing))]
#[allow(clippy::too_many_arguments)]
fn solve_riccati<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    q: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray2<'py, f64>,
    s: Option<PyReadonlyArray2<'py, f64>>,
    e: Option<PyReadonlyArray2<'py, f64>>,
    discrete: bool,
    stabilizing: bool,
) -> PyResult<Design<'py>> {
    let [a, b, q, r] = mats4(&a, &b, &q, &r);
    let s = s.as_ref().map(matrix);
    let e = e.as_ref().map(matrix);
    let d = py.detach(|| {
        if discrete {
            riccati::dare_general(&a, &b, &q, &r, s.as_ref(), e.as_ref(), stabilizing)
        } else {
            riccati::care_general(&a, &b, &q, &r, s.as_ref(), e.as_ref(), stabilizing)
        }
    })?;
    Ok((
        to_numpy(py, &d.s),
        to_numpy(py, &d.k),
        Array1::from(d.poles_re).into_pyarray(py),
        Array1::from(d.poles_im).into_pyarray(py),
    ))
}

/// Per-run vehicles from an N × 8 array [mass, Ix, Iy, Iz, arm, yaw_coeff, g, max_rotor_force
/// (inf: none)] with the nominal layout.
pub fn fleet_from(
    arr: &PyReadonlyArray2<'_, f64>,
    layout: crate::params::Layout,
) -> Result<Vec<Plant>, Error> {
    let a = arr.as_array();
    if a.ncols() != 8 {
        return Err(Error::value(
            "p_true",
            format!(
                "per-run parameter table must have 8 columns, got {}",
                a.ncols()
            ),
        ));
    }
    (0..a.nrows())
        .map(|i| {
            let fmax = a[[i, 7]];
            let p = QuadParams {
                mass: a[[i, 0]],
                inertia: [a[[i, 1]], a[[i, 2]], a[[i, 3]]],
                arm: a[[i, 4]],
                yaw_coeff: a[[i, 5]],
                g: a[[i, 6]],
                max_rotor_force: if fmax.is_infinite() && fmax > 0.0 {
                    None
                } else {
                    Some(fmax)
                },
                layout,
            };
            Plant::new(&p).map_err(|e| match e {
                Error::Value { arg, msg } => Error::value(format!("p_true[{i}].{arg}"), msg),
                other => other,
            })
        })
        .collect()
}

/// Fly the closed loop. Returns a dict with x, u, F, saturated (when `full`), sat_steps,
/// status, status_step.
#[pyfunction(name = "closed_loop")]
#[pyo3(signature = (k, nominal, p_true, plant, x0, reference, reference_per_run, feedforward, dt, steps, control_every, max_tilt, max_position, full, threads=None))]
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
) -> PyResult<Bound<'py, PyDict>> {
    let nominal = nominal.to_params()?;
    let ctrl = Controller::new(&matrix(&k), &nominal, control_every)?;
    let model = PlantModel::parse(plant)?;
    let nominal_plant = Plant::new(&nominal)?;
    let fleet_vec = match &p_true {
        Some(arr) => Some(fleet_from(arr, nominal.layout)?),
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
        runs,
        setpoint,
        feedforward: ff,
        envelope: Envelope {
            max_tilt,
            max_position,
        },
        dt,
        steps,
    };
    let out = py.detach(|| cl::closed_loop(&prob, full, threads))?;
    let d = PyDict::new(py);
    if full {
        d.set_item("x", shaped(py, out.x, &[runs, steps + 1, 12])?)?;
        d.set_item("u", shaped(py, out.u, &[runs, steps, 4])?)?;
        d.set_item("F", shaped(py, out.f, &[runs, steps, 4])?)?;
        let s = numpy::ndarray::ArrayD::from_shape_vec(
            numpy::ndarray::IxDyn(&[runs, steps, 4]),
            out.saturated,
        )
        .map_err(|e| Error::Numerical(e.to_string()))?;
        d.set_item("saturated", s.into_pyarray(py))?;
    } else {
        d.set_item("x", shaped(py, out.x, &[runs, 12])?)?;
    }
    d.set_item("sat_steps", Array1::from(out.sat_steps).into_pyarray(py))?;
    d.set_item(
        "status",
        Array1::from_iter(out.fate.iter().map(|f| f.code())).into_pyarray(py),
    )?;
    d.set_item(
        "status_step",
        Array1::from_iter(out.fate.iter().map(|f| f.step())).into_pyarray(py),
    )?;
    Ok(d)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(solve_are, m)?)?;
    m.add_function(wrap_pyfunction!(lqr_design, m)?)?;
    m.add_function(wrap_pyfunction!(solve_riccati, m)?)?;
    m.add_function(wrap_pyfunction!(py_closed_loop, m)?)?;
    Ok(())
}
