//! Tests of the propagation kernels: every path against a plain reference loop, bit for bit.

use super::*;
use nalgebra::DMatrix;

fn random(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        })
        .collect()
}

fn system(n: usize, m: usize) -> Discrete {
    let mut phi = DMatrix::from_vec(n, n, random(n * n, 1)) * (0.9 / n as f64);
    for i in 0..n {
        phi[(i, i)] += 0.5;
    }
    Discrete::new(&phi, &DMatrix::from_vec(n, m, random(n * m, 2))).unwrap()
}

/// `runs` runs of `sys` from per-run starts `x0`, driven by `u`.
fn per_run<'a>(
    sys: &'a Discrete,
    x0: &'a [f64],
    u: InputSeries<'a>,
    runs: usize,
    steps: usize,
) -> Problem<'a> {
    Problem {
        sys,
        x0: InitialStates::PerRun(x0),
        u,
        runs,
        steps,
        cancel: None,
    }
}

/// Plain reference loop.
fn naive(sys: &Discrete, x0: &[f64], u: &[f64], steps: usize) -> Vec<f64> {
    let (n, m) = (sys.n, sys.m);
    let mut x = x0.to_vec();
    let mut out = x.clone();
    for k in 0..steps {
        let xn: Vec<f64> = (0..n)
            .map(|i| {
                let mut p = [0.0; 4];
                for j in 0..n {
                    p[j % 4] += sys.phi_rm[i * n + j] * x[j];
                }
                for q in 0..m {
                    p[(n + q) % 4] += sys.gam_rm[i * m + q] * u[k * m + q];
                }
                (p[0] + p[1]) + (p[2] + p[3])
            })
            .collect();
        x = xn;
        out.extend_from_slice(&x);
    }
    out
}

#[test]
fn batch_equals_singles_bitwise() {
    for (n, m) in [(12, 4), (6, 4), (5, 3), (12, 0), (1, 1)] {
        let sys = system(n, m);
        let runs = 19;
        let steps = 37;
        let x0 = random(runs * n, 3);
        let u = random(runs * steps * m, 4);
        let drive = if m == 0 {
            InputSeries::None
        } else {
            InputSeries::PerRun(&u)
        };
        let prob = per_run(&sys, &x0, drive, runs, steps);
        let all = simulate(&prob, Some(2)).unwrap();
        let fin = propagate(&prob, Some(1)).unwrap();
        for r in 0..runs {
            let ur = if m == 0 {
                vec![0.0; steps * m]
            } else {
                u[r * steps * m..(r + 1) * steps * m].to_vec()
            };
            let want = naive(&sys, &x0[r * n..(r + 1) * n], &ur, steps);
            let got = &all[r * (steps + 1) * n..(r + 1) * (steps + 1) * n];
            assert_eq!(got, &want[..], "n={n} m={m} run {r}");
            assert_eq!(
                &fin[r * n..(r + 1) * n],
                &want[steps * n..],
                "final n={n} run {r}"
            );
            let one = Problem {
                sys: &sys,
                x0: InitialStates::One(&x0[r * n..(r + 1) * n]),
                u: if m == 0 {
                    InputSeries::None
                } else {
                    InputSeries::Shared(&ur)
                },
                runs: 1,
                steps,
                cancel: None,
            };
            assert_eq!(simulate(&one, None).unwrap(), want);
            assert_eq!(propagate(&one, None).unwrap(), &want[steps * n..]);
        }
    }
}

#[test]
fn long_single_run_with_page_prefault_is_exact() {
    // Long enough (≥ 2^20 values) for the output to be faulted in by a second thread.
    let (n, m, steps) = (12, 4, 100_000);
    let sys = system(n, m);
    let x0 = random(n, 3);
    let u = random(steps * m, 4);
    let want = naive(&sys, &x0, &u, steps);
    for threads in [1, 2] {
        let prob = Problem {
            sys: &sys,
            x0: InitialStates::One(&x0),
            u: InputSeries::Shared(&u),
            runs: 1,
            steps,
            cancel: None,
        };
        assert_eq!(
            simulate(&prob, Some(threads)).unwrap(),
            want,
            "threads {threads}"
        );
    }
}

