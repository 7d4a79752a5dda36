//! The analytic Jacobian of the rigid body, with the effects that are on: drag (at any
//! state, in a given wind), angular damping, and lagged motors (16 states: the produced
//! forces, `Ḟ = (F_c − F) / τ`).

use super::{sincos, wrench, SINGULAR_COS};
use crate::error::{Error, Result};
use crate::kernel::vehicle::Vehicle;
use crate::params::QuadParams;
use nalgebra::{DMatrix, Matrix3};

/// Analytic Jacobian (A = ∂f/∂x, 12 × 12; B = ∂f/∂u, 12 × 4) at `(x_eq, f_eq)` with respect to the
/// rotor forces (clipping ignored: the smooth model). `B = B_wrench · M`. At hover (state 0,
/// all F = m g / 4) this is exactly the linear 6DOF model with rotor inputs (`model_6dof(p, Rotor)`).
/// Errors: non-finite input, or `|cos θ| < SINGULAR_COS` (names `"x_eq"` / `"f_eq"`). With
/// effects on, see [`linearize_effects`] (this is it in still air, at the 12 states given).
pub fn linearize(
    p: &QuadParams,
    x_eq: &[f64; 12],
    f_eq: &[f64; 4],
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    linearize_effects(p, x_eq, f_eq, false, &[0.0; 3])
}

/// Analytic Jacobian with respect to the wrench `[T, τx, τy, τz]` (B is 12 × 4, B_U of the
/// linear model is this B at hover: only T enters as `T − m g`, with the same derivative).
pub fn linearize_wrench(
    p: &QuadParams,
    x_eq: &[f64; 12],
    w_eq: &[f64; 4],
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    linearize_effects(p, x_eq, w_eq, true, &[0.0; 3])
}

/// The Jacobian with the vehicle's effects at `x_eq` (12 states, or 16 with lagged motors; 12
/// with motors: the produced forces equal the command) under the input `u_eq` (rotor forces,
/// or with `wrench_inputs` the wrench) in the wind `wind`. Drag adds `∂F_drag/∂(v, φ, θ, ψ) / m`
/// to the velocity rows, angular damping `−k_ω / I` to the rate rows; lagged motors make the
/// model 16 × 16 with the inputs entering through the motors (`B = [0; N / τ]`, N = I for rotor
/// inputs, M⁻¹ for wrench inputs).
pub fn linearize_effects(
    p: &QuadParams,
    x_eq: &[f64],
    u_eq: &[f64; 4],
    wrench_inputs: bool,
    wind: &[f64; 3],
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let plant = Vehicle::new(p)?;
    let fx = plant.effects;
    let motors = fx.has_motors();
    let n = if motors { 16 } else { 12 };
    if !(x_eq.len() == 12 || x_eq.len() == n) {
        return Err(Error::value(
            "x_eq",
            format!("must have {n} states (or 12), got {}", x_eq.len()),
        ));
    }
    crate::validate::all_finite("x_eq", x_eq)?;
    crate::validate::all_finite(if wrench_inputs { "w_eq" } else { "f_eq" }, u_eq)?;
    crate::validate::all_finite("wind", wind)?;
    let x: [f64; 12] = std::array::from_fn(|j| x_eq[j]);
    let m = DMatrix::from_fn(4, 4, |i, j| plant.mixer[i][j]);
    let minv = DMatrix::from_fn(4, 4, |i, j| plant.mixer_inv[i][j]);
    // The wrench acting at the equilibrium: of the produced forces with motors.
    let w = if motors && x_eq.len() == 16 {
        wrench(&plant, &[x_eq[12], x_eq[13], x_eq[14], x_eq[15]])
    } else if wrench_inputs {
        *u_eq
    } else {
        wrench(&plant, u_eq)
    };
    let (mut a12, bw) = jacobian(&plant, &x, &w)?;
    if fx.has_drag() {
        add_drag(&plant, &x, wind, &mut a12);
    }
    if !motors {
        let b = if wrench_inputs { bw } else { bw * m };
        return Ok((a12, b));
    }
    let tau = fx.motor_tau;
    let mut a = DMatrix::zeros(16, 16);
    a.view_mut((0, 0), (12, 12)).copy_from(&a12);
    a.view_mut((0, 12), (12, 4)).copy_from(&(&bw * &m));
    let mut b = DMatrix::zeros(16, 4);
    for i in 0..4 {
        a[(12 + i, 12 + i)] = -1.0 / tau;
    }
    let nmat = if wrench_inputs {
        minv
    } else {
        DMatrix::identity(4, 4)
    };
    b.view_mut((12, 0), (4, 4)).copy_from(&(nmat / tau));
    Ok((a, b))
}

