"""The closed loop: state feedback on the nominal vehicle, allocation through its mixer, rotor
saturation, and the true vehicle's plant (nonlinear, or linear by RK4 or exact ZOH), for a
batch of runs. :class:`_ClosedLoop` is the one loop behind :func:`closed_loop`,
:func:`closed_loop_final` and the Monte Carlo reference (:mod:`.mc`); with vehicle effects or a
wind (docs/effects.md) :func:`_make_closed_loop` builds its subclass :class:`_EffectsClosedLoop`
instead, and the plain loop is left as it was."""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Mapping

import numpy as np
from scipy.linalg import expm

from ._common import _per_run_matvec, _rk4_step, _RunMatrices
from .effects import (
    _effects_step,
    _hover_columns,
    _linear_drag_columns,
    _motor_stage_forces,
    _rk4_step_timed,
    _wind_at,
    _wind_steps,
)
from .nonlinear import _apply_mixer, _clip_columns, _wrench_derivative
from .params import EFFECT_FIELDS, _effects_given, _get, _get_effect, _has, mixer, vehicle_arrays

__all__ = ["ClosedLoopResult", "closed_loop", "closed_loop_final"]

ClosedLoopResult = namedtuple("ClosedLoopResult", ["t", "x", "u", "F", "saturated"])
ClosedLoopResult.__doc__ = """Result of :func:`closed_loop`.

t : (T+1,) times ``k dt``
x : (N, T+1, 12) states (or (T+1, 12) for a single run); (N, T+1, 16) with motors, x[..., 12:16]
    the produced rotor forces
u : (N, T, 4) commanded ``U = -K (x - x_ref) + ff`` held over step k (the value of the last
    control update at or before step k)
F : (N, T, 4) rotor forces applied over step k, after clipping (with motors: the clipped
    command held over step k; the produced forces are x[..., 12:16])
saturated : (N, T, 4) bool, True where the unclipped force was < 0 or > max_rotor_force
"""


def _series(a, width, steps, name):
    """Normalise a reference / feed-forward argument to shape (N or 1, T or 1, width)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[None, None, :]
    elif a.ndim == 2:
        if a.shape[0] != steps:
            raise ValueError(f"{name}: a 2-D array is a time series and needs {steps} rows")
        a = a[None, :, :]
    elif a.ndim == 3:
        if a.shape[1] not in (1, steps):
            raise ValueError(f"{name}: axis 1 must have length 1 or {steps}")
    else:
        raise ValueError(f"{name}: bad shape {a.shape}")
    if a.shape[-1] != width:
        raise ValueError(f"{name}: last axis must have length {width}")
    return a


def _full_reference(x_ref, steps):
    x_ref = np.asarray(x_ref, dtype=float)
    if x_ref.shape[-1] == 4:
        full = np.zeros(x_ref.shape[:-1] + (12,))
        full[..., 0:3] = x_ref[..., 0:3]
        full[..., 8] = x_ref[..., 3]
        x_ref = full
    return _series(x_ref, 12, steps, "x_ref")


def _stack_params(plist):
    """A sequence of N scalar params -> a mapping of per-run arrays (layout of the first)."""
    out = {}
    for name in ("mass", "arm", "yaw_coeff", "g"):
        out[name] = np.array([float(_get(q, name)) for q in plist])
    out["inertia"] = np.array([np.asarray(_get(q, "inertia"), dtype=float) for q in plist])
    fm = [_get(q, "max_rotor_force") for q in plist]
    out["max_rotor_force"] = np.array([np.inf if f is None else float(f) for f in fm])
    out["layout"] = _get(plist[0], "layout")
    if any(_has(q, name) for q in plist for name in EFFECT_FIELDS):
        for name in ("motor_tau", "drag_quadratic"):
            out[name] = np.array([float(_get_effect(q, name)) for q in plist])
        for name in ("drag", "angular_drag"):
            out[name] = np.array([np.asarray(_get_effect(q, name), dtype=float).reshape(3) for q in plist])
    return out


def _plant_vehicle(p_nominal, p_true):
    """The plant's :class:`VehicleArrays` (as :class:`_ClosedLoop` builds it)."""
    if p_true is None:
        p_true = p_nominal
    elif isinstance(p_true, (list, tuple)):
        p_true = _stack_params(p_true)
    return vehicle_arrays(p_true, defaults=p_nominal if isinstance(p_true, Mapping) else None)


