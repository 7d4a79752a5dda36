"""Sensors and state estimation in the loop: the measurement model, the steady-state Kalman
filter (designed with :func:`quadrs.dlqe`, flown by the Rust kernel) and LQG design.

The sensors measure y = C x + b + v: by default the paper's outputs (x, y, z, φ, θ, ψ),
optionally the body rates (a gyro) and the velocities; v is white with one standard deviation
per output, b a constant bias per run (``bias`` plus ``bias_std`` times a standard normal drawn
from the run's own stream); a sample every ``every`` plant steps (held in between) reaches the
filter ``delay`` samples late. On the nonlinear plant a measured angle wraps to (−π, π].

The filter runs at the control period on the model x⁺ = Φ x + Γ U (U the wrench of the
commanded rotor forces) with its steady-state gain: in the current form
x̂[k|k] = x̂[k|k−1] + L (y[k] − C x̂[k|k−1]), in the predictor form
x̂[k+1|k] = Φ x̂[k|k−1] + Γ U[k] + L (y[k] − C x̂[k|k−1]); the controller acts on x̂.
Equations and conventions: docs/estimation.md.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Dict, Optional, Tuple

import numpy as np

from . import _core
from ._validate import as_float_array, as_matrix, choice, count, flag, real
from .params import QuadParams
from .riccati import dlqe, dlqr
from .statespace import StateSpace, _step_error, model_6dof

__all__ = ["Sensors", "KalmanFilter", "ExtendedKalmanFilter", "kalman", "lqg", "period_model", "OUTPUT_NAMES",
           "FORMS"]

#: The measurable states, in state order (read from the engine).
OUTPUT_NAMES: Tuple[str, ...] = tuple(_core.OUTPUT_NAMES)
#: The filter forms (read from the engine).
FORMS: Tuple[str, ...] = tuple(_core.ESTIMATOR_FORMS)

#: Default white-noise standard deviations per measured state (illustrative values of a small
#: vehicle's position fix, attitude estimate, gyro and velocity fix; not from a datasheet).
DEFAULT_NOISE = {0: 0.02, 1: 0.02, 2: 0.02, 6: 0.005, 7: 0.005, 8: 0.01, 9: 0.01, 10: 0.01, 11: 0.01,
                 3: 0.05, 4: 0.05, 5: 0.05}


def _per_output(name: str, value: Any, m: int, default: Optional[np.ndarray] = None) -> Tuple[float, ...]:
    if value is None:
        assert default is not None
        return tuple(float(v) for v in default)
    a = as_float_array(name, value, (0, 1))
    if a.ndim == 0:
        a = np.full(m, float(a))
    if a.shape != (m,):
        raise ValueError(f"{name}: must be a scalar or {m} values (one per output), got shape {a.shape}")
    return tuple(float(v) for v in a)


@dataclasses.dataclass(frozen=True)
class Sensors:
    """The measurement model y = C x + b + v (see the module docstring).

    Parameters
    ----------
    gyro, velocity : bool
        Also measure the body rates (p, q, r) / the velocities.
    noise : scalar or (m,)
        White-noise std per output (default ``DEFAULT_NOISE``).
    bias : scalar or (m,)
        A fixed bias per output.
    bias_std : scalar or (m,)
        Std of a per-run random bias.
    every : int
        Sample period in plant steps (a multiple of the control period).
    delay : int
        Samples between taking a measurement and the filter receiving it.
    seed : int
        The closed loop's sensor seed (a Monte Carlo study uses its own seed): run i draws from
        the stream (seed, i) at word 2⁶⁴.
    """

    gyro: bool = False
    velocity: bool = False
    noise: Any = None
    bias: Any = 0.0
    bias_std: Any = 0.0
    every: int = 1
    delay: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "gyro", flag("sensors.gyro", self.gyro))
        object.__setattr__(self, "velocity", flag("sensors.velocity", self.velocity))
        m = len(self.rows)
        dflt = np.array([DEFAULT_NOISE[r] for r in self.rows])
        object.__setattr__(self, "noise", _per_output("sensors.noise", self.noise, m, dflt))
        object.__setattr__(self, "bias", _per_output("sensors.bias", self.bias, m))
        object.__setattr__(self, "bias_std", _per_output("sensors.bias_std", self.bias_std, m))
        for f in ("noise", "bias_std"):
            if any(v < 0 for v in getattr(self, f)):
                raise ValueError(f"sensors.{f}: must be >= 0, got {getattr(self, f)}")
        object.__setattr__(self, "every", count("sensors.every", self.every, 1))
        object.__setattr__(self, "delay", count("sensors.delay", self.delay, 0))
        if isinstance(self.seed, (bool, np.bool_)) or not isinstance(self.seed, (int, np.integer)) \
                or not 0 <= int(self.seed) < 2**64:
            raise ValueError(f"sensors.seed: must be an integer in [0, 2**64), got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def rows(self) -> Tuple[int, ...]:
        """The state measured by each output."""
        return tuple(_core.sensor_rows(bool(self.gyro), bool(self.velocity)))

    @property
    def outputs(self) -> Tuple[str, ...]:
        """The outputs' names."""
        return tuple(OUTPUT_NAMES[r] for r in self.rows)

    @property
    def C(self) -> np.ndarray:
        """(m, 12): the rows of the identity of the measured states."""
        return np.eye(12)[list(self.rows)]

    @property
    def R(self) -> np.ndarray:
        """(m, m): the white noise's covariance, diag(noise²)."""
        return np.diag(np.square(self.noise))

    def to_dict(self) -> Dict[str, Any]:
        return dict(gyro=self.gyro, velocity=self.velocity, noise=list(self.noise), bias=list(self.bias),
                    bias_std=list(self.bias_std), every=self.every, delay=self.delay, seed=self.seed)

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "Sensors":
        return cls(**d)


