//! Bindings of the linear models, discretization and propagation.

use super::convert::{
    matrix, params_handle, shape, shaped, slice, to_numpy, Pair, ParamsHandle, PyParams,
};
use super::interrupt::detach_interruptible;
use crate::discretize::{discretize, Method};
use crate::error::Error;
use crate::integrate::rk4_step_matrices;
use crate::kernel::cancel::Cancel;
use crate::model::{model_3dof, model_6dof, Inputs, StateSpace};
use crate::propagate::{self, Discrete, InitialStates, InputSeries, Problem};
use crate::threads;
use numpy::{PyArray2, PyArrayDyn, PyReadonlyArray2, PyReadonlyArrayDyn};
use pyo3::prelude::*;

type Mats<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
);

fn mats<'py>(py: Python<'py>, s: &StateSpace) -> Mats<'py> {
    (
        to_numpy(py, &s.a),
        to_numpy(py, &s.b),
        to_numpy(py, &s.c),
        to_numpy(py, &s.d),
    )
}

/// Validate a parameter object; raises ValueError naming the bad field. Returns the handle
/// that `QuadParams` keeps, so that later calls skip reading and checking the fields.
#[pyfunction]
fn check_params(p: &Bound<'_, PyAny>) -> PyResult<ParamsHandle> {
    params_handle(p)
}

/// Mixer M (4×4): [T, τx, τy, τz] = M [F1..F4].
#[pyfunction]
fn mixer<'py>(py: Python<'py>, p: PyParams) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = p.to_params()?.mixer();
    Ok(to_numpy(
        py,
        &nalgebra::DMatrix::from_fn(4, 4, |i, j| m[(i, j)]),
    ))
}

/// Inverse mixer M⁻¹ (4×4).
#[pyfunction]
fn mixer_inverse<'py>(py: Python<'py>, p: PyParams) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = p.to_params()?.mixer_inverse();
    Ok(to_numpy(
        py,
        &nalgebra::DMatrix::from_fn(4, 4, |i, j| m[(i, j)]),
    ))
}

/// (A, B, C, D) of the 3DOF model.
#[pyfunction(name = "model_3dof")]
fn py_model_3dof<'py>(py: Python<'py>, p: PyParams) -> PyResult<Mats<'py>> {
    Ok(mats(py, &model_3dof(&p.to_params()?)))
}

/// (A, B, C, D) of the 6DOF model with `inputs` = "wrench" or "rotor".
#[pyfunction(name = "model_6dof")]
fn py_model_6dof<'py>(py: Python<'py>, p: PyParams, inputs: &str) -> PyResult<Mats<'py>> {
    Ok(mats(
        py,
        &model_6dof(&p.to_params()?, Inputs::parse(inputs)?),
    ))
}

/// Discretize (A, B, C, D) with step `dt` and `method` ("zoh", "euler", "tustin").
#[pyfunction(name = "discretize")]
fn py_discretize<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    c: PyReadonlyArray2<'py, f64>,
    d: PyReadonlyArray2<'py, f64>,
    dt: f64,
    method: &str,
) -> PyResult<Mats<'py>> {
    let method = Method::parse(method)?;
    let s = StateSpace::new(matrix(&a), matrix(&b), matrix(&c), matrix(&d), None)?;
    let out = py.detach(|| discretize(&s, dt, method))?;
    Ok(mats(py, &out))
}

/// The one-step RK4 matrices (Φ, Γ) of ẋ = A x + B u with u held over the step.
#[pyfunction]
fn rk4_matrices<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    dt: f64,
) -> PyResult<Pair<'py>> {
    let (a, b) = (matrix(&a), matrix(&b));
    StateSpace::new(
        a.clone(),
        b.clone(),
        nalgebra::DMatrix::zeros(0, a.nrows()),
        nalgebra::DMatrix::zeros(0, b.ncols()),
        None,
    )?;
    let (phi, gam) = rk4_step_matrices(&a, &b, dt)?;
    Ok((to_numpy(py, &phi), to_numpy(py, &gam)))
}

/// Propagate x[k+1] = Φ x[k] + Γ u[k].
///
/// `x0`: (n,) or (N, n); `u`: None, (m,) constant, (T, m) shared or (N, T, m) per run.
/// Returns (N, T+1, n) when `full`, else (N, n).
#[pyfunction]
#[pyo3(signature = (phi, gamma, x0, u, steps, runs, full, threads=None))]
#[allow(clippy::too_many_arguments)]
fn propagate_linear<'py>(
    py: Python<'py>,
    phi: PyReadonlyArray2<'py, f64>,
    gamma: PyReadonlyArray2<'py, f64>,
    x0: PyReadonlyArrayDyn<'py, f64>,
    u: Option<PyReadonlyArrayDyn<'py, f64>>,
    steps: usize,
    runs: usize,
    full: bool,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let sys = Discrete::new(&matrix(&phi), &matrix(&gamma))?;
    threads::resolve(threads)?;
    let xs = slice("x0", &x0)?;
    let start = match shape(&x0).len() {
        1 => InitialStates::One(xs),
        2 => InitialStates::PerRun(xs),
        k => {
            return Err(
                Error::value("x0", format!("must be (n,) or (N, n), got {k} dimensions")).into(),
            )
        }
    };
    let drive = match &u {
        None => InputSeries::None,
        Some(arr) => {
            let us = slice("u", arr)?;
            match shape(arr).len() {
                1 => InputSeries::Constant(us),
                2 => InputSeries::Shared(us),
                3 => InputSeries::PerRun(us),
                k => {
                    return Err(Error::value(
                        "u",
                        format!("must be (m,), (T, m) or (N, T, m), got {k} dimensions"),
                    )
                    .into())
                }
            }
        }
    };
    let n = sys.n();
    let cancel = Cancel::new();
    let prob = Problem {
        sys: &sys,
        x0: start,
        u: drive,
        runs,
        steps,
        cancel: Some(&cancel),
    };
    let size = runs as u128 * steps as u128;
    let out = detach_interruptible(py, size, &cancel, || {
        if full {
            propagate::simulate(&prob, threads)
        } else {
            propagate::propagate(&prob, threads)
        }
    })?;
    if full {
        shaped(py, out, &[runs, steps + 1, n])
    } else {
        shaped(py, out, &[runs, n])
    }
}

/// Set the default number of worker threads (0: all cores).
#[pyfunction]
fn set_num_threads(n: usize) -> PyResult<()> {
    threads::set_num_threads(n)?;
    Ok(())
}

/// The default number of worker threads.
#[pyfunction]
fn get_num_threads() -> usize {
    threads::num_threads()
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<ParamsHandle>()?;
    m.add_function(wrap_pyfunction!(check_params, m)?)?;
    m.add_function(wrap_pyfunction!(mixer, m)?)?;
    m.add_function(wrap_pyfunction!(mixer_inverse, m)?)?;
    m.add_function(wrap_pyfunction!(py_model_3dof, m)?)?;
    m.add_function(wrap_pyfunction!(py_model_6dof, m)?)?;
    m.add_function(wrap_pyfunction!(py_discretize, m)?)?;
    m.add_function(wrap_pyfunction!(rk4_matrices, m)?)?;
    m.add_function(wrap_pyfunction!(propagate_linear, m)?)?;
    m.add_function(wrap_pyfunction!(set_num_threads, m)?)?;
    m.add_function(wrap_pyfunction!(get_num_threads, m)?)?;
    Ok(())
}
