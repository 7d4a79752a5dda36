//! Tests of the references and the feed-forward: waypoints, joints, the closed-form
//! rest-to-rest polynomial, the domain rule, argument errors, hover, and the flatness
//! check (the nominal vehicle flown open loop on the feed-forward, RK4 at 1 ms, wrenches at the
//! stage times).

use super::spline::falling;
use super::*;
use crate::kernel::lanes::Lanes;
use crate::kernel::plant::{Plant, RigidAero, RigidBody, State};
use crate::kernel::step::{rk4_staged, StepStatus};
use crate::kernel::vehicle::{Vehicle, VehicleLanes};

const WAYPOINTS: [[f64; 4]; 6] = [
    [0.0, 0.0, 0.0, 0.0],
    [1.0, 2.0, -1.0, 0.5],
    [3.0, 1.0, -2.0, 1.5],
    [4.0, -1.0, -1.5, 0.2],
    [2.0, 0.5, 0.0, -0.4],
    [-1.0, 0.0, -0.5, 0.0],
];

/// The figure-eight of the issue: 5 s per eight, 0.85 m amplitudes, peak tilt 0.507 rad.
fn eight() -> Reference {
    Reference::Lissajous(
        Lissajous::new(
            [0.85, 0.85, 0.0],
            5.0,
            [0.0, 0.0, -2.0],
            [1.0, 2.0, 0.0],
            [0.0; 3],
            0.0,
            Some(5.0),
        )
        .unwrap(),
    )
}

fn f450() -> QuadParams {
    QuadParams::preset("f450").unwrap()
}

/// The j-th time derivative of axis `a` of segment `i` at the local time s (any j).
fn seg(m: &MinimumSnap, i: usize, a: usize, s: f64, j: usize) -> f64 {
    let sp = m.spline();
    let nc = sp.degree() + 1;
    let c = &sp.coefficients()[i * nc * 4..(i + 1) * nc * 4];
    let v: f64 = (j..nc)
        .map(|k| falling(k, j) * s.powi((k - j) as i32) * c[k * 4 + a])
        .sum();
    v / sp.durations()[i].powi(j as i32)
}

#[test]
fn minimum_snap_passes_every_waypoint_and_rests_at_the_ends() {
    for times in [None, Some(&[0.0, 1.0, 2.5, 3.0, 5.0, 5.7][..])] {
        let m = MinimumSnap::new(&WAYPOINTS, times, 1.0, 1.0).unwrap();
        let r = Reference::MinimumSnap(m.clone());
        for (i, w) in WAYPOINTS.iter().enumerate() {
            let f = r.evaluate(m.spline().times()[i]);
            for a in 0..3 {
                assert!((f.pos[a] - w[a]).abs() <= 1e-12, "{i} {a}");
            }
            assert!((f.yaw - w[3]).abs() <= 1e-12);
            if i > 0 {
                for a in 0..4 {
                    assert!((seg(&m, i - 1, a, 1.0, 0) - w[a]).abs() <= 1e-12);
                }
            }
        }
        for t in [r.t_start(), r.t_end()] {
            let f = r.evaluate(t);
            for d in [f.vel, f.acc, f.jerk] {
                assert!(d.iter().all(|x| x.abs() <= 1e-12), "{d:?}");
            }
            assert!(f.yaw_rate.abs() <= 1e-12 && f.yaw_acc.abs() <= 1e-12);
        }
    }
}

#[test]
fn minimum_snap_joints_are_continuous_to_the_sixth_derivative() {
    let m = MinimumSnap::new(&WAYPOINTS, Some(&[0.0, 0.3, 2.5, 3.0, 6.0, 6.2]), 1.0, 1.0).unwrap();
    let n = m.spline().durations().len();
    let mut worst: f64 = 0.0;
    for i in 1..n {
        for j in 0..7 {
            for a in 0..4 {
                let (l, r) = (seg(&m, i - 1, a, 1.0, j), seg(&m, i, a, 0.0, j));
                let scale = [(i - 1, 0.0), (i - 1, 0.5), (i - 1, 1.0), (i, 0.0), (i, 0.5)]
                    .iter()
                    .map(|&(k, s)| seg(&m, k, a, s, j).abs())
                    .fold(1e-300, f64::max);
                worst = worst.max((l - r).abs() / scale);
            }
        }
    }
    assert!(worst < 1e-11, "worst relative jump {worst:e}");
}

