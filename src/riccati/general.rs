//! The generalized equations: cross weighting `S`, descriptor `E`, any symmetric `Q`, and the
//! anti-stabilizing solution, reduced step by step to the standard equations.
//!
//! * `E` (nonsingular): with `X̂ = E'XE`, `Ã = E⁻¹A`, `B̃ = E⁻¹B` both equations take their
//!   standard form in `(Ã, B̃)`; `X = E⁻ᵀ X̂ E⁻¹`.
//! * `S`: `Ā = Ã - B̃ R⁻¹ S'` and `Q̄ = Q - S R⁻¹ S'` remove the cross term from both equations
//!   (this `Q̄` is often indefinite).
//! * A positive semi-definite `Q̄` goes to the standard solvers (the sign function resp. the
//!   doubling algorithm, with their structure checks). Any other symmetric `Q̄` goes to the
//!   sign function directly: of the Hamiltonian (CARE) or of the Cayley transform
//!   `(L + M)⁻¹ (L - M)` of the symplectic pencil `L - λM`, `L = [[A, 0], [-Q, I]]`,
//!   `M = [[I, G], [0, A']]` (DARE; `|λ| < 1` maps to `Re μ < 0`), after a test that no
//!   eigenvalue lies on the imaginary axis (resp. the unit circle), and is refined by Newton's
//!   method where the closed loop allows it.
//! * Anti-stabilizing (every closed-loop pole with `Re λ > 0`, resp. `|λ| > 1`): for the CARE,
//!   `X = -X_stab(-A)` (the stabilizing solution of the equation with `-A`); for the DARE, the
//!   unstable invariant subspace of the Cayley transform.

use nalgebra::DMatrix;

use super::care::{care_newton, care_sign};
use super::checks::{all_finite, check_args_with, check_finite, check_magnitude, is_psd, shape};
use super::dare::{descend, stein_smith};
use super::linalg::{rel, symmetrize};
use super::scaling::balance;
use super::sign::{sign_graph, Names, Subspace};
use super::staircase::{check_anti_stabilizable, check_stabilizable, eigenvalues, fmt_mode};
use super::{solve, Lqr, ACCEPT_RESIDUAL, EPS};
use crate::error::{Error, Result};

