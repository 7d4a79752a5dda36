//! Differential flatness of the rigid body with rotor drag and angular damping: the state,
//! wrench, rotation and angular acceleration from the flat outputs (`docs/trajectory.md`; the
//! NumPy reference is `python/quadrs/reference/flatness.py`, written independently).
//!
//! Model (NED, `R = Rz(ψ) Ry(θ) Rx(φ)` body to world with columns `x_B, y_B, z_B`, thrust along
//! `−z_B`): `m v' = m g e3 − T z_B − R diag(k) Rᵀ v`, `I ω' = τ − ω × I ω − k_ω ∘ ω`. With
//! `f = m (g e3 − a)` and `α = f − kx v`, `β = f − ky v`, `γ = f − kz v` the force balance on
//! the body axes is `x_B·α = 0`, `y_B·β = 0`, `T = z_B·γ` (Faessler, Franchi and Scaramuzza,
//! RA-L 2018), so `x_B ∝ y_C × α`, `y_B ∝ β × x_B`, `z_B = x_B × y_B`. The body rates solve the
//! time derivative of the three constraints (`G ω = h`), the angular acceleration its second
//! derivative, and `τ = I ω' + ω × I ω + k_ω ∘ ω`.

use super::Flat;
use crate::effects::Effects;
use crate::error::{Error, Result};
use crate::params::QuadParams;

/// The rigid body flying some flat outputs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlatState {
    /// `[x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r]` (the nonlinear model's state).
    pub state: [f64; 12],
    /// `[T, τx, τy, τz]`: total thrust (N) and body torques (N m).
    pub wrench: [f64; 4],
    /// R body to world, row-major (`rotation[i][j]`; its columns are `x_B, y_B, z_B`).
    pub rotation: [[f64; 3]; 3],
    /// `[p', q', r']`.
    pub angular_acceleration: [f64; 3],
}

type V3 = [f64; 3];

