"""The nonlinear Newton-Euler model: rotation and Euler-rate matrices, rotor-force clipping,
the derivative (rotor forces or wrench), RK4 with the forces held over each step, final-state
propagation and the central-difference Jacobian.

The column-layout kernels :func:`_wrench_derivative`, :func:`_apply_mixer` and
:func:`_clip_columns` are also the plant of the closed loop (:mod:`.loop`).

Vehicle effects (docs/effects.md): when ``p`` carries an effect field (``motor_tau``, ``drag``,
``drag_quadratic``, ``angular_drag``, even a zero one), a ``wind=`` is given or
``inputs="wrench"``, the public functions below hand over to :mod:`.effects` (imported there, in
the function, since :mod:`.effects` builds on this module's kernels); otherwise they run the code
below unchanged."""

from __future__ import annotations

import numpy as np

from ._common import _batch_inputs, _rk4_step, _RunMatrices
from .params import _as_vehicle, _effects_given, hover_force

__all__ = [
    "rotation_matrix",
    "euler_rate_matrix",
    "clip_forces",
    "nl_derivative",
    "nl_derivative_wrench",
    "nl_rk4",
    "nl_propagate",
    "nl_jacobian",
]


def rotation_matrix(phi, theta, psi):
    """Body-to-world rotation ``R = Rz(psi) Ry(theta) Rx(phi)`` (ZYX Euler angles, NED).

    Parameters
    ----------
    phi, theta, psi : float or ndarray (N,)

    Returns
    -------
    R : (3, 3) or (N, 3, 3)
    """
    phi, theta, psi = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (phi, theta, psi)))
    o, z = np.ones_like(phi), np.zeros_like(phi)
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    Rx = np.stack([np.stack([o, z, z], -1), np.stack([z, cf, -sf], -1), np.stack([z, sf, cf], -1)], -2)
    Ry = np.stack([np.stack([ct, z, st], -1), np.stack([z, o, z], -1), np.stack([-st, z, ct], -1)], -2)
    Rz = np.stack([np.stack([cp, -sp, z], -1), np.stack([sp, cp, z], -1), np.stack([z, z, o], -1)], -2)
    return Rz @ Ry @ Rx


def euler_rate_matrix(phi, theta):
    """ZYX Euler-rate kinematics ``[phi', theta', psi'] = W(phi, theta) [p, q, r]``::

        W = [[1, sin(phi) tan(theta), cos(phi) tan(theta)],
             [0, cos(phi),            -sin(phi)          ],
             [0, sin(phi)/cos(theta), cos(phi)/cos(theta)]]

    Singular at ``cos(theta) = 0``: the entries then become huge (or inf); no check is made.

    Returns
    -------
    W : (3, 3) or (N, 3, 3)
    """
    phi, theta = np.broadcast_arrays(np.asarray(phi, dtype=float), np.asarray(theta, dtype=float))
    o, z = np.ones_like(phi), np.zeros_like(phi)
    sf, cf = np.sin(phi), np.cos(phi)
    tt, ct = np.tan(theta), np.cos(theta)
    return np.stack(
        [
            np.stack([o, sf * tt, cf * tt], -1),
            np.stack([z, cf, -sf], -1),
            np.stack([z, sf / ct, cf / ct], -1),
        ],
        -2,
    )


def clip_forces(p, F):
    """Clip rotor forces to ``[0, max_rotor_force]`` (upper bound only when it is set).

    Parameters
    ----------
    p : params (scalar or per-run ``max_rotor_force``)
    F : (..., 4)

    Returns
    -------
    F_clipped : same shape as ``F``
    """
    v = _as_vehicle(p)
    F = np.asarray(F, dtype=float)
    if F.ndim == 1:
        if v.n is not None:
            F = np.broadcast_to(F, (v.n, 4))
        else:
            return np.minimum(np.maximum(F, 0.0), v.fmax[0])
    fmax = v.fmax.reshape((-1,) + (1,) * (F.ndim - 1))  # per run along axis 0
    return np.minimum(np.maximum(F, 0.0), fmax)