#[test]
fn long_single_run_checks_its_inputs_beside_the_kernel() {
    // A long run checks u on a second task: a non-finite entry anywhere is still named, for
    // all states and for the final state, with one thread and with two.
    let (n, m, steps) = (6, 4, LONG_RUN + 3);
    let sys = system(n, m);
    let x0 = random(n, 3);
    for at in [0, steps * m / 2, steps * m - 1] {
        let mut u = random(steps * m, 4);
        u[at] = f64::NAN;
        for threads in [1, 2] {
            let prob = Problem {
                sys: &sys,
                x0: InitialStates::One(&x0),
                u: InputSeries::Shared(&u),
                runs: 1,
                steps,
                cancel: None,
            };
            for all in [false, true] {
                let got = if all {
                    simulate(&prob, Some(threads))
                } else {
                    propagate(&prob, Some(threads))
                };
                let err = got.expect_err("a NaN input must be refused").to_string();
                assert!(err.starts_with("u:"), "{err}");
            }
        }
    }
}

#[test]
fn validation_names_arguments() {
    let sys = system(3, 2);
    let x0 = [0.0; 3];
    let bad = Problem {
        sys: &sys,
        x0: InitialStates::One(&x0[..2]),
        u: InputSeries::None,
        runs: 1,
        steps: 3,
        cancel: None,
    };
    assert!(simulate(&bad, None)
        .unwrap_err()
        .to_string()
        .starts_with("x0"));
    let u = [0.0, f64::NAN];
    let bad = Problem {
        sys: &sys,
        x0: InitialStates::One(&x0),
        u: InputSeries::Constant(&u),
        runs: 1,
        steps: 3,
        cancel: None,
    };
    assert!(propagate(&bad, None)
        .unwrap_err()
        .to_string()
        .starts_with("u"));
    let huge = Problem {
        sys: &sys,
        x0: InitialStates::One(&x0),
        u: InputSeries::None,
        runs: usize::MAX / 2,
        steps: 10,
        cancel: None,
    };
    assert!(matches!(simulate(&huge, None), Err(Error::Memory { .. })));
}

