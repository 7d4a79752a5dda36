"""The extended Kalman filter (docs/estimation.md): Rust against the NumPy reference in the closed
loop and in a small Monte Carlo, agreement with the linear KF at small angles, the NEES at a
0.5 rad attitude spread, bit-identity over threads and chunks, and bad inputs."""

import numpy as np
import pytest
import quadrs as qr
from conftest import F450, rel_close
from quadrs import _core
from test_estimation import DT, design, ref

SPREAD = [0.2] * 3 + [0.05] * 3 + [0.05] * 3 + [0.05] * 3


def ekf_design(sensors=None, fs=0.05, ts=5e-4, every=1, P0=None):
    K, kf, Qd = design(fs=fs, ts=ts, every=every, sensors=sensors)
    ekf = qr.ExtendedKalmanFilter(F450, kf.sensors, Qd, P0=P0)
    return K, kf, ekf


def _fly_both(sensors, control_every=1, steps=100, runs=7, scale=0.2):
    K, _, ekf = ekf_design(sensors=qr.Sensors(gyro=True), every=control_every)
    ekf = ekf.with_sensors(sensors)
    rng = np.random.default_rng(3)
    x0 = rng.normal(size=(runs, 12)) * scale
    cl = qr.closed_loop(F450, K, plant="nonlinear", x0=x0, dt=DT, steps=steps, control_every=control_every,
                        estimator=ekf)
    m = len(sensors.rows)
    q = ref.normals_needed(m, steps, sensors.every)
    z = np.stack([_core.sensor_normals(sensors.seed, i, q) for i in range(runs)])
    sens = dict(rows=sensors.rows, noise=sensors.noise, bias=sensors.bias, bias_std=sensors.bias_std,
                every=sensors.every, delay=sensors.delay)
    r = ref.ekf_closed_loop(F450.to_dict(), K, x0, np.zeros(12), DT, steps, sens,
                            dict(Qd=ekf.Qd, P0=ekf.P0, R=ekf.R), z, control_every=control_every)
    return cl, r


def test_reference_jacobian_is_the_rust_jacobian():
    rng = np.random.default_rng(0)
    x = rng.normal(size=12) * 0.4
    F = np.array([1.0, 1.3, 0.9, 1.2])
    A = np.asarray(qr.linearize(F450, x, F).A)
    from quadrs.reference.params import mixer, vehicle_arrays

    W = mixer(F450.to_dict()) @ F
    Ar = ref.rigid_jacobian(vehicle_arrays(F450.to_dict()), x[:, None], W[:, None])[0]
    assert np.max(np.abs(A - Ar)) <= 1e-12 * np.max(np.abs(A))


@pytest.mark.parametrize("every,control_every,delay", [(1, 1, 0), (2, 2, 1), (4, 2, 0)])
def test_rust_matches_the_reference(every, control_every, delay):
    s = qr.Sensors(gyro=True, bias=0.01, bias_std=0.02, every=every, delay=delay, seed=11)
    cl, r = _fly_both(s, control_every=control_every)
    assert np.all(cl.status == "ok")
    rel_close(cl.x, r.x, 1e-10)
    rel_close(cl.xhat, r.xhat, 1e-10)
    rel_close(cl.u, r.u, 1e-10)


def test_monte_carlo_matches_the_reference():
    """A small study: per-step error statistics and NEES against the reference's runs."""
    K, _, ekf = ekf_design()
    runs, steps, seed = 24, 80, 7
    x0 = np.zeros(12)
    s = qr.Sensors(seed=seed)
    mc = qr.MonteCarlo(F450, plant="nonlinear", controller=K, dt=DT, steps=steps, runs=runs, seed=seed,
                       estimator=qr.ExtendedKalmanFilter(F450, s, ekf.Qd, P0=ekf.P0, x0=x0), sensors=s)
    res = mc.run(keep=runs)
    X0 = res.trajectories[:, 0]
    m = len(s.rows)
    z = np.stack([_core.sensor_normals(seed, i, ref.normals_needed(m, steps, 1)) for i in range(runs)])
    sens = dict(rows=s.rows, noise=s.noise, bias=s.bias, bias_std=s.bias_std, every=1, delay=0)
    r = ref.ekf_closed_loop(F450.to_dict(), K, X0, np.zeros(12), DT, steps, sens,
                            dict(Qd=ekf.Qd, P0=ekf.P0, R=ekf.R), z, xhat0=x0)
    rel_close(res.trajectories, r.x, 1e-10)
    rel_close(res.estimation["trajectories"], r.xhat, 1e-10)
    e = r.x - r.xhat
    rel_close(res.estimation["mean"], e.mean(axis=0), 1e-10)
    rel_close(res.estimation["nees"], r.nees.mean(axis=0), 1e-10)


