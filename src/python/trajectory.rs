//! Bindings of the trajectory references and the flatness feed-forward (`quadrs.trajectory`).
//!
//! Every numeric argument arrives as a float64 array (Python only converts types); its shape is
//! checked here and its values by the core, each error naming the argument.

use super::convert::{shaped, slice, PyParams};
use crate::effects::Effects;
use crate::error::Error;
use crate::trajectory::{
    Circle, Flat, FlatState, Hover, Lissajous, MinimumSnap, Reference, Series,
};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

type Arr<'py> = PyReadonlyArrayDyn<'py, f64>;
type Out<'py> = Bound<'py, PyArrayDyn<f64>>;

/// The data of `arr` when its shape is `want` (`None` entries: any), else an error naming `arg`
/// with the shape that was wanted (`what`).
fn shaped_data<'a>(
    arg: &str,
    arr: &'a Arr<'_>,
    want: &[Option<usize>],
    what: &str,
) -> PyResult<&'a [f64]> {
    let s = arr.shape();
    let ok = s.len() == want.len() && s.iter().zip(want).all(|(g, w)| w.is_none_or(|w| *g == w));
    if !ok {
        return Err(Error::value(arg, format!("must have shape {what}, got {s:?}")).into());
    }
    slice(arg, arr)
}

fn scalar(arg: &str, arr: &Arr<'_>) -> PyResult<f64> {
    Ok(shaped_data(arg, arr, &[], "() (a scalar)")?[0])
}

fn vec3(arg: &str, arr: &Arr<'_>) -> PyResult<[f64; 3]> {
    let d = shaped_data(arg, arr, &[Some(3)], "(3,)")?;
    Ok([d[0], d[1], d[2]])
}

fn optional(arg: &str, arr: &Option<Arr<'_>>) -> PyResult<Option<f64>> {
    arr.as_ref().map(|a| scalar(arg, a)).transpose()
}

/// A trajectory reference of the core.
#[pyclass(name = "Reference", module = "quadrs._core", frozen)]
pub struct PyReference {
    inner: Reference,
}

fn wrap(r: Reference) -> PyReference {
    PyReference { inner: r }
}

#[pymethods]
impl PyReference {
    /// Minimum snap through `waypoints` (M, 3) or (M, 4) at `times` (M,) or with the time
    /// allocation of `speed` and `yaw_speed`.
    #[staticmethod]
    fn minimum_snap(
        waypoints: Arr<'_>,
        times: Option<Arr<'_>>,
        speed: Arr<'_>,
        yaw_speed: Arr<'_>,
    ) -> PyResult<Self> {
        let s = waypoints.shape().to_vec();
        if s.len() != 2 || !(s[1] == 3 || s[1] == 4) {
            return Err(Error::value(
                "waypoints",
                format!("must have shape (M, 3) or (M, 4), got {s:?}"),
            )
            .into());
        }
        let d = slice("waypoints", &waypoints)?;
        let w: Vec<[f64; 4]> = d
            .chunks_exact(s[1])
            .map(|c| [c[0], c[1], c[2], if s[1] == 4 { c[3] } else { 0.0 }])
            .collect();
        let t = match &times {
            Some(a) => Some(shaped_data("times", a, &[None], "(M,), one per waypoint")?),
            None => None,
        };
        let (sp, ys) = (scalar("speed", &speed)?, scalar("yaw_speed", &yaw_speed)?);
        Ok(wrap(Reference::MinimumSnap(MinimumSnap::new(
            &w, t, sp, ys,
        )?)))
    }

    /// A horizontal circle.
    #[staticmethod]
    fn circle(
        radius: Arr<'_>,
        period: Arr<'_>,
        center: Arr<'_>,
        phase: Arr<'_>,
        yaw: Arr<'_>,
        duration: Option<Arr<'_>>,
    ) -> PyResult<Self> {
        Ok(wrap(Reference::Circle(Circle::new(
            scalar("radius", &radius)?,
            scalar("period", &period)?,
            vec3("center", &center)?,
            scalar("phase", &phase)?,
            scalar("yaw", &yaw)?,
            optional("duration", &duration)?,
        )?)))
    }

    /// A Lissajous curve.
    #[staticmethod]
    #[allow(clippy::too_many_arguments)]
    fn lissajous(
        amplitude: Arr<'_>,
        period: Arr<'_>,
        center: Arr<'_>,
        ratio: Arr<'_>,
        phase: Arr<'_>,
        yaw: Arr<'_>,
        duration: Option<Arr<'_>>,
    ) -> PyResult<Self> {
        Ok(wrap(Reference::Lissajous(Lissajous::new(
            vec3("amplitude", &amplitude)?,
            scalar("period", &period)?,
            vec3("center", &center)?,
            vec3("ratio", &ratio)?,
            vec3("phase", &phase)?,
            scalar("yaw", &yaw)?,
            optional("duration", &duration)?,
        )?)))
    }

    /// A fixed point.
    #[staticmethod]
    fn hover(point: Arr<'_>, yaw: Arr<'_>) -> PyResult<Self> {
        Ok(wrap(Reference::Hover(Hover::new(
            vec3("point", &point)?,
            scalar("yaw", &yaw)?,
        )?)))
    }

