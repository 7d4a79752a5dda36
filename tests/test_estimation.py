"""Sensors and the steady-state Kalman filter in the loop (docs/estimation.md): design against
python-control, the separation principle on the flown loop, LQG without noise = LQR, Rust
against the NumPy reference with the same sensor normals, Monte Carlo consistency (covariance
and NEES), bit-identity over threads and chunks, and bad inputs."""

import importlib.util
import pathlib
import sys

import numpy as np
import pytest
import quadrs as qr
from conftest import F450, names_first, rel_close
from quadrs import _core

_REF_DIR = pathlib.Path(__file__).parents[1] / "python" / "quadrs" / "reference"
_spec = importlib.util.spec_from_file_location(
    "quadrs_reference_estimation", _REF_DIR / "__init__.py", submodule_search_locations=[str(_REF_DIR)]
)
ref = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = ref
_spec.loader.exec_module(ref)

DT = 0.01


def design(p=F450, dt=DT, every=1, fs=0.05, ts=5e-4, sensors=None, form="current"):
    """The filter of the linear plant's exact period model with the study's disturbance."""
    Phi, Gamma, Qd = qr.period_model(p, dt, every, fs, ts)
    sensors = qr.Sensors() if sensors is None else sensors
    kf = qr.kalman((Phi, Gamma), Qd, G=np.eye(12), sensors=sensors, form=form)
    Q, R = qr.default_weights(p)
    K = qr.dlqr(Phi, Gamma, Q, R)[0]
    return K, kf, Qd


# -- design ---------------------------------------------------------------------------------------


def _random_system(rng, n, k, m):
    while True:
        A = rng.normal(size=(n, n)) / np.sqrt(n)
        # G and QN on a coarse grid, so that G QN Gᵀ is exactly symmetric (python-control checks it)
        G, C = np.round(rng.normal(size=(n, k)) * 8) / 8, rng.normal(size=(m, n))
        ob = np.vstack([C @ np.linalg.matrix_power(A, i) for i in range(n)])
        if np.linalg.matrix_rank(ob) == n:
            return A, G, C


@pytest.mark.parametrize("seed", range(5))
def test_dlqe_and_lqe_match_python_control_on_random_systems(seed):
    ct = pytest.importorskip("control")
    rng = np.random.default_rng(seed)
    A, G, C = _random_system(rng, 5, 2, 2)
    QN, RN = np.diag(np.round(rng.uniform(0.5, 2, 2) * 4) / 4), np.diag(rng.uniform(0.5, 2, 2))
    for ours, theirs, a in ((qr.dlqe, ct.dlqe, A), (qr.lqe, ct.lqe, A - 2 * np.eye(5))):
        L, P, _ = ours(a, G, C, QN, RN)
        Lc, Pc, _ = theirs(a, G, C, QN, RN)
        assert np.max(np.abs(L - Lc)) <= 1e-8 * np.max(np.abs(Lc))
        assert np.max(np.abs(P - Pc)) <= 1e-8 * np.max(np.abs(Pc))


def test_kalman_matches_python_control_on_the_paper_model():
    ct = pytest.importorskip("control")
    d = qr.model_6dof(F450).discretize(DT)
    s = qr.Sensors(gyro=True)
    QN = np.eye(4) * 1e-4
    kf = qr.kalman(d, QN, sensors=s, form="predictor")
    Lc, Pc, _ = ct.dlqe(d.A, d.B, s.C, QN, s.R)
    assert np.max(np.abs(kf.L - Lc)) <= 1e-8 * np.max(np.abs(Lc))
    assert np.max(np.abs(kf.P - Pc)) <= 1e-8 * np.max(np.abs(Pc))
    cur = qr.kalman(d, QN, sensors=s)  # current form: M = P Cᵀ (C P Cᵀ + R)⁻¹, (I − M C) P
    M = Pc @ s.C.T @ np.linalg.inv(s.C @ Pc @ s.C.T + s.R)
    assert np.allclose(cur.L, M, rtol=1e-8, atol=1e-12)
    assert np.allclose(cur.P, (np.eye(12) - M @ s.C) @ Pc, rtol=1e-7, atol=1e-14)
    K, kf2 = qr.lqg(d, *qr.default_weights(F450), QN, sensors=s)
    assert np.array_equal(K, qr.dlqr(d, *qr.default_weights(F450))[0]) and np.array_equal(kf2.L, cur.L)


# -- the flown loop -------------------------------------------------------------------------------


