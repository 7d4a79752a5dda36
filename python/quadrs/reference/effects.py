"""Vehicle effects (``docs/effects.md``): rotor lag (16 states), rotor and parasitic drag, angular
damping, and the wind (mean, "1 - cos" gusts, Dryden turbulence).

Written from the equations of the spec. Everything here is reached from the public functions of
:mod:`.nonlinear`, :mod:`.loop` and :mod:`.mc` when an effect field is given in ``p`` (even a
zero one) or a ``wind=`` argument is given; without them those functions never come here.

Parameters (read from ``p`` like the others, attribute or mapping key; absent means off):
``motor_tau`` [s] (0: instant rotors), ``drag = (kx, ky, kz)`` [N s/m], ``drag_quadratic = c``
[kg/m], ``angular_drag = (kp, kq, kr)`` [N m s/rad]; per run ``motor_tau (N,)``,
``drag (N, 3)``, ``drag_quadratic (N,)``, ``angular_drag (N, 3)``.

Physics (world frame NED, ``v_rel = v - v_wind``, ``R`` body to world)::

    F_drag = -R diag(k) R^T v_rel - c |v_rel| v_rel              (world, N)
    tau_drag = -diag(k_w) omega                                   (body, N m)
    v' = g e3 - (T/m) R e3 + F_drag / m,   omega' = I^-1 (tau + tau_drag - omega x I omega)

Linear 6DOF plant (R = I, linear terms only): ``v' += -diag(k) v_rel / m``,
``(phi'', theta'', psi'') += -k_w * (phi', theta', psi') / I``.

Motors: with ``motor_tau = tau > 0`` the state has 16 columns, ``x[12:16]`` the produced rotor
forces. Over a step the command ``F_c`` (clipped, or ``M^-1 w`` unclipped for wrench inputs) is
held and ``F(t) = F_c + (F(0) - F_c) exp(-t / tau)`` exactly; the RK4 stages use ``M F(t)`` at
``t = 0, dt/2, dt/2, dt``, and the step ends with ``F(dt)``. Where a run's ``motor_tau`` is 0
(per-run arrays mixing lagging and instant rotors) its produced force is ``F_c`` at every stage.

Wind: an array of air velocities per plant step, ``(T, 3)`` shared or ``(N, T, 3)`` per run
(a ``(3,)`` constant is also accepted), held over each step; :func:`wind_series` builds one.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Mapping

import numpy as np
from scipy.linalg import expm

from ._common import _batch_inputs, _rk4_step, _RunMatrices
from .nonlinear import _apply_mixer, _batch2, _clip_columns, _forces_at, _wrench_derivative
from .params import _as_vehicle

__all__ = [
    "KNOT",
    "FOOT",
    "INTENSITY_W20_KNOTS",
    "drag_wrench",
    "linear_drag",
    "motor_response",
    "gust_velocity",
    "dryden_low_altitude",
    "dryden_psd",
    "DrydenFilter",
    "dryden_filter",
    "dryden_turbulence",
    "wind_series",
]

#: One knot and one foot in SI units (exact).
KNOT = 1852.0 / 3600.0
FOOT = 0.3048
#: ``intensity=`` names and their wind speed at 20 ft, in knots.
INTENSITY_W20_KNOTS = {"light": 15.0, "moderate": 30.0, "severe": 45.0}


# ---------------------------------------------------------------------------------------------
# Column-layout kernels (states (n_s, N), forces (4, N), wind (3, N or 1))
# ---------------------------------------------------------------------------------------------


def _rotation_columns(X):
    """Entries of R = Rz(psi) Ry(theta) Rx(phi) per run: an array (3, 3, N) from X[6:9]."""
    phi, theta, psi = X[6], X[7], X[8]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    return np.array(
        [
            [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
            [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
            [-st, ct * sf, ct * cf],
        ]
    )


def _air_velocity(X, vw):
    """v_rel = v - v_wind, (3, N)."""
    return X[3:6] if vw is None else X[3:6] - vw


def _drag_columns(v, X, vw):
    """Drag force (world, (3, N)) and torque (body, (3, N)) of the rigid body, column layout."""
    R = _rotation_columns(X)
    vr = _air_velocity(X, vw)
    body = np.einsum("jin,jn->in", R, vr)  # R^T v_rel: the body-frame air velocity
    F = -np.einsum("ijn,jn->in", R, v.drag.T * body)  # -R diag(k) R^T v_rel
    speed = np.sqrt(vr[0] * vr[0] + vr[1] * vr[1] + vr[2] * vr[2])
    F = F - (v.drag_quadratic * speed) * vr  # -c |v_rel| v_rel
    tau = -v.angular_drag.T * X[9:12]
    return F, tau


def _effects_derivative(v, X, W, vw):
    """Derivative of the 12 rigid-body states with drag: X (12, N), W = M F_produced (4, N)."""
    F_drag, tau_drag = _drag_columns(v, X, vw)
    W = np.broadcast_to(W, (4, X.shape[1]))
    Wd = np.concatenate([W[0:1], W[1:4] + tau_drag])  # omega' = I^-1 (tau + tau_drag - w x I w)
    dX = _wrench_derivative(v, X, Wd)
    dX[3:6] += F_drag / v.mass  # v' = g e3 - (T/m) R e3 + F_drag / m
    return dX


def _linear_drag_columns(v, X, vw):
    """Linear-plant drag terms: (-diag(k) v_rel / m (3, N), -k_w * rates / I (3, N))."""
    dv = -(v.drag.T * _air_velocity(X, vw)) / v.mass
    dw = -(v.angular_drag.T * X[9:12]) / v.inertia.T
    return dv, dw


def _mixer_inverse(v):
    """M^-1 per run as :class:`_RunMatrices` (cached on the vehicle)."""
    if getattr(v, "_mixer_inv_cols", None) is None:
        v._mixer_inv_cols = _RunMatrices(np.linalg.inv(v.mixers()))
    return v._mixer_inv_cols


def _decay(v, t):
    """exp(-t / tau) per run, (N or 1,); 0 where tau = 0 (instant rotors)."""
    on = v.motor_tau > 0.0
    return np.where(on, np.exp(-t / np.where(on, v.motor_tau, 1.0)), 0.0)


def _motor_stage_forces(v, F0, Fc, h):
    """Produced forces at t = 0, h/2, h of a step with F_c held: three (4, N) arrays."""
    on = v.motor_tau > 0.0
    F_start = np.where(on, F0, Fc)
    F_half = Fc + (F0 - Fc) * _decay(v, h / 2.0)
    F_end = Fc + (F0 - Fc) * _decay(v, h)
    return F_start, F_half, F_end


def _rk4_step_timed(f, x, h, u0, u_half, u1):
    """Classic RK4 of x' = f(x, u(t)) with u known at the stage times 0, h/2, h/2, h."""
    k1 = f(x, u0)
    k2 = f(x + (h / 2.0) * k1, u_half)
    k3 = f(x + (h / 2.0) * k2, u_half)
    k4 = f(x + h * k3, u1)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _effects_step(v, X, cmd, vw, h, wrench=False):
    """One plant step of the nonlinear model with effects, column layout.

    X (12 or 16, N); cmd (4, N) the held command: clipped rotor forces, or a wrench
    ``[T, tau_x, tau_y, tau_z]`` when ``wrench`` (used as given without motors, ``M^-1 w`` as
    the rotor command with motors); vw (3, N or 1) or None, held over the step."""
    if not v.motors:
        W = cmd if wrench else _apply_mixer(v, cmd)
        return _rk4_step(lambda s: _effects_derivative(v, s, W, vw), X, h)
    Fc = _mixer_inverse(v) @ cmd if wrench else cmd
    F_start, F_half, F_end = _motor_stage_forces(v, X[12:16], Fc, h)
    W0, Wh, W1 = (_apply_mixer(v, F) for F in (F_start, F_half, F_end))
    X12 = _rk4_step_timed(lambda s, W: _effects_derivative(v, s, W, vw), X[:12], h, W0, Wh, W1)
    return np.concatenate([X12, np.broadcast_to(F_end, (4, X.shape[1]))])


