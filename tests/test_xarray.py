"""Labelled results: ``to_xarray()`` of every result kind and ``MonteCarloResult.summary_frame()``
(the optional extra ``quadrs[xarray]``): values bit for bit, labels, units, dimensions, the
netCDF round trip, and the error without the extra."""

import dataclasses
import json
import sys

import numpy as np
import pytest
import quadrs as qr
from quadrs.nonlinear import STATES_NONLINEAR
from quadrs.statespace import STATES_3DOF, STATES_6DOF

xr = pytest.importorskip("xarray")
pd = pytest.importorskip("pandas")

RIGID_UNITS = ["m"] * 3 + ["m/s"] * 3 + ["rad"] * 3 + ["rad/s"] * 3
P = qr.QuadParams.preset("f450")
LAGGED = dataclasses.replace(P, motor_tau=0.03)


def same_bits(a, b):
    """Equal to the bit: dtype, shape and bytes (NaN included)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, (a.dtype, a.shape, b.dtype, b.shape)
    assert a.tobytes() == b.tobytes()


def check_time(ds, t, steps=True):
    same_bits(ds["time"].values, t)
    assert ds["time"].attrs["units"] == "s"
    if steps:
        same_bits(ds["step"].values, t[:-1])
        assert ds["step"].attrs["units"] == "s"
    else:
        assert "step" not in ds.dims


def check_states(ds, names, units):
    assert list(ds["state"].values) == list(names)
    assert list(ds["state_unit"].values) == list(units)
    for var in ("x", "xhat", "final", "x_mean"):
        if var in ds:
            assert ds[var].attrs["units"].split(", ") == list(units)


@pytest.fixture(scope="module")
def gain():
    K, _, _ = qr.dlqr(qr.model_6dof(P).discretize(0.01), *qr.default_weights(P))
    return K


@pytest.fixture(scope="module")
def kf_design():
    dt = 0.01
    Phi, Gamma, Qd = qr.period_model(P, dt, 1, force_std=0.05, torque_std=5e-4)
    return qr.lqg((Phi, Gamma), *qr.default_weights(P), Qd, G=np.eye(12))


# -- linear trajectories ----------------------------------------------------------------------------


def test_linear_single_run():
    d = qr.model_6dof(P).discretize(0.01)
    u = np.random.default_rng(1).normal(scale=1e-3, size=(40, 4))
    tr = d.simulate(u, x0=np.linspace(-0.1, 0.1, 12))
    ds = tr.to_xarray()
    assert isinstance(ds, xr.Dataset)
    assert ds["x"].dims == ("time", "state") and ds["u"].dims == ("step", "input")
    assert ds["y"].dims == ("step", "output")
    same_bits(ds["x"].values, tr.x)
    same_bits(ds["u"].values, tr.u)
    same_bits(ds["y"].values, tr.y)
    check_time(ds, tr.t)
    check_states(ds, STATES_6DOF, RIGID_UNITS)
    assert list(ds["input"].values) == ["U1", "U2", "U3", "U4"]
    assert list(ds["input_unit"].values) == ["N", "N m", "N m", "N m"]
    assert list(ds["output"].values) == ["x", "y", "z", "phi", "theta", "psi"]
    assert ds["y"].attrs["units"] == "m, m, m, rad, rad, rad"
    assert float(ds["x"].sel(state="theta", time=tr.t[7])) == tr.x[7, 7]
    assert "run" not in ds.dims


def test_linear_batch_rk4_and_3dof():
    s3 = qr.model_3dof(P)
    X0 = np.random.default_rng(2).normal(scale=0.1, size=(5, 6))
    u = np.full((30, 4), 1e-3)
    tr = s3.simulate(u, X0, dt=0.005, method="rk4")
    ds = tr.to_xarray()
    assert ds["x"].dims == ("run", "time", "state") and ds.sizes == {"run": 5, "time": 31, "step": 30, "state": 6,
                                                                      "input": 4, "output": 3}
    same_bits(ds["x"].values, tr.x)
    same_bits(ds["u"].values, tr.u)  # broadcast over the runs, as the trajectory shows it
    same_bits(ds["y"].values, tr.y)
    same_bits(ds["run"].values, np.arange(5))
    check_time(ds, tr.t)
    check_states(ds, STATES_3DOF, RIGID_UNITS[6:])
    assert list(ds["input_unit"].values) == ["N"] * 4


def test_linear_unnamed_system_and_bare_trajectory():
    sys_ = qr.StateSpace(-np.eye(2), np.ones((2, 1)), dt=0.1)
    tr = sys_.simulate(np.ones((5, 1)), x0=[1.0, 2.0])
    ds = tr.to_xarray()
    assert list(ds["state"].values) == ["x0", "x1"] and list(ds["state_unit"].values) == ["", ""]
    same_bits(ds["x"].values, tr.x)
    bare = qr.Trajectory(tr.t, tr.x, tr.u, tr.C, tr.D)  # no names: the defaults
    assert list(bare.to_xarray()["input"].values) == ["u0"]


# -- nonlinear trajectories -------------------------------------------------------------------------


def test_nonlinear_single_run():
    nl = qr.NonlinearQuad(P)
    F = np.full((50, 4), P.hover_force) + np.random.default_rng(3).normal(scale=1e-3, size=(50, 4))
    tr = nl.simulate(F, x0=np.r_[0.0, 0.0, -1.0, np.zeros(9)], dt=0.01)
    ds = tr.to_xarray()
    assert ds["x"].dims == ("time", "state") and ds["u"].dims == ("step", "input")
    same_bits(ds["x"].values, tr.x)
    same_bits(ds["u"].values, tr.u)
    check_time(ds, tr.t)
    check_states(ds, STATES_NONLINEAR, RIGID_UNITS)
    assert list(ds["input"].values) == ["F1", "F2", "F3", "F4"]
    assert ds["status"].dims == () and str(ds["status"].values) == tr.status == "ok"
    assert int(ds["status_step"]) == tr.status_step and int(ds["saturated_steps"]) == tr.saturated_steps


def test_nonlinear_batch_wrench_and_constant_input():
    nl = qr.NonlinearQuad(P, inputs="wrench")
    X0 = np.zeros((3, 12))
    X0[:, 6] = [0.0, 0.1, 0.2]
    tr = nl.simulate(nl.hover_input, X0, dt=0.01, steps=20)
    ds = tr.to_xarray()
    assert ds["x"].dims == ("run", "time", "state")
    assert ds["u"].dims == ("input",) and "step" not in ds.dims  # a constant input, as given
    same_bits(ds["x"].values, tr.x)
    same_bits(ds["u"].values, tr.u)
    check_time(ds, tr.t, steps=False)
    assert list(ds["input"].values) == ["T", "tau_x", "tau_y", "tau_z"]
    assert list(ds["input_unit"].values) == ["N", "N m", "N m", "N m"]
    assert ds["status"].dims == ("run",)
    assert list(ds["status"].values) == list(tr.status)
    same_bits(ds["status_step"].values, tr.status_step)
    same_bits(ds["saturated_steps"].values, tr.saturated_steps)


def test_nonlinear_per_run_inputs_and_lagged_motors():
    nl = qr.NonlinearQuad(LAGGED)
    F = np.full((2, 15, 4), LAGGED.hover_force)
    F[1, :, 0] += 0.01
    tr = nl.simulate(F, dt=0.01)
    ds = tr.to_xarray()
    assert ds["u"].dims == ("run", "step", "input")
    assert tr.x.shape[-1] == 16
    check_states(ds, STATES_NONLINEAR + ("F1", "F2", "F3", "F4"), RIGID_UNITS + ["N"] * 4)
    same_bits(ds["x"].values, tr.x)
    same_bits(ds["u"].values, tr.u)


# -- closed loop ------------------------------------------------------------------------------------


def test_closed_loop_single_with_estimator(kf_design):
    K, kf = kf_design
    cl = qr.closed_loop(P, K, plant="nonlinear", x0=np.r_[0.1, 0.0, 0.0, np.zeros(9)], dt=0.01, steps=60,
                        estimator=kf)
    ds = cl.to_xarray()
    for name, a in (("x", cl.x), ("xhat", cl.xhat), ("u", cl.u), ("F", cl.F), ("saturated", cl.saturated)):
        same_bits(ds[name].values, a)
    assert ds["x"].dims == ds["xhat"].dims == ("time", "state")
    assert ds["u"].dims == ("step", "input") and ds["F"].dims == ("step", "rotor")
    check_time(ds, cl.t)
    check_states(ds, STATES_NONLINEAR, RIGID_UNITS)
    assert list(ds["input"].values) == ["U1", "U2", "U3", "U4"] and ds["F"].attrs["units"] == "N"
    assert list(ds["rotor"].values) == ["F1", "F2", "F3", "F4"]
    assert str(ds["status"].values) == cl.status


def test_closed_loop_batch_lagged_motors(gain):
    X0 = np.zeros((4, 12))
    X0[:, 0] = [0.0, 0.1, 0.2, 0.3]
    cl = qr.closed_loop(LAGGED, gain, plant="linear", x0=X0, dt=0.01, steps=40)
    ds = cl.to_xarray()
    assert ds["x"].dims == ("run", "time", "state") and ds["F"].dims == ("run", "step", "rotor")
    assert "xhat" not in ds
    same_bits(ds["x"].values, cl.x)
    same_bits(ds["saturated"].values, cl.saturated)
    check_states(ds, STATES_NONLINEAR + ("F1", "F2", "F3", "F4"), RIGID_UNITS + ["N"] * 4)
    assert list(ds["status"].values) == list(cl.status)
    same_bits(ds["status_step"].values, cl.status_step)


def test_closed_loop_final_only_with_estimator(kf_design):
    K, kf = kf_design
    X0 = np.zeros((3, 12))
    X0[:, 1] = [0.0, 0.05, 0.1]
    cl = qr.closed_loop(P, K, plant="linear", x0=X0, dt=0.01, steps=30, full=False, estimator=kf)
    ds = cl.to_xarray()
    assert ds["x"].dims == ds["xhat"].dims == ("run", "state")
    same_bits(ds["x"].values, cl.x)
    same_bits(ds["xhat"].values, cl.xhat)
    assert "u" not in ds and "F" not in ds and "step" not in ds.dims
    check_time(ds, cl.t, steps=False)


# -- Monte Carlo ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mc_estimated(kf_design):
    K, kf = kf_design
    return qr.MonteCarlo(P, plant="linear", controller=K, dt=0.01, steps=40, runs=300, seed=3, estimator=kf,
                         disturbance=qr.Disturbance(force_std=0.05, torque_std=5e-4),
                         initial=qr.InitialState(std=[0.1] * 3 + [0.0] * 9)).run(keep=3)


def test_monte_carlo_kept_runs_with_estimator(mc_estimated):
    res = mc_estimated
    ds = res.to_xarray()
    assert ds.sizes["run"] == 300 and ds.sizes["kept_run"] == 3 and ds.sizes["time"] == 41
    for name, a in (("x_mean", res.mean), ("x_std", res.std), ("x_min", res.min), ("x_max", res.max),
                    ("count", res.count), ("x", res.trajectories), ("final", res.final),
                    ("status_step", res.status_step), ("saturated_steps", res.saturated_steps),
                    ("max_tilt", res.max_tilt)):
        same_bits(ds[name].values, a)
    assert ds["x"].dims == ("kept_run", "time", "state") and ds["final"].dims == ("run", "state")
    assert ds["x_mean"].dims == ("time", "state") and ds["count"].dims == ("time",)
    assert list(ds["status"].values) == list(res.status)
    for key, v in res.samples.items():
        same_bits(ds[f"sample_{key}"].values, v)
    assert ds["sample_inertia"].dims == ("run", "axis") and ds["sample_mass"].attrs["units"] == "kg"
    est = res.estimation
    for name, key in (("error_mean", "mean"), ("error_std", "std"), ("error_min", "min"), ("error_max", "max"),
                      ("nees", "nees"), ("error_rms", "rms"), ("xhat", "trajectories")):
        same_bits(ds[name].values, est[key])
    check_time(ds, res.t, steps=False)
    check_states(ds, STATES_NONLINEAR, RIGID_UNITS)
    assert json.loads(ds.attrs["config"]) == json.loads(json.dumps(res.config))
    assert ds.attrs["metric_settled_fraction"] == res.metrics["settled_fraction"]
    assert ds.attrs["dt"] == 0.01


def test_monte_carlo_statistics_only():
    res = qr.MonteCarlo(P, dt=0.01, steps=20, runs=50, seed=1).run(keep=0, keep_final=False)
    ds = res.to_xarray()
    assert "run" not in ds.dims and "final" not in ds and "status" not in ds
    assert ds.sizes["kept_run"] == 0 and ds["x"].shape == (0, 21, 12)
    same_bits(ds["x_mean"].values, res.mean)
    same_bits(ds["count"].values, res.count)


def test_monte_carlo_lagged_motors_pads_statistics():
    res = qr.MonteCarlo(LAGGED, dt=0.01, steps=20, runs=40, seed=2).run(keep=2)
    ds = res.to_xarray()
    assert ds.sizes["state"] == 16
    same_bits(ds["final"].values, res.final)
    same_bits(ds["x"].values, res.trajectories)
    same_bits(ds["x_mean"].sel(state=list(STATES_NONLINEAR)).values, res.mean)
    assert np.isnan(ds["x_mean"].sel(state="F1")).all()
    same_bits(ds["sample_x0"].values[:, :12], res.samples["x0"])


# -- files, frames, errors --------------------------------------------------------------------------


def test_netcdf_round_trip(tmp_path, mc_estimated, kf_design):
    pytest.importorskip("scipy")
    K, kf = kf_design
    cl = qr.closed_loop(P, K, x0=np.r_[0.1, np.zeros(11)], dt=0.01, steps=20, estimator=kf)
    nl = qr.NonlinearQuad(P).simulate(np.full((10, 4), P.hover_force), dt=0.01)
    for i, ds in enumerate([mc_estimated.to_xarray(), cl.to_xarray(), nl.to_xarray(),
                            qr.model_6dof(P).discretize(0.01).simulate(steps=5, x0=np.ones(12)).to_xarray()]):
        path = tmp_path / f"r{i}.nc"
        ds.to_netcdf(path, engine="scipy")
        with xr.open_dataset(path, engine="scipy") as back:
            back = back.load()
        assert set(back.variables) == set(ds.variables)
        assert back.attrs == ds.attrs
        for name, v in ds.variables.items():
            got = back[name].values
            assert back[name].dims == v.dims
            assert back[name].attrs.get("units") == v.attrs.get("units")
            if v.dtype.kind == "f":
                same_bits(got, v.values)
            else:  # netCDF3 stores int64 as int32 and bool as int8: the values come back
                np.testing.assert_array_equal(got, v.values)


def test_summary_frame(mc_estimated):
    res = mc_estimated
    frame = res.summary_frame()
    assert isinstance(frame, pd.DataFrame)
    assert list(frame.index) == list(STATES_NONLINEAR) and frame.index.name == "state"
    assert list(frame.columns) == ["unit", "final_mean", "final_std", "final_min", "final_max", "error_final_mean",
                                   "error_final_std", "error_mean_rms"]
    same_bits(frame["final_mean"].to_numpy(), res.mean[-1])
    same_bits(frame["final_max"].to_numpy(), res.max[-1])
    same_bits(frame["error_final_std"].to_numpy(), res.estimation["std"][-1])
    assert frame.loc["z", "unit"] == "m" and frame.loc["q", "unit"] == "rad/s"
    assert frame.attrs["metrics"] == res.metrics
    text = res.summary()
    assert f"{frame.loc['x', 'final_mean']:.4g}" in text and f"{frame.loc['r', 'error_mean_rms']:.4g}" in text
    plain = qr.MonteCarlo(P, dt=0.01, steps=10, runs=20, seed=1).run(keep=0).summary_frame()
    assert list(plain.columns) == ["unit", "final_mean", "final_std", "final_min", "final_max"]


@pytest.mark.parametrize("module", ["xarray", "pandas"])
def test_missing_extra_names_it(monkeypatch, mc_estimated, module):
    monkeypatch.setitem(sys.modules, module, None)  # import fails as if not installed
    tr = qr.model_6dof(P).discretize(0.01).simulate(steps=3)
    calls = [mc_estimated.summary_frame] if module == "pandas" else [
        mc_estimated.to_xarray, tr.to_xarray, qr.NonlinearQuad(P).simulate(np.zeros(4), dt=0.01, steps=2).to_xarray]
    message = rf"needs {module}, which is not installed: pip install 'quadrs\[xarray\]'"
    for call in calls:
        with pytest.raises(ImportError, match=message):
            call()
