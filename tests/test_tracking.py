"""Trajectory tracking in the closed loop and Monte Carlo: the flatness feed-forward at the RK4
stage times, Rust against the NumPy reference's tracked loop, the tracking statistics, files,
Dask and the ``quadrs track`` command."""

import numpy as np
import pytest
import quadrs as qr
from quadrs.reference import trajectory as rtraj
from quadrs.reference.tracking import tracked_closed_loop

P = qr.QuadParams.preset("f450")


def figure8(duration=5.0):
    """A 5 s figure-eight whose tilt peaks near 0.5 rad (2 m by 1 m)."""
    return qr.trajectory.Lissajous(amplitude=(2.0, 1.0, 0.0), period=5.0, duration=duration)


def figure8_ref(duration=5.0):
    return rtraj.Lissajous(amplitude=(2.0, 1.0, 0.0), period=5.0, duration=duration)


def test_feedforward_alone_follows_the_figure_eight():
    """The issue's check: the nominal vehicle, flown with the feed-forward alone (K = 0) and RK4
    at dt = 1 ms, stays within 1e-4 m of a 5 s figure-eight that peaks at 0.5 rad of tilt."""
    res = qr.closed_loop(P, np.zeros((4, 12)), reference=figure8(), dt=1e-3, steps=5000)
    tilt = np.abs(res.x_ref[:, 6:8]).max()
    assert 0.5 <= tilt < 0.6
    assert res.position_error.max() < 1e-4
    assert res.status == "ok"


@pytest.mark.parametrize("case", ["nominal", "dispersed", "drag", "every2"])
def test_rust_matches_the_numpy_reference(case):
    K = qr.LQR().gain(P, 2e-3)
    p, p_true, every = P, None, 1
    if case == "dispersed":
        p_true = P.replace(mass=P.mass * 1.08, inertia=tuple(1.1 * np.asarray(P.inertia)))
    if case == "drag":
        p = P.replace(drag=(0.25, 0.25, 0.3))
    if case == "every2":
        every = 2
        K = qr.LQR().gain(P, 4e-3)
    x0 = figure8().feedforward(np.array([0.0]), p).state[0] + np.r_[0.2, -0.1, 0.05, np.zeros(9)]
    T, dt = 1500, 2e-3
    res = qr.closed_loop(p, K, reference=figure8(), x0=x0, dt=dt, steps=T, p_true=p_true, control_every=every)
    xs, fs = tracked_closed_loop(p, K, x0, figure8_ref(), dt, T, p_true=p_true, control_every=every)
    scale = np.abs(xs).max()
    assert np.abs(res.x - xs[0]).max() <= 1e-12 * scale
    assert np.abs(res.F - fs[0]).max() <= 1e-12 * np.abs(fs).max()
    assert res.position_error[-1] < 0.05  # the feedback pulled the offset start onto the path (8 % heavier: 3 cm low)


def test_closed_loop_tracking_errors_name_the_argument():
    K = qr.LQR().gain(P, 2e-3)
    with pytest.raises(ValueError, match=r"^reference: the trajectory ends at t = 5"):
        qr.closed_loop(P, K, reference=figure8(), steps=3000)
    with pytest.raises(ValueError, match=r"^feedforward: "):
        qr.closed_loop(P, K, reference=figure8(), steps=100, feedforward=np.zeros(4))
    with pytest.raises(ValueError, match=r"^tolerance: "):
        qr.MonteCarlo(P, reference=figure8(), steps=100, runs=8, tolerance=0.0)
    with pytest.raises(ValueError, match=r"^reference: the trajectory ends"):
        qr.MonteCarlo(P, reference=figure8(1.0), steps=1000, runs=8)


def _study(runs=64, keep=0, **kw):
    base = dict(reference=figure8(), dt=2e-3, steps=600, runs=runs, seed=5,
                dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
                initial=qr.InitialState(std=[0.05] * 3 + [0.0] * 9))
    base.update(kw)
    return qr.MonteCarlo(P, **base)