def _wind_steps(wind, steps, name="wind"):
    """A wind argument as None or (N or 1, T or 1, 3), and whether it is per run (3-D)."""
    if wind is None:
        return None, False
    w = np.asarray(wind, dtype=float)
    if w.shape[-1:] != (3,):
        raise ValueError(f"{name}: last axis must have length 3 (north, east, down), got shape {w.shape}")
    if w.ndim == 1:
        return w.reshape(1, 1, 3), False
    if w.ndim == 2:
        if w.shape[0] != steps:
            raise ValueError(f"{name}: a 2-D wind is a series per step and needs {steps} rows, got {w.shape[0]}")
        return w[None], False
    if w.ndim == 3:
        if w.shape[1] not in (1, steps):
            raise ValueError(f"{name}: axis 1 must have length 1 or {steps}, got {w.shape[1]}")
        return w, True
    raise ValueError(f"{name}: bad shape {w.shape}")


def _wind_at(W, k):
    """Wind of step k, (3, N or 1), or None."""
    if W is None:
        return None
    return W[:, k if W.shape[1] > 1 else 0, :].T


def _hover_columns(v, n):
    """Each vehicle's own hover force m g / 4 per rotor, (4, n)."""
    return np.broadcast_to(v.mass * v.g / 4.0, (4, n)).copy()


