//! Unit tests of the nonlinear model (a sibling of `nonlinear.rs`).

use super::*;
use crate::arrays::{InitialStates, InputSeries};
use crate::kernel::cancel::Cancel;
use crate::params::{Layout, QuadParams};
use nalgebra::DMatrix;

// The batch calls in the argument order of their first version (no wind, 12-column x0).
#[allow(clippy::too_many_arguments)]
fn propagate(
    v: &Vehicle,
    x0: InitialStates,
    u: InputSeries,
    input: InputKind,
    dt: f64,
    steps: usize,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<BatchResult> {
    let b = Batch {
        x0,
        x0_width: 12,
        u,
        input,
        dt,
        steps,
        wind: None,
    };
    super::propagate(v, &b, threads, cancel)
}

#[allow(clippy::too_many_arguments)]
fn simulate(
    v: &Vehicle,
    x0: InitialStates,
    u: InputSeries,
    input: InputKind,
    dt: f64,
    steps: usize,
    threads: Option<usize>,
    cancel: &Cancel,
) -> Result<BatchResult> {
    let b = Batch {
        x0,
        x0_width: 12,
        u,
        input,
        dt,
        steps,
        wind: None,
    };
    super::simulate(v, &b, threads, cancel)
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn sym(&mut self, a: f64) -> f64 {
        a * (2.0 * self.next() - 1.0)
    }
}

fn params(name: &str, layout: Layout) -> QuadParams {
    let mut p = QuadParams::preset(name).unwrap();
    p.layout = layout;
    p
}

fn all_params() -> Vec<QuadParams> {
    let mut v = Vec::new();
    for name in ["f450", "crazyflie"] {
        for l in [Layout::Plus, Layout::X] {
            v.push(params(name, l));
        }
    }
    v
}

#[test]
fn hover_stays_at_rest_exactly() {
    for p in all_params() {
        let plant = Vehicle::new(&p).unwrap();
        let h = p.hover_force();
        let d = derivative(&plant, &[0.0; 12], &[h; 4]);
        assert!(d.iter().all(|&v| v == 0.0), "{d:?}");
        let r = propagate(
            &plant,
            InitialStates::One(&[0.0; 12]),
            InputSeries::Constant(&[h; 4]),
            InputKind::RotorForces,
            2e-3,
            1000,
            None,
            &Cancel::new(),
        )
        .unwrap();
        assert!(r.states.iter().all(|&v| v == 0.0));
        assert_eq!(r.status, vec![RunStatus::Ok]);
        assert_eq!(r.saturated_steps, vec![0]);
        let r = propagate(
            &plant,
            InitialStates::One(&[0.0; 12]),
            InputSeries::Constant(&[p.mass * p.g, 0.0, 0.0, 0.0]),
            InputKind::Wrench,
            2e-3,
            100,
            None,
            &Cancel::new(),
        )
        .unwrap();
        assert!(r.states.iter().all(|&v| v == 0.0));
    }
}

#[test]
fn free_fall_accelerates_at_g() {
    let p = params("f450", Layout::Plus);
    let plant = Vehicle::new(&p).unwrap();
    let mut rng = Rng(7);
    for _ in 0..100 {
        let x: [f64; 12] = std::array::from_fn(|_| rng.sym(1.0));
        let d = derivative(&plant, &x, &[0.0; 4]);
        assert_eq!(d[5], p.g);
        assert_eq!(d[3], 0.0);
        assert_eq!(d[4], 0.0);
        assert_eq!(&d[..3], &x[3..6]);
    }
    let dt = 1e-3;
    let r = simulate(
        &plant,
        InitialStates::One(&[0.0; 12]),
        InputSeries::Constant(&[0.0; 4]),
        InputKind::RotorForces,
        dt,
        1000,
        None,
        &Cancel::new(),
    )
    .unwrap();
    for k in [1usize, 10, 1000] {
        let t = k as f64 * dt;
        let z = r.states[k * 12 + 2];
        let vz = r.states[k * 12 + 5];
        assert!((z - 0.5 * p.g * t * t).abs() < 1e-12, "{z}");
        assert!((vz - p.g * t).abs() < 1e-12);
        assert_eq!(r.states[k * 12], 0.0);
        assert_eq!(r.states[k * 12 + 7], 0.0);
    }
}

#[test]
fn torque_free_spin_conserves_momentum_and_energy() {
    let p = QuadParams::new(1.0, 0.2, [1e-3, 2e-3, 3e-3], 0.01, 9.81, None, Layout::Plus).unwrap();
    let plant = Vehicle::new(&p).unwrap();
    let mut x = [0.0; 12];
    x[9] = 0.3;
    x[10] = 0.2;
    x[11] = 2.0;
    let inv = |x: &[f64; 12]| {
        let l: Vec<f64> = (0..3).map(|i| p.inertia[i] * x[9 + i]).collect();
        let h = (l[0] * l[0] + l[1] * l[1] + l[2] * l[2]).sqrt();
        let e = 0.5
            * (0..3)
                .map(|i| p.inertia[i] * x[9 + i] * x[9 + i])
                .sum::<f64>();
        (h, e)
    };
    let (h0, e0) = inv(&x);
    let mut moved = 0.0f64;
    for _ in 0..2000 {
        assert_eq!(
            rk4_step_wrench(&plant, &mut x, &[0.0; 4], 1e-3),
            StepStatus::Ok
        );
        let (h, e) = inv(&x);
        assert!(((h - h0) / h0).abs() < 1e-10, "{h} {h0}");
        assert!(((e - e0) / e0).abs() < 1e-10, "{e} {e0}");
        moved = moved.max((x[9] - 0.3).abs());
    }
    assert!(moved > 1e-3, "the spin should precess");
}

#[test]
fn pure_yaw_torque_changes_only_psi_and_r() {
    for p in all_params() {
        let plant = Vehicle::new(&p).unwrap();
        let tz = 1e-3 * p.mass;
        let r = simulate(
            &plant,
            InitialStates::One(&[0.0; 12]),
            InputSeries::Constant(&[p.mass * p.g, 0.0, 0.0, tz]),
            InputKind::Wrench,
            2e-3,
            500,
            None,
            &Cancel::new(),
        )
        .unwrap();
        let last = &r.states[500 * 12..];
        for (j, v) in last.iter().enumerate() {
            if j == 8 || j == 11 {
                assert!(*v > 0.0);
            } else {
                assert_eq!(*v, 0.0, "state {j}");
            }
        }
        let wr = (tz * plant.inv_inertia[2]) * 1.0;
        assert!((last[11] - wr).abs() < 1e-12 * wr.max(1.0));
        assert!((last[8] - 0.5 * wr * 1.0).abs() < 1e-12);
    }
}

fn linear_model(p: &QuadParams) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut a = DMatrix::zeros(12, 12);
    let mut b = DMatrix::zeros(12, 4);
    for (i, j) in [(0, 3), (1, 4), (2, 5), (6, 9), (7, 10), (8, 11)] {
        a[(i, j)] = 1.0;
    }
    a[(3, 7)] = -p.g;
    a[(4, 6)] = p.g;
    b[(5, 0)] = -1.0 / p.mass;
    b[(9, 1)] = 1.0 / p.inertia[0];
    b[(10, 2)] = 1.0 / p.inertia[1];
    b[(11, 3)] = 1.0 / p.inertia[2];
    (a, b)
}

