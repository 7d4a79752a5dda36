"""Differential flatness of the nonlinear rigid body (with optional rotor drag): the full state,
thrust and body torques from the flat outputs (position and yaw with their derivatives).

Model (README "Conventions", docs/effects.md; NED, z down, ``R = Rz(psi) Ry(theta) Rx(phi)`` body
to world, thrust ``T`` along body ``-z``, ``e3 = [0, 0, 1]``, columns of R ``x_B, y_B, z_B``)::

    p' = v
    m v' = m g e3 - T z_B - R diag(kx, ky, kz) R^T v          (rotor drag, air at rest)
    [phi', theta', psi'] = W(phi, theta) [p, q, r]
    I w' = tau - w x I w,   I = diag(Ix, Iy, Iz)

Derivation (written from these equations). Write ``f = m (g e3 - a)`` and, per body axis,
``alpha = f - kx v``, ``beta = f - ky v``, ``gamma = f - kz v``. Projecting the force balance
on the body axes (``R diag(k) R^T v = sum_i k_i (b_i . v) b_i``) gives exactly::

    x_B . alpha = 0,   y_B . beta = 0,   T = z_B . gamma

and ZYX Euler angles make ``x_B`` orthogonal to ``y_C = [-sin psi, cos psi, 0]``. Hence (the
branch through hover, upright, |theta| < pi/2)::

    x_B = (y_C x alpha) / |y_C x alpha|,  y_B = (beta x x_B) / |beta x x_B|,  z_B = x_B x y_B

(Faessler, Franchi and Scaramuzza, RA-L 2018, eqs. for x_B, y_B, z_B and c; without drag
``alpha = beta = gamma = f`` and ``z_B = f / |f|``, ``T = |f|``). Euler angles:
``phi = atan2(R[2,1], R[2,2])``, ``theta = atan2(-R[2,0], hypot(R[0,0], R[1,0]))``, ``psi = yaw``
(as given, not wrapped).

Body rates: differentiating the three constraints ``x_B . y_C = 0``, ``x_B . alpha = 0``,
``y_B . beta = 0`` with ``x_B' = r y_B - q z_B``, ``y_B' = -r x_B + p z_B``, ``z_B' = q x_B - p y_B``
and ``y_C' = -psi' x_C`` (``x_C = [cos psi, sin psi, 0]``) gives the linear system
``G w = h``::

    [ 0,          -z_B.alpha,  y_B.alpha ]       [ -x_B . alpha'        ]
    [ z_B.beta,    0,         -x_B.beta  ] w  =  [ -y_B . beta'         ]
    [ 0,          -z_B.y_C,    y_B.y_C   ]       [ psi' (x_B . x_C)     ]

with ``alpha' = -m j - kx a``, ``beta' = -m j - ky a`` (j the jerk). Angular acceleration: its time
derivative, ``G w' = h' - G' w``, with ``alpha'' = -m s - kx j`` (s the snap) and ``psi''``; the
derivatives of every entry of G and h follow from the same axis derivatives (see the code).
Torques: ``tau = I w' + w x I w``.

Exactness: for the model above every output is exact (no approximation, no small-angle or
small-drag assumption; the rows above are identities of that model). Not modelled, as in the
simulator: wind (air at rest: ``v_rel = v``), the quadratic and angular drag of docs/effects.md,
motor lag, and Faessler's rotor-drag torques and thrust dependence on the horizontal speed.
Singular where the thrust direction is undefined (``y_C x alpha = 0`` or ``beta x x_B = 0``, e.g. free
fall) or ``cos(phi) = 0`` (``G`` singular): a ValueError names ``acc``.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from .params import _get

__all__ = ["FlatState", "flat_to_state"]

#: ``state`` (..., 12) ``[x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]`` (body rates, the
#: nonlinear model's state); ``wrench`` (..., 4) ``[T, tau_x, tau_y, tau_z]`` (total thrust N,
#: body torques N m); ``rotation`` (..., 3, 3) R body to world; ``angular_acceleration`` (..., 3)
#: ``[p', q', r']``.
FlatState = namedtuple("FlatState", ["state", "wrench", "rotation", "angular_acceleration"])


def _real(name, x):
    if isinstance(x, (str, bytes)) or x is None:
        raise TypeError(f"{name}: must be an array of real numbers, got {type(x).__name__}")
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as e:
        raise TypeError(f"{name}: must be an array of real numbers ({e})") from None
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool) or np.iscomplexobj(a):
        raise TypeError(f"{name}: must be an array of real numbers, got dtype {a.dtype}")
    a = a.astype(float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite (NaN or inf found)")
    return a


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _unit(name, v, scale):
    n = np.linalg.norm(v, axis=-1)
    bad = ~(n > 1e-12 * scale)
    if np.any(bad):
        i = int(np.argmax(bad.reshape(-1)))
        raise ValueError(f"{name}: the thrust direction is undefined at sample {i} (free fall, or drag cancelling "
                         "gravity and acceleration): the flatness map is singular there")
    return v / n[..., None]


def flat_to_state(pos, vel, acc, jerk, snap, yaw, yaw_rate, yaw_acc, params, drag=None):
    """State, wrench and attitude of the rigid body flying the flat outputs (see the module).

    Parameters
    ----------
    pos, vel, acc, jerk, snap : (3,) or (N, 3), all the same shape
        Position (NED, m) and its first four time derivatives.
    yaw, yaw_rate, yaw_acc : scalar or (N,), the leading shape of ``pos``
        psi (rad) and its first two derivatives.
    params : params object or mapping (scalar ``mass``, ``inertia`` (3 values), ``g``; other fields
        ignored, in particular its ``drag``: drag is only the argument below).
    drag : None or (3,)
        ``(kx, ky, kz)`` (N s/m) of the rotor drag ``-R diag(k) R^T v``; None: no drag (same numbers
        as ``(0, 0, 0)``).

    Returns
    -------
    FlatState
        ``state`` (N, 12), ``wrench`` (N, 4), ``rotation`` (N, 3, 3), ``angular_acceleration``
        (N, 3); without the N axis for (3,) inputs.
    """
    vecs = {}
    for name, x in (("pos", pos), ("vel", vel), ("acc", acc), ("jerk", jerk), ("snap", snap)):
        a = _real(name, x)
        if a.ndim not in (1, 2) or a.shape[-1] != 3:
            raise ValueError(f"{name}: must have shape (3,) or (N, 3), got {a.shape}")
        if name != "pos" and a.shape != vecs["pos"].shape:
            raise ValueError(f"{name}: must have the shape of pos {vecs['pos'].shape}, got {a.shape}")
        vecs[name] = a
    single = vecs["pos"].ndim == 1
    lead = vecs["pos"].shape[:-1]
    scal = {}
    for name, x in (("yaw", yaw), ("yaw_rate", yaw_rate), ("yaw_acc", yaw_acc)):
        a = _real(name, x)
        if a.shape != lead:
            raise ValueError(f"{name}: must have shape {lead} (the leading shape of pos), got {a.shape}")
        scal[name] = a
    m = float(_get(params, "mass"))
    g = float(_get(params, "g"))
    inertia = np.asarray(_get(params, "inertia"), dtype=float).reshape(3)
    if drag is None:
        k = np.zeros(3)
    else:
        k = _real("drag", drag)
        if k.shape != (3,):
            raise ValueError(f"drag: must be (kx, ky, kz), shape (3,), got {k.shape}")

    v, a, j, s = (vecs[n].reshape(-1, 3) for n in ("vel", "acc", "jerk", "snap"))
    psi, dpsi, ddpsi = (scal[n].reshape(-1) for n in ("yaw", "yaw_rate", "yaw_acc"))
    e3 = np.array([0.0, 0.0, 1.0])

    f = m * (g * e3 - a)
    alpha, beta, gamma = f - k[0] * v, f - k[1] * v, f - k[2] * v
    dalpha, dbeta = -m * j - k[0] * a, -m * j - k[1] * a
    ddalpha, ddbeta = -m * s - k[0] * j, -m * s - k[1] * j

    cp, sp = np.cos(psi), np.sin(psi)
    zero = np.zeros_like(psi)
    xC = np.stack([cp, sp, zero], -1)
    yC = np.stack([-sp, cp, zero], -1)

    scale = m * g
    xB = _unit("acc", np.cross(yC, alpha), scale)
    yB = _unit("acc", np.cross(beta, xB), scale)
    zB = np.cross(xB, yB)
    R = np.stack([xB, yB, zB], axis=-1)  # columns
    thrust = _dot(zB, gamma)

    phi = np.arctan2(R[:, 2, 1], R[:, 2, 2])
    theta = np.arctan2(-R[:, 2, 0], np.hypot(R[:, 0, 0], R[:, 1, 0]))

    # body rates: G w = h
    a_y, a_z = _dot(yB, alpha), _dot(zB, alpha)  # x_B . alpha = 0
    b_x, b_z = _dot(xB, beta), _dot(zB, beta)  # y_B . beta = 0
    zc, yc = _dot(zB, yC), _dot(yB, yC)
    G = np.zeros((psi.size, 3, 3))
    G[:, 0, 1], G[:, 0, 2] = -a_z, a_y
    G[:, 1, 0], G[:, 1, 2] = b_z, -b_x
    G[:, 2, 1], G[:, 2, 2] = -zc, yc
    h = np.stack([-_dot(xB, dalpha), -_dot(yB, dbeta), dpsi * _dot(xB, xC)], -1)
    det = -b_z * (-a_z * yc + a_y * zc)
    if np.any(~(np.abs(det) > 1e-12 * scale * scale)):
        i = int(np.argmax(~(np.abs(det) > 1e-12 * scale * scale)))
        raise ValueError(f"acc: the body rates are undefined at sample {i} (roll at +-90 degrees or no thrust "
                         "component): the flatness map is singular there")
    w = np.linalg.solve(G, h[..., None])[..., 0]
    p, q, r = w[:, 0], w[:, 1], w[:, 2]

    # angular acceleration: G w' = h' - G' w, from the axis derivatives
    dxB = r[:, None] * yB - q[:, None] * zB
    dyB = -r[:, None] * xB + p[:, None] * zB
    dzB = q[:, None] * xB - p[:, None] * yB
    dyC = -dpsi[:, None] * xC
    dxC = dpsi[:, None] * yC
    dG = np.zeros_like(G)
    dG[:, 0, 1] = -(_dot(dzB, alpha) + _dot(zB, dalpha))
    dG[:, 0, 2] = _dot(dyB, alpha) + _dot(yB, dalpha)
    dG[:, 1, 0] = _dot(dzB, beta) + _dot(zB, dbeta)
    dG[:, 1, 2] = -(_dot(dxB, beta) + _dot(xB, dbeta))
    dG[:, 2, 1] = -(_dot(dzB, yC) + _dot(zB, dyC))
    dG[:, 2, 2] = _dot(dyB, yC) + _dot(yB, dyC)
    dh = np.stack(
        [
            -(_dot(dxB, dalpha) + _dot(xB, ddalpha)),
            -(_dot(dyB, dbeta) + _dot(yB, ddbeta)),
            ddpsi * _dot(xB, xC) + dpsi * (_dot(dxB, xC) + _dot(xB, dxC)),
        ],
        -1,
    )
    dw = np.linalg.solve(G, (dh - np.einsum("nij,nj->ni", dG, w))[..., None])[..., 0]
    Iw = inertia * w
    tau = inertia * dw + np.cross(w, Iw)

    state = np.concatenate([vecs["pos"].reshape(-1, 3), v, np.stack([phi, theta, psi], -1), w], axis=1)
    wrench = np.concatenate([thrust[:, None], tau], axis=1)
    if single:
        return FlatState(state[0], wrench[0], R[0], dw[0])
    return FlatState(state, wrench, R, dw)
