//! Nonlinear Newton–Euler quadcopter model: derivative, RK4, batch propagation and linearization.
//!
//! Frame, signs and ordering follow CONVENTIONS.md (NED, ZYX Euler angles, thrust along body −z).
//! State (12): `[x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r]` (world position, world velocity, Euler
//! angles, body rates). Inputs: rotor forces `[F1, F2, F3, F4]` (N) or the wrench
//! `[T, τx, τy, τz]` (N, N·m), related by the mixer `[T, τ] = M F` of the layout.
//!
//! ```text
//! ṗos = v
//! v̇   = [0, 0, g] − (T/m) R(φ,θ,ψ) e3,          R = Rz(ψ) Ry(θ) Rx(φ)
//! φ̇   = p + tan θ (sin φ q + cos φ r),  θ̇ = cos φ q − sin φ r,  ψ̇ = (sin φ q + cos φ r) / cos θ
//! ω̇   = I⁻¹ (τ − ω × I ω),                        I = diag(Ix, Iy, Iz)
//! ```
//!
//! # Numerics
//!
//! * `T/m` is computed as `T · inv_mass`, where `inv_mass` is `1/m` nudged by at most a few ulps
//!   so that `(m g) · inv_mass == g` exactly: hover (all `F = m g / 4`, thrust summed pairwise
//!   `(F1 + F2) + (F3 + F4)`) is then an exact equilibrium, and zero thrust gives `z̈ = g` exactly.
//! * sin/cos are a branch-free, vectorizable fdlibm/musl-style implementation ([`sincos`]): Cody–Waite
//!   reduction by π/2 with a 119-bit π/2 and an exact two-sum (valid for |x| ≤ 2¹⁹), followed by
//!   the musl `__sin`/`__cos` kernels with the reduction tail. Error ≤ 1 ulp (tested against the
//!   platform libm); arguments beyond 2¹⁹ rad (or non-finite) fall back lane by lane to `f64::sin`/`cos`.
//!   When every lane of a vector is below π/4 in magnitude (the common case in flight) the
//!   reduction is skipped: there it is the identity (n = 0, tail 0), so the bits are the same.
//! * No fused multiply-add is ever used and every operation is lane-local, so results are
//!   bit-identical for any SIMD width, any thread count and any position of a run in a batch:
//!   run i alone equals run i inside a batch of N, and [`rk4_step`] equals the batch kernel.
//!
//! # Singularities and failures
//!
//! A step is *singular* when, in any of the four RK4 stage states or in the new state,
//! `|cos θ| < SINGULAR_COS` (1e-6), or when `cos θ` does not have the same sign in all five of
//! them (θ crossed ±π/2 within the step). A step is *non-finite* when the new state has a NaN or an
//! infinity. In both cases the run is frozen at its last valid state (the state before the step),
//! its status records the 0-based index k of the failing step (the step from `x[k]` to `x[k+1]`),
//! and it is no longer integrated; other runs of the batch are unaffected.
//!
//! # Performance
//!
//! Batch propagation works on structure-of-arrays blocks of [`LANES`] runs (each state component
//! a `[f64; LANES]`), one block per rayon task, the whole time loop of a block in registers / L1.
//! The block kernel is compiled three times (baseline SSE2, AVX2, AVX-512F) and chosen at run time;
//! since no FMA is used, the three give the same bits.

// Lane loops index several arrays with the same lane on purpose (they vectorize), and negated
// comparisons are used for their NaN semantics (NaN must fail the test).
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use crate::error::{alloc_f64, checked_len, Error, Result};
use crate::params::QuadParams;
use crate::threads;
use nalgebra::DMatrix;
use rayon::prelude::*;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// Runs processed together in one SIMD block (8 doubles = one AVX-512 register).
pub const LANES: usize = 8;

/// Threshold of the Euler-kinematics singularity: a step is singular when `|cos θ|` falls below
/// this value in any RK4 stage (|θ ∓ π/2| < 1e-6 rad), or when `cos θ` changes sign in the step.
pub const SINGULAR_COS: f64 = 1e-6;

/// Largest |argument| handled by the polynomial [`sincos`]; beyond it `f64::sin`/`cos` are used.
pub const SINCOS_MAX: f64 = 524288.0; // 2^19

// ---------------------------------------------------------------------------------------------
// Lane vector
// ---------------------------------------------------------------------------------------------

/// A vector of `W` doubles, one per run of a block; all arithmetic is element-wise IEEE.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(transparent)]
pub struct V<const W: usize>(pub [f64; W]);

impl<const W: usize> V<W> {
    /// All lanes equal to `a`.
    #[inline(always)]
    pub fn splat(a: f64) -> Self {
        V([a; W])
    }
}

macro_rules! lane_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const W: usize> $tr for V<W> {
            type Output = V<W>;
            #[inline(always)]
            fn $f(self, o: V<W>) -> V<W> {
                let mut r = self.0;
                for i in 0..W {
                    r[i] = self.0[i] $op o.0[i];
                }
                V(r)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl<const W: usize> Neg for V<W> {
    type Output = V<W>;
    #[inline(always)]
    fn neg(self) -> V<W> {
        let mut r = self.0;
        for v in r.iter_mut() {
            *v = -*v;
        }
        V(r)
    }
}

// ---------------------------------------------------------------------------------------------
// sin / cos
// ---------------------------------------------------------------------------------------------

/// Below this |x| (< π/4, and x · 2/π < 1/2) the reduction by π/2 is the identity.
const SMALL_ANGLE: f64 = 0.785;
const TOINT: f64 = 1.5 / f64::EPSILON; // 1.5 · 2^52: adding and subtracting rounds to an integer
const INVPIO2: f64 = f64::from_bits(0x3FE4_5F30_6DC9_C883); // 2/π
const PIO2_1: f64 = f64::from_bits(0x3FF9_21FB_5440_0000); // first 33 bits of π/2
const PIO2_2: f64 = f64::from_bits(0x3DD0_B461_1A60_0000); // next 33 bits
const PIO2_2T: f64 = f64::from_bits(0x3BA3_198A_2E03_7073); // π/2 − PIO2_1 − PIO2_2
const S1: f64 = f64::from_bits(0xBFC5_5555_5555_5549);
const S2: f64 = f64::from_bits(0x3F81_1111_1110_F8A6);
const S3: f64 = f64::from_bits(0xBF2A_01A0_19C1_61D5);
const S4: f64 = f64::from_bits(0x3EC7_1DE3_57B1_FE7D);
const S5: f64 = f64::from_bits(0xBE5A_E5E6_8A2B_9CEB);
const S6: f64 = f64::from_bits(0x3DE5_D93A_5ACF_D57C);
const C1: f64 = f64::from_bits(0x3FA5_5555_5555_554C);
const C2: f64 = f64::from_bits(0xBF56_C16C_16C1_5177);
const C3: f64 = f64::from_bits(0x3EFA_01A0_19CB_1590);
const C4: f64 = f64::from_bits(0xBE92_7E4F_809C_52AD);
const C5: f64 = f64::from_bits(0x3E21_EE9E_BDB4_B1C4);
const C6: f64 = f64::from_bits(0xBDA8_FAE9_BE88_38D4);

/// musl `__sin(y0, y1, 1)` and `__cos(y0, y1)`: sin and cos of `y0 + y1`, |y0 + y1| ≤ π/4.
#[inline(always)]
fn sincos_kernel(y0: f64, y1: f64) -> (f64, f64) {
    let z = y0 * y0;
    let zz = z * z;
    let rs = S2 + z * (S3 + z * S4) + z * zz * (S5 + z * S6);
    let v = z * y0;
    let sn = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * S1);
    let rc = z * (C1 + z * (C2 + z * C3)) + zz * zz * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let wc = 1.0 - hz;
    let cs = wc + (((1.0 - wc) - hz) + (z * rc - y0 * y1));
    (sn, cs)
}

/// Branch-free polynomial sin and cos, valid for |x| ≤ [`SINCOS_MAX`].
#[inline(always)]
fn sincos_poly(x: f64) -> (f64, f64) {
    // n = round(x · 2/π), quadrant = n mod 4 from the low bits of the biased sum.
    let t = x * INVPIO2 + TOINT;
    let n = t - TOINT;
    let quad = t.to_bits() & 3;
    // x − n π/2 as a double-double (y0, y1): n·PIO2_1 and n·PIO2_2 are exact for |n| < 2^20.
    let r = x - n * PIO2_1;
    let w = n * PIO2_2;
    let s = r - w;
    let bb = s - r;
    let err = (r - (s - bb)) + (-w - bb); // exact: s + err = r − w
    let lo = err - n * PIO2_2T;
    let y0 = s + lo;
    let y1 = lo - (y0 - s);
    let (sn, cs) = sincos_kernel(y0, y1);
    // Quadrant: (sin, cos) = (s, c), (c, −s), (−s, −c), (−c, s).
    let swap = quad & 1 != 0;
    let a = if swap { cs } else { sn };
    let b = if swap { sn } else { cs };
    let sin = f64::from_bits(a.to_bits() ^ ((quad & 2) << 62));
    let cos = f64::from_bits(b.to_bits() ^ (((quad + 1) & 2) << 62));
    (sin, cos)
}

/// sin and cos of every lane (≤ 1 ulp; see the module documentation).
#[inline(always)]
pub fn sincos_lanes<const W: usize>(x: V<W>) -> (V<W>, V<W>) {
    let mut s = [0.0; W];
    let mut c = [0.0; W];
    let mut small = true;
    for i in 0..W {
        small &= x.0[i].abs() <= SMALL_ANGLE;
    }
    if small {
        // For |x| ≤ SMALL_ANGLE the reduction gives n = 0, y0 = x + 0 and y1 = +0 exactly, so
        // skipping it yields the same bits.
        for i in 0..W {
            let (si, ci) = sincos_kernel(x.0[i] + 0.0, 0.0);
            s[i] = si;
            c[i] = ci;
        }
        return (V(s), V(c));
    }
    let mut big = false;
    for i in 0..W {
        let (si, ci) = sincos_poly(x.0[i]);
        s[i] = si;
        c[i] = ci;
        big |= !(x.0[i].abs() <= SINCOS_MAX);
    }
    if big {
        for i in 0..W {
            if !(x.0[i].abs() <= SINCOS_MAX) {
                s[i] = x.0[i].sin();
                c[i] = x.0[i].cos();
            }
        }
    }
    (V(s), V(c))
}

/// sin and cos of one angle, exactly as the model kernels compute them (≤ 1 ulp).
pub fn sincos(x: f64) -> (f64, f64) {
    let (s, c) = sincos_lanes(V([x]));
    (s.0[0], c.0[0])
}

// ---------------------------------------------------------------------------------------------
// Plant
// ---------------------------------------------------------------------------------------------

/// Per-vehicle constants of the model, precomputed from [`QuadParams`] (cheap to build: a few
/// divisions). The closed-loop and Monte Carlo engines build one per dispersed vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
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
}

