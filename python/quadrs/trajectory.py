"""Trajectory references (flat outputs) and their differential-flatness feed-forward, in Rust
(``docs/trajectory.md``).

Every reference has ``t_start``, ``t_end``, ``evaluate(t)`` returning a :class:`FlatOutput`
(position and its first four derivatives, yaw and its first two), vectorised over ``t`` of any
shape ``S`` (vectors ``S + (3,)``, yaw terms ``S``), and ``feedforward(t, params)`` returning a
:class:`FlatState` (the state ``S + (12,)`` ``[x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]``,
the wrench ``S + (4,)`` ``[T, tau_x, tau_y, tau_z]``, the rotation ``S + (3, 3)`` and the angular
acceleration ``S + (3,)``) of the vehicle flying it, with its rotor drag and angular damping.

Domain: outside ``[t_start, t_end]`` a reference holds the nearest end point at rest.
Frames: NED world (z down), ZYX Euler angles (README "Conventions").

The rules (shapes, values, the time allocation, the spline conditions) are the Rust core's
(``src/trajectory/``); this module only converts types. The NumPy reference of the same
references is ``quadrs.reference.trajectory``.
"""

from __future__ import annotations

from typing import Any, Dict, NamedTuple, Optional, Tuple

import numpy as np

from . import _core
from ._validate import as_float_array, flag

__all__ = ["FlatOutput", "FlatState", "Reference", "MinimumSnap", "Circle", "Lissajous", "Hover", "Series",
           "from_dict"]

_ANY_NDIM = tuple(range(33))


class FlatOutput(NamedTuple):
    """Flat outputs at the times ``t`` (shape S): world frame (NED), SI units, radians."""

    pos: np.ndarray  #: S + (3,)
    vel: np.ndarray  #: S + (3,)
    acc: np.ndarray  #: S + (3,)
    jerk: np.ndarray  #: S + (3,)
    snap: np.ndarray  #: S + (3,)
    yaw: np.ndarray  #: S
    yaw_rate: np.ndarray  #: S
    yaw_acc: np.ndarray  #: S


class FlatState(NamedTuple):
    """The vehicle flying the flat outputs at the times ``t`` (shape S)."""

    state: np.ndarray  #: S + (12,): [x, y, z, vx, vy, vz, phi, theta, psi, p, q, r]
    wrench: np.ndarray  #: S + (4,): [T, tau_x, tau_y, tau_z] (N, N m, body frame)
    rotation: np.ndarray  #: S + (3, 3): R body to world
    angular_acceleration: np.ndarray  #: S + (3,): [p', q', r']


def _floats(name: str, value: Any) -> np.ndarray:
    """``value`` as a float64 array of any shape (a private copy: the caller's array is never
    kept nor written); the core checks its shape and values."""
    return np.array(as_float_array(name, value, _ANY_NDIM, finite=False), dtype=np.float64, order="C")


def _optional(name: str, value: Any) -> Optional[np.ndarray]:
    return None if value is None else _floats(name, value)


def _float(a: np.ndarray) -> float:
    return float(a)