# ---------------------------------------------------------------------------------------------
# Public pieces: drag, motor response
# ---------------------------------------------------------------------------------------------


def _single_or_batch(x, width_ok, wind, v):
    x = np.asarray(x, dtype=float)
    if x.shape[-1] not in width_ok:
        raise ValueError(f"x: last axis must have length {' or '.join(map(str, width_ok))}, got {x.shape}")
    x2 = np.atleast_2d(x)
    w = None if wind is None else np.atleast_2d(np.asarray(wind, dtype=float))
    if w is not None and w.shape[-1] != 3:
        raise ValueError(f"wind: must be (3,) or (N, 3), got shape {np.shape(wind)}")
    n = max(x2.shape[0], 1 if w is None else w.shape[0], v.n or 1)
    single = x.ndim == 1 and (wind is None or np.ndim(wind) == 1) and v.n is None
    return np.broadcast_to(x2, (n, x2.shape[1])), w, n, single


def drag_wrench(p, x, wind=None):
    """Drag force and torque of the rigid body (nonlinear form).

    ``F_drag = -R diag(k) R^T v_rel - c |v_rel| v_rel`` (world frame, N) and
    ``tau_drag = -diag(k_w) omega`` (body frame, N m), ``v_rel = v - wind``.

    Parameters
    ----------
    p : params (scalar or per-run; effect fields absent mean 0)
    x : (12,), (16,), (N, 12) or (N, 16) (only x[3:12] are used)
    wind : None, (3,) or (N, 3) air velocity (NED, m/s)

    Returns
    -------
    F_drag : (3,) or (N, 3);  tau_drag : (3,) or (N, 3)
    """
    v = _as_vehicle(p)
    x2, w, n, single = _single_or_batch(x, (12, 16), wind, v)
    with np.errstate(all="ignore"):
        F, tau = _drag_columns(v, x2.T, None if w is None else w.T)
    F, tau = np.broadcast_to(F, (3, n)).T.copy(), np.broadcast_to(tau, (3, n)).T.copy()
    return (F[0], tau[0]) if single else (F, tau)


def linear_drag(p, x, wind=None):
    """Drag terms of the linear 6DOF plant: ``(-diag(k) (v - wind) / m, -k_w * rates / I)``.

    These are added to the velocity rows 3..5 and the Euler-rate rows 9..11 of ``x' = A x + B u``
    (the quadratic drag has a zero Jacobian at zero air speed and is not in the linear plant).

    Parameters
    ----------
    p : params; x : (12,), (16,), (N, 12) or (N, 16); wind : None, (3,) or (N, 3)

    Returns
    -------
    dv : (3,) or (N, 3) [m/s^2];  drates : (3,) or (N, 3) [rad/s^2]
    """
    v = _as_vehicle(p)
    x2, w, n, single = _single_or_batch(x, (12, 16), wind, v)
    dv, dw = _linear_drag_columns(v, x2.T, None if w is None else w.T)
    dv, dw = np.broadcast_to(dv, (3, n)).T.copy(), np.broadcast_to(dw, (3, n)).T.copy()
    return (dv[0], dw[0]) if single else (dv, dw)


def motor_response(F0, F_c, t, tau):
    """Produced rotor force of a first-order motor with the command held:
    ``F(t) = F_c + (F0 - F_c) exp(-t / tau)`` (``F_c`` for ``tau = 0``).

    Parameters
    ----------
    F0, F_c : array_like (..., 4) (or broadcastable); t : float or array; tau : float >= 0

    Returns
    -------
    F : ndarray, the broadcast shape
    """
    F0 = np.asarray(F0, dtype=float)
    F_c = np.asarray(F_c, dtype=float)
    t = np.asarray(t, dtype=float)
    if tau == 0:
        return np.broadcast_to(F_c, np.broadcast_shapes(F0.shape, F_c.shape, t.shape)).copy()
    return F_c + (F0 - F_c) * np.exp(-t / float(tau))