impl Plant {
    /// Validate `p` and precompute the constants.
    pub fn new(p: &QuadParams) -> Result<Self> {
        p.validate()?;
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
        let mut mixer = [[0.0; 4]; 4];
        for (i, row) in mixer.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = m[(i, j)];
            }
        }
        Ok(Plant {
            mass: p.mass,
            inv_mass,
            inertia: p.inertia,
            inv_inertia: [1.0 / ix, 1.0 / iy, 1.0 / iz],
            gyro: [iz - iy, ix - iz, iy - ix],
            mixer,
            g: p.g,
            fmax: p.max_rotor_force.unwrap_or(f64::INFINITY),
        })
    }
}

/// The constants of [`LANES`]-wide (or `W`-wide) blocks: one [`Plant`] per lane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantLanes<const W: usize> {
    pub(crate) inv_mass: V<W>,
    pub(crate) g: V<W>,
    pub(crate) inv_inertia: [V<W>; 3],
    pub(crate) gyro: [V<W>; 3],
    pub(crate) mixer: [[V<W>; 4]; 4],
    pub(crate) fmax: V<W>,
}

impl<const W: usize> PlantLanes<W> {
    /// The same plant in every lane.
    pub fn splat(p: &Plant) -> Self {
        let s = V::splat;
        PlantLanes {
            inv_mass: s(p.inv_mass),
            g: s(p.g),
            inv_inertia: p.inv_inertia.map(s),
            gyro: p.gyro.map(s),
            mixer: p.mixer.map(|r| r.map(s)),
            fmax: s(p.fmax),
        }
    }

    /// Put plant `p` in lane `i` (for per-run vehicles).
    pub fn set_lane(&mut self, i: usize, p: &Plant) {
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
    }
}

// ---------------------------------------------------------------------------------------------
// Lane kernels (the single source of every result)
// ---------------------------------------------------------------------------------------------

/// Mixer: wrench `[T, τx, τy, τz] = M F`, each row summed pairwise `(a0 + a1) + (a2 + a3)`.
#[inline(always)]
pub fn mix_lanes<const W: usize>(pl: &PlantLanes<W>, f: &[V<W>; 4]) -> [V<W>; 4] {
    let m = &pl.mixer;
    let mut w = [V::splat(0.0); 4];
    for r in 0..4 {
        w[r] = (m[r][0] * f[0] + m[r][1] * f[1]) + (m[r][2] * f[2] + m[r][3] * f[3]);
    }
    w
}

/// Clip every rotor force to `[0, fmax]`; the mask says which lanes had any force clipped.
#[inline(always)]
pub fn clip_lanes<const W: usize>(pl: &PlantLanes<W>, f: &[V<W>; 4]) -> ([V<W>; 4], [bool; W]) {
    let mut out = *f;
    let mut sat = [false; W];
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
            sat[i] |= y != x;
            v.0[i] = y;
        }
    }
    (out, sat)
}

/// State derivative under a wrench, and cos θ (for the singularity test).
#[inline(always)]
pub fn derivative_lanes<const W: usize>(
    pl: &PlantLanes<W>,
    x: &[V<W>; 12],
    w: &[V<W>; 4],
) -> ([V<W>; 12], V<W>) {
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
    (
        [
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
        ],
        ct,
    )
}

/// Outcome of one RK4 step of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepStatus {
    /// The step was taken.
    Ok,
    /// The Euler kinematics were (near-)singular in the step; the state was left unchanged.
    Singular,
    /// The new state would not be finite; the state was left unchanged.
    NonFinite,
}

/// `x + h k`, lane by lane (an RK4 stage state).
#[inline(always)]
pub(crate) fn axpy<const W: usize>(x: &[V<W>; 12], h: V<W>, k: &[V<W>; 12]) -> [V<W>; 12] {
    let mut y = *x;
    for j in 0..12 {
        y[j] = x[j] + h * k[j];
    }
    y
}

/// One classic RK4 step under a wrench held over the step. Returns the new state (not applied)
/// and per lane the status (`Ok`, `Singular`, `NonFinite`; singular takes precedence).
#[inline(always)]
pub fn rk4_lanes<const W: usize>(
    pl: &PlantLanes<W>,
    x: &[V<W>; 12],
    w: &[V<W>; 4],
    dt: f64,
) -> ([V<W>; 12], [StepStatus; W]) {
    rk4_accel(pl, x, w, None, dt)
}

