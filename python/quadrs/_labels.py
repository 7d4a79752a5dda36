"""Labelled results: the ``to_xarray()`` Datasets of :class:`~quadrs.Trajectory`,
:class:`~quadrs.NonlinearTrajectory`, :class:`~quadrs.ClosedLoopResult` and
:class:`~quadrs.MonteCarloResult`, and :meth:`MonteCarloResult.summary_frame` (pandas).

xarray and pandas are optional (``pip install 'quadrs[xarray]'``); they are imported only when
one of these methods is called.

Layout of every Dataset (dimensions as applicable):

- ``run`` (N): the runs of a batch, coordinate 0 … N−1; ``kept_run`` (k): the first k runs of a
  Monte Carlo study kept in full (the same run numbers);
- ``time`` (T+1): the sample instants, coordinate t in s; ``step`` (T): the steps, coordinate the
  start of each step in s (inputs are held over a step, outputs are y[k] = C x[k] + D u[k]);
- ``state``, ``input``, ``output``, ``rotor``, ``axis``: named by the project's conventions
  (the names the models already carry), with their SI units in the coordinates ``state_unit``,
  ``input_unit``, … and in each variable's ``units`` attribute (comma-separated, in coordinate
  order, where a variable mixes units).

Every value is the result's own array, bit for bit (no copy where xarray allows it).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any, Dict, Sequence, Tuple

import numpy as np

from . import _core
from .nonlinear import STATES_NONLINEAR, WRENCH_NONLINEAR
from .statespace import DELTA_ROTOR_INPUTS, ROTOR_INPUTS, STATES_3DOF, STATES_6DOF, WRENCH_INPUTS

if TYPE_CHECKING:  # pragma: no cover
    from .control import ClosedLoopResult
    from .mc_result import MonteCarloResult
    from .nonlinear import NonlinearTrajectory
    from .statespace import Trajectory

INSTALL = "pip install 'quadrs[xarray]'"

_RIGID_UNITS = ("m",) * 3 + ("m/s",) * 3 + ("rad",) * 3 + ("rad/s",) * 3
_WRENCH_UNITS = ("N",) + ("N m",) * 3

#: SI unit of every state, input and output name the models use ("" for a name it does not know).
UNITS: Dict[str, str] = {
    **dict(zip(STATES_6DOF, _RIGID_UNITS)),
    **dict(zip(STATES_3DOF, _RIGID_UNITS[6:])),
    **dict(zip(STATES_NONLINEAR, _RIGID_UNITS)),
    **{name: "N" for name in ROTOR_INPUTS + DELTA_ROTOR_INPUTS},
    **dict(zip(WRENCH_INPUTS, _WRENCH_UNITS)),
    **dict(zip(WRENCH_NONLINEAR, _WRENCH_UNITS)),
    "dT": "N",
}

#: Per-run samples of a Monte Carlo study: (unit, name of the second dimension when 3 wide).
_SAMPLE_UNITS: Dict[str, str] = dict(mass="kg", inertia="kg m2", arm="m", yaw_coeff="m", max_rotor_force="N",
                                     motor_tau="s", drag="kg/s", wind="m/s", turbulence="1")
_AXES = ("x", "y", "z")


def require(what: str, module: str = "xarray") -> Any:
    """Import ``module`` (xarray or pandas) for ``what``, or an ImportError naming the extra."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(f"{what} needs {module}, which is not installed: {INSTALL}") from exc


def rigid_states(n: int) -> Tuple[str, ...]:
    """The state names of the rigid body (12), with the produced rotor forces F1…F4 last (16)."""
    return STATES_NONLINEAR + ROTOR_INPUTS[: n - 12]


def _units(names: Sequence[str]) -> Tuple[str, ...]:
    return tuple(UNITS.get(n, "") for n in names)


def _attrs(long_name: str, units: Any) -> Dict[str, str]:
    """A variable's attributes; ``units`` a unit or the units along its last dimension."""
    return {"long_name": long_name, "units": units if isinstance(units, str) else ", ".join(units)}


