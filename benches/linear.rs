//! Criterion benches of the linear hot paths (W1–W3 of the Core issue), in steps per second.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use nalgebra::DMatrix;
use quadrs::discretize::{discretize, Method};
use quadrs::integrate::rk4_step_matrices;
use quadrs::model::{model_6dof, Inputs};
use quadrs::propagate::{propagate, simulate, Discrete, InitialStates, InputSeries, Problem};
use quadrs::QuadParams;
use std::hint::black_box;

fn inputs(steps: usize, m: usize) -> Vec<f64> {
    let mut s = 7u64;
    (0..steps * m)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e-3
        })
        .collect()
}

fn w1_w2(c: &mut Criterion) {
    let p = QuadParams::preset("f450").unwrap();
    let s6 = model_6dof(&p, Inputs::Wrench);
    let steps = 1_000_000;
    let u = inputs(steps, 4);
    let x0 = [0.0; 12];
    let d = discretize(&s6, 1e-3, Method::Zoh).unwrap();
    let zoh = Discrete::new(&d.a, &d.b).unwrap();
    let (phi, gam) = rk4_step_matrices(&s6.a, &s6.b, 1e-3).unwrap();
    let rk4 = Discrete::new(&phi, &gam).unwrap();
    let mut g = c.benchmark_group("single_run_T1e6");
    g.sample_size(10);
    g.throughput(Throughput::Elements(steps as u64));
    for (name, sys) in [("W1_discrete_zoh", &zoh), ("W2_rk4", &rk4)] {
        g.bench_function(name, |b| {
            b.iter(|| {
                let prob = Problem {
                    sys,
                    x0: InitialStates::One(&x0),
                    u: InputSeries::Shared(&u),
                    runs: 1,
                    steps,
                    cancel: None,
                };
                black_box(simulate(&prob, None).unwrap())
            })
        });
    }
    g.finish();
}

fn w3(c: &mut Criterion) {
    // Closed loop x ← (Ad − Bd K) x with a fixed stabilising-looking contraction; the bench
    // measures the kernel, so any dense 12×12 matrix of the right size serves.
    let p = QuadParams::preset("f450").unwrap();
    let d = discretize(&model_6dof(&p, Inputs::Wrench), 2e-3, Method::Zoh).unwrap();
    let acl = &d.a * 0.999 - DMatrix::from_element(12, 12, 1e-4);
    let sys = Discrete::new(&acl, &DMatrix::zeros(12, 0)).unwrap();
    let steps = 1000;
    let mut g = c.benchmark_group("batch_closed_loop_T1000");
    g.sample_size(10);
    for runs in [100usize, 10_000, 100_000] {
        let x0 = inputs(runs, 12);
        g.throughput(Throughput::Elements((runs * steps) as u64));
        for threads in [1usize, 2] {
            g.bench_function(format!("W3_N{runs}_threads{threads}"), |b| {
                b.iter(|| {
                    let prob = Problem {
                        sys: &sys,
                        x0: InitialStates::PerRun(&x0),
                        u: InputSeries::None,
                        runs,
                        steps,
                        cancel: None,
                    };
                    black_box(propagate(&prob, Some(threads)).unwrap())
                })
            });
        }
    }
    g.finish();
}

criterion_group!(benches, w1_w2, w3);
criterion_main!(benches);