/// [`rk4_lanes`] with an optional extra world-frame acceleration held over the step (added to
/// v̇ in every stage; disturbances).
#[inline(always)]
pub(crate) fn rk4_accel<const W: usize>(
    pl: &PlantLanes<W>,
    x: &[V<W>; 12],
    w: &[V<W>; 4],
    extra: Option<&[V<W>; 3]>,
    dt: f64,
) -> ([V<W>; 12], [StepStatus; W]) {
    // (A function, not a closure: a closure is compiled apart from the SIMD-featured kernel that
    // inlines this function, and would run without its instruction set.)
    #[inline(always)]
    fn deriv<const W: usize>(
        pl: &PlantLanes<W>,
        s: &[V<W>; 12],
        w: &[V<W>; 4],
        extra: Option<&[V<W>; 3]>,
    ) -> ([V<W>; 12], V<W>) {
        let (mut d, c) = derivative_lanes(pl, s, w);
        if let Some(acc) = extra {
            for j in 0..3 {
                d[3 + j] = d[3 + j] + acc[j];
            }
        }
        (d, c)
    }
    let two = V::splat(2.0);
    // The sum ((k1 + 2 k2) + 2 k3) + k4 is accumulated stage by stage (same operation order).
    let (mut k, c1) = deriv(pl, x, w, extra);
    let mut acc = k;
    let mut cos = [c1; 5];
    // Stages 2..4 as a loop that is not unrolled (an opaque trip count): one copy of the stage
    // code keeps the kernel small enough for the CPU's decoded-instruction cache.
    let h = [0.5 * dt, 0.5 * dt, dt];
    let stages = std::hint::black_box(3usize).min(3);
    for s in 0..stages {
        if s > 0 {
            for j in 0..12 {
                acc[j] = acc[j] + two * k[j];
            }
        }
        let (kn, c) = deriv(pl, &axpy(x, V::splat(h[s]), &k), w, extra);
        k = kn;
        cos[s + 1] = c;
    }
    let dt6 = V::splat(dt / 6.0);
    let mut xn = *x;
    let mut fin = [0.0; W];
    for j in 0..12 {
        xn[j] = x[j] + dt6 * (acc[j] + k[j]);
        for i in 0..W {
            let v = xn[j].0[i];
            fin[i] += v * 0.0; // 0 when finite, NaN otherwise
        }
    }
    cos[4] = sincos_lanes(xn[7]).1;
    (xn, step_status(&cos, &fin))
}

/// Take the new state `xn` in the lanes that are active and whose step is `Ok`; the others keep
/// `x`. Returns true when some active lane failed (the caller then records and stops it).
#[inline(always)]
pub(crate) fn apply_step<const W: usize>(
    x: &mut [V<W>; 12],
    xn: &[V<W>; 12],
    code: &[StepStatus; W],
    active: &[bool; W],
) -> bool {
    let mut take = [false; W];
    let mut failed = false;
    for i in 0..W {
        take[i] = active[i] && code[i] == StepStatus::Ok;
        failed |= active[i] && code[i] != StepStatus::Ok;
    }
    if take.iter().all(|&t| t) {
        *x = *xn; // the common case: every lane steps
    } else {
        for j in 0..12 {
            for i in 0..W {
                x[j].0[i] = if take[i] { xn[j].0[i] } else { x[j].0[i] };
            }
        }
    }
    failed
}

/// Status of an RK4 step per lane from the cos θ of its four stages and of the new state, and
/// `fin` (0 where the new state is finite, NaN elsewhere). Singular: some |cos θ| below
/// [`SINGULAR_COS`] (or NaN), or a sign change of cos θ within the step (θ crossed ±π/2).
#[inline(always)]
pub(crate) fn step_status<const W: usize>(cos: &[V<W>; 5], fin: &[f64; W]) -> [StepStatus; W] {
    let c1 = cos[0];
    let mut regular = [true; W];
    for c in cos {
        for i in 0..W {
            regular[i] &= (c.0[i].abs() >= SINGULAR_COS) & (c1.0[i] * c.0[i] > 0.0);
        }
    }
    let mut status = [StepStatus::Ok; W];
    for i in 0..W {
        status[i] = if !regular[i] {
            StepStatus::Singular
        } else if fin[i] != 0.0 {
            StepStatus::NonFinite
        } else {
            StepStatus::Ok
        };
    }
    status
}

// ---------------------------------------------------------------------------------------------
// Single-run API
// ---------------------------------------------------------------------------------------------

#[inline(always)]
fn one<const N: usize>(a: &[f64; N]) -> [V<1>; N] {
    a.map(|v| V([v]))
}

#[inline(always)]
fn unone<const N: usize>(a: &[V<1>; N]) -> [f64; N] {
    a.map(|v| v.0[0])
}

/// Mixer of the plant: `[T, τx, τy, τz] = M F` (the exact arithmetic of the kernels).
pub fn wrench(plant: &Plant, f: &[f64; 4]) -> [f64; 4] {
    unone(&mix_lanes(&PlantLanes::<1>::splat(plant), &one(f)))
}

/// State derivative for rotor forces `f` used as given (no clipping). At a singular attitude
/// (cos θ = 0) the Euler rates are not finite; see [`derivative_checked`].
pub fn derivative(plant: &Plant, x: &[f64; 12], f: &[f64; 4]) -> [f64; 12] {
    derivative_wrench(plant, x, &wrench(plant, f))
}

/// State derivative for a wrench `w = [T, τx, τy, τz]`.
pub fn derivative_wrench(plant: &Plant, x: &[f64; 12], w: &[f64; 4]) -> [f64; 12] {
    unone(&derivative_lanes(&PlantLanes::<1>::splat(plant), &one(x), &one(w)).0)
}

/// [`derivative`] (or, with `wrench_input`, [`derivative_wrench`]) with checks: `x` and `u`
/// finite, `|cos θ| ≥ SINGULAR_COS`. Errors name `"x"` or `"F"`.
pub fn derivative_checked(
    plant: &Plant,
    x: &[f64; 12],
    u: &[f64; 4],
    wrench_input: bool,
) -> Result<[f64; 12]> {
    crate::error::all_finite("x", x)?;
    crate::error::all_finite("F", u)?;
    let c = x[7].cos();
    if !(c.abs() >= SINGULAR_COS) {
        return Err(Error::value(
            "x",
            format!(
                "pitch θ = {} is at the Euler-angle singularity (|cos θ| < {SINGULAR_COS})",
                x[7]
            ),
        ));
    }
    Ok(if wrench_input {
        derivative_wrench(plant, x, u)
    } else {
        derivative(plant, x, u)
    })
}

/// Clip each rotor force to `[0, fmax]`; the flag says whether any was clipped.
pub fn clip_forces(plant: &Plant, f: &[f64; 4]) -> ([f64; 4], bool) {
    let (c, s) = clip_lanes(&PlantLanes::<1>::splat(plant), &one(f));
    (unone(&c), s[0])
}

/// One RK4 step with rotor forces `f` held over the step, used as given (clip first with
/// [`clip_forces`] to reproduce the batch engines). `x` is updated only when the result is `Ok`.
pub fn rk4_step(plant: &Plant, x: &mut [f64; 12], f: &[f64; 4], dt: f64) -> StepStatus {
    let w = wrench(plant, f);
    rk4_step_wrench(plant, x, &w, dt)
}

/// One RK4 step with the wrench `w` held over the step. `x` is updated only when `Ok`.
pub fn rk4_step_wrench(plant: &Plant, x: &mut [f64; 12], w: &[f64; 4], dt: f64) -> StepStatus {
    let (xn, st) = rk4_lanes(&PlantLanes::<1>::splat(plant), &one(x), &one(w), dt);
    if st[0] == StepStatus::Ok {
        *x = unone(&xn);
    }
    st[0]
}

// ---------------------------------------------------------------------------------------------
// Batch API
// ---------------------------------------------------------------------------------------------

/// What the input array holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    /// Rotor forces `[F1..F4]`, clipped to `[0, max_rotor_force]` before use (counted).
    RotorForces,
    /// Wrench `[T, τx, τy, τz]`, used as given (no clipping, saturation counts stay 0).
    Wrench,
}