@dataclasses.dataclass(frozen=True)
class KalmanFilter:
    """A steady-state discrete Kalman filter with the sensors it reads (build it with :func:`kalman`).

    Phi (12, 12), Gamma (12, 4): the filter's model at the control period (``dt``), U in the
    paper's wrench inputs. L (12, m): the gain of ``form`` ("current": x̂[k|k]; "predictor":
    python-control's ``dlqe`` gain, x̂[k+1|k]). P (12, 12): the steady covariance of x − x̂ of
    the estimate the controller uses (the NEES is computed with it). E: the filter's
    eigenvalues, eig(Φ − L_p C). x0: the initial estimate (None: each run's start in
    :func:`closed_loop`, the initial mean in :class:`MonteCarlo`).
    """

    sensors: Sensors
    form: str
    Phi: np.ndarray
    Gamma: np.ndarray
    L: np.ndarray
    P: np.ndarray
    E: np.ndarray
    dt: float
    x0: Optional[Tuple[float, ...]] = None

    def __post_init__(self) -> None:
        if not isinstance(self.sensors, Sensors):
            raise TypeError(f"sensors: must be a quadrs.Sensors, got {type(self.sensors).__name__}")
        choice("form", self.form, FORMS)
        m = len(self.sensors.rows)
        for name, shape in (("Phi", (12, 12)), ("Gamma", (12, 4)), ("L", (12, m)), ("P", (12, 12))):
            a = as_matrix(name, getattr(self, name), shape).copy()
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if self.x0 is not None:
            x = as_float_array("x0", self.x0, (1,))
            if x.shape != (12,):
                raise ValueError(f"x0: must have 12 entries, got shape {x.shape}")
            object.__setattr__(self, "x0", tuple(float(v) for v in x))

    def with_sensors(self, sensors: Sensors) -> "KalmanFilter":
        """The same filter reading other sensors of the same outputs (e.g. with a bias or a delay it
        was not designed for)."""
        if not isinstance(sensors, Sensors):
            raise TypeError(f"sensors: must be a quadrs.Sensors, got {type(sensors).__name__}")
        if sensors.rows != self.sensors.rows:
            raise ValueError(f"sensors: measure {sensors.outputs}, the filter reads {self.sensors.outputs}")
        return dataclasses.replace(self, sensors=sensors)

    def core(self, params: QuadParams) -> Any:
        """The engine's estimator (validated once)."""
        s = self.sensors
        return _core.Estimator(rows=list(s.rows), noise=list(s.noise), bias=list(s.bias), bias_std=list(s.bias_std),
                               every=s.every, delay=s.delay, seed=s.seed, form=self.form,
                               Phi=np.ascontiguousarray(self.Phi), Gamma=np.ascontiguousarray(self.Gamma),
                               L=np.ascontiguousarray(self.L), params=params, P=np.ascontiguousarray(self.P),
                               x0=None if self.x0 is None else list(self.x0))

    def to_dict(self) -> Dict[str, Any]:
        return dict(sensors=self.sensors.to_dict(), form=self.form, Phi=self.Phi.tolist(), Gamma=self.Gamma.tolist(),
                    L=self.L.tolist(), P=self.P.tolist(), E=[[float(e.real), float(e.imag)] for e in self.E],
                    dt=self.dt, x0=None if self.x0 is None else list(self.x0))

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "KalmanFilter":
        e = np.array([complex(a, b) for a, b in d["E"]])
        return cls(Sensors.from_dict(d["sensors"]), d["form"], np.array(d["Phi"]), np.array(d["Gamma"]),
                   np.array(d["L"]), np.array(d["P"]), e, float(d["dt"]), d.get("x0"))


