"""Linear state-space systems: the paper's models, discretization and fast propagation.

A continuous system is ẋ = A x + B u, y = C x + D u; a discrete one (``dt`` set) is
x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k]. Arrays follow SciPy: time on axis 0, a batch
of runs before it — one run x (T+1, n), a batch (N, T+1, n).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional, Sequence, Tuple

import numpy as np

from . import _core
from ._validate import (
    as_float_array,
    as_matrix,
    check_output_size,
    choice,
    count,
    positive_float,
)
from ._validate import threads as _threads
from .params import QuadParams

__all__ = ["StateSpace", "Trajectory", "model_3dof", "model_6dof", "ctrb", "obsv"]

STATES_3DOF = ("phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot")
STATES_6DOF = ("x", "y", "z", "x_dot", "y_dot", "z_dot", "phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot")
ROTOR_INPUTS = ("F1", "F2", "F3", "F4")
WRENCH_INPUTS = ("U1", "U2", "U3", "U4")
DELTA_ROTOR_INPUTS = ("dF1", "dF2", "dF3", "dF4")
OUTPUTS_3DOF = ("phi", "theta", "psi")
OUTPUTS_6DOF = ("x", "y", "z", "phi", "theta", "psi")


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """The result of a simulation.

    Attributes
    ----------
    t : ndarray, shape (T+1,)
        Times k·dt.
    x : ndarray, shape (T+1, n) or (N, T+1, n)
        States; x[..., 0, :] is the initial state.
    u : ndarray, shape (T, m) or (N, T, m)
        Inputs as applied (a constant input is shown broadcast over time).
    y : ndarray, shape (T, p) or (N, T, p)
        Outputs y[k] = C x[k] + D u[k], k = 0 … T−1 (computed on first access).
    states, inputs, outputs : tuple of str or None
        The names of the system simulated (None: x0…, u0…, y0…), for :meth:`to_xarray`.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    C: np.ndarray = dataclasses.field(repr=False)
    D: np.ndarray = dataclasses.field(repr=False)
    states: Optional[Tuple[str, ...]] = dataclasses.field(default=None, repr=False)
    inputs: Optional[Tuple[str, ...]] = dataclasses.field(default=None, repr=False)
    outputs: Optional[Tuple[str, ...]] = dataclasses.field(default=None, repr=False)

    @property
    def y(self) -> np.ndarray:
        cached = self.__dict__.get("_y")
        if cached is None:
            cached = self.x[..., :-1, :] @ self.C.T + self.u @ self.D.T
            object.__setattr__(self, "_y", cached)
        return cached

    @property
    def batch(self) -> bool:
        """True when the trajectory holds a batch of runs."""
        return self.x.ndim == 3

    def to_xarray(self) -> Any:
        """The trajectory as a labelled ``xarray.Dataset`` (needs ``pip install 'quadrs[xarray]'``).

        Returns
        -------
        xarray.Dataset
            ``x`` (run, time, state), ``u`` (run, step, input) and ``y`` (run, step, output),
            without ``run`` for one run. Coordinates: ``time`` t (s) and ``step`` (the start of
            each step, s); ``state``, ``input`` and ``output`` carry the system's names (for
            :func:`model_6dof`: x, y, z, x_dot, …, psi_dot; U1…U4) with their SI units in
            ``state_unit``, ``input_unit``, ``output_unit`` and in each variable's ``units``
            attribute. The values are this trajectory's arrays, bit for bit.

        Raises
        ------
        ImportError
            When xarray is not installed (the message names the extra).
        """
        from ._labels import trajectory

        return trajectory(self)


def _names(name: str, given: Optional[Sequence[str]], size: int, prefix: str) -> Tuple[str, ...]:
    if given is None:
        return tuple(f"{prefix}{i}" for i in range(size))
    if isinstance(given, (str, bytes)) or not hasattr(given, "__iter__"):
        raise TypeError(f"{name}: must be a sequence of {size} names, got {given!r}")
    names = tuple(str(s) for s in given)
    if len(names) != size:
        raise ValueError(f"{name}: expected {size} names, got {len(names)}")
    return names


