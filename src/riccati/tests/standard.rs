//! Closed forms, the paper's models, SciPy values, random systems, structure and validation of
//! the standard (PSD-weighted) equations.

use super::*;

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
        (care(&m1(1.0), &m1(1.0), &m1(1.0), &m1(1.0)).unwrap()[(0, 0)] - (1.0 + 2f64.sqrt())).abs()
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