#[test]
fn jacobian_at_hover_is_the_linear_model() {
    for p in all_params() {
        let (a0, bu) = linear_model(&p);
        let m = DMatrix::from_fn(4, 4, |i, j| p.mixer()[(i, j)]);
        let (a, b) = linearize(&p, &[0.0; 12], &[p.hover_force(); 4]).unwrap();
        assert!((&a - &a0).abs().max() <= 1e-12, "{p:?}");
        let br = &bu * &m;
        let scale = br.abs().max();
        assert!((&b - &br).abs().max() <= 1e-12 * scale, "{}", &b - &br);
        let (aw, bw) = linearize_wrench(&p, &[0.0; 12], &[p.mass * p.g, 0.0, 0.0, 0.0]).unwrap();
        assert!((&aw - &a0).abs().max() <= 1e-12);
        assert!((&bw - &bu).abs().max() <= 1e-12 * bu.abs().max());
    }
}

#[test]
fn jacobian_matches_finite_differences() {
    let mut rng = Rng(12345);
    for p in all_params() {
        let plant = Vehicle::new(&p).unwrap();
        for _ in 0..20 {
            let x: [f64; 12] =
                std::array::from_fn(|j| rng.sym(if (6..9).contains(&j) { 1.2 } else { 2.0 }));
            let f: [f64; 4] = std::array::from_fn(|_| p.hover_force() * (1.0 + rng.sym(0.5)));
            let (a, b) = linearize(&p, &x, &f).unwrap();
            let h = 1e-6;
            for j in 0..12 {
                let (mut xp, mut xm) = (x, x);
                xp[j] += h;
                xm[j] -= h;
                let dp = derivative(&plant, &xp, &f);
                let dm = derivative(&plant, &xm, &f);
                for i in 0..12 {
                    let fd = (dp[i] - dm[i]) / (2.0 * h);
                    let tol = 1e-7 * (1.0 + a[(i, j)].abs());
                    assert!(
                        (fd - a[(i, j)]).abs() < tol,
                        "A[{i},{j}] {fd} vs {}",
                        a[(i, j)]
                    );
                }
            }
            for j in 0..4 {
                let (mut fp, mut fm) = (f, f);
                let hf = 1e-6 * p.hover_force();
                fp[j] += hf;
                fm[j] -= hf;
                let dp = derivative(&plant, &x, &fp);
                let dm = derivative(&plant, &x, &fm);
                for i in 0..12 {
                    let fd = (dp[i] - dm[i]) / (2.0 * hf);
                    let tol = 1e-7 * (1.0 + b[(i, j)].abs());
                    assert!(
                        (fd - b[(i, j)]).abs() < tol,
                        "B[{i},{j}] {fd} vs {}",
                        b[(i, j)]
                    );
                }
            }
        }
    }
}