class StateSpace:
    """A linear time-invariant system, continuous (``dt=None``) or discrete (``dt > 0``).

    ẋ = A x + B u, y = C x + D u   or   x[k+1] = A x[k] + B u[k], y[k] = C x[k] + D u[k]

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    C : array_like, shape (p, n), optional
        Default: the identity (every state is an output).
    D : array_like, shape (p, m), optional
        Default: zeros.
    dt : float, optional
        Sample time of a discrete system; None for continuous.
    states, inputs, outputs : sequence of str, optional
        Names (defaults x0…, u0…, y0…).
    """

    def __init__(
        self,
        A: Any,
        B: Any,
        C: Any = None,
        D: Any = None,
        dt: Optional[float] = None,
        states: Optional[Sequence[str]] = None,
        inputs: Optional[Sequence[str]] = None,
        outputs: Optional[Sequence[str]] = None,
    ) -> None:
        A = as_matrix("A", A)
        n = A.shape[0]
        if n == 0 or A.shape[1] != n:
            raise ValueError(f"A: must be square with n >= 1, got shape {A.shape}")
        B = as_float_array("B", B, (1, 2))
        if B.ndim == 1:
            B = B.reshape(n, -1) if B.size == n else B
        if B.ndim != 2 or B.shape[0] != n:
            raise ValueError(f"B: must have shape (n, m) with n = {n}, got {B.shape}")
        m = B.shape[1]
        C = np.eye(n) if C is None else as_matrix("C", C)
        if C.shape[1] != n:
            raise ValueError(f"C: must have shape (p, {n}), got {C.shape}")
        p = C.shape[0]
        D = np.zeros((p, m)) if D is None else as_matrix("D", D)
        if D.shape != (p, m):
            raise ValueError(f"D: must have shape ({p}, {m}), got {D.shape}")
        if dt is not None:
            dt = positive_float("dt", dt)
        # Keep read-only copies: the caller's arrays are neither changed (flags included) nor
        # shared, so editing them later does not change the system.
        A, B, C, D = (np.array(mat, copy=True) for mat in (A, B, C, D))
        for mat in (A, B, C, D):
            mat.setflags(write=False)
        self._A, self._B, self._C, self._D, self._dt = A, B, C, D, dt
        self._states = _names("states", states, n, "x")
        self._inputs = _names("inputs", inputs, m, "u")
        self._outputs = _names("outputs", outputs, p, "y")
        self._rk4_cache: dict = {}

    # -- properties -----------------------------------------------------------------------
    A = property(lambda self: self._A, doc="State matrix, (n, n).")
    B = property(lambda self: self._B, doc="Input matrix, (n, m).")
    C = property(lambda self: self._C, doc="Output matrix, (p, n).")
    D = property(lambda self: self._D, doc="Feed-through matrix, (p, m).")
    dt = property(lambda self: self._dt, doc="Sample time (None: continuous).")
    states = property(lambda self: self._states, doc="State names.")
    inputs = property(lambda self: self._inputs, doc="Input names.")
    outputs = property(lambda self: self._outputs, doc="Output names.")
    n_states = property(lambda self: self._A.shape[0], doc="n.")
    n_inputs = property(lambda self: self._B.shape[1], doc="m.")
    n_outputs = property(lambda self: self._C.shape[0], doc="p.")

    @property
    def is_discrete(self) -> bool:
        return self._dt is not None

    def __repr__(self) -> str:
        kind = f"discrete, dt={self._dt:g}" if self.is_discrete else "continuous"
        return f"StateSpace(n={self.n_states}, m={self.n_inputs}, p={self.n_outputs}, {kind})"

    def _with(self, A, B, C, D, dt) -> "StateSpace":
        return StateSpace._from_core(A, B, C, D, dt, self._states, self._inputs, self._outputs)

    @classmethod
    def _from_core(cls, A, B, C, D, dt, states, inputs, outputs) -> "StateSpace":
        """A system from arrays the core has just made (new, finite float64 of matching shapes,
        shared with no one), ``dt`` None or checked, and tuples of names of the right lengths:
        what ``__init__`` would keep, without its checks and copies (about 20 µs of a 25 µs
        ``model_6dof``). Keep in step with ``__init__``."""
        self = cls.__new__(cls)
        for mat in (A, B, C, D):
            mat.setflags(write=False)
        self._A, self._B, self._C, self._D, self._dt = A, B, C, D, dt
        self._states, self._inputs, self._outputs = states, inputs, outputs
        self._rk4_cache = {}
        return self

    # -- analysis -------------------------------------------------------------------------

    def poles(self) -> np.ndarray:
        """Eigenvalues of A, shape (n,), complex, sorted by (real, imag)."""
        return np.sort_complex(np.linalg.eigvals(self._A).astype(complex))

    def is_controllable(self, tol: Optional[float] = None) -> bool:
        """Kalman rank test: rank [B, AB, …, Aⁿ⁻¹B] = n."""
        return bool(np.linalg.matrix_rank(ctrb(self._A, self._B), tol) == self.n_states)

    def is_observable(self, tol: Optional[float] = None) -> bool:
        """Kalman rank test: rank [C; CA; …; CAⁿ⁻¹] = n."""
        return bool(np.linalg.matrix_rank(obsv(self._A, self._C), tol) == self.n_states)

    def is_stable(self) -> bool:
        """Asymptotic stability: Re λ < 0 (continuous) or |λ| < 1 (discrete) for every pole."""
        p = self.poles()
        return bool(np.all(np.abs(p) < 1.0) if self.is_discrete else np.all(p.real < 0.0))

    # -- conversion -----------------------------------------------------------------------

    def discretize(self, dt: float, method: str = "zoh") -> "StateSpace":
        """The discrete system with sample time ``dt``.

        method : {"zoh", "euler", "tustin"}
            "zoh": exact for inputs held over each step, [Ad Bd; 0 I] = exp([A B; 0 0] dt);
            "euler": Ad = I + A dt, Bd = B dt; "tustin": bilinear, C and D as
            ``scipy.signal.cont2discrete(method="bilinear")``.
        """
        if self.is_discrete:
            raise ValueError("dt: the system is already discrete")
        dt = positive_float("dt", dt)
        method = choice("method", method, ("zoh", "euler", "tustin"))
        Ad, Bd, Cd, Dd = _step_error(dt, _core.discretize, self._A, self._B, self._C, self._D, dt, method)
        return self._with(Ad, Bd, Cd, Dd, dt)

    def to_scipy(self):
        """A ``scipy.signal.StateSpace`` (discrete when ``dt`` is set)."""
        import scipy.signal

        if self.is_discrete:
            return scipy.signal.StateSpace(self._A, self._B, self._C, self._D, dt=self._dt)
        return scipy.signal.StateSpace(self._A, self._B, self._C, self._D)

    def to_control(self):
        """A ``control.StateSpace`` (needs the ``control`` package: pip install 'quadrs[control]')."""
        try:
            import control
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("to_control needs python-control: pip install 'quadrs[control]'") from exc
        kw = dict(states=list(self._states), inputs=list(self._inputs), outputs=list(self._outputs))
        if self.is_discrete:
            return control.ss(self._A, self._B, self._C, self._D, self._dt, **kw)
        return control.ss(self._A, self._B, self._C, self._D, **kw)

    # -- simulation -----------------------------------------------------------------------

    def _step_matrices(self, dt: Optional[float], method: Optional[str]) -> Tuple[np.ndarray, np.ndarray, float]:
        if self.is_discrete:
            if method is not None:
                raise ValueError(f"method: a discrete system steps exactly; got method={method!r}")
            if dt is not None and positive_float("dt", dt) != self._dt:
                raise ValueError(f"dt: the system is discrete with dt={self._dt}; got dt={dt}")
            assert self._dt is not None  # a discrete system has its step
            return self._A, self._B, self._dt
        if dt is None:
            raise ValueError("dt: a continuous system needs a step dt to simulate")
        dt = positive_float("dt", dt)
        method = choice("method", "rk4" if method is None else method, ("rk4", "zoh"))
        key = (method, dt)
        if key not in self._rk4_cache:
            if method == "rk4":
                self._rk4_cache[key] = _step_error(dt, _core.rk4_matrices, self._A, self._B, dt)
            else:
                Ad, Bd, _, _ = _step_error(dt, _core.discretize, self._A, self._B, self._C, self._D, dt, "zoh")
                self._rk4_cache[key] = (Ad, Bd)
        phi, gam = self._rk4_cache[key]
        return phi, gam, dt

    def _fast_step(self):
        """The core's copy of (A, B) of a discrete system, made once, for the one-run
        small-call path (it answers None for anything it does not take)."""
        step = self._rk4_cache.get("step")
        if step is None:
            step = self._rk4_cache["step"] = _core.LinearStep(self._A, self._B)
        return step

    def _prepare(self, u: Any, x0: Any, steps: Optional[int], keep_u: bool = True):
        n, m = self.n_states, self.n_inputs
        x0a = np.zeros(n) if x0 is None else as_float_array("x0", x0, (1, 2))
        if x0a.shape[-1] != n:
            raise ValueError(f"x0: last axis must have n = {n} entries, got shape {x0a.shape}")
        if u is None:
            if steps is None:
                raise ValueError("steps: give u, or steps=T for a zero input")
            T = count("steps", steps, 0)
            ua = None
            u_shown = np.broadcast_to(np.zeros(m), (T, m))
        else:
            ua = as_float_array("u", u, (1, 2, 3), finite=False)  # the core checks u (and names it)
            if ua.shape[-1] != m:
                raise ValueError(f"u: last axis must have m = {m} entries, got shape {ua.shape}")
            if ua.ndim == 1:
                if steps is None:
                    raise ValueError("steps: a constant input u of shape (m,) needs steps=T")
                T = count("steps", steps, 0)
                u_shown = np.broadcast_to(ua, (T, m))
            else:
                T = ua.shape[-2]
                if steps is not None and count("steps", steps, 0) != T:
                    raise ValueError(f"steps: {steps} does not match u, which has T = {T} steps")
                u_shown = ua
        nx = x0a.shape[0] if x0a.ndim == 2 else None
        nu = ua.shape[0] if ua is not None and ua.ndim == 3 else None
        if nx is not None and nu is not None and nx != nu:
            raise ValueError(f"x0: batch of {nx} runs does not match u's batch of {nu}")
        runs = nx if nx is not None else (nu if nu is not None else 1)
        if runs == 0:  # an empty batch is refused everywhere, naming the array that carries it
            raise ValueError(f"{'x0' if nx == 0 else 'u'}: the batch is empty (0 runs)")
        if keep_u and isinstance(u, np.ndarray) and np.may_share_memory(u_shown, u):
            u_shown = u_shown.copy()  # the trajectory keeps u: not the caller's array
        batch = nx is not None or nu is not None
        if batch and u_shown.ndim == 2:
            u_shown = np.broadcast_to(u_shown, (runs,) + u_shown.shape)
        return x0a, ua, T, runs, batch, u_shown

    def simulate(
        self,
        u: Any = None,
        x0: Any = None,
        *,
        dt: Optional[float] = None,
        method: Optional[str] = None,
        steps: Optional[int] = None,
        threads: Optional[int] = None,
    ) -> Trajectory:
        """Simulate and return every state.

        Parameters
        ----------
        u : array_like, shape (T, m), (N, T, m) or (m,), optional
            Inputs, held over each step: one sequence for all runs, one per run, or a constant
            (then ``steps`` = T is required). None with ``steps``: zero input.
        x0 : array_like, shape (n,) or (N, n), optional
            Initial state(s); default zeros. A batch axis on ``x0`` or ``u`` makes a batch.
        dt : float
            Step of a continuous system (required there; a discrete system uses its own).
        method : {"rk4", "zoh"}
            Continuous systems only: fixed-step classic RK4 (default) or exact ZOH steps.
        steps : int, optional
            Number of steps T when ``u`` does not give it.
        threads : int, optional
            Worker threads for a batch (default: ``quadrs.get_num_threads()``).

        Returns
        -------
        Trajectory
            ``t`` (T+1,), ``x`` (T+1, n) or (N, T+1, n), ``u``, and ``y`` (T, p) or (N, T, p).
        """
        if dt is None and method is None and steps is None and threads is None and self._dt is not None:
            fast = self._fast_step().simulate_one(u, x0, self._dt)
            if fast is not None:
                t, x, u_run = fast
                return Trajectory(t, x, u_run, self._C, self._D, self._states, self._inputs, self._outputs)
        phi, gam, h = self._step_matrices(dt, method)
        x0a, ua, T, runs, batch, u_shown = self._prepare(u, x0, steps)
        check_output_size("x", runs, T + 1, self.n_states)
        x = _core.propagate_linear(phi, gam, x0a, ua, T, runs, True, _threads(threads))
        if not batch:
            x = x[0]
        t = np.arange(T + 1, dtype=np.float64)
        t *= h
        return Trajectory(t, x, u_shown, self._C, self._D, self._states, self._inputs, self._outputs)

    def propagate(
        self,
        u: Any = None,
        x0: Any = None,
        *,
        dt: Optional[float] = None,
        method: Optional[str] = None,
        steps: Optional[int] = None,
        threads: Optional[int] = None,
    ) -> np.ndarray:
        """Like :meth:`simulate` but return the final state(s) only: (n,) or (N, n).

        Memory is O(N·n) whatever T; this is the fast path for batches.
        """
        if dt is None and method is None and steps is None and threads is None and self._dt is not None:
            fast = self._fast_step().propagate_one(u, x0)
            if fast is not None:
                return fast
        phi, gam, _ = self._step_matrices(dt, method)
        x0a, ua, T, runs, batch, _ = self._prepare(u, x0, steps, keep_u=False)  # u is not kept
        x = _core.propagate_linear(phi, gam, x0a, ua, T, runs, False, _threads(threads))
        return x if batch else x[0]


