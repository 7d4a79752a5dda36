"""The result of a Monte Carlo study (:class:`MonteCarloResult`): its summary, its plot and its
file format (``.npz``, no pickles)."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import secrets
import zipfile
import zlib
from typing import Any, Callable, Dict, Optional, Tuple

import numpy as np

from . import _validate
from ._validate import FileFormatError
from .nonlinear import STATES_NONLINEAR

__all__ = ["MonteCarloResult", "FileFormatError", "FORMAT"]

#: The file format number written by :meth:`MonteCarloResult.save`; :meth:`~MonteCarloResult.load`
#: reads this format and refuses newer ones.
FORMAT = 1


@dataclasses.dataclass
class MonteCarloResult:
    """The result of :meth:`MonteCarlo.run`.

    Attributes
    ----------
    config : dict — the study (so that :meth:`MonteCarlo.from_result` re-runs it).
    t : (T+1,) — times.
    mean, std, min, max : (T+1, 12) — over the runs still flying at each step (std: ddof = 0).
    count : (T+1,) — runs still flying (not diverged) at each step.
    final : (N, n) or None — final states (a stopped run: its frozen state); n = 12, or 16 with
        lagged motors (the produced rotor forces last).
    trajectories : (keep, T+1, n) — the first ``keep`` runs in full.
    samples : dict — per-run values used: mass (N,), inertia (N, 3), arm, yaw_coeff,
        max_rotor_force (inf: none), x0 (N, 12).
    status : (N,) str — "ok", "diverged", "singular", "nonfinite"; status_step (N,) — when.
    saturated_steps : (N,) — steps with a rotor clipped; max_tilt (N,) — largest ``|φ|``, ``|θ|``.
    metrics : dict — settled fraction, diverged counts, max tilt, saturation fraction, …
    estimation : dict or None — with an estimator: ``mean``, ``std``, ``min``, ``max`` (T+1, 12)
        of the estimation error x − x̂ over the runs still flying, ``nees`` (T+1,) their average
        NEES (x − x̂)ᵀ P⁻¹ (x − x̂), ``rms`` (N, 12) each run's RMS error over the steps it flew
        (with the per-run arrays), ``trajectories`` (keep, T+1, 12) the kept runs' estimates,
        and with the sensors dispersed ``noise_factor``, ``bias_factor`` (N, m) each run's
        factors of its outputs' noise std and bias.
    tracking : dict or None — when tracking a trajectory: ``positions`` (T+1, 3) the reference
        path, ``error_mean``, ``error_std``, ``error_min``, ``error_max`` (T+1, 3) the per-step
        envelope of p − p_ref over the runs still flying, and with the per-run arrays ``rms``,
        ``max`` (N,) each run's RMS and largest ``|p − p_ref|`` over the steps it flew (m) and
        ``time_within`` (N,) its time within the study's tolerance (s); their 50/95/99th
        percentiles are in the metrics (``tracking_rms_p95``, …).
    """

    config: Dict[str, Any]
    t: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    min: np.ndarray
    max: np.ndarray
    count: np.ndarray
    final: Optional[np.ndarray]
    trajectories: np.ndarray
    samples: Dict[str, np.ndarray]
    status: Optional[np.ndarray]
    status_step: Optional[np.ndarray]
    saturated_steps: Optional[np.ndarray]
    max_tilt: Optional[np.ndarray]
    metrics: Dict[str, Any]
    estimation: Optional[Dict[str, np.ndarray]] = None
    tracking: Optional[Dict[str, np.ndarray]] = None

    def summary(self) -> str:
        """A readable table of the study and its metrics (:meth:`summary_frame`: its state
        table as a pandas DataFrame)."""
        c, m = self.config, self.metrics
        d = c["dispersion"]
        lines = [
            f"quadrs Monte Carlo: {m['runs']:,} runs x {m['steps']:,} steps (dt = {c['dt']:g} s, "
            f"{m['steps'] * c['dt']:g} s), {c['plant']} plant, seed {c['seed']}",
            f"  dispersion ({d['kind']}): mass {d['mass']:g}, inertia {d['inertia']:g}, arm {d['arm']:g}, "
            f"yaw_coeff {d['yaw_coeff']:g}, max_rotor_force {d['max_rotor_force']:g}",
            "",
            f"  {'metric':<34}{'value':>14}",
            f"  {'settled (|e_pos| < 0.1 m, still)':<34}{m['settled_fraction'] * 100:>13.2f}%",
            f"  {'diverged (left the envelope)':<34}{m['diverged']:>14,}",
            f"  {'singular / non-finite':<34}{m['singular']:>7,} / {m['nonfinite']:<5,}",
            f"  {'max tilt over all runs [rad]':<34}{m['max_tilt']:>14.4f}",
            f"  {'runs with rotor saturation':<34}{m['saturated_runs']:>14,}",
            f"  {'saturated run-steps':<34}{m['saturation_fraction'] * 100:>13.3f}%",
            f"  {'final position RMS error [m]':<34}{m['final_position_rms']:>14.4g}",
            f"  {'worst final position error [m]':<34}{m['final_position_error_max']:>14.4g}",
            "",
            f"  {'state':<10}{'final mean':>13}{'final std':>13}{'min':>13}{'max':>13}",
        ]
        table = self._state_table()
        names = table["state"]
        for j, nm in enumerate(names):
            lines.append(f"  {nm:<10}{table['final_mean'][j]:>13.4g}{table['final_std'][j]:>13.4g}"
                         f"{table['final_min'][j]:>13.4g}{table['final_max'][j]:>13.4g}")
        est = self.estimation
        if est is not None:
            e = c.get("estimator") or {}
            lines += ["", f"  estimation ({e.get('form', '?')} Kalman filter, outputs "
                          f"{', '.join(names[r] for r in _rows(e))}): final NEES {est['nees'][-1]:.4g} "
                          f"(12 for a consistent filter)",
                      f"  {'error x-x̂':<10}{'final mean':>13}{'final std':>13}{'mean RMS':>13}"]
            for j, nm in enumerate(names):
                lines.append(f"  {nm:<10}{table['error_final_mean'][j]:>13.4g}{table['error_final_std'][j]:>13.4g}"
                             f"{table['error_mean_rms'][j]:>13.4g}")
        if self.tracking is not None:
            from .tracking import summary_lines

            lines += summary_lines(self.tracking, m, c["tolerance"], m["steps"] * c["dt"])
        return "\n".join(lines)

    def _state_table(self) -> Dict[str, Any]:
        """The per-state columns of :meth:`summary`: the final mean, std, min and max over the
        runs still flying, and with an estimator the final mean and std of x − x̂ and the mean
        of the runs' RMS errors (NaN without per-run arrays)."""
        table: Dict[str, Any] = dict(state=STATES_NONLINEAR, final_mean=self.mean[-1], final_std=self.std[-1],
                                     final_min=self.min[-1], final_max=self.max[-1])
        est = self.estimation
        if est is not None:
            rms = est.get("rms")
            table.update(error_final_mean=est["mean"][-1], error_final_std=est["std"][-1],
                         error_mean_rms=np.array([float(np.nanmean(rms[:, j])) if rms is not None else float("nan")
                                                  for j in range(len(STATES_NONLINEAR))]))
        return table

    def summary_frame(self) -> Any:
        """The state table of :meth:`summary` as a pandas ``DataFrame`` (needs
        ``pip install 'quadrs[xarray]'``).

        Returns
        -------
        pandas.DataFrame
            One row per state (index ``state``: x y z vx vy vz phi theta psi p q r), columns
            ``unit``, ``final_mean``, ``final_std``, ``final_min``, ``final_max`` (over the runs
            still flying at the last step) and, with an estimator, ``error_final_mean``,
            ``error_final_std`` and ``error_mean_rms`` of the estimation error x − x̂: the
            numbers :meth:`summary` prints, unrounded. ``frame.attrs["metrics"]`` holds
            :attr:`metrics`.

        Raises
        ------
        ImportError
            When pandas is not installed (the message names the extra).
        """
        from ._labels import UNITS, require

        pd = require("summary_frame", "pandas")
        table = self._state_table()
        names = table.pop("state")
        frame = pd.DataFrame({"unit": [UNITS[n] for n in names], **table}, index=pd.Index(list(names), name="state"))
        frame.attrs["metrics"] = dict(self.metrics)
        return frame

    def to_xarray(self) -> Any:
        """The study as a labelled ``xarray.Dataset`` (needs ``pip install 'quadrs[xarray]'``).

        Returns
        -------
        xarray.Dataset
            Dimensions ``time`` (T+1; coordinate t in s), ``state`` (x y z vx vy vz phi theta
            psi p q r, and F1…F4 with lagged motors; SI units in ``state_unit`` and the
            ``units`` attributes), ``run`` (N) and ``kept_run`` (the first ``keep`` runs), and
            ``axis`` (x, y, z) for 3-vector samples. Variables, as the result carries them:

            - statistics ``x_mean``, ``x_std``, ``x_min``, ``x_max`` (time, state) and ``count``
              (time,) (NaN for the rotor forces, which they do not cover);
            - ``x`` (kept_run, time, state): the kept runs;
            - per run: ``final`` (run, state), ``status``, ``status_step``, ``saturated_steps``,
              ``max_tilt`` (run,), and the samples flown ``sample_mass``, ``sample_inertia``
              (run, axis), …, ``sample_x0`` (run, state);
            - with an estimator: ``error_mean``, ``error_std``, ``error_min``, ``error_max``
              (time, state) of x − x̂, ``nees`` (time,), ``error_rms`` (run, state), ``xhat``
              (kept_run, time, state).

            Attributes: ``config`` (the study, JSON), ``dt`` (s), the metrics as
            ``metric_<name>`` and ``quadrs_version``. The values are this result's arrays, bit
            for bit; ``ds.to_netcdf(path)`` writes it (the scipy engine needs no extra package).

        Raises
        ------
        ImportError
            When xarray is not installed (the message names the extra).
        """
        from ._labels import monte_carlo

        return monte_carlo(self)

    # -- files ------------------------------------------------------------------------------

    def save(self, path: Any, overwrite: bool = False) -> str:
        """Write the result to ``path``, an ``.npz`` archive (no pickles) with every array, the
        configuration, the quadrs version and the file format number; return the path written.

        ``path`` must end in ``.npz`` (ValueError otherwise: nothing is renamed behind your
        back) and is written exactly. An existing file is refused (``FileExistsError``) unless
        ``overwrite=True``. The save is atomic: the archive is written to a temporary file in
        the same directory, flushed to disk (fsync), then renamed over ``path``, so an
        interrupted save leaves any earlier file at ``path`` whole (a process killed during the
        write may leave its hidden ``.NAME.*.tmp`` file beside it).
        """
        from . import __version__

        target = _check_save_path(path, overwrite)
        arrays: Dict[str, Any] = dict(t=self.t, mean=self.mean, std=self.std, min=self.min, max=self.max,
                                      count=self.count, trajectories=self.trajectories)
        for k in ("final", "status_step", "saturated_steps", "max_tilt"):
            v = getattr(self, k)
            if v is not None:
                arrays[k] = v
        if self.status is not None:
            arrays["status"] = self.status.astype("U9")
        for k, v in self.samples.items():
            arrays[f"samples__{k}"] = v
        for k, v in (self.estimation or {}).items():
            arrays[f"est__{k}"] = v
        for k, v in (self.tracking or {}).items():
            arrays[f"trk__{k}"] = v
        meta = dict(config=self.config, metrics=self.metrics, quadrs_version=__version__, format=FORMAT)
        arrays["meta"] = np.array(json.dumps(meta))
        _atomic_write(target, lambda f: np.savez_compressed(f, **arrays), overwrite)
        return target

    @classmethod
    def load(cls, path: Any) -> "MonteCarloResult":
        """Read a file written by :meth:`save`.

        Nothing in the file can run code (no pickles). Every problem with the file's content —
        not a zip archive, truncated, a flipped byte (CRC), a missing or unexpected array, a
        wrong dtype or shape for the stored configuration, a newer file format — raises
        :class:`quadrs.FileFormatError` (a ``ValueError``) naming the file and what is wrong.
        Array sizes are checked against the file's size before anything is read, so a small
        file cannot make ``load`` allocate much more than deflate can expand it (about 1000×).
        A missing file raises ``FileNotFoundError``.
        """
        name = _validate.path("path", path)
        return cls(**_read(name))

    def plot(self, path: Any) -> Any:
        """Mean ± std bands and min/max envelopes of position and attitude, with the kept runs,
        written to ``path`` (PNG, or another image type by its extension). Needs matplotlib."""
        _validate.image_path("path", path)
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("plot needs matplotlib: pip install 'quadrs[plot]'") from exc
        names = [("x", 0, "m"), ("y", 1, "m"), ("z (down)", 2, "m"), ("roll φ", 6, "rad"), ("pitch θ", 7, "rad"),
                 ("yaw ψ", 8, "rad")]
        est, trk = self.estimation, self.tracking
        rows = 2 + (est is not None) + (trk is not None)
        fig, axes = plt.subplots(rows, 3, figsize=(13, 3.25 * rows), sharex=True)
        if est is not None:
            for ax, (label, j, unit) in zip(axes[2, :2], [("estimation error x − x̂", 0, "m"),
                                                          ("estimation error θ − θ̂", 7, "rad")]):
                ax.fill_between(self.t, est["mean"][:, j] - 3 * est["std"][:, j],
                                est["mean"][:, j] + 3 * est["std"][:, j], color="tab:orange", alpha=0.3,
                                label="mean ± 3 std")
                ax.plot(self.t, est["mean"][:, j], color="tab:orange", lw=1.2, label="mean")
                ax.set_title(label)
                ax.set_ylabel(unit)
                ax.grid(alpha=0.3)
                ax.legend(loc="best", fontsize=8)
            ax = axes[2, 2]
            ax.plot(self.t, est["nees"], color="tab:green", lw=1.2, label="average NEES")
            ax.axhline(12, color="0.3", ls="--", lw=1, label="12 (consistent)")
            ax.set_title("NEES")
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        for ax, (label, j, unit) in zip(axes.ravel(), names):
            ax.fill_between(self.t, self.min[:, j], self.max[:, j], color="tab:blue", alpha=0.12, label="min/max")
            ax.fill_between(self.t, self.mean[:, j] - self.std[:, j], self.mean[:, j] + self.std[:, j],
                            color="tab:blue", alpha=0.3, label="mean ± std")
            for tr in self.trajectories:
                ax.plot(self.t, tr[:, j], color="0.35", lw=0.5, alpha=0.6)
            ax.plot(self.t, self.mean[:, j], color="tab:blue", lw=1.5, label="mean")
            ax.set_title(label)
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
        if trk is not None:
            from .tracking import plot_rows

            plot_rows(list(axes[0]) + list(axes[-1]), self.t, trk, self.config["tolerance"])
        for ax in axes[-1]:
            ax.set_xlabel("t [s]")
        axes[0, 0].legend(loc="best", fontsize=8)
        m = self.metrics
        fig.suptitle(f"quadrs Monte Carlo: {m['runs']:,} runs, {self.config['plant']} plant; "
                     f"settled {m['settled_fraction'] * 100:.1f}%, diverged {m['diverged']}")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return path


