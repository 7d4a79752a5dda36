//! The matrix sign function by scaled Newton iteration, and the graph `[I; X]` of the invariant
//! subspace it selects: the core of the CARE solver and of the Cayley-transformed DARE solver.

use nalgebra::DMatrix;

use super::checks::all_finite;
use super::linalg::{inverse_logdet, symmetrize};
use super::EPS;
use crate::error::{Error, Result};

/// Which invariant subspace of a `2n × 2n` matrix `Z` to take: the eigenvalues with negative
/// real part (`ker(sign Z + I)`) or with positive real part (`ker(sign Z - I)`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Subspace {
    /// `Re μ < 0`.
    Stable,
    /// `Re μ > 0`.
    Unstable,
}

/// What the iteration works on, for the error messages: the equation ("CARE") and the matrix
/// ("Hamiltonian").
pub(super) struct Names {
    pub(super) equation: &'static str,
    pub(super) matrix: &'static str,
    pub(super) boundary: &'static str,
}

/// `sign(Z)` by Newton's iteration `Z ← (cZ + (cZ)⁻¹)/2` with determinant scaling
/// `c = |det Z|^(-1/2n)` (switched off near convergence), then the symmetric `X` with
/// `range [I; X]` the chosen invariant subspace, from the least-squares problem
/// `[Z12; Z22 ± I] X = -[Z11 ± I; Z21]`.
pub(super) fn sign_graph(
    mut z: DMatrix<f64>,
    n: usize,
    which: Subspace,
    names: &Names,
) -> Result<DMatrix<f64>> {
    let nn = 2 * n;
    let fail = || {
        Error::Numerical(format!(
            "{}: the sign-function iteration of the {} failed (eigenvalues on or too close to \
             the {})",
            names.equation, names.matrix, names.boundary
        ))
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
    // Stable: [Z12; Z22 + I] X = -[Z11 + I; Z21]; unstable: the same with -I.
    let shift = match which {
        Subspace::Stable => 1.0,
        Subspace::Unstable => -1.0,
    };
    let mut lhs = DMatrix::zeros(nn, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&z.view((0, n), (n, n)));
    let mut z22 = z.view((n, n), (n, n)).into_owned();
    let mut z11 = z.view((0, 0), (n, n)).into_owned();
    for i in 0..n {
        z22[(i, i)] += shift;
        z11[(i, i)] += shift;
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
        let what = match which {
            Subspace::Stable => "stable",
            Subspace::Unstable => "unstable",
        };
        return Err(Error::Numerical(format!(
            "{}: the {what} invariant subspace of the {} is not a graph [I; X] (no {} solution)",
            names.equation,
            names.matrix,
            if which == Subspace::Stable {
                "stabilizing"
            } else {
                "anti-stabilizing"
            }
        )));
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
