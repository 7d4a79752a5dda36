"""Wind: a mean vector, Dryden turbulence and "1 − cos" gusts (README, "Vehicle effects").

The wind is felt through drag only: a vehicle with every drag coefficient zero flies the same
in any wind. It is evaluated at the start of every plant step and held over the step. The
Dryden rules (MIL-F-8785C low-altitude intensities and length scales, the exact shaping filters)
are the Rust core's; this module only gathers and checks the arguments.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import numpy as np

from . import _core
from ._validate import count, real, toml_table, vector3

__all__ = ["Wind", "Dryden", "Gust", "INTENSITIES"]

#: Named turbulence intensities (wind speed at 20 ft: 15, 30, 45 knots).
INTENSITIES: Tuple[str, ...] = tuple(_core.TURBULENCE_INTENSITIES)

Vector = Tuple[float, float, float]


def _vector(name: str, value: Any) -> Vector:
    a, b, c = vector3(name, value, "three numbers (north, east, down)")
    return (a, b, c)


def _nonneg(name: str, value: Any) -> float:
    v = real(name, value)
    if v < 0:
        raise ValueError(f"{name}: must be >= 0, got {v}")
    return v


def _pos(name: str, value: Any) -> float:
    v = real(name, value)
    if v <= 0:
        raise ValueError(f"{name}: must be > 0, got {v}")
    return v


@dataclasses.dataclass(frozen=True)
class Gust:
    """A "1 − cos" gust: ``amplitude · d̂ · ½ (1 − cos(2π (t − start) / length))`` for
    ``start ≤ t ≤ start + length``, zero outside.

    amplitude : peak speed, m/s. direction : NED vector (normalized). start, length : s.
    """

    amplitude: float
    direction: Vector = (1.0, 0.0, 0.0)
    start: float = 0.0
    length: float = 1.0

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("amplitude", real("amplitude", self.amplitude))
        d = _vector("direction", self.direction)
        if not any(d):
            raise ValueError("direction: must be a non-zero vector")
        set_("direction", d)
        set_("start", _nonneg("start", self.start))
        set_("length", _pos("length", self.length))


@dataclasses.dataclass(frozen=True)
class Dryden:
    """Dryden turbulence (MIL-F-8785C / MIL-HDBK-1797, low-altitude form).

    Give one of: ``intensity`` ("light", "moderate", "severe": w20 = 15, 30, 45 kt), ``w20``
    (wind speed at 20 ft, m/s), or ``sigma`` (σu, σv, σw, m/s) with ``length`` (Lu, Lv, Lw, m).
    ``altitude`` (m) sets the intensities and scales of the first two forms. ``airspeed`` (m/s)
    carries the frozen turbulence past the vehicle; default the mean wind speed. After
    construction ``sigma`` and ``length`` always hold the values used.
    """

    intensity: Optional[str] = None
    w20: Optional[float] = None
    altitude: float = 10.0
    sigma: Optional[Vector] = None
    length: Optional[Vector] = None
    airspeed: Optional[float] = None

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("altitude", _pos("altitude", self.altitude))
        if self.airspeed is not None:
            set_("airspeed", _pos("airspeed", self.airspeed))
        given = [n for n in ("intensity", "w20") if getattr(self, n) is not None]
        direct = self.sigma is not None or self.length is not None
        if len(given) > 1 or (given and direct):
            raise ValueError("intensity: give one of intensity, w20, or sigma with length")
        if self.intensity is not None:
            if not isinstance(self.intensity, str) or self.intensity not in INTENSITIES:
                raise ValueError(f"intensity: must be one of {INTENSITIES}, got {self.intensity!r}")
            set_("w20", float(_core.dryden_intensity(self.intensity)))
        if self.w20 is not None:
            set_("w20", _nonneg("w20", self.w20))
            s_low, l_low = _core.dryden_low_altitude(self.w20, self.altitude)
            set_("sigma", tuple(s_low))
            set_("length", tuple(l_low))
            return
        if self.sigma is None or self.length is None:
            raise ValueError("sigma: give intensity, w20, or both sigma and length")
        sigma = _vector("sigma", self.sigma)
        for i, s in enumerate(sigma):
            _nonneg(f"sigma[{i}]", s)
        length = _vector("length", self.length)
        for i, s in enumerate(length):
            _pos(f"length[{i}]", s)
        set_("sigma", sigma)
        set_("length", length)


@dataclasses.dataclass(frozen=True)
class Wind:
    """The wind of a flight: ``mean`` (NED, m/s), ``turbulence`` (a :class:`Dryden` or None),
    ``gusts`` (a sequence of :class:`Gust`), ``seed`` (run i's turbulence draws from a
    generator seeded by the stream (seed, i); Monte Carlo uses each run's own stream instead)."""

    mean: Vector = (0.0, 0.0, 0.0)
    turbulence: Optional[Dryden] = None
    gusts: Tuple[Gust, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("mean", _vector("mean", self.mean))
        if self.turbulence is not None and not isinstance(self.turbulence, Dryden):
            raise TypeError(f"turbulence: must be a Dryden or None, got {type(self.turbulence).__name__}")
        if isinstance(self.gusts, Gust):
            set_("gusts", (self.gusts,))
        gusts = tuple(self.gusts)
        for i, g in enumerate(gusts):
            if not isinstance(g, Gust):
                raise TypeError(f"gusts[{i}]: must be a Gust, got {type(g).__name__}")
        set_("gusts", gusts)
        set_("seed", count("seed", self.seed, 0, 2**64 - 1))
        t = self.turbulence
        if t is not None and t.airspeed is None and not any(self.mean):
            raise ValueError("turbulence: needs an airspeed to carry it past the vehicle: a non-zero mean wind, "
                             "or Dryden(airspeed=...)")

    # -- series ---------------------------------------------------------------------------

    def series(self, dt: float, steps: int, runs: int = 1) -> np.ndarray:
        """The wind velocity (NED) of runs 0 .. runs−1 at steps 0 .. steps−1, (runs, steps, 3):
        what the flights of ``simulate``/``propagate``/``closed_loop`` feel."""
        return _core.wind_series(self, real("dt", dt), count("steps", steps), count("runs", runs))

    def normals(self, steps: int, run: int = 0) -> np.ndarray:
        """The standard normals of run ``run``'s turbulence, (steps + 1, 5) in the order
        (u, v₁, v₂, w₁, w₂): row 0 starts the filters, row k+1 advances them after step k."""
        return _core.wind_normals(self.seed, count("run", run), count("steps", steps))

    # -- files ----------------------------------------------------------------------------

    def to_dict(self) -> Dict[str, Any]:
        """Plain types, suitable for JSON/TOML (turbulence by its sigma/length/airspeed)."""
        d: Dict[str, Any] = {"mean": list(self.mean), "seed": self.seed,
                             "gusts": [dict(amplitude=g.amplitude, direction=list(g.direction),
                                            start=g.start, length=g.length) for g in self.gusts]}
        t = self.turbulence
        if t is not None:
            d["turbulence"] = {"sigma": list(t.sigma or ()), "length": list(t.length or ())}
            if t.airspeed is not None:
                d["turbulence"]["airspeed"] = t.airspeed
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Wind":
        """From a mapping with the keys of :meth:`to_dict` (``turbulence`` may also hold
        ``intensity``/``w20``/``altitude``); unknown keys are an error."""
        if not isinstance(d, Mapping):
            raise TypeError(f"d: must be a mapping, got {type(d).__name__}")
        unknown = sorted(set(d) - {"mean", "turbulence", "gusts", "seed"}, key=str)
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown key (unknown: {unknown})")
        turb = d.get("turbulence")
        if turb is not None:
            if not isinstance(turb, Mapping):
                raise TypeError(f"turbulence: must be a mapping, got {type(turb).__name__}")
            bad = sorted(set(turb) - {f.name for f in dataclasses.fields(Dryden)}, key=str)
            if bad:
                raise ValueError(f"turbulence.{bad[0]}: unknown key")
            turb = Dryden(**turb)
        gusts = d.get("gusts", ())
        if isinstance(gusts, Mapping) or isinstance(gusts, (str, bytes)):
            raise TypeError("gusts: must be a list of tables")
        out = []
        for i, g in enumerate(gusts):
            if not isinstance(g, Mapping):
                raise TypeError(f"gusts[{i}]: must be a mapping")
            bad = sorted(set(g) - {"amplitude", "direction", "start", "length"}, key=str)
            if bad:
                raise ValueError(f"gusts[{i}].{bad[0]}: unknown key")
            out.append(Gust(**g))
        return cls(mean=d.get("mean", (0.0, 0.0, 0.0)), turbulence=turb, gusts=tuple(out), seed=d.get("seed", 0))

    @classmethod
    def from_toml(cls, path: Union[str, os.PathLike]) -> "Wind":
        """From a TOML file: the keys at top level or in a ``[wind]`` table."""
        return cls.from_dict(toml_table("path", path, "wind"))


def felt(wind: Optional[Wind], vehicles: Any) -> None:
    """Warn when a wind is given but no vehicle has drag (the wind is then not felt)."""
    if wind is None:
        return
    from .nonlinear import QuadrsWarning

    vs = vehicles if isinstance(vehicles, (list, tuple)) else [vehicles]
    if not any(getattr(v, "drag", (0, 0, 0)) != (0.0, 0.0, 0.0) or getattr(v, "drag_quadratic", 0.0) > 0
               or getattr(v, "angular_drag", (0, 0, 0)) != (0.0, 0.0, 0.0) for v in vs):
        import warnings

        warnings.warn("wind: the vehicle has no drag, so it feels no wind (the wind acts through drag only)",
                      QuadrsWarning, stacklevel=3)


def as_wind(wind: Any, name: str = "wind") -> Optional[Wind]:
    """None, a :class:`Wind`, or a mapping for :meth:`Wind.from_dict`."""
    if wind is None or isinstance(wind, Wind):
        return wind
    if isinstance(wind, Mapping):
        return Wind.from_dict(wind)
    raise TypeError(f"{name}: must be a Wind, a mapping or None, got {type(wind).__name__}")
