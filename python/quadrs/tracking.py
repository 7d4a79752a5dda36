"""Trajectory tracking: what the closed loop and Monte Carlo fly when ``reference`` is a
trajectory of :mod:`quadrs.trajectory`.

The controller is the LQR designed at hover (as for a setpoint) acting on the error to the
reference state, plus the feed-forward of differential flatness (:meth:`Reference.feedforward
<quadrs.trajectory.Reference.feedforward>`, with the vehicle's rotor drag and angular damping)::

    U(t) = U_ff(t) − K (x[k] − x_ref(t_k))         U_ff = W_ff − [m g, 0, 0, 0]

The feedback is computed at the control instants t_k and held; the feed-forward wrench W_ff of
the nominal vehicle (with its rotor drag when it has any; still air) is evaluated at the RK4
stage times of every plant step (t_k, t_k + dt/2, t_k + dt), so the nominal vehicle flown with
the feed-forward alone follows the path to the integrator's accuracy. Lagged rotors follow the
command of each step's start (the lag is not compensated: the feedback corrects it).

The kernel reads two tables made once per study, here: the reference state at the steps
(T × 12, the setpoint series) and the feed-forward at every half step ((2T+1) × 4).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np

from . import _core, _validate

__all__ = ["is_trajectory", "TrackTables", "tables", "study_tracking", "PERCENTILES"]


def is_trajectory(obj: Any) -> bool:
    """True for a reference of :mod:`quadrs.trajectory` (anything else is a setpoint)."""
    from .trajectory import Reference

    return isinstance(obj, Reference)


@dataclasses.dataclass(frozen=True)
class TrackTables:
    """The tables a tracked flight reads (read-only arrays)."""

    #: Reference states at t_k, k = 0 … T, (T+1, 12).
    states: np.ndarray
    #: Feed-forward U_ff at t = j dt/2, j = 0 … 2T, (2T+1, 4).
    feedforward: np.ndarray

    @property
    def setpoint(self) -> np.ndarray:
        """The setpoint series of the controller, (T, 12): the reference states at t_0 … t_{T−1}."""
        return np.ascontiguousarray(self.states[:-1])

    @property
    def positions(self) -> np.ndarray:
        """The reference positions at t_0 … t_T, (T+1, 3)."""
        return np.ascontiguousarray(self.states[:, :3])


def tables(traj: Any, p: Any, dt: float, steps: int, name: str = "reference") -> TrackTables:
    """The tables of ``traj`` flown by the nominal vehicle ``p`` for ``steps`` steps of ``dt``.

    ValueError (naming ``name``) when the trajectory ends before the run does."""
    from .params import QuadParams

    if not is_trajectory(traj):
        raise TypeError(f"{name}: must be a trajectory of quadrs.trajectory, got {type(traj).__name__}")
    if not isinstance(p, QuadParams):
        raise TypeError(f"p: must be a QuadParams, got {type(p).__name__}")
    dt = _validate.positive_float("dt", dt)
    steps = _validate.count("steps", steps, 1)
    end = steps * dt
    if traj.t_end < end * (1 - 1e-12):
        raise ValueError(f"{name}: the trajectory ends at t = {traj.t_end:g} s, before the run "
                         f"(T dt = {end:g} s); shorten the run or lengthen the trajectory")
    t = np.arange(2 * steps + 1) * (dt / 2.0)
    fs = traj.feedforward(t, p)
    ff = np.array(fs.wrench, dtype=float, order="C")
    ff[:, 0] -= p.mass * p.g
    states = np.ascontiguousarray(fs.state[0::2], dtype=float)
    for a in (states, ff):
        a.setflags(write=False)
    return TrackTables(states=states, feedforward=ff)


#: The percentiles of the per-run tracking metrics (``_core.TRACK_COLUMNS``) a result reports.
PERCENTILES = (50, 95, 99)


def study_tracking(mean: np.ndarray, std: np.ndarray, lo: np.ndarray, hi: np.ndarray, positions: np.ndarray,
                   per_run: Optional[np.ndarray]) -> Tuple[Dict[str, np.ndarray], Dict[str, float]]:
    """The ``tracking`` arrays of a Monte Carlo result and its metrics.

    The per-step envelope of the position error p − p_ref comes from the position statistics
    (the reference is the same for every run): mean, std, min and max per axis, (T+1, 3). With
    the per-run metrics (N, 3) (``rms``, ``max``, ``time_within``), their percentiles go to
    the metrics as ``tracking_<name>_p<q>``.
    """
    out: Dict[str, np.ndarray] = dict(
        positions=positions, error_mean=mean[:, :3] - positions, error_std=std[:, :3].copy(),
        error_min=lo[:, :3] - positions, error_max=hi[:, :3] - positions)
    metrics: Dict[str, float] = {}
    if per_run is not None:
        for j, name in enumerate(_core.TRACK_COLUMNS):
            col = np.ascontiguousarray(per_run[:, j])
            out[name] = col
            flew = col[~np.isnan(col)]  # NaN: a run that never flew (stopped at its start)
            for q in PERCENTILES:
                metrics[f"tracking_{name}_p{q}"] = float(np.percentile(flew, q)) if flew.size else float("nan")
    return out, metrics


def summary_lines(tracking: Mapping[str, np.ndarray], metrics: Mapping[str, Any], tolerance: float,
                  duration: float) -> List[str]:
    """The tracking section of a Monte Carlo summary."""
    lines = ["", f"  tracking (tolerance {tolerance:g} m, {duration:g} s of flight)"]
    if "rms" not in tracking:
        lines.append("  (per-run metrics not kept: run with keep_final=True for their percentiles)")
    else:
        lines.append(f"  {'per run':<26}" + "".join(f"{f'p{q}':>12}" for q in PERCENTILES))
        for name, label in (("rms", "RMS position error [m]"), ("max", "max position error [m]"),
                            ("time_within", "time within tolerance [s]")):
            lines.append(f"  {label:<26}" + "".join(f"{metrics[f'tracking_{name}_p{q}']:>12.4g}"
                                                    for q in PERCENTILES))
    e = np.sqrt(np.sum(tracking["error_mean"] ** 2 + tracking["error_std"] ** 2, axis=1))
    e = e[~np.isnan(e)]  # NaN where no run flies
    worst = f"{float(e.max()):.4g} m" if e.size else "n/a (no run flew)"
    lines.append(f"  {'worst per-step RMS over runs':<26}{worst:>14}")
    return lines


def plot_rows(axes: Any, t: np.ndarray, tracking: Mapping[str, np.ndarray], tolerance: float) -> None:
    """Draw the reference path in the x, y, z panels (``axes[:3]``) and the error envelope of
    each axis in ``axes[3:6]``."""
    ref = tracking["positions"]
    for j, ax in enumerate(axes[:3]):
        ax.plot(t, ref[:, j], color="k", lw=1.0, ls="--", label="reference")
        ax.legend(loc="best", fontsize=8)
    for j, ax in enumerate(axes[3:6]):
        m, s = tracking["error_mean"][:, j], tracking["error_std"][:, j]
        ax.fill_between(t, tracking["error_min"][:, j], tracking["error_max"][:, j], color="tab:red", alpha=0.12,
                        label="min/max")
        ax.fill_between(t, m - s, m + s, color="tab:red", alpha=0.3, label="mean ± std")
        ax.plot(t, m, color="tab:red", lw=1.2, label="mean")
        for v in (-tolerance, tolerance):
            ax.axhline(v, color="0.3", ls=":", lw=1)
        ax.set_title(f"tracking error {'xyz'[j]} − {'xyz'[j]}_ref")
        ax.set_ylabel("m")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