#[inline(always)]
fn dot(a: &V3, b: &V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline(always)]
fn cross(a: &V3, b: &V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// `a x + b y` (element-wise with scalars a, b).
#[inline(always)]
fn lin(a: f64, x: &V3, b: f64, y: &V3) -> V3 {
    [
        a * x[0] + b * y[0],
        a * x[1] + b * y[1],
        a * x[2] + b * y[2],
    ]
}

/// `v / |v|`, or the singular-thrust error when `|v|` is not above `1e-12 · scale`.
#[inline(always)]
fn unit(v: V3, scale: f64) -> Result<V3> {
    let n = dot(&v, &v).sqrt();
    if !(n > 1e-12 * scale) {
        return Err(Error::value(
            "acc",
            "the thrust direction is undefined (free fall, or drag cancelling gravity and \
             acceleration): the flatness map is singular there",
        ));
    }
    Ok([v[0] / n, v[1] / n, v[2] / n])
}

/// Solve the 3 × 3 system `g x = h` by Gaussian elimination with partial pivoting.
#[inline(always)]
fn solve3(g: &[[f64; 3]; 3], h: &V3) -> V3 {
    let mut a = *g;
    let mut b = *h;
    for k in 0..3 {
        let mut p = k;
        for i in k + 1..3 {
            if a[i][k].abs() > a[p][k].abs() {
                p = i;
            }
        }
        a.swap(k, p);
        b.swap(k, p);
        for i in k + 1..3 {
            let l = a[i][k] / a[k][k];
            for c in k + 1..3 {
                a[i][c] -= l * a[k][c];
            }
            b[i] -= l * b[k];
        }
    }
    let mut x = [0.0; 3];
    for k in (0..3).rev() {
        let mut s = b[k];
        for c in k + 1..3 {
            s -= a[k][c] * x[c];
        }
        x[k] = s / a[k][k];
    }
    x
}

/// The state, wrench, rotation and angular acceleration of the vehicle `params` flying `flat`,
/// with the rotor drag `drag.drag` and the angular damping `drag.angular_drag` (pass
/// `&params.effects`, or `&Effects::NONE` for the rigid body; quadratic drag and motor lag are
/// not part of the map). Exact for that model. Errors naming `acc` where it is singular: no
/// thrust direction (`y_C × α = 0` or `β × x_B = 0`, e.g. free fall) or `G` singular (roll at
/// ±90°). No allocation.
pub fn flat_to_state(flat: &Flat, params: &QuadParams, drag: &Effects) -> Result<FlatState> {
    let (m, g) = (params.mass, params.g);
    let inertia = params.inertia;
    let k = drag.drag;
    let (v, a, j, s) = (&flat.vel, &flat.acc, &flat.jerk, &flat.snap);
    let (psi, dpsi, ddpsi) = (flat.yaw, flat.yaw_rate, flat.yaw_acc);

    let f = [m * (0.0 - a[0]), m * (0.0 - a[1]), m * (g - a[2])];
    let alpha = lin(1.0, &f, -k[0], v);
    let beta = lin(1.0, &f, -k[1], v);
    let gamma = lin(1.0, &f, -k[2], v);
    let dalpha = lin(-m, j, -k[0], a);
    let dbeta = lin(-m, j, -k[1], a);
    let ddalpha = lin(-m, s, -k[0], j);
    let ddbeta = lin(-m, s, -k[1], j);

    let (sp, cp) = psi.sin_cos();
    let xc = [cp, sp, 0.0];
    let yc = [-sp, cp, 0.0];

    let scale = m * g;
    let xb = unit(cross(&yc, &alpha), scale)?;
    let yb = unit(cross(&beta, &xb), scale)?;
    let zb = cross(&xb, &yb);
    let rot = [
        [xb[0], yb[0], zb[0]],
        [xb[1], yb[1], zb[1]],
        [xb[2], yb[2], zb[2]],
    ];
    let thrust = dot(&zb, &gamma);
    let phi = rot[2][1].atan2(rot[2][2]);
    let theta = (-rot[2][0]).atan2(rot[0][0].hypot(rot[1][0]));

    // body rates: G w = h
    let (a_y, a_z) = (dot(&yb, &alpha), dot(&zb, &alpha));
    let (b_x, b_z) = (dot(&xb, &beta), dot(&zb, &beta));
    let (zc, ycc) = (dot(&zb, &yc), dot(&yb, &yc));
    let gm = [[0.0, -a_z, a_y], [b_z, 0.0, -b_x], [0.0, -zc, ycc]];
    let h = [-dot(&xb, &dalpha), -dot(&yb, &dbeta), dpsi * dot(&xb, &xc)];
    let det = -b_z * (-a_z * ycc + a_y * zc);
    if !(det.abs() > 1e-12 * scale * scale) {
        return Err(Error::value(
            "acc",
            "the body rates are undefined (roll at +-90 degrees or no thrust component): the \
             flatness map is singular there",
        ));
    }
    let w = solve3(&gm, &h);
    let [p, q, r] = w;

    // angular acceleration: G w' = h' − G' w, from the axis derivatives
    let dxb = lin(r, &yb, -q, &zb);
    let dyb = lin(-r, &xb, p, &zb);
    let dzb = lin(q, &xb, -p, &yb);
    let dyc = [-dpsi * xc[0], -dpsi * xc[1], -dpsi * xc[2]];
    let dxc = [dpsi * yc[0], dpsi * yc[1], dpsi * yc[2]];
    let dg = [
        [
            0.0,
            -(dot(&dzb, &alpha) + dot(&zb, &dalpha)),
            dot(&dyb, &alpha) + dot(&yb, &dalpha),
        ],
        [
            dot(&dzb, &beta) + dot(&zb, &dbeta),
            0.0,
            -(dot(&dxb, &beta) + dot(&xb, &dbeta)),
        ],
        [
            0.0,
            -(dot(&dzb, &yc) + dot(&zb, &dyc)),
            dot(&dyb, &yc) + dot(&yb, &dyc),
        ],
    ];
    let dh = [
        -(dot(&dxb, &dalpha) + dot(&xb, &ddalpha)),
        -(dot(&dyb, &dbeta) + dot(&yb, &ddbeta)),
        ddpsi * dot(&xb, &xc) + dpsi * (dot(&dxb, &xc) + dot(&xb, &dxc)),
    ];
    let rhs = [
        dh[0] - dot(&dg[0], &w),
        dh[1] - dot(&dg[1], &w),
        dh[2] - dot(&dg[2], &w),
    ];
    let dw = solve3(&gm, &rhs);
    let iw = [inertia[0] * p, inertia[1] * q, inertia[2] * r];
    let gyro = cross(&w, &iw);
    let kw = drag.angular_drag;
    let tau: V3 = std::array::from_fn(|i| inertia[i] * dw[i] + gyro[i] + kw[i] * w[i]);

    let pos = flat.pos;
    Ok(FlatState {
        state: [
            pos[0], pos[1], pos[2], v[0], v[1], v[2], phi, theta, psi, p, q, r,
        ],
        wrench: [thrust, tau[0], tau[1], tau[2]],
        rotation: rot,
        angular_acceleration: dw,
    })
}