def _step_error(dt: float, fn: Any, *args: Any) -> Any:
    """``fn(*args)`` (a step-matrix computation of the core, which refuses step matrices that
    overflow); its failure for matrices that were checked finite can only come from the step,
    so the error names ``dt``."""
    try:
        return fn(*args)
    except ValueError as exc:
        raise ValueError(f"dt: {dt:g} s is too large for this system ({exc})") from None


def ctrb(A: Any, B: Any) -> np.ndarray:
    """Controllability matrix [B, AB, …, Aⁿ⁻¹B], shape (n, n·m)."""
    A = as_matrix("A", A)
    n = A.shape[0]
    if A.shape[1] != n or n == 0:
        raise ValueError(f"A: must be square with n >= 1, got shape {A.shape}")
    B = as_matrix("B", B, (n, None))
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(A @ blocks[-1])
    return np.hstack(blocks)


def obsv(A: Any, C: Any) -> np.ndarray:
    """Observability matrix [C; CA; …; CAⁿ⁻¹], shape (n·p, n)."""
    A = as_matrix("A", A)
    n = A.shape[0]
    if A.shape[1] != n or n == 0:
        raise ValueError(f"A: must be square with n >= 1, got shape {A.shape}")
    C = as_matrix("C", C, (None, n))
    return ctrb(A.T, C.T).T


