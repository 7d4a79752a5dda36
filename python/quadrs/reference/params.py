"""Vehicle parameters: reading a ``p`` argument, the mixer, the hover force, and the per-run
parameter arrays (:class:`VehicleArrays`) of the nonlinear and closed-loop functions."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["mixer", "hover_force", "vehicle_arrays"]

_FIELDS = ("mass", "arm", "inertia", "yaw_coeff", "g", "max_rotor_force", "layout")

#: The vehicle-effect fields (docs/effects.md) and their values when absent (every effect off).
#: ``drag`` and ``angular_drag`` are 3-vectors, ``motor_tau`` and ``drag_quadratic`` scalars.
EFFECT_FIELDS = ("motor_tau", "drag", "drag_quadratic", "angular_drag")
_EFFECT_DEFAULTS = {"motor_tau": 0.0, "drag": (0.0, 0.0, 0.0), "drag_quadratic": 0.0,
                    "angular_drag": (0.0, 0.0, 0.0)}


def _get(p, name):
    """Read parameter ``name`` from an object (attribute) or a mapping (key)."""
    if isinstance(p, Mapping):
        return p[name]
    return getattr(p, name)


def _has(p, name):
    """Whether ``p`` (object or mapping) carries parameter ``name``."""
    if isinstance(p, Mapping):
        return name in p
    return hasattr(p, name)


def _get_effect(p, name):
    """Read effect parameter ``name`` from ``p``, its default (off) when ``p`` does not carry it."""
    return _get(p, name) if _has(p, name) else _EFFECT_DEFAULTS[name]


def _effects_given(p):
    """Whether ``p`` carries any effect field (even a zero one); a :class:`VehicleArrays` knows."""
    if isinstance(p, VehicleArrays):
        return p.effects_given
    return any(_has(p, name) for name in EFFECT_FIELDS)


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

class VehicleArrays:
    """Parameters as arrays with a leading run axis of length N (per-run) or 1 (shared).

    Attributes
    ----------
    mass, arm, yaw_coeff, g, fmax : ndarray (N or 1,)
        ``fmax`` is ``inf`` where there is no upper rotor-force limit.
    inertia : ndarray (N or 1, 3)
    layout : str
    motor_tau, drag_quadratic : ndarray (N or 1,)
        Vehicle effects (docs/effects.md); zeros (off) when not given.
    drag, angular_drag : ndarray (N or 1, 3)
    effects_given : bool
        Whether any effect field was given (even as zero): the functions then take the effects
        code path (which gives the same numbers as the plain one when every effect is zero).
    n : int or None
        Number of runs, or None when every parameter is shared.
    """

    def __init__(self, mass, arm, inertia, yaw_coeff, g, fmax, layout, motor_tau=None, drag=None,
                 drag_quadratic=None, angular_drag=None, effects_given=False):
        self.mass = mass
        self.arm = arm
        self.inertia = inertia
        self.yaw_coeff = yaw_coeff
        self.g = g
        self.fmax = fmax
        self.layout = layout
        self.motor_tau = np.zeros(1) if motor_tau is None else motor_tau
        self.drag = np.zeros((1, 3)) if drag is None else drag
        self.drag_quadratic = np.zeros(1) if drag_quadratic is None else drag_quadratic
        self.angular_drag = np.zeros((1, 3)) if angular_drag is None else angular_drag
        self.effects_given = bool(effects_given)
        if np.any(~(self.motor_tau >= 0.0)) or np.any(np.isinf(self.motor_tau)):
            raise ValueError("motor_tau: must be finite and >= 0 (0: instant rotors)")
        named = dict(mass=mass, arm=arm, inertia=inertia, yaw_coeff=yaw_coeff, g=g, max_rotor_force=fmax,
                     motor_tau=self.motor_tau, drag=self.drag, drag_quadratic=self.drag_quadratic,
                     angular_drag=self.angular_drag)
        runs = {k: a.shape[0] for k, a in named.items() if a.shape[0] != 1}
        sizes = set(runs.values())
        if len(sizes) > 1:
            first = next(iter(runs))
            odd = next(k for k, n in runs.items() if n != runs[first])
            raise ValueError(f"{odd}: {runs[odd]} runs, but {first} has {runs[first]} (per-run parameter arrays "
                             f"have different lengths {sorted(sizes)})")
        self.n = sizes.pop() if sizes else None

    @property
    def motors(self):
        """Whether the rotors lag (any ``motor_tau > 0``): the runs then have 16 states."""
        return bool(np.any(self.motor_tau > 0.0))

    @property
    def has_drag(self):
        """Whether any drag coefficient (linear, quadratic or angular) is nonzero."""
        return bool(np.any(self.drag != 0.0) or np.any(self.drag_quadratic != 0.0)
                    or np.any(self.angular_drag != 0.0))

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
        ``inf`` (scalar or per entry) means no upper limit. Optional effect fields
        (docs/effects.md): ``motor_tau`` and ``drag_quadratic`` scalars or (N,),
        ``drag`` and ``angular_drag`` 3-sequences or (N, 3); absent means 0 (off).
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
    arrays = dict(
        mass=vec("mass"),
        arm=vec("arm"),
        inertia=inertia,
        yaw_coeff=vec("yaw_coeff"),
        g=vec("g"),
        fmax=fmax,
        layout=value("layout"),
    )
    given = _effects_given(p) or (defaults is not None and isinstance(p, Mapping) and _effects_given(defaults))
    if not given:
        return VehicleArrays(**arrays)

    def effect(name):
        if _has(p, name):
            return _get(p, name)
        if defaults is not None and isinstance(p, Mapping):
            return _get_effect(defaults, name)
        return _EFFECT_DEFAULTS[name]

    def vec3(name):
        a = np.asarray(effect(name), dtype=float)
        if a.shape[-1:] != (3,) or a.ndim > 2:
            raise ValueError(f"{name}: must be 3 values or an (N, 3) array, got shape {a.shape}")
        return a.reshape(-1, 3)

    return VehicleArrays(
        **arrays,
        motor_tau=np.atleast_1d(np.asarray(effect("motor_tau"), dtype=float)),
        drag=vec3("drag"),
        drag_quadratic=np.atleast_1d(np.asarray(effect("drag_quadratic"), dtype=float)),
        angular_drag=vec3("angular_drag"),
        effects_given=True,
    )


def _as_vehicle(p):
    return p if isinstance(p, VehicleArrays) else vehicle_arrays(p)
