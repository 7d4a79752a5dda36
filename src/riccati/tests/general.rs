//! The generalized equations: python-control's cases against SciPy, cross weighting,
//! descriptor, indefinite `Q`, anti-stabilizing solutions, and their argument checks.

use super::*;

fn mat(r: usize, c: usize, v: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(r, c, v)
}

/// Relative residual of the generalized equation and the gain formula, recomputed here.
#[allow(clippy::too_many_arguments)]
fn general_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    s: &DMatrix<f64>,
    e: &DMatrix<f64>,
    d: &Lqr,
    discrete: bool,
) -> f64 {
    let x = &d.s;
    let (res, k_ref) = if discrete {
        let k = (r + b.transpose() * x * b).try_inverse().unwrap()
            * (b.transpose() * x * a + s.transpose());
        let res =
            a.transpose() * x * a - e.transpose() * x * e - (a.transpose() * x * b + s) * &k + q;
        (res, k)
    } else {
        let k = r.clone().try_inverse().unwrap() * (b.transpose() * x * e + s.transpose());
        let res =
            a.transpose() * x * e + e.transpose() * x * a - (e.transpose() * x * b + s) * &k + q;
        (res, k)
    };
    assert!(
        (&d.k - &k_ref).norm() <= 1e-12 * k_ref.norm().max(1.0),
        "gain formula"
    );
    res.norm() / (x.norm() * (a.norm() * e.norm() + b.norm() * k_ref.norm()) + q.norm()).max(1e-300)
}

fn poles_inside(d: &Lqr, discrete: bool) -> Vec<bool> {
    d.poles_re
        .iter()
        .zip(&d.poles_im)
        .map(|(x, y)| {
            if discrete {
                x.hypot(*y) < 1.0
            } else {
                *x < 0.0
            }
        })
        .collect()
}

fn close(x: &DMatrix<f64>, want: &[f64], tol: f64) {
    let w = DMatrix::from_row_slice(x.nrows(), x.ncols(), want);
    assert!(
        (x - &w).norm() <= tol * w.norm(),
        "{x} vs SciPy {w} (rel {:e})",
        (x - &w).norm() / w.norm()
    );
}