def _params(p: Any) -> QuadParams:
    if not isinstance(p, QuadParams):
        raise TypeError(f"p: must be a QuadParams (e.g. QuadParams.preset('f450')), got {type(p).__name__}")
    return p


def model_3dof(p: QuadParams) -> StateSpace:
    """The 3DOF attitude model (paper eq. 21–22, any layout).

    x = [φ, θ, ψ, φ', θ', ψ'], u = [F1, F2, F3, F4] (N), y = [φ, θ, ψ];
    B rows 3–5 are the mixer's torque rows divided by Ix, Iy, Iz.
    """
    A, B, C, D = _core.model_3dof(_params(p))
    return StateSpace._from_core(A, B, C, D, None, STATES_3DOF, ROTOR_INPUTS, OUTPUTS_3DOF)


def model_6dof(p: QuadParams, inputs: str = "wrench") -> StateSpace:
    """The corrected 6DOF model (NED, z down).

    x = [x, y, z, x', y', z', φ, θ, ψ, φ', θ', ψ'], y = [x, y, z, φ, θ, ψ].

    inputs : {"wrench", "rotor"}
        "wrench": u = [U1, U2, U3, U4] = [T − m g, τx, τy, τz];
        "rotor": u = [δF1 … δF4] about the hover force m g / 4, B = B_U @ M.
    """
    inputs = choice("inputs", inputs, ("wrench", "rotor"))
    A, B, C, D = _core.model_6dof(_params(p), inputs)
    names = WRENCH_INPUTS if inputs == "wrench" else DELTA_ROTOR_INPUTS
    return StateSpace._from_core(A, B, C, D, None, STATES_6DOF, names, OUTPUTS_6DOF)
