"""Step a vehicle, or a fleet of N, one step per call: the base of an environment loop.

A loop that decides each input as it goes (a controller of your own, an MPC, a reinforcement
learning environment) calls :meth:`Stepper.step` once per step. The states live in one NumPy
array that the stepper owns and updates in place; ``step`` returns that same array, so a step
costs a call into the Rust core and nothing else (no copy, no new array)::

    s = qr.Stepper(qr.NonlinearQuad(p), x0=np.zeros((1000, 12)), dt=2e-3)
    x = s.x                                   # (1000, 12), updated in place by every step
    for k in range(500):
        F = my_controller(x)                  # (1000, 4), or (4,) for every vehicle
        s.step(F)
    s.status, s.saturated_steps               # per vehicle, as the batch calls report them

Every step gives the bits of the batch calls: stepping a ``StateSpace`` T times from x0 with
inputs u[k] ends where ``simulate(u, x0)`` ends, and stepping a ``NonlinearQuad`` ends where
``propagate`` ends.
"""

from __future__ import annotations

from typing import Any, Optional, Union

import numpy as np

from . import _core
from ._validate import as_float_array, choice
from ._validate import threads as _threads
from .control import Envelope, _fleet
from .nonlinear import NonlinearQuad
from .statespace import StateSpace

__all__ = ["Stepper"]


