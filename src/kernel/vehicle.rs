//! The vehicle: per-vehicle constants precomputed from [`QuadParams`], their lane form, the
//! mixer and rotor-force clipping.

use super::lanes::{Flags, Lanes};
use crate::effects::Effects;
use crate::error::Result;
use crate::params::QuadParams;

/// Per-vehicle constants of the model, precomputed from [`QuadParams`] (cheap to build: a few
/// divisions). The closed loop and Monte Carlo build one per dispersed vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    /// Mass m, kg.
    pub mass: f64,
    /// 1/m, nudged by at most a few ulps so that `(mass · g) · inv_mass == g` exactly.
    pub inv_mass: f64,
    /// (Ix, Iy, Iz), kg m².
    pub inertia: [f64; 3],
    /// (1/Ix, 1/Iy, 1/Iz).
    pub inv_inertia: [f64; 3],
    /// Gyroscopic coefficients (Iz − Iy, Ix − Iz, Iy − Ix): `ω × I ω = gyro ∘ (q r, r p, p q)`.
    pub gyro: [f64; 3],
    /// Mixer M, row-major: `[T, τx, τy, τz] = M F`.
    pub mixer: [[f64; 4]; 4],
    /// Gravitational acceleration, m/s².
    pub g: f64,
    /// Upper rotor-force limit, N (`f64::INFINITY` when the parameters set none).
    pub fmax: f64,
    /// Inverse mixer M⁻¹, row-major (wrench inputs of a lagged motor).
    pub mixer_inv: [[f64; 4]; 4],
    /// Hover force of one rotor m g / 4 (the produced forces' default start).
    pub hover_force: f64,
    /// The effect coefficients (motor lag, drag, angular damping).
    pub effects: Effects,
}

impl Vehicle {
    /// Validate `p` and precompute the constants.
    pub fn new(p: &QuadParams) -> Result<Self> {
        p.validate()?;
        Ok(Self::from_valid(p))
    }

    /// Precompute the constants of `p`, which has passed [`QuadParams::validate`].
    pub fn from_valid(p: &QuadParams) -> Self {
        let mg = p.mass * p.g;
        let mut inv_mass = 1.0 / p.mass;
        if mg * inv_mass != p.g {
            let (mut up, mut down) = (inv_mass, inv_mass);
            for _ in 0..8 {
                up = up.next_up();
                down = down.next_down();
                if mg * up == p.g {
                    inv_mass = up;
                    break;
                }
                if mg * down == p.g {
                    inv_mass = down;
                    break;
                }
            }
        }
        let [ix, iy, iz] = p.inertia;
        let m = p.mixer();
        let mi = p.mixer_inverse();
        let mixer: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]));
        let mixer_inv: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| mi[(i, j)]));
        Vehicle {
            mass: p.mass,
            inv_mass,
            inertia: p.inertia,
            inv_inertia: [1.0 / ix, 1.0 / iy, 1.0 / iz],
            gyro: [iz - iy, ix - iz, iy - ix],
            mixer,
            g: p.g,
            fmax: p.max_rotor_force.unwrap_or(f64::INFINITY),
            mixer_inv,
            hover_force: p.hover_force(),
            effects: p.effects,
        }
    }
}

/// The constants of `W`-wide blocks: one [`Vehicle`] per lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleLanes<const W: usize> {
    /// 1/m (nudged, see [`Vehicle::inv_mass`]).
    pub inv_mass: Lanes<W>,
    /// g.
    pub g: Lanes<W>,
    /// (1/Ix, 1/Iy, 1/Iz).
    pub inv_inertia: [Lanes<W>; 3],
    /// (Iz − Iy, Ix − Iz, Iy − Ix).
    pub gyro: [Lanes<W>; 3],
    /// Mixer M, row-major.
    pub mixer: [[Lanes<W>; 4]; 4],
    /// Upper rotor-force limit (`inf`: none).
    pub fmax: Lanes<W>,
    /// The effects' lanes (read only by the plants and motors with effects).
    pub fx: EffectLanes<W>,
}

/// The effect coefficients of `W` vehicles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EffectLanes<const W: usize> {
    /// Motor time constant τ, s.
    pub motor_tau: Lanes<W>,
    /// Rotor drag (kx, ky, kz) / m, per kg.
    pub drag: [Lanes<W>; 3],
    /// Parasitic drag c / m.
    pub drag_quadratic: Lanes<W>,
    /// Angular damping (kp, kq, kr).
    pub angular_drag: [Lanes<W>; 3],
    /// Inverse mixer, row-major.
    pub mixer_inv: [[Lanes<W>; 4]; 4],
    /// Hover force of one rotor.
    pub hover_force: Lanes<W>,
    /// True when some lane has parasitic (quadratic) drag (else its square root is skipped).
    pub quadratic: bool,
}

