//! The rules Python reads instead of writing them again: presets, status names, plants,
//! dispersion kinds and limits, per-run column orders, envelope defaults, settling thresholds,
//! and the setpoint expansion.

use super::convert::shaped;
use crate::error::Error;
use crate::kernel::envelope::Envelope;
use crate::kernel::feedback::expand_setpoint;
use crate::kernel::fleet::{FLEET_COLUMNS, PLANT_NAMES};
use crate::kernel::status::STATUS_NAMES;
use crate::montecarlo::{Kind, SAMPLE_COLUMNS, SETTLE_POSITION, SETTLE_SPEED, SETTLE_TILT};
use crate::params::{QuadParams, PRESETS};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The sourced effect values of each preset (README, "Presets"), for `preset(name, effects=True)`.
#[pyfunction]
fn preset_effects(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let out = PyDict::new(py);
    for name in PRESETS {
        let e = crate::effects::Effects::preset(name)?;
        let d = PyDict::new(py);
        d.set_item("motor_tau", e.motor_tau)?;
        d.set_item("drag", (e.drag[0], e.drag[1], e.drag[2]))?;
        d.set_item("drag_quadratic", e.drag_quadratic)?;
        d.set_item(
            "angular_drag",
            (e.angular_drag[0], e.angular_drag[1], e.angular_drag[2]),
        )?;
        out.set_item(name, d)?;
    }
    Ok(out)
}

/// The presets as dicts of their fields (SI units).
#[pyfunction]
fn presets(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let out = PyDict::new(py);
    for name in PRESETS {
        let p = QuadParams::preset(name)?;
        let d = PyDict::new(py);
        d.set_item("mass", p.mass)?;
        d.set_item("arm", p.arm)?;
        d.set_item("inertia", (p.inertia[0], p.inertia[1], p.inertia[2]))?;
        d.set_item("yaw_coeff", p.yaw_coeff)?;
        d.set_item("g", p.g)?;
        d.set_item("max_rotor_force", p.max_rotor_force)?;
        d.set_item("layout", p.layout.name())?;
        out.set_item(name, d)?;
    }
    Ok(out)
}

/// Full-state setpoints from a reference whose last axis is 4 (x, y, z, ψ) or 12 (returned as
/// given): the 4 → 12 expansion of [`expand_setpoint`].
#[pyfunction]
fn expand_reference<'py>(
    py: Python<'py>,
    reference: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let shape = reference.shape().to_vec();
    let last = shape.last().copied().unwrap_or(0);
    if last != 4 && last != 12 {
        return Err(Error::value(
            "reference",
            format!("last axis must be 4 (x, y, z, yaw) or 12 (full state), got shape {shape:?}"),
        )
        .into());
    }
    let v: Vec<f64> = reference.as_array().iter().copied().collect();
    let mut out_shape = shape.clone();
    *out_shape.last_mut().unwrap_or(&mut 0) = 12;
    let out: Vec<f64> = if last == 12 {
        v
    } else {
        v.chunks_exact(4)
            .flat_map(|c| expand_setpoint(&[c[0], c[1], c[2], c[3]]))
            .collect()
    };
    shaped(py, out, &out_shape)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("STATUS_NAMES", STATUS_NAMES.to_vec())?;
    m.add("PLANTS", PLANT_NAMES.to_vec())?;
    let kinds = PyDict::new(m.py());
    for (name, kind) in Kind::NAMES.iter().zip([Kind::Uniform, Kind::Normal]) {
        kinds.set_item(*name, kind.limit())?;
    }
    m.add("DISPERSION_LIMITS", kinds)?;
    m.add(
        "DISPERSION_FIELDS",
        crate::montecarlo::DISPERSION_FIELDS.to_vec(),
    )?;
    m.add("TRACK_COLUMNS", crate::montecarlo::TRACK_COLUMNS.to_vec())?;
    m.add("PARAM_COLUMNS", crate::montecarlo::PARAM_COLUMNS)?;
    m.add("SAMPLE_COLUMNS", SAMPLE_COLUMNS.to_vec())?;
    m.add("FLEET_COLUMNS", FLEET_COLUMNS.to_vec())?;
    m.add(
        "ENVELOPE_DEFAULT",
        (Envelope::DEFAULT.max_tilt, Envelope::DEFAULT.max_position),
    )?;
    m.add("SETTLE", (SETTLE_POSITION, SETTLE_SPEED, SETTLE_TILT))?;
    m.add("MAX_THREADS", crate::threads::MAX_THREADS)?;
    m.add("MAX_POOLS", crate::threads::MAX_POOLS)?;
    m.add_function(wrap_pyfunction!(presets, m)?)?;
    m.add_function(wrap_pyfunction!(preset_effects, m)?)?;
    m.add_function(wrap_pyfunction!(expand_reference, m)?)?;
    m.add_function(wrap_pyfunction!(check_envelope, m)?)?;
    Ok(())
}

/// Check an envelope (both bounds > 0, or inf); errors name the bound.
#[pyfunction]
pub fn check_envelope(max_tilt: f64, max_position: f64) -> PyResult<()> {
    Envelope {
        max_tilt,
        max_position,
    }
    .validate()
    .map_err(Into::into)
}
