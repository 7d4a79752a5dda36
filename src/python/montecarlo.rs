//! Bindings of the Monte Carlo engine: one chunk of runs, and the left fold of block statistics.

use super::convert::{matrix, shaped, PyParams};
use super::interrupt::{detach_interruptible, CancelToken};
use crate::closed_loop::{Controller, Envelope, PlantKind, Setpoint};
use crate::error::Error;
use crate::montecarlo::{self, Dispersion, Kind, Samples, Stats, Study};
use numpy::ndarray::{Array1, Array2};
use numpy::{
    IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn opt_slice<'a>(
    name: &str,
    a: &'a Option<PyReadonlyArray1<'_, f64>>,
) -> PyResult<Option<&'a [f64]>> {
    match a {
        Some(a) => Ok(Some(
            a.as_slice()
                .map_err(|_| Error::value(name, "must be C-contiguous"))?,
        )),
        None => Ok(None),
    }
}

/// Fly runs `start .. start + count` of a study and return the chunk's partial results.
#[pyfunction]
#[pyo3(signature = (nominal, k, plant, reference, dt, steps, runs, seed, dispersion, kind, x0_mean, x0_std,
                    force_std, torque_std, max_tilt, max_position, keep, control_every, samples, start, count,
                    threads=None, cancel=None))]
#[allow(clippy::too_many_arguments)]
fn mc_chunk<'py>(
    py: Python<'py>,
    nominal: PyParams,
    k: PyReadonlyArray2<'py, f64>,
    plant: &str,
    reference: PyReadonlyArray2<'py, f64>,
    dt: f64,
    steps: usize,
    runs: usize,
    seed: u64,
    dispersion: [f64; 5],
    kind: &str,
    x0_mean: [f64; 12],
    x0_std: [f64; 12],
    force_std: f64,
    torque_std: f64,
    max_tilt: f64,
    max_position: f64,
    keep: usize,
    control_every: usize,
    samples: Bound<'py, PyDict>,
    start: usize,
    count: usize,
    threads: Option<usize>,
    cancel: Option<PyRef<'py, CancelToken>>,
) -> PyResult<Bound<'py, PyDict>> {
    let nominal = nominal.to_params()?;
    let ctrl = Controller::new(&matrix(&k), &nominal, control_every)?;
    let rs = reference
        .as_slice()
        .map_err(|_| Error::value("reference", "must be C-contiguous"))?;
    let setpoint = if reference.shape()[0] == 1 {
        Setpoint::Fixed(rs)
    } else {
        Setpoint::Series(rs)
    };
    let get = |name: &str| -> PyResult<Option<PyReadonlyArray1<'py, f64>>> {
        match samples.get_item(name)? {
            Some(v) if !v.is_none() => Ok(Some(v.extract()?)),
            _ => Ok(None),
        }
    };
    let (sm, si, sa, sy, sf, sx) = (
        get("mass")?,
        get("inertia")?,
        get("arm")?,
        get("yaw_coeff")?,
        get("max_rotor_force")?,
        get("x0")?,
    );
    let smp = Samples {
        mass: opt_slice("samples.mass", &sm)?,
        inertia: opt_slice("samples.inertia", &si)?,
        arm: opt_slice("samples.arm", &sa)?,
        yaw_coeff: opt_slice("samples.yaw_coeff", &sy)?,
        max_rotor_force: opt_slice("samples.max_rotor_force", &sf)?,
        x0: opt_slice("samples.x0", &sx)?,
    };
    let study = Study {
        nominal,
        ctrl,
        model: PlantKind::parse(plant)?,
        setpoint,
        dt,
        steps,
        runs,
        seed,
        dispersion: Dispersion {
            mass: dispersion[0],
            inertia: dispersion[1],
            arm: dispersion[2],
            yaw_coeff: dispersion[3],
            max_rotor_force: dispersion[4],
            kind: Kind::parse(kind)?,
        },
        x0_mean,
        x0_std,
        force_std,
        torque_std,
        envelope: Envelope {
            max_tilt,
            max_position,
        },
        keep,
    };
    let token = cancel.map(|c| c.inner.clone()).unwrap_or_default();
    let size = count as u128 * steps as u128;
    let ch = detach_interruptible(py, size, &token, || {
        montecarlo::run_chunk(&study, &smp, start, count, threads, &token)
    })?;
    let nb = ch.partial.blocks.len();
    let len = steps + 1;
    let d = PyDict::new(py);
    let mut counts = Vec::with_capacity(nb * len);
    let (mut mean, mut m2, mut mn, mut mx) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for b in &ch.partial.blocks {
        counts.extend_from_slice(&b.count);
        mean.extend_from_slice(&b.mean);
        m2.extend_from_slice(&b.m2);
        mn.extend_from_slice(&b.min);
        mx.extend_from_slice(&b.max);
    }
    let sh = |e: numpy::ndarray::ShapeError| Error::Numerical(e.to_string());
    d.set_item(
        "count",
        Array2::from_shape_vec((nb, len), counts)
            .map_err(sh)?
            .into_pyarray(py),
    )?;
    d.set_item("mean", shaped(py, mean, &[nb, len, 12])?)?;
    d.set_item("m2", shaped(py, m2, &[nb, len, 12])?)?;
    d.set_item("min", shaped(py, mn, &[nb, len, 12])?)?;
    d.set_item("max", shaped(py, mx, &[nb, len, 12])?)?;
    d.set_item("final", shaped(py, ch.final_x, &[count, 12])?)?;
    d.set_item("x0", shaped(py, ch.x0, &[count, 12])?)?;
    d.set_item("params", shaped(py, ch.params, &[count, 7])?)?;
    d.set_item(
        "status",
        Array1::from_iter(ch.status.iter().map(|f| f.code() as i32)).into_pyarray(py),
    )?;
    d.set_item(
        "status_step",
        Array1::from_iter(ch.status.iter().map(|f| f.step())).into_pyarray(py),
    )?;
    d.set_item("sat_steps", Array1::from(ch.sat_steps).into_pyarray(py))?;
    d.set_item("max_tilt", Array1::from(ch.max_tilt).into_pyarray(py))?;
    d.set_item("kept", shaped(py, ch.kept, &[ch.kept_runs, len, 12])?)?;
    d.set_item("start", start)?;
    Ok(d)
}