# -- writing --------------------------------------------------------------------------------------


def _check_save_path(path: Any, overwrite: Any) -> str:
    """The path to write, checked before any work: ``.npz``, an existing directory, and no
    existing file unless ``overwrite``."""
    target = _validate.path("path", path)
    if not isinstance(overwrite, (bool, np.bool_)):
        raise TypeError(f"overwrite: must be True or False, got {overwrite!r}")
    if not target.endswith(".npz"):
        raise ValueError(f"path: must end in .npz (the result is an .npz archive), got {target!r}")
    directory = os.path.dirname(os.path.abspath(target))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"path: the directory {directory} does not exist")
    if os.path.isdir(target):
        raise IsADirectoryError(f"path: {target} is a directory")
    if not overwrite and os.path.lexists(target):
        raise FileExistsError(f"path: {target} exists; pass overwrite=True to replace it")
    return target


def _atomic_write(target: str, write: Callable[[Any], None], overwrite: bool) -> None:
    """Write ``target`` through a temporary file of the same directory: write, fsync, rename."""
    directory = os.path.dirname(os.path.abspath(target))
    tmp = os.path.join(directory, f".{os.path.basename(target)}.{secrets.token_hex(6)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        if overwrite:
            os.replace(tmp, target)
        else:
            try:
                os.link(tmp, target)  # atomic, and refuses an existing target
            except FileExistsError:
                raise FileExistsError(f"path: {target} exists; pass overwrite=True to replace it") from None
            except OSError:  # a file system without hard links
                if os.path.lexists(target):
                    raise FileExistsError(f"path: {target} exists; pass overwrite=True to replace it") from None
                os.replace(tmp, target)
        _fsync_directory(directory)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def _fsync_directory(directory: str) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse it
        pass
    finally:
        os.close(fd)


# -- reading --------------------------------------------------------------------------------------

#: Largest expansion of deflate (RFC 1951): about 1032 output bytes per input byte.
_DEFLATE_RATIO = 1032
_PER_RUN = ("final", "status", "status_step", "saturated_steps", "max_tilt")
_CONFIG_KEYS = ("params", "plant", "K", "reference", "dt", "steps", "runs", "seed", "dispersion", "initial",
                "disturbance", "envelope", "control_every", "samples")
_METRIC_KEYS = ("runs", "steps", "settled_fraction", "diverged", "singular", "nonfinite", "stopped_fraction",
                "max_tilt", "saturated_runs", "saturation_fraction", "final_position_rms",
                "final_position_error_max", "active_at_end")


def _read(name: str) -> Dict[str, Any]:
    """The fields of a MonteCarloResult from file ``name``; FileFormatError for any bad content."""

    def bad(what: str) -> FileFormatError:
        return FileFormatError(f"path: {name}: {what}")

    size = os.path.getsize(name)  # FileNotFoundError / IsADirectoryError... as the OS says
    if os.path.isdir(name):
        raise IsADirectoryError(f"path: {name} is a directory")
    try:
        with zipfile.ZipFile(name) as z:
            infos = _members(z, size, bad)
            meta = _read_meta(z, infos, bad)
            return _read_arrays(z, infos, meta, bad)
    except FileFormatError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, NotImplementedError, ValueError,
            KeyError, UnicodeDecodeError) as exc:
        raise bad(f"not a readable quadrs Monte Carlo result (corrupt or truncated .npz: {exc})") from exc