def test_separation_principle_on_the_flown_loop():
    """The one-step map of (x, x̂⁻) flown by the engine (linear plant, predictor form, no noise)
    has the eigenvalues eig(Φ − Γ K) ∪ eig(Φ − L C)."""
    K, kf, _ = design(form="predictor")
    s = qr.Sensors(noise=0.0)
    kf = kf.with_sensors(s)
    eps = 1e-2
    M = np.empty((24, 24))
    for i in range(24):
        z = np.zeros(24)
        z[i] = eps
        f = qr.KalmanFilter(**{**kf.__dict__, "x0": tuple(z[12:])})
        cl = qr.closed_loop(F450, K, plant="linear", x0=z[:12], dt=DT, steps=1, estimator=f)
        M[:12, i] = cl.x[1] / eps
        M[12:, i] = cl.xhat[1] / eps
    got = np.sort_complex(np.linalg.eigvals(M))
    want = np.sort_complex(np.concatenate([np.linalg.eigvals(kf.Phi - kf.Gamma @ K),
                                           np.linalg.eigvals(kf.Phi - kf.L @ s.C)]))
    # match each eigenvalue to its nearest (sorting complex pairs is fragile)
    for w in want:
        assert np.min(np.abs(got - w)) < 1e-9, (w, got)


@pytest.mark.parametrize("plant", ["linear", "nonlinear"])
def test_lqg_without_noise_flies_the_lqr(plant):
    K, kf, _ = design()
    x0 = np.array([0.3, -0.2, 0.1, 0, 0, 0, 0.05, -0.04, 0.1, 0, 0, 0])
    s = qr.Sensors(noise=0.0)
    a = qr.closed_loop(F450, K, plant=plant, x0=x0, dt=DT, steps=300)
    b = qr.closed_loop(F450, K, plant=plant, x0=x0, dt=DT, steps=300, estimator=kf, sensors=s)
    assert a.xhat is None and b.xhat.shape == (301, 12)
    if plant == "linear":  # the filter's model is the plant's exact map: x̂ = x to rounding
        assert np.max(np.abs(b.x - a.x)) < 1e-12 and np.max(np.abs(b.xhat - b.x)) < 1e-12
    else:  # the filter's model is the linearization: x̂ drifts from x while the vehicle turns,
        # and both loops settle at the setpoint
        assert np.max(np.abs(b.x[-1])) < 1e-2 and np.max(np.abs(b.xhat[-1] - b.x[-1])) < 1e-3


def _fly_both(plant, form, sensors, control_every=1, steps=120, runs=9, p_true=None):
    K, kf, _ = design(every=control_every, form=form, sensors=qr.Sensors(gyro=True))
    kf = kf.with_sensors(sensors)
    rng = np.random.default_rng(5)
    x0 = rng.normal(scale=[0.3] * 3 + [0.1] * 3 + [0.1] * 3 + [0.1] * 3, size=(runs, 12))
    cl = qr.closed_loop(F450, K, plant=plant, x0=x0, dt=DT, steps=steps, control_every=control_every,
                        estimator=kf, p_true=p_true)
    m = len(sensors.rows)
    q = ref.normals_needed(m, steps, sensors.every)
    z = np.stack([_core.sensor_normals(sensors.seed, i, q) for i in range(runs)])
    filt = dict(form=form, Phi=kf.Phi, Gamma=kf.Gamma, L=kf.L)
    sens = dict(rows=sensors.rows, noise=sensors.noise, bias=sensors.bias, bias_std=sensors.bias_std,
                every=sensors.every, delay=sensors.delay)
    pt = None if p_true is None else [q_.to_dict() for q_ in p_true]
    r = ref.lqg_closed_loop(F450.to_dict(), K, x0, np.zeros(12), DT, steps, plant, sens, filt, z,
                            control_every=control_every, p_true=pt)
    return cl, r


@pytest.mark.parametrize("plant", ["linear", "nonlinear"])
@pytest.mark.parametrize("form", ["current", "predictor"])
def test_rust_matches_the_reference(plant, form):
    s = qr.Sensors(gyro=True, bias=0.01, bias_std=0.02, every=2, delay=1, seed=17)
    cl, r = _fly_both(plant, form, s, control_every=2)
    rel_close(cl.x, r.x, 1e-12)
    rel_close(cl.xhat, r.xhat, 1e-12)
    rel_close(cl.u, r.u, 1e-12)
    assert np.all(cl.status == "ok")


