//! The plants a block can fly: the Newton–Euler rigid body and the paper's linear 6DOF model.
//!
//! A plant gives the state derivative under a wrench `[T, τx, τy, τz]` held over a stage, plus
//! an optional extra world-frame acceleration (disturbances), and a per-lane regularity value
//! that the step uses to detect a singular attitude (cos θ for the rigid body; 1 for the linear
//! model, which has no singularity). Plants are zero-sized types: the kernel is monomorphized
//! per plant, so a plant piece costs nothing where it is not used.
//!
//! State (12): `[x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r]`, NED, ZYX Euler angles; the rigid body's
//! last three are body rates, the linear model's the Euler rates (equal at hover with ψ = 0).

use super::lanes::Lanes;
use super::sincos::sincos_lanes;
use super::vehicle::VehicleLanes;

/// The state of a block: 12 components, each one lane per run.
pub type State<const W: usize> = [Lanes<W>; 12];

/// A plant: the derivative the RK4 step integrates.
pub trait Plant<const W: usize>: Copy {
    /// ẋ at `x` under the wrench `w` (and `extra`, a world-frame acceleration added to v̇, and
    /// `wind`, the air's world velocity, felt through drag by the plants with effects), and
    /// the regularity of `x` (a value whose magnitude below [`super::step::SINGULAR_COS`], or
    /// whose sign change within a step, marks the step singular).
    fn derivative(
        &self,
        v: &VehicleLanes<W>,
        x: &State<W>,
        w: &[Lanes<W>; 4],
        extra: Option<&[Lanes<W>; 3]>,
        wind: &[Lanes<W>; 3],
    ) -> (State<W>, Lanes<W>);

    /// The regularity of a new state (checked with those of the four stages).
    fn regularity(&self, x: &State<W>) -> Lanes<W>;

    /// Per lane: did the step from `x` to `xn` move too far to be checked (the rigid body: the
    /// pitch moved by more than π/2, so it may have crossed ±π/2 with every check on one side)?
    #[inline(always)]
    fn leaps(&self, _x: &State<W>, _xn: &State<W>) -> [bool; W] {
        [false; W]
    }
}

/// The Newton–Euler rigid body:
///
/// ```text
/// ṗos = v
/// v̇   = [0, 0, g] − (T/m) R(φ,θ,ψ) e3,          R = Rz(ψ) Ry(θ) Rx(φ)
/// φ̇   = p + tan θ (sin φ q + cos φ r),  θ̇ = cos φ q − sin φ r,  ψ̇ = (sin φ q + cos φ r) / cos θ
/// ω̇   = I⁻¹ (τ − ω × I ω),                        I = diag(Ix, Iy, Iz)
/// ```
#[derive(Debug, Clone, Copy, Default)]
pub struct RigidBody;

impl<const W: usize> Plant<W> for RigidBody {
    #[inline(always)]
    fn derivative(
        &self,
        v: &VehicleLanes<W>,
        x: &State<W>,
        w: &[Lanes<W>; 4],
        extra: Option<&[Lanes<W>; 3]>,
        _wind: &[Lanes<W>; 3],
    ) -> (State<W>, Lanes<W>) {
        with_extra(rigid_derivative(v, x, w), extra)
    }

    #[inline(always)]
    fn regularity(&self, x: &State<W>) -> Lanes<W> {
        sincos_lanes(x[7]).1
    }

    #[inline(always)]
    fn leaps(&self, x: &State<W>, xn: &State<W>) -> [bool; W] {
        let mut out = [false; W];
        for i in 0..W {
            out[i] = !((xn[7].0[i] - x[7].0[i]).abs() <= std::f64::consts::FRAC_PI_2);
        }
        out
    }
}

/// A derivative with the extra world-frame acceleration (if any) added to v̇.
#[inline(always)]
fn with_extra<const W: usize>(
    (mut d, c): (State<W>, Lanes<W>),
    extra: Option<&[Lanes<W>; 3]>,
) -> (State<W>, Lanes<W>) {
    if let Some(acc) = extra {
        for j in 0..3 {
            d[3 + j] = d[3 + j] + acc[j];
        }
    }
    (d, c)
}

