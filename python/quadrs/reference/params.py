"""Vehicle parameters: reading a ``p`` argument, the mixer, the hover force, and the per-run
parameter arrays (:class:`VehicleArrays`) of the nonlinear and closed-loop functions."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["mixer", "hover_force", "vehicle_arrays"]

_FIELDS = ("mass", "arm", "inertia", "yaw_coeff", "g", "max_rotor_force", "layout")


def _get(p, name):
    """Read parameter ``name`` from an object (attribute) or a mapping (key)."""
    if isinstance(p, Mapping):
        return p[name]
    return getattr(p, name)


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
