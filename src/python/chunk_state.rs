//! The pickled state of a Monte Carlo chunk (a chunk travels from a Dask worker to the client):
//! plain arrays out, and back in with every length checked against the others.

use super::montecarlo::PyChunk;
use crate::error::Error;
use crate::kernel::status::RunStatus;
use crate::montecarlo::{Chunk, Metrics, Partial, Stats};
use numpy::ndarray::Array1;
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The state of `me` as a dict of plain arrays and numbers.
pub fn to_state<'py>(py: Python<'py>, me: &PyChunk) -> PyResult<Bound<'py, PyDict>> {
    let ch = &me.chunk;
    let p = &ch.partial;
    if p.blocks.iter().any(|b| b.est.is_some()) {
        return Err(Error::value(
            "estimator",
            "a chunk with estimation statistics cannot be pickled (a study with an estimator \
             runs locally, not on a cluster)",
        )
        .into());
    }
    let nb = p.blocks.len();
    let mut cat: [Vec<f64>; 4] = Default::default();
    let mut counts = Vec::with_capacity(nb * me.len);
    for b in &p.blocks {
        counts.extend_from_slice(&b.count);
        cat[0].extend_from_slice(&b.mean);
        cat[1].extend_from_slice(&b.m2);
        cat[2].extend_from_slice(&b.min);
        cat[3].extend_from_slice(&b.max);
    }
    let m = &p.metrics;
    let state = PyDict::new(py);
    state.set_item("len", me.len)?;
    state.set_item("start", p.start)?;
    state.set_item("runs", p.runs)?;
    state.set_item("compact", me.compact)?;
    state.set_item("counts", Array1::from(counts).into_pyarray(py))?;
    for (k, v) in ["mean", "m2", "min", "max"].iter().zip(cat) {
        state.set_item(*k, Array1::from(v).into_pyarray(py))?;
    }
    let mi = [
        m.runs,
        m.diverged,
        m.singular,
        m.nonfinite,
        m.settled,
        m.saturated_runs,
        m.sat_steps,
    ];
    state.set_item("metric_counts", Array1::from(mi.to_vec()).into_pyarray(py))?;
    state.set_item("metric_max", (m.tilt_max, m.final_error_max))?;
    for (k, v) in [
        ("final_x", &ch.final_x),
        ("max_tilt", &ch.max_tilt),
        ("params", &ch.params),
        ("x0", &ch.x0),
        ("kept", &ch.kept),
        ("track", &ch.track),
    ] {
        state.set_item(k, Array1::from(v.clone()).into_pyarray(py))?;
    }
    state.set_item("kept_runs", ch.kept_runs)?;
    state.set_item("width", ch.width)?;
    state.set_item(
        "status",
        Array1::from_iter(ch.status.iter().map(|s| s.code() as i32)).into_pyarray(py),
    )?;
    state.set_item(
        "status_step",
        Array1::from_iter(ch.status.iter().map(|s| s.step())).into_pyarray(py),
    )?;
    state.set_item(
        "sat_steps",
        Array1::from(ch.sat_steps.clone()).into_pyarray(py),
    )?;
    Ok(state)
}

fn bad(msg: &str) -> PyErr {
    Error::value("state", msg.to_string()).into()
}