impl<const W: usize> EffectLanes<W> {
    fn splat(p: &Vehicle) -> Self {
        let s = Lanes::splat;
        let e = &p.effects;
        EffectLanes {
            motor_tau: s(e.motor_tau),
            drag: e.drag.map(|k| s(k * p.inv_mass)),
            drag_quadratic: s(e.drag_quadratic * p.inv_mass),
            angular_drag: e.angular_drag.map(s),
            mixer_inv: p.mixer_inv.map(|r| r.map(s)),
            hover_force: s(p.hover_force),
            quadratic: e.drag_quadratic != 0.0,
        }
    }

    fn set_lane(&mut self, i: usize, p: &Vehicle) {
        let e = &p.effects;
        self.motor_tau.0[i] = e.motor_tau;
        for k in 0..3 {
            self.drag[k].0[i] = e.drag[k] * p.inv_mass;
            self.angular_drag[k].0[i] = e.angular_drag[k];
        }
        self.drag_quadratic.0[i] = e.drag_quadratic * p.inv_mass;
        for r in 0..4 {
            for c in 0..4 {
                self.mixer_inv[r][c].0[i] = p.mixer_inv[r][c];
            }
        }
        self.hover_force.0[i] = p.hover_force;
        self.quadratic |= e.drag_quadratic != 0.0;
    }
}

impl<const W: usize> VehicleLanes<W> {
    /// The same plant in every lane.
    pub fn splat(p: &Vehicle) -> Self {
        let s = Lanes::splat;
        VehicleLanes {
            inv_mass: s(p.inv_mass),
            g: s(p.g),
            inv_inertia: p.inv_inertia.map(s),
            gyro: p.gyro.map(s),
            mixer: p.mixer.map(|r| r.map(s)),
            fmax: s(p.fmax),
            fx: EffectLanes::splat(p),
        }
    }

    /// Put vehicle `p` in lane `i` (for per-run vehicles).
    pub fn set_lane(&mut self, i: usize, p: &Vehicle) {
        self.inv_mass.0[i] = p.inv_mass;
        self.g.0[i] = p.g;
        for k in 0..3 {
            self.inv_inertia[k].0[i] = p.inv_inertia[k];
            self.gyro[k].0[i] = p.gyro[k];
        }
        for r in 0..4 {
            for c in 0..4 {
                self.mixer[r][c].0[i] = p.mixer[r][c];
            }
        }
        self.fmax.0[i] = p.fmax;
        self.fx.set_lane(i, p);
    }
}

/// Mixer: wrench `[T, τx, τy, τz] = M F`, each row summed pairwise `(a0 + a1) + (a2 + a3)`.
#[inline(always)]
pub fn mix_lanes<const W: usize>(pl: &VehicleLanes<W>, f: &[Lanes<W>; 4]) -> [Lanes<W>; 4] {
    let m = &pl.mixer;
    let mut w = [Lanes::splat(0.0); 4];
    for r in 0..4 {
        w[r] = (m[r][0] * f[0] + m[r][1] * f[1]) + (m[r][2] * f[2] + m[r][3] * f[3]);
    }
    w
}

/// Per rotor and lane: was the force clipped (the clipped forces `f` differ from the forces
/// `raw` before clipping; a NaN force is clipped).
#[inline(always)]
pub fn clip_mask<const W: usize>(f: &[Lanes<W>; 4], raw: &[Lanes<W>; 4]) -> [[bool; W]; 4] {
    std::array::from_fn(|r| std::array::from_fn(|i| f[r].0[i] != raw[r].0[i]))
}

/// Clip every rotor force to `[0, fmax]`; the mask says which lanes had any force clipped.
#[inline(always)]
pub fn clip_lanes<const W: usize>(
    pl: &VehicleLanes<W>,
    f: &[Lanes<W>; 4],
) -> ([Lanes<W>; 4], Flags<W>) {
    let mut out = *f;
    let mut sat = [0; W];
    for v in out.iter_mut() {
        for i in 0..W {
            let x = v.0[i];
            let hi = pl.fmax.0[i];
            let y = if x < 0.0 {
                0.0
            } else if x > hi {
                hi
            } else {
                x
            };
            sat[i] |= (y != x) as u64;
            v.0[i] = y;
        }
    }
    (out, sat)
}