def _make_closed_loop(p_nominal, K, x0, x_ref, dt, steps, plant, p_true, control_every, feedforward,
                      linear_method, wind=None):
    """The plain :class:`_ClosedLoop`, or :class:`_EffectsClosedLoop` when a wind is given, the
    gain is 4 x 16 or the plant's vehicle carries an effect field (even a zero one)."""
    if wind is None and np.size(K) != 64 and not _effects_given(_plant_vehicle(p_nominal, p_true)):
        return _ClosedLoop(p_nominal, K, x0, x_ref, dt, steps, plant, p_true, control_every,
                           feedforward, linear_method)
    return _EffectsClosedLoop(p_nominal, K, x0, x_ref, dt, steps, plant, p_true, control_every,
                              feedforward, linear_method, wind)


class _ClosedLoop:
    """One closed-loop step for a batch of runs; shared by closed_loop, closed_loop_final and
    montecarlo."""

    def __init__(self, p_nominal, K, x0, x_ref, dt, steps, plant, p_true, control_every,
                 feedforward, linear_method):
        self.steps = int(steps)
        self.h = float(dt)
        self.every = int(control_every)
        if self.every < 1:
            raise ValueError("control_every: must be >= 1")
        if plant not in ("nonlinear", "linear"):
            raise ValueError(f"plant: must be 'nonlinear' or 'linear', got {plant!r}")
        if linear_method not in ("rk4", "zoh"):
            raise ValueError(f"linear_method: must be 'rk4' or 'zoh', got {linear_method!r}")
        self.plant = plant
        self.linear_method = linear_method
        self.K = np.asarray(K, dtype=float).reshape(4, 12)

        # controller: nominal vehicle
        self.M_nom_inv = np.linalg.inv(mixer(p_nominal))
        self.hover = np.array([float(_get(p_nominal, "mass")) * float(_get(p_nominal, "g")), 0, 0, 0])

        # plant: true vehicle (per-run arrays allowed)
        if p_true is None:
            p_true = p_nominal
        elif isinstance(p_true, (list, tuple)):
            p_true = _stack_params(p_true)
        self.v = vehicle_arrays(p_true, defaults=p_nominal if isinstance(p_true, Mapping) else None)

        self.x_ref = _full_reference(x_ref, self.steps)
        self.ff = None if feedforward is None else _series(feedforward, 4, self.steps, "feedforward")

        x0 = np.asarray(x0, dtype=float)
        cands = [x0.shape[0] if x0.ndim == 2 else 1, self.x_ref.shape[0], self.v.n or 1]
        if self.ff is not None:
            cands.append(self.ff.shape[0])
        n = max(cands)
        if any(c not in (1, n) for c in cands):
            raise ValueError(f"x0: inconsistent numbers of runs {cands} (x0, x_ref, p_true[, feedforward])")
        self.n = n
        self.batch = x0.ndim == 2 or n > 1 or self.v.n is not None
        self.x0 = np.broadcast_to(np.atleast_2d(x0), (n, 12)).copy()

        if plant == "linear":
            self._setup_linear()

    # ----- linear plant: x' = A_true x + B_U,true (M_true F - [m_true g, 0, 0, 0])
    def _setup_linear(self):
        v = self.v
        self.M_true = v.mixers()  # (N or 1, 4, 4)
        m_g = v.mass * v.g  # (N or 1,): each vehicle's own hover thrust
        self.hover_true = np.zeros((m_g.shape[0], 4))
        self.hover_true[:, 0] = m_g
        nb = max(v.mass.shape[0], v.inertia.shape[0])
        self.B_true = np.zeros((nb, 12, 4))  # per-run B_U (or one shared)
        self.B_true[:, 5, 0] = -1.0 / np.broadcast_to(v.mass, (nb,))
        inertia = np.broadcast_to(v.inertia, (nb, 3))
        self.B_true[:, 9, 1] = 1.0 / inertia[:, 0]
        self.B_true[:, 10, 2] = 1.0 / inertia[:, 1]
        self.B_true[:, 11, 3] = 1.0 / inertia[:, 2]
        ng = v.g.shape[0]
        self.A_true = np.zeros((ng, 12, 12))  # per-run A (or one shared); depends on g only
        self.A_true[:, 0, 3] = self.A_true[:, 1, 4] = self.A_true[:, 2, 5] = 1.0
        self.A_true[:, 3, 7] = -v.g
        self.A_true[:, 4, 6] = v.g
        self.A_true[:, 6, 9] = self.A_true[:, 7, 10] = self.A_true[:, 8, 11] = 1.0
        if self.linear_method == "zoh":
            # exact ZOH with the wrench held: x+ = Ad x + Gamma B_U w, Gamma = int_0^h e^{As} ds
            Ad, Gam = [], []
            for A in self.A_true:
                aug = np.zeros((24, 24))
                aug[:12, :12] = A
                aug[:12, 12:] = np.eye(12)
                E = expm(self.h * aug)
                Ad.append(E[:12, :12])
                Gam.append(E[:12, 12:])
            self.Ad_true = _RunMatrices(np.stack(Ad))
            self.Bd_true = _RunMatrices(np.stack(Gam) @ self.B_true)  # (N or 1, 12, 4)
        self.M_true = _RunMatrices(self.M_true)
        self.A_true = _RunMatrices(self.A_true)
        self.B_true = _RunMatrices(self.B_true)

    # The loop works in column layout: X (12, n), U and F (4, n).
    def control(self, X, k):
        """Commanded U (4, n) and unclipped forces (4, n) from the state X (12, n) at step k."""
        xr = self.x_ref[:, k if self.x_ref.shape[1] > 1 else 0, :].T  # (12, n or 1)
        U = -self.K @ (X - xr)
        if self.ff is not None:
            U = U + self.ff[:, k if self.ff.shape[1] > 1 else 0, :].T
        U = np.broadcast_to(U, (4, self.n))
        F_raw = self.M_nom_inv @ (U + self.hover[:, None])
        return U, F_raw

    def advance(self, X, F):
        """One plant step from X (12, n) with the forces F (4, n) held over the step."""
        v = self.v
        if self.plant == "nonlinear":
            W = _apply_mixer(v, F)
            return _rk4_step(lambda s: _wrench_derivative(v, s, W), X, self.h)
        # linear plant: wrench deviation of the true vehicle from its own hover
        w = _per_run_matvec(self.M_true, F) - self.hover_true.T  # (4, n)
        if self.linear_method == "zoh":
            return _per_run_matvec(self.Ad_true, X) + _per_run_matvec(self.Bd_true, w)
        b = _per_run_matvec(self.B_true, w)  # B_U,true w, (12, n), constant over the step
        return _rk4_step(lambda s: _per_run_matvec(self.A_true, s) + b, X, self.h)

    def run(self, on_step=None):
        """Iterate all steps (column layout). After each step k, ``X = on_step(k, X_next, U, F,
        sat)`` if given (arrays (12, n), (4, n), (4, n), (4, n)). Returns the final X (12, n)."""
        X = self.x0.T.copy()
        U = F = sat = None
        for k in range(self.steps):
            if k % self.every == 0:
                U, F_raw = self.control(X, k)
                F, sat = _clip_columns(self.v, F_raw)
            X = self.advance(X, F)
            if on_step is not None:
                X = on_step(k, X, U, F, sat)
        return X