# ---------------------------------------------------------------------------------------------
# Effects versions of the nonlinear functions (called from .nonlinear)
# ---------------------------------------------------------------------------------------------


def _derivative(p, x, u, wind=None, wrench=False):
    """nl_derivative / nl_derivative_wrench with effects (see their docstrings)."""
    v = _as_vehicle(p)
    x = np.asarray(x, dtype=float)
    ns = x.shape[-1]
    if ns not in (12, 16):
        raise ValueError(f"x: last axis must have length 12 or 16, got {x.shape}")
    if ns == 16 and not np.all(v.motor_tau > 0.0):
        raise ValueError("x: 16 states (the produced rotor forces) need motor_tau > 0 (in every run)")
    if ns == 12 and v.motors:
        raise ValueError("x: with motor_tau > 0 the state has 16 values (x[12:16] the produced rotor forces)")
    x2, sx = _batch2(x, ns)
    u2, su = _batch2(u, 4)
    w = None if wind is None else np.asarray(wind, dtype=float)
    if w is not None and (w.shape[-1:] != (3,) or w.ndim > 2):
        raise ValueError(f"wind: must be (3,) or (N, 3), got shape {w.shape}")
    w2 = None if w is None else np.atleast_2d(w)
    n = max(x2.shape[0], u2.shape[0], v.n or 1, 1 if w2 is None else w2.shape[0])
    X = np.broadcast_to(x2, (n, ns)).T
    U = np.broadcast_to(u2, (n, 4)).T
    vw = None if w2 is None else np.broadcast_to(w2, (n, 3)).T
    with np.errstate(all="ignore"):
        if ns == 16:
            Fp = X[12:16]
            Fc = _mixer_inverse(v) @ U if wrench else U
            dX = np.empty((16, n))
            dX[:12] = _effects_derivative(v, X[:12], _apply_mixer(v, Fp), vw)
            dX[12:16] = (Fc - Fp) / v.motor_tau  # F' = (F_c - F) / tau
        else:
            W = U if wrench else _apply_mixer(v, U)
            dX = _effects_derivative(v, X, W, vw)
    dX = dX.T
    single = sx and su and (w is None or w.ndim == 1) and v.n is None
    return dX[0] if single else dX


def _propagate(p, F, x0, dt, steps, wind, inputs, keep):
    """nl_rk4 (keep=True) / nl_propagate (keep=False) with effects."""
    if inputs not in ("rotor", "wrench"):
        raise ValueError(f"inputs: must be 'rotor' or 'wrench', got {inputs!r}")
    wrench = inputs == "wrench"
    v = _as_vehicle(p)
    F, T = _batch_inputs(F, steps)
    x0 = np.asarray(x0, dtype=float)
    width = x0.shape[-1]
    if width not in (12, 16):
        raise ValueError(f"x0: last axis must have length 12 or 16, got {x0.shape}")
    if width == 16 and not v.motors:
        raise ValueError("x0: 16 states (with rotor forces) need motor_tau > 0")
    ns = 16 if v.motors else 12
    Wd, wind_batch = _wind_steps(wind, T)
    cands = [x0.shape[0] if x0.ndim == 2 else 1, F.shape[0] if F.ndim == 3 else 1, v.n or 1,
             1 if Wd is None else Wd.shape[0]]
    n = max(cands)
    if any(c not in (1, n) for c in cands):
        raise ValueError(f"x0: inconsistent numbers of runs {cands} (x0, F, p, wind)")
    batch = x0.ndim == 2 or F.ndim == 3 or v.n is not None or wind_batch
    x02 = np.broadcast_to(np.atleast_2d(x0), (n, width))
    X = np.empty((ns, n))
    X[:12] = x02[:, :12].T
    if ns == 16:
        X[12:16] = x02[:, 12:16].T if width == 16 else _hover_columns(v, n)
    h = float(dt)
    out = None
    if keep:
        out = np.empty((n, T + 1, ns))
        out[:, 0] = X.T
    with np.errstate(all="ignore"):
        for k in range(T):
            cmd = _forces_at(F, k, n)
            if not wrench:
                cmd, _ = _clip_columns(v, cmd)
            X = _effects_step(v, X, cmd, _wind_at(Wd, k), h, wrench)
            if keep:
                out[:, k + 1] = X.T
    if keep:
        return out if batch else out[0]
    return X.T.copy() if batch else X[:, 0].copy()


