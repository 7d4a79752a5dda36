"""How far the paper's linear model can be trusted: linear versus nonlinear Newton–Euler model.

The paper linearizes the rigid body with the small-angle approximation sin θ ≈ θ (its eq. 11,
"θ < 0.5 rad") and T ≈ m g. :func:`validity` flies the corrected linear 6DOF model (rotor inputs
δF about hover, exact ZOH steps) and the nonlinear model (RK4, the same held rotor forces) side
by side, open loop, over a sweep of amplitudes, and reports the error of the linear prediction.

Two experiments (``mode``):

``"tilt"``
    Start at rest at the origin with an initial tilt of the given amplitude (pitch θ0, roll φ0,
    or both), every rotor at the hover force m g / 4. The attitude then stays put in both models;
    the linear one predicts ẍ = −g θ0, z̈ = 0, the nonlinear one ẍ = −g sin θ0 (cos φ0),
    z̈ = g (1 − cos θ0 cos φ0): the tilted thrust no longer carries the weight.
``"doublet"``
    Start level at rest and apply a torque doublet on the axis: +τ for the first quarter of the
    horizon, −τ for the second, then nothing, with τ chosen so that the *linear* model's peak
    angle equals the amplitude (the vehicle tilts to the amplitude and holds it).

Errors, per amplitude over the horizon (every step, t = 0 … T dt): position error
‖(x, y, z)_lin − (x, y, z)_nl‖ and attitude error ‖(φ, θ, ψ)_lin − (φ, θ, ψ)_nl‖, their max and RMS,
and the relative errors max error / max ‖linear excursion‖ (excursion from the hover equilibrium
about which the model is linearized).

Single-axis attitude motion from rest is exactly linear in both models (θ̇ = q, q̇ = τy / Iy
when φ = ψ = 0 and p = r = 0), so the attitude error is zero there; the approximation error is
in the translation (sin θ vs θ, and above all cos θ vs 1). Only ``axis="both"`` exercises the
coupled rotation.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any, Dict, Optional

import numpy as np

from ._validate import MAX_COUNT, check_output_size, choice, positive_float
from .params import QuadParams

__all__ = ["ValidityResult", "validity", "configure_parser", "main", "DEFAULT_AMPLITUDES", "PAPER_LIMIT"]

#: Default sweep of amplitudes (rad).
DEFAULT_AMPLITUDES = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)
#: The paper's small-angle claim, θ < 0.5 rad (eq. 11).
PAPER_LIMIT = 0.5
#: Largest amplitude accepted (rad); the Euler kinematics are singular at π/2.
MAX_AMPLITUDE = 1.5

_MODES = ("tilt", "doublet")
_AXES = ("pitch", "roll", "both")
_ARRAYS = ("amplitudes", "torque", "pos_err_max", "pos_err_rms", "vert_err_max", "att_err_max", "att_err_rms",
           "pos_rel", "att_rel", "lin_pos_peak", "lin_att_peak", "status", "saturated_steps")


@dataclasses.dataclass(frozen=True, eq=False)
class ValidityResult:
    """The outcome of :func:`validity`; every array has one entry per amplitude (in the order given).

    Attributes
    ----------
    mode, axis : str
        The experiment (``"tilt"`` / ``"doublet"``) and axis (``"pitch"`` / ``"roll"`` / ``"both"``).
    horizon, dt : float
        Horizon flown (s; ``steps * dt``, the requested horizon rounded to whole steps) and step (s).
    steps : int
        Number of steps T.
    threshold : float
        Relative position error taken as "no longer valid" by :meth:`verdict`.
    amplitudes : (N,) rad
        Initial tilt (``"tilt"``) or the linear model's peak angle (``"doublet"``).
    torque : (N, 2) N·m
        Doublet torque [τx, τy] per amplitude (zeros in ``"tilt"`` mode).
    pos_err_max, pos_err_rms : (N,) m
        Max and RMS over time of ‖position_lin − position_nl‖.
    vert_err_max : (N,) m
        Max over time of ``|z_lin − z_nl|``: the part of the position error due to the lost lift
        (the tilted thrust m g cos θ no longer carries the weight; the linear model has z̈ = 0).
    att_err_max, att_err_rms : (N,) rad
        Max and RMS over time of ‖(φ, θ, ψ)_lin − (φ, θ, ψ)_nl‖.
    pos_rel, att_rel : (N,)
        ``pos_err_max / lin_pos_peak`` and ``att_err_max / lin_att_peak``.
    lin_pos_peak, lin_att_peak : (N,)
        Max over time of the linear model's ‖position‖ (m) and ‖(φ, θ, ψ)‖ (rad).
    status : (N,) str
        The nonlinear run's status ("ok", "singular", "nonfinite"); errors of a run that is not
        "ok" are NaN (its states were frozen, they are not a prediction).
    saturated_steps : (N,) int
        Steps in which a rotor force of the nonlinear run was clipped to [0, max_rotor_force].
    params : dict
        The vehicle (``QuadParams.to_dict()``).
    t : (T+1,) s; x_linear, x_nonlinear : (N, T+1, 12)
        The trajectories (linear: Euler rates in the last three states; nonlinear: body rates).
    """

    mode: str
    axis: str
    horizon: float
    dt: float
    steps: int
    threshold: float
    amplitudes: np.ndarray
    torque: np.ndarray
    pos_err_max: np.ndarray
    pos_err_rms: np.ndarray
    vert_err_max: np.ndarray
    att_err_max: np.ndarray
    att_err_rms: np.ndarray
    pos_rel: np.ndarray
    att_rel: np.ndarray
    lin_pos_peak: np.ndarray
    lin_att_peak: np.ndarray
    status: np.ndarray
    saturated_steps: np.ndarray
    params: Dict[str, Any]
    t: np.ndarray = dataclasses.field(repr=False)
    x_linear: np.ndarray = dataclasses.field(repr=False)
    x_nonlinear: np.ndarray = dataclasses.field(repr=False)

    # -- summary ----------------------------------------------------------------------------

    def _sorted(self):
        order = np.argsort(self.amplitudes, kind="stable")
        return self.amplitudes[order], self.pos_rel[order]

    def first_exceeding(self) -> Optional[float]:
        """The smallest amplitude (rad) of the sweep whose relative position error exceeds
        ``threshold``; None when none does."""
        amps, rel = self._sorted()
        over = np.flatnonzero(rel > self.threshold)
        return float(amps[over[0]]) if over.size else None

    def crossing(self) -> Optional[float]:
        """Amplitude (rad) at which the relative position error reaches ``threshold``,
        interpolated log–log between the two sweep points around the first crossing; None when
        the sweep does not bracket it."""
        amps, rel = self._sorted()
        over = np.flatnonzero(rel > self.threshold)
        if not over.size or over[0] == 0:
            return None
        i = int(over[0])
        a0, a1, r0, r1 = amps[i - 1], amps[i], rel[i - 1], rel[i]
        if not (r0 > 0 and r1 > 0 and a1 > a0):
            return float(a1)
        f = (math.log(self.threshold) - math.log(r0)) / (math.log(r1) - math.log(r0))
        return float(math.exp(math.log(a0) + f * (math.log(a1) - math.log(a0))))

    def at(self, amplitude: float) -> Optional[Dict[str, float]]:
        """The errors at ``amplitude`` (rad): exact when it is in the sweep, else interpolated
        log–log between its neighbours (``"interpolated": True``); None outside the sweep."""
        order = np.argsort(self.amplitudes, kind="stable")
        amps = self.amplitudes[order]
        keys = ("pos_err_max", "pos_err_rms", "vert_err_max", "att_err_max", "att_err_rms", "pos_rel", "att_rel",
                "lin_pos_peak", "lin_att_peak")
        hit = np.flatnonzero(np.isclose(amps, amplitude, rtol=0, atol=1e-12))
        if hit.size:
            j = order[hit[0]]
            out = {k: float(getattr(self, k)[j]) for k in keys}
            out["interpolated"] = False
            return out
        if not amps[0] < amplitude < amps[-1]:
            return None
        i = int(np.searchsorted(amps, amplitude))
        f = (math.log(amplitude) - math.log(amps[i - 1])) / (math.log(amps[i]) - math.log(amps[i - 1]))
        out = {}
        for k in keys:
            v0, v1 = getattr(self, k)[order[i - 1]], getattr(self, k)[order[i]]
            if v0 > 0 and v1 > 0:
                out[k] = float(math.exp(math.log(v0) + f * (math.log(v1) - math.log(v0))))
            else:
                out[k] = float(v0 + f * (v1 - v0))
        out["interpolated"] = True
        return out

    def _experiment(self) -> str:
        what = {"pitch": "pitch", "roll": "roll", "both": "roll and pitch"}[self.axis]
        if self.mode == "tilt":
            return (f"initial {what} tilt at hover thrust, {self.horizon:g} s open loop")
        return f"{what} torque doublet (linear peak angle = amplitude), {self.horizon:g} s open loop"

    def table(self) -> str:
        """A text table, one row per amplitude."""
        doublet = self.mode == "doublet"
        head = f"{'amp [rad]':>9} {'amp [deg]':>9}"
        if doublet:
            head += f" {'tau [N m]':>10}"
        head += (f" {'pos max [m]':>12} {'pos rms [m]':>12} {'z max [m]':>10} {'pos rel':>9}"
                 f" {'att max [rad]':>13} {'att rms [rad]':>13} {'att rel':>9}  note")
        lines = [f"Linear vs nonlinear model: {self._experiment()}, dt = {self.dt:g} s "
                 f"(linear: exact ZOH; nonlinear: RK4)", head, "-" * len(head)]
        for j, a in enumerate(self.amplitudes):
            row = f"{a:>9.4g} {math.degrees(a):>9.3g}"
            if doublet:
                tau = self.torque[j]
                row += f" {tau[1] if self.axis != 'roll' else tau[0]:>10.3g}"
            row += (f" {self.pos_err_max[j]:>12.4g} {self.pos_err_rms[j]:>12.4g} {self.vert_err_max[j]:>10.4g}"
                    f" {_pct(self.pos_rel[j]):>9}"
                    f" {self.att_err_max[j]:>13.4g} {self.att_err_rms[j]:>13.4g} {_pct(self.att_rel[j]):>9}")
            notes = []
            if self.pos_rel[j] > self.threshold:
                notes.append(f"> {_pct(self.threshold)}")
            if self.status[j] != "ok":
                notes.append(str(self.status[j]))
            if self.saturated_steps[j]:
                notes.append(f"saturated {int(self.saturated_steps[j])} steps")
            lines.append(row + ("  " + ", ".join(notes) if notes else ""))
        lines.append("pos = |(x, y, z) linear - nonlinear|, z = its vertical part (lost lift); "
                     "pos rel = pos max / max linear position excursion; att likewise for (phi, theta, psi).")
        return "\n".join(lines)

    def verdict(self) -> str:
        """A plain statement: where the relative position error first exceeds ``threshold`` and
        whether the paper's θ < 0.5 rad claim holds at 0.5 rad, with the numbers."""
        thr = _pct(self.threshold)
        parts = [f"{self._experiment().capitalize()}:"]
        first = self.first_exceeding()
        amps, rel = self._sorted()
        if first is None:
            k = int(np.nanargmax(rel)) if np.any(np.isfinite(rel)) else len(rel) - 1
            parts.append(f"the linear model's relative position error stays within {thr} over the whole sweep "
                         f"(at most {_pct(rel[k])}, at {amps[k]:g} rad).")
        else:
            j = int(np.flatnonzero(np.isclose(self.amplitudes, first, rtol=0, atol=0))[0])
            cross = self.crossing()
            s = (f"the linear model's relative position error first exceeds {thr} at {first:g} rad "
                 f"({math.degrees(first):.3g} deg: {_pct(self.pos_rel[j])}, {self.pos_err_max[j]:.3g} m of "
                 f"{self.lin_pos_peak[j]:.3g} m)")
            if cross is not None:
                s += f"; it reaches {thr} at about {cross:.2f} rad ({math.degrees(cross):.3g} deg, interpolated)"
            else:
                s += " (already at the smallest amplitude of the sweep)"
            parts.append(s + ".")
        half = self.at(PAPER_LIMIT)
        if half is None:
            parts.append(f"The sweep does not cover {PAPER_LIMIT:g} rad, so the paper's claim (theta < 0.5 rad) "
                         "cannot be judged from it.")
        else:
            how = " (interpolated)" if half["interpolated"] else ""
            holds = half["pos_rel"] <= self.threshold
            parts.append(
                f"At {PAPER_LIMIT:g} rad{how} the position error is {half['pos_err_max']:.3g} m of a "
                f"{half['lin_pos_peak']:.3g} m excursion ({_pct(half['pos_rel'])}; {half['vert_err_max']:.3g} m of "
                f"it vertical, the lift lost to the tilt) and the attitude error "
                f"{half['att_err_max']:.3g} rad ({_pct(half['att_rel'])}), so the paper's claim (theta < 0.5 rad) "
                + ("holds" if holds else "does not hold") + f" at 0.5 rad for a {thr} tolerance.")
        att = self.att_rel[np.isfinite(self.att_rel)]
        if att.size and np.all(att < 1e-9):
            parts.append("The attitude itself is predicted exactly (a single-axis rotation from rest is linear in "
                         "both models): all the error is in the translation.")
        bad = [f"{a:g} rad" for a, s in zip(self.amplitudes, self.status) if s != "ok"]
        if bad:
            parts.append("The nonlinear run stopped early (Euler singularity or non-finite state) at "
                         f"{', '.join(bad)}; those errors are NaN.")
        sat = [f"{a:g} rad" for a, s in zip(self.amplitudes, self.saturated_steps) if s]
        if sat:
            parts.append(f"Rotor forces of the nonlinear model were clipped at {', '.join(sat)}.")
        return " ".join(parts)

    def to_dict(self) -> Dict[str, Any]:
        """Plain, JSON-ready data (NaN as None); without the trajectories."""
        out: Dict[str, Any] = dict(mode=self.mode, axis=self.axis, horizon=self.horizon, dt=self.dt,
                                   steps=self.steps, threshold=self.threshold, params=dict(self.params))
        for k in _ARRAYS:
            out[k] = _jsonable(getattr(self, k))
        out["first_exceeding"] = self.first_exceeding()
        out["crossing"] = self.crossing()
        half = self.at(PAPER_LIMIT)
        out["at_paper_limit"] = None if half is None else {k: _jsonable(v) for k, v in half.items()}
        out["paper_claim_holds"] = None if half is None else bool(half["pos_rel"] <= self.threshold)
        out["verdict"] = self.verdict()
        return out

    def plot(self, path: Any) -> Any:
        """Relative and absolute errors versus amplitude (log–log), written to ``path`` (PNG).

        Needs matplotlib (``pip install 'quadrs[plot]'``); pyplot's global state is not touched.
        """
        from ._validate import image_path

        image_path("path", path)
        try:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure
        except ImportError as exc:
            raise ImportError("plot needs matplotlib: pip install 'quadrs[plot]'") from exc
        order = np.argsort(self.amplitudes, kind="stable")
        a = self.amplitudes[order]
        fig = Figure(figsize=(11, 4.5))
        FigureCanvasAgg(fig)
        ax1, ax2 = fig.subplots(1, 2)

        def line(ax, y, **kw):
            y = np.asarray(y, dtype=float)[order]
            ok = np.isfinite(y) & (y > 0)
            if ok.any():
                ax.loglog(a[ok], y[ok], marker="o", **kw)

        line(ax1, self.pos_rel, label="position (max err / max excursion)")
        line(ax1, self.att_rel, label="attitude (max err / max excursion)")
        ax1.axhline(self.threshold, color="tab:red", ls="--", lw=1, label=f"threshold {_pct(self.threshold)}")
        ax1.set_ylabel("relative error of the linear model")
        line(ax2, self.pos_err_max, label="position max [m]")
        line(ax2, self.pos_err_rms, label="position RMS [m]", ls=":")
        line(ax2, self.att_err_max, label="attitude max [rad]")
        line(ax2, self.att_err_rms, label="attitude RMS [rad]", ls=":")
        ax2.set_ylabel("absolute error")
        for ax in (ax1, ax2):
            ax.set_xscale("log")
            ax.axvline(PAPER_LIMIT, color="0.4", ls="-.", lw=1, label="paper: θ < 0.5 rad")
            ax.set_xlabel("amplitude [rad]")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        fig.suptitle(f"quadrs validity: {self._experiment()}")
        fig.subplots_adjust(left=0.08, right=0.98, bottom=0.12, top=0.89, wspace=0.25)  # no tight_layout: 2x faster
        fig.savefig(path, dpi=110)
        return path


