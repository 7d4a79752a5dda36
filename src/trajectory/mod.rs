//! Trajectory references (flat outputs) and the differential-flatness feed-forward
//! (`docs/trajectory.md`; the NumPy reference is `python/quadrs/reference/trajectory.py` and
//! `flatness.py`).
//!
//! * [`minsnap`]: [`MinimumSnap`], degree-7 polynomials through waypoints, C⁶, rest at both ends.
//! * [`shapes`]: [`Circle`], [`Lissajous`] (figure-eight), [`Hover`].
//! * [`series`]: [`Series`], the natural quintic spline through sampled positions.
//! * [`spline`], [`banded`]: the piecewise polynomials and the banded solver behind the two.
//! * [`flatness`]: [`flat_to_state`], the state, wrench, rotation and angular acceleration of
//!   the rigid body (with rotor drag and angular damping) flying the flat outputs.
//!
//! A [`Reference`] is immutable, `Send + Sync`, and [`Reference::evaluate`] /
//! [`Reference::feedforward`] allocate nothing: the flight kernel calls them at every RK4 stage
//! time (t, t + dt/2, t + dt).
//!
//! Domain: each reference is defined on `[t_start, t_end]`; outside it holds the nearest end
//! point at rest (its position and yaw, every derivative zero).

pub mod banded;
pub mod flatness;
pub mod minsnap;
pub mod series;
pub mod shapes;
pub mod spline;

#[cfg(test)]
mod tests;

pub use flatness::{flat_to_state, FlatState};
pub use minsnap::MinimumSnap;
pub use series::Series;
pub use shapes::{Circle, Hover, Lissajous};

use crate::effects::Effects;
use crate::error::{Error, Result};
use crate::params::QuadParams;

/// Flat outputs at one time: position (NED, m) and its first four derivatives, yaw (rad) and
/// its first two.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Flat {
    /// Position.
    pub pos: [f64; 3],
    /// Velocity.
    pub vel: [f64; 3],
    /// Acceleration.
    pub acc: [f64; 3],
    /// Jerk.
    pub jerk: [f64; 3],
    /// Snap.
    pub snap: [f64; 3],
    /// Yaw ψ.
    pub yaw: f64,
    /// ψ'.
    pub yaw_rate: f64,
    /// ψ''.
    pub yaw_acc: f64,
}

impl Flat {
    /// At rest at `pos` with yaw `yaw`.
    pub fn rest(pos: [f64; 3], yaw: f64) -> Flat {
        Flat {
            pos,
            yaw,
            ..Flat::default()
        }
    }

    /// From the derivatives `d[j][a]` (j = 0 ..= 4, a = x, y, z, yaw) of a spline.
    fn from_derivatives(d: &[[f64; 4]; 5]) -> Flat {
        let v = |j: usize| [d[j][0], d[j][1], d[j][2]];
        Flat {
            pos: v(0),
            vel: v(1),
            acc: v(2),
            jerk: v(3),
            snap: v(4),
            yaw: d[0][3],
            yaw_rate: d[1][3],
            yaw_acc: d[2][3],
        }
    }
}

/// A trajectory reference.
#[derive(Debug, Clone, PartialEq)]
pub enum Reference {
    /// Minimum snap through waypoints.
    MinimumSnap(MinimumSnap),
    /// Horizontal circle.
    Circle(Circle),
    /// Lissajous curve (the figure-eight by default).
    Lissajous(Lissajous),
    /// A fixed point.
    Hover(Hover),
    /// Sampled positions, interpolated.
    Series(Series),
}

impl Reference {
    /// Start of the domain (−∞ for [`Hover`]).
    pub fn t_start(&self) -> f64 {
        match self {
            Reference::MinimumSnap(m) => m.t_start(),
            Reference::Series(s) => s.t_start(),
            Reference::Circle(_) | Reference::Lissajous(_) => 0.0,
            Reference::Hover(_) => f64::NEG_INFINITY,
        }
    }