/// Solve the generalized CARE (`discrete = false`) or DARE; see the module documentation.
#[allow(clippy::too_many_arguments)]
pub(super) fn solve_general(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: Option<&DMatrix<f64>>,
    e: Option<&DMatrix<f64>>,
    discrete: bool,
    stabilizing: bool,
) -> Result<Lqr> {
    let p = check_args_with(a, b, q, r, false)?;
    let (n, m) = (p.n, p.m);
    if let Some(s) = s {
        if s.nrows() != n || s.ncols() != m {
            return Err(Error::value(
                "S",
                format!("must be {n}×{m} like B, got {}", shape(s)),
            ));
        }
        check_finite("S", s)?;
        check_magnitude("S", s)?;
    }
    if let Some(e) = e {
        if e.nrows() != n || e.ncols() != n {
            return Err(Error::value(
                "E",
                format!("must be {n}×{n} like A, got {}", shape(e)),
            ));
        }
        check_finite("E", e)?;
        check_magnitude("E", e)?;
    }
    let s = s.filter(|s| s.iter().any(|v| *v != 0.0));
    let e = e.filter(|e| **e != DMatrix::identity(n, n));
    if s.is_none() && e.is_none() && stabilizing && is_psd(&p.q)? {
        // The standard equation: the standard solver, bit for bit.
        let sol = solve(a, b, q, r, discrete)?;
        return Ok(Lqr {
            k: sol.k,
            s: sol.s,
            poles_re: sol.poles_re,
            poles_im: sol.poles_im,
        });
    }
    let name = if discrete { "DARE" } else { "CARE" };

    // Descriptor: Ã = E⁻¹A, B̃ = E⁻¹B.
    let e_lu = match e {
        None => None,
        Some(e) => {
            let sv = e.clone().svd(false, false).singular_values;
            let smax = sv.iter().copied().fold(0.0, f64::max);
            let smin = sv.iter().copied().fold(f64::INFINITY, f64::min);
            if !(smin > 100.0 * n as f64 * EPS * smax) {
                return Err(Error::value(
                    "E",
                    format!(
                        "must be nonsingular (descriptor systems with a singular E are not \
                         supported); its singular values range from {smin:.3e} to {smax:.3e}"
                    ),
                ));
            }
            Some(e.clone().lu())
        }
    };
    let singular_e = || Error::value("E", "must be nonsingular; its LU factorization failed");
    let (at, bt) = match &e_lu {
        None => (a.clone(), b.clone()),
        Some(lu) => (
            lu.solve(a).ok_or_else(singular_e)?,
            lu.solve(b).ok_or_else(singular_e)?,
        ),
    };

    // Cross term: Ā = Ã - B̃ R⁻¹ S', Q̄ = Q - S R⁻¹ S'.
    let chol_r = p.r.clone().cholesky().ok_or_else(|| {
        Error::value(
            "R",
            "must be symmetric positive definite; its Cholesky factorization failed",
        )
    })?;
    let (abar, qbar) = match s {
        None => (at.clone(), p.q.clone()),
        Some(s) => {
            let rst = chol_r.solve(&s.transpose());
            let mut qbar = &p.q - s * &rst;
            symmetrize(&mut qbar);
            (&at - &bt * &rst, qbar)
        }
    };

    let xhat = reduced(&abar, &bt, &qbar, &p.r, discrete, stabilizing)?;

    // Back to the original coordinates: X = E⁻ᵀ X̂ E⁻¹.
    let mut x = match &e_lu {
        None => xhat,
        Some(lu) => {
            let einv = lu.try_inverse().ok_or_else(singular_e)?;
            einv.transpose() * xhat * einv
        }
    };
    symmetrize(&mut x);
    if !all_finite(&x) {
        return Err(Error::Numerical(format!(
            "{name}: the solution is not finite"
        )));
    }

    // Gain: R⁻¹ (B'XE + S') resp. (R + B'XB)⁻¹ (B'XA + S').
    let with_s = |mut rhs: DMatrix<f64>| {
        if let Some(s) = s {
            rhs += s.transpose();
        }
        rhs
    };
    let k = if discrete {
        let mut w = &p.r + b.transpose() * &x * b;
        symmetrize(&mut w);
        w.lu()
            .solve(&with_s(b.transpose() * &x * a))
            .ok_or_else(|| Error::Numerical(format!("{name}: R + B'XB is singular")))?
    } else {
        let xe = match e {
            Some(e) => &x * e,
            None => x.clone(),
        };
        chol_r.solve(&with_s(b.transpose() * xe))
    };

    // Closed-loop poles: the generalized eigenvalues of (A - BK, E).
    let acl = a - b * &k;
    let acl = match &e_lu {
        None => acl,
        Some(lu) => lu.solve(&acl).ok_or_else(singular_e)?,
    };
    let mut poles = eigenvalues(&acl).ok_or_else(|| {
        Error::Numerical(format!(
            "{name}: the eigenvalues of the closed loop did not converge"
        ))
    })?;
    poles.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.total_cmp(&y.1)));
    let inside = |z: &(f64, f64)| {
        if discrete {
            z.0.hypot(z.1) < 1.0
        } else {
            z.0 < 0.0
        }
    };
    let wrong = poles.iter().find(|z| inside(z) != stabilizing).copied();
    if let Some(z) = wrong {
        return Err(Error::Numerical(format!(
            "{name}: the computed solution is not {} (closed-loop pole {}); the problem is too \
             ill-conditioned or too close to having no such solution",
            if stabilizing {
                "stabilizing"
            } else {
                "anti-stabilizing"
            },
            fmt_mode(z)
        )));
    }

    // Acceptance test on the generalized equation itself.
    let (res, den) = if discrete {
        let xe = match e {
            Some(e) => e.transpose() * &x * e,
            None => x.clone(),
        };
        let atxa = a.transpose() * &x * a;
        let corr = with_s(b.transpose() * &x * a).transpose() * &k;
        let res = &atxa - &xe - &corr + &p.q;
        (
            res.norm(),
            atxa.norm() + xe.norm() + corr.norm() + p.q.norm(),
        )
    } else {
        let xe = match e {
            Some(e) => &x * e,
            None => x.clone(),
        };
        let atxe = a.transpose() * &xe;
        let corr = with_s(b.transpose() * &xe).transpose() * &k;
        let res = &atxe + atxe.transpose() - &corr + &p.q;
        (res.norm(), 2.0 * atxe.norm() + corr.norm() + p.q.norm())
    };
    let resid = rel(res, den);
    if !(resid <= ACCEPT_RESIDUAL) {
        return Err(Error::Numerical(format!(
            "{name}: the solver did not reach an accurate solution (relative residual {resid:.3e})"
        )));
    }
    Ok(Lqr {
        k,
        s: x,
        poles_re: poles.iter().map(|z| z.0).collect(),
        poles_im: poles.iter().map(|z| z.1).collect(),
    })
}

