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
from typing import Any, Dict, Iterator, List, Mapping, Optional, Tuple, Union

import numpy as np

from . import _core
from ._core import CancelToken
from ._validate import as_float_array, as_matrix, check_output_size, choice, count, flag, positive_float, real
from ._validate import threads as _threads
from .control import STATUS, Envelope, default_weights, dlqr, lqr
from .mc_result import MonteCarloResult
from .params import QuadParams
from .statespace import model_6dof

__all__ = ["Dispersion", "InitialState", "Disturbance", "LQR", "MonteCarlo", "MonteCarloResult", "STAT_BLOCK"]

#: Runs per statistics block; chunks of a study start on multiples of it.
STAT_BLOCK: int = _core.mc_block()

_SAMPLE_KEYS = {"mass": 1, "inertia": 3, "arm": 1, "yaw_coeff": 1, "max_rotor_force": 1, "x0": 12}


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
    ``inertia`` disperses Ix, Iy and Iz independently with the same width.
    """

    mass: float = 0.0
    inertia: float = 0.0
    arm: float = 0.0
    yaw_coeff: float = 0.0
    max_rotor_force: float = 0.0
    kind: str = "uniform"

    def __post_init__(self) -> None:
        choice("kind", self.kind, ("uniform", "normal"))
        limit = 1.0 if self.kind == "uniform" else 0.5
        for f in ("mass", "inertia", "arm", "yaw_coeff", "max_rotor_force"):
            v = _nonneg(f"dispersion.{f}", getattr(self, f))
            if v >= limit:
                raise ValueError(f"dispersion.{f}: must be < {limit} for kind={self.kind!r}, got {v}")
            object.__setattr__(self, f, v)

    def widths(self) -> List[float]:
        return [self.mass, self.inertia, self.arm, self.yaw_coeff, self.max_rotor_force]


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

    Q, R : default :func:`quadrs.control.default_weights` (Bryson's rule).
    discrete : design with :func:`dlqr` on the ZOH model at the control period (default), or
        with :func:`lqr` on the continuous model.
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
    r = as_float_array("reference", reference, (1, 2))
    if r.shape[-1] not in (4, 12):
        raise ValueError(f"reference: last axis must be 4 (x, y, z, yaw) or 12, got shape {r.shape}")
    if r.shape[-1] == 4:
        full = np.zeros(r.shape[:-1] + (12,))
        full[..., 0:3] = r[..., 0:3]
        full[..., 8] = r[..., 3]
        r = full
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
    reference : (4,), (12,), (T, 4) or (T, 12)
        Hover setpoint (x, y, z, yaw), full state, or a series.
    dt, steps : plant step (s) and number of steps T.
    runs : int
        Number of runs N (defaults to the length of ``samples`` when given).
    seed : int
        Seed of the per-run random streams (0 … 2⁶⁴−1).
    dispersion, initial, disturbance : Dispersion, InitialState, Disturbance
    samples : dict, optional
        Explicit per-run values replacing the draws: "mass" (N,), "inertia" (N, 3), "arm",
        "yaw_coeff", "max_rotor_force" (N,) (inf: no limit), "x0" (N, 12).
    envelope : Envelope
        A run leaving it is marked diverged, frozen, and left out of later statistics.
    control_every : int
        Control period in plant steps.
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
    ) -> None:
        if not isinstance(params, QuadParams):
            raise TypeError(f"params: must be a QuadParams, got {type(params).__name__}")
        self.params = params
        self.plant = choice("plant", plant, ("nonlinear", "linear"))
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
        for name, v, cls in (("dispersion", self.dispersion, Dispersion), ("initial", self.initial, InitialState),
                             ("disturbance", self.disturbance, Disturbance), ("envelope", self.envelope, Envelope)):
            if not isinstance(v, cls):
                raise TypeError(f"{name}: must be a quadrs.{cls.__name__}, got {type(v).__name__}")
        if self.dispersion.max_rotor_force > 0 and params.max_rotor_force is None:
            raise ValueError("dispersion.max_rotor_force: the nominal vehicle has no max_rotor_force to disperse")
        self.reference = _reference(reference, self.steps)
        self.samples = self._check_samples(samples, runs)
        if runs is None:
            if not self.samples:
                raise ValueError("runs: give the number of runs (or samples)")
            runs = len(next(iter(self.samples.values())))
        self.runs = count("runs", runs, 1)
        for k, v in self.samples.items():
            if v.shape[0] != self.runs:
                raise ValueError(f"samples: {k!r} has {v.shape[0]} rows for {self.runs} runs")
        if controller is None:
            controller = LQR()
        self.controller = controller
        if isinstance(controller, LQR):
            self.K = controller.gain(params, self.dt * self.control_every)
        else:
            self.K = as_matrix("controller", controller, (4, 12)).copy()  # a copy: we keep it

    @staticmethod
    def _check_samples(samples: Optional[Mapping[str, Any]], runs: Optional[int]) -> Dict[str, np.ndarray]:
        if samples is None:
            return {}
        if not isinstance(samples, Mapping):
            raise TypeError(f"samples: must be a dict of arrays, got {type(samples).__name__}")
        out = {}
        for k, v in samples.items():
            if k not in _SAMPLE_KEYS:
                raise ValueError(f"samples: unknown key {k!r}; expected some of {sorted(_SAMPLE_KEYS)}")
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
            bad = np.isnan(a) if k == "max_rotor_force" else ~np.isfinite(a)
            if np.any(bad):
                raise ValueError(f"samples[{k!r}]: must be finite (max_rotor_force may be inf)")
            if k != "x0" and np.any(a <= 0):
                raise ValueError(f"samples[{k!r}]: physical parameters must be > 0")
            out[k] = a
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
        )

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], samples: Optional[Mapping[str, Any]] = None) -> "MonteCarlo":
        """Rebuild a study from :meth:`config` (and its samples arrays, if it had any)."""
        ref = np.asarray(cfg["reference"], dtype=float)
        return cls(
            QuadParams.from_dict(cfg["params"]),
            plant=cfg["plant"],
            controller=np.asarray(cfg["K"], dtype=float),
            reference=ref[0] if ref.shape[0] == 1 else ref,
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
              cancel: Optional[CancelToken] = None) -> Dict[str, np.ndarray]:
        """Fly runs ``start … start + count_ − 1`` (``start`` a multiple of :data:`STAT_BLOCK`)
        and return the chunk's partial results (block statistics, per-run arrays, kept runs).

        A pure function of the study and (start, count_): this is the unit of work that the
        local and the distributed runners schedule. Ctrl-C, or ``cancel.cancel()`` from another
        thread, stops it with KeyboardInterrupt within a fraction of a second.
        """
        start = count("start", start, 0)
        count_ = count("count", count_, 0)
        sl = slice(start, start + count_)
        samples = {k: np.ascontiguousarray(v[sl].reshape(-1)) for k, v in self.samples.items()}
        return _core.mc_chunk(
            self.params, self.K, self.plant, self.reference, self.dt, self.steps, self.runs, self.seed,
            self.dispersion.widths(), self.dispersion.kind, list(self.initial.mean), list(self.initial.std),
            self.disturbance.force_std, self.disturbance.torque_std, self.envelope.max_tilt,
            self.envelope.max_position, keep, self.control_every, samples, start, count_, threads, cancel,
        )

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

            return run_distributed(self, client, chunk_runs=chunk_runs, keep=keep, keep_final=keep_final,
                                   progress=progress, threads=threads)
        acc = _Accumulator(self, keep, keep_final)
        bar = _progress(progress, self.runs)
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
                    size = _chunk_size(n / max(time.perf_counter() - t0, 1e-6), threads)
                start += n
        finally:
            bar.close()
        return acc.result()


def _chunk_size(rate: float, threads: Optional[int]) -> int:
    """Runs per chunk for about half a second of work at ``rate`` runs/s: whole statistics blocks,
    and a multiple of 2 blocks per thread when that many fit (each thread then flies whole blocks,
    in equal shares)."""
    blocks = int(min(max(rate * 0.5 // STAT_BLOCK, 1), 1000))
    per = 2 * (threads or _core.get_num_threads())
    if blocks >= per:
        blocks -= blocks % per
    return blocks * STAT_BLOCK


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(enabled: bool, total: int):
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="run", unit_scale=True, desc="quadrs montecarlo")


class _Accumulator:
    """Folds chunk results in chunk order."""

    def __init__(self, study: MonteCarlo, keep: int, keep_final: bool) -> None:
        self.study, self.keep, self.keep_final = study, min(keep, study.runs), keep_final
        N, T = study.runs, study.steps
        self.stats: Optional[dict] = None
        self.next_start = 0
        if keep_final:
            self.final = np.empty((N, 12))
            self.x0 = np.empty((N, 12))
            self.params = np.empty((N, 7))
            self.status = np.empty(N, dtype=np.int32)
            self.status_step = np.empty(N, dtype=np.int64)
            self.sat_steps = np.empty(N, dtype=np.uint64)
            self.max_tilt = np.empty(N)
        self.kept = np.empty((self.keep, T + 1, 12))
        self.counts = dict(diverged=0, singular=0, nonfinite=0, settled=0, saturated_runs=0, sat_steps=0)
        self.tilt_max = 0.0
        self.final_err_max = 0.0

    def add(self, part: Dict[str, Any]) -> None:
        start = int(part["start"])
        if start != self.next_start:
            raise ValueError(f"chunk: expected the chunk starting at run {self.next_start}, got {start}")
        n = part["final"].shape[0]
        self.stats = _core.mc_fold(self.stats, part)
        sl = slice(start, start + n)
        if self.keep_final:
            self.final[sl] = part["final"]
            self.x0[sl] = part["x0"]
            self.params[sl] = part["params"]
            self.status[sl] = part["status"]
            self.status_step[sl] = part["status_step"]
            self.sat_steps[sl] = part["sat_steps"]
            self.max_tilt[sl] = part["max_tilt"]
        k = part["kept"].shape[0]
        if k:
            self.kept[start:start + k] = part["kept"]
        st = part["status"]
        self.counts["diverged"] += int(np.count_nonzero(st == 1))
        self.counts["singular"] += int(np.count_nonzero(st == 2))
        self.counts["nonfinite"] += int(np.count_nonzero(st == 3))
        err = _final_error(part["final"], self.study.reference[-1])
        ok = st == 0
        self.counts["settled"] += int(np.count_nonzero(ok & _settled(part["final"], self.study.reference[-1])))
        self.counts["saturated_runs"] += int(np.count_nonzero(part["sat_steps"] > 0))
        self.counts["sat_steps"] += int(part["sat_steps"].sum())
        if n:
            self.tilt_max = max(self.tilt_max, float(part["max_tilt"].max()))
            if ok.any():
                self.final_err_max = max(self.final_err_max, float(err[ok].max()))
        self.next_start = start + n

    def result(self) -> "MonteCarloResult":
        s, study = self.stats, self.study
        if self.next_start != study.runs:
            raise ValueError(f"runs: only {self.next_start} of {study.runs} runs were folded")
        cnt = s["count"].astype(np.int64)
        with np.errstate(invalid="ignore", divide="ignore"):
            var = s["m2"] / cnt[:, None]
        std = np.sqrt(np.where(cnt[:, None] > 0, var, np.nan))
        mean = np.where(cnt[:, None] > 0, s["mean"], np.nan)
        N, T = study.runs, study.steps
        c = self.counts
        ref = study.reference[-1]
        last = cnt[-1]
        rms = float(np.sqrt(np.sum((mean[-1, 0:3] - ref[0:3]) ** 2 + std[-1, 0:3] ** 2))) if last else float("nan")
        metrics = dict(
            runs=N,
            steps=T,
            settled_fraction=c["settled"] / N,
            diverged=c["diverged"],
            singular=c["singular"],
            nonfinite=c["nonfinite"],
            stopped_fraction=(c["diverged"] + c["singular"] + c["nonfinite"]) / N,
            max_tilt=self.tilt_max,
            saturated_runs=c["saturated_runs"],
            saturation_fraction=c["sat_steps"] / (N * T),
            final_position_rms=rms,
            final_position_error_max=self.final_err_max,
            active_at_end=int(last),
        )
        # Without the per-run arrays the result still keeps the explicit samples the study was
        # given (read-only, shared with the study): from_result needs them to re-run it.
        samples = dict(study.samples)
        if self.keep_final:
            samples = dict(
                mass=self.params[:, 0], inertia=self.params[:, 1:4], arm=self.params[:, 4],
                yaw_coeff=self.params[:, 5], max_rotor_force=self.params[:, 6], x0=self.x0,
            )
        return MonteCarloResult(
            config=study.config(),
            t=np.arange(T + 1) * study.dt,
            mean=mean,
            std=std,
            min=np.where(cnt[:, None] > 0, s["min"], np.nan),
            max=np.where(cnt[:, None] > 0, s["max"], np.nan),
            count=cnt,
            final=self.final if self.keep_final else None,
            trajectories=self.kept,
            samples=samples,
            status=np.array(STATUS)[self.status] if self.keep_final else None,
            status_step=self.status_step if self.keep_final else None,
            saturated_steps=self.sat_steps if self.keep_final else None,
            max_tilt=self.max_tilt if self.keep_final else None,
            metrics=metrics,
        )


#: A run is "settled" when its final position is within this of the setpoint (m), its speed
#: below SETTLE_SPEED (m/s) and its tilt below SETTLE_TILT (rad).
SETTLE_POSITION, SETTLE_SPEED, SETTLE_TILT = 0.1, 0.1, 0.05


def _final_error(final: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.linalg.norm(final[:, 0:3] - ref[0:3], axis=1)


def _settled(final: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return (
        (_final_error(final, ref) < SETTLE_POSITION)
        & (np.linalg.norm(final[:, 3:6], axis=1) < SETTLE_SPEED)
        & (np.max(np.abs(final[:, 6:8]), axis=1) < SETTLE_TILT)
    )
