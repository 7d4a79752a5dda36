"""The tracked closed loop, in plain NumPy: feed-forward from differential flatness at the RK4
stage times plus state feedback on the error to the reference state (README "Trajectory
tracking").

Per control instant k (every ``control_every`` steps) the feedback ``K (x[k] - x_ref(t_k))`` is
computed and held. Within each plant step, at the stage times ``t_k, t_k + dt/2, t_k + dt``::

    U(t)  = U_ff(t) - K (x[k_c] - x_ref(t_kc))        U_ff(t) = W_ff(t) - [m_nom g, 0, 0, 0]
    F(t)  = clip(M_nom^-1 (U(t) + [m_nom g, 0, 0, 0]), 0, F_max,true)

and the true vehicle's rigid body is integrated by RK4 with the wrench ``M_true F(t)`` of each
stage (stages 2 and 3 at ``t_k + dt/2``). ``W_ff`` and ``x_ref`` come from
:func:`.flatness.flat_to_state` of the reference's flat outputs on the nominal vehicle (with its
rotor drag when it has any). Nonlinear rigid body without effects or with drag only; no
disturbance. Written from the equations above, independently of the Rust kernel.
"""

from __future__ import annotations

import numpy as np

from .flatness import flat_to_state
from .nonlinear import nl_derivative_wrench
from .params import mixer

__all__ = ["tracking_tables", "tracked_closed_loop"]


def _get(p, name):
    return p[name] if isinstance(p, dict) else getattr(p, name)


def _drag(p):
    d = np.asarray(_get(p, "drag") if _has(p, "drag") else np.zeros(3), dtype=float)
    return d if np.any(d != 0) else None


def _has(p, name):
    return (name in p) if isinstance(p, dict) else hasattr(p, name)


def tracking_tables(traj, p_nominal, dt, steps):
    """``(x_ref (T+1, 12) at t_k, U_ff (2T+1, 4) at t = j dt/2)`` of the reference ``traj``
    (an object of :mod:`.trajectory`) on the nominal vehicle."""
    t = np.arange(2 * steps + 1) * (dt / 2.0)
    fs = flat_to_state(*traj.evaluate(t), p_nominal, drag=_drag(p_nominal))
    u_ff = np.array(fs.wrench, dtype=float)
    u_ff[:, 0] -= float(_get(p_nominal, "mass")) * float(_get(p_nominal, "g"))
    return np.asarray(fs.state)[0::2], u_ff


def tracked_closed_loop(p_nominal, K, x0, traj, dt, steps, p_true=None, control_every=1):
    """Fly runs from ``x0`` (12,) or (N, 12) along ``traj``; returns the states (N, T+1, 12) and
    the rotor forces commanded at the step starts (N, T, 4). ``p_true``: the flown vehicle
    (default the nominal one)."""
    p_true = p_nominal if p_true is None else p_true
    x_ref, u_ff = tracking_tables(traj, p_nominal, dt, steps)
    X = np.atleast_2d(np.asarray(x0, dtype=float)).copy()
    n = X.shape[0]
    K = np.asarray(K, dtype=float).reshape(4, 12)
    minv = np.linalg.inv(mixer(p_nominal))
    hover = np.array([float(_get(p_nominal, "mass")) * float(_get(p_nominal, "g")), 0.0, 0.0, 0.0])
    m_true = mixer(p_true)
    fmax = _get(p_true, "max_rotor_force")
    fmax = np.inf if fmax is None else float(fmax)
    xs = np.empty((n, steps + 1, 12))
    fs = np.empty((n, steps, 4))
    xs[:, 0] = X
    ke = np.zeros((n, 4))

    def forces(j):
        u = u_ff[j][None, :] - ke
        return np.clip((u + hover) @ minv.T, 0.0, fmax)

    def f(x, w):
        return nl_derivative_wrench(p_true, x, w)

    for k in range(steps):
        if k % control_every == 0:
            ke = (X - x_ref[k]) @ K.T
        w0, wh, w1 = (forces(2 * k + s) @ m_true.T for s in range(3))
        fs[:, k] = forces(2 * k)
        k1 = f(X, w0)
        k2 = f(X + 0.5 * dt * k1, wh)
        k3 = f(X + 0.5 * dt * k2, wh)
        k4 = f(X + dt * k3, w1)
        X = X + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs[:, k + 1] = X
    return xs, fs
