//! Unit tests of the Riccati solvers: shared test systems and checks; the cases are in the
//! sibling files.

use super::*;
use nalgebra::linalg::SymmetricEigen;
use nalgebra::DMatrix;

// ---- test systems ------------------------------------------------------------------------

/// The corrected 6DOF model (see the README): A (12×12), B (12×4).
pub(super) fn model6(m: f64, ix: f64, iy: f64, iz: f64, g: f64) -> (DMatrix<f64>, DMatrix<f64>) {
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

pub(super) fn f450() -> (DMatrix<f64>, DMatrix<f64>) {
    model6(0.468, 4.856e-3, 4.856e-3, 8.801e-3, 9.81)
}

pub(super) fn crazyflie() -> (DMatrix<f64>, DMatrix<f64>) {
    model6(0.027, 16.571710e-6, 16.655602e-6, 29.261652e-6, 9.81)
}

/// Bryson's rule: Q = diag(1/x_max²), R = diag(1/u_max²), u_max from the hover thrust.
pub(super) fn bryson(m: f64, arm: f64, c: f64) -> (DMatrix<f64>, DMatrix<f64>) {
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
pub(super) fn zoh(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> (DMatrix<f64>, DMatrix<f64>) {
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

pub(super) struct Rng(u64);
impl Rng {
    pub(super) fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    pub(super) fn normal(&mut self) -> f64 {
        let u = self.uniform().max(1e-300);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
    pub(super) fn matrix(&mut self, r: usize, c: usize) -> DMatrix<f64> {
        DMatrix::from_fn(r, c, |_, _| self.normal())
    }
}

pub(super) fn eye(n: usize) -> DMatrix<f64> {
    DMatrix::identity(n, n)
}

pub(super) fn m1(x: f64) -> DMatrix<f64> {
    DMatrix::from_element(1, 1, x)
}

pub(super) fn is_symmetric(s: &DMatrix<f64>) -> bool {
    s == &s.transpose()
}

/// Check an LQR design: residual, symmetry, stability, K formula, sorted poles.
pub(super) fn check_design(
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
            assert!(prev.0 < d.poles_re[i] || (prev.0 == d.poles_re[i] && prev.1 <= d.poles_im[i]));
        }
    }
    // The poles are those of A - B K (to the accuracy of an unbalanced eigensolver).
    let acl = a - b * &d.k;
    let ev = eigenvalues(&acl).unwrap();
    let scale = acl.norm().max(1.0);
    let trace: f64 = d.poles_re.iter().sum();
    assert!((trace - acl.trace()).abs() <= 1e-9 * scale, "trace");
    for (i, z) in ev.iter().enumerate() {
        let near = (0..n).any(|j| (d.poles_re[j] - z.0).hypot(d.poles_im[j] - z.1) <= 1e-6 * scale);
        assert!(near, "pole {i} {z:?} not found");
    }
    res
}

pub(super) fn value_err(r: Result<DMatrix<f64>>, arg: &str, needle: &str) {
    match r {
        Err(Error::Value { arg: got, msg }) => {
            assert_eq!(got, arg, "message: {msg}");
            assert!(msg.contains(needle), "message {msg:?} lacks {needle:?}");
        }
        other => panic!("expected a ValueError on {arg}, got {other:?}"),
    }
}

mod general;
mod standard;