def _members(z: zipfile.ZipFile, size: int, bad: Callable[[str], FileFormatError]) -> Dict[str, zipfile.ZipInfo]:
    infos: Dict[str, zipfile.ZipInfo] = {}
    total = 0
    for info in z.infolist():
        if not info.filename.endswith(".npy"):
            raise bad(f"unexpected member {info.filename!r} (not a quadrs Monte Carlo result)")
        key = info.filename[:-4]
        if key in infos:
            raise bad(f"member {info.filename!r} appears twice")
        total += info.compress_size
        limit = info.compress_size if info.compress_type == zipfile.ZIP_STORED else info.compress_size * _DEFLATE_RATIO
        if info.file_size > limit + 1024:
            raise bad(f"member {info.filename!r} declares {info.file_size} bytes, more than its "
                      f"{info.compress_size} compressed bytes can hold")
        infos[key] = info
    if total > size:
        raise bad(f"truncated: its members declare {total} compressed bytes, the file has {size}")
    if "meta" not in infos:
        raise bad("not a quadrs Monte Carlo result (no 'meta')")
    return infos


def _header(z: zipfile.ZipFile, info: zipfile.ZipInfo,
            bad: Callable[[str], FileFormatError]) -> Tuple[Tuple[int, ...], np.dtype]:
    """Shape and dtype of a member's .npy header, checked against the member's declared size."""
    key = info.filename[:-4]
    with z.open(info) as fp:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fp)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fp)
        else:
            raise bad(f"array {key!r}: unsupported .npy version {version}")
        offset = fp.tell()
    if dtype.hasobject:
        raise bad(f"array {key!r} holds Python objects (pickles are never loaded)")
    if fortran:
        raise bad(f"array {key!r} is in Fortran order (not written by quadrs)")
    nbytes = math.prod(shape) * dtype.itemsize
    if offset + nbytes != info.file_size:
        raise bad(f"array {key!r} declares shape {shape} ({nbytes} bytes) but its member holds "
                  f"{info.file_size - offset} bytes of data")
    return tuple(shape), dtype


