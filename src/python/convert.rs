//! Conversions between NumPy arrays / Python objects and the core's types, and error mapping.

use crate::effects::Effects;
use crate::error::Error;
use crate::params::{Layout, QuadParams};
use nalgebra::DMatrix;
use numpy::ndarray::{Array2, ArrayD, IxDyn};
use numpy::{
    IntoPyArray, PyArray2, PyArrayDyn, PyReadonlyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyKeyboardInterrupt, PyMemoryError, PyValueError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::PyWeakrefReference;

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        match e {
            Error::Value { .. } | Error::Numerical(_) => PyValueError::new_err(e.to_string()),
            Error::Memory { .. } => PyMemoryError::new_err(e.to_string()),
            Error::Interrupted => PyKeyboardInterrupt::new_err("interrupted"),
        }
    }
}

/// The fields of a `QuadParams`-like Python object, read by attribute.
#[derive(FromPyObject)]
pub struct ParamFields {
    #[pyo3(attribute("mass"))]
    mass: f64,
    #[pyo3(attribute("arm"))]
    arm: f64,
    #[pyo3(attribute("inertia"))]
    inertia: [f64; 3],
    #[pyo3(attribute("yaw_coeff"))]
    yaw_coeff: f64,
    #[pyo3(attribute("g"))]
    g: f64,
    #[pyo3(attribute("max_rotor_force"))]
    max_rotor_force: Option<f64>,
    #[pyo3(attribute("layout"))]
    layout: String,
    #[pyo3(attribute("motor_tau"), default)]
    motor_tau: f64,
    #[pyo3(attribute("drag"), default)]
    drag: [f64; 3],
    #[pyo3(attribute("drag_quadratic"), default)]
    drag_quadratic: f64,
    #[pyo3(attribute("angular_drag"), default)]
    angular_drag: [f64; 3],
}

impl ParamFields {
    fn to_params(&self) -> Result<QuadParams, Error> {
        let mut p = QuadParams::new(
            self.mass,
            self.arm,
            self.inertia,
            self.yaw_coeff,
            self.g,
            self.max_rotor_force,
            Layout::parse(&self.layout)?,
        )?;
        p.effects = Effects {
            motor_tau: self.motor_tau,
            drag: self.drag,
            drag_quadratic: self.drag_quadratic,
            angular_drag: self.angular_drag,
        };
        p.validate()?;
        Ok(p)
    }
}

/// The validated parameters of one Python object, made by `check_params` and kept by
/// `QuadParams` (attribute `_core`) so that later calls skip reading and checking its fields.
/// It answers only for the object it was made for (a weak reference to it): a copy of that
/// object's `__dict__` onto another object is read field by field again.
#[pyclass(name = "Params", module = "quadrs._core", frozen)]
pub struct ParamsHandle {
    params: QuadParams,
    /// None for an object that takes no weak reference (the handle then answers for no one).
    owner: Option<Py<PyWeakrefReference>>,
}

/// A `QuadParams`-like Python object: its handle when it carries its own, else its fields.
pub enum PyParams {
    Checked(QuadParams),
    Fields(Box<ParamFields>),
}

impl<'a, 'py> FromPyObject<'a, 'py> for PyParams {
    type Error = PyErr;

    fn extract(ob: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let py = ob.py();
        if let Ok(h) = ob.getattr(intern!(py, "_core")) {
            if let Ok(h) = h.cast::<ParamsHandle>() {
                let h = h.get();
                let owner = h.owner.as_ref().and_then(|w| w.bind(py).upgrade());
                if owner.is_some_and(|o| o.is(&*ob)) {
                    return Ok(PyParams::Checked(h.params));
                }
            }
        }
        Ok(PyParams::Fields(Box::new(ob.extract()?)))
    }
}

impl PyParams {
    /// Convert and validate.
    pub fn to_params(&self) -> Result<QuadParams, Error> {
        match self {
            PyParams::Checked(p) => Ok(*p),
            PyParams::Fields(f) => f.to_params(),
        }
    }
}

/// Read and validate `ob`'s fields (always: never through a handle it may carry already) and
/// return their handle (what `QuadParams` keeps as `_core`).
pub fn params_handle(ob: &Bound<'_, PyAny>) -> PyResult<ParamsHandle> {
    let params = ob.extract::<ParamFields>()?.to_params()?;
    let owner = PyWeakrefReference::new(ob).ok().map(Bound::unbind);
    Ok(ParamsHandle { params, owner })
}

/// Two matrices returned to Python.
pub type Pair<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// A 2-D float64 array as a `DMatrix`.
pub fn matrix(arr: &PyReadonlyArray2<'_, f64>) -> DMatrix<f64> {
    let a = arr.as_array();
    let (r, c) = a.dim();
    DMatrix::from_fn(r, c, |i, j| a[[i, j]])
}

/// A `DMatrix` as a new 2-D NumPy array.
pub fn to_numpy<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// Move a flat row-major vector into a NumPy array of `shape` (no copy).
pub fn shaped<'py>(
    py: Python<'py>,
    v: Vec<f64>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = ArrayD::from_shape_vec(IxDyn(shape), v)
        .map_err(|e| PyValueError::new_err(format!("internal shape error: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// The contiguous data of an array argument, or a ValueError naming `arg`.
pub fn slice<'a>(arg: &str, arr: &'a PyReadonlyArrayDyn<'_, f64>) -> PyResult<&'a [f64]> {
    arr.as_slice()
        .map_err(|_| PyValueError::new_err(format!("{arg}: array must be C-contiguous")))
}

/// The shape of an array argument.
pub fn shape(arr: &PyReadonlyArrayDyn<'_, f64>) -> Vec<usize> {
    arr.shape().to_vec()
}