def test_rust_matches_the_reference_with_dispersed_vehicles():
    s = qr.Sensors(gyro=True, bias_std=0.01, seed=4)
    fleet = [qr.QuadParams.preset("f450").replace(mass=0.468 * (1 + 0.05 * i)) for i in range(-2, 3)]
    cl, r = _fly_both("nonlinear", "current", s, runs=5, p_true=fleet)
    rel_close(cl.x, r.x, 1e-12)
    rel_close(cl.xhat, r.xhat, 1e-12)


def test_sensor_normals_are_the_drawn_noise():
    """With a zero gain the estimate is x̂ = x̂⁻ and the measurement is C x + b + v: the bias is
    the run's first normals times bias_std."""
    K, kf, _ = design()
    s = qr.Sensors(noise=0.0, bias_std=0.5, seed=8)
    z = _core.sensor_normals(8, 3, 6)
    assert z.shape == (6,) and np.array_equal(z, _core.sensor_normals(8, 3, 6))
    assert not np.array_equal(z, _core.sensor_normals(8, 4, 6))
    f = qr.KalmanFilter(**{**kf.__dict__, "L": np.eye(12)[:, list(s.rows)], "form": "current"}).with_sensors(s)
    cl = qr.closed_loop(F450, K, plant="linear", x0=np.zeros((4, 12)), dt=DT, steps=0, estimator=f)
    assert np.array_equal(cl.xhat[3, 0, list(s.rows)], 0.5 * z)


def test_angles_wrap_on_the_nonlinear_plant():
    """Hovering at ψ = π − 0.005, the measured yaw wraps to −π + … for some samples; the filter's
    wrapped innovation keeps x̂ψ next to ψ (an unwrapped one would pull it by 2π)."""
    K, kf, _ = design(sensors=qr.Sensors(noise=[0.02] * 5 + [0.05]))
    x0 = np.zeros(12)
    x0[8] = np.pi - 0.005
    cl = qr.closed_loop(F450, K, plant="nonlinear", x0=x0, reference=(0, 0, 0, np.pi - 0.005), dt=DT,
                        steps=200, estimator=kf)
    assert np.max(np.abs(cl.xhat[:, 8] - cl.x[:, 8])) < 0.2
    assert cl.status == "ok"


# -- Monte Carlo ----------------------------------------------------------------------------------


def _consistency(runs, steps):
    fs, ts = 0.05, 5e-4
    K, kf, _ = design(fs=fs, ts=ts)
    mc = qr.MonteCarlo(F450, plant="linear", controller=K, dt=DT, steps=steps, runs=runs, seed=2,
                       disturbance=qr.Disturbance(force_std=fs, torque_std=ts), estimator=kf)
    res = mc.run(keep=2)
    est = res.estimation
    cov = est["std"][-1] ** 2 + est["mean"][-1] ** 2
    return kf, res, est, cov


def _check_consistency(kf, res, est, cov, runs, tol):
    from scipy.stats import chi2

    diag = np.diag(kf.P)
    assert np.max(np.abs(cov / diag - 1)) < tol, cov / diag
    lo, hi = chi2.ppf([0.005, 0.995], 12 * runs) / runs
    assert lo <= est["nees"][-1] <= hi, (est["nees"][-1], lo, hi)
    assert res.count[-1] == runs and est["rms"].shape == (runs, 12) and est["trajectories"].shape[0] == 2


def test_kalman_filter_is_consistent_in_monte_carlo_fast():
    runs = 20_000
    _check_consistency(*_consistency(runs, 300), runs, 0.03)


@pytest.mark.slow
def test_kalman_filter_is_consistent_in_monte_carlo_1e5():
    runs = 100_000
    _check_consistency(*_consistency(runs, 300), runs, 0.03)


def test_monte_carlo_estimation_is_bit_identical_for_threads_and_chunks(tmp_path):
    K, kf, _ = design()
    s = qr.Sensors(bias_std=0.01, every=2, delay=1)
    mc = qr.MonteCarlo(F450, plant="nonlinear", controller=K, dt=DT, steps=60, runs=2500, seed=9,
                       initial=qr.InitialState(std=[0.2] * 3 + [0] * 3 + [0.05] * 3 + [0] * 3),
                       disturbance=qr.Disturbance(force_std=0.05), estimator=kf, sensors=s)
    a = mc.run(threads=1, keep=3)
    b = mc.run(threads=2, chunk_runs=1000, keep=3)
    for k in ("mean", "std", "min", "max", "nees", "rms", "trajectories"):
        assert np.array_equal(a.estimation[k], b.estimation[k], equal_nan=True), k
    assert np.array_equal(a.mean, b.mean)
    # a run of the study is the closed loop of the same run (same sensor stream)
    c = qr.MonteCarlo.from_result(a).run(keep=3)
    assert np.array_equal(c.estimation["nees"], a.estimation["nees"])
    assert "estimation" in a.summary() and "NEES" in a.summary()
    path = a.save(str(tmp_path / "e.npz"))
    back = qr.MonteCarloResult.load(path)
    assert np.array_equal(back.estimation["nees"], a.estimation["nees"], equal_nan=True)
    a.plot(str(tmp_path / "e.png"))
    with pytest.raises(ValueError, match="^client"):
        mc.run(client=object())