def _jacobian(p, x_eq, F_eq, eps, wind, inputs):
    """nl_jacobian with effects (see its docstring)."""
    if inputs not in ("rotor", "wrench"):
        raise ValueError(f"inputs: must be 'rotor' or 'wrench', got {inputs!r}")
    wrench = inputs == "wrench"
    v = _as_vehicle(p)
    if v.n is not None:
        raise ValueError("p: nl_jacobian needs scalar parameters")
    m_g = float(v.mass[0] * v.g[0])
    if F_eq is None:
        u_eq = np.array([m_g, 0.0, 0.0, 0.0]) if wrench else np.full(4, m_g / 4.0)
    else:
        u_eq = np.asarray(F_eq, dtype=float).reshape(4)
    rotor_eq = np.linalg.inv(v.mixers()[0]) @ u_eq if wrench else u_eq
    ns = 16 if v.motors else 12
    if x_eq is None:
        x_eq = np.zeros(ns)
        if ns == 16:
            x_eq[12:16] = rotor_eq
    else:
        x_eq = np.asarray(x_eq, dtype=float)
        if ns == 16 and x_eq.shape == (12,):
            x_eq = np.concatenate([x_eq, rotor_eq])
        if x_eq.shape != (ns,):
            raise ValueError(f"x_eq: must have {ns} values, got shape {x_eq.shape}")

    def f(x, u):
        return _derivative(v, x, u, wind, wrench)

    A = np.empty((ns, ns))
    B = np.empty((ns, 4))
    for j in range(ns):
        e = np.zeros(ns)
        e[j] = eps * max(1.0, abs(x_eq[j]))
        A[:, j] = (f(x_eq + e, u_eq) - f(x_eq - e, u_eq)) / (2 * e[j])
    for j in range(4):
        e = np.zeros(4)
        e[j] = eps * max(1.0, abs(u_eq[j]))
        B[:, j] = (f(x_eq, u_eq + e) - f(x_eq, u_eq - e)) / (2 * e[j])
    return A, B


# ---------------------------------------------------------------------------------------------
# Wind: gusts, Dryden turbulence, the wind series
# ---------------------------------------------------------------------------------------------


def _field(obj, name):
    return obj[name] if isinstance(obj, Mapping) else getattr(obj, name)


def gust_velocity(t, gusts):
    """Sum of "1 - cos" gusts at the times ``t``.

    For ``start <= t <= start + length``:
    ``v = amplitude * d_hat * (1 - cos(2 pi (t - start) / length)) / 2``, ``d_hat`` the unit
    vector of ``direction``; zero outside.

    Parameters
    ----------
    t : float or (T,) times [s]
    gusts : sequence of mappings or objects with ``amplitude`` [m/s], ``direction`` (3,) (NED,
        any nonzero length), ``start`` [s], ``length`` [s] (> 0)

    Returns
    -------
    v : (T, 3) (or (3,) for a scalar ``t``)
    """
    t = np.asarray(t, dtype=float)
    tt = np.atleast_1d(t)
    out = np.zeros((tt.shape[0], 3))
    for i, gust in enumerate(gusts):
        amp = float(_field(gust, "amplitude"))
        d = np.asarray(_field(gust, "direction"), dtype=float).reshape(3)
        start = float(_field(gust, "start"))
        length = float(_field(gust, "length"))
        nd = np.linalg.norm(d)
        if not nd > 0:
            raise ValueError(f"gusts[{i}].direction: must be a nonzero vector")
        if not length > 0:
            raise ValueError(f"gusts[{i}].length: must be > 0")
        inside = (tt >= start) & (tt <= start + length)
        shape = np.where(inside, 0.5 * (1.0 - np.cos(2.0 * np.pi * (tt - start) / length)), 0.0)
        out += (amp * shape)[:, None] * (d / nd)[None, :]
    return out[0] if t.ndim == 0 else out