/// Initial states of a batch (flat, row-major).
#[derive(Debug, Clone, Copy)]
pub enum States<'a> {
    /// One state (12 values) for every run.
    One(&'a [f64]),
    /// One state per run: N × 12.
    PerRun(&'a [f64]),
}

/// Inputs of a batch (flat, row-major), held constant over each step.
#[derive(Debug, Clone, Copy)]
pub enum Inputs<'a> {
    /// The same 4 values at every step for every run.
    Constant(&'a [f64]),
    /// A sequence T × 4 shared by all runs.
    Shared(&'a [f64]),
    /// One sequence per run: N × T × 4.
    PerRun(&'a [f64]),
}

/// Status of one run of a batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunStatus {
    /// Integrated over all steps.
    Ok,
    /// Frozen: step `step` (from x[step] to x[step+1]) hit the Euler-angle singularity.
    Singular {
        /// 0-based index of the failing step.
        step: usize,
    },
    /// Frozen: step `step` would have produced a non-finite state.
    NonFinite {
        /// 0-based index of the failing step.
        step: usize,
    },
}

/// Result of [`propagate`] / [`simulate`].
#[derive(Debug, Clone, PartialEq)]
pub struct BatchResult {
    /// Number of runs N.
    pub runs: usize,
    /// Number of steps T.
    pub steps: usize,
    /// `propagate`: final states, N × 12; `simulate`: all states, N × (T+1) × 12 (row-major).
    /// A frozen run keeps its last valid state from the failing step on.
    pub states: Vec<f64>,
    /// Per run: number of integrated steps in which at least one rotor force was clipped.
    pub saturated_steps: Vec<u64>,
    /// Per run: ok, or singular / non-finite at a step.
    pub status: Vec<RunStatus>,
}

#[derive(Clone, Copy)]
enum FKind {
    Constant,
    Shared,
    PerRun,
}

struct Job<'a> {
    plant: PlantLanes<LANES>,
    x0: &'a [f64],
    x0_per_run: bool,
    f: &'a [f64],
    fkind: FKind,
    rotor: bool,
    dt: f64,
    steps: usize,
    keep_all: bool,
}

type BlockFn = fn(&Job, usize, &mut [f64], &mut [RunStatus], &mut [u64]);

#[inline(always)]
fn run_block(job: &Job, b: usize, out: &mut [f64], status: &mut [RunStatus], sat: &mut [u64]) {
    let nv = status.len();
    let run = |i: usize| b * LANES + i.min(nv - 1);
    let steps = job.steps;
    let row = if job.keep_all { (steps + 1) * 12 } else { 12 };
    let mut x = [V::<LANES>::splat(0.0); 12];
    for i in 0..LANES {
        let o = if job.x0_per_run { run(i) * 12 } else { 0 };
        for j in 0..12 {
            x[j].0[i] = job.x0[o + j];
        }
    }
    // (Helpers are functions, not closures, so that they inline into the SIMD-featured callers.)
    #[inline(always)]
    fn write(out: &mut [f64], row: usize, x: &[V<LANES>; 12], k: usize) {
        for (i, chunk) in out.chunks_exact_mut(row).enumerate() {
            for j in 0..12 {
                chunk[k * 12 + j] = x[j].0[i];
            }
        }
    }
    #[inline(always)]
    fn inputs(job: &Job, b: usize, nv: usize, k: usize) -> ([V<LANES>; 4], [bool; LANES]) {
        let mut u = [V::<LANES>::splat(0.0); 4];
        for i in 0..LANES {
            let o = match job.fkind {
                FKind::Constant => 0,
                FKind::Shared => k * 4,
                FKind::PerRun => ((b * LANES + i.min(nv - 1)) * job.steps + k) * 4,
            };
            for j in 0..4 {
                u[j].0[i] = job.f[o + j];
            }
        }
        if job.rotor {
            let (fc, s) = clip_lanes(&job.plant, &u);
            (mix_lanes(&job.plant, &fc), s)
        } else {
            (u, [false; LANES])
        }
    }
    if job.keep_all {
        write(out, row, &x, 0);
    }
    let mut active = [true; LANES];
    let mut count = [0u64; LANES];
    let mut st = [RunStatus::Ok; LANES];
    let mut k = 0;
    let fixed = match job.fkind {
        FKind::Constant => inputs(job, b, nv, 0),
        _ => ([V::splat(0.0); 4], [false; LANES]),
    };
    while k < steps {
        let (w, satm) = match job.fkind {
            FKind::Constant => fixed,
            _ => inputs(job, b, nv, k),
        };
        let (xn, code) = rk4_lanes(&job.plant, &x, &w, job.dt);
        for i in 0..LANES {
            count[i] += (active[i] & (code[i] == StepStatus::Ok) & satm[i]) as u64;
        }
        if apply_step(&mut x, &xn, &code, &active) {
            for i in 0..LANES {
                if active[i] && code[i] != StepStatus::Ok {
                    active[i] = false;
                    st[i] = if code[i] == StepStatus::Singular {
                        RunStatus::Singular { step: k }
                    } else {
                        RunStatus::NonFinite { step: k }
                    };
                }
            }
        }
        k += 1;
        if job.keep_all {
            write(out, row, &x, k);
        }
        if !active[..nv].iter().any(|&a| a) {
            break;
        }
    }
    if job.keep_all {
        while k < steps {
            k += 1;
            write(out, row, &x, k);
        }
    } else {
        write(out, row, &x, 0);
    }
    status.copy_from_slice(&st[..nv]);
    sat.copy_from_slice(&count[..nv]);
}

fn block_base(job: &Job, b: usize, out: &mut [f64], status: &mut [RunStatus], sat: &mut [u64]) {
    run_block(job, b, out, status, sat)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn block_avx2_tf(job: &Job, b: usize, out: &mut [f64], status: &mut [RunStatus], sat: &mut [u64]) {
    run_block(job, b, out, status, sat)
}

#[cfg(target_arch = "x86_64")]
fn block_avx2(job: &Job, b: usize, out: &mut [f64], status: &mut [RunStatus], sat: &mut [u64]) {
    // SAFETY: only selected by `block_fn` after `is_x86_feature_detected!("avx2")`.
    unsafe { block_avx2_tf(job, b, out, status, sat) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn block_avx512_tf(
    job: &Job,
    b: usize,
    out: &mut [f64],
    status: &mut [RunStatus],
    sat: &mut [u64],
) {
    run_block(job, b, out, status, sat)
}

#[cfg(target_arch = "x86_64")]
fn block_avx512(job: &Job, b: usize, out: &mut [f64], status: &mut [RunStatus], sat: &mut [u64]) {
    // SAFETY: only selected by `block_fn` after `is_x86_feature_detected!("avx512f")`.
    unsafe { block_avx512_tf(job, b, out, status, sat) }
}

/// SIMD level of the batch kernel: `QUADRS_SIMD=base|avx2|avx512` forces one (if supported).
fn block_fn() -> BlockFn {
    #[cfg(target_arch = "x86_64")]
    {
        let want = std::env::var("QUADRS_SIMD").unwrap_or_default();
        if want != "base" && want != "avx2" && std::arch::is_x86_feature_detected!("avx512f") {
            return block_avx512;
        }
        if want != "base" && std::arch::is_x86_feature_detected!("avx2") {
            return block_avx2;
        }
    }
    block_base
}

fn try_vec<T: Clone>(what: &str, n: usize, v: T) -> Result<Vec<T>> {
    let mut out = Vec::new();
    out.try_reserve_exact(n).map_err(|_| Error::Memory {
        what: what.into(),
        bytes: Some(n as u128 * std::mem::size_of::<T>() as u128),
    })?;
    out.resize(n, v);
    Ok(out)
}

fn check_finite(arg: &str, v: &[f64]) -> Result<()> {
    match v.iter().position(|a| !a.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::value(
            arg,
            format!("must be finite; element {i} is {}", v[i]),
        )),
    }
}

/// Validate a batch and return the number of runs N.
fn batch_size(x0: States, u: Inputs, dt: f64, steps: usize) -> Result<usize> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::value(
            "dt",
            format!("must be a finite number > 0, got {dt}"),
        ));
    }
    let seq = checked_len("F", &[steps, 4])
        .map_err(|_| Error::value("steps", format!("{steps} is too large")))?;
    let nx = match x0 {
        States::One(s) => {
            if s.len() != 12 {
                return Err(Error::value(
                    "x0",
                    format!("expected one state of 12 values, got {}", s.len()),
                ));
            }
            check_finite("x0", s)?;
            None
        }
        States::PerRun(s) => {
            if s.len() % 12 != 0 {
                return Err(Error::value(
                    "x0",
                    format!("expected N × 12 values, got {}", s.len()),
                ));
            }
            check_finite("x0", s)?;
            Some(s.len() / 12)
        }
    };
    let (nf, data) = match u {
        Inputs::Constant(f) => {
            if f.len() != 4 {
                return Err(Error::value(
                    "F",
                    format!("expected 4 values, got {}", f.len()),
                ));
            }
            (None, f)
        }
        Inputs::Shared(f) => {
            if f.len() != seq {
                return Err(Error::value(
                    "F",
                    format!(
                        "expected steps × 4 = {steps} × 4 = {seq} values, got {}",
                        f.len()
                    ),
                ));
            }
            (None, f)
        }
        Inputs::PerRun(f) => {
            if seq == 0 {
                return Err(Error::value(
                    "steps",
                    "must be > 0 with per-run inputs (N × steps × 4)",
                ));
            }
            if f.len() % seq != 0 {
                return Err(Error::value(
                    "F",
                    format!(
                        "expected N × steps × 4 = N × {steps} × 4 values, got {}",
                        f.len()
                    ),
                ));
            }
            (Some(f.len() / seq), f)
        }
    };
    check_finite("F", data)?;
    match (nx, nf) {
        (Some(a), Some(b)) if a != b => Err(Error::value(
            "F",
            format!("per-run inputs are for {b} runs but x0 has {a} runs"),
        )),
        (Some(a), _) => Ok(a),
        (None, Some(b)) => Ok(b),
        (None, None) => Ok(1),
    }
}

