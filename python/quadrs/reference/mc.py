"""The Monte Carlo reference: the closed loop of :mod:`.loop` over given per-run samples (no
noise), streaming statistics per step, and an optional divergence envelope."""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from .loop import _make_closed_loop
from .params import _get

__all__ = ["MonteCarloResult", "montecarlo"]

MonteCarloResult = namedtuple(
    "MonteCarloResult",
    ["final", "t", "mean", "std", "min", "max", "count", "diverged", "diverged_step",
     "saturated_steps"],
)
MonteCarloResult.__doc__ = """Result of :func:`montecarlo`.

final : (N, 12) final states (a diverged run: its frozen state); (N, 16) with motors
t : (T+1,)
mean, std (ddof=0), min, max : (T+1, 12) over the runs active at each step (NaN if none), of the
    first 12 states (also with motors)
count : (T+1,) int, number of runs in the statistics of each step
diverged : (N,) bool
diverged_step : (N,) int, first step at which the run was out of the envelope, -1 if never
saturated_steps : (N,) int, number of plant steps during which at least one rotor was clipped
"""

_SAMPLE_KEYS = ("mass", "inertia", "arm", "yaw_coeff", "max_rotor_force", "g", "x0",
                "motor_tau", "drag", "drag_quadratic", "angular_drag", "wind")


def montecarlo(p_nom, K, samples, x_ref, dt, steps, plant="nonlinear", control_every=1,
               feedforward=None, linear_method="rk4", envelope=None, wind=None):
    """Reference Monte Carlo with given per-run samples and no noise.

    Each run is the closed loop of :func:`closed_loop` (controller on ``p_nom``, nominal mixer,
    clipping with the run's own ``max_rotor_force``, RK4 of the plant with the run's own
    parameters), vectorised over runs, streaming: memory O(N 12 + T 12), never O(N T 12).

    Parameters
    ----------
    p_nom : params
        Nominal vehicle (controller design and allocation; defaults for missing sample keys).
    K : (4, 12), or (4, 16) with motors (see :func:`closed_loop`)
    samples : mapping of per-run arrays
        ``"mass" (N,)``, ``"inertia" (N, 3)``, ``"arm" (N,)``, ``"yaw_coeff" (N,)``,
        ``"max_rotor_force" (N,)`` (inf = no limit), optionally ``"g" (N,)``, and ``"x0" (N, 12)``
        (or (N, 16) with motors). Effects (docs/effects.md): ``"motor_tau" (N,)``,
        ``"drag" (N, 3)``, ``"drag_quadratic" (N,)``, ``"angular_drag" (N, 3)``, and
        ``"wind" (N, T, 3)`` a per-run wind series (not together with ``wind=``).
        Missing parameters come from ``p_nom``; a missing ``x0`` means zeros.
    x_ref, dt, steps, plant, control_every, feedforward, linear_method, wind
        As :func:`closed_loop`.
    envelope : None or mapping, optional
        None (default): no divergence handling, every run is in every statistic.
        A mapping with optional keys ``"theta_max"`` (rad), ``"tilt_max"`` (rad, bounds both
        ``|phi|`` and ``|theta|`` like ``quadrs.Envelope.max_tilt``) and ``"position_max"`` (m): a
        run is diverged at the first step ``k`` (including ``k = 0``) whose state is non-finite,
        has ``|theta| > theta_max``, ``max(|phi|, |theta|) > tilt_max`` or any
        ``|x|, |y|, |z| > position_max``; it is then frozen at
        that state and excluded from the statistics of steps ``>= k``.

    Returns
    -------
    MonteCarloResult
        ``final (N, 12|16)``, ``t (T+1,)``, ``mean/std/min/max (T+1, 12)``, ``count (T+1,)``,
        ``diverged (N,)``, ``diverged_step (N,)``, ``saturated_steps (N,)``.
    """
    unknown = set(samples) - set(_SAMPLE_KEYS)
    if unknown:
        raise ValueError(f"samples[{sorted(unknown)[0]!r}]: unknown key (unknown: {sorted(unknown)})")
    p_true = {k: np.asarray(val, dtype=float) for k, val in samples.items() if k not in ("x0", "wind")}
    sizes = {np.asarray(val).shape[0] for val in samples.values()}
    if len(sizes) != 1:
        raise ValueError(f"samples: arrays have different numbers of runs {sorted(sizes)}")
    N = sizes.pop()
    x0 = np.asarray(samples["x0"], dtype=float) if "x0" in samples else np.zeros((N, 12))
    if p_true:
        p_true["layout"] = _get(p_nom, "layout")
    else:
        p_true = None
    if "wind" in samples:
        if wind is not None:
            raise ValueError("wind: give a wind either as samples['wind'] or as wind=, not both")
        wind = np.asarray(samples["wind"], dtype=float)
        if wind.ndim != 3:
            raise ValueError(f"samples['wind']: must be a per-run series (N, T, 3), got shape {wind.shape}")
    cl = _make_closed_loop(p_nom, K, x0, x_ref, dt, steps, plant, p_true, control_every,
                           feedforward, linear_method, wind)
    T = cl.steps
    mean = np.empty((T + 1, 12))
    std = np.empty((T + 1, 12))
    mn = np.empty((T + 1, 12))
    mx = np.empty((T + 1, 12))
    count = np.zeros(T + 1, dtype=np.int64)
    active = np.ones(cl.n, dtype=bool)
    diverged_step = np.full(cl.n, -1, dtype=np.int64)
    saturated_steps = np.zeros(cl.n, dtype=np.int64)
    frozen = cl.x0.T.copy()  # column layout (12, N); frozen states of diverged runs

    def out_of_envelope(X):
        bad = ~np.all(np.isfinite(X), axis=0)
        if envelope.get("theta_max") is not None:
            bad |= np.abs(X[7]) > envelope["theta_max"]
        if envelope.get("tilt_max") is not None:  # |phi| and |theta|, as quadrs.Envelope.max_tilt
            bad |= np.maximum(np.abs(X[6]), np.abs(X[7])) > envelope["tilt_max"]
        if envelope.get("position_max") is not None:
            bad |= np.any(np.abs(X[0:3]) > envelope["position_max"], axis=0)
        return bad

    def statistics(j, X):
        """Update the envelope check and the statistics of step j from X (12, N)."""
        if envelope is not None:
            newly = active & out_of_envelope(X)
            diverged_step[newly] = j
            active[newly] = False
            frozen[:, newly] = X[:, newly]
        Xa = X[:12, active]  # the statistics are of the first 12 states (also with motors)
        count[j] = Xa.shape[1]
        if Xa.shape[1] == 0:
            mean[j] = std[j] = mn[j] = mx[j] = np.nan
        else:
            mean[j] = Xa.mean(axis=1)
            std[j] = Xa.std(axis=1)  # ddof = 0
            mn[j] = Xa.min(axis=1)
            mx[j] = Xa.max(axis=1)

    def on_step(k, X, U, F, sat):
        saturated_steps[active] += np.any(sat, axis=0)[active]
        if not active.all():
            X = np.where(active, X, frozen)
        statistics(k + 1, X)
        return X

    with np.errstate(all="ignore"):
        statistics(0, cl.x0.T)
        X = cl.run(on_step)
    X = np.where(active, X, frozen).T.copy()
    t = float(dt) * np.arange(T + 1)
    return MonteCarloResult(X, t, mean, std, mn, mx, count, diverged_step >= 0, diverged_step,
                            saturated_steps)
