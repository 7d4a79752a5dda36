"""Plain NumPy reference implementation of quadrs.

This module is the *independent* reference that every result of the Rust core is compared
against. It is written for clarity, not speed: single runs are plain Python loops over time;
batch functions are vectorised over runs (axis 0) with NumPy and loop over time in Python.
They are the "vectorized NumPy" baselines of the benchmarks.

It depends on NumPy and ``scipy.linalg.expm`` only and imports nothing else from ``quadrs``,
so it works when the Rust extension is not built (tests load it straight from its path).

Conventions (the README's "Conventions" section)
---------------------------------------
* NED frame (z down), ZYX Euler angles, body-to-world rotation ``R = Rz(psi) Ry(theta) Rx(phi)``,
  thrust along body ``-z``.
* "+" layout: rotor 1 front (+x), 2 left (-y), 3 rear (-x), 4 right (+y); "x" layout: the "+"
  layout turned 45 degrees to the right, each rotor at ``a = d / sqrt(2)`` from both axes.
* 3DOF: ``x = [phi, theta, psi, phi', theta', psi']``, ``u = [F1..F4]``, ``y = [phi, theta, psi]``.
* 6DOF: ``x = [x, y, z, x', y', z', phi, theta, psi, phi', theta', psi']``,
  ``u = [U1, U2, U3, U4] = [T - m g, tau_x, tau_y, tau_z]``, ``y = [x, y, z, phi, theta, psi]``.
* Nonlinear model: the same 12 states except that the last three are body rates ``[p, q, r]``.
* Arrays: time along axis 0, a batch of runs before it: one run ``(T+1, n)``, a batch
  ``(N, T+1, n)``; inputs ``(T, m)`` shared by all runs or ``(N, T, m)``; outputs
  ``y[k] = C x[k] + D u[k]`` for ``k = 0 .. T-1``.

Parameters
----------
Every ``p`` argument is any object with the attributes (or a mapping with the keys)
``mass, arm, inertia (3 values), yaw_coeff, g, max_rotor_force (float or None), layout``
(``"plus"`` or ``"x"``), e.g. a ``types.SimpleNamespace``.

Functions that simulate the *nonlinear* vehicle or a *closed loop* also accept per-run
parameters: any of ``mass (N,)``, ``arm (N,)``, ``yaw_coeff (N,)``, ``g (N,)``,
``max_rotor_force (N,)`` and ``inertia (N, 3)`` may be arrays with one entry per run
(see :func:`vehicle_arrays`). ``max_rotor_force`` of ``None`` or ``inf`` means "no upper limit".

Floating-point warnings
-----------------------
The nonlinear functions, the closed loop and the Monte Carlo reference run under
``np.errstate(all="ignore")``: near theta = +-pi/2 the Euler-rate kinematics
(``tan theta``, ``1 / cos theta``) become huge and a diverging run may overflow to ``inf`` / ``nan``.
The reference does *not* detect this (the Rust core does); it returns whatever IEEE arithmetic
produces, silently. Only :func:`montecarlo` with ``envelope=...`` freezes such runs.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Mapping

import numpy as np
from scipy.linalg import expm

__all__ = [
    "mixer",
    "hover_force",
    "model_3dof",
    "model_6dof",
    "discretize",
    "rk4_transition",
    "dsim",
    "outputs",
    "rk4",
    "dsim_batch",
    "propagate_batch",
    "propagate_batch_closed",
    "vehicle_arrays",
    "rotation_matrix",
    "euler_rate_matrix",
    "clip_forces",
    "nl_derivative",
    "nl_derivative_wrench",
    "nl_rk4",
    "nl_propagate",
    "nl_jacobian",
    "ClosedLoopResult",
    "closed_loop",
    "closed_loop_final",
    "MonteCarloResult",
    "montecarlo",
]

_FIELDS = ("mass", "arm", "inertia", "yaw_coeff", "g", "max_rotor_force", "layout")


def _get(p, name):
    """Read parameter ``name`` from an object (attribute) or a mapping (key)."""
    if isinstance(p, Mapping):
        return p[name]
    return getattr(p, name)


# ---------------------------------------------------------------------------------------------
# Mixer and linear models
# ---------------------------------------------------------------------------------------------


def _mixer_from(arm, yaw_coeff, layout):
    """Mixer matrix (4, 4) from scalar arm and yaw coefficient."""
    d = float(arm)
    c = float(yaw_coeff)
    if layout == "plus":
        return np.array(
            [
                [1.0, 1.0, 1.0, 1.0],
                [0.0, d, 0.0, -d],
                [d, 0.0, -d, 0.0],
                [-c, c, -c, c],
            ]
        )
    if layout == "x":
        a = d / np.sqrt(2.0)
        return np.array(
            [
                [1.0, 1.0, 1.0, 1.0],
                [-a, a, a, -a],
                [a, a, -a, -a],
                [-c, c, -c, c],
            ]
        )
    raise ValueError(f"layout: must be 'plus' or 'x', got {layout!r}")


def mixer(p):
    """Mixer matrix ``M`` with ``[T, tau_x, tau_y, tau_z] = M @ [F1, F2, F3, F4]``.

    "+" layout (``d`` = arm, ``c`` = yaw_coeff)::

        M = [[ 1,  1,  1,  1],
             [ 0,  d,  0, -d],
             [ d,  0, -d,  0],
             [-c,  c, -c,  c]]

    "x" layout (``a = d / sqrt(2)``)::

        M = [[ 1,  1,  1,  1],
             [-a,  a,  a, -a],
             [ a,  a, -a, -a],
             [-c,  c, -c,  c]]

    Parameters
    ----------
    p : params
        Scalar parameters (``arm``, ``yaw_coeff``, ``layout`` are used).

    Returns
    -------
    M : ndarray, shape (4, 4)
    """
    return _mixer_from(_get(p, "arm"), _get(p, "yaw_coeff"), _get(p, "layout"))


def hover_force(p):
    """Hover force of one rotor, ``m g / 4`` (N).

    Returns
    -------
    float
    """
    return float(_get(p, "mass")) * float(_get(p, "g")) / 4.0


def _b_wrench(mass, inertia):
    """6DOF input matrix B_U (12, 4) for inputs [U1, U2, U3, U4]."""
    ix, iy, iz = (float(v) for v in inertia)
    B = np.zeros((12, 4))
    B[5, 0] = -1.0 / float(mass)
    B[9, 1] = 1.0 / ix
    B[10, 2] = 1.0 / iy
    B[11, 3] = 1.0 / iz
    return B


def _a_6dof(g):
    """6DOF state matrix A (12, 12)."""
    g = float(g)
    A = np.zeros((12, 12))
    A[0, 3] = A[1, 4] = A[2, 5] = 1.0
    A[3, 7] = -g
    A[4, 6] = g
    A[6, 9] = A[7, 10] = A[8, 11] = 1.0
    return A


def model_3dof(p):
    """The paper's 3DOF attitude model (corrected, NED), inputs = rotor forces.

    ``x = [phi, theta, psi, phi', theta', psi']``, ``u = [F1, F2, F3, F4]``,
    ``y = [phi, theta, psi]``; ``x' = A x + B u``, ``y = C x + D u`` with
    ``A[0,3] = A[1,4] = A[2,5] = 1``, ``B[3:6] = M[1:4] / [Ix, Iy, Iz][:, None]`` (for the "+"
    layout ``B[3] = (d/Ix)[0,1,0,-1]``, ``B[4] = (d/Iy)[1,0,-1,0]``, ``B[5] = (c/Iz)[-1,1,-1,1]``),
    ``C = [I3 0]``, ``D = 0``.

    Returns
    -------
    A : ndarray (6, 6)
    B : ndarray (6, 4)
    C : ndarray (3, 6)
    D : ndarray (3, 4)
    """
    inertia = np.asarray(_get(p, "inertia"), dtype=float).reshape(3)
    M = mixer(p)
    A = np.zeros((6, 6))
    A[0, 3] = A[1, 4] = A[2, 5] = 1.0
    B = np.zeros((6, 4))
    B[3:6, :] = M[1:4, :] / inertia[:, None]
    C = np.hstack([np.eye(3), np.zeros((3, 3))])
    D = np.zeros((3, 4))
    return A, B, C, D


def model_6dof(p, inputs="wrench"):
    """The paper's 6DOF model (corrected, NED).

    ``x = [x, y, z, x', y', z', phi, theta, psi, phi', theta', psi']``.
    ``A[0,3] = A[1,4] = A[2,5] = 1``, ``A[3,7] = -g``, ``A[4,6] = g``,
    ``A[6,9] = A[7,10] = A[8,11] = 1``.

    * ``inputs="wrench"``: ``u = [U1, U2, U3, U4] = [T - m g, tau_x, tau_y, tau_z]``,
      ``B = B_U`` with ``B[5,0] = -1/m``, ``B[9,1] = 1/Ix``, ``B[10,2] = 1/Iy``, ``B[11,3] = 1/Iz``.
    * ``inputs="rotor"``: ``u = [dF1..dF4]`` (deviations from ``m g / 4``), ``B = B_U @ M``.

    ``C`` selects columns 0, 1, 2, 6, 7, 8 (x, y, z, phi, theta, psi); ``D = 0``.

    Returns
    -------
    A : ndarray (12, 12)
    B : ndarray (12, 4)
    C : ndarray (6, 12)
    D : ndarray (6, 4)
    """
    A = _a_6dof(_get(p, "g"))
    B = _b_wrench(_get(p, "mass"), _get(p, "inertia"))
    if inputs == "rotor":
        B = B @ mixer(p)
    elif inputs != "wrench":
        raise ValueError(f"inputs: must be 'wrench' or 'rotor', got {inputs!r}")
    C = np.zeros((6, 12))
    for row, col in enumerate((0, 1, 2, 6, 7, 8)):
        C[row, col] = 1.0
    D = np.zeros((6, 4))
    return A, B, C, D


# ---------------------------------------------------------------------------------------------
# Discretization, discrete simulation, RK4 (linear)
# ---------------------------------------------------------------------------------------------


def discretize(A, B, C, D, dt, method="zoh"):
    """Discretize ``x' = A x + B u, y = C x + D u`` with step ``dt``.

    * ``"zoh"``: ``expm(dt [[A, B], [0, 0]]) = [[Ad, Bd], [0, I]]``; ``Cd = C``, ``Dd = D``.
    * ``"euler"``: ``Ad = I + dt A``, ``Bd = dt B``, ``Cd = C``, ``Dd = D``.
    * ``"tustin"`` (bilinear, as ``scipy.signal.cont2discrete(..., method="bilinear")``):
      with ``E = I - dt/2 A``: ``Ad = E^-1 (I + dt/2 A)``, ``Bd = E^-1 dt B``,
      ``Cd = C E^-1``, ``Dd = D + C Bd / 2``.

    Parameters
    ----------
    A : (n, n); B : (n, m); C : (p, n); D : (p, m); dt : float > 0

    Returns
    -------
    Ad (n, n), Bd (n, m), Cd (p, n), Dd (p, m)
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    n, m = B.shape
    I = np.eye(n)
    if method == "zoh":
        aug = np.zeros((n + m, n + m))
        aug[:n, :n] = A
        aug[:n, n:] = B
        E = expm(dt * aug)
        return E[:n, :n].copy(), E[:n, n:].copy(), C.copy(), D.copy()
    if method == "euler":
        return I + dt * A, dt * B, C.copy(), D.copy()
    if method == "tustin":
        alpha = 0.5
        ima = I - alpha * dt * A
        Ad = np.linalg.solve(ima, I + (1.0 - alpha) * dt * A)
        Bd = np.linalg.solve(ima, dt * B)
        Cd = np.linalg.solve(ima.T, C.T).T
        Dd = D + alpha * (C @ Bd)
        return Ad, Bd, Cd, Dd
    raise ValueError(f"method: must be 'zoh', 'euler' or 'tustin', got {method!r}")


def rk4_transition(A, B, dt):
    """One-step matrices of classic RK4 for ``x' = A x + B u`` with ``u`` held over the step.

    One RK4 step equals ``x[k+1] = Phi x[k] + Gamma u[k]`` with (``h = dt``)
    ``Phi = I + hA + (hA)^2/2 + (hA)^3/6 + (hA)^4/24`` and
    ``Gamma = h (I + hA/2 + (hA)^2/6 + (hA)^3/24) B``.

    Returns
    -------
    Phi : (n, n)
    Gamma : (n, m)
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n = A.shape[0]
    I = np.eye(n)
    hA = dt * A
    hA2 = hA @ hA
    hA3 = hA2 @ hA
    hA4 = hA3 @ hA
    Phi = I + hA + hA2 / 2.0 + hA3 / 6.0 + hA4 / 24.0
    Gamma = dt * ((I + hA / 2.0 + hA2 / 6.0 + hA3 / 24.0) @ B)
    return Phi, Gamma


def dsim(Ad, Bd, u, x0):
    """Discrete simulation of one run, a plain Python loop ``x[k+1] = Ad x[k] + Bd u[k]``.

    Parameters
    ----------
    Ad : (n, n); Bd : (n, m); u : (T, m); x0 : (n,)

    Returns
    -------
    x : ndarray, shape (T+1, n), ``x[0] = x0``.
    """
    Ad = np.asarray(Ad, dtype=float)
    Bd = np.asarray(Bd, dtype=float)
    u = np.asarray(u, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    T = u.shape[0]
    x = np.empty((T + 1, Ad.shape[0]))
    x[0] = x0
    for k in range(T):
        x[k + 1] = Ad @ x[k] + Bd @ u[k]
    return x


def outputs(C, D, x, u):
    """Outputs ``y[k] = C x[k] + D u[k]`` for ``k = 0 .. T-1``.

    Parameters
    ----------
    C : (p, n); D : (p, m)
    x : (T+1, n) or (N, T+1, n)
    u : (T, m) or (N, T, m)

    Returns
    -------
    y : (T, p), or (N, T, p) if ``x`` or ``u`` is a batch.
    """
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    T = u.shape[-2]
    return x[..., :T, :] @ C.T + u @ D.T


def rk4(A, B, u, x0, dt):
    """Classic 4-stage RK4 for ``x' = A x + B u``, ``u[k]`` held constant over step ``k``.

    Per step, ``f(x) = A x + B u[k]``: ``k1 = f(x)``, ``k2 = f(x + h/2 k1)``,
    ``k3 = f(x + h/2 k2)``, ``k4 = f(x + h k3)``, ``x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4)``.
    A plain Python loop over time (vectorised over runs when a batch is given).

    Parameters
    ----------
    A : (n, n); B : (n, m)
    u : (T, m) or (N, T, m)
    x0 : (n,) or (N, n)
    dt : float

    Returns
    -------
    x : (T+1, n), or (N, T+1, n) if ``u`` or ``x0`` is a batch.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    u = np.asarray(u, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    h = float(dt)
    T = u.shape[-2]
    batch_shape = np.broadcast_shapes(x0.shape[:-1], u.shape[:-2])
    x = np.empty(batch_shape + (T + 1, A.shape[0]))
    x[..., 0, :] = x0

    def f(state, uk):
        return state @ A.T + uk @ B.T

    for k in range(T):
        xk = x[..., k, :]
        uk = u[..., k, :]
        k1 = f(xk, uk)
        k2 = f(xk + (h / 2.0) * k1, uk)
        k3 = f(xk + (h / 2.0) * k2, uk)
        k4 = f(xk + h * k3, uk)
        x[..., k + 1, :] = xk + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def _batch_inputs(U, steps):
    """Return (U as (T, m) or (N, T, m), T). A (m,) input is repeated ``steps`` times."""
    U = np.asarray(U, dtype=float)
    if U.ndim == 1:
        if steps is None:
            raise ValueError("steps: a constant (m,) input needs steps=T")
        U = np.broadcast_to(U, (int(steps), U.shape[0]))
    elif steps is not None and U.shape[-2] != steps:
        raise ValueError("steps: does not match the input length")
    return U, U.shape[-2]


def dsim_batch(Ad, Bd, U, X0, steps=None):
    """Discrete simulation of N runs at once: ``X[:, k+1] = X[:, k] @ Ad.T + U[k] @ Bd.T``.

    Parameters
    ----------
    Ad : (n, n); Bd : (n, m)
    U : (T, m) shared by all runs, (N, T, m) one sequence per run, or (m,) constant with ``steps``
    X0 : (N, n) (or (n,) broadcast to the runs of ``U``)

    Returns
    -------
    X : (N, T+1, n)
    """
    Ad = np.asarray(Ad, dtype=float)
    Bd = np.asarray(Bd, dtype=float)
    U, T = _batch_inputs(U, steps)
    X0 = np.asarray(X0, dtype=float)
    N = np.broadcast_shapes(X0.shape[:-1], U.shape[:-2])
    X = np.empty(N + (T + 1, Ad.shape[0]))
    X[..., 0, :] = X0
    for k in range(T):
        X[..., k + 1, :] = X[..., k, :] @ Ad.T + U[..., k, :] @ Bd.T
    return X


def propagate_batch(Ad, Bd, U, X0, steps=None):
    """Final states only of :func:`dsim_batch` (memory O(N n)).

    Returns
    -------
    X_T : (N, n)
    """
    Ad = np.asarray(Ad, dtype=float)
    Bd = np.asarray(Bd, dtype=float)
    U, T = _batch_inputs(U, steps)
    X = np.array(X0, dtype=float)
    X = np.broadcast_to(X, np.broadcast_shapes(X.shape[:-1], U.shape[:-2]) + X.shape[-1:]).copy()
    for k in range(T):
        X = X @ Ad.T + U[..., k, :] @ Bd.T
    return X


def propagate_batch_closed(Acl, X0, T):
    """Autonomous batch propagation ``X = X @ Acl.T`` repeated ``T`` times (benchmark W3).

    Parameters
    ----------
    Acl : (n, n), e.g. ``Ad - Bd @ K``
    X0 : (N, n)
    T : int

    Returns
    -------
    X_T : (N, n)
    """
    Acl = np.asarray(Acl, dtype=float)
    X = np.array(X0, dtype=float)
    AclT = Acl.T.copy()
    for _ in range(int(T)):
        X = X @ AclT
    return X


# ---------------------------------------------------------------------------------------------
# Nonlinear Newton-Euler model
# ---------------------------------------------------------------------------------------------


class VehicleArrays:
    """Parameters as arrays with a leading run axis of length N (per-run) or 1 (shared).

    Attributes
    ----------
    mass, arm, yaw_coeff, g, fmax : ndarray (N or 1,)
        ``fmax`` is ``inf`` where there is no upper rotor-force limit.
    inertia : ndarray (N or 1, 3)
    layout : str
    n : int or None
        Number of runs, or None when every parameter is shared.
    """

    def __init__(self, mass, arm, inertia, yaw_coeff, g, fmax, layout):
        self.mass = mass
        self.arm = arm
        self.inertia = inertia
        self.yaw_coeff = yaw_coeff
        self.g = g
        self.fmax = fmax
        self.layout = layout
        named = dict(mass=mass, arm=arm, inertia=inertia, yaw_coeff=yaw_coeff, g=g, max_rotor_force=fmax)
        runs = {k: a.shape[0] for k, a in named.items() if a.shape[0] != 1}
        sizes = set(runs.values())
        if len(sizes) > 1:
            first = next(iter(runs))
            odd = next(k for k, n in runs.items() if n != runs[first])
            raise ValueError(f"{odd}: {runs[odd]} runs, but {first} has {runs[first]} (per-run parameter arrays "
                             f"have different lengths {sorted(sizes)})")
        self.n = sizes.pop() if sizes else None

    def mixers(self):
        """Mixer matrices, shape (N or 1, 4, 4) (computed once, cached)."""
        if getattr(self, "_mixers", None) is None:
            self._mixers = self._build_mixers()
        return self._mixers

    def _build_mixers(self):
        d, c = np.broadcast_arrays(self.arm, self.yaw_coeff)
        zero = np.zeros_like(d)
        one = np.ones_like(d)
        if self.layout == "plus":
            rows = [
                [one, one, one, one],
                [zero, d, zero, -d],
                [d, zero, -d, zero],
                [-c, c, -c, c],
            ]
        elif self.layout == "x":
            a = d / np.sqrt(2.0)
            rows = [
                [one, one, one, one],
                [-a, a, a, -a],
                [a, a, -a, -a],
                [-c, c, -c, c],
            ]
        else:
            raise ValueError(f"layout: must be 'plus' or 'x', got {self.layout!r}")
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def vehicle_arrays(p, defaults=None):
    """Normalise scalar or per-run parameters to :class:`VehicleArrays`.

    Parameters
    ----------
    p : params object or mapping
        ``mass, arm, yaw_coeff, g, max_rotor_force`` scalars or (N,) arrays, ``inertia`` a
        3-sequence or an (N, 3) array, ``layout`` a string (shared). ``max_rotor_force`` None or
        ``inf`` (scalar or per entry) means no upper limit.
    defaults : params object or mapping, optional
        Fills keys missing from a mapping ``p`` (e.g. the nominal vehicle).

    Returns
    -------
    VehicleArrays
    """

    def value(name):
        if isinstance(p, Mapping):
            if name in p:
                return p[name]
            if defaults is None:
                raise KeyError(name)
            return _get(defaults, name)
        if hasattr(p, name):
            return getattr(p, name)
        if defaults is None:
            raise AttributeError(name)
        return _get(defaults, name)

    def vec(name):
        return np.atleast_1d(np.asarray(value(name), dtype=float))

    inertia = np.asarray(value("inertia"), dtype=float)
    inertia = inertia.reshape(1, 3) if inertia.ndim == 1 else inertia
    fmax = value("max_rotor_force")
    fmax = np.array([np.inf]) if fmax is None else np.atleast_1d(np.asarray(fmax, dtype=float))
    return VehicleArrays(
        mass=vec("mass"),
        arm=vec("arm"),
        inertia=inertia,
        yaw_coeff=vec("yaw_coeff"),
        g=vec("g"),
        fmax=fmax,
        layout=value("layout"),
    )


def _as_vehicle(p):
    return p if isinstance(p, VehicleArrays) else vehicle_arrays(p)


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


class _RunMatrices:
    """Matrices for a batch of runs, one shared (1, a, b) or one per run (N, a, b), prepared
    for column-layout products ``Y[:, i] = M[i] @ X[:, i]`` (X (b, N) -> Y (a, N))."""

    def __init__(self, M):
        M = np.asarray(M, dtype=float)
        self.shared = M[0] if M.shape[0] == 1 else None
        # per run: cols[j] (a, N) is column j of every run's matrix, stored contiguously
        self.cols = None if M.shape[0] == 1 else np.ascontiguousarray(M.transpose(2, 1, 0))

    def __matmul__(self, X):
        if self.shared is not None:
            return self.shared @ X
        Y = self.cols[0] * X[0]
        for j in range(1, self.cols.shape[0]):
            Y = Y + self.cols[j] * X[j]
        return Y


def _per_run_matvec(M, X):
    """Column-layout product with a :class:`_RunMatrices` (or a (1|N, a, b) array)."""
    if not isinstance(M, _RunMatrices):
        M = _RunMatrices(M)
    return M @ X


def _apply_mixer(v, F):
    """Wrench [T, tau_x, tau_y, tau_z] = M F per run, column layout: F (4, N) -> (4, N)."""
    if getattr(v, "_mixer_cols", None) is None:
        v._mixer_cols = _RunMatrices(v.mixers())
    return v._mixer_cols @ F


def _clip_columns(v, F):
    """Clip forces in column layout F (4, N) to [0, fmax]; returns (F_clipped, saturated)."""
    F_c = np.minimum(np.maximum(F, 0.0), v.fmax)
    return F_c, (F < 0.0) | (F > v.fmax)


def _batch2(a, width):
    a = np.asarray(a, dtype=float)
    single = a.ndim == 1
    return np.atleast_2d(a).reshape(-1, width), single


def nl_derivative_wrench(p, x, W):
    """Nonlinear Newton-Euler derivative with wrench input ``W = [T, tau_x, tau_y, tau_z]``.

    ``T`` is the *total* thrust (not ``T - m g``). With ``R = Rz(psi) Ry(theta) Rx(phi)``::

        pos' = vel
        vel' = [0, 0, g] + R [0, 0, -T] / m
        [phi', theta', psi'] = W(phi, theta) [p, q, r]        (see euler_rate_matrix)
        omega' = I^-1 (tau - omega x I omega),  I = diag(Ix, Iy, Iz)

    Near ``cos(theta) = 0`` the result is huge / non-finite; it is returned as is (no warning).

    Parameters
    ----------
    p : params (scalar or per-run)
    x : (12,) or (N, 12)
    W : (4,) or (N, 4)

    Returns
    -------
    xdot : (12,) or (N, 12) (a batch if ``x``, ``W`` or ``p`` is one)
    """
    v = _as_vehicle(p)
    x2, sx = _batch2(x, 12)
    W2, sw = _batch2(W, 4)
    n = max(x2.shape[0], W2.shape[0], v.n or 1)
    x2 = np.broadcast_to(x2, (n, 12))
    W2 = np.broadcast_to(W2, (n, 4))
    with np.errstate(all="ignore"):
        dx = _wrench_derivative(v, x2.T, W2.T).T
    return dx[0] if (sx and sw and v.n is None) else dx


def nl_derivative(p, x, F):
    """Nonlinear derivative with rotor forces ``F`` (N, no clipping): ``W = M F`` then
    :func:`nl_derivative_wrench`.

    Parameters
    ----------
    p : params (scalar or per-run)
    x : (12,) or (N, 12)
    F : (4,) or (N, 4)

    Returns
    -------
    xdot : (12,) or (N, 12)
    """
    v = _as_vehicle(p)
    F2, sf = _batch2(F, 4)
    W = _apply_mixer(v, F2.T).T
    if sf and v.n is None:
        W = W[0]
    return nl_derivative_wrench(v, x, W)


def _rk4_step(f, x, h):
    k1 = f(x)
    k2 = f(x + (h / 2.0) * k1)
    k3 = f(x + (h / 2.0) * k2)
    k4 = f(x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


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


def nl_rk4(p, F, x0, dt, steps=None):
    """RK4 of the nonlinear model with rotor forces held over each step, clipped each step.

    Per step ``k``: ``Fc = clip_forces(p, F[k])``, ``W = M Fc`` (held), then one RK4 step of
    :func:`nl_derivative_wrench`. Vectorised over runs.

    Parameters
    ----------
    p : params (scalar or per-run)
    F : (T, 4) shared, (N, T, 4) per run, or (4,) constant with ``steps=T``
    x0 : (12,) or (N, 12)
    dt : float

    Returns
    -------
    x : (T+1, 12), or (N, T+1, 12) if any of ``F``, ``x0``, ``p`` is a batch.
    """
    v, F, T, X, n, batch = _nl_setup(p, F, x0, steps)
    out = np.empty((n, T + 1, 12))
    out[:, 0] = X.T
    with np.errstate(all="ignore"):
        _nl_steps(v, F, T, X, n, float(dt), out)
    return out if batch else out[0]


def nl_propagate(p, F, x0, dt, steps=None):
    """Final states only of :func:`nl_rk4` (memory O(N)); the benchmark's vectorised NumPy
    reference (N = 10,000, T = 1000).

    Returns
    -------
    x_T : (12,) or (N, 12)
    """
    v, F, T, X, n, batch = _nl_setup(p, F, x0, steps)
    with np.errstate(all="ignore"):
        X = _nl_steps(v, F, T, X, n, float(dt))
    return X.T.copy() if batch else X[:, 0].copy()


def nl_jacobian(p, x_eq=None, F_eq=None, eps=1e-6):
    """Central-difference Jacobians of :func:`nl_derivative` (no clipping).

    ``A[:, j] = (f(x + eps_j e_j, F) - f(x - eps_j e_j, F)) / (2 eps_j)`` with
    ``eps_j = eps * max(1, |x_j|)``; likewise ``B`` with respect to ``F``.
    Defaults: hover at the origin, ``x_eq = 0``, ``F_eq = m g / 4`` each.
    Accuracy O(eps^2) truncation plus O(1e-16 / eps) rounding (about 1e-9 relative).

    Returns
    -------
    A : (12, 12), B : (12, 4)
    """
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


# ---------------------------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------------------------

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


# ---------------------------------------------------------------------------------------------
# Monte Carlo (samples given, no noise)
# ---------------------------------------------------------------------------------------------

MonteCarloResult = namedtuple(
    "MonteCarloResult",
    ["final", "t", "mean", "std", "min", "max", "count", "diverged", "diverged_step",
     "saturated_steps"],
)
MonteCarloResult.__doc__ = """Result of :func:`montecarlo`.

final : (N, 12) final states (a diverged run: its frozen state)
t : (T+1,)
mean, std (ddof=0), min, max : (T+1, 12) over the runs active at each step (NaN if none)
count : (T+1,) int, number of runs in the statistics of each step
diverged : (N,) bool
diverged_step : (N,) int, first step at which the run was out of the envelope, -1 if never
saturated_steps : (N,) int, number of plant steps during which at least one rotor was clipped
"""

_SAMPLE_KEYS = ("mass", "inertia", "arm", "yaw_coeff", "max_rotor_force", "g", "x0")


def montecarlo(p_nom, K, samples, x_ref, dt, steps, plant="nonlinear", control_every=1,
               feedforward=None, linear_method="rk4", envelope=None):
    """Reference Monte Carlo with given per-run samples and no noise.

    Each run is the closed loop of :func:`closed_loop` (controller on ``p_nom``, nominal mixer,
    clipping with the run's own ``max_rotor_force``, RK4 of the plant with the run's own
    parameters), vectorised over runs, streaming: memory O(N 12 + T 12), never O(N T 12).

    Parameters
    ----------
    p_nom : params
        Nominal vehicle (controller design and allocation; defaults for missing sample keys).
    K : (4, 12)
    samples : mapping of per-run arrays
        ``"mass" (N,)``, ``"inertia" (N, 3)``, ``"arm" (N,)``, ``"yaw_coeff" (N,)``,
        ``"max_rotor_force" (N,)`` (inf = no limit), optionally ``"g" (N,)``, and ``"x0" (N, 12)``.
        Missing parameters come from ``p_nom``; a missing ``x0`` means zeros.
    x_ref, dt, steps, plant, control_every, feedforward, linear_method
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
        ``final (N, 12)``, ``t (T+1,)``, ``mean/std/min/max (T+1, 12)``, ``count (T+1,)``,
        ``diverged (N,)``, ``diverged_step (N,)``, ``saturated_steps (N,)``.
    """
    unknown = set(samples) - set(_SAMPLE_KEYS)
    if unknown:
        raise ValueError(f"samples[{sorted(unknown)[0]!r}]: unknown key (unknown: {sorted(unknown)})")
    p_true = {k: np.asarray(val, dtype=float) for k, val in samples.items() if k != "x0"}
    sizes = {np.asarray(val).shape[0] for val in samples.values()}
    if len(sizes) != 1:
        raise ValueError(f"samples: arrays have different numbers of runs {sorted(sizes)}")
    N = sizes.pop()
    x0 = np.asarray(samples["x0"], dtype=float) if "x0" in samples else np.zeros((N, 12))
    if p_true:
        p_true["layout"] = _get(p_nom, "layout")
    else:
        p_true = None
    cl = _ClosedLoop(p_nom, K, x0, x_ref, dt, steps, plant, p_true, control_every,
                     feedforward, linear_method)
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
        Xa = X[:, active]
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