def test_monte_carlo_matches_the_closed_loop_run_by_run():
    """Run i of a study flies what closed_loop flies with the study's seed as the sensor seed."""
    K, kf, _ = design()
    s = qr.Sensors(bias_std=0.01, seed=5)
    x0 = np.zeros(12)
    mc = qr.MonteCarlo(F450, plant="linear", controller=K, dt=DT, steps=40, runs=3, seed=5, estimator=kf, sensors=s)
    res = mc.run(keep=3)
    cl = qr.closed_loop(F450, K, plant="linear", x0=np.tile(x0, (3, 1)), dt=DT, steps=40,
                        estimator=qr.KalmanFilter(**{**kf.__dict__, "x0": tuple(x0)}), sensors=s)
    assert np.array_equal(res.trajectories, cl.x)
    assert np.array_equal(res.estimation["trajectories"], cl.xhat)


# -- bad inputs -----------------------------------------------------------------------------------


def test_bad_inputs_name_the_argument():
    d = qr.model_6dof(F450).discretize(DT)
    K, kf, _ = design()
    cases = [
        (lambda: qr.kalman(d, np.eye(3)), "QN"),
        (lambda: qr.kalman(d, np.eye(4), RN=np.eye(3)), "RN"),
        (lambda: qr.kalman(d, np.eye(4), G=np.eye(12)), "QN"),
        (lambda: qr.kalman(d, np.eye(4), G=np.ones((5, 4))), "G"),
        (lambda: qr.kalman(qr.model_6dof(F450), np.eye(4)), "sysd"),
        (lambda: qr.kalman(d, np.eye(4), form="smoother"), "form"),
        (lambda: qr.dlqe(d.A, d.B, np.eye(12)[6:9], np.eye(4), np.eye(3)), "C"),  # position not detectable
        (lambda: qr.Sensors(noise=-1.0), "sensors.noise"),
        (lambda: qr.Sensors(noise=[0.1, 0.2]), "sensors.noise"),
        (lambda: qr.Sensors(bias_std=-0.1), "sensors.bias_std"),
        (lambda: qr.Sensors(every=0), "sensors.every"),
        (lambda: qr.Sensors(seed=-1), "sensors.seed"),
        (lambda: qr.closed_loop(F450, K, steps=10, estimator=kf.with_sensors(qr.Sensors(delay=10))), "sensors.delay"),
        (lambda: qr.closed_loop(F450, K, steps=10, control_every=2,
                                estimator=kf.with_sensors(qr.Sensors(every=3))), "sensors.every"),
        (lambda: qr.closed_loop(F450, K, steps=10, sensors=qr.Sensors()), "sensors"),
        (lambda: qr.closed_loop(F450, K, steps=10, estimator="kf"), "estimator"),
        (lambda: kf.with_sensors(qr.Sensors(gyro=True)), "sensors"),
        (lambda: qr.MonteCarlo(F450, controller=K, steps=5, runs=10,
                               estimator=kf.with_sensors(qr.Sensors(delay=5))), "sensors.delay"),
        (lambda: qr.KalmanFilter(**{**kf.__dict__, "L": np.eye(12)}), "L"),
        (lambda: qr.KalmanFilter(**{**kf.__dict__, "P": -np.eye(12)}).core(F450), "estimator.P"),
    ]
    for fn, arg in cases:
        with pytest.raises((ValueError, TypeError)) as e:
            fn()
        assert names_first(str(e.value), arg), (arg, str(e.value))


def test_sensors_describe_their_outputs():
    s = qr.Sensors(gyro=True, velocity=True)
    assert s.outputs == ("x", "y", "z", "phi", "theta", "psi", "p", "q", "r", "vx", "vy", "vz")
    assert s.C.shape == (12, 12) and np.allclose(np.diag(s.R), np.square(s.noise))
    assert qr.Sensors.from_dict(s.to_dict()) == s