/// Add the drag and angular damping terms of the Jacobian at `x` in the wind `wind`.
fn add_drag(plant: &Vehicle, x: &[f64; 12], wind: &[f64; 3], a: &mut DMatrix<f64>) {
    let fx = plant.effects;
    let im = plant.inv_mass;
    let (sf, cf) = (x[6].sin(), x[6].cos());
    let (st, ct) = (x[7].sin(), x[7].cos());
    let (ss, cs) = (x[8].sin(), x[8].cos());
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cf, -sf, 0.0, sf, cf);
    let ry = Matrix3::new(ct, 0.0, st, 0.0, 1.0, 0.0, -st, 0.0, ct);
    let rz = Matrix3::new(cs, -ss, 0.0, ss, cs, 0.0, 0.0, 0.0, 1.0);
    let drx = Matrix3::new(0.0, 0.0, 0.0, 0.0, -sf, -cf, 0.0, cf, -sf);
    let dry = Matrix3::new(-st, 0.0, ct, 0.0, 0.0, 0.0, -ct, 0.0, -st);
    let drz = Matrix3::new(-ss, -cs, 0.0, cs, -ss, 0.0, 0.0, 0.0, 0.0);
    let r = rz * ry * rx;
    let dr = [rz * ry * drx, rz * dry * rx, drz * ry * rx];
    let d = Matrix3::from_diagonal(&nalgebra::Vector3::new(fx.drag[0], fx.drag[1], fx.drag[2]));
    let rel = nalgebra::Vector3::new(x[3] - wind[0], x[4] - wind[1], x[5] - wind[2]);
    let speed = rel.norm();
    // ∂/∂v: −R D Rᵀ − c (|v| I + v vᵀ / |v|), all over m.
    let mut dv = -(r * d * r.transpose());
    if speed > 0.0 {
        dv -= (Matrix3::identity() * speed + rel * rel.transpose() / speed) * fx.drag_quadratic;
    }
    for i in 0..3 {
        for j in 0..3 {
            a[(3 + i, 3 + j)] += dv[(i, j)] * im;
        }
    }
    // ∂/∂(φ, θ, ψ): −(R_a D Rᵀ + R D R_aᵀ) v_rel / m.
    for (c, ra) in dr.iter().enumerate() {
        let col = -(ra * d * r.transpose() + r * d * ra.transpose()) * rel;
        for i in 0..3 {
            a[(3 + i, 6 + c)] += col[i] * im;
        }
    }
    for j in 0..3 {
        a[(9 + j, 9 + j)] -= fx.angular_drag[j] * plant.inv_inertia[j];
    }
}

fn jacobian(plant: &Vehicle, x: &[f64; 12], w: &[f64; 4]) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    crate::validate::all_finite("x_eq", x)?;
    let (sf, cf) = sincos(x[6]);
    let (st, ct) = sincos(x[7]);
    let (ss, cs) = sincos(x[8]);
    if !(ct.abs() >= SINGULAR_COS) {
        return Err(Error::value(
            "x_eq",
            format!(
                "pitch θ = {} is at the Euler-angle singularity (|cos θ| < {SINGULAR_COS})",
                x[7]
            ),
        ));
    }
    let a = rigid_a(plant, x, w[0]);
    let am = DMatrix::from_fn(12, 12, |i, j| a[i][j]);
    let mut bm = DMatrix::zeros(12, 4);
    // v̇ = g e3 − a c3, c3 = R e3.
    let c3 = [cs * st * cf + ss * sf, ss * st * cf - cs * sf, ct * cf];
    for i in 0..3 {
        bm[(3 + i, 0)] = -c3[i] * plant.inv_mass;
    }
    let [ix, iy, iz] = plant.inv_inertia;
    bm[(9, 1)] = ix;
    bm[(10, 2)] = iy;
    bm[(11, 3)] = iz;
    Ok((am, bm))
}

/// The rigid body's ∂f/∂x (12 × 12, row-major) at `x` under the total thrust `thrust` (the
/// torques do not enter it), without the singularity check: the Jacobian of [`linearize`] and
/// of the extended Kalman filter's covariance prediction.
pub(crate) fn rigid_a(plant: &Vehicle, x: &[f64; 12], thrust: f64) -> [[f64; 12]; 12] {
    let (sf, cf) = sincos(x[6]);
    let (st, ct) = sincos(x[7]);
    let (ss, cs) = sincos(x[8]);
    let (p, q, r) = (x[9], x[10], x[11]);
    let a = thrust * plant.inv_mass;
    let mut am = [[0.0; 12]; 12];
    for i in 0..3 {
        am[i][i + 3] = 1.0;
    }
    // v̇ = g e3 − a c3, c3 = R e3.
    let dphi = [-cs * st * sf + ss * cf, -ss * st * sf - cs * cf, -ct * sf];
    let dth = [cs * ct * cf, ss * ct * cf, -st * cf];
    let dpsi = [-ss * st * cf + cs * sf, cs * st * cf + ss * sf, 0.0];
    for i in 0..3 {
        am[3 + i][6] = -a * dphi[i];
        am[3 + i][7] = -a * dth[i];
        am[3 + i][8] = -a * dpsi[i];
    }
    // Euler kinematics.
    let u = sf * q + cf * r;
    let v = cf * q - sf * r;
    let tt = st / ct;
    let ic = 1.0 / ct;
    am[6][6] = tt * v;
    am[6][7] = u * ic * ic;
    am[6][9] = 1.0;
    am[6][10] = tt * sf;
    am[6][11] = tt * cf;
    am[7][6] = -u;
    am[7][10] = cf;
    am[7][11] = -sf;
    am[8][6] = v * ic;
    am[8][7] = u * st * ic * ic;
    am[8][10] = sf * ic;
    am[8][11] = cf * ic;
    // Euler's equations.
    let [ix, iy, iz] = plant.inv_inertia;
    let [g0, g1, g2] = plant.gyro;
    am[9][10] = -g0 * r * ix;
    am[9][11] = -g0 * q * ix;
    am[10][9] = -g1 * r * iy;
    am[10][11] = -g1 * p * iy;
    am[11][9] = -g2 * q * iz;
    am[11][10] = -g2 * p * iz;
    am
}