class _EffectsClosedLoop(_ClosedLoop):
    """The closed loop with vehicle effects and wind (docs/effects.md).

    Same controller, allocation and clipping as :class:`_ClosedLoop`. The plant adds drag (wind
    of step k held over the step) and, with motors, 16 states whose last four are the produced
    rotor forces, lagging the clipped command. A 4 x 16 gain feeds them back with the error
    ``F - m_nom g_nom / 4``. The linear plant supports the effects with ``linear_method="rk4"``
    only (linear drag terms, the motor forces as in the nonlinear plant)."""

    def __init__(self, p_nominal, K, x0, x_ref, dt, steps, plant, p_true, control_every,
                 feedforward, linear_method, wind):
        self.steps = int(steps)
        self.h = float(dt)
        self.every = int(control_every)
        if self.every < 1:
            raise ValueError("control_every: must be >= 1")
        if plant not in ("nonlinear", "linear"):
            raise ValueError(f"plant: must be 'nonlinear' or 'linear', got {plant!r}")
        if linear_method not in ("rk4", "zoh"):
            raise ValueError(f"linear_method: must be 'rk4' or 'zoh', got {linear_method!r}")
        self.plant = plant
        self.linear_method = linear_method

        # plant: true vehicle (per-run arrays allowed)
        self.v = v = _plant_vehicle(p_nominal, p_true)
        self.motors = v.motors
        ns = 16 if self.motors else 12
        K = np.asarray(K, dtype=float)
        if K.size == 64:
            if not self.motors:
                raise ValueError("K: a 4 x 16 gain feeds back the rotor forces and needs motors (motor_tau > 0)")
            self.K = K.reshape(4, 16)
        else:
            self.K = K.reshape(4, 12)

        # controller: nominal vehicle
        self.M_nom_inv = np.linalg.inv(mixer(p_nominal))
        m_g_nom = float(_get(p_nominal, "mass")) * float(_get(p_nominal, "g"))
        self.hover = np.array([m_g_nom, 0, 0, 0])
        self.F_hover_nom = m_g_nom / 4.0  # reference of the produced forces for a 4 x 16 gain

        self.x_ref = _full_reference(x_ref, self.steps)
        self.ff = None if feedforward is None else _series(feedforward, 4, self.steps, "feedforward")
        self.wind, wind_batch = _wind_steps(wind, self.steps)

        x0 = np.asarray(x0, dtype=float)
        width = x0.shape[-1]
        if width not in (12, 16):
            raise ValueError(f"x0: last axis must have length 12 or 16, got {x0.shape}")
        if width == 16 and not self.motors:
            raise ValueError("x0: 16 states (with rotor forces) need motor_tau > 0")
        cands = [x0.shape[0] if x0.ndim == 2 else 1, self.x_ref.shape[0], v.n or 1]
        if self.ff is not None:
            cands.append(self.ff.shape[0])
        if self.wind is not None:
            cands.append(self.wind.shape[0])
        n = max(cands)
        if any(c not in (1, n) for c in cands):
            raise ValueError(f"x0: inconsistent numbers of runs {cands} (x0, x_ref, p_true[, feedforward][, wind])")
        self.n = n
        self.batch = x0.ndim == 2 or n > 1 or v.n is not None or wind_batch
        x02 = np.broadcast_to(np.atleast_2d(x0), (n, width))
        self.x0 = np.empty((n, ns))
        self.x0[:, :12] = x02[:, :12]
        if self.motors:
            self.x0[:, 12:16] = x02[:, 12:16] if width == 16 else _hover_columns(v, n).T

        if plant == "linear":
            if linear_method == "zoh" and (self.motors or v.has_drag):
                raise ValueError("linear_method: 'zoh' does not support the vehicle effects (motors, drag); "
                                 "use 'rk4'")
            self._setup_linear()

    def control(self, X, k):
        """Commanded U (4, n) and unclipped forces (4, n) from the state X (12|16, n) at step k."""
        xr = self.x_ref[:, k if self.x_ref.shape[1] > 1 else 0, :].T  # (12, n or 1)
        E = X[:12] - xr
        if self.K.shape[1] == 16:
            E = np.concatenate([np.broadcast_to(E, (12, self.n)), X[12:16] - self.F_hover_nom])
        U = -self.K @ E
        if self.ff is not None:
            U = U + self.ff[:, k if self.ff.shape[1] > 1 else 0, :].T
        U = np.broadcast_to(U, (4, self.n))
        F_raw = self.M_nom_inv @ (U + self.hover[:, None])
        return U, F_raw

    def _linear_derivative(self, s, b, vw):
        """Linear plant x' = A_true x + b + linear drag terms, s (12, n)."""
        dX = _per_run_matvec(self.A_true, s) + b
        dv, dw = _linear_drag_columns(self.v, s, vw)
        dX[3:6] += dv
        dX[9:12] += dw
        return dX

    def advance(self, X, F, k):
        """One plant step from X (12|16, n) with the (clipped) command F (4, n) held over step k."""
        v = self.v
        vw = _wind_at(self.wind, k)
        if self.plant == "nonlinear":
            return _effects_step(v, X, F, vw, self.h)
        if self.linear_method == "zoh":  # no motors and no drag here (checked at set-up)
            return super().advance(X, F)
        hover = self.hover_true.T
        if not self.motors:
            b = _per_run_matvec(self.B_true, _per_run_matvec(self.M_true, F) - hover)
            return _rk4_step(lambda s: self._linear_derivative(s, b, vw), X, self.h)
        stages = _motor_stage_forces(v, X[12:16], F, self.h)
        b0, bh, b1 = (_per_run_matvec(self.B_true, _per_run_matvec(self.M_true, Fs) - hover) for Fs in stages)
        X12 = _rk4_step_timed(lambda s, b: self._linear_derivative(s, b, vw), X[:12], self.h, b0, bh, b1)
        return np.concatenate([X12, np.broadcast_to(stages[2], (4, X.shape[1]))])

    def run(self, on_step=None):
        """As :meth:`_ClosedLoop.run`, with X (12|16, n) and the wind of each step."""
        X = self.x0.T.copy()
        U = F = sat = None
        for k in range(self.steps):
            if k % self.every == 0:
                U, F_raw = self.control(X, k)
                F, sat = _clip_columns(self.v, F_raw)
            X = self.advance(X, F, k)
            if on_step is not None:
                X = on_step(k, X, U, F, sat)
        return X