#[allow(clippy::too_many_arguments)]
fn run_batch(
    plant: &Plant,
    x0: States,
    u: Inputs,
    input: InputKind,
    dt: f64,
    steps: usize,
    threads: Option<usize>,
    keep_all: bool,
) -> Result<BatchResult> {
    let n = batch_size(x0, u, dt, steps)?;
    let rows = if keep_all {
        steps
            .checked_add(1)
            .ok_or_else(|| Error::value("steps", format!("{steps} is too large")))?
    } else {
        1
    };
    let mut states = alloc_f64(
        if keep_all {
            "trajectories"
        } else {
            "final states"
        },
        &[n, rows, 12],
    )?;
    let mut status = try_vec("status", n, RunStatus::Ok)?;
    let mut sat = try_vec("saturated_steps", n, 0u64)?;
    let (x0s, x0_per_run) = match x0 {
        States::One(s) => (s, false),
        States::PerRun(s) => (s, true),
    };
    let (f, fkind) = match u {
        Inputs::Constant(f) => (f, FKind::Constant),
        Inputs::Shared(f) => (f, FKind::Shared),
        Inputs::PerRun(f) => (f, FKind::PerRun),
    };
    let job = Job {
        plant: PlantLanes::splat(plant),
        x0: x0s,
        x0_per_run,
        f,
        fkind,
        rotor: input == InputKind::RotorForces,
        dt,
        steps,
        keep_all,
    };
    let bf = block_fn();
    let chunk = LANES * rows * 12;
    if n > 0 {
        threads::install(threads, || {
            states
                .par_chunks_mut(chunk)
                .zip(status.par_chunks_mut(LANES))
                .zip(sat.par_chunks_mut(LANES))
                .enumerate()
                .for_each(|(b, ((o, s), c))| bf(&job, b, o, s, c));
        })?;
    }
    Ok(BatchResult {
        runs: n,
        steps,
        states,
        saturated_steps: sat,
        status,
    })
}

/// Propagate N runs over `steps` RK4 steps of `dt` and return the final states (N × 12).
/// Memory O(N · 12). See [`States`], [`Inputs`], [`InputKind`]; N is taken from whichever of
/// `x0` / `u` is per-run (they must agree), else 1. Errors name `"dt"`, `"x0"`, `"F"`, `"steps"`.
pub fn propagate(
    plant: &Plant,
    x0: States,
    u: Inputs,
    input: InputKind,
    dt: f64,
    steps: usize,
    threads: Option<usize>,
) -> Result<BatchResult> {
    run_batch(plant, x0, u, input, dt, steps, threads, false)
}

/// Like [`propagate`] but keep every state: N × (T+1) × 12, row-major, `x[0] = x0`.
pub fn simulate(
    plant: &Plant,
    x0: States,
    u: Inputs,
    input: InputKind,
    dt: f64,
    steps: usize,
    threads: Option<usize>,
) -> Result<BatchResult> {
    run_batch(plant, x0, u, input, dt, steps, threads, true)
}

// ---------------------------------------------------------------------------------------------
// Linearization
// ---------------------------------------------------------------------------------------------

/// Analytic Jacobian (A = ∂f/∂x, 12 × 12; B = ∂f/∂u, 12 × 4) at `(x_eq, f_eq)` with respect to the
/// rotor forces (clipping ignored: the smooth model). `B = B_wrench · M`. At hover (state 0,
/// all F = m g / 4) this is exactly the linear 6DOF model of CONVENTIONS with rotor inputs.
/// Errors: non-finite input, or `|cos θ| < SINGULAR_COS` (names `"x_eq"` / `"f_eq"`).
pub fn linearize(
    p: &QuadParams,
    x_eq: &[f64; 12],
    f_eq: &[f64; 4],
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let plant = Plant::new(p)?;
    crate::error::all_finite("f_eq", f_eq)?;
    let w = wrench(&plant, f_eq);
    let (a, bw) = jacobian(&plant, x_eq, &w)?;
    let m = DMatrix::from_fn(4, 4, |i, j| plant.mixer[i][j]);
    Ok((a, bw * m))
}

/// Analytic Jacobian with respect to the wrench `[T, τx, τy, τz]` (B is 12 × 4, B_U of the
/// linear model is this B at hover: only T enters as `T − m g`, with the same derivative).
pub fn linearize_wrench(
    p: &QuadParams,
    x_eq: &[f64; 12],
    w_eq: &[f64; 4],
) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let plant = Plant::new(p)?;
    crate::error::all_finite("w_eq", w_eq)?;
    jacobian(&plant, x_eq, w_eq)
}

