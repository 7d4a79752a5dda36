//! The measurement model y = C x + b + v of a block: which states are measured, white noise per
//! output, a constant bias per run, a sample period with a zero-order hold, and a delay.
//!
//! Each run's sensor draws from its own ChaCha8 stream: the run's stream (seed, run) read from
//! word [`SENSOR_WORD`] on, far beyond anything the run's other draws reach. It draws first
//! one standard normal per output for the bias (`b = bias + bias_std · z`), then one per output
//! at each sample. On the nonlinear plant a measured Euler angle is wrapped to (−π, π].

use super::lanes::{lane_run, Lanes};
use super::plant::State;
use crate::error::{Error, Result};
use crate::validate::all_finite;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// The word of a run's stream where its sensor's draws start (2⁶⁴: a run's vehicle, start,
/// disturbances and turbulence use the stream from word 0 and never get near it).
pub const SENSOR_WORD: u128 = 1 << 64;

/// The names of the measurable states, in state order (the outputs' vocabulary).
pub const OUTPUT_NAMES: [&str; 12] = [
    "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r",
];

/// A sensor suite: the measured states and their noise, bias, sample period and delay.
#[derive(Debug, Clone, PartialEq)]
pub struct Sensor {
    /// The state measured by each output (m ≤ 12 distinct indices).
    pub rows: Vec<usize>,
    /// White-noise standard deviation per output (≥ 0).
    pub noise: Vec<f64>,
    /// Fixed bias per output.
    pub bias: Vec<f64>,
    /// Standard deviation of the per-run random bias per output (≥ 0).
    pub bias_std: Vec<f64>,
    /// Sample period in plant steps (≥ 1); the measurement is held between samples.
    pub every: usize,
    /// Delay in samples: the filter at sample j gets the measurement taken at sample j − d.
    pub delay: usize,
    /// The seed of the runs' streams (a closed loop's; a Monte Carlo study uses its own seed).
    pub seed: u64,
}

impl Sensor {
    /// The paper's outputs (x, y, z, φ, θ, ψ), optionally with the gyro (p, q, r) and the
    /// velocities, in that order.
    pub fn outputs(gyro: bool, velocity: bool) -> Vec<usize> {
        let mut rows = vec![0, 1, 2, 6, 7, 8];
        if gyro {
            rows.extend([9, 10, 11]);
        }
        if velocity {
            rows.extend([3, 4, 5]);
        }
        rows
    }

    /// Outputs m.
    pub fn m(&self) -> usize {
        self.rows.len()
    }

    /// Check the outputs, the per-output values, the period and the delay against a run of
    /// `steps` plant steps.
    pub fn validate(&self, steps: usize) -> Result<()> {
        let m = self.rows.len();
        if m == 0 || m > 12 {
            return Err(Error::value(
                "sensors",
                format!("must measure 1 to 12 states, got {m}"),
            ));
        }
        for (i, &r) in self.rows.iter().enumerate() {
            if r >= 12 || self.rows[..i].contains(&r) {
                return Err(Error::value(
                    "sensors",
                    format!("outputs must be distinct states 0..12, got {:?}", self.rows),
                ));
            }
        }
        for (name, v) in [
            ("sensors.noise", &self.noise),
            ("sensors.bias", &self.bias),
            ("sensors.bias_std", &self.bias_std),
        ] {
            if v.len() != m {
                return Err(Error::value(
                    name,
                    format!("expected {m} values (one per output), got {}", v.len()),
                ));
            }
            all_finite(name, v)?;
            if name != "sensors.bias" && v.iter().any(|s| *s < 0.0) {
                return Err(Error::value(name, format!("must be >= 0, got {v:?}")));
            }
        }
        if self.every == 0 {
            return Err(Error::value("sensors.every", "must be >= 1"));
        }
        if self
            .delay
            .checked_mul(self.every)
            .is_none_or(|d| d >= steps.max(1))
        {
            return Err(Error::value(
                "sensors.delay",
                format!(
                    "{} samples of {} steps is not shorter than the run ({steps} steps): no \
                     measurement would ever arrive",
                    self.delay, self.every
                ),
            ));
        }
        Ok(())
    }