#[test]
fn two_waypoints_give_the_rest_to_rest_polynomial() {
    let (p0, p1) = ([1.0, -2.0, 0.5, 0.3], [4.0, 2.0, -3.0, -1.0]);
    let (t0, tt) = (2.0, 3.0);
    let r = Reference::MinimumSnap(
        MinimumSnap::new(&[p0, p1], Some(&[t0, t0 + tt]), 1.0, 1.0).unwrap(),
    );
    for i in 0..=40 {
        let s = i as f64 / 40.0;
        let poly = [
            35.0 * s.powi(4) - 84.0 * s.powi(5) + 70.0 * s.powi(6) - 20.0 * s.powi(7),
            (140.0 * s.powi(3) - 420.0 * s.powi(4) + 420.0 * s.powi(5) - 140.0 * s.powi(6)) / tt,
            (420.0 * s * s - 1680.0 * s.powi(3) + 2100.0 * s.powi(4) - 840.0 * s.powi(5))
                / tt.powi(2),
            (840.0 * s - 5040.0 * s * s + 8400.0 * s.powi(3) - 4200.0 * s.powi(4)) / tt.powi(3),
            (840.0 - 10080.0 * s + 25200.0 * s * s - 16800.0 * s.powi(3)) / tt.powi(4),
        ];
        let f = r.evaluate(t0 + tt * s);
        let got = [f.pos, f.vel, f.acc, f.jerk, f.snap];
        for j in 0..5 {
            for a in 0..3 {
                let want = poly[j] * (p1[a] - p0[a]) + if j == 0 { p0[a] } else { 0.0 };
                assert!(
                    (got[j][a] - want).abs() <= 1e-12 * (1.0 + want.abs()),
                    "{j} {a} {s}"
                );
            }
        }
        assert!((f.yaw - (p0[3] + poly[0] * (p1[3] - p0[3]))).abs() <= 1e-13);
        assert!((f.yaw_rate - poly[1] * (p1[3] - p0[3])).abs() <= 1e-13);
    }
}

#[test]
fn time_allocation_and_domain_hold() {
    let w = [
        [0.0, 0.0, 0.0, 0.0],
        [3.0, 4.0, 0.0, 0.0],
        [3.0, 4.0, 0.0, 2.0],
        [3.0, 4.0, -1.0, 2.0],
    ];
    let m = MinimumSnap::new(&w, None, 2.5, 0.5).unwrap();
    assert_eq!(m.spline().times(), &[0.0, 2.0, 6.0, 6.4]);
    let r = Reference::MinimumSnap(m);
    assert_eq!(r.evaluate(-1.0), Flat::rest([0.0; 3], 0.0));
    let end = r.evaluate(1e6);
    assert_eq!((end.vel, end.snap, end.yaw_rate), ([0.0; 3], [0.0; 3], 0.0));
    assert!((end.pos[2] + 1.0).abs() < 1e-15 && (end.yaw - 2.0).abs() < 1e-15);
    let c =
        Reference::Circle(Circle::new(2.0, 8.0, [1.0, 1.0, -1.0], 0.0, 0.0, Some(3.0)).unwrap());
    assert_eq!(c.evaluate(-0.5), Flat::rest([3.0, 1.0, -1.0], 0.0));
    let last = c.evaluate(3.0);
    assert_eq!(c.evaluate(7.0), Flat::rest(last.pos, 0.0));
    let h = Reference::Hover(Hover::new([1.0, 2.0, -3.0], 0.5).unwrap());
    assert_eq!(h.evaluate(-1e9), Flat::rest([1.0, 2.0, -3.0], 0.5));
}