class Reference:
    """Base class of the references: evaluation and feed-forward by the Rust core."""

    _ref: _core.Reference

    @property
    def t_start(self) -> float:
        """Start of the domain (s); ``-inf`` for :class:`Hover`."""
        return self._ref.t_start

    @property
    def t_end(self) -> float:
        """End of the domain (s); ``inf`` for :class:`Hover` and shapes without a duration."""
        return self._ref.t_end

    def evaluate(self, t: Any) -> FlatOutput:
        """Flat outputs at the times ``t`` (scalar or any shape S); outside ``[t_start, t_end]``
        the nearest end point at rest."""
        return FlatOutput(*self._ref.evaluate(_floats("t", t)))

    __call__ = evaluate

    def feedforward(self, t: Any, params: Any, drag: bool = True) -> FlatState:
        """State, wrench, rotation and angular acceleration of the vehicle ``params`` (a
        :class:`~quadrs.QuadParams`) flying the reference at the times ``t`` (any shape S).

        With ``drag`` (default) the map includes the vehicle's rotor drag ``params.drag`` and
        angular damping ``params.angular_drag`` (air at rest); its quadratic drag and motor lag
        are not part of the map. ``drag=False``: the ideal rigid body. ``ValueError`` naming
        ``acc`` where the map is singular (no thrust direction, e.g. free fall; roll at ±90°).
        """
        return FlatState(*self._ref.feedforward(_floats("t", t), params, flag("drag", drag)))

    def _args(self) -> Tuple[Any, ...]:  # pragma: no cover - abstract
        raise NotImplementedError

    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        return (type(self), self._args())

    def _named_args(self) -> Dict[str, Any]:
        import inspect

        names = list(inspect.signature(type(self)).parameters)
        return {n: (v.tolist() if isinstance(v, np.ndarray) else v) for n, v in zip(names, self._args())}

    def to_dict(self) -> Dict[str, Any]:
        """The reference as plain data (JSON-able): ``{"kind": class name, **constructor
        arguments}``; :func:`from_dict` rebuilds it (the same bits)."""
        return {"kind": type(self).__name__, **self._named_args()}

    def __repr__(self) -> str:
        parts = [f"{n}={v!r}" for n, v in self._named_args().items()]
        return f"{type(self).__name__}({', '.join(parts)})"


class MinimumSnap(Reference):
    """Minimum-snap trajectory through waypoints: piecewise degree-7 polynomials, C^6 at the
    interior waypoints, at rest (velocity, acceleration, jerk zero) at the first and last.

    Parameters
    ----------
    waypoints : (M, 3) or (M, 4), M >= 2
        Positions ``[x, y, z]`` (NED, m), optionally with the yaw (rad, used as given) as a 4th
        column; without it the yaw is 0.
    times : (M,) or None
        Waypoint times (s), strictly increasing. None: segment i lasts
        ``max(L_i / speed, |dpsi_i| / yaw_speed)`` (``L_i`` the straight-line distance), from 0.
    speed, yaw_speed : float > 0
        Average speed (m/s) and yaw rate (rad/s) of the time allocation.

    Attributes
    ----------
    waypoints (M, 4), times (M,), durations (M-1,), coefficients (M-1, 8, 4): axis a (x, y, z,
    yaw) of segment i is ``sum_k c[i, k, a] s^k``, ``s = (t - times[i]) / durations[i]``.
    """

    def __init__(self, waypoints: Any, times: Any = None, speed: Any = 1.0, yaw_speed: Any = 1.0) -> None:
        w = _floats("waypoints", waypoints)
        tt = _optional("times", times)
        self._speed, self._yaw_speed = _floats("speed", speed), _floats("yaw_speed", yaw_speed)
        self._ref = _core.Reference.minimum_snap(w, tt, self._speed, self._yaw_speed)
        self._times_given = tt is not None
        self.waypoints = w if w.shape[1] == 4 else np.concatenate([w, np.zeros((w.shape[0], 1))], axis=1)
        spline = self._ref.spline()
        assert spline is not None
        self.times, self.durations, self.coefficients = spline

    def _args(self) -> Tuple[Any, ...]:
        return (self.waypoints, self.times if self._times_given else None, _float(self._speed),
                _float(self._yaw_speed))


class Circle(Reference):
    """Horizontal circle at constant speed::

        pos(t) = center + radius [cos(w t + phase), sin(w t + phase), 0],  w = 2 pi / period

    (from +x towards +y: clockwise seen from above in NED), constant yaw ``yaw``; defined on
    ``[0, duration]`` (``duration=None``: every t >= 0).
    """

    def __init__(self, radius: Any, period: Any, center: Any = (0.0, 0.0, 0.0), phase: Any = 0.0, yaw: Any = 0.0,
                 duration: Any = None) -> None:
        r, p, c, ph, y = (_floats(n, v) for n, v in
                          (("radius", radius), ("period", period), ("center", center), ("phase", phase), ("yaw", yaw)))
        d = _optional("duration", duration)
        self._ref = _core.Reference.circle(r, p, c, ph, y, d)
        self.radius, self.period, self.center = _float(r), _float(p), c
        self.phase, self.yaw = _float(ph), _float(y)
        self._duration = None if d is None else _float(d)

    def _args(self) -> Tuple[Any, ...]:
        return (self.radius, self.period, self.center, self.phase, self.yaw, self._duration)