class Stepper:
    """A vehicle (x0 of shape (n,)) or a fleet of N (x0 of shape (N, n)) stepped one step per call.

    Parameters
    ----------
    plant : StateSpace or NonlinearQuad
        A discrete system steps exactly (x⁺ = A x + B u, ``dt`` is its own); a continuous one
        with ``method`` "zoh" (exact) or "rk4" at step ``dt``. A nonlinear model takes one RK4
        step of ``dt`` with the inputs held (rotor forces clipped to ``[0, max_rotor_force]``
        and counted, or wrenches, as the model's ``inputs`` says).
    x0 : (n,) or (N, n)
        Initial states (default: zeros, one vehicle).
    dt : float
        Step (s), for a continuous or nonlinear plant.
    method : {"zoh", "rk4"}, optional
        Discretization of a continuous StateSpace (default "zoh").
    params : QuadParams, list of N QuadParams, or dict of per-run arrays, optional
        Nonlinear plant: the vehicle(s) flown (default: the model's own, for every vehicle).
    threads : int, optional
        Worker threads for fleets of 512 vehicles or more (fewer step on the calling thread).
    envelope : Envelope, optional
        Nonlinear plant: a vehicle whose state leaves this flight envelope (checked before and
        after every step, as in :func:`quadrs.closed_loop`) stops there, status "diverged",
        until it is reset (default None: no bounds).

    Attributes
    ----------
    x : (n,) or (N, n)
        The states, updated in place by :meth:`step` (which returns this same array).
    status : (N,) str, status_step : (N,) — a nonlinear vehicle whose step failed (singular,
        non-finite) keeps its state and status until :meth:`reset`; a linear one that reaches a
        non-finite state is reported and stepped on, as the batch calls do;
        saturated_steps : (N,); steps : int.
    """

    def __init__(self, plant: Union[StateSpace, NonlinearQuad], x0: Any = None, dt: Optional[float] = None, *,
                 method: Optional[str] = None, params: Any = None, threads: Optional[int] = None,
                 envelope: Optional[Envelope] = None) -> None:
        self._threads = _threads(threads)
        if isinstance(plant, StateSpace):
            n = plant.n_states
        elif isinstance(plant, NonlinearQuad):
            n = 12
        else:
            raise TypeError(f"plant: must be a quadrs.StateSpace or quadrs.NonlinearQuad, got {type(plant).__name__}")
        if envelope is not None and not isinstance(envelope, Envelope):
            raise TypeError(f"envelope: must be a quadrs.Envelope or None, got {type(envelope).__name__}")
        x = np.zeros(n) if x0 is None else as_float_array("x0", x0, (1, 2))
        if x.shape[-1] != n:
            raise ValueError(f"x0: last axis must have {n} states, got shape {x.shape}")
        self._single = x.ndim == 1
        X = np.ascontiguousarray(np.atleast_2d(x))
        if X.shape[0] == 0:
            raise ValueError("x0: the fleet is empty (0 vehicles)")
        if isinstance(plant, StateSpace):
            if params is not None:
                raise ValueError("params: only a nonlinear plant takes per-vehicle parameters")
            if envelope is not None:
                raise ValueError("envelope: only a nonlinear plant has a flight envelope")
            if plant.is_discrete:
                phi, gam, self.dt = plant._step_matrices(dt, method)
            else:
                m = choice("method", "zoh" if method is None else method, ("zoh", "rk4"))
                phi, gam, self.dt = plant._step_matrices(dt, m)
            self._s = _core.Stepper.linear(np.ascontiguousarray(phi), np.ascontiguousarray(gam), X)
            self.n_inputs = plant.n_inputs
        else:
            if method not in (None, "rk4"):
                raise ValueError(f"method: only 'rk4' is available for the nonlinear model, got {method!r}")
            if dt is None:
                raise ValueError("dt: a nonlinear plant needs a step dt")
            table = _fleet(params, plant.p, X.shape[0], "params")
            if params is None and plant.p.has_effects:
                raise ValueError("plant: the stepper flies the ideal rigid body; vehicle effects (motor_tau, drag, "
                                 "angular_drag) are flown by simulate, propagate, closed_loop and MonteCarlo")
            bounds = None if envelope is None else (envelope.max_tilt, envelope.max_position)
            self._s = _core.Stepper.nonlinear(plant.p, X, float(dt), plant.inputs == "wrench", table, bounds)
            self.dt = float(dt)
            self.n_inputs = 4
        self._x = self._s.x
        self.x = self._x[0] if self._single else self._x
        self.runs = X.shape[0]
        self.n_states = n
        self._s.configure(self.x, self._threads)
        # ``step`` is the Rust method itself: a step costs one call into the core.
        self.step = self._s.step  # type: ignore[method-assign]

    def step(self, u: Any) -> np.ndarray:  # replaced per instance by the core's own method
        """Advance one step with the inputs ``u`` held over it: (m,) for every vehicle, or (N, m).
        Returns :attr:`x` (the same array every time, updated in place)."""
        return self._s.step(u)

    def reset(self, x0: Any = None, *, runs: Any = None) -> np.ndarray:
        """Back to step 0 from ``x0`` (default zeros), statuses and counts cleared.

        With ``runs`` (vehicle indices, (k,)), only those vehicles go back to ``x0`` ((n,) for
        each, or (k, n)) with their statuses and counts cleared; the others and :attr:`steps`
        are untouched (a fleet whose episodes end at different steps)."""
        if runs is not None:
            return self._reset_runs(x0, runs)
        x = np.zeros(self.n_states) if x0 is None else as_float_array("x0", x0, (1, 2))
        if x.shape[-1] != self.n_states or (x.ndim == 2 and x.shape[0] != self.runs):
            raise ValueError(f"x0: must be ({self.n_states},) or ({self.runs}, {self.n_states}), got {x.shape}")
        X = np.ascontiguousarray(np.broadcast_to(x, (self.runs, self.n_states)))
        self._s.reset(X)
        return self.x

    def _reset_runs(self, x0: Any, runs: Any) -> np.ndarray:
        idx = np.asarray(runs)
        if idx.ndim != 1 or not (idx.size == 0 or np.issubdtype(idx.dtype, np.integer)):
            raise TypeError(f"runs: must be a 1-D array of vehicle indices, got {idx.dtype} of shape {idx.shape}")
        if idx.size and (idx.min() < 0 or idx.max() >= self.runs):
            raise ValueError(f"runs: indices must be in [0, {self.runs}), got {idx.min()} … {idx.max()}")
        k = idx.size
        x = np.zeros(self.n_states) if x0 is None else as_float_array("x0", x0, (1, 2))
        if x.shape[-1] != self.n_states or (x.ndim == 2 and x.shape[0] != k):
            raise ValueError(f"x0: must be ({self.n_states},) or ({k}, {self.n_states}), got {x.shape}")
        X = np.ascontiguousarray(np.broadcast_to(x, (k, self.n_states)))
        self._s.reset_runs(idx.astype(np.uint64), X)
        return self.x

    @property
    def steps(self) -> int:
        """Steps taken since the start or the last reset."""
        return int(self._s.steps)

    @property
    def t(self) -> float:
        """Time since the start or the last reset (s)."""
        return self.steps * self.dt

    @property
    def status(self) -> Any:
        """Per vehicle: "ok", "singular" or "nonfinite" (a str for one vehicle)."""
        s = np.array(_core.STATUS_NAMES)[self._s.status]
        return str(s[0]) if self._single else s

    @property
    def status_step(self) -> Any:
        """Per vehicle: the step that failed, −1 if none did."""
        s = self._s.status_step
        return int(s[0]) if self._single else s

    @property
    def saturated_steps(self) -> Any:
        """Per vehicle: steps with a rotor force clipped."""
        s = self._s.saturated_steps
        return int(s[0]) if self._single else s
