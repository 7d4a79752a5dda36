"""The Monte Carlo engine's Python side: the Rust study built from a configuration, the fold of
its chunks into a result, the progress bar and the chunk sizing.

Shared by the local runner (:mod:`quadrs.montecarlo`) and the distributed one
(:mod:`quadrs.distributed`), which import it and not each other's internals. The study and its
chunks are Rust objects (``_core.Study``, ``_core.Chunk``); the statistics and metrics are folded
in Rust (``_core.Fold``), in run order, so that every runner gets the same bits.
"""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Protocol

import numpy as np

from . import _core
from .estimation import from_config
from .mc_result import MonteCarloResult
from .params import QuadParams
from .wind import Wind

#: Runs per statistics block; chunks of a study start on multiples of it.
STAT_BLOCK: int = _core.mc_block()

#: Names of the run statuses, indexed by their codes.
STATUS_NAMES = tuple(_core.STATUS_NAMES)


class StudyLike(Protocol):
    """What the fold needs of a study (a :class:`quadrs.MonteCarlo`)."""

    runs: int
    steps: int
    dt: float
    reference: np.ndarray
    samples: Dict[str, np.ndarray]

    def config(self) -> Dict[str, Any]: ...


def core_study(cfg: Mapping[str, Any], samples: Optional[Mapping[str, np.ndarray]] = None,
               first_run: int = 0) -> _core.Study:
    """The Rust study of a configuration (:meth:`quadrs.MonteCarlo.config`), validated once.

    ``samples`` hold the explicit per-run rows of runs ``first_run …`` (all N rows, or only a
    chunk's, as a cluster task carries them).
    """
    d, ini, dist, env = cfg["dispersion"], cfg["initial"], cfg["disturbance"], cfg["envelope"]
    params = cfg["params"] if isinstance(cfg["params"], QuadParams) else QuadParams.from_dict(cfg["params"])
    mean = np.asarray(ini["mean"], dtype=float)
    track: Dict[str, Any] = {}
    if cfg.get("trajectory"):
        tb = track_tables(cfg, params)
        mean = tb.states[0] + mean  # the start is an offset from the reference's
        track = dict(feedforward=tb.feedforward, track=tb.positions, tolerance=float(cfg["tolerance"]))
    return _core.Study(
        params=params,
        gain=np.ascontiguousarray(cfg["K"], dtype=np.float64),
        plant=cfg["plant"],
        reference=np.ascontiguousarray(cfg["reference"], dtype=np.float64),
        dt=cfg["dt"],
        steps=cfg["steps"],
        runs=cfg["runs"],
        seed=cfg["seed"],
        dispersion=[float(d.get(f, 0.0)) for f in _core.DISPERSION_FIELDS],
        kind=d["kind"],
        initial_mean=list(mean),
        initial_std=list(ini["std"]),
        force_std=dist["force_std"],
        torque_std=dist["torque_std"],
        max_tilt=env["max_tilt"],
        max_position=env["max_position"],
        control_every=cfg["control_every"],
        samples=dict(samples) if samples else None,
        samples_start=first_run,
        wind=Wind.from_dict(cfg["wind"]) if cfg.get("wind") else None,
        estimator=from_config(cfg["estimator"]).core(params) if cfg.get("estimator") else None,
        **track,
    )


def track_tables(cfg: Mapping[str, Any], params: QuadParams) -> Any:
    """The tracking tables of a tracked study's configuration."""
    from .tracking import tables
    from .trajectory import from_dict

    return tables(from_dict(cfg["trajectory"]), params, cfg["dt"], cfg["steps"])


def state_width(cfg: Mapping[str, Any]) -> int:
    """Columns of a study's final and kept states: 16 with lagged motors, else 12."""
    p = cfg["params"]
    return (p if isinstance(p, QuadParams) else QuadParams.from_dict(p)).n_states


#: The samples a result keeps only for a study with vehicle effects (and wind).
EFFECT_SAMPLES = ("motor_tau", "drag", "wind", "turbulence")