    /// The sensor stream of run `run` (seed, run) at [`SENSOR_WORD`].
    pub fn stream(seed: u64, run: usize) -> ChaCha8Rng {
        let mut r = crate::montecarlo::stream(seed, run);
        r.set_word_pos(SENSOR_WORD);
        r
    }
}

/// The first `count` standard normals of run `run`'s sensor stream (the bias draws first, then
/// the samples' noise), as the sensor draws them.
pub fn sensor_normals(seed: u64, run: usize, count: usize) -> Vec<f64> {
    let mut r = Sensor::stream(seed, run);
    (0..count).map(|_| r.sample(StandardNormal)).collect()
}

/// Wrap an angle to (−π, π].
#[inline(always)]
pub fn wrap(a: f64) -> f64 {
    use std::f64::consts::PI;
    if a > -PI && a <= PI {
        return a;
    }
    let mut w = a - 2.0 * PI * (a / (2.0 * PI)).round();
    if w <= -PI {
        w += 2.0 * PI;
    } else if w > PI {
        w -= 2.0 * PI;
    }
    w
}

/// The sensors of one block: per-lane streams and biases, the delay line and the held sample.
pub struct SensorLanes<'a, const W: usize> {
    sensor: &'a Sensor,
    wrap: [bool; 12],
    rngs: Vec<ChaCha8Rng>,
    bias: [Lanes<W>; 12],
    /// The bias draws z (b = bias + bias_std · z), kept for [`SensorLanes::scale`].
    bias_z: [Lanes<W>; 12],
    /// White-noise std per output and lane.
    noise: [Lanes<W>; 12],
    /// The last `delay + 1` samples, newest at `(taken − 1) % len`.
    line: Vec<[Lanes<W>; 12]>,
    taken: usize,
}

impl<'a, const W: usize> SensorLanes<'a, W> {
    /// The sensors of the block whose lane 0 is run `first` (`lanes` of them real; padding
    /// lanes repeat the last run), each drawing from `Sensor::stream(seed, run)`; `nonlinear`:
    /// measured angles wrap.
    pub fn new(sensor: &'a Sensor, seed: u64, first: usize, lanes: usize, nonlinear: bool) -> Self {
        let mut rngs: Vec<ChaCha8Rng> = (0..W)
            .map(|i| Sensor::stream(seed, lane_run(first, lanes, i)))
            .collect();
        let mut bias = [Lanes::splat(0.0); 12];
        let mut bias_z = [Lanes::splat(0.0); 12];
        let mut noise = [Lanes::splat(0.0); 12];
        for (o, b) in bias.iter_mut().take(sensor.m()).enumerate() {
            for (i, r) in rngs.iter_mut().enumerate() {
                let z: f64 = r.sample(StandardNormal);
                bias_z[o].0[i] = z;
                b.0[i] = sensor.bias[o] + sensor.bias_std[o] * z;
            }
            noise[o] = Lanes::splat(sensor.noise[o]);
        }
        let mut wrap = [false; 12];
        for (o, &r) in sensor.rows.iter().enumerate() {
            wrap[o] = nonlinear && (6..9).contains(&r);
        }
        SensorLanes {
            sensor,
            wrap,
            rngs,
            bias,
            bias_z,
            noise,
            line: vec![[Lanes::splat(0.0); 12]; sensor.delay + 1],
            taken: 0,
        }
    }

    /// Scale each lane's noise std and bias (its fixed part and the std of its random part) by
    /// its run's factors (`factors[run]`: 12 noise then 12 bias factors, per output), for the
    /// block whose lane 0 is run `first` of `factors` (`lanes` real).
    pub fn scale(&mut self, factors: &[[f64; 24]], first: usize, lanes: usize) {
        let s = self.sensor;
        for o in 0..s.m() {
            for i in 0..W {
                let f = &factors[lane_run(first, lanes, i)];
                self.noise[o].0[i] = s.noise[o] * f[o];
                let fb = f[12 + o];
                self.bias[o].0[i] = fb * s.bias[o] + (fb * s.bias_std[o]) * self.bias_z[o].0[i];
            }
        }
    }

