//! Stabilizability and detectability: the orthogonal controllability staircase, its modes and
//! the structural conditions for a stabilizing Riccati solution.

use nalgebra::linalg::{Schur, SVD};
use nalgebra::DMatrix;

use super::checks::all_finite;
use super::EPS;
use crate::error::{Error, Result};

pub(super) fn fmt_mode(z: (f64, f64)) -> String {
    if z.1 == 0.0 {
        format!("{:.6e}", z.0)
    } else {
        format!("{:.6e}{:+.6e}i", z.0, z.1)
    }
}

/// The uncontrollable modes of a pair and the Frobenius norm of the block they come from.
pub(super) struct Modes {
    pub(super) modes: Vec<(f64, f64)>,
    pub(super) block_norm: f64,
}

impl Modes {
    /// Whether some mode is unstable (`Re λ ≥ 0`, resp. `|λ| ≥ 1`), with a margin of about
    /// `1e4 ε ‖A‖` for rounding errors.
    pub(super) fn any_unstable(&self, discrete: bool, norm_a: f64) -> Option<(f64, f64)> {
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
    pub(super) fn any_on_boundary(&self, discrete: bool, norm_a: f64) -> Option<(f64, f64)> {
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

/// `(A, B)` must be stabilizable: no mode with `Re λ ≥ 0` (resp. `|λ| ≥ 1`) that no input
/// reaches. The error names `B`.
pub(super) fn check_stabilizable(a: &DMatrix<f64>, b: &DMatrix<f64>, discrete: bool) -> Result<()> {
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
    Ok(())
}

/// For the anti-stabilizing solution, `(A, B)` must be anti-stabilizable: no mode with
/// `Re λ ≤ 0` (resp. `|λ| ≤ 1`) that no input reaches. The error names `B`.
pub(super) fn check_anti_stabilizable(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    discrete: bool,
) -> Result<()> {
    let na = a.norm();
    let unc = uncontrollable_modes(a, b).ok_or_else(|| {
        Error::Numerical("the controllability staircase of (A, B) did not converge".into())
    })?;
    let d = 1e4 * EPS * if discrete { na.max(1.0) } else { na };
    let bad = unc.modes.iter().copied().find(|z| {
        if discrete {
            z.0.hypot(z.1) <= 1.0 + d
        } else {
            z.0 <= d
        }
    });
    if let Some(z) = bad {
        let region = if discrete {
            "|λ| ≤ 1"
        } else {
            "Re λ ≤ 0"
        };
        return Err(Error::value(
            "B",
            format!(
                "A has the mode λ = {} ({region}) that no input reaches, so no anti-stabilizing \
                 Riccati solution exists",
                fmt_mode(z)
            ),
        ));
    }
    Ok(())
}

/// Stabilizability and the no-unobservable-mode-on-the-boundary condition. Returns whether
/// `(A, Q)` is detectable in the usual sense.
pub(super) fn check_structure(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    discrete: bool,
) -> Result<bool> {
    let na = a.norm();
    check_stabilizable(a, b, discrete)?;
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

pub(super) fn eigenvalues(x: &DMatrix<f64>) -> Option<Vec<(f64, f64)>> {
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
pub(super) fn uncontrollable_modes(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Option<Modes> {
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
