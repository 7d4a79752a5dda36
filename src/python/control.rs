//! Bindings of the Riccati solvers, LQR design and the closed loop.

use super::convert::{matrix, to_numpy};
use crate::riccati;
use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;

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

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(solve_are, m)?)?;
    m.add_function(wrap_pyfunction!(lqr_design, m)?)?;
    m.add_function(wrap_pyfunction!(solve_riccati, m)?)?;
    Ok(())
}