#[test]
#[allow(clippy::type_complexity)]
fn python_control_cases_match_scipy() {
    // mateqn_test.py; the values are scipy 1.17 solve_continuous_are / solve_discrete_are.
    let a = mat(2, 2, &[-2.0, -1.0, -1.0, -1.0]);
    let q = mat(2, 2, &[0.0, 0.0, 0.0, 1.0]);
    let b = mat(2, 2, &[1.0, 0.0, 0.0, 4.0]);
    let e = mat(2, 2, &[2.0, 1.0, 1.0, 2.0]);
    let z = DMatrix::zeros(2, 2);
    let cases: Vec<(
        bool,
        DMatrix<f64>,
        DMatrix<f64>,
        DMatrix<f64>,
        DMatrix<f64>,
        DMatrix<f64>,
        DMatrix<f64>,
        [f64; 4],
    )> = vec![
        (
            false,
            a.clone(),
            b.clone(),
            q.clone(),
            eye(2),
            z.clone(),
            eye(2),
            [
                0.012435058692287877,
                -0.03443185240997386,
                -0.03443185240997386,
                0.20327459344804352,
            ],
        ),
        (
            false,
            a.clone(),
            b.clone(),
            q.clone(),
            mat(2, 2, &[2.0, 0.0, 0.0, 1.0]),
            z.clone(),
            e.clone(),
            [
                0.03665740066211538,
                -0.07331480132423074,
                -0.07331480132423074,
                0.14662960264846142,
            ],
        ),
        (
            false,
            a.clone(),
            mat(2, 1, &[1.0, 0.0]),
            q.clone(),
            m1(1.0),
            mat(2, 1, &[1.0, 0.0]),
            e.clone(),
            [
                -0.08514578448732385,
                -0.0851457844873237,
                -0.0851457844873237,
                0.40397950858873344,
            ],
        ),
        (
            true,
            mat(2, 2, &[-0.6, 0.0, -0.1, -0.4]),
            mat(2, 2, &[2.0, 1.0, 0.0, 1.0]),
            mat(2, 2, &[2.0, 1.0, 1.0, 0.0]),
            eye(2),
            z.clone(),
            eye(2),
            [
                2.060248480101853,
                1.0387270840932719,
                1.0387270840932719,
                -0.14621092389352294,
            ],
        ),
        (
            true,
            mat(2, 2, &[1.0, 0.0, -1.0, 1.0]),
            mat(2, 1, &[1.0, 0.0]),
            mat(2, 2, &[0.0, 1.0, 1.0, 1.0]),
            m1(2.0),
            DMatrix::zeros(2, 1),
            eye(2),
            [
                6.044123880845955,
                -2.8362164728465213,
                -2.8362164728465213,
                4.131051680543932,
            ],
        ),
        (
            true,
            mat(2, 2, &[-0.6, 0.0, -0.1, -0.4]),
            mat(2, 2, &[1.0, 5.0, 2.0, 4.0]),
            mat(2, 2, &[2.0, 1.0, 1.0, 3.0]),
            eye(2),
            mat(2, 2, &[1.0, 0.0, 2.0, 0.0]),
            e.clone(),
            [
                0.8519516950316247,
                -0.8164662684073267,
                -0.8164662684073267,
                1.2081265789121791,
            ],
        ),
        (
            true,
            mat(2, 2, &[-0.6, 0.0, -0.1, -0.4]),
            mat(2, 1, &[1.0, 2.0]),
            mat(2, 2, &[2.0, 1.0, 1.0, 3.0]),
            m1(1.0),
            mat(2, 1, &[1.0, 2.0]),
            e.clone(),
            [
                0.9406606702918437,
                -0.7800546565232331,
                -0.7800546565232331,
                1.2245123164271892,
            ],
        ),
    ];
    for (discrete, a, b, q, r, s, e, want) in cases {
        for (sa, ea) in [(Some(&s), Some(&e)), (None, None)] {
            if sa.is_none() && (s.norm() > 0.0 || e != eye(2)) {
                continue;
            }
            let d = if discrete {
                dare_general(&a, &b, &q, &r, sa, ea, true)
            } else {
                care_general(&a, &b, &q, &r, sa, ea, true)
            }
            .unwrap();
            close(&d.s, &want, 1e-12);
            assert!(is_symmetric(&d.s));
            let res = general_residual(&a, &b, &q, &r, &s, &e, &d, discrete);
            assert!(res <= 1e-14, "residual {res:e}");
            assert!(poles_inside(&d, discrete).iter().all(|&x| x));
        }
    }
}

#[test]
fn standard_call_is_bit_identical() {
    let (a, b) = f450();
    let (qb, rb) = bryson(0.468, 0.225, 0.03826);
    let z = DMatrix::zeros(12, 4);
    let i12 = eye(12);
    for discrete in [false, true] {
        let (a, b) = if discrete {
            zoh(&a, &b, 0.01)
        } else {
            (a.clone(), b.clone())
        };
        let want = if discrete {
            dlqr(&a, &b, &qb, &rb)
        } else {
            lqr(&a, &b, &qb, &rb)
        }
        .unwrap();
        for (s, e) in [(None, None), (Some(&z), Some(&i12)), (Some(&z), None)] {
            let got = if discrete {
                dare_general(&a, &b, &qb, &rb, s, e, true)
            } else {
                care_general(&a, &b, &qb, &rb, s, e, true)
            }
            .unwrap();
            assert_eq!(got, want);
        }
    }
}

