//! The analytic references: a horizontal circle, a Lissajous curve (the figure-eight by
//! default) and a fixed point. Derivatives are analytic: `dʲ/dtʲ` of `sin(w t + f)` is
//! `wʲ sin(w t + f + j π/2)`.

use super::Flat;
use crate::error::{Error, Result};
use crate::validate::{all_finite, finite, positive};
use std::f64::consts::PI;

/// `t_end` of a shape: the duration (> 0), or +∞ without one.
fn end(duration: Option<f64>) -> Result<f64> {
    duration.map_or(Ok(f64::INFINITY), |d| positive("duration", d))
}

/// `pos(t) = center + radius [cos(w t + phase), sin(w t + phase), 0]`, `w = 2π / period`,
/// constant yaw; defined on `[0, duration]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Radius, m (> 0).
    pub radius: f64,
    /// Period, s (> 0).
    pub period: f64,
    /// Centre (NED, m).
    pub center: [f64; 3],
    /// Angle at t = 0, rad.
    pub phase: f64,
    /// Constant yaw, rad.
    pub yaw: f64,
    t_end: f64,
}

impl Circle {
    /// Checked: radius, period and duration (None: forever) > 0, the rest finite.
    pub fn new(
        radius: f64,
        period: f64,
        center: [f64; 3],
        phase: f64,
        yaw: f64,
        duration: Option<f64>,
    ) -> Result<Self> {
        Ok(Circle {
            radius: positive("radius", radius)?,
            period: positive("period", period)?,
            center: {
                all_finite("center", &center)?;
                center
            },
            phase: finite("phase", phase)?,
            yaw: finite("yaw", yaw)?,
            t_end: end(duration)?,
        })
    }

    /// End of the domain.
    pub fn t_end(&self) -> f64 {
        self.t_end
    }

    /// The flat outputs at `t`.
    #[inline]
    pub fn inside(&self, t: f64) -> Flat {
        let w = 2.0 * PI / self.period;
        let ang = w * t + self.phase;
        let mut d = [[0.0; 3]; 5];
        for (j, dj) in d.iter_mut().enumerate() {
            let a = ang + j as f64 * PI / 2.0;
            let scale = self.radius * w.powi(j as i32);
            *dj = [a.cos() * scale, a.sin() * scale, 0.0];
        }
        for k in 0..3 {
            d[0][k] += self.center[k];
        }
        shape_flat(d, self.yaw)
    }
}

/// `pos_a(t) = center_a + amplitude_a sin(2π ratio_a t / period + phase_a)`, constant yaw;
/// defined on `[0, duration]`. Ratio (1, 2, 0): one figure-eight per period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lissajous {
    /// Amplitudes, m.
    pub amplitude: [f64; 3],
    /// Period, s (> 0).
    pub period: f64,
    /// Centre (NED, m).
    pub center: [f64; 3],
    /// Frequency ratios (≥ 0).
    pub ratio: [f64; 3],
    /// Phases, rad.
    pub phase: [f64; 3],
    /// Constant yaw, rad.
    pub yaw: f64,
    t_end: f64,
}

impl Lissajous {
    /// Checked: period and duration (None: forever) > 0, ratios ≥ 0, all finite.
    pub fn new(
        amplitude: [f64; 3],
        period: f64,
        center: [f64; 3],
        ratio: [f64; 3],
        phase: [f64; 3],
        yaw: f64,
        duration: Option<f64>,
    ) -> Result<Self> {
        all_finite("amplitude", &amplitude)?;
        positive("period", period)?;
        all_finite("center", &center)?;
        all_finite("ratio", &ratio)?;
        if let Some(i) = ratio.iter().position(|&r| r < 0.0) {
            return Err(Error::value(
                "ratio",
                format!("must be >= 0, got ratio[{i}] = {}", ratio[i]),
            ));
        }
        all_finite("phase", &phase)?;
        Ok(Lissajous {
            amplitude,
            period,
            center,
            ratio,
            phase,
            yaw: finite("yaw", yaw)?,
            t_end: end(duration)?,
        })
    }

    /// End of the domain.
    pub fn t_end(&self) -> f64 {
        self.t_end
    }

    /// The flat outputs at `t`.
    #[inline]
    pub fn inside(&self, t: f64) -> Flat {
        let mut d = [[0.0; 3]; 5];
        for a in 0..3 {
            let w = 2.0 * PI * self.ratio[a] / self.period;
            let ang = t * w + self.phase[a];
            for (j, dj) in d.iter_mut().enumerate() {
                dj[a] = (ang + j as f64 * PI / 2.0).sin() * (self.amplitude[a] * w.powi(j as i32));
            }
            d[0][a] += self.center[a];
        }
        shape_flat(d, self.yaw)
    }
}

/// A fixed point with a fixed yaw, every derivative zero, at every time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hover {
    /// The point (NED, m).
    pub point: [f64; 3],
    /// The yaw, rad.
    pub yaw: f64,
}

impl Hover {
    /// Checked: finite.
    pub fn new(point: [f64; 3], yaw: f64) -> Result<Self> {
        all_finite("point", &point)?;
        Ok(Hover {
            point,
            yaw: finite("yaw", yaw)?,
        })
    }
}

fn shape_flat(d: [[f64; 3]; 5], yaw: f64) -> Flat {
    Flat {
        pos: d[0],
        vel: d[1],
        acc: d[2],
        jerk: d[3],
        snap: d[4],
        yaw,
        yaw_rate: 0.0,
        yaw_acc: 0.0,
    }
}