def _load_array(z: zipfile.ZipFile, info: zipfile.ZipInfo) -> np.ndarray:
    with z.open(info) as fp:
        return np.lib.format.read_array(fp, allow_pickle=False)


def _read_meta(z: zipfile.ZipFile, infos: Dict[str, zipfile.ZipInfo],
               bad: Callable[[str], FileFormatError]) -> Dict[str, Any]:
    shape, dtype = _header(z, infos["meta"], bad)
    if shape != () or dtype.kind != "U":
        raise bad(f"'meta' must be a text scalar, got dtype {dtype} shape {shape}")
    try:
        meta = json.loads(str(_load_array(z, infos["meta"])))
    except json.JSONDecodeError as exc:
        raise bad(f"'meta' is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise bad("'meta' must be a JSON object")
    fmt = meta.get("format")
    if isinstance(fmt, bool) or not isinstance(fmt, int):
        raise bad(f"'meta.format' must be an integer file format number, got {fmt!r}")
    version = meta.get("quadrs_version")
    if not isinstance(version, str):
        raise bad(f"'meta.quadrs_version' must be a version string, got {version!r}")
    if fmt > FORMAT:
        raise bad(f"file format {fmt} was written by a newer quadrs ({version}); this quadrs reads format "
                  f"{FORMAT}: upgrade quadrs")
    if fmt < 1:
        raise bad(f"unknown file format {fmt}")
    cfg, metrics = meta.get("config"), meta.get("metrics")
    if not isinstance(cfg, dict) or not isinstance(metrics, dict):
        raise bad("'meta' must hold the 'config' and 'metrics' objects")
    missing = [k for k in _CONFIG_KEYS if k not in cfg]
    if missing:
        raise bad(f"'meta.config' lacks {missing}")
    missing = [k for k in _METRIC_KEYS if k not in metrics]
    if missing:
        raise bad(f"'meta.metrics' lacks {missing}")
    for k in ("runs", "steps"):
        v = cfg[k]
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= _validate.MAX_COUNT:
            raise bad(f"'meta.config.{k}' must be an integer >= 1, got {v!r}")
        if metrics[k] != v:
            raise bad(f"'meta.metrics.{k}' ({metrics[k]!r}) differs from 'meta.config.{k}' ({v})")
    dt = cfg["dt"]
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not (math.isfinite(dt) and dt > 0):
        raise bad(f"'meta.config.dt' must be a number > 0, got {dt!r}")
    for k in _METRIC_KEYS:
        v = metrics[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad(f"'meta.metrics.{k}' must be a number, got {v!r}")
    given = cfg["samples"]
    if not isinstance(given, list) or not all(isinstance(k, str) for k in given):
        raise bad(f"'meta.config.samples' must be a list of names, got {given!r}")
    _check_config(cfg, bad)
    return meta


def _rows(est_cfg: Dict[str, Any]) -> Tuple[int, ...]:
    from . import _core

    s = est_cfg.get("sensors") or {}
    return tuple(_core.sensor_rows(bool(s.get("gyro")), bool(s.get("velocity"))))


def _is_number(v: Any) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float))