/// The solution `X̂` of a standard equation (no `S`, no `E`) with a symmetric `Q`.
fn reduced(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    discrete: bool,
    stabilizing: bool,
) -> Result<DMatrix<f64>> {
    if !discrete && !stabilizing {
        // A - G X anti-stable ⇔ -A - G (-X) stable, and -X solves the CARE with -A.
        check_anti_stabilizable(a, b, false)?;
        return Ok(-reduced(&(-a), b, q, r, false, true)?);
    }
    if stabilizing && is_psd(q)? {
        return Ok(solve(a, b, q, r, discrete)?.s);
    }
    by_sign(a, b, q, r, discrete, stabilizing)
}

/// The sign-function route of the module documentation, for any symmetric `Q`.
fn by_sign(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    discrete: bool,
    stabilizing: bool,
) -> Result<DMatrix<f64>> {
    let p = check_args_with(a, b, q, r, false)?;
    if stabilizing {
        check_stabilizable(a, b, discrete)?;
    } else {
        check_anti_stabilizable(a, b, discrete)?;
    }
    let (n, m) = (p.n, p.m);
    let g = &p.f * p.f.transpose();
    let t = balance(a, &g, &p.q);
    let a_s = DMatrix::from_fn(n, n, |i, j| a[(i, j)] * t[j] / t[i]);
    let f_s = DMatrix::from_fn(n, m, |i, j| p.f[(i, j)] / t[i]);
    let q_s = DMatrix::from_fn(n, n, |i, j| p.q[(i, j)] * t[i] * t[j]);
    let mut g_s = &f_s * f_s.transpose();
    symmetrize(&mut g_s);
    let which = if stabilizing {
        "stabilizing"
    } else {
        "anti-stabilizing"
    };
    let no_solution = |err: Error| match err {
        Error::Numerical(msg) => Error::value(
            "Q",
            format!("with this Q the Riccati equation has no {which} solution ({msg})"),
        ),
        other => other,
    };
    let s_s = if discrete {
        let z = cayley(&a_s, &g_s, &q_s)?;
        on_boundary(&z, true)?;
        let sub = if stabilizing {
            Subspace::Stable
        } else {
            Subspace::Unstable
        };
        let names = Names {
            equation: "DARE",
            matrix: "Cayley-transformed symplectic pencil",
            boundary: "unit circle",
        };
        let s0 = sign_graph(z, n, sub, &names).map_err(no_solution)?;
        dare_refine(&a_s, &f_s, &q_s, s0, stabilizing)
    } else {
        let mut z = DMatrix::zeros(2 * n, 2 * n);
        z.view_mut((0, 0), (n, n)).copy_from(&a_s);
        z.view_mut((0, n), (n, n)).copy_from(&(-&g_s));
        z.view_mut((n, 0), (n, n)).copy_from(&(-&q_s));
        z.view_mut((n, n), (n, n)).copy_from(&(-a_s.transpose()));
        on_boundary(&z, false)?;
        let s0 = care_sign(&a_s, &g_s, &q_s).map_err(no_solution)?;
        care_newton(&a_s, &f_s, &q_s, s0, 6)
    };
    let mut s = DMatrix::from_fn(n, n, |i, j| s_s[(i, j)] / (t[i] * t[j]));
    symmetrize(&mut s);
    Ok(s)
}

