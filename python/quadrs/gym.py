"""Gymnasium environments: a quadcopter that hovers at a point or visits waypoints, one vehicle
(:class:`QuadrotorEnv`, a ``gymnasium.Env``) or a fleet of N stepped together
(:class:`QuadrotorVectorEnv`, a ``gymnasium.vector.VectorEnv``), both flown by
:class:`quadrs.Stepper` (one RK4 step of the rigid body per env step, rotor saturation, the flight
envelope checked in the Rust core).

Importing this module registers ``quadrs/Hover-v0`` and ``quadrs/Waypoints-v0``::

    import gymnasium as gym
    import quadrs.gym  # noqa: F401 (registers the ids)

    env = gym.make("quadrs/Hover-v0", actions="wrench")
    envs = gym.make_vec("quadrs/Hover-v0", num_envs=1000)     # QuadrotorVectorEnv

It needs the ``gym`` extra (``pip install 'quadrs[gym]'``: gymnasium ≥ 1.0); ``import quadrs``
does not import it. Observations, actions, rewards, terminations, seeding and the autoreset
mode are documented in ``docs/gym.md`` and on :class:`QuadrotorEnv`.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Dict, List, Optional, Sequence, SupportsFloat, Tuple, Union

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as e:  # pragma: no cover - exercised in a venv without gymnasium
    raise ImportError("quadrs.gym needs gymnasium >= 1.0: install the extra with pip install 'quadrs[gym]'") from e

from . import _core
from ._validate import as_float_array, choice, count, flag, positive_float
from .control import Envelope
from .nonlinear import NonlinearQuad
from .params import QuadParams
from .stepper import Stepper

if int(gymnasium.__version__.split(".")[0]) < 1:  # pragma: no cover
    raise ImportError(f"quadrs.gym needs gymnasium >= 1.0 (found {gymnasium.__version__}): "
                      "install the extra with pip install 'quadrs[gym]'")

__all__ = ["QuadrotorEnv", "QuadrotorVectorEnv", "Reward", "Spread", "OBS_SCALE", "TASKS", "ENV_IDS"]

#: The tasks: "hover" (reach and hold ``target``) and "waypoints" (visit ``waypoints`` in order).
TASKS = ("hover", "waypoints")

#: The registered ids and their task.
ENV_IDS = {"quadrs/Hover-v0": "hover", "quadrs/Waypoints-v0": "waypoints"}

#: Divisors of the velocity (m/s) and angular-rate (rad/s) errors of a normalized observation;
#: positions are divided by the envelope's ``max_position``, φ and θ by its ``max_tilt``, ψ by π.
OBS_SCALE = {"velocity": 5.0, "rate": 10.0}

_OBS_BOUND = float(np.finfo(np.float32).max)  # finite, so the Box has bounds; never reached in flight
_DEFAULT_STEPS = {"hover": 500, "waypoints": 1500}
_DEFAULT_WAYPOINTS = ((1.0, 0.0, -1.0), (1.0, 1.0, -1.0), (0.0, 1.0, -1.0), (0.0, 0.0, -1.0))


def _nonnegative_fields(obj: Any) -> None:
    """Check (and make floats of) the fields of a frozen dataclass of finite numbers >= 0."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise TypeError(f"{f.name}: must be a number, got {v!r}")
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{f.name}: must be a finite number >= 0, got {v}")
        object.__setattr__(obj, f.name, float(v))


@dataclasses.dataclass(frozen=True)
class Reward:
    """Weights of the reward of one step (see :class:`QuadrotorEnv`, "Rewards").

    r = alive − position ‖Δp‖² − velocity ‖v‖² − attitude (φ² + θ² + ψ²) − rate ‖ω‖²
    − action ‖a − a_hover‖² − crash·[left the envelope] + waypoint·[reached a waypoint]

    with the errors in SI units (m, m/s, rad, rad/s) relative to the current target and ``a`` the
    normalized action. Every weight must be a finite number ≥ 0.
    """

    alive: float = 1.0
    position: float = 1.0
    velocity: float = 0.1
    attitude: float = 0.1
    rate: float = 0.01
    action: float = 0.01
    crash: float = 10.0
    waypoint: float = 10.0

    def __post_init__(self) -> None:
        _nonnegative_fields(self)