def _pct(v: float) -> str:
    if not np.isfinite(v):
        return "nan"
    v = 100.0 * float(v)
    if v == 0:
        return "0%"
    if v < 0.01:
        return f"{v:.2g}%"
    return f"{v:.3g}%" if v < 100 else f"{v:.0f}%"


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [_jsonable(x) for x in v.tolist()]
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.str_):
        return str(v)
    return v


def _amplitudes(amplitudes: Any) -> np.ndarray:
    if amplitudes is None:
        return np.array(DEFAULT_AMPLITUDES, dtype=float)
    if isinstance(amplitudes, (str, bytes)):
        raise TypeError(f"amplitudes: must be numbers (rad), got {amplitudes!r}")
    arr = np.asarray(amplitudes)
    if arr.dtype.kind == "b" or arr.dtype.kind not in "iuf":
        raise TypeError(f"amplitudes: must be real numbers (rad), got dtype {arr.dtype}")
    arr = np.atleast_1d(arr.astype(float))
    if arr.ndim != 1:
        raise ValueError(f"amplitudes: must be a number or a 1-D sequence, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError("amplitudes: at least one amplitude is needed")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"amplitudes: must be finite, got {arr.tolist()}")
    bad = arr[(arr <= 0) | (arr > MAX_AMPLITUDE)]
    if bad.size:
        raise ValueError(f"amplitudes: must be in (0, {MAX_AMPLITUDE}] rad, got {bad[0]:g}")
    return arr


def validity(p: QuadParams, amplitudes: Any = None, mode: str = "tilt", horizon: float = 2.0, dt: float = 1e-3,
             axis: str = "pitch", threshold: float = 0.1) -> ValidityResult:
    """Compare the paper's linear model with the nonlinear Newton–Euler model over a sweep.

    Parameters
    ----------
    p : QuadParams
        The vehicle (e.g. ``QuadParams.preset("f450")``).
    amplitudes : float or sequence of float, optional
        Tilts (rad), each in (0, 1.5]; default 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0.
    mode : {"tilt", "doublet"}
        ``"tilt"``: initial tilt of the amplitude at hover thrust; ``"doublet"``: from level, a
        torque doublet (+τ for horizon/4, −τ for horizon/4, then 0) whose linear peak angle is
        the amplitude. See the module documentation.
    horizon : float
        Seconds flown (> 0), rounded to whole steps of ``dt``.
    dt : float
        Step (s), 0 < dt ≤ horizon (the doublet needs at least 4 steps).
    axis : {"pitch", "roll", "both"}
        Which angle is tilted (both: φ and θ, each of the amplitude).
    threshold : float
        Relative position error (> 0) at which :meth:`ValidityResult.verdict` calls the
        linear model no longer valid; default 0.1 (10 %).

    Returns
    -------
    ValidityResult
        All amplitudes are run as one batch per model.
    """
    from .nonlinear import NonlinearQuad
    from .statespace import model_6dof

    if not isinstance(p, QuadParams):
        raise TypeError(f"p: must be a QuadParams (e.g. QuadParams.preset('f450')), got {type(p).__name__}")
    amps = _amplitudes(amplitudes)
    mode = choice("mode", mode, _MODES)
    axis = choice("axis", axis, _AXES)
    horizon = positive_float("horizon", horizon)
    dt = positive_float("dt", dt)
    if dt > horizon:
        raise ValueError(f"dt: must be <= horizon ({horizon:g} s), got {dt:g}")
    threshold = positive_float("threshold", threshold)
    ratio = horizon / dt
    if not ratio <= MAX_COUNT:
        raise ValueError(f"horizon: {horizon:g} s is too many steps of dt = {dt:g} s")
    steps = max(1, int(round(ratio)))
    N = amps.size
    check_output_size("horizon", 2 * N, steps + 1, 12)  # the linear and nonlinear trajectories
    angle_idx = {"pitch": [7], "roll": [6], "both": [6, 7]}[axis]

    x0 = np.zeros((N, 12))
    dF = np.zeros((N, steps, 4))
    torque = np.zeros((N, 2))
    if mode == "tilt":
        for j in angle_idx:
            x0[:, j] = amps
    else:
        q = steps // 4
        if q < 1:
            raise ValueError(f"dt: the doublet needs at least 4 steps over the horizon, got {steps} "
                             f"(horizon {horizon:g} s, dt {dt:g} s)")
        # Under ZOH the linear angle after +α for q steps and −α for q steps is exactly α (q dt)²,
        # held afterwards (the rate is back to zero).
        tq = q * dt
        inertia = {6: p.inertia[0], 7: p.inertia[1]}
        for j in angle_idx:
            torque[:, j - 6] = amps * inertia[j] / tq**2
        wrench = np.zeros((N, 4))
        wrench[:, 1:3] = torque
        per_rotor = wrench @ p.mixer_inverse().T  # δF for [0, τx, τy, 0]
        dF[:, :q, :] = per_rotor[:, None, :]
        dF[:, q:2 * q, :] = -per_rotor[:, None, :]

    lin = model_6dof(p, inputs="rotor").simulate(dF, x0, dt=dt, method="zoh")
    nl = NonlinearQuad(p, inputs="rotor").simulate(dF + p.hover_force, x0, dt=dt)
    xl, xn = lin.x, nl.x

    pos_e = np.linalg.norm(xl[..., 0:3] - xn[..., 0:3], axis=-1)
    att_e = np.linalg.norm(xl[..., 6:9] - xn[..., 6:9], axis=-1)
    lin_pos = np.linalg.norm(xl[..., 0:3], axis=-1).max(axis=1)
    lin_att = np.linalg.norm(xl[..., 6:9], axis=-1).max(axis=1)
    pos_max, att_max = pos_e.max(axis=1), att_e.max(axis=1)
    pos_rms = np.sqrt(np.mean(pos_e**2, axis=1))
    att_rms = np.sqrt(np.mean(att_e**2, axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        pos_rel = np.where(lin_pos > 0, pos_max / np.where(lin_pos > 0, lin_pos, 1.0), np.nan)
        att_rel = np.where(lin_att > 0, att_max / np.where(lin_att > 0, lin_att, 1.0), np.nan)
    status = np.asarray(nl.status).astype(str)
    stopped = status != "ok"
    vert_max = np.abs(xl[..., 2] - xn[..., 2]).max(axis=1)
    for arr in (pos_max, pos_rms, vert_max, att_max, att_rms, pos_rel, att_rel):
        arr[stopped] = np.nan

    return ValidityResult(
        mode=mode, axis=axis, horizon=steps * dt, dt=dt, steps=steps, threshold=threshold, amplitudes=amps,
        torque=torque, pos_err_max=pos_max, pos_err_rms=pos_rms, vert_err_max=vert_max,
        att_err_max=att_max, att_err_rms=att_rms,
        pos_rel=pos_rel, att_rel=att_rel, lin_pos_peak=lin_pos, lin_att_peak=lin_att, status=status,
        saturated_steps=np.asarray(nl.saturated_steps, dtype=np.int64), params=p.to_dict(), t=lin.t, x_linear=xl,
        x_nonlinear=xn,
    )


# -- command line (in quadrs.cli; these names stay as aliases) ------------------------------------


def configure_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Alias of :func:`quadrs.cli.configure_validity_parser`."""
    from .cli import configure_validity_parser

    return configure_validity_parser(parser)


def main(args: argparse.Namespace) -> int:
    """Alias of :func:`quadrs.cli.cmd_validity`."""
    from .cli import cmd_validity

    return cmd_validity(args)
