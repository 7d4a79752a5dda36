"""Monte Carlo studies: thousands to millions of closed-loop flights of dispersed vehicles.

Each run flies the closed loop of :mod:`quadrs.control` (U = −K (x − x_ref), nominal mixer,
rotor saturation, zero-order hold, one RK4 step of the run's own plant per step). Run i draws
its vehicle, start and disturbances from its own random stream (seed, i), so run i is the same
whatever the number of runs, threads or chunks; the statistics are folded in a fixed block
order, so they are bit-identical for any thread count and chunking.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np

from . import _core
from ._core import CancelToken
from ._validate import as_float_array, as_matrix, check_output_size, choice, count, flag, positive_float, real
from ._validate import threads as _threads
from .control import Envelope, default_weights, dlqr, lqr
from .mc_engine import STAT_BLOCK, Accumulator, chunk_size, core_study, progress_bar
from .mc_result import MonteCarloResult
from .params import QuadParams
from .statespace import model_6dof
from .wind import as_wind, felt

__all__ = ["Dispersion", "InitialState", "Disturbance", "LQR", "MonteCarlo", "MonteCarloResult", "STAT_BLOCK"]

#: The explicit per-run values a study accepts, with their widths (read from the engine).
_SAMPLE_KEYS: Dict[str, int] = dict(_core.SAMPLE_COLUMNS)
#: Dispersion kinds and the exclusive upper limit of their relative widths (read from the engine).
_KIND_LIMITS: Dict[str, float] = dict(_core.DISPERSION_LIMITS)
#: The dispersion widths, in the engine's order.
_DISPERSION_FIELDS: Tuple[str, ...] = tuple(_core.DISPERSION_FIELDS)


def _nonneg(name: str, v: Any) -> float:
    x = real(name, v)
    if x < 0:
        raise ValueError(f"{name}: must be >= 0, got {x}")
    return x


@dataclasses.dataclass(frozen=True)
class Dispersion:
    """Relative dispersion of the vehicle parameters around the nominal ones.

    ``kind="uniform"``: value = nominal · (1 + w · U(−1, 1)) with half-width w < 1;
    ``kind="normal"``: value = nominal · (1 + s · N(0, 1)) with s < 0.5, redrawn while ≤ 0.
    ``inertia`` disperses Ix, Iy and Iz independently with the same width; ``drag`` each drag
    coefficient (kx, ky, kz, drag_quadratic, angular drag) independently; ``motor_tau`` the motor
    time constant. With a study ``wind``: ``wind_speed`` scales the mean wind (relative),
    ``wind_direction`` turns it about the vertical (degrees: a half-width for uniform, a std for
    normal), ``turbulence`` scales its Dryden intensities σ (relative). With an estimator:
    ``sensor_noise`` scales each output's white-noise std and ``sensor_bias`` each output's bias
    (its fixed part and the std of its random part), a factor per output and run (the filter
    keeps its design: a dispersion it does not know of). A zero width draws nothing (so studies
    without them keep their runs).
    """

    mass: float = 0.0
    inertia: float = 0.0
    arm: float = 0.0
    yaw_coeff: float = 0.0
    max_rotor_force: float = 0.0
    kind: str = "uniform"
    motor_tau: float = 0.0
    drag: float = 0.0
    wind_speed: float = 0.0
    wind_direction: float = 0.0
    turbulence: float = 0.0
    sensor_noise: float = 0.0
    sensor_bias: float = 0.0

    def __post_init__(self) -> None:
        choice("kind", self.kind, tuple(_KIND_LIMITS))
        limit = _KIND_LIMITS[self.kind]
        for f in _DISPERSION_FIELDS:
            v = _nonneg(f"dispersion.{f}", getattr(self, f))
            if f == "wind_direction":
                if v > 180:
                    raise ValueError(f"dispersion.wind_direction: must be in [0, 180] degrees, got {v}")
            elif v >= limit:
                raise ValueError(f"dispersion.{f}: must be < {limit} for kind={self.kind!r}, got {v}")
            object.__setattr__(self, f, v)

    def widths(self) -> List[float]:
        return [getattr(self, f) for f in _DISPERSION_FIELDS]


@dataclasses.dataclass(frozen=True)
class InitialState:
    """Initial states: x0 = mean + std · N(0, 1) per component (12 each)."""

    mean: Any = None
    std: Any = None

    def __post_init__(self) -> None:
        for f in ("mean", "std"):
            v = np.zeros(12) if getattr(self, f) is None else as_float_array(f"initial.{f}", getattr(self, f), (0, 1))
            v = np.broadcast_to(v, (12,)) if v.ndim == 0 else v
            if v.shape != (12,):
                raise ValueError(f"initial.{f}: must have 12 entries, got shape {v.shape}")
            if f == "std" and np.any(v < 0):
                raise ValueError("initial.std: must be >= 0")
            object.__setattr__(self, f, tuple(float(a) for a in v))


@dataclasses.dataclass(frozen=True)
class Disturbance:
    """White-noise disturbances, drawn per run per step and held over the step: a world-frame
    force with ``force_std`` newtons per axis and a body torque with ``torque_std`` N·m per axis."""

    force_std: float = 0.0
    torque_std: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "force_std", _nonneg("disturbance.force_std", self.force_std))
        object.__setattr__(self, "torque_std", _nonneg("disturbance.torque_std", self.torque_std))


@dataclasses.dataclass(frozen=True)
class LQR:
    """An LQR controller designed on the nominal vehicle's 6DOF model.

    Parameters
    ----------
    Q, R : array_like, optional
        The weights; default :func:`quadrs.default_weights` (Bryson's rule).
    discrete : bool
        Design with :func:`dlqr` on the ZOH model at the control period (default), or with
        :func:`lqr` on the continuous model.
    """

    Q: Any = None
    R: Any = None
    discrete: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "discrete", flag("discrete", self.discrete))
        for name in ("Q", "R"):  # keep read-only copies: editing the caller's array changes nothing here
            v = getattr(self, name)
            if v is not None:
                v = as_matrix(name, v).copy()
                v.setflags(write=False)
                object.__setattr__(self, name, v)

    def gain(self, p: QuadParams, period: float) -> np.ndarray:
        Qd, Rd = default_weights(p)
        Q = Qd if self.Q is None else as_matrix("Q", self.Q, (12, 12))
        R = Rd if self.R is None else as_matrix("R", self.R, (4, 4))
        s6 = model_6dof(p)
        try:
            if self.discrete:
                return dlqr(s6.discretize(period), Q, R)[0]
            return lqr(s6, Q, R)[0]
        except ValueError as exc:  # the design's own matrices are not the caller's arguments
            if str(exc).startswith("dt: "):  # a control period too long to discretize
                raise
            raise ValueError(f"controller: the LQR design on the nominal vehicle at the control period "
                             f"{period:g} s failed ({exc})") from None


def _reference(reference: Any, steps: int) -> np.ndarray:
    r = _core.expand_reference(as_float_array("reference", reference, (1, 2)))
    if r.ndim == 2 and r.shape[0] != steps:
        raise ValueError(f"reference: a series must have T = {steps} rows, got {r.shape[0]}")
    return np.array(r.reshape(1, 12) if r.ndim == 1 else r, order="C", copy=True)  # a copy: we keep it


class MonteCarlo:
    """A Monte Carlo study of the closed loop.

    Parameters
    ----------
    params : QuadParams
        Nominal vehicle (the controller is designed on it).
    plant : {"nonlinear", "linear"}
        The plant each run flies (its own dispersed parameters either way).
    controller : LQR or array_like (4, 12)
        An :class:`LQR` design, or a gain K.
    reference : (4,), (12,), (T, 4), (T, 12), or a trajectory
        Hover setpoint (x, y, z, yaw), full state, a series, or a trajectory of
        :mod:`quadrs.trajectory` to track (flatness feed-forward at the RK4 stage times plus the
        feedback on the error to the reference state, :mod:`quadrs.tracking`). When tracking,
        ``initial.mean`` is an offset from the reference's start state, and the result carries
        ``tracking`` (per-run RMS and maximum position error and time within ``tolerance``,
        their percentiles in the metrics, the per-step error envelope).
    dt, steps : plant step (s) and number of steps T.
    runs : int
        Number of runs N (defaults to the length of ``samples`` when given).
    seed : int
        Seed of the per-run random streams (0 … 2⁶⁴−1).
    dispersion, initial, disturbance : Dispersion, InitialState, Disturbance
    samples : dict, optional
        Explicit per-run values replacing the draws: "mass" (N,), "inertia" (N, 3), "arm",
        "yaw_coeff", "max_rotor_force" (N,) (inf: no limit), "motor_tau" (N,), "drag" (N, 3)
        (kx, ky, kz), "wind" (N, 3) (the mean wind), "turbulence" (N,) (factor of σ), "x0" (N, 12).
    envelope : Envelope
        A run leaving it is marked diverged, frozen, and left out of later statistics.
    control_every : int
        Control period in plant steps.
    wind : Wind, optional
        The wind every run flies in (felt through drag only: ``params`` needs drag). Each run's
        turbulence draws from a generator seeded by the run's own stream (README, "Vehicle
        effects").

    estimator : KalmanFilter, optional
        Output feedback: every run's controller acts on the estimate of this steady-state
        Kalman filter (``quadrs.kalman``), fed by its sensors; run i's sensor draws its bias and
        noise from the run's own stream (seed, i) at word 2⁶⁴. The result then carries
        ``estimation`` (per-step mean, std, min and max of x − x̂, the average NEES, per-run
        RMS errors, the kept runs' estimates). Local runs only (not on a Dask cluster).
    sensors : Sensors, optional
        Other sensors of the filter's outputs to fly (bias, delay or noise it was not designed for).
    tolerance : float, optional
        When tracking: a step is within tolerance when ``|p − p_ref|`` ≤ this (m, default 0.1);
        refused without a trajectory. With a trajectory, the results' ``samples["x0"]`` are the
        absolute starts (the reference's start plus the offset drawn), lagged rotors start at
        hover, and the final-state metrics (settled, final position errors) are against the
        reference at the last step (a path that does not end at rest settles no run).

    Notes
    -----
    Vehicle effects on in ``params`` (motor lag, drag, angular damping) are flown by every
    run, with the coefficients dispersed by ``Dispersion.motor_tau``/``drag`` (or given as
    samples; the results record kx, ky, kz and τ, not the dispersed drag_quadratic and angular
    drag); the statistics cover the 12 rigid-body states, the final states and kept trajectories
    have 16 columns with lagged motors (the produced rotor forces last). The
    default ``LQR()`` controller is designed on the paper's rigid-body model (it ignores the
    effects); ``controller`` may be a (4, 16) gain with lagged motors (it then feeds back the
    produced rotor forces).
    """

    def __init__(
        self,
        params: QuadParams,
        plant: str = "nonlinear",
        controller: Any = None,
        reference: Any = (0.0, 0.0, 0.0, 0.0),
        dt: float = 2e-3,
        steps: int = 1000,
        runs: Optional[int] = None,
        seed: int = 0,
        dispersion: Optional[Dispersion] = None,
        initial: Optional[InitialState] = None,
        disturbance: Optional[Disturbance] = None,
        samples: Optional[Mapping[str, Any]] = None,
        envelope: Optional[Envelope] = None,
        control_every: int = 1,
        wind: Any = None,
        sensors: Any = None,
        estimator: Any = None,
        tolerance: Optional[float] = None,
    ) -> None:
        if not isinstance(params, QuadParams):
            raise TypeError(f"params: must be a QuadParams, got {type(params).__name__}")
        self.params = params
        self.plant = choice("plant", plant, tuple(_core.PLANTS))
        self.dt = positive_float("dt", dt)
        self.steps = count("steps", steps, 1)
        self.control_every = count("control_every", control_every, 1)
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) < 2**64:
            raise ValueError(f"seed: must be an integer in [0, 2**64), got {seed!r}")
        self.seed = int(seed)
        self.dispersion = Dispersion() if dispersion is None else dispersion
        self.initial = InitialState() if initial is None else initial
        self.disturbance = Disturbance() if disturbance is None else disturbance
        self.envelope = Envelope() if envelope is None else envelope
        self.wind = as_wind(wind)
        if not (samples and ("drag" in samples)):
            felt(self.wind, params)
        from .estimation import resolve

        self.estimator = resolve(estimator, sensors, self.plant)
        for name, v, cls in (("dispersion", self.dispersion, Dispersion), ("initial", self.initial, InitialState),
                             ("disturbance", self.disturbance, Disturbance), ("envelope", self.envelope, Envelope)):
            if not isinstance(v, cls):
                raise TypeError(f"{name}: must be a quadrs.{cls.__name__}, got {type(v).__name__}")
        if self.dispersion.max_rotor_force > 0 and params.max_rotor_force is None:
            raise ValueError("dispersion.max_rotor_force: the nominal vehicle has no max_rotor_force to disperse")
        from .tracking import is_trajectory, tables

        self.trajectory = reference if is_trajectory(reference) else None
        if tolerance is not None and self.trajectory is None:
            raise ValueError("tolerance: applies to a study tracking a trajectory (reference=) only")
        self.tolerance = positive_float("tolerance", 0.1 if tolerance is None else tolerance)
        if self.trajectory is not None:
            if np.shape(controller) == (4, 16):
                raise ValueError("controller: a (4, 16) gain feeds back the rotor forces around hover; tracking a "
                                 "trajectory takes a (4, 12) gain")
            reference = tables(self.trajectory, params, self.dt, self.steps).setpoint
        self.reference = _reference(reference, self.steps)
        self.samples = self._check_samples(samples, runs)
        if runs is None:
            if not self.samples:
                raise ValueError("runs: give the number of runs (or samples)")
            runs = len(next(iter(self.samples.values())))
        self.runs = count("runs", runs, 1)
        for k, column in self.samples.items():
            if column.shape[0] != self.runs:
                raise ValueError(f"samples[{k!r}]: {column.shape[0]} rows for {self.runs} runs")
        if controller is None:
            controller = LQR()
        self.controller = controller
        if isinstance(controller, LQR):
            self.K = controller.gain(params, self.dt * self.control_every)
        else:
            cols = 16 if params.motor_tau > 0 and np.shape(controller) == (4, 16) else 12
            self.K = as_matrix("controller", controller, (4, cols)).copy()  # a copy: we keep it
        cfg = self.config()
        cfg["params"] = params
        self._study = core_study(cfg, self.samples)  # validated once, in Rust

    @staticmethod
    def _check_samples(samples: Optional[Mapping[str, Any]], runs: Optional[int]) -> Dict[str, np.ndarray]:
        if samples is None:
            return {}
        if not isinstance(samples, Mapping):
            raise TypeError(f"samples: must be a dict of arrays, got {type(samples).__name__}")
        out = {}
        for k, v in samples.items():
            if k not in _SAMPLE_KEYS:
                raise ValueError(f"samples[{k!r}]: unknown key; expected some of {sorted(_SAMPLE_KEYS)}")
            w = _SAMPLE_KEYS[k]
            a = np.asarray(v)
            if a.dtype.kind not in "biuf":
                raise TypeError(f"samples[{k!r}]: must be real numbers, got dtype {a.dtype}")
            a = np.array(a, dtype=np.float64, order="C", copy=True)  # a copy: editing the caller's array later
            a.setflags(write=False)  # changes nothing; read-only, as results share it
            if (w == 1 and a.ndim != 1) or (w > 1 and (a.ndim != 2 or a.shape[1] != w)):
                want = "(N,)" if w == 1 else f"(N, {w})"
                raise ValueError(f"samples[{k!r}]: must have shape {want}, got {a.shape}")
            if a.shape[0] == 0:
                raise ValueError(f"samples[{k!r}]: the batch is empty (0 runs)")
            out[k] = a  # the values (finite, > 0) are checked once, by the Rust study
        lengths = {a.shape[0] for a in out.values()}
        if len(lengths) > 1:
            raise ValueError(f"samples: arrays have different numbers of runs {sorted(lengths)}")
        if runs is not None and lengths and lengths != {runs}:
            raise ValueError(f"samples: {lengths.pop()} rows for runs={runs}")
        return out

    # -- configuration ----------------------------------------------------------------------

    def config(self) -> Dict[str, Any]:
        """The whole study as plain data (JSON-able), K included."""
        return dict(
            params=self.params.to_dict(),
            plant=self.plant,
            K=self.K.tolist(),
            reference=self.reference.tolist(),
            dt=self.dt,
            steps=self.steps,
            runs=self.runs,
            seed=self.seed,
            dispersion=dataclasses.asdict(self.dispersion),
            initial=dict(mean=list(self.initial.mean), std=list(self.initial.std)),
            disturbance=dataclasses.asdict(self.disturbance),
            envelope=dataclasses.asdict(self.envelope),
            control_every=self.control_every,
            samples=sorted(self.samples),
            wind=None if self.wind is None else self.wind.to_dict(),
            estimator=None if self.estimator is None else self.estimator.to_dict(),
            trajectory=None if self.trajectory is None else self.trajectory.to_dict(),
            tolerance=self.tolerance,
        )

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], samples: Optional[Mapping[str, Any]] = None) -> "MonteCarlo":
        """Rebuild a study from :meth:`config` (and its samples arrays, if it had any)."""
        ref: Any = np.asarray(cfg["reference"], dtype=float)
        if cfg.get("trajectory"):
            from .trajectory import from_dict

            ref = from_dict(cfg["trajectory"])
        return cls(
            QuadParams.from_dict(cfg["params"]),
            plant=cfg["plant"],
            controller=np.asarray(cfg["K"], dtype=float),
            reference=ref[0] if isinstance(ref, np.ndarray) and ref.shape[0] == 1 else ref,
            dt=cfg["dt"],
            steps=cfg["steps"],
            runs=cfg["runs"],
            seed=cfg["seed"],
            dispersion=Dispersion(**cfg["dispersion"]),
            initial=InitialState(**cfg["initial"]),
            disturbance=Disturbance(**cfg["disturbance"]),
            samples=samples or None,
            envelope=Envelope(**cfg["envelope"]),
            control_every=cfg["control_every"],
            wind=cfg.get("wind"),
            estimator=cfg.get("estimator"),
            tolerance=cfg.get("tolerance") if cfg.get("trajectory") else None,
        )

    @classmethod
    def from_result(cls, res: "MonteCarloResult") -> "MonteCarlo":
        """The study that produced ``res`` (same seed, same samples): re-running it gives the same result.

        A study given explicit ``samples=`` needs them: every result of this version keeps them
        (also with ``keep_final=False``); a result without them (written by an older quadrs with
        ``keep_final=False``) cannot be re-run, and ValueError says so.
        """
        if not isinstance(res, MonteCarloResult):
            raise TypeError(f"res: must be a quadrs.MonteCarloResult, got {type(res).__name__}")
        names = list(res.config.get("samples", []))
        lost = [k for k in names if k not in res.samples]
        if lost:
            raise ValueError(f"res: the study was given explicit samples {lost} and the result does not hold them "
                             "(run with keep_final=False by an older quadrs), so it cannot be re-run")
        given = {k: res.samples[k] for k in names}
        return cls.from_config(res.config, given)

    # -- running ------------------------------------------------------------------------------

    def chunk(self, start: int, count_: int, threads: Optional[int] = None, keep: int = 0,
              cancel: Optional[CancelToken] = None) -> _core.Chunk:
        """Fly runs ``start … start + count_ − 1`` (``start`` a multiple of :data:`STAT_BLOCK`)
        and return the chunk (a Rust object: block statistics, metrics, per-run arrays, kept runs),
        to be added to a ``_core.Fold`` in run order.

        A pure function of the study and (start, count_): this is the unit of work that the
        local and the distributed runners schedule. Ctrl-C, or ``cancel.cancel()`` from another
        thread, stops it with KeyboardInterrupt within a fraction of a second.
        """
        start = count("start", start, 0)
        count_ = count("count", count_, 0)
        if cancel is not None and not isinstance(cancel, CancelToken):
            raise TypeError(f"cancel: must be a quadrs.CancelToken, got {type(cancel).__name__}")
        return self._study.chunk(start, count_, _threads(threads), count("keep", keep, 0), cancel)

    def chunks(self, chunk_runs: int) -> List[Tuple[int, int]]:
        """The (start, count) of every chunk for a chunk size (rounded up to a multiple of STAT_BLOCK)."""
        size = max(STAT_BLOCK, int(math.ceil(count("chunk_runs", chunk_runs, 1) / STAT_BLOCK)) * STAT_BLOCK)
        return [(s, min(size, self.runs - s)) for s in range(0, self.runs, size)]

    def run(
        self,
        progress: bool = False,
        threads: Optional[int] = None,
        keep: int = 16,
        chunk_runs: Optional[int] = None,
        keep_final: bool = True,
        client: Any = None,
        cancel: Optional[CancelToken] = None,
    ) -> "MonteCarloResult":
        """Fly every run and return the result.

        progress : show a tqdm progress bar.
        threads : worker threads (default: all cores); the result does not depend on it.
        keep : how many of the first runs to keep in full (trajectories).
        chunk_runs : runs per chunk (default: about half a second of work); rounded up to
            a multiple of :data:`STAT_BLOCK`; the result does not depend on it.
        keep_final : keep the per-run arrays (final states, samples, status); False keeps only
            the statistics and metrics (memory O(steps) instead of O(runs)).
        client : a ``dask.distributed.Client``: run the chunks on its cluster (see
            :mod:`quadrs.distributed`); the result is bit-identical to a local run.
        cancel : a :class:`quadrs.CancelToken`; ``cancel.cancel()`` from any thread stops this
            run (and only this one) with KeyboardInterrupt.

        Ctrl-C stops the run within a fraction of a second with KeyboardInterrupt.
        """
        if cancel is not None and not isinstance(cancel, CancelToken):
            raise TypeError(f"cancel: must be a quadrs.CancelToken, got {type(cancel).__name__}")
        keep = count("keep", keep, 0)
        threads = _threads(threads)
        progress, keep_final = flag("progress", progress), flag("keep_final", keep_final)
        check_output_size("keep", min(keep, self.runs), self.steps + 1, 12)
        if keep_final:  # final, x0 (12 each), params (7) and four more per run
            check_output_size("runs", self.runs, 35)
        if client is not None:
            from .distributed import run_distributed

            if self.estimator is not None:
                raise ValueError("client: a study with an estimator runs locally (its estimation statistics "
                                 "do not travel between Dask workers yet)")
            if cancel is not None:
                raise ValueError("cancel: a run on a Dask cluster is stopped by cancelling its futures "
                                 "(Ctrl-C releases them); a CancelToken works for local runs only")
            return run_distributed(self, client, chunk_runs=chunk_runs, keep=keep, keep_final=keep_final,
                                   progress=progress, threads=threads)
        acc = Accumulator(self, keep, keep_final)
        bar = progress_bar(progress, self.runs)
        try:
            token = CancelToken() if cancel is None else cancel
            start = 0
            size = None if chunk_runs is None else self.chunks(chunk_runs)[0][1]
            while start < self.runs:
                n = min(size or STAT_BLOCK, self.runs - start)
                t0 = time.perf_counter()
                part = self.chunk(start, n, threads, keep, token)
                acc.add(part)
                bar.update(n)
                if chunk_runs is None:
                    size = chunk_size(n / max(time.perf_counter() - t0, 1e-6), threads)
                start += n
        finally:
            bar.close()
        return acc.result()
