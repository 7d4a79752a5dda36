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

__all__ = ["EstimationResult", "EKFResult", "lqg_closed_loop", "ekf_closed_loop", "rigid_jacobian", "wrap",
           "normals_needed", "nees"]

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


# -- the extended Kalman filter -------------------------------------------------------------------

EKFResult = namedtuple("EKFResult", ["t", "x", "xhat", "u", "F", "nees"])
EKFResult.__doc__ = """Result of :func:`ekf_closed_loop`: as :data:`EstimationResult`, plus
nees (N, T+1): (x − x̂)ᵀ P⁻¹ (x − x̂) with P the filter's covariance of the estimate in use."""


def rigid_jacobian(v, X, W):
    """∂f/∂x of the rigid body (no effects), column layout X (12, N), W (4, N) -> (N, 12, 12),
    written from the rotation matrix and the Euler-rate matrix:

    v̇ = g e3 − (T/m) R e3 with R = Rz Ry Rx, so ∂v̇/∂a = −(T/m) (∂R/∂a) e3;
    η̇ = E(φ, θ) ω, so ∂η̇/∂(φ, θ) = (∂E/∂(φ, θ)) ω and ∂η̇/∂ω = E;
    ω̇ = I⁻¹ (τ − ω × I ω), so ∂ω̇/∂ω = −I⁻¹ ([ω]× I − [I ω]×)."""
    m = float(np.ravel(v.mass)[0])
    inertia = np.asarray(v.inertia, dtype=float).reshape(-1, 3)[0]
    n = X.shape[1]
    phi, th, psi = X[6], X[7], X[8]
    w = X[9:12].T  # (N, 3)
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
    z, o = np.zeros(n), np.ones(n)

    def mat(rows):
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)  # (N, 3, 3)

    Rx, dRx = mat([[o, z, z], [z, cf, -sf], [z, sf, cf]]), mat([[z, z, z], [z, -sf, -cf], [z, cf, -sf]])
    Ry, dRy = mat([[ct, z, st], [z, o, z], [-st, z, ct]]), mat([[-st, z, ct], [z, z, z], [-ct, z, -st]])
    Rz, dRz = mat([[cp, -sp, z], [sp, cp, z], [z, z, o]]), mat([[-sp, -cp, z], [cp, -sp, z], [z, z, z]])
    e3 = np.array([0.0, 0.0, 1.0])
    a = W[0] / m
    A = np.zeros((n, 12, 12))
    A[:, 0:3, 3:6] = np.eye(3)
    for col, dR in ((6, Rz @ Ry @ dRx), (7, Rz @ dRy @ Rx), (8, dRz @ Ry @ Rx)):
        A[:, 3:6, col] = -a[:, None] * (dR @ e3)
    tt, sec = st / ct, 1.0 / ct
    E = mat([[o, sf * tt, cf * tt], [z, cf, -sf], [z, sf * sec, cf * sec]])
    dEf = mat([[z, cf * tt, -sf * tt], [z, -sf, -cf], [z, cf * sec, -sf * sec]])
    dEt = mat([[z, sf * sec**2, cf * sec**2], [z, z, z], [z, sf * tt * sec, cf * tt * sec]])
    A[:, 6:9, 6] = np.einsum("nij,nj->ni", dEf, w)
    A[:, 6:9, 7] = np.einsum("nij,nj->ni", dEt, w)
    A[:, 6:9, 9:12] = E

    def cross(u):
        return mat([[z, -u[:, 2], u[:, 1]], [u[:, 2], z, -u[:, 0]], [-u[:, 1], u[:, 0], z]])

    Iw = w * inertia
    A[:, 9:12, 9:12] = -(cross(w) @ np.diag(inertia) - cross(Iw)) / inertia[:, None]
    return A


