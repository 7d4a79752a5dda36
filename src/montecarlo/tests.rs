//! Unit tests of the Monte Carlo engine.

use super::*;
use crate::discretize::{discretize, Method};
use crate::kernel::vehicle::Vehicle;
use crate::model::{model_6dof, Inputs};
use crate::riccati::dlqr;
use nalgebra::DMatrix;

fn study(runs: usize, keep: usize) -> Study<'static> {
    let p = QuadParams::preset("f450").unwrap();
    let d = discretize(&model_6dof(&p, Inputs::Wrench), 2e-3, Method::Zoh).unwrap();
    let k = dlqr(
        &d.a,
        &d.b,
        &DMatrix::identity(12, 12),
        &DMatrix::identity(4, 4),
    )
    .unwrap()
    .k;
    let mut std = [0.0; 12];
    std[0] = 0.3;
    std[6] = 0.1;
    Study {
        nominal: p,
        ctrl: Controller::new(&k, &p, 1).unwrap(),
        model: PlantKind::Nonlinear,
        setpoint: Setpoint::Fixed(&[0.0; 12]),
        dt: 2e-3,
        steps: 50,
        runs,
        seed: 11,
        dispersion: Dispersion {
            mass: 0.1,
            inertia: 0.1,
            arm: 0.0,
            yaw_coeff: 0.0,
            max_rotor_force: 0.0,
            ..Dispersion::NONE
        },
        x0_mean: [0.0; 12],
        x0_std: std,
        force_std: 0.01,
        torque_std: 1e-4,
        envelope: Envelope {
            max_tilt: 1.4,
            max_position: 100.0,
        },
        keep,
        wind: None,
        estimator: None,
        feedforward: Feedforward::Zero,
        track: None,
    }
}

fn fold(chunks: &[Chunk]) -> Stats {
    let mut total = Stats::new(chunks[0].partial.blocks[0].len).unwrap();
    for c in chunks {
        for b in &c.partial.blocks {
            total.merge(b).unwrap();
        }
    }
    total
}

#[test]
fn chunking_and_threads_do_not_change_bits() {
    let s = study(2500, 3);
    let none = Samples::default();
    let whole = run_chunk(&s, &none, 0, 2500, Some(1), &Cancel::new()).unwrap();
    let parts = [
        run_chunk(&s, &none, 0, 1000, Some(2), &Cancel::new()).unwrap(),
        run_chunk(&s, &none, 1000, 1500, Some(2), &Cancel::new()).unwrap(),
    ];
    assert_eq!(fold(std::slice::from_ref(&whole)), fold(&parts));
    assert_eq!(&whole.final_x[..1000 * 12], &parts[0].final_x[..]);
    assert_eq!(&whole.final_x[1000 * 12..], &parts[1].final_x[..]);
    assert_eq!(whole.kept_runs, 3);
    // run i is the same in a smaller study
    let small = study(10, 0);
    let few = run_chunk(&small, &none, 0, 10, None, &Cancel::new()).unwrap();
    assert_eq!(&few.final_x[..], &whole.final_x[..120]);
    assert!(run_chunk(&s, &none, 500, 100, None, &Cancel::new()).is_err());
    assert!(run_chunk(&s, &none, 2000, 1000, None, &Cancel::new()).is_err());
}

#[test]
fn statistics_match_a_direct_computation() {
    let s = study(1200, 0);
    let c = run_chunk(&s, &Samples::default(), 0, 1200, None, &Cancel::new()).unwrap();
    let st = fold(std::slice::from_ref(&c));
    let n = st.count[50] as usize;
    assert_eq!(n, c.status.iter().filter(|f| !f.stopped()).count());
    for j in 0..12 {
        let vals: Vec<f64> = (0..1200)
            .filter(|&r| !c.status[r].stopped())
            .map(|r| c.final_x[r * 12 + j])
            .collect();
        let mean = vals.iter().sum::<f64>() / n as f64;
        let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
        let scale = 1e-300f64.max(mean.abs()).max(var.sqrt());
        assert!(
            (st.mean[50 * 12 + j] - mean).abs() <= 1e-12 * scale,
            "mean {j}"
        );
        assert!(
            (st.m2[50 * 12 + j] / n as f64 - var).abs() <= 1e-12 * var.max(1e-300),
            "var {j}"
        );
    }
}

