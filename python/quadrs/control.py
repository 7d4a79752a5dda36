"""LQR design (CARE/DARE solved in the Rust core; the python-control-compatible functions live in
:mod:`quadrs.riccati`) and closed-loop flight with rotor saturation.

Closed loop, per control period (zero-order hold, every ``control_every`` plant steps):

1. U = −K (x − x_ref[k]) + ff[k]   (the paper's 6DOF inputs [U1..U4]);
2. F = M_nom⁻¹ (U + [m_nom g, 0, 0, 0])   (the controller's nominal mixer);
3. each F_i clipped to [0, max_rotor_force] of the flown vehicle (upper limit only when set);
4. one RK4 step of the plant with its own parameters: the nonlinear Newton–Euler model, or
   the linear 6DOF model ẋ = A x + B_U (M_true F − [m_true g, 0, 0, 0]).
"""

from __future__ import annotations

import dataclasses
from typing import Any, List, Optional, Sequence, Tuple

import numpy as np

from . import _core
from ._validate import as_float_array, as_matrix, check_output_size, choice, count, flag, positive_float
from ._validate import threads as _threads
from .params import QuadParams
from .riccati import ArgumentError, DimensionError, SlycotError, care, dare, dlqe, dlqr, lqe, lqr
from .statespace import StateSpace
from .wind import as_wind, felt

__all__ = [
    "ArgumentError",
    "DimensionError",
    "SlycotError",
    "care",
    "dare",
    "lqr",
    "dlqr",
    "lqe",
    "dlqe",
    "bryson",
    "default_weights",
    "ClosedLoopResult",
    "closed_loop",
    "closed_loop_poles",
    "Envelope",
    "STATUS",
]

#: Run status codes of closed-loop and Monte Carlo results.
STATUS = tuple(_core.STATUS_NAMES)  # indexed by the status codes of the Rust core


def bryson(max_state: Sequence[float], max_input: Sequence[float]) -> Tuple[np.ndarray, np.ndarray]:
    """Bryson's rule: Q = diag(1 / x_max²), R = diag(1 / u_max²) (each maximum > 0)."""
    xs = as_float_array("max_state", max_state, (1,))
    us = as_float_array("max_input", max_input, (1,))
    weights = []
    for name, v in (("max_state", xs), ("max_input", us)):
        if v.size == 0:
            raise ValueError(f"{name}: at least one tolerance is needed")
        if np.any(v <= 0):
            raise ValueError(f"{name}: every tolerance must be > 0")
        with np.errstate(over="ignore", under="ignore", divide="ignore"):
            w = 1.0 / v**2
        bad = np.flatnonzero(~np.isfinite(w) | (w < np.finfo(float).tiny))
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{name}: entry {i} ({v[i]:g}) is out of range: its weight 1 / {v[i]:g}**2 = {w[i]:g} "
                             "is not a finite, normal number")
        weights.append(np.diag(w))
    return weights[0], weights[1]


def default_weights(p: QuadParams) -> Tuple[np.ndarray, np.ndarray]:
    """Default LQR weights of the 6DOF model (wrench inputs), by Bryson's rule.

    Tolerated excursions: position 0.1 m, velocity 0.5 m/s, roll/pitch 0.1 rad, yaw 0.2 rad,
    body rates 1 rad/s; inputs: U1 up to 0.3 m g, roll/pitch torque up to 0.3 · d · m g / 2,
    yaw torque up to 0.3 · c · m g / 2 (i.e. rotor forces moving by about 30 % of hover).
    """
    if not isinstance(p, QuadParams):
        raise TypeError(f"p: must be a QuadParams, got {type(p).__name__}")
    mg = p.mass * p.g
    max_state = [0.1] * 3 + [0.5] * 3 + [0.1, 0.1, 0.2] + [1.0] * 3
    max_input = [0.3 * mg, 0.3 * p.arm * mg / 2, 0.3 * p.arm * mg / 2, 0.3 * p.yaw_coeff * mg / 2]
    try:
        return bryson(max_state, max_input)
    except ValueError as exc:  # the vehicle's scale is out of range, not an argument the caller gave
        raise ValueError(f"p: Bryson's rule overflows for this vehicle ({exc})") from None