class _Builder:
    """The variables and coordinates of one Dataset, assembled in order."""

    def __init__(self, t: np.ndarray, kind: str) -> None:
        self.coords: Dict[str, Any] = {}
        self.data: Dict[str, Any] = {}
        self.t = t
        self.attrs: Dict[str, Any] = {"title": f"quadrs {kind}", "quadrs_version": _core.__version__,
                                      "conventions": "NED frame (z down), ZYX Euler angles, SI units"}

    def axis(self, dim: str, names: Sequence[str], long_name: str, units: bool = True) -> Tuple[str, ...]:
        names = tuple(names)
        self.coords[dim] = (dim, list(names), {"long_name": long_name})
        if units:
            self.coords[f"{dim}_unit"] = (dim, list(_units(names)), {"long_name": f"SI unit of each {dim}"})
        return names

    def time(self, steps: bool = False) -> None:
        self.coords["time"] = ("time", self.t, {"long_name": "time t", "units": "s"})
        if steps:
            self.coords["step"] = ("step", self.t[:-1], {"long_name": "start time of the step", "units": "s"})

    def add(self, name: str, dims: Tuple[str, ...], a: Any, long_name: str, units: Any) -> None:
        for i, dim in enumerate(dims):  # the run numbers, on first use
            if dim in ("run", "kept_run") and dim not in self.coords:
                self.coords[dim] = (dim, np.arange(np.shape(a)[i]), {"long_name": "run number"})
        self.data[name] = (dims, a, _attrs(long_name, units))

    def dataset(self) -> Any:
        xr = require("to_xarray")
        return xr.Dataset(self.data, coords=self.coords, attrs=self.attrs)


def _batch(ndim_one: int, a: np.ndarray) -> Tuple[str, ...]:
    """("run",) when ``a`` has one axis more than a single run's ``ndim_one``, else ()."""
    return ("run",) if a.ndim == ndim_one + 1 else ()


def _status(b: _Builder, dims: Tuple[str, ...], status: Any, status_step: Any, saturated_steps: Any) -> None:
    b.add("status", dims, np.asarray(status, dtype=str), "run status: " + ", ".join(_core.STATUS_NAMES), "1")
    b.add("status_step", dims, np.asarray(status_step), "step at which the run stopped (-1: it did not)", "1")
    b.add("saturated_steps", dims, np.asarray(saturated_steps), "steps with a rotor force clipped", "1")


def trajectory(tr: "Trajectory") -> Any:
    """The Dataset of a linear simulation: ``x`` (run, time, state), ``u`` (run, step, input),
    ``y`` (run, step, output); no ``run`` for one run."""
    from .statespace import _names

    n, m, p = tr.x.shape[-1], tr.u.shape[-1], tr.C.shape[0]
    b = _Builder(tr.t, "linear simulation")
    b.time(steps=True)
    run = _batch(2, tr.x)
    states = b.axis("state", _names("states", tr.states, n, "x"), "state")
    inputs = b.axis("input", _names("inputs", tr.inputs, m, "u"), "input")
    outputs = b.axis("output", _names("outputs", tr.outputs, p, "y"), "output")
    b.add("x", run + ("time", "state"), tr.x, "state x", _units(states))
    b.add("u", _batch(2, tr.u) + ("step", "input"), tr.u, "input u, held over each step", _units(inputs))
    b.add("y", _batch(2, tr.y) + ("step", "output"), tr.y, "output y = C x + D u", _units(outputs))
    return b.dataset()


def nonlinear_trajectory(tr: "NonlinearTrajectory") -> Any:
    """The Dataset of a nonlinear simulation: ``x`` (run, time, state), ``u`` as given (a
    constant (input,), one series (step, input) or one per run (run, step, input)), and the
    per-run ``status``, ``status_step``, ``saturated_steps``."""
    b = _Builder(tr.t, "nonlinear simulation")
    b.time(steps=tr.u.ndim > 1)
    run = _batch(2, tr.x)
    states = b.axis("state", rigid_states(tr.x.shape[-1]), "state")
    inputs = b.axis("input", tr.input_names, "input")
    b.add("x", run + ("time", "state"), tr.x, "state x", _units(states))
    u_dims = (("run", "step") if tr.u.ndim == 3 else ("step",) if tr.u.ndim == 2 else ()) + ("input",)
    b.add("u", u_dims, tr.u, "input, held over each step (as given)", _units(inputs))
    _status(b, run, tr.status, tr.status_step, tr.saturated_steps)
    return b.dataset()


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    """``a`` with its last axis widened to ``n`` by NaN (the rotor-force states it lacks)."""
    if a.shape[-1] == n:
        return a
    return np.concatenate([a, np.full(a.shape[:-1] + (n - a.shape[-1],), np.nan)], axis=-1)


