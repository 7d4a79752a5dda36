"""The nonlinear Newton–Euler quadcopter model (NED, frame and signs as the README's conventions).

State (12): world position (x, y, z), world velocity, ZYX Euler angles (φ, θ, ψ), body rates
(p, q, r). Inputs: rotor forces F1..F4 (N), or the wrench [T, τx, τy, τz].

    ṗ = v,   v̇ = [0, 0, g] + R(φ, θ, ψ) [0, 0, −T] / m,   R = Rz(ψ) Ry(θ) Rx(φ)
    [φ̇, θ̇, ψ̇] = W(φ, θ) [p, q, r]
    ω̇ = I⁻¹ (τ − ω × I ω),   [T, τx, τy, τz] = M F

Rotor forces are clipped to [0, max_rotor_force] before use (the upper limit only when set), and
the number of clipped steps is reported. A step that would cross the Euler-angle singularity
(|cos θ| < 1e-6, or θ crossing ±π/2) or produce a non-finite state is not taken: that run is
frozen at its last state and reported, the others go on.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, Mapping, Optional, Tuple

import numpy as np

from . import _core
from ._validate import as_float_array, check_output_size, choice, count, flag, positive_float
from ._validate import threads as _threads
from .params import QuadParams
from .statespace import DELTA_ROTOR_INPUTS, OUTPUTS_6DOF, ROTOR_INPUTS, STATES_6DOF, StateSpace
from .wind import as_wind, felt

__all__ = ["NonlinearQuad", "NonlinearTrajectory", "QuadrsWarning", "linearize", "STATES_NONLINEAR", "WRENCH_NONLINEAR"]

#: The 12 states: x y z vx vy vz phi theta psi p q r (the Rust core's names).
STATES_NONLINEAR = tuple(_core.OUTPUT_NAMES)
#: The wrench inputs of ``NonlinearQuad(p, inputs="wrench")``: [T, τx, τy, τz].
WRENCH_NONLINEAR = ("T", "tau_x", "tau_y", "tau_z")
_STATUS = dict(enumerate(_core.STATUS_NAMES))  # the Rust core's status codes and names


class QuadrsWarning(RuntimeWarning):
    """Runs of a batch stopped early (singular attitude or non-finite state)."""


@dataclasses.dataclass(frozen=True)
class NonlinearTrajectory:
    """A nonlinear simulation.

    Attributes
    ----------
    t : (T+1,) times; x : (T+1, 12) or (N, T+1, 12) states; u : the inputs as given;
    status : "ok" / "singular" / "nonfinite" (per run for a batch);
    status_step : step at which a run stopped (−1: it did not);
    saturated_steps : steps in which at least one rotor force was clipped;
    input_names : the names of u's columns (F1…F4, or T, tau_x, tau_y, tau_z for the wrench).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    status: Any
    status_step: Any
    saturated_steps: Any
    input_names: Tuple[str, ...] = dataclasses.field(default=ROTOR_INPUTS, repr=False)

    def to_xarray(self) -> Any:
        """The simulation as a labelled ``xarray.Dataset`` (needs ``pip install 'quadrs[xarray]'``).

        Returns
        -------
        xarray.Dataset
            ``x`` (run, time, state) with the states x y z vx vy vz phi theta psi p q r (and
            the produced rotor forces F1…F4 with lagged motors); ``u`` as given: (input,) for a
            constant input, (step, input) for one series, (run, step, input) for one per run;
            ``status``, ``status_step``, ``saturated_steps`` (run,) — no ``run`` for one run.
            Coordinates ``time`` t (s) and ``step`` (each step's start, s); units (m, m/s, rad,
            rad/s, N, N m) in ``state_unit``, ``input_unit`` and the ``units`` attributes. The
            values are this simulation's arrays, bit for bit.

        Raises
        ------
        ImportError
            When xarray is not installed (the message names the extra).
        """
        from ._labels import nonlinear_trajectory

        return nonlinear_trajectory(self)


def _params(p: Any) -> QuadParams:
    if not isinstance(p, QuadParams):
        raise TypeError(f"p: must be a QuadParams, got {type(p).__name__}")
    return p