@dataclasses.dataclass(frozen=True)
class Envelope:
    """Flight envelope: a run with ``|φ|`` or ``|θ|`` > ``max_tilt`` (rad) or a position coordinate
    beyond ``max_position`` (m) is marked diverged and frozen. ``inf`` switches a bound off."""

    max_tilt: float = _core.ENVELOPE_DEFAULT[0]
    max_position: float = _core.ENVELOPE_DEFAULT[1]

    def __post_init__(self) -> None:
        for name in ("max_tilt", "max_position"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise TypeError(f"{name}: must be a number, got {v!r}")
            object.__setattr__(self, name, float(v))
        _core.check_envelope(self.max_tilt, self.max_position)  # the Rust core's rule


@dataclasses.dataclass(frozen=True)
class ClosedLoopResult:
    """A closed-loop flight.

    Attributes
    ----------
    t : (T+1,) times.
    x : (T+1, 12) or (N, T+1, 12) states (a stopped run repeats its frozen state).
    u : (T, 4) or (N, T, 4) commanded U held over each step.
    F : (T, 4) or (N, T, 4) rotor forces applied (after clipping).
    saturated : (T, 4) or (N, T, 4) bool, rotor clipped.
    status : str or (N,) array of str: "ok", "diverged", "singular", "nonfinite".
    status_step : int or (N,): step at which the run stopped, −1 if it did not.
    saturated_steps : int or (N,): steps with any rotor clipped.
    xhat : (T+1, 12) or (N, T+1, 12) (final only: (12,) or (N, 12)), with an estimator: the
        estimate the controller acted on at each step; else None.
    x_ref : (T+1, 12), when tracking a trajectory: the reference state at each step; else None.
    """

    t: np.ndarray
    x: np.ndarray
    u: Optional[np.ndarray]
    F: Optional[np.ndarray]
    saturated: Optional[np.ndarray]
    status: Any
    status_step: Any
    saturated_steps: Any
    xhat: Optional[np.ndarray] = None
    x_ref: Optional[np.ndarray] = None

    @property
    def position_error(self) -> Optional[np.ndarray]:
        """When tracking: ``|p − p_ref|`` at each step, (T+1,) or (N, T+1) (None otherwise, or
        with final states only)."""
        if self.x_ref is None or self.u is None:  # not tracking, or final states only
            return None
        d = self.x[..., :3] - self.x_ref[:, :3]
        return np.sqrt((d[..., 0] ** 2 + d[..., 1] ** 2) + d[..., 2] ** 2)

    @property
    def stable(self) -> Any:
        """True where the run flew to the end inside the envelope."""
        return np.asarray(self.status) == "ok" if np.ndim(self.status) else self.status == "ok"

    def to_xarray(self) -> Any:
        """The flight as a labelled ``xarray.Dataset`` (needs ``pip install 'quadrs[xarray]'``).

        Returns
        -------
        xarray.Dataset
            ``x`` (run, time, state) with the states x y z vx vy vz phi theta psi p q r (and
            the produced rotor forces F1…F4 with lagged motors); with an estimator ``xhat``
            beside it (NaN for the rotor forces, which the filter does not estimate); ``u``
            (run, step, input) the commanded U1…U4, ``F`` and ``saturated`` (run, step, rotor);
            ``status``, ``status_step``, ``saturated_steps`` (run,). No ``run`` for one run;
            with ``full=False`` no ``time`` on ``x`` and ``xhat`` (final states) and no ``u``,
            ``F``, ``saturated``. Coordinates ``time`` t (s) and ``step`` (each step's start,
            s); SI units (m, m/s, rad, rad/s, N, N m) in ``state_unit``, ``input_unit`` and the
            ``units`` attributes. The values are this result's arrays, bit for bit.

        Raises
        ------
        ImportError
            When xarray is not installed (the message names the extra).

        Examples
        --------
        >>> ds = qr.closed_loop(p, K, reference=(1, 0, 0, 0), steps=500).to_xarray()  # doctest: +SKIP
        >>> ds.x.sel(state="x").plot()  # doctest: +SKIP
        """
        from ._labels import closed_loop as dataset

        return dataset(self)


def _setpoint(reference: Any, steps: int, runs: Optional[int]) -> Tuple[np.ndarray, bool]:
    """(array to pass, per_run) from a reference of shape (4,), (12,), (T,4), (T,12), (N,1,4), (N,1,12)."""
    if reference is None:
        return np.zeros((1, 12)), False
    r = _core.expand_reference(as_float_array("reference", reference, (1, 2, 3)))
    if r.ndim == 1:
        return r.reshape(1, 12), False
    if r.ndim == 2:
        if r.shape[0] != steps:
            raise ValueError(f"reference: a series must have T = {steps} rows, got {r.shape[0]}")
        return np.ascontiguousarray(r), False
    if r.shape[1] != 1:
        raise ValueError(f"reference: per-run setpoints must be (N, 1, 4|12), got {r.shape}")
    if runs is not None and r.shape[0] != runs:
        raise ValueError(f"reference: {r.shape[0]} per-run setpoints for {runs} runs")
    return np.ascontiguousarray(r[:, 0, :]), True


# Fields of a per-run vehicle table and their widths, in the Rust core's column order (the
# columns of a 3-vector field are named after its first: Ix, drag_x, angular_drag_p).
_FIRSTS = {"Ix": "inertia", "drag_x": "drag", "angular_drag_p": "angular_drag"}
_MEMBERS = {"Iy", "Iz", "drag_y", "drag_z", "angular_drag_q", "angular_drag_r"}
_FLEET_WIDTH = {_FIRSTS.get(c, c): (3 if c in _FIRSTS else 1) for c in _core.FLEET_COLUMNS if c not in _MEMBERS}


def _fleet_row(q: QuadParams) -> List[float]:
    """One row of the vehicle table from a QuadParams (max_rotor_force None: inf)."""
    row: List[float] = []
    for name, width in _FLEET_WIDTH.items():
        v = getattr(q, name)
        if name == "max_rotor_force" and v is None:
            v = np.inf
        row.extend([float(a) for a in v] if width == 3 else [float(v)])
    return row


def _fleet_size(p_true: Any) -> Optional[int]:
    """Number of vehicles a per-run ``p_true`` (list or dict) describes, None if it is shared or
    cannot tell (then :func:`_fleet` reports the problem)."""
    if p_true is None or isinstance(p_true, QuadParams):
        return None
    if isinstance(p_true, (str, bytes)) or not hasattr(p_true, "__iter__"):
        raise TypeError(f"p_true: must be a QuadParams, a list of QuadParams or a dict of per-run arrays, "
                        f"got {type(p_true).__name__}")
    if isinstance(p_true, dict):
        for k, v in p_true.items():
            if k in _FLEET_WIDTH and np.size(v) % _FLEET_WIDTH[k]:
                raise ValueError(f"p_true[{k!r}]: must have N x {_FLEET_WIDTH[k]} values, got {np.size(v)}")
        sizes = {np.size(v) // _FLEET_WIDTH[k] for k, v in p_true.items() if k in _FLEET_WIDTH}
        return sizes.pop() if len(sizes) == 1 else None
    try:
        return len(p_true)
    except TypeError:
        return None


def _fleet(p_true: Any, nominal: QuadParams, runs: int, arg: str = "p_true") -> Optional[np.ndarray]:
    """Per-run parameter table (N, 8) [m, Ix, Iy, Iz, d, c, g, Fmax] or None (nominal)."""
    if p_true is None:
        return None
    if isinstance(p_true, QuadParams):
        plist = [p_true] * runs
    elif isinstance(p_true, dict):
        unknown = sorted(set(p_true) - set(_FLEET_WIDTH), key=str)
        if unknown:
            raise ValueError(f"{arg}[{unknown[0]!r}]: unknown key (unknown: {unknown})")
        base = np.array([_fleet_row(nominal)] * runs)
        at = 0
        for key, width in _FLEET_WIDTH.items():
            idx = list(range(at, at + width))
            at += width
            if key in p_true:
                given = as_float_array(f"{arg}[{key!r}]", p_true[key], (0, 1, 2), finite=False)
                if given.size != runs * width:
                    raise ValueError(f"{arg}[{key!r}]: must have {runs} x {width} values")
                v = given.reshape(runs, width)
                base[:, idx] = np.where(np.isnan(v), np.inf, v) if key == "max_rotor_force" else v
        return np.ascontiguousarray(base)
    else:
        plist = list(p_true)
        if len(plist) != runs:
            raise ValueError(f"{arg}: {len(plist)} vehicles for {runs} runs")
        for i, q in enumerate(plist):
            if not isinstance(q, QuadParams):
                raise TypeError(f"{arg}[{i}]: must be a QuadParams, got {type(q).__name__}")
    return np.array([_fleet_row(q) for q in plist])


def closed_loop(
    p: QuadParams,
    K: Any,
    plant: str = "nonlinear",
    x0: Any = None,
    reference: Any = None,
    dt: float = 2e-3,
    steps: int = 1000,
    control_every: int = 1,
    p_true: Any = None,
    feedforward: Any = None,
    envelope: Optional[Envelope] = None,
    full: bool = True,
    threads: Optional[int] = None,
    wind: Any = None,
    sensors: Any = None,
    estimator: Any = None,
) -> ClosedLoopResult:
    """Fly the closed loop (see the module docstring for the four steps).

    Parameters
    ----------
    p : QuadParams
        The nominal vehicle the controller was designed for (its mixer and m g are used).
    K : array_like, (4, 12) or (4, 16)
        Gain on the 6DOF state: U = −K (x − x_ref). With lagged motors a (4, 16) gain also
        feeds back the produced rotor forces (their setpoint: the nominal hover force m g / 4);
        a (4, 12) gain ignores the lag.
    plant : {"nonlinear", "linear"}
    x0 : (12,) or (N, 12), optional
        Initial state(s); default hover at the origin. (N, 12) makes a batch.
    reference : optional
        Hover setpoint (x, y, z, yaw) (4,), full state (12,), a series (T, 4) / (T, 12),
        per-run setpoints (N, 1, 4) / (N, 1, 12), or a trajectory of :mod:`quadrs.trajectory`
        (tracked with the flatness feed-forward at the RK4 stage times plus the feedback on the
        error to the reference state, :mod:`quadrs.tracking`; ``x0`` then defaults to the
        reference's start). Default: the origin.
    dt : float
        Plant step (s). ``steps``: number of plant steps T.
    control_every : int
        Control period in plant steps (zero-order hold in between).
    p_true : QuadParams, list of N QuadParams, or dict of per-run arrays, optional
        The vehicle(s) actually flown (mass, inertia, arm, yaw_coeff, g, max_rotor_force);
        default: the nominal one. A list or dict of N vehicles with a single ``x0`` flies all
        N from that initial state.
    feedforward : (4,) or (T, 4), optional
        Added to U.
    envelope : Envelope, optional
        Divergence bounds (default ``Envelope()``: tilt 1.4 rad, position 1000 m).
    full : bool
        Return trajectories (default) or final states only (then ``x`` is (N, n) and
        u/F/saturated are None; memory O(N)).
    wind : Wind, optional
        The wind, felt through the flown vehicles' drag; run i's turbulence draws from the
        stream (wind.seed, i).

    With vehicle effects on (``p_true``'s, or ``p``'s when ``p_true`` is None), the runs fly the
    plant with them; with lagged motors the states have n = 16 columns (the produced forces
    last; ``x0`` may have 12 columns, the rotors then start at hover).

    estimator : KalmanFilter, optional
        Output feedback (:mod:`quadrs.estimation`): the controller acts on the estimate x̂ of a
        steady-state Kalman filter (``quadrs.kalman``, ``quadrs.lqg``) fed by its sensors;
        ``xhat`` holds it. The filter starts from its ``x0`` or each run's own start.
    sensors : Sensors, optional
        Other sensors of the filter's outputs to fly (a bias, a delay, other noise than designed).
    """
    if not isinstance(p, QuadParams):
        raise TypeError(f"p: must be a QuadParams, got {type(p).__name__}")
    Ka = as_float_array("K", K, (2,))
    K = as_matrix("K", K, (4, 16 if Ka.shape == (4, 16) else 12))
    plant = choice("plant", plant, ("nonlinear", "linear"))
    dt = positive_float("dt", dt)
    steps = count("steps", steps, 0)
    control_every = count("control_every", control_every, 1)
    full = flag("full", full)
    env = Envelope() if envelope is None else envelope
    if not isinstance(env, Envelope):
        raise TypeError(f"envelope: must be an Envelope, got {type(envelope).__name__}")
    from .tracking import is_trajectory, tables

    track = None
    if is_trajectory(reference):
        if feedforward is not None:
            raise ValueError("feedforward: a trajectory reference brings its own feed-forward (flatness); "
                             "give one or the other")
        if steps < 1:
            raise ValueError("steps: tracking a trajectory needs at least 1 step")
        if K.shape[1] == 16:
            raise ValueError("K: a (4, 16) gain feeds back the rotor forces around hover; tracking a trajectory "
                             "takes a (4, 12) gain (its rotor forces are far from hover along the path)")
        track = tables(reference, p, dt, steps)
        reference = track.setpoint
        feedforward = track.feedforward
        if x0 is None:
            x0 = track.states[0]
    x0a = np.zeros(12) if x0 is None else as_float_array("x0", x0, (1, 2))
    if x0a.shape[-1] not in (12, 16):
        raise ValueError(f"x0: last axis must have 12 states (16 with lagged motors), got shape {x0a.shape}")
    width = x0a.shape[-1]
    batch = x0a.ndim == 2
    ref, per_run = _setpoint(reference, steps, x0a.shape[0] if batch else None)
    carrier = "x0"  # the argument whose batch axis sets the number of runs
    if per_run and not batch:
        x0a = np.broadcast_to(x0a, (ref.shape[0], width))
        batch, carrier = True, "reference"
    fleet = _fleet_size(p_true)
    if fleet == 0:
        raise ValueError("p_true: the batch is empty (0 vehicles)")
    if not batch and fleet is not None and fleet > 0:
        # one initial state, N vehicles: every vehicle starts from it (like per-run setpoints)
        x0a = np.broadcast_to(x0a, (fleet, width))
        batch = True
    X0 = np.ascontiguousarray(np.atleast_2d(x0a))
    runs = X0.shape[0]
    if runs == 0:
        raise ValueError(f"{carrier}: the batch is empty (0 runs)")
    table = _fleet(p_true, p, runs)
    if table is not None and not isinstance(p_true, QuadParams):
        batch = True
    ff = None
    if feedforward is not None:
        ff = as_float_array("feedforward", feedforward, (1, 2))
        if ff.shape[-1] != 4 or (ff.ndim == 2 and ff.shape[0] != steps and track is None):
            raise ValueError(f"feedforward: must be (4,) or (T={steps}, 4), got {ff.shape}")
        ff = np.ascontiguousarray(ff.reshape(1, 4) if ff.ndim == 1 else ff)
    if full:
        check_output_size("x", runs, steps + 1, 16)
    wind = as_wind(wind)
    felt(wind, p if p_true is None else (p_true if isinstance(p_true, QuadParams) else
                                         (list(p_true) if isinstance(p_true, (list, tuple)) else p)))
    from .estimation import resolve

    kf = resolve(estimator, sensors, plant)
    out = _core.closed_loop(K, p, table, plant, X0, ref, per_run, ff, dt, steps, control_every,
                            env.max_tilt, env.max_position, bool(full), _threads(threads), wind,
                            None if kf is None else kf.core(p))
    status = np.array(STATUS, dtype=object)[out["status"]].astype(str)
    pick = (lambda a: a) if batch else (lambda a: a[0])
    res = dict(
        x=pick(out["x"]),
        u=pick(out["u"]) if full else None,
        F=pick(out["F"]) if full else None,
        saturated=pick(out["saturated"]) if full else None,
        status=pick(status) if batch else str(status[0]),
        status_step=pick(out["status_step"]) if batch else int(out["status_step"][0]),
        saturated_steps=pick(out["sat_steps"]) if batch else int(out["sat_steps"][0]),
        xhat=pick(out["xhat"]) if "xhat" in out else None,
        x_ref=None if track is None else track.states.copy(),
    )
    return ClosedLoopResult(t=np.arange(steps + 1) * dt, **res)


def closed_loop_poles(sys: StateSpace, K: Any) -> np.ndarray:
    """Eigenvalues of A − B K (continuous or discrete ``sys``), sorted; the loop is stable when
    every real part is < 0 (continuous) or every modulus < 1 (discrete)."""
    if not isinstance(sys, StateSpace):
        raise TypeError(f"sys: must be a StateSpace, got {type(sys).__name__}")
    K = as_matrix("K", K, (sys.n_inputs, sys.n_states))
    return np.sort_complex(np.linalg.eigvals(sys.A - sys.B @ K).astype(complex))
