//! Bindings of the nonlinear Newton–Euler model.

use super::convert::{shape, shaped, slice, to_numpy, Pair, PyParams};
use super::interrupt::detach_interruptible;
use super::wind::PyWind;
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

/// ẋ for states (N, n) and inputs (N, 4) (rotor forces, or the wrench [T, τx, τy, τz]); n = 12,
/// or 16 with lagged motors; `wind` (N, 3) the air's velocity (felt through drag), or None.
#[pyfunction]
#[pyo3(signature = (p, x, u, wrench, wind=None))]
fn nl_derivative<'py>(
    py: Python<'py>,
    p: PyParams,
    x: PyReadonlyArrayDyn<'py, f64>,
    u: PyReadonlyArrayDyn<'py, f64>,
    wrench: bool,
    wind: Option<PyReadonlyArrayDyn<'py, f64>>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let plant = Vehicle::new(&p.to_params()?)?;
    let nx = if plant.effects.has_motors() { 16 } else { 12 };
    let (xs, us) = (slice("x", &x)?, slice("F", &u)?);
    if xs.len() % nx != 0 || us.len() % 4 != 0 || xs.len() / nx != us.len() / 4 {
        return Err(Error::value(
            "x",
            format!(
                "states {:?} ({nx} per state) and inputs {:?} do not pair up",
                shape(&x),
                shape(&u)
            ),
        )
        .into());
    }
    let n = xs.len() / nx;
    let ws = match &wind {
        Some(w) => {
            let s = slice("wind", w)?;
            if s.len() != 3 * n {
                return Err(Error::value(
                    "wind",
                    format!(
                        "expected one air velocity (3) per state, got shape {:?}",
                        shape(w)
                    ),
                )
                .into());
            }
            Some(s)
        }
        None => None,
    };
    let effects = !plant.effects.is_off();
    let out = py.detach(|| -> Result<Vec<f64>, Error> {
        let mut out = crate::alloc::alloc_f64("xdot", &[n, nx])?;
        for i in 0..n {
            let ui: [f64; 4] = std::array::from_fn(|j| us[i * 4 + j]);
            let name = |e: Error| match e {
                Error::Value { arg, msg } if n > 1 => Error::value(format!("{arg}[{i}]"), msg),
                other => other,
            };
            if effects {
                let wi: [f64; 3] = ws.map_or([0.0; 3], |w| std::array::from_fn(|j| w[i * 3 + j]));
                let d = nonlinear::derivative_effects(
                    &plant,
                    &xs[i * nx..i * nx + nx],
                    &ui,
                    wrench,
                    &wi,
                )
                .map_err(name)?;
                out[i * nx..i * nx + nx].copy_from_slice(&d);
            } else {
                if let Some(w) = ws {
                    crate::validate::all_finite("wind", &w[i * 3..i * 3 + 3]).map_err(name)?;
                }
                let xi: [f64; 12] = std::array::from_fn(|j| xs[i * 12 + j]);
                let d = nonlinear::derivative_checked(&plant, &xi, &ui, wrench).map_err(name)?;
                out[i * 12..i * 12 + 12].copy_from_slice(&d);
            }
        }
        Ok(out)
    })?;
    shaped(py, out, &[n, nx])
}

/// Propagate the nonlinear model with RK4. `x0`: (n,) or (N, n), n = 12 (or 16 with lagged
/// motors); `u`: (4,), (T, 4) or (N, T, 4); `wind`: a `quadrs.Wind` or None. Returns a dict:
/// x ((N, T+1, n) when `full`, else (N, n)), sat_steps, status (0 ok, 2 singular, 3
/// non-finite), status_step.
#[pyfunction]
#[pyo3(signature = (p, x0, u, dt, steps, wrench, full, threads=None, wind=None))]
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
    wind: Option<PyWind>,
) -> PyResult<Bound<'py, PyDict>> {
    let plant = Vehicle::new(&p.to_params()?)?;
    let wind = wind.map(|w| w.to_wind()).transpose()?;
    let x0_width = *shape(&x0).last().unwrap_or(&12);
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
        (InitialStates::PerRun(x), _) => x.len() / x0_width.max(1),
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
        let batch = nonlinear::Batch {
            x0: states,
            x0_width,
            u: inputs,
            input: kind(wrench),
            dt,
            steps,
            wind: wind.as_ref(),
        };
        run(&plant, &batch, threads, &cancel)
    })?;
    let (n, w) = (res.runs, res.width);
    let d = PyDict::new(py);
    if full {
        d.set_item("x", shaped(py, res.states, &[n, steps + 1, w])?)?;
    } else {
        d.set_item("x", shaped(py, res.states, &[n, w])?)?;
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

/// Analytic Jacobian (A n×n, B n×4) at (x_eq, u_eq) with the effects that are on (n = 16 with
/// lagged motors) in the wind `wind`; `wrench`: u = [T, τx, τy, τz].
#[pyfunction]
#[pyo3(signature = (p, x_eq, u_eq, wrench, wind=[0.0; 3]))]
fn nl_linearize<'py>(
    py: Python<'py>,
    p: PyParams,
    x_eq: Vec<f64>,
    u_eq: [f64; 4],
    wrench: bool,
    wind: [f64; 3],
) -> PyResult<Pair<'py>> {
    let q = p.to_params()?;
    let (a, b) = nonlinear::linearize_effects(&q, &x_eq, &u_eq, wrench, &wind)?;
    Ok((to_numpy(py, &a), to_numpy(py, &b)))
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(nl_derivative, m)?)?;
    m.add_function(wrap_pyfunction!(nl_propagate, m)?)?;
    m.add_function(wrap_pyfunction!(nl_linearize, m)?)?;
    Ok(())
}