#[test]
fn scalar_anti_stabilizing_and_indefinite() {
    let one = m1(1.0);
    // 2x - x² + 1 = 0: x = 1 ± √2, closed loop 1 - x.
    let d = care_general(&one, &one, &one, &one, None, None, false).unwrap();
    assert!((d.s[(0, 0)] - (1.0 - 2f64.sqrt())).abs() < 1e-14, "{}", d.s);
    assert!(d.poles_re[0] > 0.0);
    // DARE a = 2, b = q = r = 1: s² - 4s - 1 = 0, s = 2 ± √5.
    let two = m1(2.0);
    let d = dare_general(&two, &one, &one, &one, None, None, true).unwrap();
    assert!((d.s[(0, 0)] - (2.0 + 5f64.sqrt())).abs() < 1e-13);
    let d = dare_general(&two, &one, &one, &one, None, None, false).unwrap();
    assert!((d.s[(0, 0)] - (2.0 - 5f64.sqrt())).abs() < 1e-13, "{}", d.s);
    assert!(d.poles_re[0].abs() > 1.0);
    // Indefinite q = -1/2: x = 1 ± √(1/2); the stabilizing one is 1 + √(1/2).
    let d = care_general(&one, &one, &m1(-0.5), &one, None, None, true).unwrap();
    assert!((d.s[(0, 0)] - (1.0 + 0.5f64.sqrt())).abs() < 1e-14);
    // DARE with q = -1/4, a = 2: s² - 2.75 s + 0.25 = 0 → s = (2.75 + √(2.75² - 1)) / 2.
    let d = dare_general(&two, &one, &m1(-0.25), &one, None, None, true).unwrap();
    let want = (2.75 + (2.75f64 * 2.75 - 1.0).sqrt()) / 2.0;
    assert!(
        (d.s[(0, 0)] - want).abs() < 1e-13 * want,
        "{} vs {want}",
        d.s
    );
}

#[test]
fn python_control_anti_stabilizing_cases() {
    // statefbk_test.py test_care / test_dare (their stabilizing=False branches need slycot).
    let b = eye(2);
    for (discrete, a) in [
        (false, mat(2, 2, &[1.0, 0.0, 0.0, -1.0])),
        (true, mat(2, 2, &[0.5, 0.0, 0.0, 2.0])),
    ] {
        for stabilizing in [true, false] {
            let d = if discrete {
                dare_general(&a, &b, &eye(2), &eye(2), None, None, stabilizing)
            } else {
                care_general(&a, &b, &eye(2), &eye(2), None, None, stabilizing)
            }
            .unwrap();
            assert!(poles_inside(&d, discrete).iter().all(|&x| x == stabilizing));
            let z = DMatrix::zeros(2, 2);
            let res = general_residual(&a, &b, &eye(2), &eye(2), &z, &eye(2), &d, discrete);
            assert!(res <= 1e-14, "{res:e}");
        }
    }
}

