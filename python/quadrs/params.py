"""Physical parameters of a quadcopter and the presets of the project's conventions."""

from __future__ import annotations

import dataclasses
import os
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import numpy as np

from . import _core
from ._validate import real, toml_table, vector3

__all__ = ["QuadParams", "presets", "PRESETS"]

#: Presets (SI units), as the Rust core defines them; their sources are in PRESET_SOURCES and
#: the README's "Presets" table.
PRESETS: Dict[str, Dict[str, Any]] = {name: dict(d) for name, d in _core.presets().items()}

PRESET_SOURCES: Dict[str, str] = {
    "f450": 'T. Luukkonen, "Modelling and control of quadcopter", Aalto University, 2011, table 1 '
    "(k = 2.980e-6, b = 1.140e-7; c = b/k)",
    "crazyflie": 'J. Förster, "System identification of the Crazyflie 2.0 nano quadrocopter", '
    "ETH Zürich, 2015, as in the Bitcraze firmware defaults",
}

#: The vehicle-effect fields (all zero by default: off), as the Rust core names them.
EFFECT_FIELDS: Tuple[str, ...] = tuple(_core.EFFECT_FIELDS)

#: Sourced effect values of the presets (README, "Presets"; ``preset(name, effects=True)``).
PRESET_EFFECTS: Dict[str, Dict[str, Any]] = {name: dict(d) for name, d in _core.preset_effects().items()}

_FIELDS = ("mass", "arm", "inertia", "yaw_coeff", "g", "max_rotor_force", "layout") + EFFECT_FIELDS
_VECTORS = ("inertia", "drag", "angular_drag")


def _three(name: str, value: Any) -> Tuple[float, float, float]:
    """Three finite numbers (a 3-vector field), each checked and named."""
    a, b, c = vector3(name, value)
    return (a, b, c)


def _rebuild(cls: Any, fields: Dict[str, Any], extra: Dict[str, Any]) -> Any:
    """A pickled QuadParams (or subclass) from its fields and any other instance attributes."""
    p = cls(**fields)
    for k, v in extra.items():
        object.__setattr__(p, k, v)
    return p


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
    motor_tau : float
        Time constant of every rotor's first-order lag, s (≥ 0; 0: instant rotors). With τ > 0
        the state has 16 columns, the produced rotor forces last.
    drag : (float, float, float)
        Rotor-drag coefficients (kx, ky, kz) on the body-frame air-relative velocity, N·s/m (≥ 0).
    drag_quadratic : float
        Parasitic drag ½ ρ C_d A, kg/m (≥ 0): force ``−c |v_rel| v_rel``.
    angular_drag : (float, float, float)
        Damping torque −(kp p, kq q, kr r), N·m·s/rad (≥ 0).

    The effects are off by default (all zero); the equations are in the README's "Vehicle
    effects" section. The wind is felt through drag only.
    """

    mass: float
    arm: float
    inertia: Tuple[float, float, float]
    yaw_coeff: float
    g: float = 9.81
    max_rotor_force: Optional[float] = None
    layout: str = "plus"
    motor_tau: float = 0.0
    drag: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    drag_quadratic: float = 0.0
    angular_drag: Tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("mass", real("mass", self.mass))
        set_("arm", real("arm", self.arm))
        for name in _VECTORS:
            set_(name, _three(name, getattr(self, name)))
        set_("motor_tau", real("motor_tau", self.motor_tau))
        set_("drag_quadratic", real("drag_quadratic", self.drag_quadratic))
        set_("yaw_coeff", real("yaw_coeff", self.yaw_coeff))
        set_("g", real("g", self.g))
        if self.max_rotor_force is not None:
            set_("max_rotor_force", real("max_rotor_force", self.max_rotor_force))
        if not isinstance(self.layout, str):
            raise TypeError(f"layout: must be 'plus' or 'x', got {self.layout!r}")
        set_("layout", {"+": "plus", "X": "x"}.get(self.layout, self.layout))
        # The core checks the fields and hands back their validated copy; QuadParams itself
        # keeps it, and every later call with these parameters reads that instead of the eleven
        # fields (it answers for this object only: a copy of vars(p) onto another object is read
        # field by field). A subclass, which may set fields after this check, is always read
        # field by field. The fields are frozen: writing one with object.__setattr__ after
        # construction is not supported.
        handle = _core.check_params(self)
        if type(self) is QuadParams:
            set_("_core", handle)

    def __reduce__(self) -> Tuple[Any, Tuple[Any, ...]]:
        # Pickle the fields (by name), not the core's handle: unpickling builds and checks them
        # again.
        init = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        return (_rebuild, (type(self), init, {k: v for k, v in vars(self).items() if k != "_core" and k not in init}))

    # -- construction ---------------------------------------------------------------------

    @classmethod
    def preset(cls, name: str, effects: bool = False, **overrides: Any) -> "QuadParams":
        """A built-in preset (``"f450"`` or ``"crazyflie"``), optionally with fields overridden,
        e.g. ``QuadParams.preset("crazyflie", layout="x")``. ``effects=True`` adds the preset's
        sourced motor lag and drag (README, "Presets"; off by default)."""
        if not isinstance(name, str) or name not in PRESETS:
            raise ValueError(f"name: unknown preset {name!r}; known presets: {', '.join(PRESETS)}")
        if not isinstance(effects, (bool, np.bool_)):
            raise TypeError(f"effects: must be True or False, got {effects!r}")
        unknown = sorted(set(overrides) - set(_FIELDS))
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown parameter (unknown: {unknown}); fields are {_FIELDS}")
        base = {**PRESETS[name], **(PRESET_EFFECTS[name] if effects else {})}
        return cls(**{**base, **overrides})

    @property
    def has_effects(self) -> bool:
        """True when some vehicle effect is on (motor lag, drag or angular damping)."""
        return self.motor_tau > 0 or any(self.drag) or self.drag_quadratic > 0 or any(self.angular_drag)

    @property
    def n_states(self) -> int:
        """Columns of the nonlinear state: 16 with lagged motors (the produced forces last), else 12."""
        return 16 if self.motor_tau > 0 else 12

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
        unknown = sorted(set(d) - set(_FIELDS), key=str)
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown key (unknown: {unknown}); fields are {_FIELDS}")
        merged = {**base, **d}
        missing = [k for k in ("mass", "arm", "inertia", "yaw_coeff") if k not in merged]
        if missing:
            raise ValueError(f"{missing[0]}: missing (missing keys: {missing})")
        if isinstance(merged.get("max_rotor_force"), str) and merged["max_rotor_force"].lower() == "none":
            merged["max_rotor_force"] = None  # TOML has no null: "none" stands for it
        return cls(**merged)

    @classmethod
    def from_toml(cls, path: Union[str, os.PathLike]) -> "QuadParams":
        """From a TOML file: the fields at top level or in a ``[params]`` table."""
        return cls.from_dict(toml_table("path", path, "params"))

    def to_dict(self) -> Dict[str, Any]:
        """The fields as a plain dict (inertia as a list), suitable for JSON/TOML."""
        d = dataclasses.asdict(self)
        for name in _VECTORS:
            d[name] = list(getattr(self, name))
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