    /// End of the domain (+∞ for [`Hover`] and the shapes without a duration).
    pub fn t_end(&self) -> f64 {
        match self {
            Reference::MinimumSnap(m) => m.t_end(),
            Reference::Series(s) => s.t_end(),
            Reference::Circle(c) => c.t_end(),
            Reference::Lissajous(l) => l.t_end(),
            Reference::Hover(_) => f64::INFINITY,
        }
    }

    /// The flat outputs at `t` inside the domain.
    #[inline]
    fn inside(&self, t: f64) -> Flat {
        match self {
            Reference::MinimumSnap(m) => Flat::from_derivatives(&m.spline().derivatives(t)),
            Reference::Series(s) => Flat::from_derivatives(&s.spline().derivatives(t)),
            Reference::Circle(c) => c.inside(t),
            Reference::Lissajous(l) => l.inside(t),
            Reference::Hover(h) => Flat::rest(h.point, h.yaw),
        }
    }

    /// The flat outputs at the (finite) time `t`; outside `[t_start, t_end]` the nearest end
    /// point at rest. No allocation.
    #[inline]
    pub fn evaluate(&self, t: f64) -> Flat {
        let (t0, t1) = (self.t_start(), self.t_end());
        let end = if t < t0 {
            t0
        } else if t > t1 {
            t1
        } else {
            return self.inside(t);
        };
        let e = self.inside(end);
        Flat::rest(e.pos, e.yaw)
    }

    /// [`Reference::evaluate`] at every time of `t` into `out` (same length); `t` must be
    /// finite ("t: ..." error naming the element otherwise).
    pub fn evaluate_into(&self, t: &[f64], out: &mut [Flat]) -> Result<()> {
        check_times(t, out.len())?;
        for (o, &ti) in out.iter_mut().zip(t) {
            *o = self.evaluate(ti);
        }
        Ok(())
    }

    /// The feed-forward at `t`: the state `[x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r]` and the
    /// wrench `[T, τx, τy, τz]` of the vehicle `params` flying the reference, with the rotor drag
    /// and angular damping of `drag` (`&params.effects`, or `&Effects::NONE` for the rigid body;
    /// its quadratic drag and motor lag are not part of the map). No allocation. Errors (naming
    /// `acc`) where the map is singular: no thrust direction (free fall) or roll at ±90°.
    #[inline]
    pub fn feedforward(
        &self,
        t: f64,
        params: &QuadParams,
        drag: &Effects,
    ) -> Result<([f64; 12], [f64; 4])> {
        let s = flat_to_state(&self.evaluate(t), params, drag)
            .map_err(|e| at(e, format_args!("t = {t}")))?;
        Ok((s.state, s.wrench))
    }

    /// [`flat_to_state`] along the reference at every time of `t` into `out` (same length).
    pub fn flat_states_into(
        &self,
        t: &[f64],
        params: &QuadParams,
        drag: &Effects,
        out: &mut [FlatState],
    ) -> Result<()> {
        check_times(t, out.len())?;
        for (i, (o, &ti)) in out.iter_mut().zip(t).enumerate() {
            *o = flat_to_state(&self.evaluate(ti), params, drag)
                .map_err(|e| at(e, format_args!("sample {i} (t = {ti})")))?;
        }
        Ok(())
    }
}

/// `t` finite and as long as the output.
fn check_times(t: &[f64], n: usize) -> Result<()> {
    if t.len() != n {
        return Err(Error::value(
            "t",
            format!("{} times for {n} outputs", t.len()),
        ));
    }
    crate::validate::all_finite("t", t)
}

/// A value error's message with "at WHERE: " in front of it.
fn at(e: Error, place: std::fmt::Arguments<'_>) -> Error {
    match e {
        Error::Value { arg, msg } => Error::value(arg, format!("at {place}: {msg}")),
        other => other,
    }
}