class Lissajous(Reference):
    """Lissajous curve, by default the figure-eight::

        pos_a(t) = center_a + amplitude_a sin(2 pi ratio_a t / period + phase_a)

    with ``ratio = (1, 2, 0)`` (one eight per ``period``), constant yaw ``yaw``; defined on
    ``[0, duration]`` as :class:`Circle`.
    """

    def __init__(self, amplitude: Any, period: Any, center: Any = (0.0, 0.0, 0.0), ratio: Any = (1.0, 2.0, 0.0),
                 phase: Any = (0.0, 0.0, 0.0), yaw: Any = 0.0, duration: Any = None) -> None:
        a, p, c, r, ph, y = (_floats(n, v) for n, v in
                             (("amplitude", amplitude), ("period", period), ("center", center), ("ratio", ratio),
                              ("phase", phase), ("yaw", yaw)))
        d = _optional("duration", duration)
        self._ref = _core.Reference.lissajous(a, p, c, r, ph, y, d)
        self.amplitude, self.period, self.center, self.ratio, self.phase = a, _float(p), c, r, ph
        self.yaw = _float(y)
        self._duration = None if d is None else _float(d)

    def _args(self) -> Tuple[Any, ...]:
        return (self.amplitude, self.period, self.center, self.ratio, self.phase, self.yaw, self._duration)


class Hover(Reference):
    """Hold ``point`` (3,) (NED, m) with yaw ``yaw`` (rad), every derivative zero, at every t."""

    def __init__(self, point: Any, yaw: Any = 0.0) -> None:
        p, y = _floats("point", point), _floats("yaw", yaw)
        self._ref = _core.Reference.hover(p, y)
        self.point, self.yaw = p, _float(y)

    def _args(self) -> Tuple[Any, ...]:
        return (self.point, self.yaw)


class Series(Reference):
    """Sampled positions (and yaw) made a reference: on each axis the quintic spline with knots
    at the sample times through every sample, C^4, with the natural end conditions (jerk and
    snap zero at both ends; SciPy's ``make_interp_spline(t, y, k=5, bc_type=([(3, 0), (4, 0)],
    [(3, 0), (4, 0)]))``). It interpolates, it does not smooth: filter noisy data first.

    Parameters
    ----------
    t : (N,) strictly increasing sample times (s), N >= 3 (through two the natural quintic is not unique)
    positions : (N, 3) (NED, m)
    yaw : None (0 throughout) or (N,) (rad, used as given)
    """

    def __init__(self, t: Any, positions: Any, yaw: Any = None) -> None:
        ts, pos, y = _floats("t", t), _floats("positions", positions), _optional("yaw", yaw)
        self._ref = _core.Reference.series(ts, pos, y)
        self.t, self.positions = ts, pos
        self.yaw = np.zeros(ts.shape) if y is None else y

    def _args(self) -> Tuple[Any, ...]:
        return (self.t, self.positions, self.yaw)


def from_dict(d: Any) -> Reference:
    """The reference of :meth:`Reference.to_dict`."""
    if not isinstance(d, dict):
        raise TypeError(f"trajectory: must be a dict from Reference.to_dict(), got {type(d).__name__}")
    kinds = {c.__name__: c for c in (MinimumSnap, Circle, Lissajous, Hover, Series)}
    args = dict(d)
    kind = args.pop("kind", None)
    if kind not in kinds:
        raise ValueError(f"trajectory.kind: must be one of {sorted(kinds)}, got {kind!r}")
    try:
        return kinds[kind](**args)  # type: ignore[no-any-return]
    except TypeError as exc:
        raise ValueError(f"trajectory: bad arguments for {kind} ({exc})") from None
