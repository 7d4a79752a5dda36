//! Wind: a mean vector, Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797 low-altitude form) and
//! "1 − cos" gusts (`docs/effects.md`). The wind is felt through drag only.
//!
//! The turbulence of each component is the output of a shaping filter driven by unit-intensity
//! white noise, discretized exactly for the plant step (`A_d = e^(A dt)`, `L_d L_dᵀ` the Van
//! Loan integral of the noise) and started from its stationary distribution.

use crate::error::{Error, Result};
use nalgebra::{DMatrix, Matrix2};

/// Feet per metre and metres per second per knot.
const FT: f64 = 0.3048;
const KNOT: f64 = 0.514444;

/// The turbulence intensities by name and their wind speed at 20 ft, knots.
pub const INTENSITIES: [(&str, f64); 3] = [("light", 15.0), ("moderate", 30.0), ("severe", 45.0)];

/// A "1 − cos" gust: `amplitude · d̂ · ½ (1 − cos(2π (t − start) / length))` over
/// `[start, start + length]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gust {
    /// Peak speed, m/s.
    pub amplitude: f64,
    /// Direction (NED; normalized).
    pub direction: [f64; 3],
    /// Start, s.
    pub start: f64,
    /// Duration, s.
    pub length: f64,
}

impl Gust {
    /// Check the fields; errors name `{arg}.field`.
    pub fn validate(&self, arg: &str) -> Result<()> {
        let bad = |f: &str, m: String| Error::value(format!("{arg}.{f}"), m);
        if !(self.amplitude.is_finite()) {
            return Err(bad(
                "amplitude",
                format!("must be finite, got {}", self.amplitude),
            ));
        }
        let n = norm(&self.direction);
        if !(n.is_finite() && n > 0.0) {
            return Err(bad("direction", "must be a finite, non-zero vector".into()));
        }
        if !(self.start.is_finite() && self.start >= 0.0) {
            return Err(bad(
                "start",
                format!("must be finite and >= 0, got {}", self.start),
            ));
        }
        if !(self.length.is_finite() && self.length > 0.0) {
            return Err(bad(
                "length",
                format!("must be finite and > 0, got {}", self.length),
            ));
        }
        Ok(())
    }

    /// The gust's velocity at time `t`.
    pub fn at(&self, t: f64) -> [f64; 3] {
        if !(t >= self.start && t <= self.start + self.length) {
            return [0.0; 3];
        }
        let s = self.amplitude
            * 0.5
            * (1.0 - (2.0 * std::f64::consts::PI * (t - self.start) / self.length).cos());
        let n = norm(&self.direction);
        self.direction.map(|d| s * d / n)
    }
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Dryden turbulence: intensities and length scales of (u, v, w), and the airspeed that
/// carries it past the vehicle (None: the mean wind speed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dryden {
    /// (σu, σv, σw), m/s.
    pub sigma: [f64; 3],
    /// (Lu, Lv, Lw), m.
    pub length: [f64; 3],
    /// V, m/s (None: |mean wind|).
    pub airspeed: Option<f64>,
}

impl Dryden {
    /// The low-altitude form from the wind speed at 20 ft `w20` (m/s) and the altitude (m,
    /// clamped to [10, 1000] ft).
    pub fn low_altitude(w20: f64, altitude: f64, airspeed: Option<f64>) -> Result<Dryden> {
        if !(w20.is_finite() && w20 >= 0.0) {
            return Err(Error::value(
                "w20",
                format!("must be finite and >= 0, got {w20}"),
            ));
        }
        if !(altitude.is_finite() && altitude > 0.0) {
            return Err(Error::value(
                "altitude",
                format!("must be finite and > 0, got {altitude}"),
            ));
        }
        let h = (altitude / FT).clamp(10.0, 1000.0);
        let base = 0.177 + 0.000823 * h;
        let lw = h * FT;
        let luv = h / base.powf(1.2) * FT;
        let sw = 0.1 * w20;
        let suv = sw / base.powf(0.4);
        let d = Dryden {
            sigma: [suv, suv, sw],
            length: [luv, luv, lw],
            airspeed,
        };
        d.validate("turbulence")?;
        Ok(d)
    }

