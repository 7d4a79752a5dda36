//! A sampled series made a reference: on each axis (and the yaw) the quintic spline with knots
//! at the sample times through every sample, C⁴, with the natural end conditions (jerk and snap
//! zero at both ends) — SciPy's `make_interp_spline(t, y, k=5, bc_type=([(3, 0), (4, 0)],
//! [(3, 0), (4, 0)]))`, the one spline with these conditions.

use super::minsnap::check_times;
use super::spline::{Conditions, Piecewise};
use crate::error::{Error, Result};
use crate::validate::all_finite;

/// Degree 5, C⁴ at the knots, third and fourth derivatives zero at both ends.
pub const CONDITIONS: Conditions = Conditions {
    degree: 5,
    joint: 4,
    start: &[3, 4],
    end: &[3, 4],
};

/// A sampled reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    spline: Piecewise,
}

impl Series {
    /// Through `positions` (one per time of `t`, at least 3 strictly increasing times: through
    /// two the natural quintic is not unique) and the yaw `yaw` (one per time; None: 0).
    pub fn new(t: &[f64], positions: &[[f64; 3]], yaw: Option<&[f64]>) -> Result<Self> {
        let n = t.len();
        if n < 2 {
            return Err(Error::value(
                "t",
                format!("need at least three samples, got {n}"),
            ));
        }
        check_times("t", t, n, "the sample times")?;
        if positions.len() != n {
            return Err(Error::value(
                "positions",
                format!(
                    "must have shape (N, 3) = ({n}, 3), got ({}, 3)",
                    positions.len()
                ),
            ));
        }
        all_finite("positions", positions.as_flattened())?;
        if let Some(y) = yaw {
            if y.len() != n {
                return Err(Error::value(
                    "yaw",
                    format!("must have shape (N,) = ({n},), got ({},)", y.len()),
                ));
            }
            all_finite("yaw", y)?;
        }
        if n < 3 {
            return Err(Error::value(
                "t",
                format!(
                    "need at least three samples, got {n} (through two the natural quintic \
                     spline is not unique)"
                ),
            ));
        }
        let values: Vec<[f64; 4]> = positions
            .iter()
            .enumerate()
            .map(|(i, p)| [p[0], p[1], p[2], yaw.map_or(0.0, |y| y[i])])
            .collect();
        Ok(Series {
            spline: Piecewise::interpolate(t, &values, CONDITIONS)?,
        })
    }

    /// The piecewise polynomial (knots at the sample times).
    pub fn spline(&self) -> &Piecewise {
        &self.spline
    }

    /// The first sample time.
    pub fn t_start(&self) -> f64 {
        self.spline.times()[0]
    }

    /// The last sample time.
    pub fn t_end(&self) -> f64 {
        *self.spline.times().last().unwrap_or(&0.0)
    }
}
