//! Argument checks of the Riccati solvers: shapes, finiteness, symmetry and definiteness.

use nalgebra::linalg::SymmetricEigen;
use nalgebra::DMatrix;

use super::{EPS, PSD_TOL, SYM_TOL};
use crate::error::{Error, Result};

/// The checked problem: symmetric parts of Q and R, and the whitened input matrix F = B L⁻ᵀ.
pub(super) struct Problem {
    pub(super) n: usize,
    pub(super) m: usize,
    pub(super) q: DMatrix<f64>,
    pub(super) r: DMatrix<f64>,
    pub(super) f: DMatrix<f64>,
}

pub(super) fn all_finite(x: &DMatrix<f64>) -> bool {
    x.iter().all(|v| v.is_finite())
}

pub(super) fn check_finite(arg: &str, x: &DMatrix<f64>) -> Result<()> {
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

/// Largest entry magnitude accepted: squares and products of entries stay finite, so no
/// factorization meets an overflow (beyond it the problem must be rescaled).
pub(super) const MAX_ENTRY: f64 = 1e150;

/// Refuse entries beyond [`MAX_ENTRY`] in magnitude.
pub(super) fn check_magnitude(arg: &str, x: &DMatrix<f64>) -> Result<()> {
    let big = max_abs(x);
    if big > MAX_ENTRY {
        return Err(Error::value(
            arg,
            format!("entries must be at most {MAX_ENTRY:e} in magnitude, got {big:e}; rescale the problem"),
        ));
    }
    Ok(())
}

pub(super) fn shape(x: &DMatrix<f64>) -> String {
    format!("{}×{}", x.nrows(), x.ncols())
}

pub(super) fn max_abs(x: &DMatrix<f64>) -> f64 {
    x.iter().fold(0.0, |acc, v| acc.max(v.abs()))
}

/// Check symmetry with relative tolerance and return the symmetric part.
pub(super) fn symmetric_part(arg: &str, x: &DMatrix<f64>, what: &str) -> Result<DMatrix<f64>> {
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

pub(super) fn sym_eigenvalues(x: &DMatrix<f64>) -> Option<Vec<f64>> {
    let n = x.nrows();
    SymmetricEigen::try_new(x.clone(), EPS, 1000 * (n + 10))
        .map(|e| e.eigenvalues.iter().copied().collect())
}

/// Shapes, finiteness, symmetry and definiteness of the four arguments.
pub(super) fn check_args(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<Problem> {
    check_args_with(a, b, q, r, true)
}

/// [`check_args`], with the positive semi-definiteness test on `Q` optional
/// (`require_psd = false`: any symmetric `Q`).
pub(super) fn check_args_with(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    require_psd: bool,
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
    check_magnitude("A", a)?;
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
    check_magnitude("B", b)?;
    if q.nrows() != n || q.ncols() != n {
        return Err(Error::value(
            "Q",
            format!("must be {n}×{n} like A, got {}", shape(q)),
        ));
    }
    check_finite("Q", q)?;
    check_magnitude("Q", q)?;
    if r.nrows() != m || r.ncols() != m {
        return Err(Error::value(
            "R",
            format!("must be {m}×{m} (B has {m} columns), got {}", shape(r)),
        ));
    }
    check_finite("R", r)?;
    check_magnitude("R", r)?;

    let qs = if require_psd {
        symmetric_part("Q", q, "symmetric positive semi-definite")?
    } else {
        symmetric_part("Q", q, "symmetric")?
    };
    if require_psd && !is_psd(&qs)? {
        let qe = sym_eigenvalues(&qs)
            .ok_or_else(|| Error::Numerical("eigenvalues of Q did not converge".into()))?;
        let qmin = qe.iter().copied().fold(f64::INFINITY, f64::min);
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

pub(super) fn check_s(s: &DMatrix<f64>, n: usize) -> Result<()> {
    if s.nrows() != n || s.ncols() != n {
        return Err(Error::value(
            "S",
            format!("must be {n}×{n} like A, got {}", shape(s)),
        ));
    }
    check_finite("S", s)
}

/// Whether the symmetric `qs` is positive semi-definite: eigenvalues ≥ `-PSD_TOL` · the largest
/// modulus.
pub(super) fn is_psd(qs: &DMatrix<f64>) -> Result<bool> {
    let qe = sym_eigenvalues(qs)
        .ok_or_else(|| Error::Numerical("eigenvalues of Q did not converge".into()))?;
    let qmin = qe.iter().copied().fold(f64::INFINITY, f64::min);
    let qmax = qe.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    Ok(!(qmin < -PSD_TOL * qmax))
}