def _check_config(cfg: Dict[str, Any], bad: Callable[[str], FileFormatError]) -> None:
    """The configuration's structure and types (what summary, plot and from_result read). Its
    values are not judged by today's rules, so a result of an older quadrs still loads."""
    def table(key: str, fields: Tuple[str, ...], kinds: Callable[[str, Any], bool]) -> None:
        v = cfg[key]
        if not isinstance(v, dict) or any(f not in v or not kinds(f, v[f]) for f in fields):
            raise bad(f"'meta.config.{key}' must be an object with {list(fields)}, got {v!r}")

    def rows(key: str, width: int, counts: Tuple[int, ...]) -> None:
        v = cfg[key]
        ok = isinstance(v, list) and len(v) in counts and all(
            isinstance(r, list) and len(r) == width and all(_is_number(x) for x in r) for r in v)
        if not ok:
            raise bad(f"'meta.config.{key}' must be {' or '.join(map(str, counts))} rows of {width} numbers")

    number = lambda f, v: _is_number(v)  # noqa: E731
    for key in ("params", "dispersion", "initial", "disturbance", "envelope"):
        if not isinstance(cfg[key], dict):
            raise bad(f"'meta.config.{key}' must be an object, got {cfg[key]!r}")
    if not isinstance(cfg["plant"], str):
        raise bad(f"'meta.config.plant' must be a name, got {cfg['plant']!r}")
    for key in ("seed", "control_every"):
        if isinstance(cfg[key], bool) or not isinstance(cfg[key], int):
            raise bad(f"'meta.config.{key}' must be an integer, got {cfg[key]!r}")
    rows("K", 12, (4,))
    rows("reference", 12, (1, cfg["steps"]))
    table("dispersion", ("mass", "inertia", "arm", "yaw_coeff", "max_rotor_force", "kind"),
          lambda f, v: isinstance(v, str) if f == "kind" else _is_number(v))
    table("initial", ("mean", "std"), lambda f, v: isinstance(v, list) and len(v) == 12 and all(map(_is_number, v)))
    table("disturbance", ("force_std", "torque_std"), number)
    table("envelope", ("max_tilt", "max_position"), number)