#[test]
fn clipping_is_counted() {
    let p = params("crazyflie", Layout::Plus);
    let plant = Vehicle::new(&p).unwrap();
    assert_eq!(
        clip_forces(&plant, &[0.2, -0.1, 0.05, 0.1125]),
        ([0.1125, 0.0, 0.05, 0.1125], true)
    );
    assert!(!clip_forces(&plant, &[0.1, 0.0, 0.05, 0.1125]).1);
    let h = p.hover_force();
    let steps = 10;
    let mut seq = vec![h; steps * 4];
    seq[3 * 4] = 0.5; // step 3: over the maximum
    seq[7 * 4 + 2] = -0.01; // step 7: negative
    seq[8 * 4] = 0.2;
    seq[8 * 4 + 1] = 0.2; // step 8: two rotors, one step
    let r = propagate(
        &plant,
        InitialStates::One(&[0.0; 12]),
        InputSeries::Shared(&seq),
        InputKind::RotorForces,
        1e-3,
        steps,
        None,
        &Cancel::new(),
    )
    .unwrap();
    assert_eq!(r.saturated_steps, vec![3]);
    // Same forces as a wrench: never clipped.
    let r = propagate(
        &plant,
        InitialStates::One(&[0.0; 12]),
        InputSeries::Constant(&[1.0, 0.0, 0.0, 0.0]),
        InputKind::Wrench,
        1e-3,
        5,
        None,
        &Cancel::new(),
    )
    .unwrap();
    assert_eq!(r.saturated_steps, vec![0]);
    // f450 has no upper limit: only negative forces are clipped.
    let pf = Vehicle::new(&params("f450", Layout::Plus)).unwrap();
    let r = propagate(
        &pf,
        InitialStates::One(&[0.0; 12]),
        InputSeries::Constant(&[100.0, 100.0, 100.0, -1.0]),
        InputKind::RotorForces,
        1e-3,
        5,
        None,
        &Cancel::new(),
    )
    .unwrap();
    assert_eq!(r.saturated_steps, vec![5]);
}