#: The default initial covariance of the extended filter: 10 cm, 0.1 m/s, 0.1 rad, 0.1 rad/s (1 σ).
DEFAULT_P0 = np.diag([0.1**2] * 12)


def _checked_matrix(name: str, value: Any, n: int, definite: bool) -> np.ndarray:
    a = as_matrix(name, value, (n, n)).copy()
    if not np.allclose(a, a.T, rtol=0, atol=1e-9 * max(float(np.max(np.abs(a))), np.finfo(float).tiny)):
        raise ValueError(f"{name}: must be symmetric")
    lo = float(np.min(np.linalg.eigvalsh((a + a.T) / 2)))
    if (definite and lo <= 0) or lo < -1e-12 * float(np.max(np.abs(a))):
        raise ValueError(f"{name}: must be positive {'definite' if definite else 'semidefinite'}, "
                         f"smallest eigenvalue {lo:.3g}")
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True)
class ExtendedKalmanFilter:
    """An extended Kalman filter on the nonlinear rigid body ``p`` (the nominal vehicle), read by
    ``sensors``, with a time-varying covariance per run (docs/estimation.md). Current form: the
    controller acts on x̂[k|k].

    Parameters
    ----------
    p : QuadParams
        The nominal vehicle.
    sensors : Sensors
        What is measured.
    Qd : (12, 12)
        Process-noise covariance per control period (symmetric positive semidefinite; e.g. the Qd
        of :func:`period_model`).
    P0 : (12, 12), optional
        Covariance of the initial estimate (default ``DEFAULT_P0``).
    R : (m, m), optional
        Measurement-noise covariance (default ``sensors.R``).
    x0 : (12,), optional
        The initial estimate (None: each run's start in :func:`closed_loop`, the initial mean in
        :class:`MonteCarlo`).

    Notes
    -----
    Predict: x̂⁻ = ``control_every`` RK4 steps of the nominal rigid body under the commanded
    wrench, P⁻ = Φ P Φᵀ + Qd with Φ = I + A h + (A h)²/2 (A the analytic Jacobian at x̂, h the
    control period). Update at the samples: K = P⁻ Cᵀ (C P⁻ Cᵀ + R)⁻¹, x̂ = x̂⁻ + K ν (angles'
    innovations wrapped to (−π, π]), P = P⁻ − K C P⁻. Flies on the nonlinear plant only.
    """

    p: QuadParams
    sensors: Sensors
    Qd: Any
    P0: Any = None
    R: Any = None
    x0: Optional[Tuple[float, ...]] = None

    #: The form of the estimate the controller uses (x̂[k|k]).
    form = "extended"

    def __post_init__(self) -> None:
        if not isinstance(self.p, QuadParams):
            raise TypeError(f"p: must be a QuadParams, got {type(self.p).__name__}")
        if not isinstance(self.sensors, Sensors):
            raise TypeError(f"sensors: must be a quadrs.Sensors, got {type(self.sensors).__name__}")
        m = len(self.sensors.rows)
        object.__setattr__(self, "Qd", _checked_matrix("Qd", self.Qd, 12, False))
        object.__setattr__(self, "P0", _checked_matrix("P0", DEFAULT_P0 if self.P0 is None else self.P0, 12, True))
        if self.R is None and np.any(np.asarray(self.sensors.noise) <= 0):
            raise ValueError("sensors.noise: the default R = diag(noise²) must be positive definite; give R")
        object.__setattr__(self, "R", _checked_matrix("R", self.sensors.R if self.R is None else self.R, m, True))
        if self.x0 is not None:
            x = as_float_array("x0", self.x0, (1,))
            if x.shape != (12,):
                raise ValueError(f"x0: must have 12 entries, got shape {x.shape}")
            object.__setattr__(self, "x0", tuple(float(v) for v in x))
        self.core()

    def with_sensors(self, sensors: Sensors) -> "ExtendedKalmanFilter":
        """The same filter (same R) reading other sensors of the same outputs."""
        if not isinstance(sensors, Sensors):
            raise TypeError(f"sensors: must be a quadrs.Sensors, got {type(sensors).__name__}")
        if sensors.rows != self.sensors.rows:
            raise ValueError(f"sensors: measure {sensors.outputs}, the filter reads {self.sensors.outputs}")
        return dataclasses.replace(self, sensors=sensors)

    def core(self, params: Optional[QuadParams] = None) -> Any:
        """The engine's estimator (validated once); the model is always the filter's own ``p``."""
        s = self.sensors
        return _core.Estimator.extended(rows=list(s.rows), noise=list(s.noise), bias=list(s.bias),
                                        bias_std=list(s.bias_std), every=s.every, delay=s.delay, seed=s.seed,
                                        Qd=np.ascontiguousarray(self.Qd), P0=np.ascontiguousarray(self.P0),
                                        R=np.ascontiguousarray(self.R), params=self.p,
                                        x0=None if self.x0 is None else list(self.x0))

    def to_dict(self) -> Dict[str, Any]:
        return dict(kind="extended", form=self.form, p=self.p.to_dict(), sensors=self.sensors.to_dict(),
                    Qd=np.asarray(self.Qd).tolist(), P0=np.asarray(self.P0).tolist(), R=np.asarray(self.R).tolist(),
                    x0=None if self.x0 is None else list(self.x0))

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "ExtendedKalmanFilter":
        return cls(QuadParams.from_dict(d["p"]), Sensors.from_dict(d["sensors"]), np.array(d["Qd"]),
                   np.array(d["P0"]), np.array(d["R"]), d.get("x0"))