# Internal layout: the batch kernels below hold states as COLUMNS, X with shape (12, N) (and
# forces (4, N)), so that every state component X[i] is a contiguous length-N row. The public
# functions take and return the documented (N, 12) / (N, T+1, 12) layout and transpose.


def _wrench_derivative(v, X, W):
    """Nonlinear derivative, column layout: X (12, N), W = [T, tau] (4, N) -> (12, N)."""
    m, g = v.mass, v.g
    Ix, Iy, Iz = v.inertia[:, 0], v.inertia[:, 1], v.inertia[:, 2]
    phi, theta, psi = X[6], X[7], X[8]
    p_, q_, r_ = X[9], X[10], X[11]
    thrust = W[0]

    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)

    dX = np.empty_like(X)
    # position: pos' = vel
    dX[0:3] = X[3:6]
    # velocity: vel' = [0, 0, g] + R [0, 0, -T] / m = [0, 0, g] - (R e3) T / m, where
    # R e3 (third column of Rz Ry Rx) = [cp st cf + sp sf, sp st cf - cp sf, ct cf]
    a = thrust / m
    dX[3] = -(cp * st * cf + sp * sf) * a
    dX[4] = -(sp * st * cf - cp * sf) * a
    dX[5] = g - (ct * cf) * a
    # Euler angles: [phi', theta', psi'] = W(phi, theta) [p, q, r]   (singular at ct = 0)
    dX[6] = p_ + (sf * q_ + cf * r_) * (st / ct)
    dX[7] = cf * q_ - sf * r_
    dX[8] = (sf * q_ + cf * r_) / ct
    # body rates: w' = I^-1 (tau - w x I w), with w x I w = [(Iz - Iy) q r, (Ix - Iz) r p, (Iy - Ix) p q]
    dX[9] = (W[1] - (Iz - Iy) * q_ * r_) / Ix
    dX[10] = (W[2] - (Ix - Iz) * r_ * p_) / Iy
    dX[11] = (W[3] - (Iy - Ix) * p_ * q_) / Iz
    return dX


def _apply_mixer(v, F):
    """Wrench [T, tau_x, tau_y, tau_z] = M F per run, column layout: F (4, N) -> (4, N)."""
    if getattr(v, "_mixer_cols", None) is None:
        v._mixer_cols = _RunMatrices(v.mixers())
    return v._mixer_cols @ F


def _clip_columns(v, F):
    """Clip forces in column layout F (4, N) to [0, fmax]; returns (F_clipped, saturated)."""
    F_c = np.minimum(np.maximum(F, 0.0), v.fmax)
    return F_c, (F < 0.0) | (F > v.fmax)


def _effects():
    """The :mod:`.effects` module (imported on first use: it imports this module)."""
    from . import effects

    return effects


def _batch2(a, width):
    a = np.asarray(a, dtype=float)
    single = a.ndim == 1
    return np.atleast_2d(a).reshape(-1, width), single


def nl_derivative_wrench(p, x, W, wind=None):
    """Nonlinear Newton-Euler derivative with wrench input ``W = [T, tau_x, tau_y, tau_z]``.

    ``T`` is the *total* thrust (not ``T - m g``). With ``R = Rz(psi) Ry(theta) Rx(phi)``::

        pos' = vel
        vel' = [0, 0, g] + R [0, 0, -T] / m
        [phi', theta', psi'] = W(phi, theta) [p, q, r]        (see euler_rate_matrix)
        omega' = I^-1 (tau - omega x I omega),  I = diag(Ix, Iy, Iz)

    Near ``cos(theta) = 0`` the result is huge / non-finite; it is returned as is (no warning).

    With effects (docs/effects.md): drag with ``v_rel = v - wind``; with ``motor_tau > 0`` the
    state has 16 values, the body feels ``M x[12:16]`` and ``F' = (M^-1 W - x[12:16]) / tau``.

    Parameters
    ----------
    p : params (scalar or per-run)
    x : (12,) or (N, 12); (16,) or (N, 16) with motors
    W : (4,) or (N, 4)
    wind : None, (3,) or (N, 3), the air velocity (NED, m/s)

    Returns
    -------
    xdot : (12|16,) or (N, 12|16) (a batch if ``x``, ``W``, ``wind`` or ``p`` is one)
    """
    if wind is not None or _effects_given(p):
        return _effects()._derivative(p, x, W, wind, wrench=True)
    v = _as_vehicle(p)
    x2, sx = _batch2(x, 12)
    W2, sw = _batch2(W, 4)
    n = max(x2.shape[0], W2.shape[0], v.n or 1)
    x2 = np.broadcast_to(x2, (n, 12))
    W2 = np.broadcast_to(W2, (n, 4))
    with np.errstate(all="ignore"):
        dx = _wrench_derivative(v, x2.T, W2.T).T
    return dx[0] if (sx and sw and v.n is None) else dx


