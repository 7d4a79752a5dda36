//! Bindings of the wind: conversion of a `quadrs.Wind`, the Dryden rules, the wind series and
//! the standard normals a run's turbulence draws.

use super::convert::shaped;
use crate::kernel::fly::Disturb;
use crate::kernel::weather::{turbulence_rng, LaneAir, Weather};
use crate::montecarlo::stream;
use crate::wind::{Dryden, Filters, Gust, Wind, INTENSITIES};
use numpy::PyArrayDyn;
use pyo3::prelude::*;
use rand::Rng;
use rand_distr::StandardNormal;

/// A `quadrs.Gust`-like object.
#[derive(FromPyObject)]
struct PyGust {
    #[pyo3(attribute("amplitude"))]
    amplitude: f64,
    #[pyo3(attribute("direction"))]
    direction: [f64; 3],
    #[pyo3(attribute("start"))]
    start: f64,
    #[pyo3(attribute("length"))]
    length: f64,
}

/// A `quadrs.Dryden`-like object (its intensities and length scales already resolved).
#[derive(FromPyObject)]
struct PyDryden {
    #[pyo3(attribute("sigma"))]
    sigma: [f64; 3],
    #[pyo3(attribute("length"))]
    length: [f64; 3],
    #[pyo3(attribute("airspeed"))]
    airspeed: Option<f64>,
}

/// A `quadrs.Wind`-like object.
#[derive(FromPyObject)]
pub struct PyWind {
    #[pyo3(attribute("mean"))]
    mean: [f64; 3],
    #[pyo3(attribute("turbulence"))]
    turbulence: Option<PyDryden>,
    #[pyo3(attribute("gusts"))]
    gusts: Vec<PyGust>,
    #[pyo3(attribute("seed"))]
    seed: u64,
}

impl PyWind {
    /// The core's wind, validated.
    pub fn to_wind(&self) -> crate::Result<Wind> {
        let w = Wind {
            mean: self.mean,
            turbulence: self.turbulence.as_ref().map(|t| Dryden {
                sigma: t.sigma,
                length: t.length,
                airspeed: t.airspeed,
            }),
            gusts: self
                .gusts
                .iter()
                .map(|g| Gust {
                    amplitude: g.amplitude,
                    direction: g.direction,
                    start: g.start,
                    length: g.length,
                })
                .collect(),
            seed: self.seed,
        };
        w.validate()?;
        Ok(w)
    }
}

/// (σ, L) of the MIL-F-8785C low-altitude Dryden form from w20 (m/s) and the altitude (m).
#[pyfunction]
fn dryden_low_altitude(w20: f64, altitude: f64) -> PyResult<([f64; 3], [f64; 3])> {
    let d = Dryden::low_altitude(w20, altitude, None)?;
    Ok((d.sigma, d.length))
}

/// w20 (m/s) of a named turbulence intensity.
#[pyfunction]
fn dryden_intensity(name: &str) -> PyResult<f64> {
    Ok(Dryden::intensity(name)?)
}

/// The standard normals of run `run`'s turbulence, (steps + 1, 5): row 0 starts the filters,
/// row k + 1 advances them after step k (outside Monte Carlo: the turbulence generator seeded
/// from the stream (seed, run)).
#[pyfunction]
fn wind_normals<'py>(
    py: Python<'py>,
    seed: u64,
    run: usize,
    steps: usize,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let rows = steps
        .checked_add(1)
        .ok_or_else(|| crate::Error::value("steps", "too large"))?;
    let mut out = crate::alloc::alloc_f64("normals", &[rows, 5])?;
    let mut r = turbulence_rng(&mut stream(seed, run));
    for v in out.iter_mut() {
        *v = r.sample(StandardNormal);
    }
    shaped(py, out, &[rows, 5])
}

/// The wind velocity (NED) of runs 0 .. runs over steps 0 .. steps − 1, (runs, steps, 3), as the
/// flights feel it.
#[pyfunction]
fn wind_series<'py>(
    py: Python<'py>,
    wind: PyWind,
    dt: f64,
    steps: usize,
    runs: usize,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    crate::validate::positive("dt", dt)?;
    let w = wind.to_wind()?;
    let filters = match &w.turbulence {
        Some(t) => Some(Filters::new(t, &w.mean, 1.0, dt)?),
        None => None,
    };
    let mut out = crate::alloc::alloc_f64("wind", &[runs, steps, 3])?;
    py.detach(|| {
        for i in 0..runs {
            let air = [LaneAir {
                mean: w.mean,
                turbulence: filters,
            }];
            let mut weather =
                Weather::<1, false>::new(vec![stream(w.seed, i)], 0.0, 0.0, air, &w.gusts, dt);
            for k in 0..steps {
                let v = weather.wind(k);
                for j in 0..3 {
                    out[(i * steps + k) * 3 + j] = v[j].0[0];
                }
            }
        }
    });
    shaped(py, out, &[runs, steps, 3])
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(dryden_low_altitude, m)?)?;
    m.add_function(wrap_pyfunction!(dryden_intensity, m)?)?;
    m.add_function(wrap_pyfunction!(wind_normals, m)?)?;
    m.add_function(wrap_pyfunction!(wind_series, m)?)?;
    m.add(
        "TURBULENCE_INTENSITIES",
        INTENSITIES.iter().map(|(n, _)| *n).collect::<Vec<_>>(),
    )?;
    m.add("EFFECT_FIELDS", crate::effects::EFFECT_FIELDS.to_vec())?;
    Ok(())
}
