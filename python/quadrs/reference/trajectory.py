"""Trajectory references (flat outputs): minimum snap through waypoints, circle, Lissajous
(figure-eight), hover and sampled series.

Every reference has ``evaluate(t)`` returning a :class:`FlatOutput` (position and its first four
derivatives, yaw and its first two), vectorised over ``t``: for ``t`` of shape ``S`` the vectors
have shape ``S + (3,)`` and the yaw terms shape ``S`` (a scalar ``t`` gives ``(3,)`` and 0-d
arrays). The fields are named as the arguments of :func:`.flatness.flat_to_state`, so
``flat_to_state(*ref.evaluate(t), p)`` is the feed-forward along the reference.

Domain. Each reference is defined on ``[t_start, t_end]`` (attributes). Outside it, it *holds the
nearest end point at rest*: the position and yaw of that end, every derivative zero. For
:class:`MinimumSnap` (which starts and ends at rest) this keeps position, velocity, acceleration
and jerk continuous (the snap jumps to 0); for :class:`Circle` and :class:`Lissajous` (which do
not end at rest) the velocity jumps. ``t_start`` is 0 for the periodic shapes, ``times[0]`` for
:class:`MinimumSnap`, ``t[0]`` for :class:`Series`; :class:`Hover` is defined everywhere.

Frames: NED world (z down), yaw ``psi`` of the ZYX Euler angles (README "Conventions").

Only NumPy and SciPy (``scipy.interpolate.make_interp_spline`` for :class:`Series`) are used.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

__all__ = ["FlatOutput", "MinimumSnap", "Circle", "Lissajous", "Hover", "Series"]

#: Flat outputs at the times ``t``: ``pos, vel, acc, jerk, snap`` (``S + (3,)``) and
#: ``yaw, yaw_rate, yaw_acc`` (``S``), world frame (NED), SI units, radians.
FlatOutput = namedtuple("FlatOutput", ["pos", "vel", "acc", "jerk", "snap", "yaw", "yaw_rate", "yaw_acc"])


# ---------------------------------------------------------------------------------------------
# Argument checking (messages start with the argument's name)
# ---------------------------------------------------------------------------------------------


def _array(name, x):
    """``x`` as a float ndarray; TypeError naming ``name`` if it is not numeric."""
    if isinstance(x, (str, bytes)) or x is None:
        raise TypeError(f"{name}: must be an array of real numbers, got {type(x).__name__}")
    try:
        a = np.asarray(x)
    except (TypeError, ValueError) as e:  # ragged nested sequences
        raise TypeError(f"{name}: must be an array of real numbers ({e})") from None
    if a.dtype == object or not (np.issubdtype(a.dtype, np.number) or a.dtype == bool) or np.iscomplexobj(a):
        raise TypeError(f"{name}: must be an array of real numbers, got dtype {a.dtype}")
    return a.astype(float)


def _finite(name, a):
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite (NaN or inf found)")
    return a


def _scalar(name, x, positive=False):
    a = _array(name, x)
    if a.ndim != 0:
        raise ValueError(f"{name}: must be a scalar, got shape {a.shape}")
    _finite(name, a)
    if positive and not a > 0.0:
        raise ValueError(f"{name}: must be > 0, got {float(a)}")
    return float(a)


def _vector3(name, x):
    a = _finite(name, _array(name, x))
    if a.shape != (3,):
        raise ValueError(f"{name}: must have shape (3,), got {a.shape}")
    return a


def _times(t):
    return _finite("t", _array("t", t))


def _rest(t, pos, yaw):
    """FlatOutput holding ``pos`` (3,) and ``yaw`` at rest at the times ``t`` (shape S)."""
    S = np.shape(t)
    zero3 = np.zeros(S + (3,))
    zero = np.zeros(S)
    return FlatOutput(np.broadcast_to(pos, S + (3,)).copy(), zero3, zero3.copy(), zero3.copy(), zero3.copy(),
                      np.full(S, float(yaw)), zero, zero.copy())


class _Reference:
    """Base class: ``evaluate`` checks ``t``, evaluates inside ``[t_start, t_end]`` with
    ``_inside`` (on a flat array) and holds the nearest end at rest outside."""

    t_start = -math.inf
    t_end = math.inf

    def evaluate(self, t):
        """Flat outputs at the times ``t`` (scalar or array of any shape S).

        Returns
        -------
        FlatOutput
            ``pos, vel, acc, jerk, snap`` of shape ``S + (3,)``; ``yaw, yaw_rate, yaw_acc`` of
            shape ``S``. Outside ``[t_start, t_end]``: the nearest end point at rest.
        """
        t = _times(t)
        S = t.shape
        tf = t.reshape(-1)
        out = [np.zeros((tf.size, 3)) for _ in range(5)] + [np.zeros(tf.size) for _ in range(3)]
        inside = (tf >= self.t_start) & (tf <= self.t_end)
        if np.any(inside):
            vals = self._inside(tf[inside])
            for o, v in zip(out, vals):
                o[inside] = v
        for mask, end in ((tf < self.t_start, self.t_start), (tf > self.t_end, self.t_end)):
            if np.any(mask):
                hold = self._inside(np.array([end]))
                out[0][mask] = hold[0][0]
                out[5][mask] = hold[5][0]
        return FlatOutput(*(o.reshape(S + o.shape[1:]) for o in out))

    __call__ = evaluate

    def _inside(self, t):  # pragma: no cover - abstract
        raise NotImplementedError


# ---------------------------------------------------------------------------------------------
# Minimum snap
# ---------------------------------------------------------------------------------------------

#: Polynomial degree of every segment and its number of coefficients.
DEGREE = 7
_NC = DEGREE + 1


def _falling(k, j):
    """k (k-1) ... (k-j+1), the factor of the j-th derivative of s^k (0 if j > k)."""
    out = 1.0
    for i in range(j):
        out *= k - i
    return out


def _basis(s, j):
    """Row of the j-th derivative (in s) of [1, s, ..., s^7] at the scalar s."""
    return np.array([_falling(k, j) * s ** (k - j) if k >= j else 0.0 for k in range(_NC)])


def minimum_snap_system(durations):
    """The square linear system ``A c = b`` of the minimum-snap spline (``8 n`` unknowns).

    Segment ``i`` (duration ``T_i``) is ``p_i(t) = sum_k c[i, k] s^k`` with the *local normalised*
    time ``s = (t - t_i) / T_i`` in [0, 1], so ``d^j p / dt^j = T_i^-j d^j p / ds^j``. Rows:

    * start at rest: ``p_0^(j)(0) = 0`` for j = 1, 2, 3 (3 rows);
    * every segment passes its waypoints: ``p_i(0) = w_i``, ``p_i(1) = w_{i+1}`` (2 n rows);
    * each interior joint i (1 .. n-1) is C^6: ``p_{i-1}^(j)(1) - (T_{i-1}/T_i)^j p_i^(j)(0) = 0``
      for j = 1 .. 6 (the physical-time condition multiplied by ``T_{i-1}^j``; 6 (n-1) rows);
    * end at rest: ``p_{n-1}^(j)(1) = 0`` for j = 1, 2, 3 (3 rows).

    This is the closed form of the quadratic program "minimise sum_i int snap^2 dt subject to the
    waypoints, rest at both ends and continuity": its optimality (KKT) conditions make every
    segment of degree 7 (the Euler-Lagrange equation p^(8) = 0) and the joints C^6 (the natural
    conditions at a joint where only the position is fixed), which are the rows above.

    Parameters
    ----------
    durations : (n,) positive segment durations

    Returns
    -------
    A : (8 n, 8 n); and a function ``rhs(w)`` giving ``b`` (8 n, d) for waypoints ``w`` (n+1, d)
    """
    T = np.asarray(durations, dtype=float)
    n = T.size
    A = np.zeros((_NC * n, _NC * n))
    row = 0
    for j in (1, 2, 3):  # start at rest
        A[row, 0:_NC] = _basis(0.0, j)
        row += 1
    pos_rows = []
    for i in range(n):  # waypoints
        A[row, _NC * i:_NC * (i + 1)] = _basis(0.0, 0)
        A[row + 1, _NC * i:_NC * (i + 1)] = _basis(1.0, 0)
        pos_rows.append((row, i, row + 1, i + 1))
        row += 2
    for i in range(1, n):  # C^6 joints
        ratio = T[i - 1] / T[i]
        for j in range(1, 7):
            A[row, _NC * (i - 1):_NC * i] = _basis(1.0, j)
            A[row, _NC * i:_NC * (i + 1)] = -(ratio ** j) * _basis(0.0, j)
            row += 1
    for j in (1, 2, 3):  # end at rest
        A[row, _NC * (n - 1):] = _basis(1.0, j)
        row += 1
    assert row == _NC * n

    def rhs(w):
        b = np.zeros((_NC * n, w.shape[1]))
        for r0, i0, r1, i1 in pos_rows:
            b[r0] = w[i0]
            b[r1] = w[i1]
        return b

    return A, rhs


class MinimumSnap(_Reference):
    """Minimum-snap trajectory through waypoints: piecewise degree-7 polynomials, C^6 at the
    interior waypoints, starting and ending at rest.

    Parameters
    ----------
    waypoints : (M, 3) or (M, 4), M >= 2
        Positions ``[x, y, z]`` (NED, m), optionally with the yaw ``psi`` (rad) as a 4th column
        (used as given, not unwrapped: 350 deg -> 10 deg turns back by 340 deg; unwrap it first
        for the short way). Without it the yaw is 0 throughout.
    times : (M,) or None
        The times of the waypoints (s), strictly increasing. None: the time allocation below,
        starting at 0.
    speed : float > 0, default 1.0
        Nominal (average) speed of the time allocation (m/s).
    yaw_speed : float > 0, default 1.0
        Nominal (average) yaw rate of the time allocation (rad/s).

    Time allocation (``times=None``): segment i lasts ``T_i = max(L_i / speed, |dpsi_i| / yaw_speed)``
    with ``L_i`` the straight-line distance between waypoints i and i+1 and ``dpsi_i`` their yaw
    difference; a segment with ``T_i = 0`` (repeated waypoint) is an error. The speed is the
    average over the segment: a lone rest-to-rest segment peaks at 35/16 = 2.1875 times it.

    Boundary conditions: velocity, acceleration and jerk zero at the first and last waypoint
    (rest), snap free. Each axis and the yaw is its own minimum-snap problem on the same times
    (the yaw is thus a minimum-snap signal too, at rest at both ends).

    Attributes
    ----------
    times : (M,) waypoint times;  durations : (M-1,)
    coefficients : (M-1, 8, 4) ``c[i, k, a]``: axis a (x, y, z, yaw) of segment i is
        ``sum_k c[i, k, a] s^k`` with ``s = (t - times[i]) / durations[i]``.
    """

    def __init__(self, waypoints, times=None, speed=1.0, yaw_speed=1.0):
        w = _array("waypoints", waypoints)
        if w.ndim != 2 or w.shape[1] not in (3, 4):
            raise ValueError(f"waypoints: must have shape (M, 3) or (M, 4), got {w.shape}")
        if w.shape[0] < 2:
            raise ValueError(f"waypoints: need at least two waypoints, got {w.shape[0]}")
        _finite("waypoints", w)
        if w.shape[1] == 3:
            w = np.concatenate([w, np.zeros((w.shape[0], 1))], axis=1)
        self.waypoints = w
        if times is None:
            speed = _scalar("speed", speed, positive=True)
            yaw_speed = _scalar("yaw_speed", yaw_speed, positive=True)
            length = np.linalg.norm(np.diff(w[:, :3], axis=0), axis=1)
            turn = np.abs(np.diff(w[:, 3]))
            T = np.maximum(length / speed, turn / yaw_speed)
            if np.any(T < 1e-9):  # the shortest segment the allocation makes, s
                i = int(np.argmax(T < 1e-9))
                raise ValueError(f"waypoints: waypoints {i} and {i + 1} coincide (a segment of {T[i]:e} s, "
                                 "under 1e-9 s); remove one or give times")
            times = np.concatenate([[0.0], np.cumsum(T)])
        else:
            times = _array("times", times)
            if times.shape != (w.shape[0],):
                raise ValueError(f"times: must have shape (M,) = ({w.shape[0]},), one per waypoint, "
                                 f"got {times.shape}")
            _finite("times", times)
            if np.any(np.diff(times) <= 0.0):
                raise ValueError("times: must be strictly increasing")
        self.times = times
        self.durations = np.diff(times)
        self.t_start, self.t_end = float(times[0]), float(times[-1])
        A, rhs = minimum_snap_system(self.durations)
        c = np.linalg.solve(A, rhs(w))
        c = c + np.linalg.solve(A, rhs(w) - A @ c)  # one step of iterative refinement
        self.coefficients = c.reshape(self.durations.size, _NC, 4)

    def _inside(self, t):
        n = self.durations.size
        i = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, n - 1)
        Ti = self.durations[i]
        s = (t - self.times[i]) / Ti
        c = self.coefficients[i]  # (N, 8, 4)
        ders = []
        for j in range(5):
            # d^j/dt^j sum_k c_k s^k = T^-j sum_{k>=j} k!/(k-j)! c_k s^(k-j), by Horner in s
            acc = np.zeros((t.size, 4))
            for k in range(DEGREE, j - 1, -1):
                acc = acc * s[:, None] + _falling(k, j) * c[:, k, :]
            ders.append(acc / Ti[:, None] ** j)
        return (ders[0][:, :3], ders[1][:, :3], ders[2][:, :3], ders[3][:, :3], ders[4][:, :3],
                ders[0][:, 3], ders[1][:, 3], ders[2][:, 3])


# ---------------------------------------------------------------------------------------------
# Analytic shapes
# ---------------------------------------------------------------------------------------------


def _duration(duration):
    return math.inf if duration is None else _scalar("duration", duration, positive=True)


class Circle(_Reference):
    """Horizontal circle at constant speed::

        pos(t) = center + radius [cos(w t + phase), sin(w t + phase), 0],  w = 2 pi / period

    The angle runs from +x (north) towards +y (east): clockwise seen from above in NED.
    Derivatives analytic: ``d^j/dt^j`` turns the angle by ``j pi / 2`` and scales by ``w^j``.
    Yaw constant ``yaw``. Defined on ``[0, duration]`` (``duration=None``: for every t >= 0);
    before 0 / after ``duration`` it holds the start / end point at rest.

    Parameters
    ----------
    radius : float > 0 (m);  period : float > 0 (s);  center : (3,), default origin;
    phase : float (rad), default 0;  yaw : float (rad), default 0;  duration : float > 0 or None
    """

    def __init__(self, radius, period, center=(0.0, 0.0, 0.0), phase=0.0, yaw=0.0, duration=None):
        self.radius = _scalar("radius", radius, positive=True)
        self.period = _scalar("period", period, positive=True)
        self.center = _vector3("center", center)
        self.phase = _scalar("phase", phase)
        self.yaw = _scalar("yaw", yaw)
        self.t_start, self.t_end = 0.0, _duration(duration)

    def _inside(self, t):
        w = 2.0 * math.pi / self.period
        ang = w * t + self.phase
        ders = []
        for j in range(5):
            a = ang + j * math.pi / 2.0
            d = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=-1) * (self.radius * w ** j)
            ders.append(d)
        ders[0] = ders[0] + self.center
        z = np.zeros_like(t)
        return (*ders, np.full_like(t, self.yaw), z, z.copy())


class Lissajous(_Reference):
    """Lissajous curve, by default the figure-eight::

        pos_a(t) = center_a + amplitude_a sin(2 pi ratio_a t / period + phase_a),  a = x, y, z

    with ``ratio = (1, 2, 0)``: one figure-eight (x once, y twice) per ``period``, crossing the
    centre at t = 0 heading +x and +y. An axis with ratio 0 stays at ``center_a +
    amplitude_a sin(phase_a)``. Derivatives analytic (``d^j/dt^j sin(w t + f) = w^j sin(w t + f +
    j pi / 2)``). Yaw constant ``yaw``. Domain ``[0, duration]`` as :class:`Circle`.

    Parameters
    ----------
    amplitude : (3,) (m);  period : float > 0 (s);  center : (3,), default origin;
    ratio : (3,) non-negative, default (1, 2, 0);  phase : (3,) (rad), default 0;
    yaw : float (rad), default 0;  duration : float > 0 or None
    """

    def __init__(self, amplitude, period, center=(0.0, 0.0, 0.0), ratio=(1.0, 2.0, 0.0), phase=(0.0, 0.0, 0.0),
                 yaw=0.0, duration=None):
        self.amplitude = _vector3("amplitude", amplitude)
        self.period = _scalar("period", period, positive=True)
        self.center = _vector3("center", center)
        self.ratio = _vector3("ratio", ratio)
        if np.any(self.ratio < 0.0):
            raise ValueError("ratio: must be >= 0")
        self.phase = _vector3("phase", phase)
        self.yaw = _scalar("yaw", yaw)
        self.t_start, self.t_end = 0.0, _duration(duration)

    def _inside(self, t):
        w = 2.0 * math.pi * self.ratio / self.period  # (3,)
        ang = t[:, None] * w + self.phase
        ders = [np.sin(ang + j * math.pi / 2.0) * (self.amplitude * w ** j) for j in range(5)]
        ders[0] = ders[0] + self.center
        z = np.zeros_like(t)
        return (*ders, np.full_like(t, self.yaw), z, z.copy())


class Hover(_Reference):
    """Hold ``point`` (3,) (NED, m) with yaw ``yaw`` (rad), every derivative zero, at every t."""

    def __init__(self, point, yaw=0.0):
        self.point = _vector3("point", point)
        self.yaw = _scalar("yaw", yaw)

    def _inside(self, t):
        r = _rest(t, self.point, self.yaw)
        return tuple(r)


class Series(_Reference):
    """Sampled positions (and yaw) made a reference by interpolating quintic splines.

    Each axis (and the yaw) is the quintic (degree-5) spline with knots at the sample times that
    passes through every sample, C^4 (the snap is continuous and piecewise linear), with the
    "natural" end conditions: 3rd and 4th derivatives (jerk and snap) zero at both ends
    (``scipy.interpolate.make_interp_spline(t, y, k=5, bc_type=([(3, 0), (4, 0)], [(3, 0), (4, 0)]))``;
    the spline is unique, so any construction of it gives the same values).

    Limits: it interpolates, it does not smooth: noise in the samples is amplified by about
    ``h^-j`` in the j-th derivative (h the sample spacing), so filter noisy data first. For smooth
    data the j-th derivative is accurate to O(h^(6-j)) away from the ends; within a few samples
    of the ends the natural conditions (jerk = snap = 0 there) are an error unless the data
    really ends so. Velocity and acceleration at the ends are whatever the data implies; beyond
    the ends it holds the end points at rest (the velocity may jump).

    Parameters
    ----------
    t : (N,) strictly increasing sample times (s), N >= 3
    positions : (N, 3) (NED, m)
    yaw : None (0 throughout) or (N,) (rad, used as given)
    """

    def __init__(self, t, positions, yaw=None):
        from scipy.interpolate import make_interp_spline

        t = _finite("t", _array("t", t))
        if t.ndim != 1:
            raise ValueError(f"t: must have shape (N,), got {t.shape}")
        if t.size < 2:
            raise ValueError(f"t: need at least three samples, got {t.size}")
        if np.any(np.diff(t) <= 0.0):
            raise ValueError("t: must be strictly increasing")
        pos = _array("positions", positions)
        if pos.shape != (t.size, 3):
            raise ValueError(f"positions: must have shape (N, 3) = ({t.size}, 3), got {pos.shape}")
        _finite("positions", pos)
        if yaw is None:
            psi = np.zeros(t.size)
        else:
            psi = _array("yaw", yaw)
            if psi.shape != (t.size,):
                raise ValueError(f"yaw: must have shape (N,) = ({t.size},), got {psi.shape}")
            _finite("yaw", psi)
        if t.size < 3:  # through two samples the natural quintic is not unique (any parabola)
            raise ValueError(f"t: need at least three samples, got {t.size} (through two the natural quintic "
                             "spline is not unique)")
        self.t, self.positions, self.yaw = t, pos, psi
        self.t_start, self.t_end = float(t[0]), float(t[-1])
        zero = np.zeros(4)
        natural = ([(3, zero), (4, zero)], [(3, zero), (4, zero)])
        self._spline = make_interp_spline(t, np.concatenate([pos, psi[:, None]], axis=1), k=5, bc_type=natural)
        self._ders = [self._spline] + [self._spline.derivative(j) for j in range(1, 5)]

    def _inside(self, t):
        d = [f(t) for f in self._ders]
        return (d[0][:, :3], d[1][:, :3], d[2][:, :3], d[3][:, :3], d[4][:, :3], d[0][:, 3], d[1][:, 3], d[2][:, 3])