_CL_DOC = """
    Parameters
    ----------
    p_nominal : params
        The controller's (nominal) vehicle: its mixer and ``m g`` are used in the allocation.
    K : (4, 12), or (4, 16) with motors
        State-feedback gain for the 6DOF inputs ``[U1..U4]``. A (4, 16) gain also feeds back the
        produced rotor forces, with the error ``x[12:16] - m_nom g_nom / 4``.
    x0 : (12,) or (N, 12); with motors also (16,) or (N, 16) (12 columns: the produced forces
        start at the true vehicle's ``m g / 4``)
    x_ref : reference, one of
        ``(4,)`` hover setpoint ``[x, y, z, psi]`` (other states 0) or ``(12,)`` full state,
        shared by all runs and steps; ``(T, 4)`` or ``(T, 12)`` a time series (a 2-D array is
        always a time series, ``T = steps``); ``(N, T, 4|12)`` or ``(N, 1, 4|12)`` per run.
        Entry ``k`` is used by the control update at step ``k``.
    dt : float
        Plant integration step.
    steps : int
        Number of plant steps T.
    plant : "nonlinear" or "linear"
    p_true : None, params, sequence of N params, or mapping of per-run arrays
        The plant's own vehicle. None: the nominal one. A mapping may hold any of
        ``mass (N,), arm (N,), yaw_coeff (N,), g (N,), max_rotor_force (N,) (inf = no limit),
        inertia (N, 3), layout (str)``, and the effects ``motor_tau (N,), drag (N, 3),
        drag_quadratic (N,), angular_drag (N, 3)``; missing keys are taken from ``p_nominal``.
    control_every : int
        The controller updates at steps ``k = 0, c, 2c, ...`` and holds U and F in between.
    feedforward : None, (4,), (T, 4), (N, T, 4) or (N, 1, 4)
        Added to U.
    linear_method : "rk4" (default) or "zoh"
        Integrator of the linear plant ("zoh": exact, wrench held). The nonlinear plant is RK4.
        With motors or drag only "rk4" (ValueError for "zoh").
    wind : None, (3,) constant, (T, 3) shared or (N, T, 3) per run
        Air velocity per plant step (NED, m/s), held over the step; felt through drag only.

    Semantics, per control update at step k::

        U     = -K (x[k] - x_ref[k]) (+ ff[k])
        F_raw = M_nom^-1 (U + [m_nom g_nom, 0, 0, 0])
        F     = clip(F_raw, 0, max_rotor_force_true)        (upper bound only where set)

    then each plant step advances with F held (RK4):

    * nonlinear: the Newton-Euler model (nl_derivative) with the TRUE parameters and forces F.
    * linear: ``x' = A_true x + B_U,true (M_true F - [m_true g_true, 0, 0, 0])``, i.e. the true
      vehicle's 6DOF linear model driven by its wrench deviation from its own hover. With
      ``p_true = p_nominal`` and no clipping this is exactly ``x' = A x - B_U K (x - x_ref)``
      (+ ff), U held per control period.

    Effects (docs/effects.md): drag and wind in both plants (the linear one: the linear terms
    ``-diag(k) (v - wind) / m`` and ``-k_w * rates / I``); with motors F is the command and the
    plant feels the produced forces ``F(t) = F + (x[12:16] - F) exp(-t / tau)`` at the RK4
    stage times, as in :func:`nl_rk4`.
"""


