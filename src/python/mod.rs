//! Python bindings (`quadrs._core`): the only place that knows about Python.
//!
//! Each wrapper extracts and checks its arguments with the GIL held, runs the work inside
//! `py.detach` (GIL released), and moves the result into a NumPy array without copying.

mod chunk_state;
mod closed_loop;
mod control;
mod convert;
mod estimation;
mod interrupt;
mod linear;
mod montecarlo;
mod nonlinear;
mod rules;
mod step;
mod stepper;
mod trajectory;
mod wind;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    linear::register(m)?;
    control::register(m)?;
    estimation::register(m)?;
    closed_loop::register(m)?;
    montecarlo::register(m)?;
    nonlinear::register(m)?;
    rules::register(m)?;
    step::register(m)?;
    stepper::register(m)?;
    trajectory::register(m)?;
    wind::register(m)?;
    Ok(())
}