def dryden_low_altitude(w20, altitude):
    """MIL-F-8785C / MIL-HDBK-1797 low-altitude Dryden intensities and scale lengths.

    With ``h`` the altitude in feet clamped to [10, 1000]::

        L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2          (ft, returned in m)
        sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

    Parameters
    ----------
    w20 : float, wind speed at 20 ft [m/s]
    altitude : float [m]

    Returns
    -------
    sigma : (3,) ``(sigma_u, sigma_v, sigma_w)`` [m/s];  length : (3,) ``(L_u, L_v, L_w)`` [m]
    """
    h = min(max(float(altitude) / FOOT, 10.0), 1000.0)
    base = 0.177 + 0.000823 * h
    L_uv = h / base ** 1.2
    s_w = 0.1 * float(w20)
    s_uv = s_w / base ** 0.4
    return np.array([s_uv, s_uv, s_w]), np.array([L_uv, L_uv, h]) * FOOT


def dryden_psd(omega, sigma, length, airspeed):
    """One-sided Dryden power spectral densities per rad/s (each integrates to sigma^2 over
    omega in [0, inf))::

        Phi_u = sigma_u^2 (2 L_u / (pi V)) / (1 + (L_u w / V)^2)
        Phi_v = sigma_v^2 (L_v / (pi V)) (1 + 3 (L_v w / V)^2) / (1 + (L_v w / V)^2)^2   (Phi_w alike)

    Parameters
    ----------
    omega : float or array [rad/s]; sigma : (3,) [m/s]; length : (3,) [m]; airspeed : float [m/s]

    Returns
    -------
    psd : (3,) + omega.shape, rows ``(Phi_u, Phi_v, Phi_w)`` [(m/s)^2 / (rad/s)]
    """
    w = np.asarray(omega, dtype=float)
    su, sv, sw = np.asarray(sigma, dtype=float).reshape(3)
    Lu, Lv, Lw = np.asarray(length, dtype=float).reshape(3)
    V = float(airspeed)

    def lateral(s, L):
        x2 = (L * w / V) ** 2
        return s * s * (L / (np.pi * V)) * (1.0 + 3.0 * x2) / (1.0 + x2) ** 2

    phi_u = su * su * (2.0 * Lu / (np.pi * V)) / (1.0 + (Lu * w / V) ** 2)
    return np.stack([phi_u, lateral(sv, Lv), lateral(sw, Lw)])


DrydenFilter = namedtuple("DrydenFilter", ["Ad", "Ld", "Linf", "C", "a"])
DrydenFilter.__doc__ = """The exactly discretized Dryden shaping filters, one 5-state system
(block diagonal: u (1 state), v (2), w (2)), states in the order of the normals (u, v1, v2, w1, w2).

Ad : (5, 5) ``e^(A dt)``
Ld : (5, 5) lower Cholesky factor of ``Q = int_0^dt e^(As) B B^T e^(A^T s) ds``
Linf : (5, 5) lower Cholesky factor of the stationary covariance
    ``diag(1/(2 a_u), 1/(4 a_v^3), 1/(4 a_v), 1/(4 a_w^3), 1/(4 a_w))``
C : (3, 5) outputs (u, v, w): ``u = sigma_u sqrt(2 a_u) x``, ``v = (sigma_v / sqrt(a_v)) (a_v^2 x1 + sqrt(3) a_v x2)``
a : (3,) ``V / L`` of (u, v, w) [1/s]
"""


def _van_loan(A, B, dt):
    """(e^(A dt), int_0^dt e^(As) B B^T e^(A^T s) ds) by Van Loan's augmented exponential.

    The augmented matrix holds ``-A``, whose exponential grows like ``e^(|A| dt)``: for a long
    step (``|A| dt > 1/2``) the exponential is taken over ``h = dt / 2^j`` and the step doubled
    ``j`` times, ``Q(2h) = Ad(h) Q(h) Ad(h)^T + Q(h)``, ``Ad(2h) = Ad(h)^2`` (exact, and a sum of
    positive semi-definite terms, so without cancellation)."""
    n = A.shape[0]
    j = 0
    scale = np.max(np.abs(A)) * dt
    while scale / 2.0 ** j > 0.5:
        j += 1
    h = dt / 2.0 ** j
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = B @ B.T
    M[n:, n:] = A.T
    E = expm(M * h)
    Ad = E[n:, n:].T
    Q = Ad @ E[:n, n:]
    Q = 0.5 * (Q + Q.T)
    for _ in range(j):
        Q = Ad @ Q @ Ad.T + Q
        Ad = Ad @ Ad
    return Ad, 0.5 * (Q + Q.T)