@dataclasses.dataclass(frozen=True)
class Spread:
    """Half-widths of the uniform initial-state draws around the start: each of x, y, z (m),
    vx, vy, vz (m/s), φ, θ, ψ (rad) and p, q, r (rad/s) is ``start + w · (2 u − 1)``, u in [0, 1)."""

    position: float = 0.5
    velocity: float = 0.2
    attitude: float = 0.1
    rate: float = 0.2

    def __post_init__(self) -> None:
        _nonnegative_fields(self)

    def vector(self) -> np.ndarray:
        """The 12 half-widths in state order."""
        return np.repeat([self.position, self.velocity, self.attitude, self.rate], 3)


def _typed(name: str, value: Any, cls: type, default: Any) -> Any:
    if value is None:
        return default
    if not isinstance(value, cls):
        raise TypeError(f"{name}: must be a {cls.__module__}.{cls.__name__}, got {type(value).__name__}")
    return value


def _point(name: str, value: Any) -> np.ndarray:
    p = as_float_array(name, value, (1,))
    if p.shape != (3,):
        raise ValueError(f"{name}: must be a point (x, y, z) of shape (3,), got shape {p.shape}")
    return p.copy()


@dataclasses.dataclass(frozen=True)
class _Config:
    """The validated arguments common to the single and the vector environment."""

    task: str
    params: QuadParams
    dt: float
    max_episode_steps: int
    actions: str
    normalize_obs: bool
    start: np.ndarray
    targets: np.ndarray  # (K, 3): the hover target (K = 1) or the waypoints
    waypoint_radius: float
    envelope: Envelope
    spread: Spread
    reward: Reward
    lo: np.ndarray  # the input of action −1 (rotor forces or [T, τx, τy, τz])
    hi: np.ndarray  # the input of action +1
    mixer_inverse: np.ndarray
    a_hover: np.ndarray
    obs_scale: np.ndarray


