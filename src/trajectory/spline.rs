//! Piecewise polynomials in the local normalised time: segment i (duration `T_i`) is
//! `p_i(t) = Σ_k c[i, k] s^k` with `s = (t − t_i) / T_i` in [0, 1], so `dʲp/dtʲ = T_i^−j dʲp/dsʲ`.
//!
//! [`Piecewise::interpolate`] builds the spline of a given degree through values at the knots,
//! `C^joint` at the interior knots, with prescribed derivatives zero at both ends: the square
//! system of `python/quadrs/reference/trajectory.py` (`minimum_snap_system`), its rows ordered
//! segment by segment so that it is banded, solved by [`super::banded`].

use super::banded::{self, Row};
use crate::error::Result;

/// Number of axes of every spline: x, y, z and the yaw.
pub const AXES: usize = 4;

/// Highest derivative evaluated (the snap).
pub const ORDERS: usize = 5;

/// `k (k − 1) … (k − j + 1)`, the factor of the j-th derivative of `s^k` (0 when j > k).
pub fn falling(k: usize, j: usize) -> f64 {
    if j > k {
        return 0.0;
    }
    (0..j).fold(1.0, |acc, i| acc * (k - i) as f64)
}

/// The row `[dʲ/dsʲ s^k]_k` (k = 0 ..= degree) at `s` (0 or 1 in the systems).
fn basis(s: f64, j: usize, degree: usize) -> Vec<f64> {
    (0..=degree)
        .map(|k| {
            if k >= j {
                falling(k, j) * s.powi((k - j) as i32)
            } else {
                0.0
            }
        })
        .collect()
}

/// The shape of a spline problem: degree, continuity at the joints, end conditions.
#[derive(Debug, Clone, Copy)]
pub struct Conditions {
    /// Polynomial degree of every segment.
    pub degree: usize,
    /// Derivatives 1 ..= joint continuous at the interior knots.
    pub joint: usize,
    /// Derivatives that are zero at the first knot.
    pub start: &'static [usize],
    /// Derivatives that are zero at the last knot.
    pub end: &'static [usize],
}

/// A piecewise polynomial of [`AXES`] axes on the knots `times`.
#[derive(Debug, Clone, PartialEq)]
pub struct Piecewise {
    degree: usize,
    times: Vec<f64>,
    durations: Vec<f64>,
    /// `c[(i · (degree + 1) + k) · AXES + a]`.
    coef: Vec<f64>,
    /// `falling(k, j)` for j < ORDERS, k ≤ degree: `fall[j · (degree + 1) + k]`.
    fall: Vec<f64>,
}

impl Piecewise {
    /// The spline through `values` (one `[x, y, z, yaw]` per knot) at the strictly increasing
    /// `times` (checked by the caller), with the conditions `cond`.
    pub fn interpolate(times: &[f64], values: &[[f64; AXES]], cond: Conditions) -> Result<Self> {
        let n = times.len() - 1;
        let nc = cond.degree + 1;
        let durations: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        let mut rows = Vec::with_capacity(nc * n);
        let mut rhs = Vec::with_capacity(nc * n * AXES);
        let zero = [0.0; AXES];
        for &j in cond.start {
            rows.push(Row {
                start: 0,
                values: basis(0.0, j, cond.degree),
            });
            rhs.extend_from_slice(&zero);
        }
        for i in 0..n {
            for (s, w) in [(0.0, &values[i]), (1.0, &values[i + 1])] {
                rows.push(Row {
                    start: nc * i,
                    values: basis(s, 0, cond.degree),
                });
                rhs.extend_from_slice(w);
            }
            if i + 1 < n {
                // p_i^(j)(1) − (T_i / T_{i+1})^j p_{i+1}^(j)(0) = 0: the physical-time condition
                // multiplied by T_i^j.
                let ratio = durations[i] / durations[i + 1];
                for j in 1..=cond.joint {
                    let mut v = basis(1.0, j, cond.degree);
                    let f = ratio.powi(j as i32);
                    v.extend(basis(0.0, j, cond.degree).iter().map(|b| -(f * b)));
                    rows.push(Row {
                        start: nc * i,
                        values: v,
                    });
                    rhs.extend_from_slice(&zero);
                }
            }
        }
        for &j in cond.end {
            rows.push(Row {
                start: nc * (n - 1),
                values: basis(1.0, j, cond.degree),
            });
            rhs.extend_from_slice(&zero);
        }
        assert_eq!(rows.len(), nc * n, "conditions do not make a square system");
        let coef = banded::solve(&rows, &rhs, AXES)?;
        let fall = (0..ORDERS)
            .flat_map(|j| (0..nc).map(move |k| falling(k, j)))
            .collect();
        Ok(Piecewise {
            degree: cond.degree,
            times: times.to_vec(),
            durations,
            coef,
            fall,
        })
    }

    /// The knots.
    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The segment durations.
    pub fn durations(&self) -> &[f64] {
        &self.durations
    }

    /// The coefficients, `c[i, k, a]` row-major ((segments, degree + 1, AXES)).
    pub fn coefficients(&self) -> &[f64] {
        &self.coef
    }

    /// Polynomial degree.
    pub fn degree(&self) -> usize {
        self.degree
    }

    /// The segment of `t`: the last knot ≤ t, clipped to the segments (t = a knot: the segment
    /// that starts there; t = the last knot: the last segment).
    fn segment(&self, t: f64) -> usize {
        let n = self.durations.len();
        self.times
            .partition_point(|&x| x <= t)
            .saturating_sub(1)
            .min(n - 1)
    }

    /// Derivatives 0 .. ORDERS of every axis at `t` (inside the knots), `d[j][a]`.
    #[inline]
    pub fn derivatives(&self, t: f64) -> [[f64; AXES]; ORDERS] {
        let i = self.segment(t);
        let nc = self.degree + 1;
        let ti = self.durations[i];
        let s = (t - self.times[i]) / ti;
        let c = &self.coef[i * nc * AXES..(i + 1) * nc * AXES];
        let mut out = [[0.0; AXES]; ORDERS];
        for (j, o) in out.iter_mut().enumerate() {
            // dʲ/dtʲ Σ_k c_k s^k = T^−j Σ_{k≥j} k!/(k−j)! c_k s^(k−j), by Horner in s
            let mut acc = [0.0; AXES];
            for k in (j..nc).rev() {
                let f = self.fall[j * nc + k];
                for a in 0..AXES {
                    acc[a] = acc[a] * s + f * c[k * AXES + a];
                }
            }
            let scale = ti.powi(j as i32);
            for a in 0..AXES {
                o[a] = acc[a] / scale;
            }
        }
        out
    }
}