class NonlinearQuad:
    """The nonlinear model of vehicle ``p``.

    Parameters
    ----------
    p : QuadParams
    inputs : {"rotor", "wrench"}
        What the input arrays hold: rotor forces F1..F4 (clipped) or [T, τx, τy, τz] (as given).
    """

    def __init__(self, p: QuadParams, inputs: str = "rotor") -> None:
        self.p = _params(p)
        self.inputs = choice("inputs", inputs, ("rotor", "wrench"))

    def __repr__(self) -> str:
        return f"NonlinearQuad({self.p!r}, inputs={self.inputs!r})"

    @property
    def hover_input(self) -> np.ndarray:
        """The input that holds hover: F = m g / 4 each, or [m g, 0, 0, 0]."""
        if self.inputs == "rotor":
            return np.full(4, self.p.hover_force)
        return np.array([self.p.mass * self.p.g, 0.0, 0.0, 0.0])

    @property
    def n_states(self) -> int:
        """Columns of the state: 16 with lagged motors (the produced rotor forces last), else 12."""
        return self.p.n_states

    def derivative(self, x: Any, F: Any, wind: Any = None) -> np.ndarray:
        """ẋ = f(x, F) (no clipping), for x (n,) and F (4,), or batches (N, n) and (N, 4); n = 12,
        or 16 with lagged motors (then the wrench is that of the produced forces x[12:16] and
        Ḟ = (F − x[12:16]) / τ). ``wind``: the air's velocity (3,) or (N, 3), felt through drag."""
        n = self.p.n_states
        if (wind is None and type(x) is np.ndarray and type(F) is np.ndarray and x.shape == (12,) and F.shape == (4,)
                and x.dtype == np.float64 and F.dtype == np.float64 and n == 12):
            # One state as float64 arrays: straight to the core (same call as below). Anything
            # it refuses (non-finite, strided) goes the general way, which words the error.
            try:
                return _core.nl_derivative(self.p, x.reshape(1, 12), F.reshape(1, 4), self.inputs == "wrench")[0]
            except ValueError:
                pass
        xa = as_float_array("x", x, (1, 2))
        Fa = as_float_array("F", F, (1, 2))
        if xa.shape[-1] != n:
            raise ValueError(f"x: last axis must have {n} states, got shape {xa.shape}")
        if Fa.shape[-1] != 4:
            raise ValueError(f"F: last axis must have 4 inputs, got shape {Fa.shape}")
        for name, a in (("x", xa), ("F", Fa)):
            if a.ndim == 2 and a.shape[0] == 0:
                raise ValueError(f"{name}: the batch is empty (0 runs)")
        batch = xa.ndim == 2 or Fa.ndim == 2
        N = max(xa.shape[0] if xa.ndim == 2 else 1, Fa.shape[0] if Fa.ndim == 2 else 1)
        if (xa.ndim == 2 and xa.shape[0] != N) or (Fa.ndim == 2 and Fa.shape[0] != N):
            raise ValueError(f"x: batch of {xa.shape[0] if xa.ndim == 2 else 1} states does not match F's {Fa.shape}")
        X = np.ascontiguousarray(np.broadcast_to(xa, (N, n)))
        U = np.ascontiguousarray(np.broadcast_to(Fa, (N, 4)))
        Wa = None
        if wind is not None:
            Wa = as_float_array("wind", wind, (1, 2))
            if Wa.shape[-1] != 3 or (Wa.ndim == 2 and Wa.shape[0] != N):
                raise ValueError(f"wind: must be (3,) or (N={N}, 3), got shape {Wa.shape}")
            Wa = np.ascontiguousarray(np.broadcast_to(Wa, (N, 3)))
        out = _core.nl_derivative(self.p, X, U, self.inputs == "wrench", Wa)
        return out if batch else out[0]

    def _prepare(self, F: Any, x0: Any, dt: Any, method: str, steps: Optional[int]):
        if method != "rk4":
            raise ValueError(f"method: only 'rk4' is available for the nonlinear model, got {method!r}")
        dt = positive_float("dt", dt)
        x0a = np.zeros(12) if x0 is None else as_float_array("x0", x0, (1, 2))
        if x0a.shape[-1] not in (12, self.p.n_states):
            raise ValueError(f"x0: last axis must have {self.p.n_states} states"
                             f"{' (or 12: rotors at hover)' if self.p.n_states == 16 else ''}, got shape {x0a.shape}")
        Fa = as_float_array("F", F, (1, 2, 3))
        if Fa.shape[-1] != 4:
            raise ValueError(f"F: last axis must have 4 inputs, got shape {Fa.shape}")
        if Fa.ndim == 1:
            if steps is None:
                raise ValueError("steps: a constant input F of shape (4,) needs steps=T")
            T = count("steps", steps, 0)
        else:
            T = Fa.shape[-2]
            if steps is not None and count("steps", steps, 0) != T:
                raise ValueError(f"steps: {steps} does not match F, which has T = {T} steps")
        if x0a.ndim == 2 and Fa.ndim == 3 and x0a.shape[0] != Fa.shape[0]:
            raise ValueError(f"x0: batch of {x0a.shape[0]} runs does not match F's batch of {Fa.shape[0]}")
        if x0a.ndim == 2 and x0a.shape[0] == 0:
            raise ValueError("x0: the batch is empty (0 runs)")
        if Fa.ndim == 3 and Fa.shape[0] == 0:
            raise ValueError("F: the batch is empty (0 runs)")
        batch = x0a.ndim == 2 or Fa.ndim == 3
        runs = x0a.shape[0] if x0a.ndim == 2 else (Fa.shape[0] if Fa.ndim == 3 else 1)
        return x0a, Fa, dt, T, batch, runs

    @staticmethod
    def _warn(out: Mapping[str, Any]) -> None:
        stopped = np.flatnonzero(out["status"] != 0)
        if stopped.size:
            first = int(stopped[0])
            warnings.warn(
                f"{stopped.size} run(s) stopped early, e.g. run {first}: {_STATUS[int(out['status'][first])]} at step "
                f"{int(out['status_step'][first])}; their states are frozen (see status / return_status=True)",
                QuadrsWarning,
                stacklevel=3,
            )

    def simulate(self, F: Any, x0: Any = None, *, dt: float, method: str = "rk4", steps: Optional[int] = None,
                 threads: Optional[int] = None, wind: Any = None) -> NonlinearTrajectory:
        """RK4 with the inputs held over each step; every state returned.

        Parameters
        ----------
        F : (T, 4), (N, T, 4), or (4,) with ``steps``
            Rotor forces (or wrenches, see ``inputs``), one sequence for all runs or one per run.
        x0 : (n,) or (N, n), optional
            Initial state(s), default zeros (hover at the origin); n = 12, or with lagged motors
            16 (the produced rotor forces last; 12 starts them at hover, m g / 4).
        dt : float
            Step (s).
        wind : Wind, optional
            The wind (felt through drag only); run i's turbulence draws from (wind.seed, i).
        """
        x0a, Fa, dt, T, batch, runs = self._prepare(F, x0, dt, method, steps)
        check_output_size("x", runs, T + 1, self.p.n_states)
        wind = as_wind(wind)
        felt(wind, self.p)
        out = _core.nl_propagate(self.p, x0a, Fa, dt, T, self.inputs == "wrench", True, _threads(threads), wind)
        if isinstance(F, np.ndarray) and np.may_share_memory(Fa, F):
            Fa = Fa.copy()  # the trajectory keeps the inputs: not the caller's array
        status = np.array([_STATUS[int(c)] for c in out["status"]])
        names = WRENCH_NONLINEAR if self.inputs == "wrench" else ROTOR_INPUTS
        if batch:
            return NonlinearTrajectory(np.arange(T + 1) * dt, out["x"], Fa, status, out["status_step"],
                                       out["sat_steps"], names)
        return NonlinearTrajectory(np.arange(T + 1) * dt, out["x"][0], Fa, str(status[0]), int(out["status_step"][0]),
                                   int(out["sat_steps"][0]), names)

    def propagate(self, F: Any, x0: Any = None, *, dt: float, method: str = "rk4", steps: Optional[int] = None,
                  threads: Optional[int] = None, return_status: bool = False, wind: Any = None):
        """Final state(s) only, (n,) or (N, n); memory O(N), GIL released, all cores. ``x0`` and
        ``wind`` as in :meth:`simulate`.

        A run that stopped early (singular or non-finite) keeps its last valid state and a
        :class:`QuadrsWarning` is issued, unless ``return_status=True``, which returns
        ``(x, status, status_step, saturated_steps)`` instead.
        """
        x0a, Fa, dt, T, batch, runs = self._prepare(F, x0, dt, method, steps)
        return_status = flag("return_status", return_status)
        wind = as_wind(wind)
        felt(wind, self.p)
        out = _core.nl_propagate(self.p, x0a, Fa, dt, T, self.inputs == "wrench", False, _threads(threads), wind)
        x = out["x"] if batch else out["x"][0]
        if return_status:
            status = np.array([_STATUS[int(c)] for c in out["status"]])
            if batch:
                return x, status, out["status_step"], out["sat_steps"]
            return x, str(status[0]), int(out["status_step"][0]), int(out["sat_steps"][0])
        self._warn(out)
        return x


