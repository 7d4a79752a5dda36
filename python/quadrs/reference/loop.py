"""The closed loop: state feedback on the nominal vehicle, allocation through its mixer, rotor
saturation, and the true vehicle's plant (nonlinear, or linear by RK4 or exact ZOH), for a
batch of runs. :class:`_ClosedLoop` is the one loop behind :func:`closed_loop`,
:func:`closed_loop_final` and the Monte Carlo reference (:mod:`.mc`)."""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Mapping

import numpy as np
from scipy.linalg import expm

from ._common import _per_run_matvec, _rk4_step, _RunMatrices
from .nonlinear import _apply_mixer, _clip_columns, _wrench_derivative
from .params import _get, mixer, vehicle_arrays

__all__ = ["ClosedLoopResult", "closed_loop", "closed_loop_final"]

ClosedLoopResult = namedtuple("ClosedLoopResult", ["t", "x", "u", "F", "saturated"])
ClosedLoopResult.__doc__ = """Result of :func:`closed_loop`.

t : (T+1,) times ``k dt``
x : (N, T+1, 12) states (or (T+1, 12) for a single run)
u : (N, T, 4) commanded ``U = -K (x - x_ref) + ff`` held over step k (the value of the last
    control update at or before step k)
F : (N, T, 4) rotor forces applied over step k, after clipping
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
    return out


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


_CL_DOC = """
    Parameters
    ----------
    p_nominal : params
        The controller's (nominal) vehicle: its mixer and ``m g`` are used in the allocation.
    K : (4, 12)
        State-feedback gain for the 6DOF inputs ``[U1..U4]``.
    x0 : (12,) or (N, 12)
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
        inertia (N, 3), layout (str)``; missing keys are taken from ``p_nominal``.
    control_every : int
        The controller updates at steps ``k = 0, c, 2c, ...`` and holds U and F in between.
    feedforward : None, (4,), (T, 4), (N, T, 4) or (N, 1, 4)
        Added to U.
    linear_method : "rk4" (default) or "zoh"
        Integrator of the linear plant ("zoh": exact, wrench held). The nonlinear plant is RK4.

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
"""


def closed_loop(p_nominal, K, x0, x_ref, dt, steps, plant="nonlinear", p_true=None,
                control_every=1, feedforward=None, linear_method="rk4"):
    cl = _ClosedLoop(p_nominal, K, x0, x_ref, dt, steps, plant, p_true, control_every,
                     feedforward, linear_method)
    n, T = cl.n, cl.steps
    x = np.empty((n, T + 1, 12))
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
    ClosedLoopResult(t (T+1,), x (N, T+1, 12), u (N, T, 4), F (N, T, 4), saturated (N, T, 4))
        The run axis is dropped when nothing is batched (x0 1-D, shared parameters/reference).
"""


def closed_loop_final(p_nominal, K, x0, x_ref, dt, steps, plant="nonlinear", p_true=None,
                      control_every=1, feedforward=None, linear_method="rk4"):
    cl = _ClosedLoop(p_nominal, K, x0, x_ref, dt, steps, plant, p_true, control_every,
                     feedforward, linear_method)
    with np.errstate(all="ignore"):
        X = cl.run().T.copy()
    return X if cl.batch else X[0]


closed_loop_final.__doc__ = """Final states only of :func:`closed_loop` (memory O(N)); the
    benchmark's vectorised NumPy closed loop (N = 10,000, T = 1000).
""" + _CL_DOC + """
    Returns
    -------
    x_T : (N, 12) (or (12,) when nothing is batched)
"""
