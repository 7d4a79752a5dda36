//! Bindings of the nonlinear Newton–Euler model.

use super::convert::{shape, shaped, slice, to_numpy, Pair, PyParams};
use super::interrupt::detach_interruptible;
use crate::arrays::{InitialStates, InputSeries};
use crate::error::Error;
use crate::kernel::cancel::Cancel;
use crate::nonlinear::{self, InputKind, Vehicle};
use numpy::ndarray::Array1;
use numpy::{IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn kind(wrench: bool) -> InputKind {
    if wrench {
        InputKind::Wrench
    } else {
        InputKind::RotorForces
    }
}

/// ẋ for states (N, 12) and inputs (N, 4) (rotor forces, or the wrench [T, τx, τy, τz]).
#[pyfunction]
fn nl_derivative<'py>(
    py: Python<'py>,
    p: PyParams,
    x: PyReadonlyArrayDyn<'py, f64>,
    u: PyReadonlyArrayDyn<'py, f64>,
    wrench: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let plant = Vehicle::new(&p.to_params()?)?;
    let (xs, us) = (slice("x", &x)?, slice("F", &u)?);
    if xs.len() % 12 != 0 || us.len() % 4 != 0 || xs.len() / 12 != us.len() / 4 {
        return Err(Error::value(
            "x",
            format!(
                "states {:?} and inputs {:?} do not pair up",
                shape(&x),
                shape(&u)
            ),
        )
        .into());
    }
    let n = xs.len() / 12;
    let out = py.detach(|| -> Result<Vec<f64>, Error> {
        let mut out = crate::error::alloc_f64("xdot", &[n, 12])?;
        for i in 0..n {
            let xi: [f64; 12] = std::array::from_fn(|j| xs[i * 12 + j]);
            let ui: [f64; 4] = std::array::from_fn(|j| us[i * 4 + j]);
            let d =
                nonlinear::derivative_checked(&plant, &xi, &ui, wrench).map_err(|e| match e {
                    Error::Value { arg, msg } if n > 1 => Error::value(format!("{arg}[{i}]"), msg),
                    other => other,
                })?;
            out[i * 12..i * 12 + 12].copy_from_slice(&d);
        }
        Ok(out)
    })?;
    shaped(py, out, &[n, 12])
}

/// Propagate the nonlinear model with RK4. `x0`: (12,) or (N, 12); `u`: (4,), (T, 4) or
/// (N, T, 4). Returns a dict: x ((N, T+1, 12) when `full`, else (N, 12)), sat_steps, status
/// (0 ok, 2 singular, 3 non-finite), status_step.
#[pyfunction]
#[pyo3(signature = (p, x0, u, dt, steps, wrench, full, threads=None))]
#[allow(clippy::too_many_arguments)]
fn nl_propagate<'py>(
    py: Python<'py>,
    p: PyParams,
    x0: PyReadonlyArrayDyn<'py, f64>,
    u: PyReadonlyArrayDyn<'py, f64>,
    dt: f64,
    steps: usize,
    wrench: bool,
    full: bool,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let plant = Vehicle::new(&p.to_params()?)?;
    let (xs, us) = (slice("x0", &x0)?, slice("F", &u)?);
    let states = match shape(&x0).len() {
        1 => InitialStates::One(xs),
        2 => InitialStates::PerRun(xs),
        k => {
            return Err(Error::value(
                "x0",
                format!("must be (12,) or (N, 12), got {k} dimensions"),
            )
            .into())
        }
    };
    let inputs = match shape(&u).len() {
        1 => InputSeries::Constant(us),
        2 => InputSeries::Shared(us),
        3 => InputSeries::PerRun(us),
        k => {
            return Err(Error::value(
                "F",
                format!("must be (4,), (T, 4) or (N, T, 4), got {k} dimensions"),
            )
            .into())
        }
    };
    let cancel = Cancel::new();
    let runs = match (states, inputs) {
        (InitialStates::PerRun(x), _) => x.len() / 12,
        (_, InputSeries::PerRun(f)) => f.len() / (4 * steps.max(1)),
        _ => 1,
    };
    let size = runs as u128 * steps as u128;
    let res = detach_interruptible(py, size, &cancel, || {
        let run = if full {
            nonlinear::simulate
        } else {
            nonlinear::propagate
        };
        run(
            &plant,
            states,
            inputs,
            kind(wrench),
            dt,
            steps,
            threads,
            &cancel,
        )
    })?;
    let n = res.runs;
    let d = PyDict::new(py);
    if full {
        d.set_item("x", shaped(py, res.states, &[n, steps + 1, 12])?)?;
    } else {
        d.set_item("x", shaped(py, res.states, &[n, 12])?)?;
    }
    d.set_item(
        "sat_steps",
        Array1::from(res.saturated_steps).into_pyarray(py),
    )?;
    d.set_item(
        "status",
        Array1::from_iter(res.status.iter().map(|s| s.code() as i32)).into_pyarray(py),
    )?;
    d.set_item(
        "status_step",
        Array1::from_iter(res.status.iter().map(|s| s.step())).into_pyarray(py),
    )?;
    Ok(d)
}

/// Analytic Jacobian (A 12×12, B 12×4) at (x_eq, u_eq); `wrench`: u = [T, τx, τy, τz].
#[pyfunction]
fn nl_linearize<'py>(
    py: Python<'py>,
    p: PyParams,
    x_eq: [f64; 12],
    u_eq: [f64; 4],
    wrench: bool,
) -> PyResult<Pair<'py>> {
    let q = p.to_params()?;
    let (a, b) = if wrench {
        nonlinear::linearize_wrench(&q, &x_eq, &u_eq)?
    } else {
        nonlinear::linearize(&q, &x_eq, &u_eq)?
    };
    Ok((to_numpy(py, &a), to_numpy(py, &b)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(nl_derivative, m)?)?;
    m.add_function(wrap_pyfunction!(nl_propagate, m)?)?;
    m.add_function(wrap_pyfunction!(nl_linearize, m)?)?;
    Ok(())
}