def dryden_filter(sigma, length, airspeed, dt):
    """Exact discretization of the Dryden shaping filters for the step ``dt``.

    Continuous filters driven by unit-intensity white noise, ``a = V / L`` of the component::

        u:    x' = -a x + eta,                             u = sigma_u sqrt(2a) x
        v, w: x' = [[0, 1], [-a^2, -2a]] x + [0, 1]^T eta,  v = (sigma / sqrt(a)) (a^2 x1 + sqrt(3) a x2)

    discretized ``x_{k+1} = Ad x_k + Ld z_{k+1}`` with Van Loan's method (``scipy.linalg.expm``;
    long steps ``a dt > 1/2`` by exact step doubling) and started at ``x_0 = Linf z_0``.

    Parameters
    ----------
    sigma : (3,) [m/s]; length : (3,) [m]; airspeed : float > 0 [m/s]; dt : float > 0 [s]

    Returns
    -------
    DrydenFilter
    """
    sigma = np.asarray(sigma, dtype=float).reshape(3)
    length = np.asarray(length, dtype=float).reshape(3)
    V = float(airspeed)
    if not V > 0:
        raise ValueError(f"airspeed: must be > 0, got {V}")
    if not np.all(length > 0):
        raise ValueError(f"length: must be > 0, got {length}")
    if not np.all(sigma >= 0):
        raise ValueError(f"sigma: must be >= 0, got {sigma}")
    a = V / length
    Ad = np.zeros((5, 5))
    Ld = np.zeros((5, 5))
    Linf = np.zeros((5, 5))
    C = np.zeros((3, 5))
    # u: first order
    Au = np.array([[-a[0]]])
    Ad_u, Q_u = _van_loan(Au, np.array([[1.0]]), dt)
    Ad[0, 0] = Ad_u[0, 0]
    Ld[0, 0] = np.sqrt(Q_u[0, 0])
    Linf[0, 0] = np.sqrt(1.0 / (2.0 * a[0]))
    C[0, 0] = sigma[0] * np.sqrt(2.0 * a[0])
    # v, w: second order
    for comp, i in ((1, 1), (2, 3)):
        ai = a[comp]
        A2 = np.array([[0.0, 1.0], [-ai * ai, -2.0 * ai]])
        Ad2, Q2 = _van_loan(A2, np.array([[0.0], [1.0]]), dt)
        Ad[i:i + 2, i:i + 2] = Ad2
        Ld[i:i + 2, i:i + 2] = np.linalg.cholesky(Q2)
        Linf[i, i] = np.sqrt(1.0 / (4.0 * ai ** 3))
        Linf[i + 1, i + 1] = np.sqrt(1.0 / (4.0 * ai))
        C[comp, i] = sigma[comp] / np.sqrt(ai) * ai * ai
        C[comp, i + 1] = sigma[comp] / np.sqrt(ai) * np.sqrt(3.0) * ai
    return DrydenFilter(Ad, Ld, Linf, C, a)


def dryden_turbulence(dt, steps, normals, sigma, length, airspeed):
    """Dryden turbulence in the wind frame, ``(u, v, w)`` at ``t_k = k dt``, ``k = 0 .. T-1``.

    ``x_0 = Linf z[0]``, ``x_{k+1} = Ad x_k + Ld z[k+1]``, output ``C x_k`` (see
    :func:`dryden_filter`). Vectorised over runs.

    Parameters
    ----------
    dt : float; steps : int T
    normals : (T+1, 5) or (N, T+1, 5) standard normals, columns (u, v1, v2, w1, w2)
    sigma, length : (3,); airspeed : float > 0

    Returns
    -------
    uvw : (T, 3) or (N, T, 3)
    """
    T = int(steps)
    z = np.asarray(normals, dtype=float)
    if z.ndim not in (2, 3) or z.shape[-2:] != (T + 1, 5):
        raise ValueError(f"normals: must be ({T + 1}, 5) or (N, {T + 1}, 5) (steps + 1 rows), got {z.shape}")
    single = z.ndim == 2
    z = z[None] if single else z
    f = dryden_filter(sigma, length, airspeed, dt)
    AdT, LdT, CT = f.Ad.T, f.Ld.T, f.C.T
    out = np.empty((z.shape[0], T, 3))
    x = z[:, 0] @ f.Linf.T  # (N, 5), stationary start
    for k in range(T):
        if k > 0:
            x = x @ AdT + z[:, k] @ LdT
        out[:, k] = x @ CT
    return out[0] if single else out


