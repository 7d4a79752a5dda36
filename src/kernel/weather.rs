//! The disturbances of a block with vehicle effects: optional white force and torque noise,
//! and the wind of each lane (mean, gusts, Dryden turbulence from the lane's own stream).
//!
//! Per step and lane the stream gives first the force and torque disturbances (when on, six
//! normals), then the turbulence's five normals that advance its filters after the step's wind
//! was read; the filters were started from the stream's first five normals ([`Weather::new`]).

use super::fly::Disturb;
use super::lanes::Lanes;
use crate::wind::{Filters, Gust};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// One lane's air: mean wind and turbulence filters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneAir {
    /// Mean wind, NED.
    pub mean: [f64; 3],
    /// Turbulence filters, if any.
    pub turbulence: Option<Filters>,
}

/// Disturbances and wind of a block.
pub struct Weather<'a, const W: usize> {
    rngs: Vec<ChaCha8Rng>,
    force: f64,
    torque: f64,
    noise: bool,
    air: [LaneAir; W],
    state: [[f64; 5]; W],
    gusts: &'a [Gust],
    dt: f64,
}

fn normals(r: &mut ChaCha8Rng) -> [f64; 5] {
    let mut z = [0.0; 5];
    for v in z.iter_mut() {
        *v = r.sample(StandardNormal);
    }
    z
}

impl<'a, const W: usize> Weather<'a, W> {
    /// The weather of a block: one stream and one air per lane (`rngs.len() == W`), force and
    /// torque noise std (both 0: none drawn), the shared gusts, the plant step. Starts the
    /// turbulence filters from each stream.
    pub fn new(
        mut rngs: Vec<ChaCha8Rng>,
        force: f64,
        torque: f64,
        air: [LaneAir; W],
        gusts: &'a [Gust],
        dt: f64,
    ) -> Self {
        let mut state = [[0.0; 5]; W];
        for i in 0..W {
            if let Some(f) = &air[i].turbulence {
                state[i] = f.start(&normals(&mut rngs[i]));
            }
        }
        Weather {
            rngs,
            force,
            torque,
            noise: force > 0.0 || torque > 0.0,
            air,
            state,
            gusts,
            dt,
        }
    }
}

impl<const W: usize> Disturb<W> for Weather<'_, W> {
    const ACTIVE: bool = true;
    const WIND: bool = true;

    #[inline(always)]
    fn draw(&mut self, _k: usize, i: usize) -> ([f64; 3], [f64; 3]) {
        let mut f = [0.0; 3];
        let mut t = [0.0; 3];
        if self.noise {
            let r = &mut self.rngs[i];
            for v in f.iter_mut() {
                let z: f64 = r.sample(StandardNormal);
                *v = self.force * z;
            }
            for v in t.iter_mut() {
                let z: f64 = r.sample(StandardNormal);
                *v = self.torque * z;
            }
        }
        (f, t)
    }

    #[inline(always)]
    fn wind(&mut self, k: usize) -> [Lanes<W>; 3] {
        let t = k as f64 * self.dt;
        let mut gust = [0.0; 3];
        for g in self.gusts {
            let a = g.at(t);
            for j in 0..3 {
                gust[j] += a[j];
            }
        }
        let mut out = [Lanes::splat(0.0); 3];
        for i in 0..W {
            let air = &self.air[i];
            let turb = match &air.turbulence {
                Some(f) => {
                    let y = f.output(&self.state[i]);
                    f.advance(&mut self.state[i], &normals(&mut self.rngs[i]));
                    y
                }
                None => [0.0; 3],
            };
            for j in 0..3 {
                out[j].0[i] = air.mean[j] + gust[j] + turb[j];
            }
        }
        out
    }
}