#[test]
fn series_interpolates_with_natural_ends() {
    let t: Vec<f64> = (0..21).map(|i| i as f64 * 0.1).collect();
    let pos: Vec<[f64; 3]> = t
        .iter()
        .map(|&x| [x.sin(), x * x, (2.0 * x).cos()])
        .collect();
    let yaw: Vec<f64> = t.iter().map(|&x| 0.3 * x).collect();
    let r = Reference::Series(Series::new(&t, &pos, Some(&yaw)).unwrap());
    for (i, &ti) in t.iter().enumerate() {
        let f = r.evaluate(ti);
        for a in 0..3 {
            assert!((f.pos[a] - pos[i][a]).abs() <= 1e-13);
        }
        assert!((f.yaw - yaw[i]).abs() <= 1e-13);
    }
    for ti in [0.0, 2.0] {
        let f = r.evaluate(ti);
        assert!(
            f.jerk.iter().chain(&f.snap).all(|x| x.abs() < 1e-9),
            "{f:?}"
        );
    }
    // accurate inside for smooth data
    let f = r.evaluate(1.05);
    assert!((f.vel[0] - 1.05f64.cos()).abs() < 1e-6);
}

fn message<T: std::fmt::Debug>(r: Result<T>) -> String {
    r.unwrap_err().to_string()
}

#[test]
fn bad_arguments_name_themselves() {
    let one = [[0.0; 4]];
    assert!(
        message(MinimumSnap::new(&one, None, 1.0, 1.0)).starts_with("waypoints: need at least two")
    );
    let two = [[0.0; 4], [1.0, 0.0, 0.0, 0.0]];
    let nan = [[0.0; 4], [f64::NAN, 0.0, 0.0, 0.0]];
    assert!(
        message(MinimumSnap::new(&nan, None, 1.0, 1.0)).starts_with("waypoints: must be finite")
    );
    assert!(message(MinimumSnap::new(&two, Some(&[1.0, 1.0]), 1.0, 1.0))
        .starts_with("times: must be strictly increasing"));
    assert!(message(MinimumSnap::new(&two, Some(&[1.0]), 1.0, 1.0))
        .starts_with("times: must have shape"));
    assert!(message(MinimumSnap::new(&two, None, 0.0, 1.0)).starts_with("speed: "));
    assert!(message(MinimumSnap::new(&two, None, 1.0, f64::NAN)).starts_with("yaw_speed: "));
    assert!(message(MinimumSnap::new(&[[0.0; 4]; 2], None, 1.0, 1.0))
        .starts_with("waypoints: waypoints 0 and 1 coincide"));
    assert!(message(Series::new(&[0.0], &[[0.0; 3]], None)).starts_with("t: need at least three"));
    assert!(message(Series::new(&[0.0, 1.0], &[[0.0; 3]], None))
        .starts_with("positions: must have shape"));
    assert!(message(Series::new(
        &[0.0, 1.0],
        &[[0.0; 3]; 2],
        Some(&[0.0, f64::INFINITY])
    ))
    .starts_with("yaw: "));
    assert!(message(Circle::new(-1.0, 1.0, [0.0; 3], 0.0, 0.0, None)).starts_with("radius: "));
    assert!(
        message(Circle::new(1.0, 1.0, [0.0; 3], 0.0, 0.0, Some(0.0))).starts_with("duration: ")
    );
    assert!(message(Lissajous::new(
        [1.0; 3],
        1.0,
        [0.0; 3],
        [1.0, -1.0, 0.0],
        [0.0; 3],
        0.0,
        None
    ))
    .starts_with("ratio: "));
    assert!(message(Hover::new([0.0, f64::NAN, 0.0], 0.0)).starts_with("point: "));
    let h = Reference::Hover(Hover::new([0.0; 3], 0.0).unwrap());
    let mut out = [Flat::default(); 2];
    assert!(message(h.evaluate_into(&[0.0, f64::NAN], &mut out)).starts_with("t: "));
    // free fall: no thrust direction
    let fall = Flat {
        acc: [0.0, 0.0, 9.81],
        ..Flat::default()
    };
    assert!(message(flat_to_state(&fall, &f450(), &Effects::NONE)).starts_with("acc: "));
}