/// The rigid body's derivative under a wrench, and cos θ (for the singularity test).
#[inline(always)]
pub fn rigid_derivative<const W: usize>(
    pl: &VehicleLanes<W>,
    x: &State<W>,
    w: &[Lanes<W>; 4],
) -> (State<W>, Lanes<W>) {
    rigid_core::<W, false>(pl, x, w, &[Lanes::splat(0.0); 3])
}

/// The rigid body's derivative; with `AERO` also the drag and damping of its lanes in the
/// wind `wind` (sharing the attitude's sines and cosines). Without, exactly the ideal body.
#[inline(always)]
fn rigid_core<const W: usize, const AERO: bool>(
    pl: &VehicleLanes<W>,
    x: &State<W>,
    w: &[Lanes<W>; 4],
    wind: &[Lanes<W>; 3],
) -> (State<W>, Lanes<W>) {
    let (sf, cf) = sincos_lanes(x[6]);
    let (st, ct) = sincos_lanes(x[7]);
    let (ss, cs) = sincos_lanes(x[8]);
    let (p, q, r) = (x[9], x[10], x[11]);
    let a = w[0] * pl.inv_mass;
    let stcf = st * cf;
    let c3x = cs * stcf + ss * sf;
    let c3y = ss * stcf - cs * sf;
    let c3z = ct * cf;
    let u = sf * q + cf * r;
    let dpsi = u / ct;
    let dphi = p + st * dpsi;
    let dtheta = cf * q - sf * r;
    let dp = (w[1] - pl.gyro[0] * q * r) * pl.inv_inertia[0];
    let dq = (w[2] - pl.gyro[1] * r * p) * pl.inv_inertia[1];
    let dr = (w[3] - pl.gyro[2] * p * q) * pl.inv_inertia[2];
    let mut d = [
        x[3],
        x[4],
        x[5],
        -(a * c3x),
        -(a * c3y),
        pl.g - a * c3z,
        dphi,
        dtheta,
        dpsi,
        dp,
        dq,
        dr,
    ];
    if AERO {
        let fx = &pl.fx;
        // R = Rz(ψ) Ry(θ) Rx(φ), row-major (its last column is c3).
        let r = [
            [ct * cs, sf * st * cs - cf * ss, c3x],
            [ct * ss, sf * st * ss + cf * cs, c3y],
            [-st, sf * ct, c3z],
        ];
        let rel = [x[3] - wind[0], x[4] - wind[1], x[5] - wind[2]];
        let mut vb = [Lanes::splat(0.0); 3];
        for j in 0..3 {
            vb[j] = (r[0][j] * rel[0] + r[1][j] * rel[1]) + r[2][j] * rel[2];
            vb[j] = fx.drag[j] * vb[j];
        }
        if fx.quadratic {
            let mut speed = (rel[0] * rel[0] + rel[1] * rel[1]) + rel[2] * rel[2];
            for i in 0..W {
                speed.0[i] = speed.0[i].sqrt();
            }
            let quad = fx.drag_quadratic * speed;
            for i in 0..3 {
                let rot = (r[i][0] * vb[0] + r[i][1] * vb[1]) + r[i][2] * vb[2];
                d[3 + i] = d[3 + i] - (rot + quad * rel[i]);
            }
        } else {
            for i in 0..3 {
                let rot = (r[i][0] * vb[0] + r[i][1] * vb[1]) + r[i][2] * vb[2];
                d[3 + i] = d[3 + i] - rot;
            }
        }
        for j in 0..3 {
            d[9 + j] = d[9 + j] - fx.angular_drag[j] * x[9 + j] * pl.inv_inertia[j];
        }
    }
    (d, ct)
}

