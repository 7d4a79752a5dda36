//! DARE: the structure-preserving doubling algorithm and Newton–Hewer refinement.

use nalgebra::DMatrix;

use super::checks::all_finite;
use super::linalg::{rel, symmetrize};
use super::EPS;

/// DARE residual in whitened form (`R = I`): `Res = A'SA - S - A'SF (I + F'SF)⁻¹ F'SA + Q`, the
/// denominator of the relative residual, and the closed-loop matrix `A - F K`.
pub(super) fn dare_res(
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
pub(super) fn stein_smith(m0: &DMatrix<f64>, e: &DMatrix<f64>) -> Option<DMatrix<f64>> {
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
pub(super) fn dare_sda(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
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
pub(super) fn dare_newton(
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
    descend(s, |x| dare_res(a, f, q, x), stein_smith)
}

/// Newton steps on a DARE taken while they lower the relative residual (at most six, and none
/// once it is at rounding level): `residual(S)` gives (Res, its scale, A_c) and
/// `correction(A_c, Res)` the step Δ. Shared by the standard and the general solvers.
pub(super) fn descend(
    mut s: DMatrix<f64>,
    residual: impl Fn(&DMatrix<f64>) -> Option<(DMatrix<f64>, f64, DMatrix<f64>)>,
    correction: impl Fn(&DMatrix<f64>, &DMatrix<f64>) -> Option<DMatrix<f64>>,
) -> DMatrix<f64> {
    let Some((mut res, denom, mut acl)) = residual(&s) else {
        return s;
    };
    let mut r = rel(res.norm(), denom);
    for _ in 0..6 {
        if r <= 4.0 * EPS {
            break;
        }
        let Some(delta) = correction(&acl, &res) else {
            break;
        };
        let mut s_new = &s + delta;
        symmetrize(&mut s_new);
        let Some((res_new, denom_new, acl_new)) = residual(&s_new) else {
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