def params_samples(params: np.ndarray, x0: np.ndarray, cfg: Mapping[str, Any]) -> Dict[str, np.ndarray]:
    """The per-run samples of a parameter table (the engine's sample columns but x0): the
    vehicle's always, the effect and wind columns only for a study that has effects or wind."""
    out: Dict[str, np.ndarray] = {}
    p = cfg["params"]
    given = set(cfg.get("samples", ()))
    effects = (QuadParams.from_dict(p) if not isinstance(p, QuadParams) else p).has_effects \
        or bool(given & {"motor_tau", "drag"})
    wind = bool(cfg.get("wind"))
    at = 0
    for name, width in _core.SAMPLE_COLUMNS:
        if name == "x0":
            continue
        cols = params[:, at:at + width]
        at += width
        if name not in given and name in ("motor_tau", "drag") and not effects:
            continue
        if name not in given and name in ("wind", "turbulence") and not (effects and wind):
            continue
        out[name] = cols[:, 0] if width == 1 else cols
    out["x0"] = x0
    return out


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(enabled: bool, total: int) -> Any:
    """A tqdm bar over ``total`` runs, or one that shows nothing."""
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="run", unit_scale=True, desc="quadrs montecarlo")


def chunk_size(rate: float, threads: Optional[int]) -> int:
    """Runs per chunk for about half a second of work at ``rate`` runs/s: whole statistics blocks,
    and a multiple of 2 blocks per thread when that many fit (each thread then flies whole blocks,
    in equal shares)."""
    blocks = int(min(max(rate * 0.5 // STAT_BLOCK, 1), 1000))
    per = 2 * (threads or _core.get_num_threads())
    if blocks >= per:
        blocks -= blocks % per
    return blocks * STAT_BLOCK


class Accumulator:
    """Folds a study's chunks in run order: statistics and metrics in Rust (``_core.Fold``), the
    kept trajectories, and (``keep_final``) the per-run arrays."""

    def __init__(self, study: StudyLike, keep: int, keep_final: bool) -> None:
        self.study, self.keep, self.keep_final = study, min(keep, study.runs), keep_final
        N, T = study.runs, study.steps
        self.fold = _core.Fold(T)
        n = state_width(study.config())
        if keep_final:
            self.final = np.empty((N, n))
            self.x0 = np.empty((N, 12))
            self.params = np.empty((N, _core.PARAM_COLUMNS))
            self.status = np.empty(N, dtype=np.int32)
            self.status_step = np.empty(N, dtype=np.int64)
            self.sat_steps = np.empty(N, dtype=np.uint64)
            self.max_tilt = np.empty(N)
        self.kept = np.empty((self.keep, T + 1, n))
        self.estimating = bool(study.config().get("estimator"))
        self.tracking = bool(study.config().get("trajectory"))
        if self.tracking and keep_final:
            self.track = np.empty((N, len(_core.TRACK_COLUMNS)))
        if self.estimating:
            self.kept_est = np.empty((self.keep, T + 1, 12))
            if keep_final:
                self.est_rms = np.empty((N, 12))
        d = study.config()["dispersion"]
        self.sensor_dispersed = self.estimating and keep_final and (d.get("sensor_noise", 0) > 0
                                                                    or d.get("sensor_bias", 0) > 0)
        if self.sensor_dispersed:
            self.sensor_factors = np.empty((N, 2 * len(study.config()["estimator"]["sensors"]["noise"])))

    def add(self, part: _core.Chunk) -> None:
        """Add the next chunk (it must start where the previous one ended)."""
        start = self.fold.next
        self.fold.add(part)
        sl = slice(start, self.fold.next)
        if self.keep_final:
            self.final[sl] = part.final_states
            self.x0[sl] = part.x0
            self.params[sl] = part.params
            self.status[sl] = part.status
            self.status_step[sl] = part.status_step
            self.sat_steps[sl] = part.saturated_steps
            self.max_tilt[sl] = part.max_tilt
            if self.estimating:
                self.est_rms[sl] = part.est_rms
            if self.sensor_dispersed:
                self.sensor_factors[sl] = part.sensor_factors
            if self.tracking:
                self.track[sl] = part.track
        kept = part.kept
        if kept.shape[0]:
            self.kept[start:start + kept.shape[0]] = kept
            if self.estimating:
                self.kept_est[start:start + kept.shape[0]] = part.kept_estimates

    def result(self) -> MonteCarloResult:
        """The result once every run is folded."""
        study = self.study
        if self.fold.next != study.runs:
            raise ValueError(f"runs: only {self.fold.next} of {study.runs} runs were folded")
        s, m = self.fold.stats(), self.fold.metrics()
        cnt = s["count"].astype(np.int64)
        with np.errstate(invalid="ignore", divide="ignore"):
            var = s["m2"] / cnt[:, None]
        std = np.sqrt(np.where(cnt[:, None] > 0, var, np.nan))
        mean = np.where(cnt[:, None] > 0, s["mean"], np.nan)
        N, T = study.runs, study.steps
        ref = study.reference[-1]
        tb = None
        if self.tracking:  # the path's position at t_T (the setpoint series ends at t_{T-1})
            cfg = study.config()
            tb = track_tables(cfg, QuadParams.from_dict(cfg["params"]))
            ref = np.zeros(12)
            ref[:3] = tb.states[-1, :3]
        last = cnt[-1]
        rms = float(np.sqrt(np.sum((mean[-1, 0:3] - ref[0:3]) ** 2 + std[-1, 0:3] ** 2))) if last else float("nan")
        stopped = m["diverged"] + m["singular"] + m["nonfinite"]
        metrics = dict(
            runs=N,
            steps=T,
            settled_fraction=m["settled"] / N,
            diverged=m["diverged"],
            singular=m["singular"],
            nonfinite=m["nonfinite"],
            stopped_fraction=stopped / N,
            max_tilt=m["tilt_max"],
            saturated_runs=m["saturated_runs"],
            saturation_fraction=m["sat_steps"] / (N * T),
            final_position_rms=rms,
            final_position_error_max=m["final_error_max"],
            active_at_end=int(last),
        )
        # Without the per-run arrays the result still keeps the explicit samples the study was
        # given (read-only, shared with the study): from_result needs them to re-run it.
        samples = dict(study.samples)
        if self.keep_final:
            samples = params_samples(self.params, self.x0, study.config())
        estimation: Optional[Dict[str, Any]] = None
        if self.estimating:
            e = s["err"]
            ec = e["count"].astype(np.int64)[:, None]
            with np.errstate(invalid="ignore", divide="ignore"):
                evar = e["m2"] / ec
            nc = s["nees_count"].astype(np.int64)
            estimation = dict(
                mean=np.where(ec > 0, e["mean"], np.nan), std=np.sqrt(np.where(ec > 0, evar, np.nan)),
                min=np.where(ec > 0, e["min"], np.nan), max=np.where(ec > 0, e["max"], np.nan),
                nees=np.where(nc > 0, s["nees_mean"], np.nan), trajectories=self.kept_est,
            )
            if self.keep_final:
                estimation["rms"] = self.est_rms
            if self.sensor_dispersed:
                k = self.sensor_factors.shape[1] // 2  # the m outputs
                estimation.update(noise_factor=self.sensor_factors[:, :k], bias_factor=self.sensor_factors[:, k:])
            metrics["final_nees"] = float(estimation["nees"][-1])
            metrics["final_estimation_rms"] = float(np.sqrt(np.nansum(estimation["std"][-1] ** 2
                                                                      + estimation["mean"][-1] ** 2)))
        tracking = None
        if tb is not None:
            from .tracking import study_tracking

            tracking, tm = study_tracking(mean, std, np.where(cnt[:, None] > 0, s["min"], np.nan),
                                          np.where(cnt[:, None] > 0, s["max"], np.nan), tb.positions,
                                          self.track if self.keep_final else None)
            metrics.update(tm)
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
            status=np.array(STATUS_NAMES)[self.status] if self.keep_final else None,
            status_step=self.status_step if self.keep_final else None,
            saturated_steps=self.sat_steps if self.keep_final else None,
            max_tilt=self.max_tilt if self.keep_final else None,
            metrics=metrics,
            estimation=estimation,
            tracking=tracking,
        )
