"""Linear models and their simulation: the 3DOF and 6DOF models, discretization, the discrete
simulation of one run or a batch, and RK4 of the linear model."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from ._common import _batch_inputs
from .params import _get, mixer

__all__ = [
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
]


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
