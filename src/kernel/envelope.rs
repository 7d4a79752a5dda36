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
        !self.bounds().iter().all(|&(j, b)| x[j].0[i].abs() <= b)
    }

    /// The bounded state components and their bounds: |φ|, |θ| ≤ max_tilt; |x|, |y|, |z| ≤
    /// max_position.
    #[inline(always)]
    fn bounds(&self) -> [(usize, f64); 5] {
        let (t, p) = (self.max_tilt, self.max_position);
        [(6, t), (7, t), (0, p), (1, p), (2, p)]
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
        // First whether any lane left, one bound at a time over all lanes (a vector compare
        // each, their masks combined in registers); the lanes are visited one by one only when
        // one has. (Lane by lane, LLVM compared the five bounds of a lane in one vector, and
        // moved every flag through a byte: several times the work.)
        let mut inside = [true; W];
        for (j, bound) in self.bounds() {
            for i in 0..W {
                inside[i] &= x[j].0[i].abs() <= bound;
            }
        }
        let mut left = false;
        for i in 0..W {
            left |= active[i] & !inside[i];
        }
        if left {
            for i in 0..W {
                if active[i] && self.outside(x, i) {
                    active[i] = false;
                    status[i] = RunStatus::LeftEnvelope { step: k };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `check` stops exactly the active lanes that are outside, lane by lane, for each bound
    /// and for NaN, and leaves the others (and inactive lanes) alone.
    #[test]
    fn check_stops_exactly_the_active_lanes_outside() {
        let env = Envelope {
            max_tilt: 1.4,
            max_position: 1000.0,
        };
        // Lane i breaks bound i (components 6, 7, 0, 1, 2), lane 5 has a NaN, lanes 6 and 7 are
        // inside; lane 3 is inactive.
        let mut x = [Lanes::<8>::splat(0.5); 12];
        for (i, (j, v)) in [
            (6, -1.5),
            (7, 1.41),
            (0, 1000.5),
            (1, -2e3),
            (2, f64::INFINITY),
        ]
        .into_iter()
        .enumerate()
        {
            x[j].0[i] = v;
        }
        x[9].0[5] = f64::NAN; // not a bounded component: inside
        x[0].0[6] = f64::NAN;
        x[6].0[7] = 1.4; // on the bound: inside
        let mut active = [true; 8];
        active[3] = false;
        let mut status = [RunStatus::Ok; 8];
        env.check(&x, 7, &mut active, &mut status);
        let left = [true, true, true, false, true, false, true, false];
        for i in 0..8 {
            assert_eq!(env.outside(&x, i), i != 5 && i != 7, "lane {i}");
            assert_eq!(active[i], !left[i] && i != 3, "lane {i}");
            let want = if left[i] {
                RunStatus::LeftEnvelope { step: 7 }
            } else {
                RunStatus::Ok
            };
            assert_eq!(status[i], want, "lane {i}");
        }
        // Only an inactive lane outside: nothing changes.
        let mut x = [Lanes::<8>::splat(0.1); 12];
        x[2].0[3] = -5e3;
        let mut active = [true; 8];
        active[3] = false;
        let mut status = [RunStatus::Ok; 8];
        env.check(&x, 2, &mut active, &mut status);
        assert_eq!(active, [true, true, true, false, true, true, true, true]);
        assert_eq!(status, [RunStatus::Ok; 8]);
        // Nothing outside: nothing changes.
        let x = [Lanes::<8>::splat(0.1); 12];
        let mut active = [true; 8];
        let mut status = [RunStatus::Ok; 8];
        env.check(&x, 1, &mut active, &mut status);
        assert_eq!(active, [true; 8]);
        assert_eq!(status, [RunStatus::Ok; 8]);
    }
}