/// Φ with zeros (some whole zero columns, some −0.0 entries) and Γ with zeros.
fn sparse_system(n: usize, m: usize, seed: u64, scale: f64) -> Discrete {
    let v = random(n * n + n * m, seed);
    let mut phi = DMatrix::zeros(n, n);
    for i in 0..n {
        for j in 0..n {
            let r = v[i * n + j];
            phi[(i, j)] = if j == n / 2 && n > 2 {
                0.0 // an all-zero column
            } else if r.abs() < 0.2 {
                if r < 0.0 {
                    -0.0
                } else {
                    0.0
                }
            } else {
                r * scale
            };
        }
    }
    let mut gam = DMatrix::zeros(n, m);
    for i in 0..n {
        for k in 0..m {
            let r = v[n * n + i * m + k];
            gam[(i, k)] = if r.abs() < 0.25 { 0.0 } else { r };
        }
    }
    Discrete::new(&phi, &gam).unwrap()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn batch_kernels_equal_the_dense_kernel_bitwise() {
    // Unrolled sizes and generic ones; stable and overflowing systems (scale 4 blows up to
    // inf/NaN, which sends the runs to the full program); zero starts (−0.0 products).
    for (n, m) in [
        (12, 4),
        (12, 1),
        (12, 0),
        (6, 4),
        (6, 0),
        (5, 3),
        (13, 2),
        (1, 1),
    ] {
        for (seed, scale) in [(11, 0.5), (12, 1000.0)] {
            let sys = sparse_system(n, m, seed, scale);
            let runs = 20;
            let steps = if scale > 1.0 { 150 } else { 40 };
            let mut x0 = random(runs * n, seed + 1);
            for v in &mut x0[..3 * n] {
                *v = 0.0;
            }
            let u = random(runs * steps * m, seed + 2);
            let drives = [
                InputSeries::None,
                InputSeries::Constant(&u[..m]),
                InputSeries::Shared(&u[..steps * m]),
                InputSeries::PerRun(&u),
            ];
            for drive in drives {
                for x0s in [
                    InitialStates::PerRun(&x0),
                    InitialStates::One(&x0[5 * n..6 * n]),
                ] {
                    let prob = Problem {
                        sys: &sys,
                        x0: x0s,
                        u: drive,
                        runs,
                        steps,
                        cancel: None,
                    };
                    let what = format!("n={n} m={m} scale={scale} {drive:?}");
                    for all in [false, true] {
                        let dense = run_dense(&prob, Some(1), all).unwrap();
                        if scale > 1.0 && n > 2 {
                            assert!(dense.iter().any(|v| v.is_nan()), "{what}: no overflow");
                        }
                        let want = bits(&dense);
                        for threads in [1, 2] {
                            let got = if all {
                                simulate(&prob, Some(threads))
                            } else {
                                propagate(&prob, Some(threads))
                            };
                            assert!(bits(&got.unwrap()) == want, "{what} all={all}");
                        }
                    }
                }
            }
        }
    }
}

/// The paper's models and dense closed loops of them, each as Discrete, with the fixed pattern
/// its batch kernel should use (None: the kernel that reads the program's).
fn paper_systems() -> Vec<(String, Discrete, Option<usize>)> {
    use super::patterns::{SIX_DOF_FREE, SIX_DOF_ROTOR, SIX_DOF_WRENCH, THREE_DOF};
    use crate::discretize::{discretize, Method};
    use crate::model::{model_3dof, model_6dof, Inputs};
    let mut out = Vec::new();
    for name in crate::params::PRESETS {
        let p = crate::QuadParams::preset(name).unwrap();
        for method in [Method::Zoh, Method::Tustin] {
            for (inputs, fixed) in [
                (Inputs::Wrench, SIX_DOF_WRENCH),
                (Inputs::Rotor, SIX_DOF_ROTOR),
            ] {
                let d = discretize(&model_6dof(&p, inputs), 2e-3, method).unwrap();
                let what = format!("{name} 6DOF {inputs:?} {method:?}");
                out.push((what, Discrete::new(&d.a, &d.b).unwrap(), Some(fixed)));
                if inputs == Inputs::Wrench {
                    let free = Discrete::new(&d.a, &DMatrix::zeros(12, 0)).unwrap();
                    out.push((
                        format!("{name} 6DOF free {method:?}"),
                        free,
                        Some(SIX_DOF_FREE),
                    ));
                }
            }
            let d = discretize(&model_3dof(&p), 2e-3, method).unwrap();
            let what = format!("{name} 3DOF {method:?}");
            out.push((what, Discrete::new(&d.a, &d.b).unwrap(), Some(THREE_DOF)));
        }
        let s = model_6dof(&p, Inputs::Wrench);
        let (phi, gam) = crate::integrate::rk4_step_matrices(&s.a, &s.b, 1e-3).unwrap();
        // A is nilpotent of order 4, so the RK4 step has the ZOH pattern.
        let sys = Discrete::new(&phi, &gam).unwrap();
        out.push((format!("{name} 6DOF RK4 step"), sys, Some(SIX_DOF_WRENCH)));
        // Euler keeps fewer entries than the ZOH pattern: the kernel that reads them.
        let d = discretize(&s, 2e-3, Method::Euler).unwrap();
        out.push((
            format!("{name} 6DOF Euler"),
            Discrete::new(&d.a, &d.b).unwrap(),
            None,
        ));
        // A closed loop Φ − Γ K is dense (every entry of Φ kept, Γ's read at run time).
        let d = discretize(&s, 2e-3, Method::Zoh).unwrap();
        let k = DMatrix::from_vec(4, 12, random(48, 9)) * 0.1;
        let acl = &d.a - &d.b * k;
        for gam in [
            d.b.clone(),
            d.b.columns(0, 1).into_owned(),
            DMatrix::zeros(12, 0),
        ] {
            let what = format!("{name} closed loop m={}", gam.ncols());
            out.push((what, Discrete::new(&acl, &gam).unwrap(), None));
        }
    }
    out
}

#[test]
fn paper_models_use_their_fixed_patterns() {
    for (what, sys, fixed) in paper_systems() {
        let prog = sys.programs().0;
        assert_eq!(prog.fixed, fixed, "{what}");
        assert_eq!(sys.columns().fixed, prog.fixed, "{what}: one-run kernel");
        assert_eq!(prog.dense_phi, what.contains("closed loop"), "{what}");
    }
    // One more nonzero entry, or one fewer, and the pattern no longer applies.
    let (_, sys, _) = &paper_systems()[0];
    for (i, j, v) in [(5, 0, 1e-9), (0, 0, 0.0)] {
        let mut phi = DMatrix::from_row_slice(12, 12, &sys.phi_rm);
        phi[(i, j)] = v;
        let gam = DMatrix::from_row_slice(12, 4, &sys.gam_rm);
        assert_eq!(Discrete::new(&phi, &gam).unwrap().programs().0.fixed, None);
    }
}

#[test]
fn paper_models_equal_the_dense_kernel_bitwise() {
    // Every fixed pattern and the kernels that read theirs, against the dense kernel: zero
    // starts (−0.0 products) and starts near the largest double (the runs overflow to inf and
    // NaN, and are computed again by the full program).
    for (what, sys, _) in paper_systems() {
        let (n, m) = (sys.n(), sys.m());
        let (runs, steps) = (70, 300);
        let mut x0 = random(runs * n, 5);
        x0[..2 * n].fill(0.0);
        x0[40 * n..41 * n].fill(1.5e308);
        x0[63 * n + 4] = -1.7e308;
        let u = random(runs * steps * m, 6);
        let drives = [
            InputSeries::None,
            InputSeries::Constant(&u[..m]),
            InputSeries::Shared(&u[..steps * m]),
            InputSeries::PerRun(&u),
        ];
        for drive in drives
            .into_iter()
            .filter(|d| m > 0 || matches!(d, InputSeries::None))
        {
            let prob = per_run(&sys, &x0, drive, runs, steps);
            let dense = run_dense(&prob, Some(1), false).unwrap();
            assert!(dense.iter().any(|v| !v.is_finite()), "{what}: no overflow");
            let want = bits(&dense);
            assert!(
                bits(&propagate(&prob, Some(2)).unwrap()) == want,
                "{what} {drive:?}"
            );
            let want = bits(&run_dense(&prob, Some(1), true).unwrap());
            assert!(
                bits(&simulate(&prob, Some(2)).unwrap()) == want,
                "{what} {drive:?}"
            );
            // One run (the column program), finite and overflowing.
            for run in [5, 40] {
                let u1 = match drive {
                    InputSeries::PerRun(u) => {
                        InputSeries::PerRun(&u[run * steps * m..][..steps * m])
                    }
                    other => other,
                };
                let one = per_run(&sys, &x0[run * n..(run + 1) * n], u1, 1, steps);
                for all in [false, true] {
                    let want = bits(&run_dense(&one, Some(1), all).unwrap());
                    let got = if all {
                        simulate(&one, None)
                    } else {
                        propagate(&one, None)
                    };
                    assert!(bits(&got.unwrap()) == want, "{what} {drive:?} run {run}");
                }
            }
        }
    }
}

#[test]
fn non_finite_per_run_input_is_named() {
    let sys = system(12, 4);
    let (runs, steps) = (40, 90);
    let x0 = random(runs * 12, 1);
    let mut u = random(runs * steps * 4, 2);
    u[(33 * steps + 70) * 4 + 1] = f64::INFINITY;
    u[(35 * steps + 2) * 4] = f64::NAN;
    let prob = Problem {
        sys: &sys,
        x0: InitialStates::PerRun(&x0),
        u: InputSeries::PerRun(&u),
        runs,
        steps,
        cancel: None,
    };
    let want = format!(
        "u: must be finite; element {} is inf",
        (33 * steps + 70) * 4 + 1
    );
    for threads in [1, 2] {
        assert_eq!(
            propagate(&prob, Some(threads)).unwrap_err().to_string(),
            want
        );
        assert_eq!(
            simulate(&prob, Some(threads)).unwrap_err().to_string(),
            want
        );
    }
    // A run staged one value at a time (the last chunk's lanes past a multiple of four).
    let runs = 39;
    let x0 = random(runs * 12, 1);
    let mut u = random(runs * steps * 4, 2);
    u[(37 * steps + 50) * 4 + 3] = f64::NAN;
    let prob = Problem {
        x0: InitialStates::PerRun(&x0),
        u: InputSeries::PerRun(&u),
        runs,
        ..prob
    };
    let want = format!(
        "u: must be finite; element {} is NaN",
        (37 * steps + 50) * 4 + 3
    );
    assert_eq!(propagate(&prob, Some(1)).unwrap_err().to_string(), want);
}

#[test]
fn one_run_kernel_equals_the_dense_kernel_bitwise() {
    // The column program of one run against the dense block kernel: sparse systems (whole zero
    // columns, −0.0 entries; stable and overflowing to inf/NaN), zero starts (−0.0 products),
    // every input kind, and the paper's models.
    use crate::discretize::{discretize, Method};
    use crate::model::{model_6dof, Inputs};
    let p = crate::QuadParams::preset("f450").unwrap();
    let d = discretize(&model_6dof(&p, Inputs::Wrench), 1e-3, Method::Zoh).unwrap();
    let mut systems = vec![(Discrete::new(&d.a, &d.b).unwrap(), false)];
    for (n, m) in [
        (12, 4),
        (12, 1),
        (12, 0),
        (6, 4),
        (6, 0),
        (5, 3),
        (13, 2),
        (1, 1),
        (17, 5),
    ] {
        for (seed, scale) in [(21, 0.5), (22, 1000.0)] {
            systems.push((sparse_system(n, m, seed, scale), scale > 1.0 && n > 2));
        }
    }
    for (sys, overflows) in &systems {
        let (n, m) = (sys.n(), sys.m());
        let steps = 150;
        let u = random(steps * m.max(1), 7);
        for zero_start in [true, false] {
            let x0 = if zero_start {
                vec![0.0; n]
            } else {
                random(n, 8)
            };
            for drive in [
                InputSeries::None,
                InputSeries::Constant(&u[..m]),
                InputSeries::Shared(&u[..steps * m]),
                InputSeries::PerRun(&u[..steps * m]),
            ] {
                let prob = Problem {
                    sys,
                    x0: InitialStates::One(&x0),
                    u: drive,
                    runs: 1,
                    steps,
                    cancel: None,
                };
                for all in [false, true] {
                    let dense = run_dense(&prob, Some(1), all).unwrap();
                    if *overflows && !zero_start && m > 0 {
                        assert!(dense.iter().any(|v| !v.is_finite()), "no overflow");
                    }
                    let got = if all {
                        simulate(&prob, Some(1))
                    } else {
                        propagate(&prob, Some(1))
                    };
                    assert!(
                        bits(&got.unwrap()) == bits(&dense),
                        "n={n} m={m} {drive:?} all={all} zero_start={zero_start}"
                    );
                    // The portable column program too (the CPU may have taken AVX2 above).
                    let c = sys.columns();
                    let mut out = vec![0.0; dense.len()];
                    match columns::run_portable(c, &prob, &mut out, all) {
                        Some(true) => assert!(bits(&out) == bits(&dense), "portable n={n} m={m}"),
                        Some(false) if !c.pruned => assert!(bits(&out) == bits(&dense)),
                        Some(false) => {} // recomputed by the dense kernel
                        None => assert!(!Columns::sized(n, m), "n={n} m={m} not run"),
                    }
                }
            }
        }
    }
}
