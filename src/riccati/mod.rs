//! Algebraic Riccati equations (CARE, DARE) and LQR/DLQR gains, with their argument checks.
//!
//! # Equations and conventions
//!
//! * [`care`]: the stabilizing solution `S` of `A'S + SA - S B R⁻¹ B' S + Q = 0`
//!   (`A - B R⁻¹ B' S` has all eigenvalues in the open left half-plane).
//! * [`dare`]: the stabilizing solution `S` of `A'SA - S - A'SB (R + B'SB)⁻¹ B'SA + Q = 0`
//!   (all eigenvalues of `A - B (R + B'SB)⁻¹ B'SA` inside the unit circle).
//! * [`lqr`] / [`dlqr`]: the gain `K` of the control law `u = -K x` (python-control's
//!   convention), the Riccati solution and the closed-loop poles `eig(A - B K)`.
//! * [`care_general`] / [`dare_general`]: the generalized equations with a cross term `S` and a
//!   descriptor `E`, `A'XE + E'XA - (E'XB + S) R⁻¹ (B'XE + S') + Q = 0` and
//!   `A'XA - E'XE - (A'XB + S) (R + B'XB)⁻¹ (B'XA + S') + Q = 0`, for any symmetric `Q`, and
//!   for the stabilizing or the anti-stabilizing solution (python-control's `care`/`dare`).
//!   They reduce to the standard equations (module `general`); the standard call with
//!   `Q ⪰ 0` is exactly [`lqr`] / [`dlqr`].
//!
//! Both solvers return a symmetric `S` (exactly: it is symmetrized at the end), the same matrix
//! as SciPy's `solve_continuous_are` / `solve_discrete_are`.
//!
//! # Methods
//!
//! Common preparation (both equations):
//!
//! 1. The inputs are whitened: with the Cholesky factor `R = L L'`, `F = B L⁻ᵀ` and
//!    `G = F F' = B R⁻¹ B'` (symmetric positive semi-definite by construction).
//! 2. Symplectic diagonal scaling: a state scaling `x = T x̃`, `T = diag(t)` with every `t_i` a
//!    power of two (so scaling and unscaling are exact), chosen by coordinate descent to minimise
//!    the Frobenius norm of the scaled Hamiltonian `[[T⁻¹AT, -T⁻¹GT⁻¹], [-TQT, -(T⁻¹AT)']]`.
//!    The solution transforms as `S̃ = T S T`. This matters for badly scaled data such as the
//!    Crazyflie, whose `B` has entries of order 1e5 next to entries of order 1e1.
//!
//! CARE: the matrix sign function of the (scaled) Hamiltonian by Newton's iteration
//! `Z ← (cZ + (cZ)⁻¹)/2` with determinant scaling `c = |det Z|^(-1/2n)` (switched off near
//! convergence), then `S` from the least-squares problem `[Z12; Z22 + I] S = -[Z11 + I; Z21]`
//! (the stable invariant subspace is `ker(sign(H) + I) = range [I; S]`). This is refined by
//! Newton–Kleinman steps in correction form: `A_c' Δ + Δ A_c = -Res(S)`, `S ← S + Δ`, with
//! `A_c = A - G S`; the Lyapunov equations are solved by the sign-function iteration of
//! Roberts (`A_k → -I`, `E_k → 2Δ`), which needs no Schur form. Steps are taken while they
//! lower the residual (at most 6).
//!
//! DARE: the structure-preserving doubling algorithm (SDA, Chu–Fan–Lin–Wang 2004)
//! `A ← A (I + GH)⁻¹ A`, `G ← G + A (I + GH)⁻¹ G A'`, `H ← H + A' H (I + GH)⁻¹ A` from
//! `(A, G, Q)`; `H → S` quadratically. `A` may be singular. It is refined by Newton (Hewer)
//! steps in correction form `A_c' Δ A_c - Δ = -Res(S)`, whose Stein equations are solved by
//! Smith's doubling `X ← X + M'XM`, `M ← M²`. SDA converges to the smallest positive
//! semi-definite solution, which is the stabilizing one exactly when `(A, Q)` is detectable. When
//! it is not (an unobserved mode with `|λ| > 1`, which is allowed), or when the first result is
//! not stabilizing or not accurate to 1e-12, the SDA is run with `Q + ‖Q‖ I` to get a
//! stabilizing starting point and Hewer's iteration is continued from there until it converges
//! to the stabilizing solution of the real problem; the better of the two results is kept.
//!
//! Every solution is checked before it is returned: the closed loop must be stable and the
//! relative residual (see [`care_residual`], [`dare_residual`]) below 1e-6, otherwise
//! [`Error::Numerical`] is returned. The residual is typically 1e-16 to 1e-13; only very badly
//! conditioned problems (for example `‖S‖ ~ 1e12` for a strongly unstable single-input discrete
//! system, where SciPy's own residual is 1e-5 to 1e-7) come near the limit.
//!
//! # Argument checks
//!
//! `A` must be square and non-empty, `B` have as many rows as `A` and at least one column, `Q`
//! be `n × n`, `R` be `m × m`, all finite. `Q` must be symmetric (relative tolerance 1e-10;
//! its symmetric part is used) and positive semi-definite (eigenvalues ≥ -1e-10 · the largest),
//! `R` symmetric positive definite. `(A, B)` must be stabilizable (checked for both equations).
//! `(A, Q)` need not be detectable: a mode of `A` that `Q` does not penalise is fine as long
//! as it is not on the imaginary axis (CARE) or the unit circle (DARE), because only then does
//! no stabilizing solution exist (the Hamiltonian / symplectic pencil has eigenvalues there).
//! Such modes are rejected with an error naming `Q`. The stabilizability and detectability tests
//! use an orthogonal controllability staircase (the uncontrollable modes are the eigenvalues of
//! the block that the inputs never reach, which is the PBH test done without guessing which
//! computed eigenvalues of `A` are "the same"), with relative tolerances: an uncontrollable mode
//! counts as unstable within `1e4 ε ‖A‖_F` of the boundary, and an unobserved mode counts as on
//! the boundary within `√(ε ‖A‖_F ‖A_u‖_F)` of it (`A_u` the unobserved block: this is how far
//! rounding spreads a defective eigenvalue such as the double integrators of the 6DOF model;
//! resp. with `‖·‖` replaced by `max(1, ‖·‖)` for the unit circle). All bad arguments give
//! [`Error::Value`] naming `"A"`, `"B"`, `"Q"` or `"R"`; nothing here panics on user data.
//!
//! The generalized solvers check `S` (`n × m`) and `E` (`n × n`, finite, nonsingular) too, and
//! accept any symmetric `Q`. For an indefinite `Q` the detectability test is replaced by a test
//! of the spectrum itself: a Hamiltonian eigenvalue within `√ε ‖H‖` of the imaginary axis (resp.
//! a symplectic-pencil eigenvalue near the unit circle) means that no stabilizing solution exists
//! and is reported naming `Q`.

