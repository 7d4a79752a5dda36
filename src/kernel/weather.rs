//! The disturbances of a block with vehicle effects: optional white force and torque noise,
//! and the wind of each lane (mean, gusts, Dryden turbulence from the lane's own stream).
//!
//! Per step and lane the lane's stream gives the force and torque disturbances (when on, six
//! normals). The turbulence draws from its own generator ([`turbulence_rng`]: Xoshiro256++
//! seeded by four words of the lane's stream, taken when the block starts): its first five
//! normals start the filters, then five per step advance them after the step's wind was read.

use super::fly::Disturb;
use super::lanes::{lane_run, Lanes};
use crate::wind::{Filters, Gust, Wind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The turbulence generator of a run: Xoshiro256++ seeded by the next four words of the run's
/// stream (a fast generator for the five normals per step; the run's stream stays the one
/// source of its randomness).
pub fn turbulence_rng(stream: &mut ChaCha8Rng) -> Xoshiro256PlusPlus {
    let mut seed = [0u8; 32];
    for k in 0..4 {
        let w: u64 = stream.random();
        seed[k * 8..k * 8 + 8].copy_from_slice(&w.to_le_bytes());
    }
    Xoshiro256PlusPlus::from_seed(seed)
}

/// One lane's air: mean wind and turbulence filters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneAir {
    /// Mean wind, NED.
    pub mean: [f64; 3],
    /// Turbulence filters, if any.
    pub turbulence: Option<Filters>,
}

/// Disturbances and wind of a block; `NOISE`: white force and torque disturbances are drawn
/// (else the loop adds none).
pub struct Weather<'a, const W: usize, const NOISE: bool> {
    rngs: Vec<ChaCha8Rng>,
    turb: Vec<Xoshiro256PlusPlus>,
    force: f64,
    torque: f64,
    air: [LaneAir; W],
    state: [[f64; 5]; W],
    gusts: &'a [Gust],
    dt: f64,
}

fn normals<R: Rng>(r: &mut R) -> [f64; 5] {
    let mut z = [0.0; 5];
    for v in z.iter_mut() {
        *v = r.sample(StandardNormal);
    }
    z
}

impl<'a, const W: usize, const NOISE: bool> Weather<'a, W, NOISE> {
    /// The weather of a block: one stream and one air per lane (`rngs.len() == W`), force and
    /// torque noise std (drawn when `NOISE`), the shared gusts, the plant step. Seeds each
    /// turbulent lane's generator from its stream and starts its filters.
    pub fn new(
        mut rngs: Vec<ChaCha8Rng>,
        force: f64,
        torque: f64,
        air: [LaneAir; W],
        gusts: &'a [Gust],
        dt: f64,
    ) -> Self {
        let mut state = [[0.0; 5]; W];
        let mut turb = Vec::with_capacity(W);
        for i in 0..W {
            let mut t = match &air[i].turbulence {
                Some(_) => turbulence_rng(&mut rngs[i]),
                None => Xoshiro256PlusPlus::seed_from_u64(0), // never drawn from
            };
            if let Some(f) = &air[i].turbulence {
                state[i] = f.start(&normals(&mut t));
            }
            turb.push(t);
        }
        Weather {
            rngs,
            turb,
            force,
            torque,
            air,
            state,
            gusts,
            dt,
        }
    }
}

impl<'a, const W: usize> Weather<'a, W, false> {
    /// The weather of runs `first .. first + lanes` of an open or closed loop flown in `wind`
    /// (no force noise): run i's stream is (wind.seed, i), every lane the same air (`filters`:
    /// the wind's turbulence discretized for `dt`, if any). Padding lanes repeat the last run.
    pub fn of_wind(
        wind: &'a Wind,
        filters: Option<Filters>,
        first: usize,
        lanes: usize,
        dt: f64,
    ) -> Self {
        let rngs = (0..W)
            .map(|i| crate::montecarlo::stream(wind.seed, lane_run(first, lanes, i)))
            .collect();
        let air = [LaneAir {
            mean: wind.mean,
            turbulence: filters,
        }; W];
        Weather::new(rngs, 0.0, 0.0, air, &wind.gusts, dt)
    }
}

impl<const W: usize, const NOISE: bool> Disturb<W> for Weather<'_, W, NOISE> {
    const ACTIVE: bool = NOISE;
    const WIND: bool = true;

    #[inline(always)]
    fn draw(&mut self, _k: usize, i: usize) -> ([f64; 3], [f64; 3]) {
        let mut f = [0.0; 3];
        let mut t = [0.0; 3];
        {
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
                    f.advance(&mut self.state[i], &normals(&mut self.turb[i]));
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