/// Rebuild a chunk pickled by `Chunk.__reduce__`.
#[pyfunction]
pub fn _chunk_from_state(state: &Bound<'_, PyDict>) -> PyResult<PyChunk> {
    let get = |k: &str| -> PyResult<Bound<'_, PyAny>> {
        state
            .get_item(k)?
            .ok_or_else(|| bad(&format!("missing {k:?}")))
    };
    let v = |k: &str| -> PyResult<Vec<f64>> { get(k)?.extract::<Vec<f64>>() };
    let len: usize = get("len")?.extract()?;
    let counts: Vec<u64> = get("counts")?.extract()?;
    let (mean, m2, mn, mx) = (v("mean")?, v("m2")?, v("min")?, v("max")?);
    let stride = len * 12;
    if len == 0 || !counts.len().is_multiple_of(len) {
        return Err(bad("inconsistent block statistics"));
    }
    let nb = counts.len() / len;
    if [&mean, &m2, &mn, &mx]
        .iter()
        .any(|v| v.len() != nb * stride)
    {
        return Err(bad("inconsistent block statistics"));
    }
    let blocks = (0..nb)
        .map(|b| Stats {
            len,
            count: counts[b * len..(b + 1) * len].to_vec(),
            mean: mean[b * stride..(b + 1) * stride].to_vec(),
            m2: m2[b * stride..(b + 1) * stride].to_vec(),
            min: mn[b * stride..(b + 1) * stride].to_vec(),
            max: mx[b * stride..(b + 1) * stride].to_vec(),
            est: None,
            memo: Default::default(),
        })
        .collect();
    let mc: Vec<u64> = get("metric_counts")?.extract()?;
    let (tilt_max, final_error_max): (f64, f64) = get("metric_max")?.extract()?;
    let runs: usize = get("runs")?.extract()?;
    let compact: bool = get("compact")?.extract()?;
    if mc.len() != 7 || mc[0] != runs as u64 {
        return Err(bad("inconsistent metrics"));
    }
    if (0..len).any(|k| (0..nb).map(|b| counts[b * len + k]).sum::<u64>() > runs as u64) {
        return Err(bad("block counts exceed the chunk's runs"));
    }
    let codes: Vec<i32> = get("status")?.extract()?;
    let steps: Vec<i64> = get("status_step")?.extract()?;
    let per_run = if compact { 0 } else { runs };
    if codes.len() != per_run || steps.len() != per_run {
        return Err(bad("per-run arrays of the wrong length"));
    }
    let status = codes
        .iter()
        .zip(&steps)
        .map(|(&c, &s)| {
            let step = usize::try_from(s).unwrap_or(0);
            match c {
                0 => Ok(RunStatus::Ok),
                1 => Ok(RunStatus::LeftEnvelope { step }),
                2 => Ok(RunStatus::Singular { step }),
                3 => Ok(RunStatus::NonFinite { step }),
                _ => Err(bad("unknown status code")),
            }
        })
        .collect::<PyResult<Vec<RunStatus>>>()?;
    let (final_x, max_tilt, params, x0) = (v("final_x")?, v("max_tilt")?, v("params")?, v("x0")?);
    let sat_steps: Vec<u64> = get("sat_steps")?.extract()?;
    let width: usize = get("width")?.extract()?;
    if width != 12 && width != 16 {
        return Err(bad("states of neither 12 nor 16 columns"));
    }
    if final_x.len() != per_run * width
        || x0.len() != per_run * 12
        || params.len() != per_run * crate::montecarlo::PARAM_COLUMNS
        || max_tilt.len() != per_run
        || sat_steps.len() != per_run
    {
        return Err(bad("per-run arrays of the wrong length"));
    }
    // A tracked study's per-run metrics (3 per run), else none.
    let track = v("track")?;
    if !(track.is_empty() || track.len() == per_run * 3) {
        return Err(bad("per-run tracking metrics of the wrong length"));
    }
    let (kept, kept_runs): (Vec<f64>, usize) = (v("kept")?, get("kept_runs")?.extract()?);
    if kept_runs > runs || kept.len() != kept_runs * len * width {
        return Err(bad("kept trajectories of the wrong length"));
    }
    Ok(PyChunk {
        len,
        compact,
        chunk: Chunk {
            partial: Partial {
                start: get("start")?.extract()?,
                runs,
                blocks,
                metrics: Metrics {
                    runs: mc[0],
                    diverged: mc[1],
                    singular: mc[2],
                    nonfinite: mc[3],
                    settled: mc[4],
                    saturated_runs: mc[5],
                    sat_steps: mc[6],
                    tilt_max,
                    final_error_max,
                },
            },
            final_x,
            status,
            sat_steps,
            max_tilt,
            params,
            x0,
            kept,
            kept_runs,
            width,
            est_rms: Vec::new(),
            kept_est: Vec::new(),
            track,
            sensor_factors: Vec::new(),
        },
    })
}