def nl_derivative(p, x, F, wind=None):
    """Nonlinear derivative with rotor forces ``F`` (N, no clipping): ``W = M F`` then
    :func:`nl_derivative_wrench`.

    With effects (docs/effects.md): drag with ``v_rel = v - wind``; with ``motor_tau > 0`` the
    state has 16 values, ``F`` is the command, the body feels ``M x[12:16]`` and
    ``F' = (F - x[12:16]) / tau``.

    Parameters
    ----------
    p : params (scalar or per-run)
    x : (12,) or (N, 12); (16,) or (N, 16) with motors
    F : (4,) or (N, 4)
    wind : None, (3,) or (N, 3), the air velocity (NED, m/s)

    Returns
    -------
    xdot : (12|16,) or (N, 12|16)
    """
    if wind is not None or _effects_given(p):
        return _effects()._derivative(p, x, F, wind, wrench=False)
    v = _as_vehicle(p)
    F2, sf = _batch2(F, 4)
    W = _apply_mixer(v, F2.T).T
    if sf and v.n is None:
        W = W[0]
    return nl_derivative_wrench(v, x, W)


def _nl_setup(p, F, x0, steps):
    v = _as_vehicle(p)
    F, T = _batch_inputs(F, steps)
    x0 = np.asarray(x0, dtype=float)
    batch = x0.ndim == 2 or F.ndim == 3 or v.n is not None
    n = max(x0.shape[0] if x0.ndim == 2 else 1, F.shape[0] if F.ndim == 3 else 1, v.n or 1)
    X = np.broadcast_to(np.atleast_2d(x0), (n, 12)).T.copy()  # column layout (12, n)
    return v, F, T, X, n, batch


def _forces_at(F, k, n):
    """Forces of step k in column layout (4, n)."""
    Fk = F[:, k, :].T if F.ndim == 3 else F[k][:, None]
    return np.broadcast_to(Fk, (4, n))


def _nl_steps(v, F, T, X, n, h, out=None):
    """RK4 steps of the nonlinear model, forces clipped then held; column layout."""
    for k in range(T):
        F_c, _ = _clip_columns(v, _forces_at(F, k, n))
        W = _apply_mixer(v, F_c)
        X = _rk4_step(lambda s, W=W: _wrench_derivative(v, s, W), X, h)
        if out is not None:
            out[:, k + 1] = X.T
    return X


def nl_rk4(p, F, x0, dt, steps=None, wind=None, inputs="rotor"):
    """RK4 of the nonlinear model with rotor forces held over each step, clipped each step.

    Per step ``k``: ``Fc = clip_forces(p, F[k])``, ``W = M Fc`` (held), then one RK4 step of
    :func:`nl_derivative_wrench`. Vectorised over runs.

    With effects (docs/effects.md): drag, the wind of step k held over step k; with
    ``motor_tau > 0`` 16 states, the clipped command held and the produced forces
    ``F(t) = F_c + (F(0) - F_c) exp(-t / tau)`` at the stage times ``0, dt/2, dt/2, dt``, the step
    ending with ``F(dt)``; the produced forces start at ``x0[12:16]`` or (12-column ``x0``) at
    ``m g / 4``. ``inputs="wrench"``: ``F`` is ``[T, tau_x, tau_y, tau_z]``, used as given
    (no clipping; with motors the rotor command is ``M^-1 w``).

    Parameters
    ----------
    p : params (scalar or per-run)
    F : (T, 4) shared, (N, T, 4) per run, or (4,) constant with ``steps=T``
    x0 : (12,) or (N, 12); with motors also (16,) or (N, 16)
    dt : float
    wind : None, (3,) constant, (T, 3) shared or (N, T, 3) per run (NED air velocity, m/s)
    inputs : "rotor" (default) or "wrench"

    Returns
    -------
    x : (T+1, 12|16), or (N, T+1, 12|16) if any of ``F``, ``x0``, ``p``, ``wind`` is a batch.
    """
    if wind is not None or inputs != "rotor" or _effects_given(p) or np.shape(x0)[-1:] == (16,):
        return _effects()._propagate(p, F, x0, dt, steps, wind, inputs, keep=True)
    v, F, T, X, n, batch = _nl_setup(p, F, x0, steps)
    out = np.empty((n, T + 1, 12))
    out[:, 0] = X.T
    with np.errstate(all="ignore"):
        _nl_steps(v, F, T, X, n, float(dt), out)
    return out if batch else out[0]


