"""The reference of sensors and the steady-state Kalman filter in the closed loop, written for
clarity from docs/estimation.md: the plant and the controller of :class:`.loop._ClosedLoop`,
a measurement y = C x + b + v sampled every few steps and delayed, the filter at the control
period, the controller fed the estimate. The noise is given explicitly (standard normals per
run: the bias draws first, then one row per sample), so that the loop is a plain function."""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from .loop import _ClosedLoop
from .nonlinear import _clip_columns
from .params import _get, mixer

__all__ = ["EstimationResult", "lqg_closed_loop", "wrap", "normals_needed", "nees"]

EstimationResult = namedtuple("EstimationResult", ["t", "x", "xhat", "u", "F"])
EstimationResult.__doc__ = """Result of :func:`lqg_closed_loop`.

t : (T+1,); x, xhat : (N, T+1, 12) the states and the estimates the controller acted on;
u : (N, T, 4) commanded U; F : (N, T, 4) rotor forces after clipping.
"""


def wrap(a):
    """Angles to (-pi, pi] (values already inside are returned unchanged)."""
    a = np.asarray(a, dtype=float)
    inside = (a > -np.pi) & (a <= np.pi)
    return np.where(inside, a, np.pi - np.mod(np.pi - a, 2 * np.pi))


def normals_needed(m, steps, every):
    """How many standard normals a run's sensor draws over ``steps`` plant steps: m for the bias,
    then m per sample at k = 0, every, 2 every, ... <= steps."""
    return m + m * (steps // every + 1)


def nees(x, xhat, P):
    """(x - x̂)ᵀ P⁻¹ (x - x̂) over the last axis."""
    e = np.asarray(x) - np.asarray(xhat)
    return np.einsum("...i,ij,...j->...", e, np.linalg.inv(P), e)


def lqg_closed_loop(p_nominal, K, x0, x_ref, dt, steps, plant, sensors, filt, normals,
                    control_every=1, p_true=None, xhat0=None):
    """The closed loop with sensors and a steady-state Kalman filter, for N runs.

    Parameters
    ----------
    p_nominal, K, x0, x_ref, dt, steps, plant, control_every, p_true
        As :func:`quadrs.reference.closed_loop` (no effects, no wind, no envelope).
    sensors : mapping
        ``rows`` (m,) measured state indices, ``noise``, ``bias``, ``bias_std`` (m,), ``every``
        (plant steps, a multiple of ``control_every``), ``delay`` (samples).
    filt : mapping
        ``form`` ("current" or "predictor"), ``Phi`` (12, 12), ``Gamma`` (12, 4), ``L`` (12, m).
    normals : (N, q) standard normals per run, q >= :func:`normals_needed`.
    xhat0 : (12,) or (N, 12), optional — the initial estimate (default: each run's x0).
    """
    cl = _ClosedLoop(p_nominal, K, x0, x_ref, dt, steps, plant, p_true, control_every, None, "rk4")
    n, T, every = cl.n, cl.steps, cl.every
    rows = np.asarray(sensors["rows"], dtype=int)
    m = rows.size
    noise = np.asarray(sensors["noise"], dtype=float)
    s_every, delay = int(sensors["every"]), int(sensors["delay"])
    if s_every % every:
        raise ValueError("sensors.every: must be a multiple of control_every")
    normals = np.asarray(normals, dtype=float).reshape(n, -1)
    if normals.shape[1] < normals_needed(m, T, s_every):
        raise ValueError("normals: too few for the run")
    angle = (plant == "nonlinear") & (rows >= 6) & (rows <= 8)
    bias = np.asarray(sensors["bias"], dtype=float)[:, None] + np.asarray(sensors["bias_std"], dtype=float)[:, None] \
        * normals[:, :m].T  # (m, N)
    Phi, Gamma, L = (np.asarray(filt[k], dtype=float) for k in ("Phi", "Gamma", "L"))
    current = filt["form"] == "current"
    M_nom = mixer(p_nominal)
    hover = np.array([float(_get(p_nominal, "mass")) * float(_get(p_nominal, "g")), 0.0, 0.0, 0.0])

    X = cl.x0.T.copy()  # (12, N)
    xp = (X.copy() if xhat0 is None else np.broadcast_to(np.atleast_2d(xhat0), (n, 12)).T.copy())
    xhat = xp.copy()
    xs, xh = np.empty((n, T + 1, 12)), np.empty((n, T + 1, 12))
    us, fs = np.empty((n, T, 4)), np.empty((n, T, 4))
    delayed = []  # the samples taken so far, oldest first
    U = F = None
    for k in range(T + 1):
        xs[:, k] = X.T
        if k % every == 0:
            nu = np.zeros((m, n))
            if k % s_every == 0:
                j = len(delayed)
                z = normals[:, m + j * m:m + (j + 1) * m].T  # (m, N)
                y = (X[rows] + bias) + noise[:, None] * z
                y[angle] = wrap(y[angle])
                delayed.append(y)
                if len(delayed) > delay:
                    nu = delayed[len(delayed) - 1 - delay] - xp[rows]
                    nu[angle] = wrap(nu[angle])
            xhat = xp + L @ nu if current else xp
            if k < T:
                U, F_raw = cl.control(xhat, k)
                F, _ = _clip_columns(cl.v, F_raw)
                Ua = M_nom @ F - hover[:, None]
                xp = Phi @ xhat + Gamma @ Ua
                if not current:
                    xp = xp + L @ nu
        xh[:, k] = xhat.T
        if k == T:
            break
        us[:, k], fs[:, k] = np.broadcast_to(U, (4, n)).T, F.T
        X = cl.advance(X, F)
    return EstimationResult(float(dt) * np.arange(T + 1), xs, xh, us, fs)