use nalgebra::DMatrix;

use crate::error::{Error, Result};

mod care;
mod checks;
mod dare;
mod general;
mod linalg;
mod scaling;
mod sign;
mod staircase;

use care::{care_newton, care_res, care_sign};
use checks::{all_finite, check_args, check_magnitude, check_s};
use dare::{dare_newton, dare_res, dare_sda};
use linalg::{rel, symmetrize};
use scaling::balance;
use staircase::{check_structure, eigenvalues, fmt_mode, uncontrollable_modes};

const EPS: f64 = f64::EPSILON;
/// Relative tolerance of the symmetry test on `Q` and `R`.
const SYM_TOL: f64 = 1e-10;
/// Relative tolerance of the positive semi-definiteness test on `Q`.
const PSD_TOL: f64 = 1e-10;
/// Largest relative residual accepted before a solution is reported as a numerical failure.
const ACCEPT_RESIDUAL: f64 = 1e-6;

/// An LQR design: the gain, the Riccati solution and the closed-loop poles.
#[derive(Debug, Clone, PartialEq)]
pub struct Lqr {
    /// The state-feedback gain (`m × n`) of the control law `u = -K x`.
    pub k: DMatrix<f64>,
    /// The stabilizing solution (`n × n`, symmetric) of the Riccati equation.
    pub s: DMatrix<f64>,
    /// Real parts of the closed-loop poles `eig(A - B K)`, sorted by (real, imaginary) part.
    pub poles_re: Vec<f64>,
    /// Imaginary parts of the closed-loop poles, in the same order as `poles_re`.
    pub poles_im: Vec<f64>,
}