#[test]
fn singular_run_is_flagged_and_frozen_while_others_go_on() {
    let p = params("f450", Layout::Plus);
    let plant = Vehicle::new(&p).unwrap();
    let h = p.hover_force();
    let mut x0 = vec![0.0; 3 * 12];
    x0[7] = 0.1; // run 0: mild pitch
    x0[12 + 7] = 1.5; // run 1: pitching up through π/2
    x0[12 + 10] = 2.0;
    x0[24 + 6] = 0.2; // run 2: roll
    let steps = 200;
    let r = simulate(
        &plant,
        InitialStates::PerRun(&x0),
        InputSeries::Constant(&[h; 4]),
        InputKind::RotorForces,
        2e-3,
        steps,
        Some(2),
        &Cancel::new(),
    )
    .unwrap();
    assert_eq!(r.status[0], RunStatus::Ok);
    assert_eq!(r.status[2], RunStatus::Ok);
    let k = match r.status[1] {
        RunStatus::Singular { step } => step,
        s => panic!("{s:?}"),
    };
    assert!(k > 0 && k < steps);
    let traj = &r.states[(steps + 1) * 12..2 * (steps + 1) * 12];
    let frozen = &traj[k * 12..(k + 1) * 12];
    assert!(frozen[7] < std::f64::consts::FRAC_PI_2 && frozen.iter().all(|v| v.is_finite()));
    for kk in k..=steps {
        assert_eq!(&traj[kk * 12..(kk + 1) * 12], frozen);
    }
    // The single-step API agrees: the failing step is refused and leaves the state alone.
    let mut xs: [f64; 12] = frozen.try_into().unwrap();
    assert_eq!(
        rk4_step(&plant, &mut xs, &[h; 4], 2e-3),
        StepStatus::Singular
    );
    assert_eq!(&xs[..], frozen);
    // Others match their solo runs.
    for i in [0usize, 2] {
        let solo = simulate(
            &plant,
            InitialStates::One(&x0[i * 12..(i + 1) * 12]),
            InputSeries::Constant(&[h; 4]),
            InputKind::RotorForces,
            2e-3,
            steps,
            Some(1),
            &Cancel::new(),
        )
        .unwrap();
        assert_eq!(
            &solo.states[..],
            &r.states[i * (steps + 1) * 12..(i + 1) * (steps + 1) * 12]
        );
    }
    let fin = propagate(
        &plant,
        InitialStates::PerRun(&x0),
        InputSeries::Constant(&[h; 4]),
        InputKind::RotorForces,
        2e-3,
        steps,
        None,
        &Cancel::new(),
    )
    .unwrap();
    assert_eq!(fin.status, r.status);
    assert_eq!(&fin.states[12..24], frozen);
    // Singular state given directly.
    let mut xs = [0.0; 12];
    xs[7] = std::f64::consts::FRAC_PI_2;
    assert_eq!(
        rk4_step(&plant, &mut xs, &[h; 4], 1e-3),
        StepStatus::Singular
    );
    assert!(derivative_checked(&plant, &xs, &[h; 4], false).is_err());
    assert!(linearize(&p, &xs, &[h; 4]).is_err());
}

#[test]
fn non_finite_run_is_flagged() {
    let p = params("f450", Layout::Plus);
    let plant = Vehicle::new(&p).unwrap();
    let mut x0 = vec![0.0; 24];
    x0[12 + 3] = 1e308;
    x0[12] = 1.7e308;
    let r = propagate(
        &plant,
        InitialStates::PerRun(&x0),
        InputSeries::Constant(&[0.0; 4]),
        InputKind::RotorForces,
        1.0,
        10,
        None,
        &Cancel::new(),
    )
    .unwrap();
    assert_eq!(
        r.status,
        vec![RunStatus::Ok, RunStatus::NonFinite { step: 0 }]
    );
    assert_eq!(&r.states[12..], &x0[12..]);
}

fn random_batch(n: usize, steps: usize, seed: u64) -> (QuadParams, Vec<f64>, Vec<f64>) {
    let p = params("crazyflie", Layout::X);
    let mut rng = Rng(seed);
    let x0: Vec<f64> = (0..n * 12)
        .map(|j| rng.sym(if (6..9).contains(&(j % 12)) { 0.8 } else { 1.0 }))
        .collect();
    let h = p.hover_force();
    let f: Vec<f64> = (0..n * steps * 4)
        .map(|_| h * (1.0 + rng.sym(0.9)))
        .collect();
    (p, x0, f)
}