def _stats(est, runs, steps, spread, seed=2):
    K, kf, ekf = ekf_design()
    out = []
    for f in (kf, ekf):
        mc = qr.MonteCarlo(F450, plant="nonlinear", controller=K, dt=DT, steps=steps, runs=runs, seed=seed,
                           initial=qr.InitialState(std=spread),
                           disturbance=qr.Disturbance(force_std=0.05, torque_std=5e-4), estimator=f)
        out.append(mc.run().estimation)
    return out


def test_small_angles_match_the_linear_kalman_filter():
    """At small angles (hover, a tiny spread) the EKF is the linear KF up to the model error and
    its second-order Φ: once its covariance has converged from P0 to the KF's steady P (steps
    200..300, two time constants of the slowest position channel), the per-step std of x − x̂ of
    both agree within 1 % (measured 0.4 %) and their NEES within 0.25 (measured 0.06). The two
    filters see the same runs and the same sensor noise, so sampling error (~1.6 % on a std of 2000
    runs) largely cancels: what is left is the filters' difference."""
    sp = [0.01] * 3 + [0.0] * 3 + [0.002] * 3 + [0.0] * 3
    kf, ekf = _stats(None, 2000, 300, sp)
    late = slice(200, None)
    ratio = ekf["std"][late] / kf["std"][late]
    assert np.max(np.abs(ratio - 1)) < 0.01, np.max(np.abs(ratio - 1))
    assert np.max(np.abs(ekf["nees"][late] - kf["nees"][late])) < 0.25
    assert np.max(np.abs(ekf["mean"][late] - kf["mean"][late]) / kf["std"][late]) < 0.05


def test_nees_at_half_a_radian():
    sp = [0.1] * 3 + [0.0] * 3 + [0.5] * 3 + [0.0] * 3
    K, kf, ekf = ekf_design(P0=np.diag(np.square(np.maximum(sp, 0.01))))
    mc = qr.MonteCarlo(F450, plant="nonlinear", controller=K, dt=DT, steps=300, runs=2000, seed=4,
                       initial=qr.InitialState(std=sp), disturbance=qr.Disturbance(force_std=0.05, torque_std=5e-4),
                       estimator=ekf)
    res = mc.run()
    nees = res.estimation["nees"]
    assert np.all(np.isfinite(nees[res.count > 0]))
    print(f"EKF NEES at 0.5 rad: step 0 {nees[0]:.3g}, step 10 {nees[10]:.3g}, step 50 {nees[50]:.3g}, "
          f"final {nees[-1]:.3g}, max {nees.max():.3g}")


def test_bit_identical_for_threads_and_chunks():
    K, _, ekf = ekf_design(sensors=qr.Sensors(every=2, delay=1, bias_std=0.01))
    mc = qr.MonteCarlo(F450, plant="nonlinear", controller=K, dt=DT, steps=50, runs=1500, seed=9,
                       initial=qr.InitialState(std=SPREAD), disturbance=qr.Disturbance(force_std=0.05),
                       estimator=ekf)
    a = mc.run(threads=1, keep=3)
    b = mc.run(threads=2, chunk_runs=400, keep=3)
    for k in ("mean", "std", "min", "max", "nees", "rms", "trajectories"):
        assert np.array_equal(a.estimation[k], b.estimation[k], equal_nan=True), k
    assert np.array_equal(a.mean, b.mean)
    c = qr.MonteCarlo.from_result(a).run(keep=3)
    assert np.array_equal(c.estimation["nees"], a.estimation["nees"])
    assert "extended Kalman filter" in a.summary()


def test_bad_inputs_name_the_argument():
    _, _, ekf = ekf_design()
    Qd, s = ekf.Qd, ekf.sensors
    bad = np.eye(12)
    bad[0, 1] = 0.5
    indef = np.eye(12)
    indef[3, 3] = -1
    nan = np.eye(12)
    nan[2, 2] = np.nan
    for kw, name in ((dict(Qd=np.eye(11)), "Qd"), (dict(Qd=nan), "Qd"), (dict(Qd=bad), "Qd"),
                     (dict(Qd=-np.eye(12)), "Qd"), (dict(Qd=Qd, P0=np.eye(3)), "P0"),
                     (dict(Qd=Qd, P0=bad), "P0"), (dict(Qd=Qd, P0=indef), "P0"), (dict(Qd=Qd, P0=nan), "P0"),
                     (dict(Qd=Qd, P0=np.zeros((12, 12))), "P0"), (dict(Qd=Qd, R=np.eye(2)), "R"),
                     (dict(Qd=Qd, x0=[np.nan] * 12), "x0"), (dict(Qd=Qd, x0=[0.0] * 3), "x0")):
        with pytest.raises(ValueError, match=f"^{name}"):
            qr.ExtendedKalmanFilter(F450, s, **kw)
    with pytest.raises(ValueError, match="^estimator"):
        qr.closed_loop(F450, np.zeros((4, 12)), plant="linear", x0=np.zeros(12), dt=DT, steps=5, estimator=ekf)
    with pytest.raises(TypeError, match="^p"):
        qr.ExtendedKalmanFilter("f450", s, Qd)