def closed_loop(p_nominal, K, x0, x_ref, dt, steps, plant="nonlinear", p_true=None,
                control_every=1, feedforward=None, linear_method="rk4", wind=None):
    cl = _make_closed_loop(p_nominal, K, x0, x_ref, dt, steps, plant, p_true, control_every,
                           feedforward, linear_method, wind)
    n, T = cl.n, cl.steps
    x = np.empty((n, T + 1, cl.x0.shape[1]))
    u = np.empty((n, T, 4))
    F = np.empty((n, T, 4))
    sat = np.empty((n, T, 4), dtype=bool)
    x[:, 0] = cl.x0

    def record(k, X, Uk, Fk, Sk):
        x[:, k + 1] = X.T
        u[:, k] = Uk.T
        F[:, k] = Fk.T
        sat[:, k] = Sk.T
        return X

    with np.errstate(all="ignore"):
        cl.run(record)
    t = float(dt) * np.arange(T + 1)
    if cl.batch:
        return ClosedLoopResult(t, x, u, F, sat)
    return ClosedLoopResult(t, x[0], u[0], F[0], sat[0])


closed_loop.__doc__ = """Closed-loop simulation (state feedback, nominal mixer, rotor saturation).

    Vectorised over N runs; a plain loop over time.
""" + _CL_DOC + """
    Returns
    -------
    ClosedLoopResult(t (T+1,), x (N, T+1, 12|16), u (N, T, 4), F (N, T, 4), saturated (N, T, 4))
        The run axis is dropped when nothing is batched (x0 1-D, shared parameters/reference).
"""


def closed_loop_final(p_nominal, K, x0, x_ref, dt, steps, plant="nonlinear", p_true=None,
                      control_every=1, feedforward=None, linear_method="rk4", wind=None):
    cl = _make_closed_loop(p_nominal, K, x0, x_ref, dt, steps, plant, p_true, control_every,
                           feedforward, linear_method, wind)
    with np.errstate(all="ignore"):
        X = cl.run().T.copy()
    return X if cl.batch else X[0]


closed_loop_final.__doc__ = """Final states only of :func:`closed_loop` (memory O(N)); the
    benchmark's vectorised NumPy closed loop (N = 10,000, T = 1000).
""" + _CL_DOC + """
    Returns
    -------
    x_T : (N, 12|16) (or (12|16,) when nothing is batched)
"""