    /// `w20` of a named intensity, m/s.
    pub fn intensity(name: &str) -> Result<f64> {
        INTENSITIES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, kt)| kt * KNOT)
            .ok_or_else(|| {
                Error::value(
                    "intensity",
                    format!("unknown intensity {name:?}; expected light, moderate or severe"),
                )
            })
    }

    /// Check the fields; errors name `{arg}.field`.
    pub fn validate(&self, arg: &str) -> Result<()> {
        for i in 0..3 {
            let s = self.sigma[i];
            if !(s.is_finite() && s >= 0.0) {
                return Err(Error::value(
                    format!("{arg}.sigma[{i}]"),
                    format!("must be finite and >= 0, got {s}"),
                ));
            }
            let l = self.length[i];
            if !(l.is_finite() && l > 0.0) {
                return Err(Error::value(
                    format!("{arg}.length[{i}]"),
                    format!("must be finite and > 0, got {l}"),
                ));
            }
        }
        if let Some(v) = self.airspeed {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::value(
                    format!("{arg}.airspeed"),
                    format!("must be finite and > 0, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// The wind of a flight.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Wind {
    /// Mean wind, NED world frame, m/s.
    pub mean: [f64; 3],
    /// Dryden turbulence, if any.
    pub turbulence: Option<Dryden>,
    /// Gusts.
    pub gusts: Vec<Gust>,
    /// Seed of the turbulence streams (run i: stream i).
    pub seed: u64,
}

impl Wind {
    /// Check every field; errors name `wind.…`.
    pub fn validate(&self) -> Result<()> {
        crate::validate::all_finite("wind.mean", &self.mean)?;
        if let Some(t) = &self.turbulence {
            t.validate("wind.turbulence")?;
            if t.airspeed.is_none() && !(norm(&self.mean) > 0.0) {
                return Err(Error::value(
                    "wind.turbulence.airspeed",
                    "turbulence needs an airspeed: give it, or a non-zero mean wind",
                ));
            }
        }
        for (i, g) in self.gusts.iter().enumerate() {
            g.validate(&format!("wind.gusts[{i}]"))?;
        }
        Ok(())
    }

    /// The sum of the gusts at time `t`.
    pub fn gusts_at(&self, t: f64) -> [f64; 3] {
        let mut v = [0.0; 3];
        for g in &self.gusts {
            let a = g.at(t);
            for j in 0..3 {
                v[j] += a[j];
            }
        }
        v
    }
}

/// The exact discrete shaping filters of one run's turbulence: per component (u: 1 state;
/// v, w: 2 states) the transition `A_d`, the noise factor `L_d` (lower), the output row `C`,
/// the stationary factor `L_∞` (diagonal), and the wind-frame heading (cos χ, sin χ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Filters {
    /// u: (a_d, l_d, c, l_inf).
    pub u: [f64; 4],
    /// v then w: A_d (2 × 2, row-major), L_d (2 × 2 lower, row-major), C (2), L_∞ (2).
    pub vw: [[f64; 12]; 2],
    /// (cos χ, sin χ) of the mean wind's heading.
    pub heading: [f64; 2],
}

impl Filters {
    /// The filters of `t` (σ scaled by `scale`) under the mean wind `mean`, for steps of `dt`.
    pub fn new(t: &Dryden, mean: &[f64; 3], scale: f64, dt: f64) -> Result<Filters> {
        let v = match t.airspeed {
            Some(v) => v,
            None => norm(mean),
        };
        if !(v.is_finite() && v > 0.0) {
            return Err(Error::value(
                "wind.turbulence.airspeed",
                format!("must be > 0 (the mean wind speed when not given), got {v}"),
            ));
        }
        let a = [v / t.length[0], v / t.length[1], v / t.length[2]];
        let s = t.sigma.map(|x| x * scale);
        // u: ẋ = −a x + η, u = σ √(2a) x; exact: a_d = e^(−a dt), q_d = (1 − e^(−2 a dt)) / (2a).
        let ad = (-a[0] * dt).exp();
        let qd = -(-2.0 * a[0] * dt).exp_m1() / (2.0 * a[0]);
        let u = [
            ad,
            qd.sqrt(),
            s[0] * (2.0 * a[0]).sqrt(),
            (0.5 / a[0]).sqrt(),
        ];
        let second = |a: f64, s: f64| -> [f64; 12] {
            let am = Matrix2::new(0.0, 1.0, -a * a, -2.0 * a);
            // Van Loan on h = dt / 2^j with a h <= 1/2 (accurate there), then doubled back:
            // Φ(2h) = Φ(h)², Q(2h) = Φ(h) Q(h) Φ(h)ᵀ + Q(h).
            let mut halvings = 0;
            let mut h = dt;
            while a * h > 0.5 && halvings < 60 {
                h *= 0.5;
                halvings += 1;
            }
            // exp([[−A, B Bᵀ], [0, Aᵀ]] h) = [[·, G], [0, F]], Φ = Fᵀ, Q = Φ G.
            let mut m = DMatrix::<f64>::zeros(4, 4);
            for i in 0..2 {
                for j in 0..2 {
                    m[(i, j)] = -am[(i, j)] * h;
                    m[(2 + i, 2 + j)] = am[(j, i)] * h;
                }
            }
            m[(1, 3)] = h;
            let e = m.exp();
            let f = Matrix2::new(e[(2, 2)], e[(2, 3)], e[(3, 2)], e[(3, 3)]);
            let g = Matrix2::new(e[(0, 2)], e[(0, 3)], e[(1, 2)], e[(1, 3)]);
            let mut adm = f.transpose();
            let mut q = adm * g;
            for _ in 0..halvings {
                q = adm * q * adm.transpose() + q;
                adm = adm * adm;
            }
            let q = (q + q.transpose()) * 0.5;
            let l11 = q[(0, 0)].max(0.0).sqrt();
            let l21 = if l11 > 0.0 { q[(1, 0)] / l11 } else { 0.0 };
            let l22 = (q[(1, 1)] - l21 * l21).max(0.0).sqrt();
            let k = s / a.sqrt();
            [
                adm[(0, 0)],
                adm[(0, 1)],
                adm[(1, 0)],
                adm[(1, 1)],
                l11,
                0.0,
                l21,
                l22,
                k * a * a,
                k * 3f64.sqrt() * a,
                (0.25 / (a * a * a)).sqrt(),
                (0.25 / a).sqrt(),
            ]
        };
        let h = mean[0].hypot(mean[1]);
        let heading = if h > 0.0 {
            [mean[0] / h, mean[1] / h]
        } else {
            [1.0, 0.0]
        };
        let out = Filters {
            u,
            vw: [second(a[1], s[1]), second(a[2], s[2])],
            heading,
        };
        let coefficients = out.u.iter().chain(out.vw.iter().flatten());
        if !coefficients.clone().all(|c| c.is_finite()) || !a.iter().all(|x| x.is_finite()) {
            return Err(Error::value(
                "wind.turbulence.length",
                format!(
                    "the Dryden filters are not finite for the scales {:?} m at airspeed {v} m/s \
                     (a length scale is too small or too large)",
                    t.length
                ),
            ));
        }
        Ok(out)
    }

    /// The filter state started from the stationary distribution by the normals `z` (row 0).
    pub fn start(&self, z: &[f64; 5]) -> [f64; 5] {
        let [_, _, _, lu] = self.u;
        let (v, w) = (&self.vw[0], &self.vw[1]);
        [
            lu * z[0],
            v[10] * z[1],
            v[11] * z[2],
            w[10] * z[3],
            w[11] * z[4],
        ]
    }

    /// The turbulence (north, east, down) of the filter state `x`.
    pub fn output(&self, x: &[f64; 5]) -> [f64; 3] {
        let u = self.u[2] * x[0];
        let v = self.vw[0][8] * x[1] + self.vw[0][9] * x[2];
        let w = self.vw[1][8] * x[3] + self.vw[1][9] * x[4];
        let [c, s] = self.heading;
        [u * c - v * s, u * s + v * c, w]
    }

    /// Advance the filter state by one step with the normals `z`.
    pub fn advance(&self, x: &mut [f64; 5], z: &[f64; 5]) {
        x[0] = self.u[0] * x[0] + self.u[1] * z[0];
        for (c, f) in self.vw.iter().enumerate() {
            let (a, b) = (x[1 + 2 * c], x[2 + 2 * c]);
            let (z1, z2) = (z[1 + 2 * c], z[2 + 2 * c]);
            x[1 + 2 * c] = f[0] * a + f[1] * b + f[4] * z1;
            x[2 + 2 * c] = f[2] * a + f[3] * b + (f[6] * z1 + f[7] * z2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filters_keep_the_stationary_variance() {
        // P_{k+1} = A_d P A_dᵀ + Q_d must equal P_∞ (exact discretization of a stationary process).
        let t = Dryden::low_altitude(Dryden::intensity("moderate").unwrap(), 50.0, None).unwrap();
        let f = Filters::new(&t, &[5.0, 0.0, 0.0], 1.0, 0.01).unwrap();
        for c in 0..2 {
            let v = &f.vw[c];
            let ad = Matrix2::new(v[0], v[1], v[2], v[3]);
            let l = Matrix2::new(v[4], v[5], v[6], v[7]);
            let p = Matrix2::new(v[10] * v[10], 0.0, 0.0, v[11] * v[11]);
            let next = ad * p * ad.transpose() + l * l.transpose();
            assert!((next - p).abs().max() < 1e-12 * p.abs().max(), "{next} {p}");
            // output variance σ²
            let cvec = nalgebra::Vector2::new(v[8], v[9]);
            let var = (cvec.transpose() * p * cvec)[(0, 0)];
            assert!((var / (t.sigma[1 + c] * t.sigma[1 + c]) - 1.0).abs() < 1e-12);
        }
        let [ad, ld, c, li] = f.u;
        assert!(((ad * ad * li * li + ld * ld) / (li * li) - 1.0).abs() < 1e-13);
        assert!((c * c * li * li / (t.sigma[0] * t.sigma[0]) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn long_steps_keep_the_variance() {
        // a dt = 1000: the halving keeps the exact discretization (P stays stationary)
        let t = Dryden {
            sigma: [1.0; 3],
            length: [1.0; 3],
            airspeed: Some(100.0),
        };
        let f = Filters::new(&t, &[0.0; 3], 1.0, 10.0).unwrap();
        let v = &f.vw[0];
        let ad = Matrix2::new(v[0], v[1], v[2], v[3]);
        let l = Matrix2::new(v[4], v[5], v[6], v[7]);
        let p = Matrix2::new(v[10] * v[10], 0.0, 0.0, v[11] * v[11]);
        let next = ad * p * ad.transpose() + l * l.transpose();
        assert!((next - p).abs().max() < 1e-9 * p.abs().max(), "{next} {p}");
        let tiny = Dryden {
            length: [1e-300; 3],
            ..t
        };
        assert!(Filters::new(&tiny, &[0.0; 3], 1.0, 0.01)
            .unwrap_err()
            .to_string()
            .starts_with("wind.turbulence.length: "));
    }

    #[test]
    fn gust_shape_and_checks() {
        let g = Gust {
            amplitude: 4.0,
            direction: [0.0, 2.0, 0.0],
            start: 1.0,
            length: 2.0,
        };
        assert_eq!(g.at(0.5), [0.0; 3]);
        assert!((g.at(2.0)[1] - 4.0).abs() < 1e-15);
        assert!(g.at(1.5)[1] > 1.99 && g.at(1.5)[1] < 2.01);
        let bad = Gust { length: 0.0, ..g };
        assert!(bad
            .validate("g")
            .unwrap_err()
            .to_string()
            .starts_with("g.length: "));
        assert!(Dryden::intensity("gale").is_err());
        let w = Wind {
            turbulence: Some(Dryden::low_altitude(5.0, 10.0, None).unwrap()),
            ..Wind::default()
        };
        assert!(w
            .validate()
            .unwrap_err()
            .to_string()
            .starts_with("wind.turbulence.airspeed: "));
    }
}