/// Solve the continuous-time algebraic Riccati equation `A'S + SA - S B R⁻¹ B' S + Q = 0` for
/// its stabilizing solution `S` (symmetric, `n × n`).
///
/// `a` is `n × n`, `b` is `n × m`, `q` is `n × n` symmetric positive semi-definite, `r` is
/// `m × m` symmetric positive definite. See the module documentation for the method and the
/// argument checks.
///
/// ```
/// use nalgebra::DMatrix;
/// let one = DMatrix::from_element(1, 1, 1.0);
/// let s = quadrs::riccati::care(&one, &one, &one, &one).unwrap();
/// assert!((s[(0, 0)] - (1.0 + 2f64.sqrt())).abs() < 1e-14);
/// ```
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    Ok(solve(a, b, q, r, false)?.s)
}

/// Solve the discrete-time algebraic Riccati equation
/// `A'SA - S - A'SB (R + B'SB)⁻¹ B'SA + Q = 0` for its stabilizing solution `S`.
///
/// Same argument shapes and requirements as [`care`]; `A` may be singular.
///
/// ```
/// use nalgebra::DMatrix;
/// let one = DMatrix::from_element(1, 1, 1.0);
/// let s = quadrs::riccati::dare(&one, &one, &one, &one).unwrap();
/// assert!((s[(0, 0)] - (1.0 + 5f64.sqrt()) / 2.0).abs() < 1e-14);
/// ```
pub fn dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    Ok(solve(a, b, q, r, true)?.s)
}