/// The paper's (corrected) linear 6DOF model of the flown vehicle, driven by the wrench:
/// ẋ = A x + B_U (w − [m g, 0, 0, 0]), written out as its non-zero terms (`z̈ = g − T/m`, with
/// the vehicle's exact 1/m). Its Jacobian is `model_6dof(p)` exactly (a test checks it). The
/// extra acceleration is always added (zero when there is none).
#[derive(Debug, Clone, Copy, Default)]
pub struct Linear6;

impl<const W: usize> Plant<W> for Linear6 {
    #[inline(always)]
    fn derivative(
        &self,
        pl: &VehicleLanes<W>,
        x: &State<W>,
        w: &[Lanes<W>; 4],
        extra: Option<&[Lanes<W>; 3]>,
        _wind: &[Lanes<W>; 3],
    ) -> (State<W>, Lanes<W>) {
        let zero = [Lanes::splat(0.0); 3];
        let acc = extra.unwrap_or(&zero);
        let mut d = [
            x[3],
            x[4],
            x[5],
            -(pl.g * x[7]),
            pl.g * x[6],
            pl.g - w[0] * pl.inv_mass,
            x[9],
            x[10],
            x[11],
            w[1] * pl.inv_inertia[0],
            w[2] * pl.inv_inertia[1],
            w[3] * pl.inv_inertia[2],
        ];
        for j in 0..3 {
            d[3 + j] = d[3 + j] + acc[j];
        }
        (d, Lanes::splat(1.0))
    }

    #[inline(always)]
    fn regularity(&self, _: &State<W>) -> Lanes<W> {
        Lanes::splat(1.0)
    }
}

/// The rigid body with the vehicle effects of its lanes: rotor drag `−R diag(k) Rᵀ v_rel`,
/// parasitic drag `−c |v_rel| v_rel` (v_rel = v − wind) and angular damping `−k_ω ∘ ω`
/// (`docs/effects.md`). Zero coefficients make it the rigid body up to the rounding of the
/// added zeros.
#[derive(Debug, Clone, Copy, Default)]
pub struct RigidAero;

impl<const W: usize> Plant<W> for RigidAero {
    #[inline(always)]
    fn derivative(
        &self,
        pl: &VehicleLanes<W>,
        x: &State<W>,
        w: &[Lanes<W>; 4],
        extra: Option<&[Lanes<W>; 3]>,
        wind: &[Lanes<W>; 3],
    ) -> (State<W>, Lanes<W>) {
        with_extra(rigid_core::<W, true>(pl, x, w, wind), extra)
    }

    #[inline(always)]
    fn regularity(&self, x: &State<W>) -> Lanes<W> {
        <RigidBody as Plant<W>>::regularity(&RigidBody, x)
    }

    #[inline(always)]
    fn leaps(&self, x: &State<W>, xn: &State<W>) -> [bool; W] {
        <RigidBody as Plant<W>>::leaps(&RigidBody, x, xn)
    }
}

/// The linear 6DOF plant with the linear forms of the effects (R = I, no quadratic drag):
/// `v̇ −= diag(k) (v − wind) / m`, rate rows `−= k_ω ∘ (ṗ, q̇, ṙ) / I` (`docs/effects.md`).
#[derive(Debug, Clone, Copy, Default)]
pub struct LinearAero;

impl<const W: usize> Plant<W> for LinearAero {
    #[inline(always)]
    fn derivative(
        &self,
        pl: &VehicleLanes<W>,
        x: &State<W>,
        w: &[Lanes<W>; 4],
        extra: Option<&[Lanes<W>; 3]>,
        wind: &[Lanes<W>; 3],
    ) -> (State<W>, Lanes<W>) {
        let (mut d, c) = Linear6.derivative(pl, x, w, extra, wind);
        for j in 0..3 {
            d[3 + j] = d[3 + j] - pl.fx.drag[j] * (x[3 + j] - wind[j]);
            d[9 + j] = d[9 + j] - pl.fx.angular_drag[j] * x[9 + j] * pl.inv_inertia[j];
        }
        (d, c)
    }

    #[inline(always)]
    fn regularity(&self, _: &State<W>) -> Lanes<W> {
        Lanes::splat(1.0)
    }
}
