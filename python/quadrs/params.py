"""Physical parameters of a quadcopter and the presets of the project's conventions."""

from __future__ import annotations

import dataclasses
import os
import sys
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import numpy as np

from . import _core
from ._validate import path as _path
from ._validate import positive_float, real

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised only on Python < 3.11
    import tomli as tomllib

__all__ = ["QuadParams", "presets", "PRESETS"]

#: Presets (SI units) with their sources; see the README's conventions.
PRESETS: Dict[str, Dict[str, Any]] = {
    "f450": dict(
        mass=0.468,
        arm=0.225,
        inertia=(4.856e-3, 4.856e-3, 8.801e-3),
        yaw_coeff=1.140e-7 / 2.980e-6,
        g=9.81,
        max_rotor_force=None,
        layout="plus",
    ),
    "crazyflie": dict(
        mass=0.027,
        arm=0.046,
        inertia=(16.571710e-6, 16.655602e-6, 29.261652e-6),
        yaw_coeff=0.005964552,
        g=9.81,
        max_rotor_force=0.1125,
        layout="plus",
    ),
}

PRESET_SOURCES: Dict[str, str] = {
    "f450": 'T. Luukkonen, "Modelling and control of quadcopter", Aalto University, 2011, table 1 '
    "(k = 2.980e-6, b = 1.140e-7; c = b/k)",
    "crazyflie": 'J. Förster, "System identification of the Crazyflie 2.0 nano quadrocopter", '
    "ETH Zürich, 2015, as in the Bitcraze firmware defaults",
}

_FIELDS = ("mass", "arm", "inertia", "yaw_coeff", "g", "max_rotor_force", "layout")


def presets() -> Tuple[str, ...]:
    """Names of the built-in presets."""
    return tuple(PRESETS)


@dataclasses.dataclass(frozen=True)
class QuadParams:
    """Physical parameters of a quadcopter (SI units).

    Parameters
    ----------
    mass : float
        Mass m, kg (> 0).
    arm : float
        Distance d of each rotor from the centre of gravity, m (> 0).
    inertia : (float, float, float)
        Principal moments of inertia (Ix, Iy, Iz), kg·m² (> 0).
    yaw_coeff : float
        Force-to-moment factor c, m (> 0): τz = c (−F1 + F2 − F3 + F4).
    g : float
        Gravitational acceleration, m/s² (> 0), default 9.81.
    max_rotor_force : float or None
        Upper limit of one rotor's force, N; None: only F ≥ 0 is enforced.
    layout : {"plus", "x"}
        Rotor layout; "plus" is the paper's.
    """

    mass: float
    arm: float
    inertia: Tuple[float, float, float]
    yaw_coeff: float
    g: float = 9.81
    max_rotor_force: Optional[float] = None
    layout: str = "plus"

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("mass", real("mass", self.mass))
        set_("arm", real("arm", self.arm))
        inertia = self.inertia
        if np.ndim(inertia) == 0:
            raise TypeError(f"inertia: must be three numbers (Ix, Iy, Iz), got {inertia!r}")
        inertia = tuple(np.asarray(inertia).ravel().tolist()) if not isinstance(inertia, tuple) else inertia
        if len(inertia) != 3:
            raise ValueError(f"inertia: must be three numbers (Ix, Iy, Iz), got {len(inertia)}")
        set_("inertia", tuple(real(f"inertia[{i}]", v) for i, v in enumerate(inertia)))
        set_("yaw_coeff", real("yaw_coeff", self.yaw_coeff))
        set_("g", real("g", self.g))
        if self.max_rotor_force is not None:
            set_("max_rotor_force", real("max_rotor_force", self.max_rotor_force))
        if not isinstance(self.layout, str):
            raise TypeError(f"layout: must be 'plus' or 'x', got {self.layout!r}")
        set_("layout", {"+": "plus", "X": "x"}.get(self.layout, self.layout))
        _core.check_params(self)

    # -- construction ---------------------------------------------------------------------

    @classmethod
    def preset(cls, name: str, **overrides: Any) -> "QuadParams":
        """A built-in preset (``"f450"`` or ``"crazyflie"``), optionally with fields overridden,
        e.g. ``QuadParams.preset("crazyflie", layout="x")``."""
        if not isinstance(name, str) or name not in PRESETS:
            raise ValueError(f"preset: unknown preset {name!r}; known presets: {', '.join(PRESETS)}")
        unknown = set(overrides) - set(_FIELDS)
        if unknown:
            raise ValueError(f"preset: unknown parameter(s) {sorted(unknown)}; fields are {_FIELDS}")
        return cls(**{**PRESETS[name], **overrides})

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "QuadParams":
        """From a mapping with the field names. A key ``preset`` starts from that preset and
        the other keys override it; unknown keys are an error."""
        if not isinstance(d, Mapping):
            raise TypeError(f"d: must be a mapping, got {type(d).__name__}")
        d = dict(d)
        base: Dict[str, Any] = {}
        if "preset" in d:
            name = d.pop("preset")
            if not isinstance(name, str) or name not in PRESETS:
                raise ValueError(f"preset: unknown preset {name!r}; known presets: {', '.join(PRESETS)}")
            base = dict(PRESETS[name])
        unknown = set(d) - set(_FIELDS)
        if unknown:
            raise ValueError(f"params: unknown key(s) {sorted(unknown)}; fields are {_FIELDS}")
        merged = {**base, **d}
        missing = [k for k in ("mass", "arm", "inertia", "yaw_coeff") if k not in merged]
        if missing:
            raise ValueError(f"params: missing key(s) {missing}")
        if isinstance(merged.get("max_rotor_force"), str) and merged["max_rotor_force"].lower() == "none":
            merged["max_rotor_force"] = None  # TOML has no null: "none" stands for it
        return cls(**merged)

    @classmethod
    def from_toml(cls, path: Union[str, os.PathLike]) -> "QuadParams":
        """From a TOML file: the fields at top level or in a ``[params]`` table."""
        name = _path("path", path)
        with open(name, "rb") as f:
            try:
                data = tomllib.load(f)
            except tomllib.TOMLDecodeError as exc:
                raise ValueError(f"path: {name} is not valid TOML ({exc})") from None
        if "params" in data and isinstance(data["params"], dict):
            data = data["params"]
        return cls.from_dict(data)

    def to_dict(self) -> Dict[str, Any]:
        """The fields as a plain dict (inertia as a list), suitable for JSON/TOML."""
        d = dataclasses.asdict(self)
        d["inertia"] = list(self.inertia)
        return d

    def replace(self, **changes: Any) -> "QuadParams":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    # -- derived quantities ---------------------------------------------------------------

    @property
    def hover_force(self) -> float:
        """Force of one rotor at hover, m g / 4 (N)."""
        return self.mass * self.g / 4.0

    @property
    def weight(self) -> float:
        """m g (N)."""
        return self.mass * self.g

    def mixer(self) -> np.ndarray:
        """Mixer M, shape (4, 4): [T, τx, τy, τz] = M @ [F1, F2, F3, F4]."""
        return _core.mixer(self)

    def mixer_inverse(self) -> np.ndarray:
        """M⁻¹, shape (4, 4): rotor forces from [T, τx, τy, τz]."""
        return _core.mixer_inverse(self)