#[test]
fn hover_needs_the_weight_and_no_torque() {
    for name in crate::params::PRESETS {
        let p = QuadParams::preset(name).unwrap();
        let h = Reference::Hover(Hover::new([1.0, -2.0, -3.0], 0.7).unwrap());
        let (x, w) = h
            .feedforward(12.0, &p, &Effects::preset(name).unwrap())
            .unwrap();
        assert!((w[0] - p.mass * p.g).abs() <= 1e-15 * p.mass * p.g);
        assert!(w[1..].iter().all(|&t| t == 0.0), "{w:?}");
        assert_eq!(&x[..6], &[1.0, -2.0, -3.0, 0.0, 0.0, 0.0]);
        assert!(x[6].abs() < 1e-16 && x[7].abs() < 1e-16 && x[8] == 0.7);
        assert_eq!(&x[9..], &[0.0; 3]);
    }
}

/// Fly `r` open loop with its feed-forward (wrench at the three RK4 stage times), RK4 at `dt`,
/// on the plant `plant`; returns the largest position error and the largest tilt (rad).
fn fly_open_loop<P: Plant<1>>(r: &Reference, p: &QuadParams, plant: P, dt: f64) -> (f64, f64) {
    let pl = VehicleLanes::<1>::splat(&Vehicle::new(p).unwrap());
    let lanes = |v: &[f64]| -> [Lanes<1>; 4] { std::array::from_fn(|j| Lanes([v[j]])) };
    let (x0, _) = r.feedforward(0.0, p, &p.effects).unwrap();
    let mut x: State<1> = std::array::from_fn(|j| Lanes([x0[j]]));
    let steps = (r.t_end() / dt).round() as usize;
    let (mut err, mut tilt): (f64, f64) = (0.0, 0.0);
    let calm = [Lanes([0.0]); 3];
    for k in 0..steps {
        let t = k as f64 * dt;
        let w: [[Lanes<1>; 4]; 3] =
            [t, t + 0.5 * dt, t + dt].map(|s| lanes(&r.feedforward(s, p, &p.effects).unwrap().1));
        let (xn, st) = rk4_staged(&plant, &pl, &x, [&w[0], &w[1], &w[2]], None, &calm, dt);
        assert_eq!(st[0], StepStatus::Ok);
        x = xn;
        let want = r.evaluate(t + dt).pos;
        let e = (0..3)
            .map(|j| (x[j].0[0] - want[j]).powi(2))
            .sum::<f64>()
            .sqrt();
        err = err.max(e);
        tilt = tilt.max((x[6].0[0].cos() * x[7].0[0].cos()).acos());
    }
    (err, tilt)
}

#[test]
fn the_feedforward_alone_flies_the_figure_eight() {
    // The check: nominal vehicle, feed-forward only, RK4 at 1 ms, within 1e-4 m of a 5 s
    // figure-eight that peaks at 0.5 rad of tilt.
    let (err, tilt) = fly_open_loop(&eight(), &f450(), RigidBody, 1e-3);
    eprintln!(
        "figure-eight, feed-forward alone: max position error {err:e} m, peak tilt {tilt} rad"
    );
    assert!(err < 1e-4, "position error {err:e} m");
    assert!(tilt > 0.5, "peak tilt {tilt}");
    assert!(err < 1e-8, "measured about 4e-11 m, got {err:e}");
}

#[test]
fn the_feedforward_with_drag_and_damping_flies_the_plant_with_effects() {
    let mut p = f450();
    p.effects = Effects {
        drag: [0.25, 0.15, 0.1],
        angular_drag: [1e-3, 2e-3, 3e-3],
        ..Effects::NONE
    };
    let (err, _) = fly_open_loop(&eight(), &p, RigidAero, 1e-3);
    assert!(err < 1e-8, "position error {err:e} m");
    let m = Reference::MinimumSnap(MinimumSnap::new(&WAYPOINTS, None, 1.5, 1.0).unwrap());
    let (err, _) = fly_open_loop(&m, &p, RigidAero, 1e-3);
    assert!(err < 1e-8, "position error {err:e} m");
}

#[test]
fn references_are_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<Reference>();
}