#[test]
fn random_indefinite_problems_recover_their_solution() {
    // Build A and an indefinite Q around a chosen symmetric X with a stable (resp. anti-stable)
    // closed loop, so that X is the stabilizing (anti-stabilizing) solution; the solver must
    // find it.
    let mut rng = Rng(0xD1B5_4A32_D192_ED03);
    let mut worst = 0.0f64;
    let mut indefinite = 0;
    for trial in 0..120 {
        let n = 1 + trial % 6;
        let m = 1 + (trial / 6) % 3;
        let discrete = trial % 2 == 1;
        let stabilizing = (trial / 2) % 2 == 0;
        let b = rng.matrix(n, m);
        let v = rng.matrix(m, m);
        let r = &v * v.transpose() + eye(m);
        let r = (&r + r.transpose()) * 0.5;
        let g = &b * r.clone().try_inverse().unwrap() * b.transpose();
        let w = rng.matrix(n, n);
        let x = (&w + w.transpose()) * 0.5;
        let c = rng.matrix(n, n);
        // A stable closed loop: spectral radius below 0.9 resp. real parts below -0.5; its
        // inverse resp. negative for the anti-stable one.
        let stable = if discrete {
            let rho = eigenvalues(&c)
                .unwrap()
                .iter()
                .fold(0.0f64, |acc, z| acc.max(z.0.hypot(z.1)));
            &c * (0.9 / rho.max(1e-3))
        } else {
            let top = eigenvalues(&c)
                .unwrap()
                .iter()
                .fold(f64::NEG_INFINITY, |acc, z| acc.max(z.0));
            &c - eye(n) * (top + 0.5)
        };
        let acl = match (stabilizing, discrete) {
            (true, _) => stable,
            (false, true) => match stable.clone().try_inverse() {
                Some(inv) => inv,
                None => continue,
            },
            (false, false) => -stable,
        };
        let (a, q) = if discrete {
            let a = (eye(n) + &g * &x) * &acl;
            let mut q = &x - a.transpose() * &x * &acl;
            q = (&q + q.transpose()) * 0.5;
            (a, q)
        } else {
            let a = &acl + &g * &x;
            let mut q = -(a.transpose() * &x + &x * &a - &x * &g * &x);
            q = (&q + q.transpose()) * 0.5;
            (a, q)
        };
        if SymmetricEigen::new(q.clone()).eigenvalues.min() < 0.0 {
            indefinite += 1;
        }
        let d = if discrete {
            dare_general(&a, &b, &q, &r, None, None, stabilizing)
        } else {
            care_general(&a, &b, &q, &r, None, None, stabilizing)
        };
        let d = d.unwrap_or_else(|e| panic!("trial {trial}: {e:?}"));
        let err = (&d.s - &x).norm() / x.norm();
        worst = worst.max(err);
        assert!(
            err <= 1e-8,
            "trial {trial} (discrete {discrete}, stabilizing {stabilizing}): {err:e}"
        );
        assert!(poles_inside(&d, discrete).iter().all(|&p| p == stabilizing));
        let z = DMatrix::zeros(n, m);
        let res = general_residual(&a, &b, &q, &r, &z, &eye(n), &d, discrete);
        assert!(res <= 1e-13, "trial {trial}: residual {res:e}");
    }
    assert!(indefinite >= 60, "only {indefinite} indefinite cases");
    assert!(worst <= 1e-9, "{worst:e}");
}

#[test]
fn cross_term_equals_the_reduced_problem() {
    // With [Q N; N' R] ⪰ 0 the cross-weighted LQR is the standard one on A - B R⁻¹ N',
    // Q - N R⁻¹ N' (gain shifted by R⁻¹ N').
    let (a, b) = f450();
    let mut rng = Rng(99);
    let nn = rng.matrix(12, 4) * 0.1;
    let q = eye(12) * 2.0;
    let r = eye(4);
    for discrete in [false, true] {
        let (a, b) = if discrete {
            zoh(&a, &b, 0.01)
        } else {
            (a.clone(), b.clone())
        };
        let d = if discrete {
            dare_general(&a, &b, &q, &r, Some(&nn), None, true)
        } else {
            care_general(&a, &b, &q, &r, Some(&nn), None, true)
        }
        .unwrap();
        let ab = &a - &b * nn.transpose();
        let qb = &q - &nn * nn.transpose();
        let want = if discrete {
            dlqr(&ab, &b, &qb, &r)
        } else {
            lqr(&ab, &b, &qb, &r)
        }
        .unwrap();
        assert!((&d.s - &want.s).norm() <= 1e-12 * want.s.norm());
        let res = general_residual(&a, &b, &q, &r, &nn, &eye(12), &d, discrete);
        assert!(res <= 1e-14, "{res:e}");
    }
}