    /// Sampled positions (N, 3) at the times `t` (N,), with the yaw (N,) or None.
    #[staticmethod]
    fn series(t: Arr<'_>, positions: Arr<'_>, yaw: Option<Arr<'_>>) -> PyResult<Self> {
        let ts = shaped_data("t", &t, &[None], "(N,)")?;
        let n = ts.len();
        let what = format!("(N, 3) = ({n}, 3)");
        let p = shaped_data("positions", &positions, &[Some(n), Some(3)], &what)?;
        let pos: Vec<[f64; 3]> = p.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let y = match &yaw {
            Some(a) => Some(shaped_data(
                "yaw",
                a,
                &[Some(n)],
                &format!("(N,) = ({n},)"),
            )?),
            None => None,
        };
        Ok(wrap(Reference::Series(Series::new(ts, &pos, y)?)))
    }

    #[getter]
    fn t_start(&self) -> f64 {
        self.inner.t_start()
    }

    #[getter]
    fn t_end(&self) -> f64 {
        self.inner.t_end()
    }

    /// (times (M,), durations (M-1,), coefficients (M-1, degree + 1, 4)) of the piecewise
    /// polynomial of a minimum snap or a series; None for the other references.
    #[allow(clippy::type_complexity)]
    fn spline<'py>(&self, py: Python<'py>) -> PyResult<Option<(Out<'py>, Out<'py>, Out<'py>)>> {
        let sp = match &self.inner {
            Reference::MinimumSnap(m) => m.spline(),
            Reference::Series(s) => s.spline(),
            _ => return Ok(None),
        };
        let n = sp.durations().len();
        Ok(Some((
            shaped(py, sp.times().to_vec(), &[n + 1])?,
            shaped(py, sp.durations().to_vec(), &[n])?,
            shaped(py, sp.coefficients().to_vec(), &[n, sp.degree() + 1, 4])?,
        )))
    }

    /// The flat outputs at the times `t` (shape S): pos, vel, acc, jerk, snap (S + (3,)) and
    /// yaw, yaw_rate, yaw_acc (S).
    fn evaluate<'py>(&self, py: Python<'py>, t: Arr<'py>) -> PyResult<Vec<Out<'py>>> {
        let shape = t.shape().to_vec();
        let ts = slice("t", &t)?;
        let flats = py.detach(|| -> Result<Vec<Flat>, Error> {
            let mut out = alloc_vec("flat outputs", ts.len(), 14)?;
            self.inner.evaluate_into(ts, &mut out)?;
            Ok(out)
        })?;
        let mut s3 = shape.clone();
        s3.push(3);
        let mut out = Vec::with_capacity(8);
        let vectors: [fn(&Flat) -> &[f64; 3]; 5] =
            [|f| &f.pos, |f| &f.vel, |f| &f.acc, |f| &f.jerk, |f| &f.snap];
        for get in vectors {
            let v: Vec<f64> = flats.iter().flat_map(|f| *get(f)).collect();
            out.push(shaped(py, v, &s3)?);
        }
        let scalars: [fn(&Flat) -> f64; 3] = [|f| f.yaw, |f| f.yaw_rate, |f| f.yaw_acc];
        for get in scalars {
            out.push(shaped(py, flats.iter().map(get).collect(), &shape)?);
        }
        Ok(out)
    }

    /// The feed-forward at the times `t` (shape S) for the vehicle `params`, with its rotor drag
    /// and angular damping when `drag`: state (S + (12,)), wrench (S + (4,)), rotation
    /// (S + (3, 3)), angular_acceleration (S + (3,)).
    fn feedforward<'py>(
        &self,
        py: Python<'py>,
        t: Arr<'py>,
        params: PyParams,
        drag: bool,
    ) -> PyResult<Vec<Out<'py>>> {
        let p = params.to_params()?;
        let effects = if drag { p.effects } else { Effects::NONE };
        let shape = t.shape().to_vec();
        let ts = slice("t", &t)?;
        let states = py.detach(|| -> Result<Vec<FlatState>, Error> {
            let mut out = alloc_vec("feed-forward", ts.len(), 31)?;
            self.inner.flat_states_into(ts, &p, &effects, &mut out)?;
            Ok(out)
        })?;
        let with = |tail: &[usize]| [&shape[..], tail].concat();
        Ok(vec![
            shaped(
                py,
                states.iter().flat_map(|s| s.state).collect(),
                &with(&[12]),
            )?,
            shaped(
                py,
                states.iter().flat_map(|s| s.wrench).collect(),
                &with(&[4]),
            )?,
            shaped(
                py,
                states.iter().flat_map(|s| s.rotation.concat()).collect(),
                &with(&[3, 3]),
            )?,
            shaped(
                py,
                states.iter().flat_map(|s| s.angular_acceleration).collect(),
                &with(&[3]),
            )?,
        ])
    }
}

/// `n` default values of `T` (`doubles` f64 each), or a memory error naming `what`.
fn alloc_vec<T: Default + Clone>(what: &str, n: usize, doubles: usize) -> Result<Vec<T>, Error> {
    crate::validate::checked_len(what, &[n, doubles])?;
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| Error::Memory {
        what: what.into(),
        bytes: Some(n as u128 * doubles as u128 * 8),
    })?;
    v.resize(n, T::default());
    Ok(v)
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyReference>()?;
    Ok(())
}