def test_monte_carlo_runs_are_the_closed_loop_runs_and_metrics_are_theirs():
    mc = _study(runs=24)
    res = mc.run(keep=24, threads=1)
    s = res.samples
    fleet = dict(mass=s["mass"], inertia=s["inertia"], arm=s["arm"], yaw_coeff=s["yaw_coeff"])
    cl = qr.closed_loop(P, mc.K, reference=figure8(), x0=s["x0"], dt=2e-3, steps=600, p_true=fleet)
    np.testing.assert_array_equal(res.trajectories[:, :, :12], cl.x)
    # the initial mean is an offset from the reference's start (which moves at 2.5 m/s)
    start = figure8().feedforward(np.array([0.0]), P).state[0]
    assert np.abs(start[3:5]).min() > 2.0
    np.testing.assert_array_equal(s["x0"][:, 3:], np.broadcast_to(start[3:], (24, 9)))
    e = cl.position_error  # (N, T+1)
    trk = res.tracking
    np.testing.assert_allclose(trk["rms"], np.sqrt(np.mean(e**2, axis=1)), rtol=1e-12)
    np.testing.assert_allclose(trk["max"], e.max(axis=1), rtol=1e-15)
    np.testing.assert_array_equal(trk["time_within"], (e[:, 1:] <= 0.1).sum(axis=1) * 2e-3)
    np.testing.assert_allclose(trk["error_mean"], (cl.x[:, :, :3] - cl.x_ref[:, :3]).mean(axis=0), atol=1e-14)
    for q in (50, 95, 99):
        assert res.metrics[f"tracking_rms_p{q}"] == pytest.approx(np.percentile(trk["rms"], q), rel=1e-12)
    text = res.summary()
    assert "tracking (tolerance 0.1 m" in text and "p95" in text


def test_tracked_study_is_the_same_for_any_threads_and_chunks_and_survives_files(tmp_path):
    mc = _study(runs=2100, steps=300)
    a = mc.run(keep=3, threads=1)
    b = mc.run(keep=3, threads=2, chunk_runs=1000)  # three chunks
    for k in a.tracking:
        np.testing.assert_array_equal(a.tracking[k], b.tracking[k])
    np.testing.assert_array_equal(a.mean, b.mean)
    path = a.save(str(tmp_path / "trk.npz"))
    c = qr.MonteCarloResult.load(path)
    for k in a.tracking:
        np.testing.assert_array_equal(a.tracking[k], c.tracking[k])
    again = qr.MonteCarlo.from_result(c).run(keep=3)
    np.testing.assert_array_equal(again.tracking["rms"], a.tracking["rms"])
    assert "tracking" in c.summary()
    pytest.importorskip("matplotlib")
    a.plot(str(tmp_path / "trk.png"))
    assert (tmp_path / "trk.png").stat().st_size > 10_000


def test_tracking_without_per_run_arrays_keeps_the_envelope():
    res = _study(runs=40).run(keep=0, keep_final=False)
    assert "rms" not in res.tracking and res.tracking["error_std"].shape == (601, 3)
    assert "keep_final=True" in res.summary()


def test_setpoint_studies_have_no_tracking():
    res = qr.MonteCarlo(P, steps=50, runs=16).run(keep=0)
    assert res.tracking is None and res.config["trajectory"] is None


@pytest.mark.slow
def test_tracked_study_on_dask_is_the_local_one():
    from quadrs.distributed import make_client

    mc = _study(runs=200, steps=200)
    local = mc.run(keep=2)
    with make_client(workers=1) as (client, _):
        remote = mc.run(client=client, keep=2, chunk_runs=100)
    for k in local.tracking:
        np.testing.assert_array_equal(local.tracking[k], remote.tracking[k])



def test_tracking_in_the_xarray_dataset():
    pytest.importorskip("xarray")
    res = _study(runs=16).run(keep=2)
    ds = res.to_xarray()
    np.testing.assert_array_equal(ds.tracking_rms.values, res.tracking["rms"])
    np.testing.assert_array_equal(ds.tracking_error_std.sel(axis="z").values, res.tracking["error_std"][:, 2])
    assert ds.reference_position.attrs["units"] == "m" and ds.tracking_time_within.attrs["units"] == "s"