/// `(L + M)⁻¹ (L - M)` for the symplectic pencil of the DARE (see the module documentation).
fn cayley(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let mut plus = DMatrix::zeros(2 * n, 2 * n);
    plus.view_mut((0, 0), (n, n)).copy_from(&(a + &eye));
    plus.view_mut((0, n), (n, n)).copy_from(g);
    plus.view_mut((n, 0), (n, n)).copy_from(&(-q));
    plus.view_mut((n, n), (n, n))
        .copy_from(&(&eye + a.transpose()));
    let mut minus = DMatrix::zeros(2 * n, 2 * n);
    minus.view_mut((0, 0), (n, n)).copy_from(&(a - &eye));
    minus.view_mut((0, n), (n, n)).copy_from(&(-g));
    minus.view_mut((n, 0), (n, n)).copy_from(&(-q));
    minus
        .view_mut((n, n), (n, n))
        .copy_from(&(&eye - a.transpose()));
    plus.lu().solve(&minus).ok_or_else(|| {
        Error::value(
            "Q",
            "the symplectic pencil of the DARE has the eigenvalue -1 on the unit circle, so no \
             stabilizing solution exists",
        )
    })
}

/// Refuse a matrix with an eigenvalue within `√ε ‖Z‖` of the imaginary axis: the Hamiltonian
/// (CARE) or the Cayley transform (DARE, the unit circle of the pencil).
fn on_boundary(z: &DMatrix<f64>, discrete: bool) -> Result<()> {
    let Some(ev) = eigenvalues(z) else {
        return Ok(()); // the sign iteration decides
    };
    let tol = EPS.sqrt() * z.norm().max(1.0);
    if let Some(&mu) = ev.iter().find(|mu| mu.0.abs() <= tol) {
        let (what, lam) = if discrete {
            // λ = (1 + μ) / (1 - μ)
            let (nr, ni) = (1.0 + mu.0, mu.1);
            let (dr, di) = (1.0 - mu.0, -mu.1);
            let d2 = dr * dr + di * di;
            (
                "the symplectic pencil has an eigenvalue on the unit circle",
                ((nr * dr + ni * di) / d2, (ni * dr - nr * di) / d2),
            )
        } else {
            (
                "the Hamiltonian has an eigenvalue on the imaginary axis",
                mu,
            )
        };
        return Err(Error::value(
            "Q",
            format!(
                "with this Q {what} (λ = {}), so the Riccati equation has no stabilizing (or \
                 anti-stabilizing) solution",
                fmt_mode(lam)
            ),
        ));
    }
    Ok(())
}

/// DARE residual with `R = I` (whitened) by LU, for any symmetric `S` with `I + F'SF`
/// nonsingular: `Res = A'SA - S - A'SF (I + F'SF)⁻¹ F'SA + Q`, the denominator of the relative
/// residual, and the closed loop `A - F (I + F'SF)⁻¹ F'SA`.
fn dare_res_lu(
    a: &DMatrix<f64>,
    f: &DMatrix<f64>,
    q: &DMatrix<f64>,
    s: &DMatrix<f64>,
) -> Option<(DMatrix<f64>, f64, DMatrix<f64>)> {
    let m = f.ncols();
    let mut w = f.transpose() * s * f;
    for i in 0..m {
        w[(i, i)] += 1.0;
    }
    let ftsa = f.transpose() * s * a;
    let k = w.lu().solve(&ftsa)?;
    let atsa = a.transpose() * s * a;
    let corr = ftsa.transpose() * &k;
    let mut res = &atsa - s - &corr + q;
    symmetrize(&mut res);
    let denom = q.norm() + atsa.norm() + s.norm() + corr.norm();
    let acl = a - f * k;
    all_finite(&res).then_some((res, denom, acl))
}

/// Newton steps on the DARE from a stabilizing or anti-stabilizing `s`, taken while they lower
/// the residual. The correction solves `A_c' Δ A_c - Δ = -Res`: by Smith's doubling with `A_c`
/// (stable) or, for an anti-stable `A_c`, with `M = A_c⁻¹` as `Δ = M'ΔM - M' Res M`.
fn dare_refine(
    a: &DMatrix<f64>,
    f: &DMatrix<f64>,
    q: &DMatrix<f64>,
    s: DMatrix<f64>,
    stabilizing: bool,
) -> DMatrix<f64> {
    descend(
        s,
        |x| dare_res_lu(a, f, q, x),
        |acl, res| {
            if stabilizing {
                stein_smith(acl, res)
            } else {
                acl.clone()
                    .try_inverse()
                    .and_then(|m| stein_smith(&m, &(-(m.transpose() * res * &m))))
            }
        },
    )
}
