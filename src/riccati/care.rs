//! CARE: the Hamiltonian matrix sign function and Newton–Kleinman refinement.

use nalgebra::DMatrix;

use super::checks::all_finite;
use super::linalg::{inverse_logdet, rel, symmetrize};
use super::sign::{sign_graph, Names, Subspace};
use super::EPS;
use crate::error::Result;

/// CARE residual in whitened form: `Res = A'S + SA - (SF)(SF)' + Q`, the denominator of the
/// relative residual, and the closed-loop matrix `A - F (SF)'`.
pub(super) fn care_res(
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
pub(super) fn lyap_sign(a: &DMatrix<f64>, e: &DMatrix<f64>) -> Option<DMatrix<f64>> {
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
pub(super) fn care_sign(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Result<DMatrix<f64>> {
    let n = a.nrows();
    let mut z = DMatrix::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(&(-g));
    z.view_mut((n, 0), (n, n)).copy_from(&(-q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    sign_graph(
        z,
        n,
        Subspace::Stable,
        &Names {
            equation: "CARE",
            matrix: "Hamiltonian",
            boundary: "imaginary axis",
        },
    )
}

/// Newton–Kleinman refinement (correction form) while it lowers the residual.
pub(super) fn care_newton(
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