def test_final_metrics_are_against_the_paths_end():
    """Zero spread: every run is on the path, its final error at t_T is ~0 (not |v_ref| dt)."""
    res = qr.MonteCarlo(P, reference=figure8(), dt=2e-3, steps=2500, runs=8).run(keep=0)
    assert res.metrics["final_position_error_max"] < 1e-9
    assert res.metrics["final_position_rms"] < 1e-9
    assert np.nanmax(res.tracking["max"]) < 1e-9


def test_tracking_through_the_kalman_filter_keeps_the_staged_feedforward():
    """With an estimator (near-noiseless sensors) the feed-forward is still staged: K = 0 flies
    the nominal vehicle on the path whatever the control period."""
    dt = 1e-3
    for every in (1, 5):
        Phi, Gamma, Qd = qr.period_model(P, dt, every, 1e-3, 1e-5)
        kf = qr.kalman((Phi, Gamma), Qd + 1e-8 * np.eye(12), G=np.eye(12), sensors=qr.Sensors(noise=1e-9, every=every))
        res = qr.closed_loop(P, np.zeros((4, 12)), reference=figure8(), dt=dt, steps=5000, control_every=every,
                             estimator=kf)
        assert res.position_error.max() < 1e-4, every
        assert not np.all(res.u[1:5] == res.u[0])  # the command varies within a control period


def test_tracking_with_lagged_rotors_and_drag():
    """Lagged rotors follow the step-start command: the LQR keeps the vehicle near the path."""
    p = qr.QuadParams.preset("f450", effects=True, motor_tau=0.02)
    K = qr.LQR().gain(P, 2e-3)
    res = qr.closed_loop(p, K, reference=figure8(), dt=2e-3, steps=2500)
    assert res.x.shape == (2501, 16) and res.status == "ok"
    assert res.position_error.max() < 0.05
    with pytest.raises(ValueError, match=r"^K: a \(4, 16\) gain"):
        qr.closed_loop(p, np.zeros((4, 16)), reference=figure8(), dt=2e-3, steps=10)


def test_runs_that_never_flew_have_nan_metrics():
    res = _study(runs=5, initial=qr.InitialState(mean=[0.0] * 6 + [1.5] + [0.0] * 5)).run(keep=0)
    assert np.all(np.isnan(res.tracking["max"])) and np.all(np.isnan(res.tracking["rms"]))
    assert np.isnan(res.metrics["tracking_max_p99"])
    assert "n/a" in res.summary()


def test_position_error_is_none_for_final_states():
    K = qr.LQR().gain(P, 2e-3)
    x0 = np.tile(figure8().feedforward(np.array([0.0]), P).state[0], (5, 1))
    res = qr.closed_loop(P, K, reference=figure8(), x0=x0, steps=4, full=False)
    assert res.position_error is None and res.x_ref.flags.writeable


def test_tables_check_their_arguments():
    from quadrs.tracking import tables

    with pytest.raises(TypeError, match=r"^reference: must be a trajectory"):
        tables("figure8", P, 1e-3, 10)
    with pytest.raises(ValueError, match=r"^dt: "):
        tables(figure8(), P, -1e-3, 10)
    with pytest.raises((TypeError, ValueError), match=r"^steps: "):
        tables(figure8(), P, 1e-3, 2.5)
    with pytest.raises(ValueError, match=r"^tolerance: applies"):
        qr.MonteCarlo(P, steps=10, runs=8, tolerance=0.2)
    with pytest.raises(ValueError, match=r"^feedforward: must be \(21, 4\)"):
        qr._core.Study(params=P, gain=np.zeros((4, 12)), plant="nonlinear", reference=np.zeros((1, 12)), dt=1e-3,
                       steps=10, runs=8, seed=0, dispersion=[0.0] * 5, kind="uniform", initial_mean=[0.0] * 12,
                       initial_std=[0.0] * 12, force_std=0.0, torque_std=0.0, max_tilt=1.4, max_position=1e3,
                       control_every=1, feedforward=np.zeros((4, 21)))