#[test]
fn bad_dispersions_are_rejected() {
    let mut s = study(10, 0);
    s.dispersion.mass = 1.0;
    assert!(
        run_chunk(&s, &Samples::default(), 0, 10, None, &Cancel::new())
            .unwrap_err()
            .to_string()
            .contains("dispersion.mass")
    );
    let mut s = study(10, 0);
    s.dispersion.max_rotor_force = 0.1;
    assert!(run_chunk(&s, &Samples::default(), 0, 10, None, &Cancel::new()).is_err());
    let s = study(10, 0);
    let m = [1.0; 9];
    let smp = Samples {
        mass: Some(&m),
        ..Samples::default()
    };
    assert!(run_chunk(&s, &smp, 0, 10, None, &Cancel::new())
        .unwrap_err()
        .to_string()
        .contains("samples.mass"));
}

#[test]
fn chunk_draws_are_the_runs_draws_and_the_first_bad_run_is_named() {
    let s = study(3000, 0);
    let none = Samples::default();
    // 1995 runs: a short last group (three runs, its spare lanes repeat the last)
    let count = 1995;
    for threads in [1, 2] {
        let d = draw_chunk(&s, &none, 1000, count, true, Some(threads), &Cancel::new()).unwrap();
        let extras: Vec<&Extra> = d.extras.iter().flatten().collect();
        assert_eq!(
            (d.plants.len(), d.extras.len(), extras.len()),
            (250, 250, count)
        );
        for l in [0, 1, 7, 8, 999, 1991, 1992, 1993, 1994] {
            let (p, x, air, sensor, rng) = draw_run(&s, &none, 1000 + l, l).unwrap();
            let v = Vehicle::new(&p).unwrap();
            let lanes = if l >= 1992 {
                l % LANES..if l == 1994 { LANES } else { l % LANES + 1 }
            } else {
                l % LANES..l % LANES + 1
            };
            for i in lanes {
                let mut one = d.plants[l / LANES];
                one.set_lane(i, &v);
                assert_eq!(one, d.plants[l / LANES], "run {l} lane {i}");
            }
            assert_eq!(&d.x0[l * 12..l * 12 + 12], &x[..]);
            let row = &d.params[l * PARAM_COLUMNS..(l + 1) * PARAM_COLUMNS];
            let fmax = p.max_rotor_force.unwrap_or(f64::INFINITY);
            assert_eq!((row[0], row[6], row[14]), (p.mass, fmax, air.scale));
            assert_eq!((extras[l].0, extras[l].1), (air, sensor));
            assert_eq!(extras[l].2, rng);
        }
        let lean =
            draw_chunk(&s, &none, 1000, count, false, Some(threads), &Cancel::new()).unwrap();
        assert!(lean.extras.iter().all(Vec::is_empty));
        assert_eq!(
            (lean.plants, lean.x0, lean.params),
            (d.plants, d.x0, d.params)
        );
        // Three bad masses: the earliest run is named, whichever thread failed first.
        let mut m = vec![1.5; 3000];
        m[2900] = -1.0;
        m[1700] = f64::NAN;
        m[2100] = 0.0;
        let bad = Samples {
            mass: Some(&m[1000..]),
            ..Samples::default()
        };
        let err = draw_chunk(&s, &bad, 1000, 2000, false, Some(threads), &Cancel::new());
        let msg = err.err().unwrap().to_string();
        assert!(msg.contains("samples[1700].mass"), "{msg}");
    }
    let cancel = Cancel::new();
    cancel.cancel();
    let err = draw_chunk(&s, &none, 0, 1000, false, Some(2), &cancel).err();
    assert!(matches!(err, Some(Error::Interrupted)));
}