#[test]
fn batch_equals_loop_of_single_runs_bitwise() {
    let (n, steps, dt) = (13, 300, 2e-3);
    let (p, x0, f) = random_batch(n, steps, 99);
    let plant = Vehicle::new(&p).unwrap();
    let r = simulate(
        &plant,
        InitialStates::PerRun(&x0),
        InputSeries::PerRun(&f),
        InputKind::RotorForces,
        dt,
        steps,
        None,
        &Cancel::new(),
    )
    .unwrap();
    let fin = propagate(
        &plant,
        InitialStates::PerRun(&x0),
        InputSeries::PerRun(&f),
        InputKind::RotorForces,
        dt,
        steps,
        None,
        &Cancel::new(),
    )
    .unwrap();
    assert!(r.saturated_steps.iter().any(|&c| c > 0));
    for i in 0..n {
        let mut x: [f64; 12] = x0[i * 12..(i + 1) * 12].try_into().unwrap();
        let mut sat = 0;
        let mut status = RunStatus::Ok;
        for k in 0..steps {
            let o = (i * steps + k) * 4;
            let (fc, s) = clip_forces(&plant, &f[o..o + 4].try_into().unwrap());
            match rk4_step(&plant, &mut x, &fc, dt) {
                StepStatus::Ok => sat += s as u64,
                StepStatus::Singular => {
                    status = RunStatus::Singular { step: k };
                    break;
                }
                StepStatus::NonFinite => {
                    status = RunStatus::NonFinite { step: k };
                    break;
                }
            }
            let row = (i * (steps + 1) + k + 1) * 12;
            assert_eq!(&r.states[row..row + 12], &x[..], "run {i} step {k}");
        }
        assert_eq!(&fin.states[i * 12..(i + 1) * 12], &x[..]);
        assert_eq!(r.saturated_steps[i], sat);
        assert_eq!(r.status[i], status);
        assert_eq!(fin.status[i], status);
        // Run i alone, as a batch of one.
        let solo = propagate(
            &plant,
            InitialStates::One(&x0[i * 12..(i + 1) * 12]),
            InputSeries::Shared(&f[i * steps * 4..(i + 1) * steps * 4]),
            InputKind::RotorForces,
            dt,
            steps,
            Some(1),
            &Cancel::new(),
        )
        .unwrap();
        assert_eq!(&solo.states[..], &x[..]);
    }
}

#[test]
fn thread_count_does_not_change_bits() {
    let (n, steps) = (37, 200);
    let (p, x0, f) = random_batch(n, steps, 5);
    let plant = Vehicle::new(&p).unwrap();
    let r1 = propagate(
        &plant,
        InitialStates::PerRun(&x0),
        InputSeries::PerRun(&f),
        InputKind::RotorForces,
        2e-3,
        steps,
        Some(1),
        &Cancel::new(),
    )
    .unwrap();
    let r2 = propagate(
        &plant,
        InitialStates::PerRun(&x0),
        InputSeries::PerRun(&f),
        InputKind::RotorForces,
        2e-3,
        steps,
        Some(2),
        &Cancel::new(),
    )
    .unwrap();
    let r3 = propagate(
        &plant,
        InitialStates::PerRun(&x0),
        InputSeries::PerRun(&f),
        InputKind::RotorForces,
        2e-3,
        steps,
        Some(3),
        &Cancel::new(),
    )
    .unwrap();
    assert_eq!(r1, r2);
    assert_eq!(r1, r3);
    let (fw, _) = f.split_at(steps * 4);
    let w1 = simulate(
        &plant,
        InitialStates::PerRun(&x0),
        InputSeries::Shared(fw),
        InputKind::Wrench,
        2e-3,
        steps,
        Some(1),
        &Cancel::new(),
    )
    .unwrap();
    let w2 = simulate(
        &plant,
        InitialStates::PerRun(&x0),
        InputSeries::Shared(fw),
        InputKind::Wrench,
        2e-3,
        steps,
        Some(2),
        &Cancel::new(),
    )
    .unwrap();
    assert_eq!(w1, w2);
}