def _config(task: str, params: Optional[QuadParams], dt: float, max_episode_steps: Optional[int], actions: str,
            normalize_obs: bool, start: Any, target: Any, waypoints: Any, waypoint_radius: float,
            envelope: Optional[Envelope], spread: Optional[Spread], reward: Optional[Reward]) -> _Config:
    task = choice("task", task, TASKS)
    p = _typed("params", params, QuadParams, None)
    if p is None:
        p = QuadParams.preset("crazyflie")
    if p.has_effects:
        raise ValueError("params: the environment flies the ideal rigid body (qr.Stepper); vehicle effects "
                         "(motor_tau, drag, angular_drag) must be off")
    if p.max_rotor_force is None:
        raise ValueError("params: the actions are scaled by max_rotor_force, which is not set; set it, "
                         "e.g. p.replace(max_rotor_force=2 * p.hover_force)")
    dt = positive_float("dt", dt)
    steps = _DEFAULT_STEPS[task] if max_episode_steps is None else count("max_episode_steps", max_episode_steps, 1)
    actions = choice("actions", actions, ("rotor", "wrench"))
    normalize_obs = flag("normalize_obs", normalize_obs)
    env = _typed("envelope", envelope, Envelope, Envelope(max_position=10.0))
    spread = _typed("spread", spread, Spread, Spread())
    reward = _typed("reward", reward, Reward, Reward())
    start_p = _point("start", (0.0, 0.0, -1.0) if start is None else start)
    if task == "hover":
        if waypoints is not None:
            raise ValueError("waypoints: only the waypoints task takes waypoints (use target for hover)")
        targets = _point("target", start_p if target is None else target)[None, :]
    else:
        if target is not None:
            raise ValueError("target: only the hover task takes a target (use waypoints)")
        targets = as_float_array("waypoints", _DEFAULT_WAYPOINTS if waypoints is None else waypoints, (2,)).copy()
        if targets.shape[0] == 0 or targets.shape[1] != 3:
            raise ValueError(f"waypoints: must be (K, 3) with K >= 1, got shape {targets.shape}")
    radius = positive_float("waypoint_radius", waypoint_radius)
    # Every target, and every start the draws can give, inside the envelope (the core's rule).
    for name, pts in (("target" if task == "hover" else "waypoints", targets), ("start", start_p[None, :])):
        reach = np.abs(pts) + (spread.position if name == "start" else 0.0)
        if np.any(reach > env.max_position):
            raise ValueError(f"{name}: outside the envelope's max_position = {env.max_position} m"
                             + (f" (with the spread of {spread.position} m)" if name == "start" else ""))
    if spread.attitude > env.max_tilt:
        raise ValueError(f"spread: attitude {spread.attitude} rad exceeds the envelope's max_tilt = {env.max_tilt}")
    # The action scales: every rotor in [0, max_rotor_force]; a wrench component over the same box.
    f_max = float(p.max_rotor_force)
    M = p.mixer()
    if actions == "rotor":
        lo, hi = np.zeros(4), np.full(4, f_max)
        u_hover = np.full(4, p.hover_force)
    else:
        lo, hi = f_max * np.minimum(M, 0).sum(axis=1), f_max * np.maximum(M, 0).sum(axis=1)
        u_hover = np.array([p.weight, 0.0, 0.0, 0.0])
    a_hover = 2.0 * (u_hover - lo) / (hi - lo) - 1.0
    pos = env.max_position if math.isfinite(env.max_position) else 1.0
    tilt = env.max_tilt if math.isfinite(env.max_tilt) else math.pi / 2
    scale = np.repeat([pos, OBS_SCALE["velocity"], 0.0, OBS_SCALE["rate"]], 3)
    scale[6:9] = (tilt, tilt, math.pi)
    return _Config(task=task, params=p, dt=dt, max_episode_steps=steps, actions=actions, normalize_obs=normalize_obs,
                   start=start_p, targets=targets, waypoint_radius=radius, envelope=env, spread=spread,
                   reward=reward, lo=lo, hi=hi, mixer_inverse=p.mixer_inverse(), a_hover=a_hover,
                   obs_scale=scale if normalize_obs else np.ones(12))


def _seed(name: str, value: Any) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or not 0 <= int(value) < 2**64:
        raise ValueError(f"{name}: must be an integer in [0, 2**64), got {value!r}")
    return int(value)


