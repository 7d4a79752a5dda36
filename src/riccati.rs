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

use nalgebra::linalg::{Schur, SymmetricEigen, SVD};
use nalgebra::DMatrix;

use crate::error::{Error, Result};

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

/// Whether `(A, B)` is stabilizable: every mode of `A` that the inputs cannot reach is stable,
/// i.e. has `Re λ < 0` (continuous time) or `|λ| < 1` (`discrete = true`).
///
/// This is the PBH (Hautus) test, done on the uncontrollable block of an orthogonal
/// controllability staircase (rank decisions with relative tolerance `100 n ε`, after scaling
/// the columns of `B` to `‖A‖_F`); a mode within `1e4 ε ‖A‖_F` (resp. `1e4 ε max(1, ‖A‖_F)`)
/// of the stability boundary counts as unstable. Returns `false` for inconsistent shapes,
/// empty or non-finite matrices.
pub fn is_stabilizable(a: &DMatrix<f64>, b: &DMatrix<f64>, discrete: bool) -> bool {
    let n = a.nrows();
    if n == 0 || a.ncols() != n || b.nrows() != n || !all_finite(a) || !all_finite(b) {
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
// Validation

/// The checked problem: symmetric parts of Q and R, and the whitened input matrix F = B L⁻ᵀ.
struct Problem {
    n: usize,
    m: usize,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    f: DMatrix<f64>,
}

fn all_finite(x: &DMatrix<f64>) -> bool {
    x.iter().all(|v| v.is_finite())
}

fn check_finite(arg: &str, x: &DMatrix<f64>) -> Result<()> {
    // Column-major storage: element k is at (k % nrows, k / nrows).
    match x.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(k) => {
            let (i, j) = (k % x.nrows().max(1), k / x.nrows().max(1));
            Err(Error::value(
                arg,
                format!("must be finite; entry ({i}, {j}) is {}", x[k]),
            ))
        }
    }
}

fn shape(x: &DMatrix<f64>) -> String {
    format!("{}×{}", x.nrows(), x.ncols())
}

fn max_abs(x: &DMatrix<f64>) -> f64 {
    x.iter().fold(0.0, |acc, v| acc.max(v.abs()))
}

/// Check symmetry with relative tolerance and return the symmetric part.
fn symmetric_part(arg: &str, x: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
    let asym = max_abs(&(x - x.transpose()));
    if asym > SYM_TOL * max_abs(x) {
        return Err(Error::value(
            arg,
            format!(
                "must be {what}; it is not symmetric (max |{arg} - {arg}'| = {asym:.3e}, max |{arg}| = {:.3e})",
                max_abs(x)
            ),
        ));
    }
    Ok((x + x.transpose()) * 0.5)
}

fn sym_eigenvalues(x: &DMatrix<f64>) -> Option<Vec<f64>> {
    let n = x.nrows();
    SymmetricEigen::try_new(x.clone(), EPS, 1000 * (n + 10))
        .map(|e| e.eigenvalues.iter().copied().collect())
}

/// Shapes, finiteness, symmetry and definiteness of the four arguments.
fn check_args(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Problem> {
    let n = a.nrows();
    if n == 0 || a.ncols() == 0 {
        return Err(Error::value(
            "A",
            format!("must be a non-empty square matrix, got {}", shape(a)),
        ));
    }
    if a.ncols() != n {
        return Err(Error::value(
            "A",
            format!("must be square, got {}", shape(a)),
        ));
    }
    check_finite("A", a)?;
    if b.nrows() != n {
        return Err(Error::value(
            "B",
            format!("must have as many rows as A ({n}), got {}", shape(b)),
        ));
    }
    let m = b.ncols();
    if m == 0 {
        return Err(Error::value(
            "B",
            format!("must have at least one column (input), got {}", shape(b)),
        ));
    }
    check_finite("B", b)?;
    if q.nrows() != n || q.ncols() != n {
        return Err(Error::value(
            "Q",
            format!("must be {n}×{n} like A, got {}", shape(q)),
        ));
    }
    check_finite("Q", q)?;
    if r.nrows() != m || r.ncols() != m {
        return Err(Error::value(
            "R",
            format!("must be {m}×{m} (B has {m} columns), got {}", shape(r)),
        ));
    }
    check_finite("R", r)?;

    let qs = symmetric_part("Q", q, "symmetric positive semi-definite")?;
    let qe = sym_eigenvalues(&qs)
        .ok_or_else(|| Error::Numerical("eigenvalues of Q did not converge".into()))?;
    let qmin = qe.iter().copied().fold(f64::INFINITY, f64::min);
    let qmax = qe.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    if qmin < -PSD_TOL * qmax {
        return Err(Error::value(
            "Q",
            format!(
                "must be symmetric positive semi-definite; its smallest eigenvalue is {qmin:.6e}"
            ),
        ));
    }

    let rs = symmetric_part("R", r, "symmetric positive definite")?;
    let re = sym_eigenvalues(&rs)
        .ok_or_else(|| Error::Numerical("eigenvalues of R did not converge".into()))?;
    let rmin = re.iter().copied().fold(f64::INFINITY, f64::min);
    let rmax = re.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if rmin.is_nan() || rmin <= 100.0 * m as f64 * EPS * rmax {
        return Err(Error::value(
            "R",
            format!("must be symmetric positive definite; its eigenvalues range from {rmin:.6e} to {rmax:.6e}"),
        ));
    }
    let chol = rs.clone().cholesky().ok_or_else(|| {
        Error::value(
            "R",
            "must be symmetric positive definite; its Cholesky factorization failed",
        )
    })?;
    // F = B L⁻ᵀ, i.e. F' = L⁻¹ B'.
    let l = chol.l();
    let ft = l.solve_lower_triangular(&b.transpose()).ok_or_else(|| {
        Error::value(
            "R",
            "must be symmetric positive definite; its Cholesky factor is singular",
        )
    })?;
    Ok(Problem {
        n,
        m,
        q: qs,
        r: rs,
        f: ft.transpose(),
    })
}

fn check_s(s: &DMatrix<f64>, n: usize) -> Result<()> {
    if s.nrows() != n || s.ncols() != n {
        return Err(Error::value(
            "S",
            format!("must be {n}×{n} like A, got {}", shape(s)),
        ));
    }
    check_finite("S", s)
}

fn fmt_mode(z: (f64, f64)) -> String {
    if z.1 == 0.0 {
        format!("{:.6e}", z.0)
    } else {
        format!("{:.6e}{:+.6e}i", z.0, z.1)
    }
}

/// The uncontrollable modes of a pair and the Frobenius norm of the block they come from.
struct Modes {
    modes: Vec<(f64, f64)>,
    block_norm: f64,
}

impl Modes {
    /// Whether some mode is unstable (`Re λ ≥ 0`, resp. `|λ| ≥ 1`), with a margin of about
    /// `1e4 ε ‖A‖` for rounding errors.
    fn any_unstable(&self, discrete: bool, norm_a: f64) -> Option<(f64, f64)> {
        let d = 1e4 * EPS * if discrete { norm_a.max(1.0) } else { norm_a };
        self.modes.iter().copied().find(|z| {
            if discrete {
                z.0.hypot(z.1) >= 1.0 - d
            } else {
                z.0 >= -d
            }
        })
    }

    /// Whether some mode is on the stability boundary (imaginary axis, resp. unit circle),
    /// within `√(ε ‖A‖ ‖block‖)`: the spread of a defective (Jordan) eigenvalue under rounding.
    fn any_on_boundary(&self, discrete: bool, norm_a: f64) -> Option<(f64, f64)> {
        let d = if discrete {
            (EPS * norm_a.max(1.0) * self.block_norm.max(1.0)).sqrt()
        } else {
            (EPS * norm_a * self.block_norm).sqrt()
        };
        self.modes.iter().copied().find(|z| {
            if discrete {
                (z.0.hypot(z.1) - 1.0).abs() <= d
            } else {
                z.0.abs() <= d
            }
        })
    }
}

/// Stabilizability and the no-unobservable-mode-on-the-boundary condition. Returns whether
/// `(A, Q)` is detectable in the usual sense.
fn check_structure(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    discrete: bool,
) -> Result<bool> {
    let na = a.norm();
    let unc = uncontrollable_modes(a, b).ok_or_else(|| {
        Error::Numerical("the controllability staircase of (A, B) did not converge".into())
    })?;
    if let Some(z) = unc.any_unstable(discrete, na) {
        let region = if discrete {
            "|λ| ≥ 1"
        } else {
            "Re λ ≥ 0"
        };
        return Err(Error::value(
            "B",
            format!(
                "(A, B) is not stabilizable: A has the mode λ = {} ({region}) that no input reaches, \
                 so no stabilizing Riccati solution exists",
                fmt_mode(z)
            ),
        ));
    }
    let unobs = uncontrollable_modes(&a.transpose(), q).ok_or_else(|| {
        Error::Numerical("the observability staircase of (A, Q) did not converge".into())
    })?;
    if let Some(z) = unobs.any_on_boundary(discrete, na) {
        let region = if discrete {
            "on the unit circle"
        } else {
            "on the imaginary axis"
        };
        return Err(Error::value(
            "Q",
            format!(
                "(A, Q) has the mode λ = {} {region} that Q does not penalise, so the Riccati equation \
                 has no stabilizing solution; give that mode some weight in Q",
                fmt_mode(z)
            ),
        ));
    }
    Ok(unobs.any_unstable(discrete, na).is_none())
}

// ---------------------------------------------------------------------------------------------
// Controllability staircase and eigenvalues

fn eigenvalues(x: &DMatrix<f64>) -> Option<Vec<(f64, f64)>> {
    let n = x.nrows();
    if n == 0 {
        return Some(Vec::new());
    }
    if !all_finite(x) {
        return None;
    }
    let schur = Schur::try_new(x.clone(), EPS, 1000 * (n + 10))?;
    let ev = schur.complex_eigenvalues();
    let out: Vec<(f64, f64)> = ev.iter().map(|z| (z.re, z.im)).collect();
    if out.iter().all(|z| z.0.is_finite() && z.1.is_finite()) {
        Some(out)
    } else {
        None
    }
}

/// The eigenvalues of the uncontrollable part of `(A, B)` (empty if controllable), from an
/// orthogonal staircase reduction. `None` if an SVD or eigenvalue iteration failed.
fn uncontrollable_modes(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Option<Modes> {
    let n = a.nrows();
    let na = a.norm();
    // Column scaling of B does not change controllability; bring each column to ‖A‖.
    let target = if na > 0.0 { na } else { 1.0 };
    let mut bs = b.clone();
    for mut col in bs.column_iter_mut() {
        let c = col.norm();
        if c > 0.0 {
            col *= target / c;
        }
    }
    let tol = 100.0 * n as f64 * EPS * na.max(bs.norm());
    let mut ar = a.clone();
    let mut br = bs;
    loop {
        let k = ar.nrows();
        if k == 0 {
            return Some(Modes {
                modes: Vec::new(),
                block_norm: 0.0,
            });
        }
        let p = br.ncols();
        if p == 0 {
            return eigenvalues(&ar).map(|modes| Modes {
                modes,
                block_norm: ar.norm(),
            });
        }
        // Pad to k × max(k, p) so that U is the full k × k orthogonal factor.
        let w = k.max(p);
        let mut padded = DMatrix::zeros(k, w);
        padded.view_mut((0, 0), (k, p)).copy_from(&br);
        let svd = SVD::try_new(padded, true, false, EPS, 1000 * (w + 10))?;
        let u = svd.u?;
        let rank = svd.singular_values.iter().filter(|&&s| s > tol).count();
        if rank == 0 {
            return eigenvalues(&ar).map(|modes| Modes {
                modes,
                block_norm: ar.norm(),
            });
        }
        if rank >= k {
            return Some(Modes {
                modes: Vec::new(),
                block_norm: 0.0,
            });
        }
        let at = u.transpose() * &ar * &u;
        br = at.view((rank, 0), (k - rank, rank)).into_owned();
        ar = at.view((rank, rank), (k - rank, k - rank)).into_owned();
    }
}

// ---------------------------------------------------------------------------------------------
// Scaling

/// Power-of-two state scaling `t` minimising the Frobenius norm of the scaled Hamiltonian
/// (coordinate descent; each coordinate problem is convex in `ln t_i²`).
fn balance(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> Vec<f64> {
    let n = a.nrows();
    let mut t = vec![1.0f64; n];
    for _sweep in 0..20 {
        let mut changed = false;
        for i in 0..n {
            let (mut al, mut be) = (0.0f64, 0.0f64);
            for j in 0..n {
                if j == i {
                    continue;
                }
                let tj2 = t[j] * t[j];
                al += 2.0 * (a[(i, j)].powi(2) * tj2 + g[(i, j)].powi(2) / tj2);
                be += 2.0 * (a[(j, i)].powi(2) / tj2 + q[(i, j)].powi(2) * tj2);
            }
            let c = g[(i, i)].powi(2);
            let d = q[(i, i)].powi(2);
            if !(al + c > 0.0 && be + d > 0.0 && (al + be + c + d).is_finite()) {
                continue;
            }
            // f(e) for t_i = 2^e, u = 4^e: convex in e; walk to its minimum over the integers.
            let f = |e: i32| {
                let u = 4f64.powi(e);
                al / u + be * u + c / (u * u) + d * u * u
            };
            let mut e = t[i].log2().round() as i32;
            let mut fe = f(e);
            for step in [1, -1] {
                loop {
                    let next = e + step;
                    if !(-60..=60).contains(&next) {
                        break;
                    }
                    let fnext = f(next);
                    if fnext < fe {
                        e = next;
                        fe = fnext;
                    } else {
                        break;
                    }
                }
            }
            let ti = 2f64.powi(e);
            if ti != t[i] {
                t[i] = ti;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    t
}

// ---------------------------------------------------------------------------------------------
// Small helpers

fn rel(num: f64, den: f64) -> f64 {
    if den > 0.0 {
        num / den
    } else if num == 0.0 {
        0.0
    } else {
        f64::INFINITY
    }
}

fn symmetrize(x: &mut DMatrix<f64>) {
    let n = x.nrows();
    for i in 0..n {
        for j in (i + 1)..n {
            let v = 0.5 * (x[(i, j)] + x[(j, i)]);
            x[(i, j)] = v;
            x[(j, i)] = v;
        }
    }
}

/// Inverse and ln|det| by Gauss–Jordan elimination with partial pivoting (on a row-major
/// `[X | I]` work array; several times faster than a generic LU for these small sizes).
/// `None` if `x` is singular or the result is not finite.
fn inverse_logdet(x: &DMatrix<f64>) -> Option<(DMatrix<f64>, f64)> {
    let n = x.nrows();
    let w = 2 * n;
    let mut aug = vec![0.0f64; n * w];
    for i in 0..n {
        for j in 0..n {
            aug[i * w + j] = x[(i, j)];
        }
        aug[i * w + n + i] = 1.0;
    }
    let mut ld = 0.0;
    for k in 0..n {
        let mut p = k;
        let mut best = aug[k * w + k].abs();
        for i in (k + 1)..n {
            let v = aug[i * w + k].abs();
            if v > best {
                best = v;
                p = i;
            }
        }
        if best == 0.0 || !best.is_finite() {
            return None;
        }
        if p != k {
            for j in 0..w {
                aug.swap(k * w + j, p * w + j);
            }
        }
        let piv = aug[k * w + k];
        ld += piv.abs().ln();
        let inv_piv = 1.0 / piv;
        for v in &mut aug[k * w + k..(k + 1) * w] {
            *v *= inv_piv;
        }
        let pivot_row: Vec<f64> = aug[k * w + k..(k + 1) * w].to_vec();
        for i in 0..n {
            if i == k {
                continue;
            }
            let row = &mut aug[i * w + k..(i + 1) * w];
            let factor = row[0];
            if factor != 0.0 {
                for (r, pr) in row.iter_mut().zip(&pivot_row) {
                    *r -= factor * pr;
                }
            }
        }
    }
    let inv = DMatrix::from_fn(n, n, |i, j| aug[i * w + n + j]);
    if all_finite(&inv) {
        Some((inv, ld))
    } else {
        None
    }
}

// ---------------------------------------------------------------------------------------------
// CARE

/// CARE residual in whitened form: `Res = A'S + SA - (SF)(SF)' + Q`, the denominator of the
/// relative residual, and the closed-loop matrix `A - F (SF)'`.
fn care_res(
    a: &DMatrix<f64>,
    f: &DMatrix<f64>,
    q: &DMatrix<f64>,
    s: &DMatrix<f64>,
) -> (DMatrix<f64>, f64, DMatrix<f64>) {
    let sf = s * f;
    let ats = a.transpose() * s;
    let sa = s * a;
    let sgs = &sf * sf.transpose();
    let mut res = &ats + &sa - &sgs + q;
    symmetrize(&mut res);
    let denom = q.norm() + ats.norm() + sa.norm() + sgs.norm();
    let acl = a - f * sf.transpose();
    (res, denom, acl)
}

/// Solve `A'X + XA + E = 0` for stable `A` by the sign-function iteration (Roberts).
fn lyap_sign(a: &DMatrix<f64>, e: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut ak = a.clone();
    let mut ek = e.clone();
    let mut scale = true;
    let mut finishing = 0;
    for _ in 0..100 {
        let (inv, ld) = inverse_logdet(&ak)?;
        let c = if scale { (-ld / n as f64).exp() } else { 1.0 };
        if !(c.is_finite() && c > 0.0) {
            return None;
        }
        let anew = (&ak * c + &inv * (1.0 / c)) * 0.5;
        let mut enew = (&ek * c + inv.transpose() * &ek * &inv * (1.0 / c)) * 0.5;
        symmetrize(&mut enew);
        let diff = (&anew - &ak).norm() / anew.norm().max(f64::MIN_POSITIVE);
        ak = anew;
        ek = enew;
        if !all_finite(&ak) || !all_finite(&ek) {
            return None;
        }
        if diff < 1e-2 {
            scale = false;
        }
        if diff < 1e-9 {
            finishing += 1;
            if finishing >= 2 {
                break;
            }
        }
    }
    // A_k must have converged to -I (A stable).
    let dev = (&ak + DMatrix::identity(n, n)).norm();
    if dev > 1e-6 * (n as f64).sqrt() {
        return None;
    }
    Some(ek * 0.5)
}

/// Stabilizing CARE solution (scaled coordinates) by the Hamiltonian sign function.
fn care_sign(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let nn = 2 * n;
    let mut z = DMatrix::zeros(nn, nn);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-g));
    z.view_mut((n, 0), (n, n)).copy_from(&(-q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let fail = || {
        Error::Numerical(
            "CARE: the sign-function iteration of the Hamiltonian failed (eigenvalues on or \
             too close to the imaginary axis)"
                .into(),
        )
    };
    let mut scale = true;
    let mut converged = false;
    let mut finishing = 0;
    for _ in 0..200 {
        let (inv, ld) = inverse_logdet(&z).ok_or_else(fail)?;
        let c = if scale { (-ld / nn as f64).exp() } else { 1.0 };
        if !(c.is_finite() && c > 0.0) {
            return Err(fail());
        }
        let znew = (&z * c + inv * (1.0 / c)) * 0.5;
        let diff = (&znew - &z).norm() / znew.norm().max(f64::MIN_POSITIVE);
        z = znew;
        if !all_finite(&z) {
            return Err(fail());
        }
        if diff < 1e-2 {
            scale = false;
        }
        if diff < 1e-10 {
            finishing += 1;
            if finishing >= 2 {
                converged = true;
                break;
            }
        }
    }
    if !converged {
        return Err(fail());
    }
    // [Z12; Z22 + I] S = -[Z11 + I; Z21]
    let mut lhs = DMatrix::zeros(nn, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&z.view((0, n), (n, n)));
    let mut z22 = z.view((n, n), (n, n)).into_owned();
    let mut z11 = z.view((0, 0), (n, n)).into_owned();
    for i in 0..n {
        z22[(i, i)] += 1.0;
        z11[(i, i)] += 1.0;
    }
    lhs.view_mut((n, 0), (n, n)).copy_from(&z22);
    let mut rhs = DMatrix::zeros(nn, n);
    rhs.view_mut((0, 0), (n, n)).copy_from(&(-z11));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-z.view((n, 0), (n, n)).into_owned()));
    let qr = lhs.qr();
    qr.q_tr_mul(&mut rhs);
    let rr = qr.r();
    let dmax = (0..n).map(|i| rr[(i, i)].abs()).fold(0.0, f64::max);
    let dmin = (0..n)
        .map(|i| rr[(i, i)].abs())
        .fold(f64::INFINITY, f64::min);
    if dmin.is_nan() || dmin <= 1e3 * EPS * dmax {
        return Err(Error::Numerical(
            "CARE: the stable invariant subspace of the Hamiltonian is not a graph [I; S] (no stabilizing solution)".into(),
        ));
    }
    let mut s = rr
        .solve_upper_triangular(&rhs.rows(0, n).into_owned())
        .ok_or_else(fail)?;
    symmetrize(&mut s);
    if !all_finite(&s) {
        return Err(fail());
    }
    Ok(s)
}

/// Newton–Kleinman refinement (correction form) while it lowers the residual.
fn care_newton(
    a: &DMatrix<f64>,
    f: &DMatrix<f64>,
    q: &DMatrix<f64>,
    mut s: DMatrix<f64>,
    steps: usize,
) -> DMatrix<f64> {
    let (mut res, denom, mut acl) = care_res(a, f, q, &s);
    let mut r = rel(res.norm(), denom);
    for _ in 0..steps {
        if r <= 4.0 * EPS {
            break;
        }
        let Some(delta) = lyap_sign(&acl, &res) else {
            break;
        };
        let mut s_new = &s + delta;
        symmetrize(&mut s_new);
        let (res_new, denom_new, acl_new) = care_res(a, f, q, &s_new);
        let r_new = rel(res_new.norm(), denom_new);
        if r_new.is_nan() || r_new >= r {
            break;
        }
        s = s_new;
        res = res_new;
        acl = acl_new;
        r = r_new;
    }
    s
}

// ---------------------------------------------------------------------------------------------
// DARE

/// DARE residual in whitened form (`R = I`): `Res = A'SA - S - A'SF (I + F'SF)⁻¹ F'SA + Q`, the
/// denominator of the relative residual, and the closed-loop matrix `A - F K`.
fn dare_res(
    a: &DMatrix<f64>,
    f: &DMatrix<f64>,
    q: &DMatrix<f64>,
    s: &DMatrix<f64>,
) -> Option<(DMatrix<f64>, f64, DMatrix<f64>)> {
    let m = f.ncols();
    let sf = s * f;
    let mut w = f.transpose() * &sf;
    for i in 0..m {
        w[(i, i)] += 1.0;
    }
    symmetrize(&mut w);
    let chol = w.cholesky()?;
    let sa = s * a;
    let ftsa = f.transpose() * &sa; // m × n
    let k = chol.solve(&ftsa);
    let atsa = a.transpose() * &sa;
    let corr = ftsa.transpose() * &k;
    let mut res = &atsa - s - &corr + q;
    symmetrize(&mut res);
    let denom = q.norm() + atsa.norm() + s.norm() + corr.norm();
    let acl = a - f * k;
    Some((res, denom, acl))
}

/// Solve `X = M'XM + E` for Schur-stable `M` by Smith's doubling.
fn stein_smith(m0: &DMatrix<f64>, e: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let mut x = e.clone();
    let mut m = m0.clone();
    for _ in 0..80 {
        let inc = m.transpose() * &x * &m;
        x += &inc;
        symmetrize(&mut x);
        m = &m * &m;
        if !all_finite(&x) || !all_finite(&m) {
            return None;
        }
        if inc.norm() <= EPS * x.norm() && m.norm() < 1e-3 {
            return Some(x);
        }
        if m.norm() == 0.0 {
            return Some(x);
        }
    }
    None
}

/// Structure-preserving doubling for the DARE (scaled coordinates). Returns `H_∞`.
fn dare_sda(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = a.nrows();
    let mut ak = a.clone();
    let mut gk = g.clone();
    let mut hk = q.clone();
    for _ in 0..100 {
        let mut w = &gk * &hk;
        for i in 0..n {
            w[(i, i)] += 1.0;
        }
        let lu = w.lu();
        let v1 = lu.solve(&ak)?; // W⁻¹ A
        let v2 = lu.solve(&gk)?; // W⁻¹ G
        let a_new = &ak * &v1;
        let mut g_new = &gk + &ak * &v2 * ak.transpose();
        let mut h_new = &hk + ak.transpose() * &hk * &v1;
        symmetrize(&mut g_new);
        symmetrize(&mut h_new);
        if !all_finite(&a_new) || !all_finite(&g_new) || !all_finite(&h_new) {
            return None;
        }
        let diff = (&h_new - &hk).norm();
        let hn = h_new.norm();
        ak = a_new;
        gk = g_new;
        hk = h_new;
        if diff <= 1e-15 * hn || ak.norm() == 0.0 {
            return Some(hk);
        }
    }
    None
}

/// Newton (Hewer) refinement in correction form. With `hewer`, first iterate from a stabilizing
/// start until the steps stop shrinking (Hewer's monotone iteration converges from any
/// stabilizing start); then, or directly, take steps while they lower the residual.
fn dare_newton(
    a: &DMatrix<f64>,
    f: &DMatrix<f64>,
    q: &DMatrix<f64>,
    mut s: DMatrix<f64>,
    steps: usize,
    hewer: bool,
) -> DMatrix<f64> {
    if hewer {
        let mut last = f64::INFINITY;
        for _ in 0..steps {
            let Some((res, _, acl)) = dare_res(a, f, q, &s) else {
                break;
            };
            let Some(delta) = stein_smith(&acl, &res) else {
                break;
            };
            let dn = delta.norm();
            let s_new = &s + delta;
            if !all_finite(&s_new) {
                break;
            }
            s = s_new;
            symmetrize(&mut s);
            if dn <= 1e-13 * s.norm() || dn >= last && dn <= 1e-8 * s.norm() {
                break;
            }
            last = dn;
        }
    }
    let Some((mut res, denom, mut acl)) = dare_res(a, f, q, &s) else {
        return s;
    };
    let mut r = rel(res.norm(), denom);
    for _ in 0..6 {
        if r <= 4.0 * EPS {
            break;
        }
        let Some(delta) = stein_smith(&acl, &res) else {
            break;
        };
        let mut s_new = &s + delta;
        symmetrize(&mut s_new);
        let Some((res_new, denom_new, acl_new)) = dare_res(a, f, q, &s_new) else {
            break;
        };
        let r_new = rel(res_new.norm(), denom_new);
        if r_new.is_nan() || r_new >= r {
            break;
        }
        s = s_new;
        res = res_new;
        acl = acl_new;
        r = r_new;
    }
    s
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
mod tests {
    use super::*;

    // ---- test systems ------------------------------------------------------------------------

    /// The corrected 6DOF model of CONVENTIONS: A (12×12), B (12×4).
    fn model6(m: f64, ix: f64, iy: f64, iz: f64, g: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let mut a = DMatrix::zeros(12, 12);
        a[(0, 3)] = 1.0;
        a[(1, 4)] = 1.0;
        a[(2, 5)] = 1.0;
        a[(3, 7)] = -g;
        a[(4, 6)] = g;
        a[(6, 9)] = 1.0;
        a[(7, 10)] = 1.0;
        a[(8, 11)] = 1.0;
        let mut b = DMatrix::zeros(12, 4);
        b[(5, 0)] = -1.0 / m;
        b[(9, 1)] = 1.0 / ix;
        b[(10, 2)] = 1.0 / iy;
        b[(11, 3)] = 1.0 / iz;
        (a, b)
    }

    fn f450() -> (DMatrix<f64>, DMatrix<f64>) {
        model6(0.468, 4.856e-3, 4.856e-3, 8.801e-3, 9.81)
    }

    fn crazyflie() -> (DMatrix<f64>, DMatrix<f64>) {
        model6(0.027, 16.571710e-6, 16.655602e-6, 29.261652e-6, 9.81)
    }

    /// Bryson's rule: Q = diag(1/x_max²), R = diag(1/u_max²), u_max from the hover thrust.
    fn bryson(m: f64, arm: f64, c: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let xmax = [0.1, 0.1, 0.1, 0.5, 0.5, 0.5, 0.1, 0.1, 0.2, 1.0, 1.0, 2.0];
        let f = 0.25 * m * 9.81;
        let umax = [0.5 * m * 9.81, arm * f, arm * f, c * f];
        let q = DMatrix::from_fn(12, 12, |i, j| {
            if i == j {
                1.0 / (xmax[i] * xmax[i])
            } else {
                0.0
            }
        });
        let r = DMatrix::from_fn(4, 4, |i, j| {
            if i == j {
                1.0 / (umax[i] * umax[i])
            } else {
                0.0
            }
        });
        (q, r)
    }

    /// Zero-order-hold discretization by the (here finite) exponential series of [[A, B], [0, 0]].
    fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let (n, m) = (a.nrows(), b.ncols());
        let mut big = DMatrix::zeros(n + m, n + m);
        big.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
        big.view_mut((0, n), (n, m)).copy_from(&(b * dt));
        let mut term = DMatrix::identity(n + m, n + m);
        let mut e = term.clone();
        for k in 1..40 {
            term = &term * &big / k as f64;
            e += &term;
        }
        (
            e.view((0, 0), (n, n)).into_owned(),
            e.view((0, n), (n, m)).into_owned(),
        )
    }

    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let u = self.uniform().max(1e-300);
            let v = self.uniform();
            (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
        }
        fn matrix(&mut self, r: usize, c: usize) -> DMatrix<f64> {
            DMatrix::from_fn(r, c, |_, _| self.normal())
        }
    }

    fn eye(n: usize) -> DMatrix<f64> {
        DMatrix::identity(n, n)
    }

    fn m1(x: f64) -> DMatrix<f64> {
        DMatrix::from_element(1, 1, x)
    }

    fn is_symmetric(s: &DMatrix<f64>) -> bool {
        s == &s.transpose()
    }

    /// Check an LQR design: residual, symmetry, stability, K formula, sorted poles.
    fn check_design(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        discrete: bool,
    ) -> f64 {
        let d = if discrete {
            dlqr(a, b, q, r)
        } else {
            lqr(a, b, q, r)
        }
        .unwrap();
        assert!(is_symmetric(&d.s));
        let res = if discrete {
            dare_residual(a, b, q, r, &d.s)
        } else {
            care_residual(a, b, q, r, &d.s)
        }
        .unwrap();
        assert!(res <= 1e-10, "relative residual {res:e}");
        let k_ref = if discrete {
            (r + b.transpose() * &d.s * b).try_inverse().unwrap() * b.transpose() * &d.s * a
        } else {
            r.clone().try_inverse().unwrap() * b.transpose() * &d.s
        };
        assert!(
            (&d.k - &k_ref).norm() <= 1e-9 * k_ref.norm().max(1e-300),
            "K formula"
        );
        let n = a.nrows();
        assert_eq!(d.poles_re.len(), n);
        assert_eq!(d.poles_im.len(), n);
        for i in 0..n {
            let stable = if discrete {
                d.poles_re[i].hypot(d.poles_im[i]) < 1.0
            } else {
                d.poles_re[i] < 0.0
            };
            assert!(stable, "pole {} {}", d.poles_re[i], d.poles_im[i]);
            if i > 0 {
                let prev = (d.poles_re[i - 1], d.poles_im[i - 1]);
                assert!(
                    prev.0 < d.poles_re[i] || (prev.0 == d.poles_re[i] && prev.1 <= d.poles_im[i])
                );
            }
        }
        // The poles are those of A - B K (to the accuracy of an unbalanced eigensolver).
        let acl = a - b * &d.k;
        let ev = eigenvalues(&acl).unwrap();
        let scale = acl.norm().max(1.0);
        let trace: f64 = d.poles_re.iter().sum();
        assert!((trace - acl.trace()).abs() <= 1e-9 * scale, "trace");
        for (i, z) in ev.iter().enumerate() {
            let near =
                (0..n).any(|j| (d.poles_re[j] - z.0).hypot(d.poles_im[j] - z.1) <= 1e-6 * scale);
            assert!(near, "pole {i} {z:?} not found");
        }
        res
    }

    fn value_err(r: Result<DMatrix<f64>>, arg: &str, needle: &str) {
        match r {
            Err(Error::Value { arg: got, msg }) => {
                assert_eq!(got, arg, "message: {msg}");
                assert!(msg.contains(needle), "message {msg:?} lacks {needle:?}");
            }
            other => panic!("expected a ValueError on {arg}, got {other:?}"),
        }
    }

    // ---- closed forms ------------------------------------------------------------------------

    #[test]
    fn scalar_closed_forms() {
        // Continuous: 2as - s²b²/r + q = 0 → s = r (a + √(a² + b²q/r)) / b².
        for &(a, b, q, r) in &[
            (1.0, 1.0, 1.0, 1.0),
            (-2.0, 0.5, 3.0, 0.1),
            (0.0, 1.0, 1.0, 1.0),
            (5.0, 1e3, 1e-2, 7.0),
        ] {
            let s = care(&m1(a), &m1(b), &m1(q), &m1(r)).unwrap()[(0, 0)];
            let want = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
            assert!(
                (s - want).abs() <= 1e-13 * want.abs(),
                "care {a} {b} {q} {r}: {s} vs {want}"
            );
        }
        assert!(
            (care(&m1(1.0), &m1(1.0), &m1(1.0), &m1(1.0)).unwrap()[(0, 0)] - (1.0 + 2f64.sqrt()))
                .abs()
                < 1e-14
        );
        // Discrete, a = b = q = r = 1: s² - s - 1 = 0 → golden ratio.
        let s = dare(&m1(1.0), &m1(1.0), &m1(1.0), &m1(1.0)).unwrap()[(0, 0)];
        assert!((s - (1.0 + 5f64.sqrt()) / 2.0).abs() < 1e-14);
        // Discrete general scalar: b²s² + (r(1 - a²) - qb²)s - qr = 0.
        for &(a, b, q, r) in &[
            (2.0, 1.0, 1.0, 1.0),
            (0.5, 2.0, 3.0, 0.5),
            (0.0, 1.0, 1.0, 1.0),
            (1.0, 1e3, 1e-2, 7.0),
        ] {
            let s = dare(&m1(a), &m1(b), &m1(q), &m1(r)).unwrap()[(0, 0)];
            let (qa, qb, qc) = (b * b, r * (1.0 - a * a) - q * b * b, -q * r);
            let want = (-qb + (qb * qb - 4.0 * qa * qc).sqrt()) / (2.0 * qa);
            assert!(
                (s - want).abs() <= 1e-12 * want.abs(),
                "dare {a} {b} {q} {r}: {s} vs {want}"
            );
        }
        // LQR gain a=b=q=r=1: K = 1 + √2, pole -√2.
        let d = lqr(&m1(1.0), &m1(1.0), &m1(1.0), &m1(1.0)).unwrap();
        assert!((d.k[(0, 0)] - (1.0 + 2f64.sqrt())).abs() < 1e-14);
        assert!((d.poles_re[0] + 2f64.sqrt()).abs() < 1e-14 && d.poles_im[0] == 0.0);
    }

    #[test]
    fn double_integrator_closed_form() {
        // ẍ = u, Q = I, R = 1: S = [[√3, 1], [1, √3]], K = [1, √3].
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let d = lqr(&a, &b, &eye(2), &m1(1.0)).unwrap();
        let r3 = 3f64.sqrt();
        let want = DMatrix::from_row_slice(2, 2, &[r3, 1.0, 1.0, r3]);
        assert!((&d.s - want).norm() < 1e-14);
        assert!((d.k[(0, 0)] - 1.0).abs() < 1e-14 && (d.k[(0, 1)] - r3).abs() < 1e-14);
        // Poles: s² + √3 s + 1 = 0 → -√3/2 ± i/2, sorted by imaginary part.
        assert!((d.poles_re[0] + r3 / 2.0).abs() < 1e-14 && (d.poles_im[0] + 0.5).abs() < 1e-14);
        assert!((d.poles_im[1] - 0.5).abs() < 1e-14);
    }

    #[test]
    fn undetectable_but_solvable() {
        // a = 1, q = 0: the stabilizing solution is s = 2 (s = 0 is the other, non-stabilizing one).
        let s = care(&m1(1.0), &m1(1.0), &m1(0.0), &m1(1.0)).unwrap()[(0, 0)];
        assert!((s - 2.0).abs() < 1e-14, "{s}");
        // Discrete: a = 2, q = 0, b = r = 1: s = a² - 1 = 3.
        let s = dare(&m1(2.0), &m1(1.0), &m1(0.0), &m1(1.0)).unwrap()[(0, 0)];
        assert!((s - 3.0).abs() < 1e-12, "{s}");
        // Stable A, Q = 0: S = 0.
        assert_eq!(
            care(&m1(-1.0), &m1(1.0), &m1(0.0), &m1(1.0)).unwrap()[(0, 0)],
            0.0
        );
        assert_eq!(
            dare(&m1(0.5), &m1(1.0), &m1(0.0), &m1(1.0)).unwrap()[(0, 0)],
            0.0
        );
        // A larger one: the 6DOF model with Q weighting only the positions and yaw.
        let (a, b) = f450();
        let mut q = DMatrix::zeros(12, 12);
        for i in [0, 1, 2, 8] {
            q[(i, i)] = 1.0;
        }
        check_design(&a, &b, &q, &eye(4), false);
        let (ad, bd) = zoh(&a, &b, 0.01);
        check_design(&ad, &bd, &q, &eye(4), true);
        // Discrete with an unobserved unstable mode mixed into a larger system.
        let ad = DMatrix::from_row_slice(3, 3, &[1.5, 0.2, 0.0, 0.0, 0.3, 0.1, 0.0, 0.0, 0.9]);
        let bd = DMatrix::from_row_slice(3, 1, &[1.0, 1.0, 1.0]);
        let mut q = DMatrix::zeros(3, 3);
        q[(2, 2)] = 1.0;
        check_design(&ad, &bd, &q, &m1(2.0), true);
    }

    // ---- the paper's models ------------------------------------------------------------------

    #[test]
    fn six_dof_models() {
        let presets = [
            (f450(), 0.468, 0.225, 0.03826),
            (crazyflie(), 0.027, 0.046, 0.005964552),
        ];
        for ((a, b), m, arm, c) in presets {
            let (qb, rb) = bryson(m, arm, c);
            for (q, r) in [(eye(12), eye(4)), (qb, rb)] {
                let rc = check_design(&a, &b, &q, &r, false);
                let (ad, bd) = zoh(&a, &b, 0.01);
                let rd = check_design(&ad, &bd, &q, &r, true);
                assert!(rc <= 1e-12 && rd <= 1e-12, "{rc:e} {rd:e}");
            }
        }
    }

    #[test]
    fn agrees_with_scipy() {
        // scipy 1.17 solve_continuous_are / solve_discrete_are with Q = I, R = I:
        // (‖S‖_F, S[0,0], S[0,7], S[9,9], S[11,11]); the DARE on the ZOH model at dt = 0.01.
        #[allow(clippy::type_complexity)]
        let cases: [(&str, bool, (DMatrix<f64>, DMatrix<f64>), [f64; 5]); 4] = [
            (
                "f450",
                false,
                f450(),
                [
                    9.24974715708424,
                    1.4563511030087615,
                    -1.026352524860754,
                    0.004983967860723834,
                    0.008878119716066142,
                ],
            ),
            (
                "f450",
                true,
                f450(),
                [
                    935.6221989980239,
                    146.34901503822945,
                    -103.80696508230386,
                    1.2235338052255613,
                    1.5224203715531577,
                ],
            ),
            (
                "crazyflie",
                false,
                crazyflie(),
                [
                    8.93745176245442,
                    1.4515402962512798,
                    -1.0000904305681906,
                    1.6573201040973283e-05,
                    2.9262508231750584e-05,
                ],
            ),
            (
                "crazyflie",
                true,
                crazyflie(),
                [
                    917.2307795846182,
                    146.15487002371253,
                    -102.73864988275317,
                    1.0136965476513875,
                    1.002508647780892,
                ],
            ),
        ];
        for (name, discrete, (a, b), want) in cases {
            let s = if discrete {
                let (ad, bd) = zoh(&a, &b, 0.01);
                dare(&ad, &bd, &eye(12), &eye(4)).unwrap()
            } else {
                care(&a, &b, &eye(12), &eye(4)).unwrap()
            };
            let got = [s.norm(), s[(0, 0)], s[(0, 7)], s[(9, 9)], s[(11, 11)]];
            for (g, w) in got.iter().zip(want) {
                assert!(
                    (g - w).abs() <= 1e-10 * w.abs(),
                    "{name} discrete={discrete}: {g} vs scipy {w}"
                );
            }
        }
    }

    #[test]
    fn random_systems() {
        let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
        let mut worst = 0.0f64;
        for trial in 0..120 {
            let n = 1 + trial % 8;
            let m = 1 + (trial / 8) % 3;
            let a = rng.matrix(n, n);
            let b = rng.matrix(n, m);
            let w = rng.matrix(n, if trial % 3 == 0 { 1 } else { n });
            let q = &w * w.transpose();
            let v = rng.matrix(m, m);
            let r = &v * v.transpose() + eye(m) * 0.1;
            let r = (&r + r.transpose()) * 0.5;
            let q = (&q + q.transpose()) * 0.5;
            for discrete in [false, true] {
                let a = if discrete { &a * 0.6 } else { a.clone() };
                if !is_stabilizable(&a, &b, discrete) {
                    continue;
                }
                worst = worst.max(check_design(&a, &b, &q, &r, discrete));
            }
        }
        assert!(worst <= 1e-10, "{worst:e}");
    }

    #[test]
    fn badly_scaled_random_systems() {
        // x = T x̃ and u = D ũ with entries of T and D spread over six decades.
        let mut rng = Rng(0x2545_F491_4F6C_DD1D);
        let mut worst = 0.0f64;
        for trial in 0..80 {
            let n = 1 + trial % 8;
            let m = 1 + (trial / 8) % 3;
            let t: Vec<f64> = (0..n)
                .map(|_| 10f64.powf(6.0 * rng.uniform() - 3.0))
                .collect();
            let dd: Vec<f64> = (0..m)
                .map(|_| 10f64.powf(6.0 * rng.uniform() - 3.0))
                .collect();
            let a0 = rng.matrix(n, n);
            let b0 = rng.matrix(n, m);
            let w = rng.matrix(n, n);
            let q0 = &w * w.transpose();
            let v = rng.matrix(m, m);
            let r0 = &v * v.transpose() + eye(m) * 0.1;
            let a = DMatrix::from_fn(n, n, |i, j| a0[(i, j)] * t[j] / t[i]);
            let b = DMatrix::from_fn(n, m, |i, j| b0[(i, j)] * dd[j] / t[i]);
            let q = DMatrix::from_fn(n, n, |i, j| 0.5 * (q0[(i, j)] + q0[(j, i)]) * t[i] * t[j]);
            let r = DMatrix::from_fn(m, m, |i, j| 0.5 * (r0[(i, j)] + r0[(j, i)]) * dd[i] * dd[j]);
            for discrete in [false, true] {
                let a = if discrete { &a * 0.6 } else { a.clone() };
                if is_stabilizable(&a, &b, discrete) {
                    worst = worst.max(check_design(&a, &b, &q, &r, discrete));
                }
            }
        }
        assert!(worst <= 1e-10, "{worst:e}");
    }

    #[test]
    fn dare_with_singular_a() {
        // A = 0: S = Q.
        let q = DMatrix::from_row_slice(2, 2, &[2.0, 0.5, 0.5, 1.0]);
        let b = DMatrix::from_row_slice(2, 1, &[1.0, 0.0]);
        let s = dare(&DMatrix::zeros(2, 2), &b, &q, &m1(1.0)).unwrap();
        assert!((&s - &q).norm() < 1e-15);
        // A nilpotent shift (deadbeat-able), and a rank-deficient random A.
        let a = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(3, 1, &[0.0, 0.0, 1.0]);
        check_design(&a, &b, &eye(3), &m1(1.0), true);
        let mut rng = Rng(77);
        let mut a = rng.matrix(5, 5) * 1.5;
        a.column_mut(0).fill(0.0);
        check_design(&a, &rng.matrix(5, 2), &eye(5), &eye(2), true);
    }

    // ---- structure tests ---------------------------------------------------------------------

    #[test]
    fn stabilizability_and_detectability() {
        let (a, b) = f450();
        assert!(is_stabilizable(&a, &b, false));
        let (ad, bd) = zoh(&a, &b, 0.01);
        assert!(is_stabilizable(&ad, &bd, true));
        // Without the yaw torque the yaw chain (ψ, ψ') is unreachable, eigenvalue 0.
        let b3 = b.columns(0, 3).into_owned();
        assert!(!is_stabilizable(&a, &b3, false));
        let bd3 = bd.columns(0, 3).into_owned();
        assert!(!is_stabilizable(&ad, &bd3, true));
        // A stable uncontrollable mode is fine.
        let a2 = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let b2 = DMatrix::from_row_slice(2, 1, &[1.0, 0.0]);
        assert!(is_stabilizable(&a2, &b2, false));
        assert!(!is_stabilizable(&(-&a2), &b2, false));
        assert!(is_detectable(&a2, &b2.transpose(), false));
        assert!(is_detectable(&a, &eye(12), false));
        let mut c = DMatrix::zeros(1, 12);
        c[(0, 0)] = 1.0;
        assert!(!is_detectable(&a, &c, false)); // ψ is not seen through x
                                                // Bad shapes never panic.
        assert!(!is_stabilizable(
            &DMatrix::zeros(0, 0),
            &DMatrix::zeros(0, 1),
            false
        ));
        assert!(!is_stabilizable(&a, &DMatrix::zeros(3, 1), false));
        assert!(!is_detectable(&a, &DMatrix::zeros(3, 1), false));
        assert!(!is_stabilizable(&m1(f64::NAN), &m1(1.0), false));
    }

    // ---- validation --------------------------------------------------------------------------

    #[test]
    fn validation_errors() {
        let (a, b) = f450();
        let (q, r) = (eye(12), eye(4));
        for solver in [care as fn(&_, &_, &_, &_) -> _, dare] {
            value_err(solver(&DMatrix::zeros(12, 11), &b, &q, &r), "A", "square");
            value_err(
                solver(
                    &DMatrix::zeros(0, 0),
                    &DMatrix::zeros(0, 4),
                    &DMatrix::zeros(0, 0),
                    &r,
                ),
                "A",
                "non-empty",
            );
            value_err(solver(&a, &DMatrix::zeros(11, 4), &q, &r), "B", "rows");
            value_err(
                solver(&a, &DMatrix::zeros(12, 0), &q, &DMatrix::zeros(0, 0)),
                "B",
                "at least one column",
            );
            value_err(solver(&a, &b, &eye(11), &r), "Q", "12×12");
            value_err(solver(&a, &b, &q, &eye(3)), "R", "4×4");
            let mut an = a.clone();
            an[(2, 5)] = f64::NAN;
            value_err(solver(&an, &b, &q, &r), "A", "entry (2, 5)");
            let mut bn = b.clone();
            bn[(0, 1)] = f64::INFINITY;
            value_err(solver(&a, &bn, &q, &r), "B", "finite");
            let mut qn = q.clone();
            qn[(3, 3)] = f64::NAN;
            value_err(solver(&a, &b, &qn, &r), "Q", "finite");
            let mut rn = r.clone();
            rn[(1, 1)] = f64::NEG_INFINITY;
            value_err(solver(&a, &b, &q, &rn), "R", "finite");
            let mut qa = q.clone();
            qa[(0, 1)] = 0.1;
            value_err(solver(&a, &b, &qa, &r), "Q", "not symmetric");
            let mut qneg = q.clone();
            qneg[(4, 4)] = -1e-3;
            value_err(solver(&a, &b, &qneg, &r), "Q", "positive semi-definite");
            let mut ra = r.clone();
            ra[(2, 3)] = 0.5;
            value_err(solver(&a, &b, &q, &ra), "R", "not symmetric");
            let mut rz = r.clone();
            rz[(3, 3)] = 0.0;
            value_err(solver(&a, &b, &q, &rz), "R", "positive definite");
            let rind = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
            value_err(
                solver(&m1(1.0).resize(2, 2, 0.0), &eye(2), &eye(2), &rind),
                "R",
                "positive definite",
            );
        }
        // Not stabilizable: no yaw torque.
        let b3 = b.columns(0, 3).into_owned();
        value_err(care(&a, &b3, &q, &eye(3)), "B", "not stabilizable");
        let (ad, bd) = zoh(&a, &b, 0.01);
        let bd3 = bd.columns(0, 3).into_owned();
        value_err(dare(&ad, &bd3, &q, &eye(3)), "B", "not stabilizable");
        value_err(
            care(&m1(1.0), &m1(0.0), &m1(1.0), &m1(1.0)),
            "B",
            "not stabilizable",
        );
        // Modes on the stability boundary that Q does not see.
        value_err(
            care(&m1(0.0), &m1(1.0), &m1(0.0), &m1(1.0)),
            "Q",
            "imaginary axis",
        );
        value_err(
            dare(&m1(1.0), &m1(1.0), &m1(0.0), &m1(1.0)),
            "Q",
            "unit circle",
        );
        value_err(
            dare(&m1(-1.0), &m1(1.0), &m1(0.0), &m1(1.0)),
            "Q",
            "unit circle",
        );
        let osc = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -1.0, 0.0]);
        value_err(
            care(
                &osc,
                &DMatrix::from_row_slice(2, 1, &[0.0, 1.0]),
                &DMatrix::zeros(2, 2),
                &m1(1.0),
            ),
            "Q",
            "imaginary axis",
        );
        let mut q6 = DMatrix::zeros(12, 12);
        q6[(0, 0)] = 1.0; // only x is weighted: y, z, yaw chains are unobserved integrators
        value_err(care(&a, &b, &q6, &r), "Q", "imaginary axis");
        value_err(dare(&ad, &bd, &q6, &r), "Q", "unit circle");
        // The residual helpers check shapes too.
        assert!(matches!(
            care_residual(&a, &b, &q, &r, &eye(3)),
            Err(Error::Value { .. })
        ));
        assert!(matches!(
            dare_residual(&a, &b, &q, &r, &eye(3)),
            Err(Error::Value { .. })
        ));
        // Tiny asymmetry from rounding is accepted.
        let mut qt = q.clone();
        qt[(0, 1)] = 1e-14;
        assert!(care(&a, &b, &qt, &r).is_ok());
    }

    #[test]
    fn symmetry_and_timing() {
        let (a, b) = crazyflie();
        let t0 = std::time::Instant::now();
        let reps = 20;
        for _ in 0..reps {
            let s = care(&a, &b, &eye(12), &eye(4)).unwrap();
            assert!(is_symmetric(&s));
        }
        let dt = t0.elapsed().as_secs_f64() / reps as f64;
        eprintln!(
            "12×12 CARE: {:.1} µs per solve (this build profile)",
            dt * 1e6
        );
    }
}