def _read_arrays(z: zipfile.ZipFile, infos: Dict[str, zipfile.ZipInfo], meta: Dict[str, Any],
                 bad: Callable[[str], FileFormatError]) -> Dict[str, Any]:
    from .control import STATUS
    from .mc_engine import EFFECT_SAMPLES, state_width
    from .montecarlo import _SAMPLE_KEYS

    cfg = meta["config"]
    N, T = cfg["runs"], cfg["steps"]
    try:
        n = state_width(cfg)
    except (ValueError, TypeError) as exc:
        raise bad(f"'meta.config.params' is not a vehicle ({exc})") from None
    unknown = sorted(set(cfg["samples"]) - set(_SAMPLE_KEYS))
    if unknown:
        raise bad(f"'meta.config.samples' names unknown samples {unknown}")
    floats, ints = "f", "iu"
    want: Dict[str, Tuple[Tuple[Optional[int], ...], str]] = dict(
        t=((T + 1,), floats), mean=((T + 1, 12), floats), std=((T + 1, 12), floats), min=((T + 1, 12), floats),
        max=((T + 1, 12), floats), count=((T + 1,), ints), trajectories=((None, T + 1, n), floats),
        final=((N, n), floats), status=((N,), "U"), status_step=((N,), ints), saturated_steps=((N,), ints),
        max_tilt=((N,), floats),
    )
    for k, w in _SAMPLE_KEYS.items():
        want[f"samples__{k}"] = ((N,) if w == 1 else (N, w), floats)
    for k in ("mean", "std", "min", "max"):
        want[f"est__{k}"] = ((T + 1, 12), floats)
    want["est__nees"] = ((T + 1,), floats)
    want["est__rms"] = ((N, 12), floats)
    want["est__trajectories"] = ((None, T + 1, 12), floats)
    want["est__noise_factor"] = want["est__bias_factor"] = ((N, None), floats)
    for k in ("positions", "error_mean", "error_std", "error_min", "error_max"):
        want[f"trk__{k}"] = ((T + 1, 3), floats)
    for k in ("rms", "max", "time_within"):
        want[f"trk__{k}"] = ((N,), floats)
    unexpected = sorted(set(infos) - set(want) - {"meta"})
    if unexpected:
        raise bad(f"unexpected arrays {unexpected}")
    per_run = [k for k in _PER_RUN if k in infos]
    if per_run and len(per_run) != len(_PER_RUN):
        raise bad(f"per-run arrays {sorted(set(_PER_RUN) - set(per_run))} are missing")
    samples = sorted(k[len("samples__"):] for k in infos if k.startswith("samples__"))
    # the vehicle's samples always; the effect and wind ones for a study with effects (mc_engine)
    required = set(_SAMPLE_KEYS) - set(EFFECT_SAMPLES)
    if per_run and not required <= set(samples):
        raise bad(f"samples {sorted(required - set(samples))} are missing")
    missing = [k for k in ("t", "mean", "std", "min", "max", "count", "trajectories") if k not in infos]
    if missing:
        raise bad(f"arrays {missing} are missing")
    out: Dict[str, Any] = {}
    for key, info in infos.items():
        if key == "meta":
            continue
        shape, dtype = _header(z, info, bad)
        wshape, kinds = want[key]
        if dtype.kind not in kinds or (kinds == floats and dtype.itemsize != 8):
            raise bad(f"array {key!r} has dtype {dtype}, expected " + {"f": "float64", "iu": "integers",
                                                                          "U": "text"}[kinds])
        if len(shape) != len(wshape) or any(w is not None and s != w for s, w in zip(shape, wshape)):
            shown = tuple("k" if w is None else w for w in wshape)
            raise bad(f"array {key!r} has shape {shape}, expected {shown} for runs = {N}, steps = {T}")
        if key == "trajectories" and shape[0] > N:
            raise bad(f"array 'trajectories' keeps {shape[0]} runs of {N}")
        out[key] = _load_array(z, info)
    if np.any(out["count"] < 0) or np.any(out["count"] > N):
        raise bad(f"array 'count' must be in [0, runs = {N}]")
    if "status" in out and not np.all(np.isin(out["status"], STATUS)):
        raise bad(f"array 'status' holds values other than {list(STATUS)}")
    get = out.get
    return dict(
        config=cfg, t=out["t"], mean=out["mean"], std=out["std"], min=out["min"], max=out["max"],
        count=out["count"], final=get("final"), trajectories=out["trajectories"],
        samples={k[len("samples__"):]: v for k, v in out.items() if k.startswith("samples__")},
        status=get("status"), status_step=get("status_step"), saturated_steps=get("saturated_steps"),
        max_tilt=get("max_tilt"), metrics=meta["metrics"],
        estimation={k[len("est__"):]: v for k, v in out.items() if k.startswith("est__")} or None,
        tracking={k[len("trk__"):]: v for k, v in out.items() if k.startswith("trk__")} or None,
    )