#[test]
fn bad_inputs_are_errors() {
    let p = params("f450", Layout::Plus);
    let plant = Vehicle::new(&p).unwrap();
    let x = [0.0; 12];
    let f = [1.0; 4];
    let arg = |r: Result<BatchResult>| match r {
        Err(Error::Value { arg, .. }) => arg,
        other => panic!("{other:?}"),
    };
    let go = |x0: InitialStates, u: InputSeries, dt: f64, steps: usize| {
        propagate(
            &plant,
            x0,
            u,
            InputKind::RotorForces,
            dt,
            steps,
            None,
            &Cancel::new(),
        )
    };
    for dt in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert_eq!(
            arg(go(
                InitialStates::One(&x),
                InputSeries::Constant(&f),
                dt,
                10
            )),
            "dt"
        );
    }
    assert_eq!(
        arg(go(
            InitialStates::One(&x[..11]),
            InputSeries::Constant(&f),
            1e-3,
            10
        )),
        "x0"
    );
    assert_eq!(
        arg(go(
            InitialStates::PerRun(&[0.0; 25]),
            InputSeries::Constant(&f),
            1e-3,
            10
        )),
        "x0"
    );
    let mut xn = x;
    xn[3] = f64::NAN;
    assert_eq!(
        arg(go(
            InitialStates::One(&xn),
            InputSeries::Constant(&f),
            1e-3,
            10
        )),
        "x0"
    );
    assert_eq!(
        arg(go(
            InitialStates::One(&x),
            InputSeries::Constant(&f[..3]),
            1e-3,
            10
        )),
        "F"
    );
    assert_eq!(
        arg(go(
            InitialStates::One(&x),
            InputSeries::Shared(&[1.0; 8]),
            1e-3,
            3
        )),
        "F"
    );
    assert_eq!(
        arg(go(
            InitialStates::One(&x),
            InputSeries::PerRun(&[1.0; 10]),
            1e-3,
            2
        )),
        "F"
    );
    assert_eq!(
        arg(go(
            InitialStates::PerRun(&[0.0; 24]),
            InputSeries::PerRun(&[1.0; 24]),
            1e-3,
            2
        )),
        "F"
    );
    assert_eq!(
        arg(go(
            InitialStates::One(&x),
            InputSeries::PerRun(&[]),
            1e-3,
            0
        )),
        "steps"
    );
    assert_eq!(
        arg(go(
            InitialStates::One(&x),
            InputSeries::Constant(&[1.0, f64::INFINITY, 0.0, 0.0]),
            1e-3,
            1
        )),
        "F"
    );
    assert_eq!(
        arg(go(
            InitialStates::One(&x),
            InputSeries::Shared(&[]),
            1e-3,
            usize::MAX
        )),
        "steps"
    );
    assert!(simulate(
        &plant,
        InitialStates::One(&x),
        InputSeries::Constant(&f),
        InputKind::RotorForces,
        1e-3,
        usize::MAX,
        None,
        &Cancel::new()
    )
    .is_err());
    assert!(matches!(
        simulate(
            &plant,
            InitialStates::PerRun(&[0.0; 120]),
            InputSeries::Constant(&f),
            InputKind::RotorForces,
            1e-3,
            usize::MAX / 64,
            None,
            &Cancel::new()
        ),
        Err(Error::Memory { .. })
    ));
    assert!(propagate(
        &plant,
        InitialStates::One(&x),
        InputSeries::Constant(&f),
        InputKind::RotorForces,
        1e-3,
        0,
        Some(100_000),
        &Cancel::new()
    )
    .is_err());
    assert!(Vehicle::new(&QuadParams { mass: 0.0, ..p }).is_err());
    assert!(linearize(&p, &[f64::NAN; 12], &f).is_err());
    assert!(linearize(&p, &x, &[f64::NAN; 4]).is_err());
    assert!(derivative_checked(&plant, &x, &[f64::NAN; 4], false).is_err());
    // Zero steps: the initial state comes back.
    let r = go(
        InitialStates::One(&[1.0; 12]),
        InputSeries::Shared(&[]),
        1e-3,
        0,
    )
    .unwrap();
    assert_eq!(r.states, vec![1.0; 12]);
    let r = go(
        InitialStates::PerRun(&[]),
        InputSeries::Constant(&f),
        1e-3,
        5,
    )
    .unwrap();
    assert_eq!(r.runs, 0);
}
