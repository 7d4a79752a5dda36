//! Minimum snap through waypoints: degree-7 polynomials, C⁶ at the interior waypoints, at rest
//! (velocity, acceleration, jerk zero) at the first and last, each axis and the yaw on the same
//! times; with the time allocation `T_i = max(L_i / speed, |Δψ_i| / yaw_speed)` when no times
//! are given (`docs/trajectory.md`).

use super::spline::{Conditions, Piecewise};
use crate::error::{Error, Result};
use crate::validate::{all_finite, positive};

/// The conditions of the minimum-snap spline: the optimality conditions of "minimise Σ ∫ snap²"
/// under the waypoints, rest at both ends and continuity (degree 7, C⁶ joints).
pub const CONDITIONS: Conditions = Conditions {
    degree: 7,
    joint: 6,
    start: &[1, 2, 3],
    end: &[1, 2, 3],
};

/// A minimum-snap trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct MinimumSnap {
    waypoints: Vec<[f64; 4]>,
    spline: Piecewise,
}

/// The time allocation: waypoint times from 0, segment i lasting
/// `max(L_i / speed, |ψ_{i+1} − ψ_i| / yaw_speed)`.
pub fn allocate_times(waypoints: &[[f64; 4]], speed: f64, yaw_speed: f64) -> Result<Vec<f64>> {
    positive("speed", speed)?;
    positive("yaw_speed", yaw_speed)?;
    let mut times = Vec::with_capacity(waypoints.len());
    let mut t = 0.0;
    times.push(t);
    for (i, w) in waypoints.windows(2).enumerate() {
        let (a, b) = (&w[0], &w[1]);
        let length = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt();
        let turn = (b[3] - a[3]).abs();
        let d = (length / speed).max(turn / yaw_speed);
        if !(d >= MIN_SEGMENT) {
            return Err(Error::value(
                "waypoints",
                format!(
                    "waypoints {i} and {} coincide (a segment of {d:e} s, under {MIN_SEGMENT:e} s); \
                     remove one or give times",
                    i + 1
                ),
            ));
        }
        t += d;
        times.push(t);
    }
    Ok(times)
}

impl MinimumSnap {
    /// Through `waypoints` (`[x, y, z, ψ]`, at least 2) at `times` (one per waypoint, strictly
    /// increasing), or with the time allocation of [`allocate_times`] when `times` is None.
    pub fn new(
        waypoints: &[[f64; 4]],
        times: Option<&[f64]>,
        speed: f64,
        yaw_speed: f64,
    ) -> Result<Self> {
        let m = waypoints.len();
        if m < 2 {
            return Err(Error::value(
                "waypoints",
                format!("need at least two waypoints, got {m}"),
            ));
        }
        all_finite("waypoints", waypoints.as_flattened())?;
        let times = match times {
            None => allocate_times(waypoints, speed, yaw_speed)?,
            Some(t) => {
                check_times("times", t, m, "one per waypoint")?;
                t.to_vec()
            }
        };
        let spline = Piecewise::interpolate(&times, waypoints, CONDITIONS)?;
        Ok(MinimumSnap {
            waypoints: waypoints.to_vec(),
            spline,
        })
    }

    /// The waypoints `[x, y, z, ψ]`.
    pub fn waypoints(&self) -> &[[f64; 4]] {
        &self.waypoints
    }

    /// The piecewise polynomial (times, durations, coefficients `c[i, k, a]`).
    pub fn spline(&self) -> &Piecewise {
        &self.spline
    }

    /// The first waypoint's time.
    pub fn t_start(&self) -> f64 {
        self.spline.times()[0]
    }

    /// The last waypoint's time.
    pub fn t_end(&self) -> f64 {
        *self.spline.times().last().unwrap_or(&0.0)
    }
}

/// The shortest segment the time allocation makes (s): waypoints closer than this (at the given
/// speeds) coincide.
pub const MIN_SEGMENT: f64 = 1e-9;

/// Knot times: `m` of them (`what` says what they belong to), finite, strictly increasing.
pub fn check_times(arg: &str, t: &[f64], m: usize, what: &str) -> Result<()> {
    if t.len() != m {
        return Err(Error::value(
            arg,
            format!("must have shape (M,) = ({m},), {what}, got ({},)", t.len()),
        ));
    }
    all_finite(arg, t)?;
    if let Some(i) = t.windows(2).position(|w| !(w[1] > w[0])) {
        return Err(Error::value(
            arg,
            format!(
                "must be strictly increasing ({arg}[{}] = {} after {})",
                i + 1,
                t[i + 1],
                t[i]
            ),
        ));
    }
    Ok(())
}