def _turbulence_parameters(w20, altitude, intensity, sigma, length):
    """(sigma (3,), length (3,)) from exactly one of: w20 + altitude, intensity + altitude,
    sigma + length."""
    given = [name for name, val in (("w20", w20), ("intensity", intensity), ("sigma", sigma)) if val is not None]
    if len(given) != 1:
        raise ValueError(f"turbulence: give exactly one of w20, intensity, sigma (got {given or 'none'})")
    if sigma is not None:
        if length is None:
            raise ValueError("length: sigma=... needs length=(Lu, Lv, Lw) [m]")
        if altitude is not None:
            raise ValueError("altitude: not used with sigma=... and length=...")
        return np.asarray(sigma, dtype=float).reshape(3), np.asarray(length, dtype=float).reshape(3)
    if length is not None:
        raise ValueError("length: only with sigma=...")
    if altitude is None:
        raise ValueError(f"altitude: {given[0]}=... needs the altitude [m]")
    if intensity is not None:
        if intensity not in INTENSITY_W20_KNOTS:
            raise ValueError(f"intensity: must be one of {sorted(INTENSITY_W20_KNOTS)}, got {intensity!r}")
        w20 = INTENSITY_W20_KNOTS[intensity] * KNOT
    return dryden_low_altitude(w20, altitude)


def wind_series(dt, steps, mean=(0.0, 0.0, 0.0), gusts=(), normals=None, *, w20=None, altitude=None,
                intensity=None, sigma=None, length=None, airspeed=None):
    """The wind velocity per plant step: ``v_wind(t_k) = mean + sum gusts(t_k) + turbulence(t_k)``,
    ``t_k = k dt``, ``k = 0 .. T-1`` (held over step k by the plants).

    Turbulence (Dryden, low altitude) is on when ``normals`` is given, with exactly one of
    ``w20=`` [m/s] + ``altitude=`` [m], ``intensity="light" | "moderate" | "severe"``
    (W20 = 15, 30, 45 knots) + ``altitude=``, or ``sigma=(su, sv, sw)`` [m/s] +
    ``length=(Lu, Lv, Lw)`` [m]. ``airspeed`` [m/s] defaults to ``|mean|`` (then > 0 needed).
    Its components (u, v, w) are in the wind frame: u along the heading
    ``chi = atan2(mean_E, mean_N)`` of the mean wind (north if it has no horizontal part), v
    horizontal to its right, w down: ``north = u cos chi - v sin chi``,
    ``east = u sin chi + v cos chi``, ``down = w``.

    Parameters
    ----------
    dt : float; steps : int T
    mean : (3,) NED [m/s]
    gusts : sequence of gusts (see :func:`gust_velocity`)
    normals : None, (T+1, 5) or (N, T+1, 5) standard normals (u, v1, v2, w1, w2): row 0 starts
        the filters from their stationary distribution, row k+1 advances them after step k.

    Returns
    -------
    wind : (T, 3), or (N, T, 3) for (N, T+1, 5) normals
    """
    T = int(steps)
    mean = np.asarray(mean, dtype=float).reshape(3)
    base = mean[None, :] + gust_velocity(float(dt) * np.arange(T), gusts)  # (T, 3)
    turbulence_args = (w20, altitude, intensity, sigma, length, airspeed)
    if normals is None:
        if any(a is not None for a in turbulence_args):
            raise ValueError("normals: turbulence parameters were given but no normals (the (T+1, 5) "
                             "standard normals that drive the filters)")
        return base
    s, L = _turbulence_parameters(w20, altitude, intensity, sigma, length)
    V = float(np.linalg.norm(mean)) if airspeed is None else float(airspeed)
    if not V > 0:
        raise ValueError("airspeed: must be > 0 (by default |mean|, which is 0 here)")
    uvw = dryden_turbulence(dt, T, normals, s, L, V)
    horizontal = np.hypot(mean[0], mean[1])
    chi = np.arctan2(mean[1], mean[0]) if horizontal > 0 else 0.0
    c, sn = np.cos(chi), np.sin(chi)
    ned = np.stack([uvw[..., 0] * c - uvw[..., 1] * sn, uvw[..., 0] * sn + uvw[..., 1] * c, uvw[..., 2]],
                   axis=-1)
    return base + ned