#[test]
fn general_validation_errors() {
    let a = mat(2, 2, &[1.0, 0.0, -1.0, -1.0]);
    let b = eye(2);
    let q = mat(2, 2, &[2.0, 1.0, 1.0, 2.0]);
    let r = eye(2);
    let gen_err = |res: Result<Lqr>, arg: &str, needle: &str| match res {
        Err(Error::Value { arg: got, msg }) => {
            assert_eq!(got, arg, "{msg}");
            assert!(msg.contains(needle), "{msg:?} lacks {needle:?}");
        }
        other => panic!("expected a ValueError on {arg}, got {other:?}"),
    };
    for solver in [care_general, dare_general] {
        gen_err(
            solver(&a, &b, &q, &r, Some(&DMatrix::zeros(3, 2)), None, true),
            "S",
            "2×2",
        );
        gen_err(
            solver(&a, &b, &q, &r, None, Some(&DMatrix::zeros(2, 3)), true),
            "E",
            "2×2",
        );
        gen_err(
            solver(
                &a,
                &b,
                &q,
                &r,
                None,
                Some(&mat(2, 2, &[1.0, 2.0, 2.0, 4.0])),
                true,
            ),
            "E",
            "nonsingular",
        );
        let mut en = eye(2);
        en[(0, 1)] = f64::NAN;
        gen_err(solver(&a, &b, &q, &r, None, Some(&en), true), "E", "finite");
        gen_err(
            solver(
                &a,
                &b,
                &mat(2, 2, &[2.0, 1.0, -1.0, 2.0]),
                &r,
                None,
                None,
                true,
            ),
            "Q",
            "symmetric",
        );
        gen_err(
            solver(
                &a,
                &b,
                &q,
                &mat(2, 2, &[1.0, 2.0, 2.0, 1.0]),
                None,
                None,
                true,
            ),
            "R",
            "positive definite",
        );
        gen_err(
            solver(&a, &DMatrix::zeros(2, 1), &q, &m1(1.0), None, None, true),
            "B",
            "stabilizable",
        );
    }
    // Anti-stabilizing CARE with a stable mode no input reaches: refused, naming B.
    gen_err(
        care_general(
            &mat(2, 2, &[1.0, 0.0, 0.0, -1.0]),
            &mat(2, 1, &[1.0, 0.0]),
            &eye(2),
            &m1(1.0),
            None,
            None,
            false,
        ),
        "B",
        "anti-stabilizing",
    );
    gen_err(
        dare_general(
            &mat(2, 2, &[2.0, 0.0, 0.0, 0.5]),
            &mat(2, 1, &[1.0, 0.0]),
            &eye(2),
            &m1(1.0),
            None,
            None,
            false,
        ),
        "B",
        "|λ| ≤ 1",
    );
    // Entries whose squares overflow are refused (they used to reach an SVD as NaN).
    let huge = eye(2) * 1e200;
    for solver in [care_general, dare_general] {
        gen_err(solver(&huge, &b, &q, &r, None, None, true), "A", "rescale");
        gen_err(
            solver(&a, &b, &q, &r, None, Some(&huge), true),
            "E",
            "rescale",
        );
        gen_err(
            solver(&a, &b, &q, &r, Some(&huge), None, true),
            "S",
            "rescale",
        );
    }
    assert!(matches!(care(&huge, &b, &q, &r), Err(Error::Value { .. })));
    assert!(!is_stabilizable(&huge, &b, false));
    // No stabilizing solution with an indefinite Q: Hamiltonian eigenvalues ±i.
    gen_err(
        care_general(&m1(1.0), &m1(1.0), &m1(-2.0), &m1(1.0), None, None, true),
        "Q",
        "imaginary axis",
    );
    // DARE a = 1, q = -1/4 (b = r = 1): s² + s/4 + 1/4 = 0 has no real root.
    gen_err(
        dare_general(&m1(1.0), &m1(1.0), &m1(-0.25), &m1(1.0), None, None, true),
        "Q",
        "unit circle",
    );
}