/// Fold the block statistics of a chunk (arrays `count` (B, T+1), `mean`, `m2`, `min`, `max`
/// (B, T+1, 12)) into the running totals (`None` to start), left to right. Returns the new totals
/// as a dict of (T+1,) / (T+1, 12) arrays.
#[pyfunction]
fn mc_fold<'py>(
    py: Python<'py>,
    total: Option<Bound<'py, PyDict>>,
    chunk: Bound<'py, PyDict>,
) -> PyResult<Bound<'py, PyDict>> {
    let get3 = |d: &Bound<'py, PyDict>, k: &str| -> PyResult<PyReadonlyArray3<'py, f64>> {
        d.get_item(k)?
            .ok_or_else(|| Error::value("chunk", format!("missing {k:?}")))?
            .extract()
            .map_err(Into::into)
    };
    let cnt: PyReadonlyArray2<'py, u64> = chunk
        .get_item("count")?
        .ok_or_else(|| Error::value("chunk", "missing \"count\""))?
        .extract()?;
    let (mean, m2, mn, mx) = (
        get3(&chunk, "mean")?,
        get3(&chunk, "m2")?,
        get3(&chunk, "min")?,
        get3(&chunk, "max")?,
    );
    let (nb, len) = (cnt.shape()[0], cnt.shape()[1]);
    for a in [&mean, &m2, &mn, &mx] {
        if a.shape() != [nb, len, 12] {
            return Err(Error::value("chunk", "block statistics have inconsistent shapes").into());
        }
    }
    let mut acc = match &total {
        None => Stats::new(len)?,
        Some(t) => {
            let c: PyReadonlyArray1<'py, u64> = t
                .get_item("count")?
                .ok_or_else(|| Error::value("total", "missing \"count\""))?
                .extract()?;
            let g = |k: &str| -> PyResult<Vec<f64>> {
                let a: PyReadonlyArray2<'py, f64> = t
                    .get_item(k)?
                    .ok_or_else(|| Error::value("total", format!("missing {k:?}")))?
                    .extract()?;
                if a.shape() != [len, 12] {
                    return Err(
                        Error::value("total", "statistics of a different number of steps").into(),
                    );
                }
                Ok(a.as_array().iter().copied().collect())
            };
            Stats {
                len,
                count: c.as_array().to_vec(),
                mean: g("mean")?,
                m2: g("m2")?,
                min: g("min")?,
                max: g("max")?,
            }
        }
    };
    let (c, mean, m2, mn, mx) = (
        cnt.as_array(),
        mean.as_array(),
        m2.as_array(),
        mn.as_array(),
        mx.as_array(),
    );
    for b in 0..nb {
        let flat = |a: &numpy::ndarray::ArrayView3<'_, f64>| {
            a.slice(numpy::ndarray::s![b, .., ..])
                .iter()
                .copied()
                .collect::<Vec<f64>>()
        };
        let block = Stats {
            len,
            count: c.row(b).to_vec(),
            mean: flat(&mean),
            m2: flat(&m2),
            min: flat(&mn),
            max: flat(&mx),
        };
        acc.merge(&block)?;
    }
    let d = PyDict::new(py);
    d.set_item("count", Array1::from(acc.count).into_pyarray(py))?;
    let to2 = |v: Vec<f64>| {
        Array2::from_shape_vec((len, 12), v).map_err(|e| Error::Numerical(e.to_string()))
    };
    d.set_item("mean", to2(acc.mean)?.into_pyarray(py))?;
    d.set_item("m2", to2(acc.m2)?.into_pyarray(py))?;
    d.set_item("min", to2(acc.min)?.into_pyarray(py))?;
    d.set_item("max", to2(acc.max)?.into_pyarray(py))?;
    Ok(d)
}

/// Runs per statistics block (chunks must start on multiples of it).
#[pyfunction]
fn mc_block() -> usize {
    montecarlo::STAT_BLOCK
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(mc_chunk, m)?)?;
    m.add_function(wrap_pyfunction!(mc_fold, m)?)?;
    m.add_function(wrap_pyfunction!(mc_block, m)?)?;
    m.add_class::<CancelToken>()?;
    Ok(())
}