def from_config(d: Dict[str, Any]) -> Any:
    """A filter from its ``to_dict`` (a KalmanFilter or an ExtendedKalmanFilter)."""
    if d.get("kind") == "extended":
        return ExtendedKalmanFilter.from_dict(d)
    return KalmanFilter.from_dict(d)


def period_model(p: QuadParams, dt: float, control_every: int = 1,
                 force_std: float = 0.0, torque_std: float = 0.0) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The discrete model the closed loop flies on the linear plant over one control period:
    ``control_every`` RK4 steps of dt of the 6DOF model with U held, and the white force and
    torque disturbances drawn per plant step (``quadrs.Disturbance``).

    Returns (Phi (12, 12), Gamma (12, 4), Qd (12, 12)): x[k+e] = Φ x[k] + Γ U + w with
    w ~ N(0, Qd), Qd = Σᵢ Φ₁ⁱ Γw W Γwᵀ Φ₁ⁱᵀ over the period's plant steps (Γw the RK4 input
    matrix of the disturbances, W = diag(force_std² · 3, torque_std² · 3)).
    """
    if not isinstance(p, QuadParams):
        raise TypeError(f"p: must be a QuadParams, got {type(p).__name__}")
    e = count("control_every", control_every, 1)
    fs, ts = real("force_std", force_std), real("torque_std", torque_std)
    if fs < 0 or ts < 0:
        raise ValueError("force_std: must be >= 0" if fs < 0 else "torque_std: must be >= 0")
    s = model_6dof(p)
    Bw = np.zeros((12, 6))
    Bw[3:6, 0:3] = np.eye(3) / p.mass
    Bw[9:12, 3:6] = np.diag(1.0 / np.asarray(p.inertia, dtype=float))
    phi1, gam1 = _step_error(float(dt), _core.rk4_matrices, s.A, np.hstack([s.B, Bw]), float(dt))
    gu, gw = gam1[:, :4], gam1[:, 4:]
    W = np.diag([fs**2] * 3 + [ts**2] * 3)
    Phi, Gamma, Qd = np.eye(12), np.zeros((12, 4)), np.zeros((12, 12))
    for _ in range(e):
        Phi, Gamma = phi1 @ Phi, phi1 @ Gamma + gu
        Qd = phi1 @ Qd @ phi1.T + gw @ W @ gw.T
    return Phi, Gamma, (Qd + Qd.T) / 2


def kalman(sysd: Any, QN: Any, RN: Any = None, G: Any = None, sensors: Optional[Sensors] = None,
           form: str = "current", x0: Any = None) -> KalmanFilter:
    """Design the steady-state Kalman filter of the discrete model ``sysd`` read by ``sensors``.

    Parameters
    ----------
    sysd : StateSpace (discrete, 12 states, 4 wrench inputs) or (Phi, Gamma)
        The filter's model at the control period (e.g. ``model_6dof(p).discretize(dt)``, or
        :func:`period_model`, which is exact for the linear plant flown by RK4).
    QN : (k, k) process-noise covariance of w in x⁺ = Φ x + Γ U + G w.
    RN : (m, m), optional — measurement-noise covariance (default ``sensors.R``).
    G : (12, k), optional — default ``sysd.B`` (python-control's convention).
    sensors : Sensors, optional — default ``Sensors()`` (the paper's outputs). C = ``sensors.C``.
    form : {"current", "predictor"}
    x0 : (12,), optional — the initial estimate.

    The Riccati equation is :func:`quadrs.dlqe`'s (solved in Rust): L_p, P, E = dlqe(Φ, G, C,
    QN, RN). Current form: L = P Cᵀ (C P Cᵀ + RN)⁻¹ and the covariance of x − x̂[k|k] is
    (I − L C) P; predictor form: L = L_p and P.
    """
    if isinstance(sysd, StateSpace):
        if not sysd.is_discrete:
            raise ValueError("sysd: must be discrete-time (sys.discretize(dt)); the filter runs at the control period")
        Phi, Gamma, dt = np.asarray(sysd.A), np.asarray(sysd.B), float(sysd.dt)
    elif isinstance(sysd, tuple) and len(sysd) == 2:
        Phi, Gamma, dt = as_matrix("sysd", sysd[0]), as_matrix("sysd", sysd[1]), float("nan")
    else:
        raise TypeError(f"sysd: must be a discrete StateSpace or (Phi, Gamma), got {type(sysd).__name__}")
    if Phi.shape != (12, 12) or Gamma.shape != (12, 4):
        raise ValueError(f"sysd: must have 12 states and 4 inputs (the 6DOF model), got A {Phi.shape}, B {Gamma.shape}")
    sensors = Sensors() if sensors is None else sensors
    if not isinstance(sensors, Sensors):
        raise TypeError(f"sensors: must be a quadrs.Sensors, got {type(sensors).__name__}")
    form = choice("form", form, FORMS)
    C = sensors.C
    Rm = sensors.R if RN is None else RN
    if RN is None and np.any(np.diag(Rm) <= 0):
        raise ValueError("sensors.noise: the default RN = diag(noise²) must be positive definite; give RN")
    Gm = Gamma if G is None else G
    Lp, P, E = dlqe(Phi, Gm, C, QN, Rm)
    Rm = np.asarray(Rm, dtype=float)
    if form == "current":
        S = C @ P @ C.T + Rm
        L = np.linalg.solve(S.T, (P @ C.T).T).T
        Pc = (np.eye(12) - L @ C) @ P
        Pc = (Pc + Pc.T) / 2
    else:
        L, Pc = Lp, P
    return KalmanFilter(sensors, form, Phi, Gamma, L, Pc, np.asarray(E), dt, None if x0 is None else tuple(x0))


def lqg(sysd: Any, Q: Any, R: Any, QN: Any, RN: Any = None, G: Any = None, sensors: Optional[Sensors] = None,
        form: str = "current") -> Tuple[np.ndarray, KalmanFilter]:
    """The LQG pair on a discrete model: the LQR gain K of :func:`quadrs.dlqr` (Q, R) and the
    Kalman filter of :func:`kalman` (QN, RN, G, sensors, form). Returns (K, filter); fly them
    with ``closed_loop(p, K, estimator=filter)`` or ``MonteCarlo(p, controller=K, estimator=filter)``.
    By the separation principle the loop's eigenvalues are eig(Φ − Γ K) ∪ eig(Φ − L_p C)."""
    kf = kalman(sysd, QN, RN, G, sensors, form)
    K = dlqr(kf.Phi, kf.Gamma, Q, R)[0]
    return K, kf


def resolve(estimator: Any, sensors: Optional[Sensors], plant: Optional[str] = None) -> Any:
    """An ``estimator=`` argument (a KalmanFilter, an ExtendedKalmanFilter or None) with
    ``sensors=`` (other sensors of the same outputs) applied; the extended filter flies on the
    nonlinear ``plant`` only."""
    if estimator is None:
        if sensors is not None:
            raise ValueError("sensors: sensors feed an estimator; give estimator= (e.g. quadrs.kalman(...))")
        return None
    if isinstance(estimator, dict):
        estimator = from_config(estimator)
    if not isinstance(estimator, (KalmanFilter, ExtendedKalmanFilter)):
        raise TypeError("estimator: must be a quadrs.KalmanFilter (quadrs.kalman(...)) or a "
                        f"quadrs.ExtendedKalmanFilter, got {type(estimator).__name__}")
    if isinstance(estimator, ExtendedKalmanFilter) and plant is not None and plant != "nonlinear":
        raise ValueError(f"estimator: the extended Kalman filter flies on the nonlinear plant, got plant={plant!r}")
    return estimator if sensors is None else estimator.with_sensors(sensors)