def linearize(p: QuadParams, x_eq: Any = None, u_eq: Any = None, inputs: str = "rotor",
              wind: Any = None) -> StateSpace:
    """The Jacobian of the nonlinear model at (x_eq, u_eq), as a continuous StateSpace.

    Analytic derivatives (no finite differences). Default: hover at the origin with yaw 0,
    u_eq = m g / 4 per rotor (``inputs="rotor"``; the inputs are then the deviations δF) or
    [m g, 0, 0, 0] (``inputs="wrench"``; B is then the paper's B_U). At hover this is exactly
    ``model_6dof(p, inputs="rotor")`` (resp. ``model_6dof(p)``); outputs are x, y, z, φ, θ, ψ.

    With vehicle effects on, they are in the model: drag adds ∂F_drag/∂(v, φ, θ, ψ)/m to the
    velocity rows (−diag(k)/m at hover in still air) in the air velocity ``wind`` (3,); angular
    damping −k_ω/I to the rate rows; lagged motors give 16 states (the produced forces, whose
    equilibrium is u_eq's forces; x_eq may have 12 or 16 values) with the inputs entering
    through the motors, B = [0; N/τ] (N = I for rotor inputs, M⁻¹ for the wrench).
    """
    p = _params(p)
    inputs = choice("inputs", inputs, ("rotor", "wrench"))
    n = p.n_states
    xe = np.zeros(12) if x_eq is None else as_float_array("x_eq", x_eq, (1,))
    if xe.shape not in ((12,), (n,)):
        raise ValueError(f"x_eq: must have {n} states, got shape {xe.shape}")
    if u_eq is None:
        ue = np.full(4, p.hover_force) if inputs == "rotor" else np.array([p.mass * p.g, 0.0, 0.0, 0.0])
    else:
        ue = as_float_array("u_eq", u_eq, (1,))
        if ue.shape != (4,):
            raise ValueError(f"u_eq: must have 4 inputs, got shape {ue.shape}")
    we = np.zeros(3) if wind is None else as_float_array("wind", wind, (1,))
    if we.shape != (3,):
        raise ValueError(f"wind: must be the air velocity (3,), got shape {we.shape}")
    A, B = _core.nl_linearize(p, [float(v) for v in xe], [float(v) for v in ue], inputs == "wrench",
                              [float(v) for v in we])
    C = np.zeros((6, n))
    C[np.arange(6), [0, 1, 2, 6, 7, 8]] = 1.0
    names = DELTA_ROTOR_INPUTS if inputs == "rotor" else ("dT",) + WRENCH_NONLINEAR[1:]
    states = STATES_6DOF if n == 12 else tuple(STATES_6DOF) + ROTOR_INPUTS
    return StateSpace(A, B, C, np.zeros((6, 4)), states=states, inputs=names, outputs=OUTPUTS_6DOF)