def closed_loop(res: "ClosedLoopResult") -> Any:
    """The Dataset of a closed-loop flight (see :meth:`ClosedLoopResult.to_xarray`)."""
    full = res.u is not None
    b = _Builder(res.t, "closed-loop flight")
    b.time(steps=full)
    n = res.x.shape[-1]
    run = _batch(2 if full else 1, res.x)
    states = b.axis("state", rigid_states(n), "state")
    x_dims = run + (("time", "state") if full else ("state",))
    b.add("x", x_dims, res.x, "state x" if full else "final state x", _units(states))
    if res.xhat is not None:
        b.add("xhat", x_dims, _pad(res.xhat, n), "estimate x_hat the controller acted on (NaN: not estimated)",
              _units(states))
    if full:
        assert res.F is not None and res.saturated is not None
        inputs = b.axis("input", WRENCH_INPUTS, "commanded input U = [T - m g, tau_x, tau_y, tau_z]")
        b.axis("rotor", ROTOR_INPUTS, "rotor", units=False)
        b.add("u", run + ("step", "input"), res.u, "commanded input U, held over each step", _units(inputs))
        b.add("F", run + ("step", "rotor"), res.F, "rotor forces applied (after clipping)", "N")
        b.add("saturated", run + ("step", "rotor"), res.saturated, "rotor force clipped", "1")
    _status(b, run, res.status, res.status_step, res.saturated_steps)
    if not full:
        b.attrs["note"] = "final states only (full=False): the time coordinate spans the flight"
    return b.dataset()


def monte_carlo(res: "MonteCarloResult") -> Any:
    """The Dataset of a Monte Carlo study (see :meth:`MonteCarloResult.to_xarray`)."""
    from .montecarlo import _SAMPLE_KEYS

    b = _Builder(res.t, "Monte Carlo study")
    b.time()
    trajectories = res.trajectories
    n = trajectories.shape[-1] if res.final is None else res.final.shape[-1]
    n = max(n, res.mean.shape[-1])
    states = b.axis("state", rigid_states(n), "state")
    units = _units(states)
    for key, what in (("mean", "mean"), ("std", "standard deviation (ddof = 0)"), ("min", "minimum"),
                      ("max", "maximum")):
        b.add(f"x_{key}", ("time", "state"), _pad(getattr(res, key), n), f"{what} of x over the runs still flying",
              units)
    b.add("count", ("time",), res.count, "runs still flying (not diverged)", "1")
    b.add("x", ("kept_run", "time", "state"), trajectories, "state x of the kept runs", units)
    if res.final is not None:
        b.add("final", ("run", "state"), res.final, "final state (a stopped run: its frozen state)", units)
    if res.status is not None:
        _status(b, ("run",), res.status, res.status_step, res.saturated_steps)
        b.add("max_tilt", ("run",), res.max_tilt, "largest |phi|, |theta| of the run", "rad")
    if any(_SAMPLE_KEYS.get(k) == 3 for k in res.samples):
        b.axis("axis", _AXES, "body or world axis", units=False)
    for key, v in res.samples.items():
        if key == "x0":
            b.add("sample_x0", ("run", "state"), _pad(v, n), "initial state drawn", units)
        else:
            dims = ("run",) if v.ndim == 1 else ("run", "axis")
            b.add(f"sample_{key}", dims, v, f"{key} flown", _SAMPLE_UNITS.get(key, ""))
    est = res.estimation
    if est is not None:
        for key, what in (("mean", "mean"), ("std", "standard deviation"), ("min", "minimum"), ("max", "maximum")):
            if key in est:
                b.add(f"error_{key}", ("time", "state"), _pad(est[key], n),
                      f"{what} of the estimation error x - x_hat over the runs still flying", units)
        if "nees" in est:
            b.add("nees", ("time",), est["nees"], "average NEES (x - x_hat)' inv(P) (x - x_hat)", "1")
        if "rms" in est:
            b.add("error_rms", ("run", "state"), _pad(est["rms"], n), "RMS estimation error of each run", units)
        if "trajectories" in est:
            b.add("xhat", ("kept_run", "time", "state"), _pad(est["trajectories"], n),
                  "estimate x_hat of the kept runs", units)
        for key, what in (("noise_factor", "noise std"), ("bias_factor", "bias")):
            if key in est:
                b.add(f"sensor_{key}", ("run", "output"), est[key], f"factor of each sensor output's {what}", "1")
    trk = res.tracking
    if trk is not None:
        b.axis("axis", _AXES, "body or world axis", units=False)
        b.add("reference_position", ("time", "axis"), trk["positions"], "reference position p_ref", "m")
        for key, what in (("mean", "mean"), ("std", "standard deviation"), ("min", "minimum"), ("max", "maximum")):
            b.add(f"tracking_error_{key}", ("time", "axis"), trk[f"error_{key}"],
                  f"{what} of the position error p - p_ref over the runs still flying", "m")
        for key, what, unit in (("rms", "RMS of |p - p_ref| over the run", "m"),
                                ("max", "largest |p - p_ref| of the run", "m"),
                                ("time_within", "time the run spent within the tolerance", "s")):
            if key in trk:
                b.add(f"tracking_{key}", ("run",), trk[key], what, unit)
    b.attrs["config"] = json.dumps(res.config)
    b.attrs.update({f"metric_{k}": v for k, v in res.metrics.items() if isinstance(v, (int, float))})
    b.attrs["dt"] = float(res.config["dt"])
    return b.dataset()