fn jacobian(plant: &Plant, x: &[f64; 12], w: &[f64; 4]) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    crate::error::all_finite("x_eq", x)?;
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
    let (p, q, r) = (x[9], x[10], x[11]);
    let a = w[0] * plant.inv_mass;
    let mut am = DMatrix::zeros(12, 12);
    let mut bm = DMatrix::zeros(12, 4);
    for i in 0..3 {
        am[(i, i + 3)] = 1.0;
    }
    // v̇ = g e3 − a c3, c3 = R e3.
    let c3 = [cs * st * cf + ss * sf, ss * st * cf - cs * sf, ct * cf];
    let dphi = [-cs * st * sf + ss * cf, -ss * st * sf - cs * cf, -ct * sf];
    let dth = [cs * ct * cf, ss * ct * cf, -st * cf];
    let dpsi = [-ss * st * cf + cs * sf, cs * st * cf + ss * sf, 0.0];
    for i in 0..3 {
        am[(3 + i, 6)] = -a * dphi[i];
        am[(3 + i, 7)] = -a * dth[i];
        am[(3 + i, 8)] = -a * dpsi[i];
        bm[(3 + i, 0)] = -c3[i] * plant.inv_mass;
    }
    // Euler kinematics.
    let u = sf * q + cf * r;
    let v = cf * q - sf * r;
    let tt = st / ct;
    let ic = 1.0 / ct;
    am[(6, 6)] = tt * v;
    am[(6, 7)] = u * ic * ic;
    am[(6, 9)] = 1.0;
    am[(6, 10)] = tt * sf;
    am[(6, 11)] = tt * cf;
    am[(7, 6)] = -u;
    am[(7, 10)] = cf;
    am[(7, 11)] = -sf;
    am[(8, 6)] = v * ic;
    am[(8, 7)] = u * st * ic * ic;
    am[(8, 10)] = sf * ic;
    am[(8, 11)] = cf * ic;
    // Euler's equations.
    let [ix, iy, iz] = plant.inv_inertia;
    let [g0, g1, g2] = plant.gyro;
    am[(9, 10)] = -g0 * r * ix;
    am[(9, 11)] = -g0 * q * ix;
    am[(10, 9)] = -g1 * r * iy;
    am[(10, 11)] = -g1 * p * iy;
    am[(11, 9)] = -g2 * q * iz;
    am[(11, 10)] = -g2 * p * iz;
    bm[(9, 1)] = ix;
    bm[(10, 2)] = iy;
    bm[(11, 3)] = iz;
    Ok((am, bm))
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Layout;

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn sym(&mut self, a: f64) -> f64 {
            a * (2.0 * self.next() - 1.0)
        }
    }

    fn params(name: &str, layout: Layout) -> QuadParams {
        let mut p = QuadParams::preset(name).unwrap();
        p.layout = layout;
        p
    }

    fn all_params() -> Vec<QuadParams> {
        let mut v = Vec::new();
        for name in ["f450", "crazyflie"] {
            for l in [Layout::Plus, Layout::X] {
                v.push(params(name, l));
            }
        }
        v
    }

    fn ulps(a: f64, b: f64) -> u64 {
        let ia = a.to_bits() as i64;
        let ib = b.to_bits() as i64;
        let ia = if ia < 0 { i64::MIN - ia } else { ia };
        let ib = if ib < 0 { i64::MIN - ib } else { ib };
        (ia - ib).unsigned_abs()
    }

    #[test]
    fn sincos_matches_libm() {
        let mut rng = Rng(0x9E3779B97F4A7C15);
        let mut worst = 0u64;
        let mut xs: Vec<f64> = (0..200_000)
            .map(|i| rng.sym(if i % 2 == 0 { 4.0 } else { 1e5 }))
            .collect();
        for k in -64i32..=64 {
            let m = k as f64 * std::f64::consts::FRAC_PI_2;
            xs.extend([m, m.next_up(), m.next_down(), m + 1e-9, m * 0.5]);
        }
        xs.extend([
            0.0,
            -0.0,
            1e-300,
            -1e-20,
            std::f64::consts::FRAC_PI_4.next_up(),
            SINCOS_MAX,
            -SINCOS_MAX,
            1e7,
            -3e12,
        ]);
        for &x in &xs {
            let (s, c) = sincos(x);
            // Absolute error relative to 1 (what matters for trajectories), and ulps away from zeros.
            assert!(
                (s - x.sin()).abs() <= 2.3e-16 && (c - x.cos()).abs() <= 2.3e-16,
                "{x}"
            );
            if x.sin().abs() > 1e-3 {
                worst = worst.max(ulps(s, x.sin()));
            }
            if x.cos().abs() > 1e-3 {
                worst = worst.max(ulps(c, x.cos()));
            }
        }
        assert!(worst <= 1, "worst error {worst} ulps");
        assert!(sincos(f64::NAN).0.is_nan() && sincos(f64::INFINITY).1.is_nan());
    }

    #[test]
    fn small_angle_path_gives_the_reduced_bits() {
        let mut rng = Rng(5);
        for _ in 0..100_000 {
            let x = rng.sym(0.785);
            let fast = sincos_lanes(V([x, 0.0, -0.0, 0.785]));
            let full = sincos_lanes(V([x, 0.0, -0.0, 3.0])); // 3.0 forces the reduced path
            for i in 0..3 {
                assert_eq!(fast.0 .0[i].to_bits(), full.0 .0[i].to_bits());
                assert_eq!(fast.1 .0[i].to_bits(), full.1 .0[i].to_bits());
            }
        }
    }

    #[test]
    fn hover_stays_at_rest_exactly() {
        for p in all_params() {
            let plant = Plant::new(&p).unwrap();
            let h = p.hover_force();
            let d = derivative(&plant, &[0.0; 12], &[h; 4]);
            assert!(d.iter().all(|&v| v == 0.0), "{d:?}");
            let r = propagate(
                &plant,
                States::One(&[0.0; 12]),
                Inputs::Constant(&[h; 4]),
                InputKind::RotorForces,
                2e-3,
                1000,
                None,
            )
            .unwrap();
            assert!(r.states.iter().all(|&v| v == 0.0));
            assert_eq!(r.status, vec![RunStatus::Ok]);
            assert_eq!(r.saturated_steps, vec![0]);
            let r = propagate(
                &plant,
                States::One(&[0.0; 12]),
                Inputs::Constant(&[p.mass * p.g, 0.0, 0.0, 0.0]),
                InputKind::Wrench,
                2e-3,
                100,
                None,
            )
            .unwrap();
            assert!(r.states.iter().all(|&v| v == 0.0));
        }
    }

    #[test]
    fn free_fall_accelerates_at_g() {
        let p = params("f450", Layout::Plus);
        let plant = Plant::new(&p).unwrap();
        let mut rng = Rng(7);
        for _ in 0..100 {
            let x: [f64; 12] = std::array::from_fn(|_| rng.sym(1.0));
            let d = derivative(&plant, &x, &[0.0; 4]);
            assert_eq!(d[5], p.g);
            assert_eq!(d[3], 0.0);
            assert_eq!(d[4], 0.0);
            assert_eq!(&d[..3], &x[3..6]);
        }
        let dt = 1e-3;
        let r = simulate(
            &plant,
            States::One(&[0.0; 12]),
            Inputs::Constant(&[0.0; 4]),
            InputKind::RotorForces,
            dt,
            1000,
            None,
        )
        .unwrap();
        for k in [1usize, 10, 1000] {
            let t = k as f64 * dt;
            let z = r.states[k * 12 + 2];
            let vz = r.states[k * 12 + 5];
            assert!((z - 0.5 * p.g * t * t).abs() < 1e-12, "{z}");
            assert!((vz - p.g * t).abs() < 1e-12);
            assert_eq!(r.states[k * 12], 0.0);
            assert_eq!(r.states[k * 12 + 7], 0.0);
        }
    }

    #[test]
    fn torque_free_spin_conserves_momentum_and_energy() {
        let p =
            QuadParams::new(1.0, 0.2, [1e-3, 2e-3, 3e-3], 0.01, 9.81, None, Layout::Plus).unwrap();
        let plant = Plant::new(&p).unwrap();
        let mut x = [0.0; 12];
        x[9] = 0.3;
        x[10] = 0.2;
        x[11] = 2.0;
        let inv = |x: &[f64; 12]| {
            let l: Vec<f64> = (0..3).map(|i| p.inertia[i] * x[9 + i]).collect();
            let h = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
            let e = 0.5
                * (0..3)
                    .map(|i| p.inertia[i] * x[9 + i] * x[9 + i])
                    .sum::<f64>();
            (h, e)
        };
        let (h0, e0) = inv(&x);
        let mut moved = 0.0f64;
        for _ in 0..2000 {
            assert_eq!(
                rk4_step_wrench(&plant, &mut x, &[0.0; 4], 1e-3),
                StepStatus::Ok
            );
            let (h, e) = inv(&x);
            assert!(((h - h0) / h0).abs() < 1e-10, "{h} {h0}");
            assert!(((e - e0) / e0).abs() < 1e-10, "{e} {e0}");
            moved = moved.max((x[9] - 0.3).abs());
        }
        assert!(moved > 1e-3, "the spin should precess");
    }

    #[test]
    fn pure_yaw_torque_changes_only_psi_and_r() {
        for p in all_params() {
            let plant = Plant::new(&p).unwrap();
            let tz = 1e-3 * p.mass;
            let r = simulate(
                &plant,
                States::One(&[0.0; 12]),
                Inputs::Constant(&[p.mass * p.g, 0.0, 0.0, tz]),
                InputKind::Wrench,
                2e-3,
                500,
                None,
            )
            .unwrap();
            let last = &r.states[500 * 12..];
            for (j, v) in last.iter().enumerate() {
                if j == 8 || j == 11 {
                    assert!(*v > 0.0);
                } else {
                    assert_eq!(*v, 0.0, "state {j}");
                }
            }
            let wr = (tz * plant.inv_inertia[2]) * 1.0;
            assert!((last[11] - wr).abs() < 1e-12 * wr.max(1.0));
            assert!((last[8] - 0.5 * wr * 1.0).abs() < 1e-12);
        }
    }

    fn linear_model(p: &QuadParams) -> (DMatrix<f64>, DMatrix<f64>) {
        let mut a = DMatrix::zeros(12, 12);
        let mut b = DMatrix::zeros(12, 4);
        for (i, j) in [(0, 3), (1, 4), (2, 5), (6, 9), (7, 10), (8, 11)] {
            a[(i, j)] = 1.0;
        }
        a[(3, 7)] = -p.g;
        a[(4, 6)] = p.g;
        b[(5, 0)] = -1.0 / p.mass;
        b[(9, 1)] = 1.0 / p.inertia[0];
        b[(10, 2)] = 1.0 / p.inertia[1];
        b[(11, 3)] = 1.0 / p.inertia[2];
        (a, b)
    }

    #[test]
    fn jacobian_at_hover_is_the_linear_model() {
        for p in all_params() {
            let (a0, bu) = linear_model(&p);
            let m = DMatrix::from_fn(4, 4, |i, j| p.mixer()[(i, j)]);
            let (a, b) = linearize(&p, &[0.0; 12], &[p.hover_force(); 4]).unwrap();
            assert!((&a - &a0).abs().max() <= 1e-12, "{p:?}");
            let br = &bu * &m;
            let scale = br.abs().max();
            assert!((&b - &br).abs().max() <= 1e-12 * scale, "{}", &b - &br);
            let (aw, bw) =
                linearize_wrench(&p, &[0.0; 12], &[p.mass * p.g, 0.0, 0.0, 0.0]).unwrap();
            assert!((&aw - &a0).abs().max() <= 1e-12);
            assert!((&bw - &bu).abs().max() <= 1e-12 * bu.abs().max());
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut rng = Rng(12345);
        for p in all_params() {
            let plant = Plant::new(&p).unwrap();
            for _ in 0..20 {
                let x: [f64; 12] =
                    std::array::from_fn(|j| rng.sym(if (6..9).contains(&j) { 1.2 } else { 2.0 }));
                let f: [f64; 4] = std::array::from_fn(|_| p.hover_force() * (1.0 + rng.sym(0.5)));
                let (a, b) = linearize(&p, &x, &f).unwrap();
                let h = 1e-6;
                for j in 0..12 {
                    let (mut xp, mut xm) = (x, x);
                    xp[j] += h;
                    xm[j] -= h;
                    let dp = derivative(&plant, &xp, &f);
                    let dm = derivative(&plant, &xm, &f);
                    for i in 0..12 {
                        let fd = (dp[i] - dm[i]) / (2.0 * h);
                        let tol = 1e-7 * (1.0 + a[(i, j)].abs());
                        assert!(
                            (fd - a[(i, j)]).abs() < tol,
                            "A[{i},{j}] {fd} vs {}",
                            a[(i, j)]
                        );
                    }
                }
                for j in 0..4 {
                    let (mut fp, mut fm) = (f, f);
                    let hf = 1e-6 * p.hover_force();
                    fp[j] += hf;
                    fm[j] -= hf;
                    let dp = derivative(&plant, &x, &fp);
                    let dm = derivative(&plant, &x, &fm);
                    for i in 0..12 {
                        let fd = (dp[i] - dm[i]) / (2.0 * hf);
                        let tol = 1e-7 * (1.0 + b[(i, j)].abs());
                        assert!(
                            (fd - b[(i, j)]).abs() < tol,
                            "B[{i},{j}] {fd} vs {}",
                            b[(i, j)]
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn clipping_is_counted() {
        let p = params("crazyflie", Layout::Plus);
        let plant = Plant::new(&p).unwrap();
        assert_eq!(
            clip_forces(&plant, &[0.2, -0.1, 0.05, 0.1125]),
            ([0.1125, 0.0, 0.05, 0.1125], true)
        );
        assert!(!clip_forces(&plant, &[0.1, 0.0, 0.05, 0.1125]).1);
        let h = p.hover_force();
        let steps = 10;
        let mut seq = vec![h; steps * 4];
        seq[3 * 4] = 0.5; // step 3: over the maximum
        seq[7 * 4 + 2] = -0.01; // step 7: negative
        seq[8 * 4] = 0.2;
        seq[8 * 4 + 1] = 0.2; // step 8: two rotors, one step
        let r = propagate(
            &plant,
            States::One(&[0.0; 12]),
            Inputs::Shared(&seq),
            InputKind::RotorForces,
            1e-3,
            steps,
            None,
        )
        .unwrap();
        assert_eq!(r.saturated_steps, vec![3]);
        // Same forces as a wrench: never clipped.
        let r = propagate(
            &plant,
            States::One(&[0.0; 12]),
            Inputs::Constant(&[1.0, 0.0, 0.0, 0.0]),
            InputKind::Wrench,
            1e-3,
            5,
            None,
        )
        .unwrap();
        assert_eq!(r.saturated_steps, vec![0]);
        // f450 has no upper limit: only negative forces are clipped.
        let pf = Plant::new(&params("f450", Layout::Plus)).unwrap();
        let r = propagate(
            &pf,
            States::One(&[0.0; 12]),
            Inputs::Constant(&[100.0, 100.0, 100.0, -1.0]),
            InputKind::RotorForces,
            1e-3,
            5,
            None,
        )
        .unwrap();
        assert_eq!(r.saturated_steps, vec![5]);
    }

    #[test]
    fn singular_run_is_flagged_and_frozen_while_others_go_on() {
        let p = params("f450", Layout::Plus);
        let plant = Plant::new(&p).unwrap();
        let h = p.hover_force();
        let mut x0 = vec![0.0; 3 * 12];
        x0[7] = 0.1; // run 0: mild pitch
        x0[12 + 7] = 1.5; // run 1: pitching up through π/2
        x0[12 + 10] = 2.0;
        x0[24 + 6] = 0.2; // run 2: roll
        let steps = 200;
        let r = simulate(
            &plant,
            States::PerRun(&x0),
            Inputs::Constant(&[h; 4]),
            InputKind::RotorForces,
            2e-3,
            steps,
            Some(2),
        )
        .unwrap();
        assert_eq!(r.status[0], RunStatus::Ok);
        assert_eq!(r.status[2], RunStatus::Ok);
        let k = match r.status[1] {
            RunStatus::Singular { step } => step,
            s => panic!("{s:?}"),
        };
        assert!(k > 0 && k < steps);
        let traj = &r.states[(steps + 1) * 12..2 * (steps + 1) * 12];
        let frozen = &traj[k * 12..(k + 1) * 12];
        assert!(frozen[7] < std::f64::consts::FRAC_PI_2 && frozen.iter().all(|v| v.is_finite()));
        for kk in k..=steps {
            assert_eq!(&traj[kk * 12..(kk + 1) * 12], frozen);
        }
        // The single-step API agrees: the failing step is refused and leaves the state alone.
        let mut xs: [f64; 12] = frozen.try_into().unwrap();
        assert_eq!(
            rk4_step(&plant, &mut xs, &[h; 4], 2e-3),
            StepStatus::Singular
        );
        assert_eq!(&xs[..], frozen);
        // Others match their solo runs.
        for i in [0usize, 2] {
            let solo = simulate(
                &plant,
                States::One(&x0[i * 12..(i + 1) * 12]),
                Inputs::Constant(&[h; 4]),
                InputKind::RotorForces,
                2e-3,
                steps,
                Some(1),
            )
            .unwrap();
            assert_eq!(
                &solo.states[..],
                &r.states[i * (steps + 1) * 12..(i + 1) * (steps + 1) * 12]
            );
        }
        let fin = propagate(
            &plant,
            States::PerRun(&x0),
            Inputs::Constant(&[h; 4]),
            InputKind::RotorForces,
            2e-3,
            steps,
            None,
        )
        .unwrap();
        assert_eq!(fin.status, r.status);
        assert_eq!(&fin.states[12..24], frozen);
        // Singular state given directly.
        let mut xs = [0.0; 12];
        xs[7] = std::f64::consts::FRAC_PI_2;
        assert_eq!(
            rk4_step(&plant, &mut xs, &[h; 4], 1e-3),
            StepStatus::Singular
        );
        assert!(derivative_checked(&plant, &xs, &[h; 4], false).is_err());
        assert!(linearize(&p, &xs, &[h; 4]).is_err());
    }

    #[test]
    fn non_finite_run_is_flagged() {
        let p = params("f450", Layout::Plus);
        let plant = Plant::new(&p).unwrap();
        let mut x0 = vec![0.0; 24];
        x0[12 + 3] = 1e308;
        x0[12] = 1.7e308;
        let r = propagate(
            &plant,
            States::PerRun(&x0),
            Inputs::Constant(&[0.0; 4]),
            InputKind::RotorForces,
            1.0,
            10,
            None,
        )
        .unwrap();
        assert_eq!(
            r.status,
            vec![RunStatus::Ok, RunStatus::NonFinite { step: 0 }]
        );
        assert_eq!(&r.states[12..], &x0[12..]);
    }

    fn random_batch(n: usize, steps: usize, seed: u64) -> (QuadParams, Vec<f64>, Vec<f64>) {
        let p = params("crazyflie", Layout::X);
        let mut rng = Rng(seed);
        let x0: Vec<f64> = (0..n * 12)
            .map(|j| rng.sym(if (6..9).contains(&(j % 12)) { 0.8 } else { 1.0 }))
            .collect();
        let h = p.hover_force();
        let f: Vec<f64> = (0..n * steps * 4)
            .map(|_| h * (1.0 + rng.sym(0.9)))
            .collect();
        (p, x0, f)
    }

    #[test]
    fn batch_equals_loop_of_single_runs_bitwise() {
        let (n, steps, dt) = (13, 300, 2e-3);
        let (p, x0, f) = random_batch(n, steps, 99);
        let plant = Plant::new(&p).unwrap();
        let r = simulate(
            &plant,
            States::PerRun(&x0),
            Inputs::PerRun(&f),
            InputKind::RotorForces,
            dt,
            steps,
            None,
        )
        .unwrap();
        let fin = propagate(
            &plant,
            States::PerRun(&x0),
            Inputs::PerRun(&f),
            InputKind::RotorForces,
            dt,
            steps,
            None,
        )
        .unwrap();
        assert!(r.saturated_steps.iter().any(|&c| c > 0));
        for i in 0..n {
            let mut x: [f64; 12] = x0[i * 12..(i + 1) * 12].try_into().unwrap();
            let mut sat = 0;
            let mut status = RunStatus::Ok;
            for k in 0..steps {
                let o = (i * steps + k) * 4;
                let (fc, s) = clip_forces(&plant, &f[o..o + 4].try_into().unwrap());
                match rk4_step(&plant, &mut x, &fc, dt) {
                    StepStatus::Ok => sat += s as u64,
                    StepStatus::Singular => {
                        status = RunStatus::Singular { step: k };
                        break;
                    }
                    StepStatus::NonFinite => {
                        status = RunStatus::NonFinite { step: k };
                        break;
                    }
                }
                let row = (i * (steps + 1) + k + 1) * 12;
                assert_eq!(&r.states[row..row + 12], &x[..], "run {i} step {k}");
            }
            assert_eq!(&fin.states[i * 12..(i + 1) * 12], &x[..]);
            assert_eq!(r.saturated_steps[i], sat);
            assert_eq!(r.status[i], status);
            assert_eq!(fin.status[i], status);
            // Run i alone, as a batch of one.
            let solo = propagate(
                &plant,
                States::One(&x0[i * 12..(i + 1) * 12]),
                Inputs::Shared(&f[i * steps * 4..(i + 1) * steps * 4]),
                InputKind::RotorForces,
                dt,
                steps,
                Some(1),
            )
            .unwrap();
            assert_eq!(&solo.states[..], &x[..]);
        }
    }

    #[test]
    fn thread_count_does_not_change_bits() {
        let (n, steps) = (37, 200);
        let (p, x0, f) = random_batch(n, steps, 5);
        let plant = Plant::new(&p).unwrap();
        let r1 = propagate(
            &plant,
            States::PerRun(&x0),
            Inputs::PerRun(&f),
            InputKind::RotorForces,
            2e-3,
            steps,
            Some(1),
        )
        .unwrap();
        let r2 = propagate(
            &plant,
            States::PerRun(&x0),
            Inputs::PerRun(&f),
            InputKind::RotorForces,
            2e-3,
            steps,
            Some(2),
        )
        .unwrap();
        let r3 = propagate(
            &plant,
            States::PerRun(&x0),
            Inputs::PerRun(&f),
            InputKind::RotorForces,
            2e-3,
            steps,
            Some(3),
        )
        .unwrap();
        assert_eq!(r1, r2);
        assert_eq!(r1, r3);
        let (fw, _) = f.split_at(steps * 4);
        let w1 = simulate(
            &plant,
            States::PerRun(&x0),
            Inputs::Shared(fw),
            InputKind::Wrench,
            2e-3,
            steps,
            Some(1),
        )
        .unwrap();
        let w2 = simulate(
            &plant,
            States::PerRun(&x0),
            Inputs::Shared(fw),
            InputKind::Wrench,
            2e-3,
            steps,
            Some(2),
        )
        .unwrap();
        assert_eq!(w1, w2);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let p = params("f450", Layout::Plus);
        let plant = Plant::new(&p).unwrap();
        let x = [0.0; 12];
        let f = [1.0; 4];
        let arg = |r: Result<BatchResult>| match r {
            Err(Error::Value { arg, .. }) => arg,
            other => panic!("{other:?}"),
        };
        let go = |x0: States, u: Inputs, dt: f64, steps: usize| {
            propagate(&plant, x0, u, InputKind::RotorForces, dt, steps, None)
        };
        for dt in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(arg(go(States::One(&x), Inputs::Constant(&f), dt, 10)), "dt");
        }
        assert_eq!(
            arg(go(States::One(&x[..11]), Inputs::Constant(&f), 1e-3, 10)),
            "x0"
        );
        assert_eq!(
            arg(go(
                States::PerRun(&[0.0; 25]),
                Inputs::Constant(&f),
                1e-3,
                10
            )),
            "x0"
        );
        let mut xn = x;
        xn[3] = f64::NAN;
        assert_eq!(
            arg(go(States::One(&xn), Inputs::Constant(&f), 1e-3, 10)),
            "x0"
        );
        assert_eq!(
            arg(go(States::One(&x), Inputs::Constant(&f[..3]), 1e-3, 10)),
            "F"
        );
        assert_eq!(
            arg(go(States::One(&x), Inputs::Shared(&[1.0; 8]), 1e-3, 3)),
            "F"
        );
        assert_eq!(
            arg(go(States::One(&x), Inputs::PerRun(&[1.0; 10]), 1e-3, 2)),
            "F"
        );
        assert_eq!(
            arg(go(
                States::PerRun(&[0.0; 24]),
                Inputs::PerRun(&[1.0; 24]),
                1e-3,
                2
            )),
            "F"
        );
        assert_eq!(
            arg(go(States::One(&x), Inputs::PerRun(&[]), 1e-3, 0)),
            "steps"
        );
        assert_eq!(
            arg(go(
                States::One(&x),
                Inputs::Constant(&[1.0, f64::INFINITY, 0.0, 0.0]),
                1e-3,
                1
            )),
            "F"
        );
        assert_eq!(
            arg(go(States::One(&x), Inputs::Shared(&[]), 1e-3, usize::MAX)),
            "steps"
        );
        assert!(simulate(
            &plant,
            States::One(&x),
            Inputs::Constant(&f),
            InputKind::RotorForces,
            1e-3,
            usize::MAX,
            None
        )
        .is_err());
        assert!(matches!(
            simulate(
                &plant,
                States::PerRun(&[0.0; 120]),
                Inputs::Constant(&f),
                InputKind::RotorForces,
                1e-3,
                usize::MAX / 64,
                None
            ),
            Err(Error::Memory { .. })
        ));
        assert!(propagate(
            &plant,
            States::One(&x),
            Inputs::Constant(&f),
            InputKind::RotorForces,
            1e-3,
            0,
            Some(100_000)
        )
        .is_err());
        assert!(Plant::new(&QuadParams { mass: 0.0, ..p }).is_err());
        assert!(linearize(&p, &[f64::NAN; 12], &f).is_err());
        assert!(linearize(&p, &x, &[f64::NAN; 4]).is_err());
        assert!(derivative_checked(&plant, &x, &[f64::NAN; 4], false).is_err());
        // Zero steps: the initial state comes back.
        let r = go(States::One(&[1.0; 12]), Inputs::Shared(&[]), 1e-3, 0).unwrap();
        assert_eq!(r.states, vec![1.0; 12]);
        let r = go(States::PerRun(&[]), Inputs::Constant(&f), 1e-3, 5).unwrap();
        assert_eq!(r.runs, 0);
    }
}