    /// Whether output `o` is an angle that wraps.
    #[inline(always)]
    pub fn wraps(&self, o: usize) -> bool {
        self.wrap[o]
    }

    /// At plant step `k` with state `x`: take a sample if `k` is a sample instant, and return
    /// the measurement the filter receives now (the sample of d samples ago), if any.
    #[inline(always)]
    pub fn measure(&mut self, k: usize, x: &State<W>) -> Option<&[Lanes<W>; 12]> {
        let s = self.sensor;
        if !k.is_multiple_of(s.every) {
            return None;
        }
        let len = self.line.len();
        let slot = &mut self.line[self.taken % len];
        for (o, &r) in s.rows.iter().enumerate() {
            for (i, rng) in self.rngs.iter_mut().enumerate() {
                let z: f64 = rng.sample(StandardNormal);
                let y = (x[r].0[i] + self.bias[o].0[i]) + self.noise[o].0[i] * z;
                slot[o].0[i] = if self.wrap[o] { wrap(y) } else { y };
            }
        }
        self.taken += 1;
        if self.taken <= s.delay {
            return None;
        }
        Some(&self.line[(self.taken - 1 - s.delay) % len])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_is_in_the_half_open_interval() {
        use std::f64::consts::PI;
        for a in [0.0, PI, -PI, 3.0 * PI, -3.0 * PI, 7.5, -7.5, 1e3] {
            let w = wrap(a);
            assert!(w > -PI && w <= PI, "{a} -> {w}");
            assert!(((a - w) / (2.0 * PI) - ((a - w) / (2.0 * PI)).round()).abs() < 1e-9);
        }
        assert_eq!(wrap(-PI), PI);
    }

    #[test]
    fn delay_and_period() {
        let s = Sensor {
            rows: vec![0],
            noise: vec![0.0],
            bias: vec![0.5],
            bias_std: vec![0.0],
            every: 2,
            delay: 1,
            seed: 3,
        };
        s.validate(10).unwrap();
        let mut l = SensorLanes::<8>::new(&s, 3, 0, 8, false);
        let mut got = vec![];
        for k in 0..8 {
            let mut x = [Lanes::splat(0.0); 12];
            x[0] = Lanes::splat(k as f64);
            got.push(l.measure(k, &x).map(|y| y[0].0[0]));
        }
        // samples at k = 0, 2, 4, 6; each reaches the filter one sample (2 steps) later
        let want = [
            None,
            None,
            Some(0.5),
            None,
            Some(2.5),
            None,
            Some(4.5),
            None,
        ];
        assert_eq!(got, want);
        assert!(Sensor {
            delay: 5,
            ..s.clone()
        }
        .validate(10)
        .is_err());
        assert!(Sensor {
            noise: vec![-1.0],
            ..s.clone()
        }
        .validate(10)
        .is_err());
        assert!(Sensor {
            rows: vec![0, 0],
            ..s
        }
        .validate(10)
        .is_err());
    }

    #[test]
    fn normals_are_the_sensor_draws() {
        let s = Sensor {
            rows: vec![0, 7],
            noise: vec![1.0, 1.0],
            bias: vec![0.0, 0.0],
            bias_std: vec![1.0, 1.0],
            every: 1,
            delay: 0,
            seed: 9,
        };
        let mut l = SensorLanes::<8>::new(&s, 9, 16, 3, true);
        let x = [Lanes::splat(0.0); 12];
        let y = *l.measure(0, &x).unwrap();
        for i in 0..8 {
            let z = sensor_normals(9, lane_run(16, 3, i), 4);
            assert_eq!(y[0].0[i], z[0] + z[2]);
            assert_eq!(y[1].0[i], wrap(z[1] + z[3]));
        }
    }
}