/// Continuous-time LQR: `K = R⁻¹ B' S` with `S` from [`care`], for the law `u = -K x`
/// minimising `∫ x'Qx + u'Ru dt`, and the closed-loop poles `eig(A - B K)`.
pub fn lqr(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<Lqr> {
    let sol = solve(a, b, q, r, false)?;
    Ok(Lqr {
        k: sol.k,
        s: sol.s,
        poles_re: sol.poles_re,
        poles_im: sol.poles_im,
    })
}

/// Discrete-time LQR: `K = (R + B'SB)⁻¹ B'SA` with `S` from [`dare`], for the law
/// `u[k] = -K x[k]` minimising `Σ x'Qx + u'Ru`, and the closed-loop poles `eig(A - B K)`.
pub fn dlqr(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<Lqr> {
    let sol = solve(a, b, q, r, true)?;
    Ok(Lqr {
        k: sol.k,
        s: sol.s,
        poles_re: sol.poles_re,
        poles_im: sol.poles_im,
    })
}

/// Solve the generalized continuous-time algebraic Riccati equation
///
/// `A'XE + E'XA - (E'XB + S) R⁻¹ (B'XE + S') + Q = 0`
///
/// for its stabilizing solution (`stabilizing = true`: every generalized eigenvalue of
/// `(A - BK, E)` has `Re λ < 0`) or its anti-stabilizing one (`Re λ > 0`), with the gain
/// `K = R⁻¹ (B'XE + S')`. `S` (`n × m`) defaults to zero, `E` (`n × n`, nonsingular) to the
/// identity. `Q` may be any symmetric matrix; `R` must be symmetric positive definite.
///
/// With `S` and `E` absent (or zero and the identity), `Q` positive semi-definite and
/// `stabilizing`, this is [`lqr`], bit for bit. Returns the gain (`k`), the solution (`s`) and
/// the closed-loop poles sorted by (real, imaginary) part. A problem without the requested
/// solution is refused with [`Error::Value`] (naming `B` when `(A, B)` is not stabilizable,
/// `Q` when the Hamiltonian has eigenvalues on the imaginary axis or its stable subspace is
/// not a graph).
///
/// ```
/// use nalgebra::DMatrix;
/// let one = DMatrix::from_element(1, 1, 1.0);
/// // Indefinite weight q = -0.5: x = 1 + √(1 - 0.5) solves 2x - x² - 0.5 = 0 and a - x < 0.
/// let d = quadrs::riccati::care_general(&one, &one, &(-&one * 0.5), &one, None, None, true)
///     .unwrap();
/// assert!((d.s[(0, 0)] - (1.0 + 0.5f64.sqrt())).abs() < 1e-14);
/// ```
pub fn care_general(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: Option<&DMatrix<f64>>,
    e: Option<&DMatrix<f64>>,
    stabilizing: bool,
) -> Result<Lqr> {
    general::solve_general(a, b, q, r, s, e, false, stabilizing)
}

/// Solve the generalized discrete-time algebraic Riccati equation
///
/// `A'XA - E'XE - (A'XB + S) (R + B'XB)⁻¹ (B'XA + S') + Q = 0`
///
/// for its stabilizing solution (every generalized eigenvalue of `(A - BK, E)` inside the unit
/// circle) or, with `stabilizing = false`, its anti-stabilizing one (all outside), with the gain
/// `K = (R + B'XB)⁻¹ (B'XA + S')`. Arguments and the standard-case identity with [`dlqr`] as
/// for [`care_general`].
///
/// ```
/// use nalgebra::DMatrix;
/// // python-control's indefinite-Q example (solved by SciPy as well).
/// let a = DMatrix::from_row_slice(2, 2, &[-0.6, 0.0, -0.1, -0.4]);
/// let b = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 0.0, 1.0]);
/// let q = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0, 0.0]);
/// let d = quadrs::riccati::dare_general(&a, &b, &q, &DMatrix::identity(2, 2), None, None, true)
///     .unwrap();
/// assert!(d.poles_re.iter().zip(&d.poles_im).all(|(x, y)| x.hypot(*y) < 1.0));
/// ```
pub fn dare_general(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: Option<&DMatrix<f64>>,
    e: Option<&DMatrix<f64>>,
    stabilizing: bool,
) -> Result<Lqr> {
    general::solve_general(a, b, q, r, s, e, true, stabilizing)
}

/// Whether `(A, B)` is stabilizable: every mode of `A` that the inputs cannot reach is stable,
/// i.e. has `Re λ < 0` (continuous time) or `|λ| < 1` (`discrete = true`).
///
/// This is the PBH (Hautus) test, done on the uncontrollable block of an orthogonal
/// controllability staircase (rank decisions with relative tolerance `100 n ε`, after scaling
/// the columns of `B` to `‖A‖_F`); a mode within `1e4 ε ‖A‖_F` (resp. `1e4 ε max(1, ‖A‖_F)`)
/// of the stability boundary counts as unstable. Returns `false` for inconsistent shapes,
/// empty or non-finite matrices, and entries beyond 1e150 in magnitude.
pub fn is_stabilizable(a: &DMatrix<f64>, b: &DMatrix<f64>, discrete: bool) -> bool {
    let n = a.nrows();
    if n == 0 || a.ncols() != n || b.nrows() != n || !all_finite(a) || !all_finite(b) {
        return false;
    }
    if check_magnitude("A", a).is_err() || check_magnitude("B", b).is_err() {
        return false;
    }
    match uncontrollable_modes(a, b) {
        Some(m) => m.any_unstable(discrete, a.norm()).is_none(),
        None => false,
    }
}

/// Whether `(A, C)` is detectable: every mode of `A` that `C` does not see is stable
/// (`Re λ < 0`, resp. `|λ| < 1`). Equivalent to `is_stabilizable(A', C', discrete)`.
///
/// `c` may be an output matrix (`p × n`) or a state weight `Q = C'C` (`n × n`): both give the
/// same answer since `range(Q) = range(C')`. Returns `false` for inconsistent shapes, empty or
/// non-finite matrices.
pub fn is_detectable(a: &DMatrix<f64>, c: &DMatrix<f64>, discrete: bool) -> bool {
    if c.ncols() != a.nrows() {
        return false;
    }
    is_stabilizable(&a.transpose(), &c.transpose(), discrete)
}

/// The relative residual of a CARE solution `S`:
/// `‖A'S + SA - S B R⁻¹ B' S + Q‖_F / (‖Q‖_F + ‖A'S‖_F + ‖SA‖_F + ‖S B R⁻¹ B' S‖_F)`.
///
/// The arguments are checked as for [`care`] (shapes, finiteness, `R` positive definite, `S`
/// `n × n`) but `(A, B)` need not be stabilizable.
pub fn care_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: &DMatrix<f64>,
) -> Result<f64> {
    let p = check_args(a, b, q, r)?;
    check_s(s, p.n)?;
    let sf = s * &p.f;
    let ats = a.transpose() * s;
    let sa = s * a;
    let sgs = &sf * sf.transpose();
    let res = &ats + &sa - &sgs + &p.q;
    Ok(rel(
        res.norm(),
        p.q.norm() + ats.norm() + sa.norm() + sgs.norm(),
    ))
}

/// The relative residual of a DARE solution `S`:
/// `‖A'SA - S - A'SB (R + B'SB)⁻¹ B'SA + Q‖_F / (‖Q‖_F + ‖A'SA‖_F + ‖S‖_F + ‖A'SB (R + B'SB)⁻¹ B'SA‖_F)`.
///
/// Checks as for [`care_residual`]; returns [`Error::Numerical`] if `R + B'SB` is not positive
/// definite.
pub fn dare_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: &DMatrix<f64>,
) -> Result<f64> {
    let p = check_args(a, b, q, r)?;
    check_s(s, p.n)?;
    let (res, denom, _) = dare_res(a, &p.f, &p.q, s)
        .ok_or_else(|| Error::Numerical("R + B'SB is not positive definite".into()))?;
    Ok(rel(res.norm(), denom))
}

