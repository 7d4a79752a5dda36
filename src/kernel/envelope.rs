//! The flight envelope: a run whose state leaves it is stopped (frozen) and reported.

use super::lanes::Lanes;
use super::plant::State;
use super::status::RunStatus;
use crate::error::{Error, Result};

/// Flight envelope; `f64::INFINITY` switches a bound off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Largest |φ| and |θ|, rad.
    pub max_tilt: f64,
    /// Largest |x|, |y|, |z|, m.
    pub max_position: f64,
}

impl Envelope {
    /// No bounds (only singular or non-finite steps stop a run).
    pub const NONE: Envelope = Envelope {
        max_tilt: f64::INFINITY,
        max_position: f64::INFINITY,
    };

    /// The default envelope of closed loops and studies: tilt 1.4 rad, position 1000 m.
    pub const DEFAULT: Envelope = Envelope {
        max_tilt: 1.4,
        max_position: 1000.0,
    };

    /// Check the bounds are positive (or infinite).
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("max_tilt", self.max_tilt),
            ("max_position", self.max_position),
        ] {
            if !(v > 0.0) {
                return Err(Error::value(name, format!("must be > 0 (or inf), got {v}")));
            }
        }
        Ok(())
    }

    /// True when lane `i` of `x` is outside (a NaN is outside).
    #[inline(always)]
    pub fn outside<const W: usize>(&self, x: &State<W>, i: usize) -> bool {
        let t = self.max_tilt;
        let p = self.max_position;
        let inside = x[6].0[i].abs() <= t
            && x[7].0[i].abs() <= t
            && x[0].0[i].abs() <= p
            && x[1].0[i].abs() <= p
            && x[2].0[i].abs() <= p;
        !inside
    }

    /// Mark the lanes that are active and outside as having left at state index `k`.
    #[inline(always)]
    pub fn check<const W: usize>(
        &self,
        x: &[Lanes<W>; 12],
        k: usize,
        active: &mut [bool; W],
        status: &mut [RunStatus; W],
    ) {
        for i in 0..W {
            if active[i] && self.outside(x, i) {
                active[i] = false;
                status[i] = RunStatus::LeftEnvelope { step: k };
            }
        }
    }
}
