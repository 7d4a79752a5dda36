"""Private helpers shared by the modules of the reference package (defined here once).

* :func:`_batch_inputs`: a batch function's input argument as ``(T, m)`` or ``(N, T, m)``
  (used by the linear and the nonlinear batch functions).
* :func:`_rk4_step`: one classic RK4 step of ``x' = f(x)`` (the nonlinear model and the
  closed-loop plants).
* :class:`_RunMatrices` and :func:`_per_run_matvec`: shared or per-run matrices applied in
  the column layout of the batch kernels (states ``(12, N)``, forces ``(4, N)``).
"""

from __future__ import annotations

import numpy as np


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


def _rk4_step(f, x, h):
    k1 = f(x)
    k2 = f(x + (h / 2.0) * k1)
    k3 = f(x + (h / 2.0) * k2)
    k4 = f(x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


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