def ekf_closed_loop(p_nominal, K, x0, x_ref, dt, steps, sensors, filt, normals, control_every=1, p_true=None,
                    xhat0=None):
    """The nonlinear closed loop with sensors and an extended Kalman filter, for N runs.

    As :func:`lqg_closed_loop` (nonlinear plant) with ``filt`` holding ``Qd`` (12, 12) per
    control period, ``P0`` (12, 12) and ``R`` (m, m). At a control instant with a measurement:
    S = P⁻[rows, rows] + R, K = P⁻[:, rows] S⁻¹, x̂ = x̂⁻ + K ν (angles' ν wrapped),
    P = P⁻ − K P⁻[rows, :]; without one x̂ = x̂⁻, P = P⁻. After the command U (the forces F after
    clipping, W = M_nom F): x̂⁻ = ``control_every`` RK4 steps of dt of the nominal rigid body,
    P⁻ = Φ P Φᵀ + Qd, Φ = I + A h + (A h)²/2, A = :func:`rigid_jacobian` at (x̂, W),
    h = ``control_every`` dt.
    """
    from .nonlinear import _wrench_derivative
    from .params import vehicle_arrays

    cl = _ClosedLoop(p_nominal, K, x0, x_ref, dt, steps, "nonlinear", p_true, control_every, None, "rk4")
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
    angle = (rows >= 6) & (rows <= 8)
    bias = np.asarray(sensors["bias"], dtype=float)[:, None] + np.asarray(sensors["bias_std"], dtype=float)[:, None] \
        * normals[:, :m].T
    Qd, P0, R = (np.asarray(filt[k], dtype=float) for k in ("Qd", "P0", "R"))
    vn = vehicle_arrays(p_nominal)
    M_nom = mixer(p_nominal)
    h = every * float(dt)

    def f(X, W):
        return _wrench_derivative(vn, X, W)

    X = cl.x0.T.copy()
    xp = (X.copy() if xhat0 is None else np.broadcast_to(np.atleast_2d(xhat0), (n, 12)).T.copy())
    xhat = xp.copy()
    Pp = np.broadcast_to(P0, (n, 12, 12)).copy()
    P = Pp.copy()
    xs, xh, ns = np.empty((n, T + 1, 12)), np.empty((n, T + 1, 12)), np.empty((n, T + 1))
    us, fs = np.empty((n, T, 4)), np.empty((n, T, 4))
    delayed = []
    U = F = None
    for k in range(T + 1):
        xs[:, k] = X.T
        if k % every == 0:
            xhat, P = xp.copy(), Pp.copy()
            if k % s_every == 0:
                j = len(delayed)
                z = normals[:, m + j * m:m + (j + 1) * m].T
                y = (X[rows] + bias) + noise[:, None] * z
                y[angle] = wrap(y[angle])
                delayed.append(y)
                if len(delayed) > delay:
                    nu = delayed[len(delayed) - 1 - delay] - xp[rows]
                    nu[angle] = wrap(nu[angle])
                    S = Pp[:, rows][:, :, rows] + R
                    G = np.linalg.solve(S, Pp[:, rows, :]).transpose(0, 2, 1)  # (N, 12, m) = P⁻ Cᵀ S⁻¹
                    xhat = xp + np.einsum("nij,jn->in", G, nu)
                    P = Pp - G @ Pp[:, rows, :]
                    P = (P + P.transpose(0, 2, 1)) / 2
            if k < T:
                U, F_raw = cl.control(xhat, k)
                F, _ = _clip_columns(cl.v, F_raw)
                W = M_nom @ F
                Ah = rigid_jacobian(vn, xhat, W) * h
                Phi = np.eye(12) + Ah + Ah @ Ah / 2
                Pp = Phi @ P @ Phi.transpose(0, 2, 1) + Qd
                Pp = (Pp + Pp.transpose(0, 2, 1)) / 2
                x = xhat
                for _ in range(every):
                    k1 = f(x, W)
                    k2 = f(x + 0.5 * dt * k1, W)
                    k3 = f(x + 0.5 * dt * k2, W)
                    k4 = f(x + dt * k3, W)
                    x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                xp = x
        e = (X - xhat).T
        xh[:, k] = xhat.T
        ns[:, k] = np.einsum("ni,ni->n", e, np.linalg.solve(P, e[:, :, None])[:, :, 0])
        if k == T:
            break
        us[:, k], fs[:, k] = np.broadcast_to(U, (4, n)).T, F.T
        X = cl.advance(X, F)
    return EKFResult(float(dt) * np.arange(T + 1), xs, xh, us, fs, ns)