def nl_propagate(p, F, x0, dt, steps=None, wind=None, inputs="rotor"):
    """Final states only of :func:`nl_rk4` (memory O(N)); the benchmark's vectorised NumPy
    reference (N = 10,000, T = 1000). Effects, ``wind`` and ``inputs`` as :func:`nl_rk4`.

    Returns
    -------
    x_T : (12|16,) or (N, 12|16)
    """
    if wind is not None or inputs != "rotor" or _effects_given(p) or np.shape(x0)[-1:] == (16,):
        return _effects()._propagate(p, F, x0, dt, steps, wind, inputs, keep=False)
    v, F, T, X, n, batch = _nl_setup(p, F, x0, steps)
    with np.errstate(all="ignore"):
        X = _nl_steps(v, F, T, X, n, float(dt))
    return X.T.copy() if batch else X[:, 0].copy()


def nl_jacobian(p, x_eq=None, F_eq=None, eps=1e-6, wind=None, inputs="rotor"):
    """Central-difference Jacobians of :func:`nl_derivative` (no clipping).

    ``A[:, j] = (f(x + eps_j e_j, F) - f(x - eps_j e_j, F)) / (2 eps_j)`` with
    ``eps_j = eps * max(1, |x_j|)``; likewise ``B`` with respect to ``F``.
    Defaults: hover at the origin, ``x_eq = 0``, ``F_eq = m g / 4`` each.
    Accuracy O(eps^2) truncation plus O(1e-16 / eps) rounding (about 1e-9 relative).

    With effects (docs/effects.md), of the effects derivative at any state: drag (with the air
    velocity ``wind`` (3,) if given); with motors 16 states, ``x_eq`` (16,) or (12,) (then the
    produced forces at the command), default hover with ``x_eq[12:16] = F_eq``.
    ``inputs="wrench"``: ``B`` with respect to ``W = [T, tau]`` of :func:`nl_derivative_wrench`,
    ``F_eq`` then the wrench (default ``[m g, 0, 0, 0]``).

    Returns
    -------
    A : (12, 12), B : (12, 4); with motors (16, 16), (16, 4)
    """
    if wind is not None or inputs != "rotor" or _effects_given(p):
        return _effects()._jacobian(p, x_eq, F_eq, eps, wind, inputs)
    x_eq = np.zeros(12) if x_eq is None else np.asarray(x_eq, dtype=float)
    F_eq = np.full(4, hover_force(p)) if F_eq is None else np.asarray(F_eq, dtype=float)
    A = np.empty((12, 12))
    B = np.empty((12, 4))
    for j in range(12):
        e = np.zeros(12)
        e[j] = eps * max(1.0, abs(x_eq[j]))
        A[:, j] = (nl_derivative(p, x_eq + e, F_eq) - nl_derivative(p, x_eq - e, F_eq)) / (2 * e[j])
    for j in range(4):
        e = np.zeros(4)
        e[j] = eps * max(1.0, abs(F_eq[j]))
        B[:, j] = (nl_derivative(p, x_eq, F_eq + e) - nl_derivative(p, x_eq, F_eq - e)) / (2 * e[j])
    return A, B