// ---------------------------------------------------------------------------------------------
// Driver

struct Candidate {
    s: DMatrix<f64>,
    poles: Vec<(f64, f64)>,
    unstable: Option<(f64, f64)>,
    res: f64,
}

/// Keep `c` if it beats `best`: stabilizing first, then the smaller residual.
fn consider(best: &mut Option<Candidate>, c: Option<Candidate>) {
    if let Some(c) = c {
        let better = match best {
            None => true,
            Some(b) => match (b.unstable, c.unstable) {
                (Some(_), None) => true,
                (None, Some(_)) => false,
                _ => c.res < b.res,
            },
        };
        if better {
            *best = Some(c);
        }
    }
}

struct Solution {
    s: DMatrix<f64>,
    k: DMatrix<f64>,
    poles_re: Vec<f64>,
    poles_im: Vec<f64>,
}

fn solve(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    discrete: bool,
) -> Result<Solution> {
    let p = check_args(a, b, q, r)?;
    let detectable = check_structure(a, b, &p.q, discrete)?;
    let (n, m) = (p.n, p.m);
    let name = if discrete { "DARE" } else { "CARE" };

    // Scaled problem: Ã = T⁻¹AT, F̃ = T⁻¹F, Q̃ = TQT.
    let g = &p.f * p.f.transpose();
    let t = balance(a, &g, &p.q);
    let a_s = DMatrix::from_fn(n, n, |i, j| a[(i, j)] * t[j] / t[i]);
    let f_s = DMatrix::from_fn(n, m, |i, j| p.f[(i, j)] / t[i]);
    let q_s = DMatrix::from_fn(n, n, |i, j| p.q[(i, j)] * t[i] * t[j]);
    let mut g_s = &f_s * f_s.transpose();
    symmetrize(&mut g_s);

    // Candidates are judged in scaled coordinates (exactly similar to the original ones).
    let judge = |s_s: DMatrix<f64>| -> Option<Candidate> {
        let (res, den, acl) = if discrete {
            dare_res(&a_s, &f_s, &q_s, &s_s)?
        } else {
            care_res(&a_s, &f_s, &q_s, &s_s)
        };
        let mut poles = eigenvalues(&acl)?;
        poles.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
        let unstable = poles.iter().copied().find(|z| {
            if discrete {
                z.0.hypot(z.1) >= 1.0
            } else {
                z.0 >= 0.0
            }
        });
        Some(Candidate {
            s: s_s,
            poles,
            unstable,
            res: rel(res.norm(), den),
        })
    };
    let mut best: Option<Candidate> = None;
    let good =
        |b: &Option<Candidate>| matches!(b, Some(c) if c.unstable.is_none() && c.res <= 1e-12);
    if discrete {
        if detectable {
            consider(
                &mut best,
                dare_sda(&a_s, &g_s, &q_s)
                    .map(|s0| dare_newton(&a_s, &f_s, &q_s, s0, 6, false))
                    .and_then(&judge),
            );
        }
        if !good(&best) {
            // Stabilizing start from a better-conditioned detectable problem (Q + δI), then
            // Hewer's iteration on the real one.
            let qn = q_s.norm();
            let gn = g_s.norm();
            let delta = if qn > 0.0 {
                qn
            } else if gn > 0.0 {
                1.0 / gn
            } else {
                1.0
            };
            let q_reg = &q_s + DMatrix::identity(n, n) * delta;
            consider(
                &mut best,
                dare_sda(&a_s, &g_s, &q_reg)
                    .map(|s0| dare_newton(&a_s, &f_s, &q_s, s0, 100, true))
                    .and_then(&judge),
            );
        }
    } else {
        let s0 = care_sign(&a_s, &g_s, &q_s)?;
        consider(&mut best, judge(care_newton(&a_s, &f_s, &q_s, s0, 6)));
    }
    let Some(Candidate {
        s: s_s,
        poles,
        unstable,
        ..
    }) = best
    else {
        return Err(Error::Numerical(format!(
            "{name}: the solver failed (no convergence, or a singular matrix on the way)"
        )));
    };
    if let Some(z) = unstable {
        return Err(Error::Numerical(format!(
            "{name}: the computed solution is not stabilizing (closed-loop pole {}); the problem is too \
             ill-conditioned or too close to having no stabilizing solution",
            fmt_mode(z)
        )));
    }

    // Unscale: S = T⁻¹ S̃ T⁻¹ (exact, powers of two).
    let mut s = DMatrix::from_fn(n, n, |i, j| s_s[(i, j)] / (t[i] * t[j]));
    symmetrize(&mut s);
    if !all_finite(&s) {
        return Err(Error::Numerical(format!(
            "{name}: the solution is not finite"
        )));
    }

    // Gain in the original coordinates.
    let k = if discrete {
        let mut w = &p.r + b.transpose() * &s * b;
        symmetrize(&mut w);
        let chol = w
            .cholesky()
            .ok_or_else(|| Error::Numerical("DLQR: R + B'SB is not positive definite".into()))?;
        chol.solve(&(b.transpose() * &s * a))
    } else {
        let chol =
            p.r.clone()
                .cholesky()
                .ok_or_else(|| Error::Numerical("LQR: R is not positive definite".into()))?;
        chol.solve(&(b.transpose() * &s))
    };

    // Final acceptance test in the original coordinates.
    let resid = if discrete {
        dare_res(a, &p.f, &p.q, &s).map(|(res, den, _)| rel(res.norm(), den))
    } else {
        let (res, den, _) = care_res(a, &p.f, &p.q, &s);
        Some(rel(res.norm(), den))
    };
    match resid {
        Some(x) if x <= ACCEPT_RESIDUAL => {}
        Some(x) => {
            return Err(Error::Numerical(format!(
                "{name}: the solver did not reach an accurate solution (relative residual {x:.3e})"
            )))
        }
        None => {
            return Err(Error::Numerical(format!(
                "{name}: R + B'SB is not positive definite"
            )))
        }
    }

    Ok(Solution {
        s,
        k,
        poles_re: poles.iter().map(|z| z.0).collect(),
        poles_im: poles.iter().map(|z| z.1).collect(),
    })
}

#[cfg(test)]
mod tests;