class _Fleet:
    """The dynamics, observations, rewards and episode bookkeeping of N vehicles (NumPy over the
    fleet, one Stepper call per step): the common part of the single and the vector env."""

    def __init__(self, cfg: _Config, vehicles: np.ndarray, threads: Optional[int] = None) -> None:
        self.cfg = cfg
        self.vehicles = vehicles.astype(np.uint64)  # each vehicle's index in the streams
        n = vehicles.size
        self.n = n
        self.stepper = Stepper(NonlinearQuad(cfg.params), np.zeros((n, 12)), dt=cfg.dt, envelope=cfg.envelope,
                               threads=threads)
        self.x = self.stepper.x  # (N, 12), updated in place by every step
        self.seeds = np.zeros(n, dtype=np.uint64)
        self.episodes = np.zeros(n, dtype=np.uint64)
        self.k = np.zeros(n, dtype=np.int64)  # steps in the current episode
        self.wp = np.zeros(n, dtype=np.int64)  # index of the current target
        self.ref = np.zeros((n, 12))
        self.inv_scale = 1.0 / cfg.obs_scale
        self.spread = cfg.spread.vector()
        self.centre = np.zeros(12)
        self.centre[:3] = cfg.start
        self._half_range = 0.5 * (cfg.hi - cfg.lo)

    # -- actions ----------------------------------------------------------------------------

    def to_input(self, a: np.ndarray) -> np.ndarray:
        """Input (rotor forces or wrench) of the actions, clipped to [−1, 1] first."""
        return self._input(np.clip(a, -1.0, 1.0))

    def _input(self, a: np.ndarray) -> np.ndarray:
        c = self.cfg
        return c.lo + (a + 1.0) * self._half_range

    def to_action(self, u: np.ndarray) -> np.ndarray:
        c = self.cfg
        return 2.0 * (u - c.lo) / (c.hi - c.lo) - 1.0

    def forces(self, a: np.ndarray) -> np.ndarray:
        """Rotor forces of actions already clipped to [−1, 1]."""
        u = self._input(a)
        if self.cfg.actions == "rotor":
            return u
        Mi = self.cfg.mixer_inverse  # F = M⁻¹ U, summed in a fixed order (a matmul's bits depend on N)
        return ((u[:, 0:1] * Mi[:, 0] + u[:, 1:2] * Mi[:, 1]) + u[:, 2:3] * Mi[:, 2]) + u[:, 3:4] * Mi[:, 3]

    # -- episodes ---------------------------------------------------------------------------

    def reset(self, idx: np.ndarray) -> None:
        """Start a new episode for the vehicles ``idx`` (seeds and episode numbers set already)."""
        u = _core.episode_uniforms(self.seeds[idx], self.vehicles[idx], self.episodes[idx], 12)
        x0 = self.centre + self.spread * (2.0 * u - 1.0)
        self.stepper.reset(x0, runs=idx)
        self.k[idx] = 0
        self.wp[idx] = 0
        self.ref[idx, :3] = self.cfg.targets[0]

    def observe(self, idx: Any = slice(None)) -> np.ndarray:
        return ((self.x[idx] - self.ref[idx]) * self.inv_scale).astype(np.float32)

    def step(self, actions: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One step of every vehicle: (obs, reward, terminated, truncated), each (N, ...)."""
        a = np.clip(actions, -1.0, 1.0)
        self.stepper.step(self.forces(a))
        c, w = self.cfg, self.cfg.reward
        x = self.x
        e = x - self.ref
        sq = lambda j0: e[:, j0] ** 2 + e[:, j0 + 1] ** 2 + e[:, j0 + 2] ** 2  # noqa: E731 (in order: same bits for any N)
        d2 = sq(0)
        da = a - c.a_hover
        r = (w.alive - w.position * d2 - w.velocity * sq(3) - w.attitude * sq(6) - w.rate * sq(9)
             - w.action * (((da[:, 0] ** 2 + da[:, 1] ** 2) + da[:, 2] ** 2) + da[:, 3] ** 2))
        terminated = self.stepper._s.status != 0  # left the envelope (or a singular / non-finite step)
        r = r - w.crash * terminated
        self.k += 1
        if c.task == "waypoints":
            reached = ~terminated & (d2 <= c.waypoint_radius ** 2)
            r = r + w.waypoint * reached
            self.wp += reached
            done = self.wp >= len(c.targets)
            terminated = terminated | done
            self.ref[:, :3] = c.targets[np.minimum(self.wp, len(c.targets) - 1)]
        truncated = ~terminated & (self.k >= c.max_episode_steps)
        return self.observe(), r, terminated, truncated

    def info(self, i: int) -> Dict[str, Any]:
        return {"waypoint": int(self.wp[i]), "is_success": bool(self.wp[i] >= len(self.cfg.targets)),
                "status": _core.STATUS_NAMES[int(self.stepper._s.status[i])]}


_ARGS_DOC = """
    task : {"hover", "waypoints"}
        Hover: reach and hold ``target``. Waypoints: visit ``waypoints`` in order; a waypoint is
        reached within ``waypoint_radius`` of it, and the episode ends (terminated, success)
        at the last.
    params : QuadParams, optional
        The vehicle (default the "crazyflie" preset); its ``max_rotor_force`` must be set (it
        scales the actions) and its effects off (the stepper flies the ideal rigid body).
    dt : float
        Step (s), one RK4 step with the input held (default 0.01).
    max_episode_steps : int, optional
        Truncation after this many steps (default 500 for hover, 1500 for waypoints).
    actions : {"rotor", "wrench"}
        The meaning of the action a ∈ [−1, 1]⁴ (values outside are clipped): rotor forces
        F = (a + 1)/2 · max_rotor_force, or a wrench U = lo + (a + 1)/2 (hi − lo) with
        [lo, hi] the range of each of T, τx, τy, τz over rotor forces in [0, max_rotor_force]
        (from ``params.mixer()``), flown as F = M⁻¹ U. The stepper clips each rotor force to
        [0, max_rotor_force] as :func:`quadrs.closed_loop` does.
    normalize_obs : bool
        Divide the observed errors by the scales of ``OBS_SCALE`` and the envelope.
    start : (3,), optional
        Centre (x, y, z) of the initial positions (default (0, 0, −1): 1 m up, NED).
    target : (3,), optional
        Hover: the point to hold (default ``start``).
    waypoints : (K, 3), optional
        Waypoints: the points to visit (default a 1 m square at 1 m height).
    waypoint_radius : float
        Distance (m) at which a waypoint counts as reached (default 0.2).
    envelope : Envelope, optional
        Leaving it terminates the episode (default ``Envelope(max_position=10.0)``, tilt 1.4
        rad; the rule of :class:`quadrs.Envelope`, checked by the core after every step).
    spread : Spread, optional
        Half-widths of the uniform initial-state draws around (start, 0, …, 0).
    reward : Reward, optional
        Weights of the reward.
"""


class QuadrotorEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    __doc__ = """One quadcopter as a ``gymnasium.Env``: hover at a point or visit waypoints.

    Parameters
    ----------""" + _ARGS_DOC + """    vehicle : int
        The vehicle's index in the random streams (default 0): ``QuadrotorEnv(vehicle=i)`` reset
        with seed s flies the episodes of vehicle i of a :class:`QuadrotorVectorEnv` reset
        with seed s.
    render_mode : None
        No rendering.

    Notes
    -----
    **Observation** (float32, (12,)): the state error e = x − x_ref in the conventions' order
    (x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r; NED, ZYX Euler angles), with x_ref the current
    target's position and zeros elsewhere (level, yaw 0, at rest); divided by the scales with
    ``normalize_obs``.

    **Reward**: see :class:`Reward`, on the state after the step, relative to the target
    before any waypoint switch; ``a_hover`` is the action that holds the vehicle (rotor forces
    m g / 4, or the wrench [m g, 0, 0, 0]).

    **Termination**: the state leaves the envelope (or a step is singular or non-finite); in
    the waypoints task also the last waypoint reached (``info["is_success"]``). **Truncation**:
    ``max_episode_steps`` steps.

    **Seeding**: episode e of vehicle i after ``reset(seed=s)`` draws its initial state from
    the vehicle's own ChaCha8 stream (s, i), as Monte Carlo run i does, read from word
    2⁶⁵ + e · 2²⁰ (``_core.episode_uniforms``); ``reset(seed=s)`` starts episode 0 and every
    ``reset()`` after it the next episode. A first reset without a seed takes s from
    ``np_random`` (seeded at random).
    """

    metadata: Dict[str, Any] = {"render_modes": [], "render_fps": 100}

    def __init__(self, task: str = "hover", *, params: Optional[QuadParams] = None, dt: float = 0.01,
                 max_episode_steps: Optional[int] = None, actions: str = "rotor", normalize_obs: bool = False,
                 start: Any = None, target: Any = None, waypoints: Any = None, waypoint_radius: float = 0.2,
                 envelope: Optional[Envelope] = None, spread: Optional[Spread] = None,
                 reward: Optional[Reward] = None, vehicle: int = 0, render_mode: Optional[str] = None) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode: no render modes, got {render_mode!r}")
        self.render_mode = render_mode
        self.cfg = _config(task, params, dt, max_episode_steps, actions, normalize_obs, start, target, waypoints,
                           waypoint_radius, envelope, spread, reward)
        self.vehicle = count("vehicle", vehicle)
        self._fleet = _Fleet(self.cfg, np.array([self.vehicle]))
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.cfg.dt)}
        self.observation_space = spaces.Box(-_OBS_BOUND, _OBS_BOUND, (12,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._root: Optional[int] = None

    def reset(self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
              ) -> Tuple[np.ndarray, Dict[str, Any]]:
        """Start an episode: the next one, or episode 0 of ``seed``. Returns (obs, info)."""
        if seed is not None:
            seed = _seed("seed", seed)
        super().reset(seed=seed)
        f = self._fleet
        if seed is not None:
            self._root, f.episodes[0] = seed, 0
        elif self._root is None:
            self._root, f.episodes[0] = int(self.np_random.integers(2**63)), 0
        else:
            f.episodes[0] += 1
        f.seeds[0] = self._root
        idx = np.array([0])
        f.reset(idx)
        return f.observe(0), f.info(0)

    def step(self, action: Any) -> Tuple[np.ndarray, SupportsFloat, bool, bool, Dict[str, Any]]:
        """One step of ``dt`` with the action held: (obs, reward, terminated, truncated, info)."""
        a = as_float_array("action", action, (1,))
        if a.shape != (4,):
            raise ValueError(f"action: must have shape (4,), got {a.shape}")
        obs, r, term, trunc = self._fleet.step(a[None, :])
        return obs[0], float(r[0]), bool(term[0]), bool(trunc[0]), self._fleet.info(0)

    @property
    def state(self) -> np.ndarray:
        """The vehicle's state (12,), a copy."""
        return self._fleet.x[0].copy()

    def action_to_input(self, action: Any) -> np.ndarray:
        """The input of an action (4,) or (N, 4): rotor forces (N) or [T (N), τx, τy, τz (N·m)]."""
        return self._fleet.to_input(as_float_array("action", action, (1, 2)))

    def input_to_action(self, u: Any) -> np.ndarray:
        """The action of an input (the inverse of :meth:`action_to_input`, not clipped)."""
        return self._fleet.to_action(as_float_array("u", u, (1, 2)))


class QuadrotorVectorEnv(VectorEnv):
    __doc__ = """N quadcopters as a ``gymnasium.vector.VectorEnv``, stepped together by one
    :class:`quadrs.Stepper` call per step (no Python loop over the vehicles).

    Vehicle i flies exactly the episodes of ``QuadrotorEnv(vehicle=i)`` with the same seed and
    actions (same bits). Autoreset mode: next step (``metadata["autoreset_mode"]`` is
    ``AutoresetMode.NEXT_STEP``): the step after a vehicle's episode ends ignores its action,
    starts its next episode and returns that episode's first observation, reward 0, not
    terminated, not truncated.

    Parameters
    ----------
    num_envs : int
        Vehicles N (≥ 1).""" + _ARGS_DOC + """    threads : int, optional
        Worker threads of the stepper (fleets of 512 vehicles or more).

    Notes
    -----
    Observations, actions, rewards, terminations and seeding are those of :class:`QuadrotorEnv`,
    batched: observations (N, 12) float32, actions (N, 4), rewards (N,) float64. ``reset(seed=s)``
    seeds every vehicle with s (vehicle i draws from its own stream (s, i)); a list of N seeds
    gives vehicle i seed ``seed[i]``. Infos: ``waypoint`` (N,) and ``is_success`` (N,), with their
    ``_waypoint`` / ``_is_success`` masks.
    """

    metadata: Dict[str, Any] = {"render_modes": [], "render_fps": 100, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, task: str = "hover", *, params: Optional[QuadParams] = None,
                 dt: float = 0.01, max_episode_steps: Optional[int] = None, actions: str = "rotor",
                 normalize_obs: bool = False, start: Any = None, target: Any = None, waypoints: Any = None,
                 waypoint_radius: float = 0.2, envelope: Optional[Envelope] = None, spread: Optional[Spread] = None,
                 reward: Optional[Reward] = None, threads: Optional[int] = None,
                 render_mode: Optional[str] = None) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode: no render modes, got {render_mode!r}")
        self.render_mode = render_mode
        self.num_envs = count("num_envs", num_envs, 1)
        self.cfg = _config(task, params, dt, max_episode_steps, actions, normalize_obs, start, target, waypoints,
                           waypoint_radius, envelope, spread, reward)
        self._fleet = _Fleet(self.cfg, np.arange(self.num_envs), threads)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self.cfg.dt)}
        self.single_observation_space = spaces.Box(-_OBS_BOUND, _OBS_BOUND, (12,), np.float32)
        self.single_action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._all = np.arange(self.num_envs)
        self._seeded = False

    def reset(self, *, seed: Union[int, Sequence[int], None] = None, options: Optional[Dict[str, Any]] = None
              ) -> Tuple[np.ndarray, Dict[str, Any]]:
        """Start an episode of every vehicle: the next one, or episode 0 of ``seed`` (an int for
        all vehicles, or a list of N). Returns (obs (N, 12), infos)."""
        f = self._fleet
        if seed is None:
            super().reset()
            if self._seeded:
                f.episodes += 1
            else:
                f.seeds[:] = self.np_random.integers(2**63, size=self.num_envs, dtype=np.uint64)
                f.episodes[:] = 0
                self._seeded = True
        else:
            if isinstance(seed, (list, tuple, np.ndarray)):
                seeds: List[int] = [_seed(f"seed[{i}]", s) for i, s in enumerate(seed)]
                if len(seeds) != self.num_envs:
                    raise ValueError(f"seed: a list must have num_envs = {self.num_envs} seeds, got {len(seeds)}")
            else:
                seeds = [_seed("seed", seed)] * self.num_envs
            super().reset(seed=seeds[0])
            f.seeds[:] = np.array(seeds, dtype=np.uint64)
            f.episodes[:] = 0
            self._seeded = True
        f.reset(self._all)
        self._done[:] = False
        return f.observe(), self._infos()

    def step(self, actions: Any) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Dict[str, Any]]:
        """One step of every vehicle: (obs, rewards, terminations, truncations, infos); the
        vehicles whose episode ended at the previous step start their next one instead."""
        a = as_float_array("actions", actions, (2,))
        if a.shape != (self.num_envs, 4):
            raise ValueError(f"actions: must have shape ({self.num_envs}, 4), got {a.shape}")
        f = self._fleet
        obs, r, term, trunc = f.step(a)
        if self._done.any():
            idx = np.flatnonzero(self._done)
            f.episodes[idx] += 1
            f.reset(idx)
            obs[idx] = f.observe(idx)
            r[idx] = 0.0
            term[idx] = False
            trunc[idx] = False
        self._done = term | trunc
        return obs, r, term, trunc, self._infos()

    def _infos(self) -> Dict[str, Any]:
        f = self._fleet
        mask = np.ones(self.num_envs, dtype=bool)
        return {"waypoint": f.wp.copy(), "_waypoint": mask, "is_success": f.wp >= len(self.cfg.targets),
                "_is_success": mask.copy()}

    @property
    def states(self) -> np.ndarray:
        """The vehicles' states (N, 12), a copy."""
        return self._fleet.x.copy()

    def action_to_input(self, action: Any) -> np.ndarray:
        """The input of actions (4,) or (N, 4) (see :meth:`QuadrotorEnv.action_to_input`)."""
        return self._fleet.to_input(as_float_array("action", action, (1, 2)))

    def input_to_action(self, u: Any) -> np.ndarray:
        """The action of an input (the inverse of :meth:`action_to_input`, not clipped)."""
        return self._fleet.to_action(as_float_array("u", u, (1, 2)))


def _register() -> None:
    for env_id, task in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="quadrs.gym:QuadrotorEnv",
                               vector_entry_point="quadrs.gym:QuadrotorVectorEnv", kwargs={"task": task})


_register()
