//! Criterion benches of the nonlinear model, the closed loop and the Monte Carlo engine
//! (the workloads of the Nonlinear, Control and Monte Carlo issues), in run·steps per second.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use nalgebra::DMatrix;
use quadrs::arrays::{InitialStates, InputSeries};
use quadrs::closed_loop::{
    closed_loop, Controller, Envelope, Feedforward, Fleet, PlantKind, Problem, Setpoint,
};
use quadrs::discretize::{discretize, Method};
use quadrs::kernel::cancel::Cancel;
use quadrs::model::{model_6dof, Inputs as ModelInputs};
use quadrs::montecarlo::{run_chunk, Dispersion, Kind, Samples, Study};
use quadrs::nonlinear::{propagate, Batch, InputKind, Vehicle};
use quadrs::riccati::dlqr;
use quadrs::QuadParams;
use std::hint::black_box;

fn starts(runs: usize, scale: f64) -> Vec<f64> {
    let mut s = 3u64;
    (0..runs * 12)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * scale
        })
        .collect()
}

fn gain(p: &QuadParams, dt: f64) -> DMatrix<f64> {
    let d = discretize(&model_6dof(p, ModelInputs::Wrench), dt, Method::Zoh).unwrap();
    dlqr(
        &d.a,
        &d.b,
        &DMatrix::identity(12, 12),
        &DMatrix::identity(4, 4),
    )
    .unwrap()
    .k
}

fn nonlinear(c: &mut Criterion) {
    let p = QuadParams::preset("f450").unwrap();
    let plant = Vehicle::new(&p).unwrap();
    let (runs, steps) = (10_000, 1000);
    let x0 = starts(runs, 0.2);
    let f = [p.hover_force(); 4];
    let mut g = c.benchmark_group("nonlinear_N10000_T1000");
    g.sample_size(10);
    g.throughput(Throughput::Elements((runs * steps) as u64));
    for threads in [1usize, 2] {
        g.bench_function(format!("propagate_threads{threads}"), |b| {
            b.iter(|| {
                black_box(
                    propagate(
                        &plant,
                        &Batch {
                            x0: InitialStates::PerRun(&x0),
                            x0_width: 12,
                            u: InputSeries::Constant(&f),
                            input: InputKind::RotorForces,
                            dt: 2e-3,
                            steps,
                            wind: None,
                        },
                        Some(threads),
                        &Cancel::new(),
                    )
                    .unwrap(),
                )
            })
        });
    }
    g.finish();
}

fn closed(c: &mut Criterion) {
    let p = QuadParams::preset("crazyflie").unwrap();
    let plant = Vehicle::new(&p).unwrap();
    let ctrl = Controller::new(&gain(&p, 2e-3), &p, 1).unwrap();
    let (runs, steps) = (10_000, 1000);
    let x0 = starts(runs, 0.4);
    let mut g = c.benchmark_group("closed_loop_N10000_T1000");
    g.sample_size(10);
    g.throughput(Throughput::Elements((runs * steps) as u64));
    for threads in [1usize, 2] {
        g.bench_function(format!("nonlinear_saturation_threads{threads}"), |b| {
            b.iter(|| {
                let prob = Problem {
                    ctrl: &ctrl,
                    model: PlantKind::Nonlinear,
                    fleet: Fleet::One(&plant),
                    x0: &x0,
                    x0_width: 12,
                    wind: None,
                    runs,
                    setpoint: Setpoint::Fixed(&[0.0; 12]),
                    feedforward: Feedforward::Zero,
                    envelope: Envelope::NONE,
                    dt: 2e-3,
                    steps,
                    estimator: None,
                };
                black_box(closed_loop(&prob, false, Some(threads), &Cancel::new()).unwrap())
            })
        });
    }
    g.finish();
}

fn montecarlo(c: &mut Criterion) {
    let p = QuadParams::preset("f450").unwrap();
    let ctrl = Controller::new(&gain(&p, 2e-3), &p, 1).unwrap();
    let (runs, steps) = (20_000, 1000);
    let mut std = [0.0; 12];
    for j in 0..3 {
        std[j] = 0.5;
        std[6 + j] = 0.2;
    }
    let mut g = c.benchmark_group("montecarlo_N20000_T1000");
    g.sample_size(10);
    g.throughput(Throughput::Elements((runs * steps) as u64));
    for model in [PlantKind::Nonlinear, PlantKind::Linear] {
        let study = Study {
            nominal: p,
            ctrl,
            model,
            setpoint: Setpoint::Fixed(&[0.0; 12]),
            dt: 2e-3,
            steps,
            runs,
            seed: 7,
            dispersion: Dispersion {
                mass: 0.1,
                inertia: 0.1,
                arm: 0.0,
                yaw_coeff: 0.0,
                max_rotor_force: 0.0,
                kind: Kind::Uniform,
                ..Dispersion::NONE
            },
            x0_mean: [0.0; 12],
            x0_std: std,
            force_std: 0.0,
            torque_std: 0.0,
            envelope: Envelope {
                max_tilt: 1.4,
                max_position: 1000.0,
            },
            keep: 0,
            wind: None,
            estimator: None,
            feedforward: Feedforward::Zero,
            track: None,
        };
        for threads in [1usize, 2] {
            g.bench_function(format!("{model:?}_threads{threads}"), |b| {
                b.iter(|| {
                    black_box(
                        run_chunk(
                            &study,
                            &Samples::default(),
                            0,
                            runs,
                            Some(threads),
                            &Cancel::new(),
                        )
                        .unwrap(),
                    )
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, nonlinear, closed, montecarlo);
criterion_main!(benches);
