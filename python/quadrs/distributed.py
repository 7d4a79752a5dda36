"""Monte Carlo studies on a Dask cluster, bit-identical to a local run.

A study is cut into chunks of runs by run index (each a multiple of
:data:`quadrs.montecarlo.STAT_BLOCK` long). Each chunk is one Dask task, a pure function of the
study's configuration and the chunk's (start, count): it rebuilds the study on the worker
(:meth:`MonteCarlo.from_config`), flies the chunk with the Rust engine (GIL released) and returns
its block statistics and per-run arrays as plain NumPy data. The client folds the chunks **in chunk
order**, block by block, exactly as :meth:`MonteCarlo.run` does on one machine, so the result is
the same to the bit: final states, mean/std/min/max at every step, metrics, kept trajectories and
samples, whatever the number of workers, the chunk size or the order in which chunks finish.

Because the tasks are pure (their keys are hashes of their inputs, ``pure=True``), a chunk whose
worker dies is simply recomputed by Dask, and the answer does not change.

Usage::

    from dask.distributed import Client
    client = Client("tcp://scheduler:8786")
    res = mc.run(client=client, chunk_runs=50_000)        # or run_distributed(mc, client, ...)

    with make_client(workers=2) as (client, cluster):     # a LocalCluster on loopback
        res = mc.run(client=client)

Dask is an optional dependency: ``pip install 'quadrs[dask]'``.

Ctrl-C (or an error in a task) stops the client at once; the study's futures are released, so the
scheduler drops the chunks not yet started (chunks already running on workers finish there and are
discarded). Running the same study again re-uses the same task keys.

Client memory
-------------
Completed chunks stay on the workers until it is their turn to be folded: the client fetches one
chunk at a time, in order, folds it and releases its future, so at most one chunk's data is on the
client at any moment. What the client keeps is the folded statistics, O(steps), plus:

* ``keep_final=True`` (default): the per-run arrays (final states, samples, status), O(runs).
* ``keep_final=False``: nothing per run. The tasks reduce their per-run arrays to the metric
  partial sums on the worker and send only the block statistics back.
* ``store=DIR``: the per-run arrays are written chunk by chunk into memory-mapped ``.npy`` files in
  the directory ``DIR`` (``final.npy`` (N, 12), ``x0.npy`` (N, 12), ``params.npy`` (N, 7: mass,
  Ix, Iy, Iz, arm, yaw_coeff, max_rotor_force), ``status.npy`` (N,) str, ``status_step.npy``,
  ``saturated_steps.npy``, ``max_tilt.npy``, and ``meta.json`` with the configuration and the
  metrics). The result's per-run arrays are read-only memory maps of those files, so they live on
  disk, not in RAM; ``np.load(DIR / "final.npy", mmap_mode="r")`` reads them back later.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Dict, List, NamedTuple, Optional, Tuple, Union

import numpy as np

from . import _core
from .mc_engine import (
    STAT_BLOCK,
    STATUS_NAMES,
    Accumulator,
    core_study,
    params_samples,
    progress_bar,
    state_width,
)
from .mc_result import MonteCarloResult

__all__ = ["run_distributed", "make_client", "DaskCluster", "default_chunk_runs"]

_INSTALL = "quadrs needs Dask for distributed runs: pip install 'quadrs[dask]'"

#: The default chunk size targets this many chunks per worker thread (load balance, progress)…
CHUNKS_PER_THREAD = 4
#: … but keeps a chunk's result (block statistics + per-run arrays) under this many bytes …
MAX_CHUNK_BYTES = 128 * 2**20
#: … and the explicit samples a task carries in the task graph under this many (Dask warns about
#: graphs above 10 MB; the samples travel inside the task so that a lost chunk can be recomputed).
MAX_TASK_SAMPLE_BYTES = 4 * 2**20


def _require_dask():
    """Import ``distributed`` or raise an ImportError that says what to install."""
    try:
        import distributed
    except ImportError as exc:
        raise ImportError(_INSTALL) from exc
    if not hasattr(distributed, "Client"):  # e.g. a script named distributed.py on sys.path
        raise ImportError(f"'import distributed' found {getattr(distributed, '__file__', distributed)!r}, "
                          f"not Dask's distributed; {_INSTALL}")
    return distributed


# -- the task (runs on the workers) ---------------------------------------------------------------

_STUDIES: Dict[str, Any] = {}  # per worker process: configuration (JSON) -> Rust study, no samples


def _core_study(cfg_json: str, samples: Dict[str, np.ndarray], start: int) -> _core.Study:
    if samples:  # the task carries only its chunk's rows
        return core_study(json.loads(cfg_json), samples, first_run=start)
    st = _STUDIES.get(cfg_json)
    if st is None:
        st = core_study(json.loads(cfg_json))
        if len(_STUDIES) >= 8:
            _STUDIES.clear()
        _STUDIES[cfg_json] = st
    return st


def _run_chunk(version: str, cfg_json: str, samples: Dict[str, np.ndarray], start: int, count: int,
               threads: Optional[int], keep: int, compact: bool) -> _core.Chunk:
    """One Dask task: fly runs ``start … start + count − 1`` of the study ``cfg_json``.

    ``version``: the client's quadrs version (bit-identity needs the same engine everywhere).
    ``compact``: return only the fold part (block statistics, metrics) and the kept runs, no
    per-run arrays.
    """
    from . import __version__

    if version != __version__:
        raise RuntimeError(f"quadrs {__version__} on this worker, {version} on the client: install the same "
                           "quadrs on the client and the workers")
    part = _core_study(cfg_json, samples, start).chunk(start, count, threads, keep)
    return part.compact() if compact else part


# -- folding on the client ------------------------------------------------------------------------


_STORE_FILES: Dict[str, Tuple[Union[type, str], Tuple[int, ...], str]] = {  # name: (dtype, row shape, chunk attribute)
    "final": (np.float64, (12,), "final_states"),
    "x0": (np.float64, (12,), "x0"),
    "params": (np.float64, (_core.PARAM_COLUMNS,), "params"),
    "status": ("<U9", (), "status"),
    "status_step": (np.int64, (), "status_step"),
    "saturated_steps": (np.uint64, (), "saturated_steps"),
    "max_tilt": (np.float64, (), "max_tilt"),
}


class _StoreAccumulator(Accumulator):
    """:class:`Accumulator` that writes the per-run arrays into memory-mapped ``.npy`` files
    in a directory instead of holding them in memory."""

    def __init__(self, study: Any, keep: int, store: Any) -> None:
        super().__init__(study, keep, keep_final=False)
        self.dir = Path(os.fspath(store))
        self.dir.mkdir(parents=True, exist_ok=True)
        N = study.runs
        width = state_width(study.config())
        self.maps = {
            name: np.lib.format.open_memmap(self.dir / f"{name}.npy", mode="w+", dtype=dt,
                                            shape=(N,) + ((width,) if name == "final" else row))
            for name, (dt, row, _) in _STORE_FILES.items()
        }
        self.status_names = np.array(STATUS_NAMES, dtype="<U9")

    def add(self, part: _core.Chunk) -> None:
        start = self.fold.next
        super().add(part)  # checks the order, folds statistics and metrics
        sl = slice(start, self.fold.next)
        for name, (_, _, attr) in _STORE_FILES.items():
            v = getattr(part, attr)
            self.maps[name][sl] = self.status_names[v] if name == "status" else v

    def result(self) -> MonteCarloResult:
        from . import __version__

        res = super().result()
        for m in self.maps.values():
            m.flush()
        self.maps.clear()
        ro = {name: np.load(self.dir / f"{name}.npy", mmap_mode="r") for name in _STORE_FILES}
        samples = params_samples(ro["params"], ro["x0"], res.config)
        meta = dict(config=res.config, metrics=res.metrics, quadrs_version=__version__, format=1,
                    files={name: f"{name}.npy" for name in _STORE_FILES})
        (self.dir / "meta.json").write_text(json.dumps(meta, indent=1))
        res.final, res.samples, res.status = ro["final"], samples, ro["status"]
        res.status_step, res.saturated_steps, res.max_tilt = ro["status_step"], ro["saturated_steps"], ro["max_tilt"]
        return res


# -- the runner -----------------------------------------------------------------------------------


def _chunk_bytes_per_run(steps: int) -> float:
    """Bytes per run of a chunk's result: block statistics (count + 4 × 12 floats per step per
    block of STAT_BLOCK runs) and the per-run arrays."""
    stats = (steps + 1) * (8 + 4 * 12 * 8) / STAT_BLOCK
    per_run = 8 * (12 + 12 + 7) + 4 + 8 + 8 + 8
    return stats + per_run


def default_chunk_runs(runs: int, steps: int, worker_threads: int, sample_columns: int = 0) -> int:
    """The default chunk size: about ``runs / (4 × worker_threads)``, rounded up to a multiple
    of STAT_BLOCK, at least STAT_BLOCK, and at most what keeps one chunk's result under
    :data:`MAX_CHUNK_BYTES` (128 MiB) and its explicit samples (``sample_columns`` floats per
    run) under :data:`MAX_TASK_SAMPLE_BYTES` (4 MiB)."""
    target = math.ceil(runs / (CHUNKS_PER_THREAD * max(1, worker_threads)) / STAT_BLOCK) * STAT_BLOCK
    cap = MAX_CHUNK_BYTES / _chunk_bytes_per_run(steps)
    if sample_columns:
        cap = min(cap, MAX_TASK_SAMPLE_BYTES / (8 * sample_columns))
    cap_runs = int(cap) // STAT_BLOCK * STAT_BLOCK
    return max(STAT_BLOCK, min(target, cap_runs))


def run_distributed(
    study: Any,
    client: Any,
    chunk_runs: Optional[int] = None,
    keep: int = 16,
    keep_final: bool = True,
    progress: bool = False,
    threads: Optional[int] = None,
    store: Any = None,
    retries: int = 0,
) -> MonteCarloResult:
    """Run ``study`` on the Dask cluster of ``client``; the result is bit-identical to ``study.run()``.

    Parameters
    ----------
    study : MonteCarlo
    client : dask.distributed.Client
    chunk_runs : runs per task (rounded up to a multiple of STAT_BLOCK); default
        :func:`default_chunk_runs` (about runs / (4 × worker threads)).
    keep : how many of the first runs to keep in full (trajectories).
    keep_final : keep the per-run arrays (final states, samples, status). False: the tasks send
        back only statistics and metric partials; memory O(steps) on the client.
    progress : a tqdm progress bar, advanced as tasks complete.
    threads : engine threads per task (default 1: one task per worker thread, as Dask schedules).
    store : a directory: write the per-run arrays there as memory-mapped ``.npy`` files, chunk by
        chunk, instead of holding them in memory (needs ``keep_final=True``).
    retries : Dask retries per task on errors (worker deaths are recovered regardless).
    """
    distributed = _require_dask()
    from ._validate import count as _count
    from ._validate import threads as _threads

    if not all(hasattr(study, a) for a in ("config", "chunks", "samples", "runs", "steps")):
        raise TypeError(f"study: must be a quadrs.MonteCarlo, got {type(study).__name__}")
    if not isinstance(client, distributed.Client):
        raise TypeError(f"client: must be a dask.distributed.Client, got {type(client).__name__}")
    keep = _count("keep", keep, 0)
    threads = 1 if threads is None else _threads(threads)
    retries = _count("retries", retries, 0)
    if store is not None and not keep_final:
        raise ValueError("store: per-run arrays are only written with keep_final=True")
    if chunk_runs is None:
        columns = sum(v.size // v.shape[0] for v in study.samples.values())
        chunk_runs = default_chunk_runs(study.runs, study.steps, sum(client.nthreads().values()), columns)
    chunks = study.chunks(chunk_runs)

    from . import __version__

    compact = not keep_final
    acc = _StoreAccumulator(study, keep, store) if store is not None else Accumulator(study, keep, keep_final)

    # One pure task per chunk: its key is a hash of (quadrs version, configuration, the chunk's
    # samples, start, count, threads, keep, compact), so Dask can recompute a lost chunk.
    cfg_json = json.dumps(study.config(), sort_keys=True)
    futures: List[Any] = []
    try:
        for start, n in chunks:
            samples = {k: np.ascontiguousarray(v[start:start + n]) for k, v in study.samples.items()}
            futures.append(client.submit(_run_chunk, __version__, cfg_json, samples, start, n, threads, keep,
                                         compact, pure=True, retries=retries))
    except BaseException:
        futures.clear()
        raise
    index = {f.key: i for i, f in enumerate(futures)}

    bar = progress_bar(progress, study.runs)
    done = distributed.as_completed(futures)
    nxt = 0
    try:
        # Progress follows completions; data is fetched and folded strictly in chunk order, so
        # out-of-order chunks wait on the workers (as futures), not in client memory.
        for fut in done:
            i = index[fut.key]
            bar.update(chunks[i][1])
            del fut
            while nxt < len(futures) and futures[nxt].done():
                nxt = _fold(acc, futures, nxt)
        while nxt < len(futures):  # chunks lost after completing and being recomputed
            nxt = _fold(acc, futures, nxt)
    except BaseException:
        # Error or Ctrl-C: release (not cancel) the futures; the scheduler forgets the chunks not
        # yet started. (Cancelling would leave the keys cancelled for a while, and re-running the
        # same study right away, with the same pure keys, would fail with FutureCancelledError.)
        done.clear()
        futures.clear()
        raise
    finally:
        bar.close()
    return acc.result()


def _fold(acc: Accumulator, futures: List[Any], i: int) -> int:
    part = futures[i].result()  # waits if the chunk is being recomputed; raises its error
    futures[i] = None  # release: the cluster may forget the chunk
    acc.add(part)
    return i + 1


# -- clusters -------------------------------------------------------------------------------------


class DaskCluster(NamedTuple):
    """``(client, cluster)`` from :func:`make_client`; ``cluster`` is None for a remote scheduler.

    Unpacks as a pair, ``close()`` closes both, and it is a context manager::

        with make_client(workers=2) as (client, cluster):
            res = mc.run(client=client)
    """

    client: Any
    cluster: Any

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()

    def __enter__(self) -> "DaskCluster":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def make_client(scheduler: Optional[str] = None, workers: Optional[int] = None,
                threads_per_worker: int = 1, **cluster_kwargs: Any) -> DaskCluster:
    """A Dask client for a Monte Carlo study.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:PORT``): connect to it.
    workers : int, optional
        Otherwise, start a ``LocalCluster`` of this many worker processes (default: Dask's
        choice for this machine) on loopback (127.0.0.1) with no dashboard.
    threads_per_worker : int
        Threads of each local worker.
    **cluster_kwargs
        Passed to ``LocalCluster``.

    Returns
    -------
    DaskCluster
        ``(client, cluster_or_None)``; ``close()`` it or use it in a ``with`` block.
    """
    distributed = _require_dask()
    from ._validate import count as _count

    if scheduler is not None:
        if workers is not None:
            raise ValueError("workers: give either scheduler (a running cluster) or workers (a local one)")
        if not isinstance(scheduler, str) or not scheduler:
            raise ValueError(f"scheduler: expected an address like tcp://HOST:8786, got {scheduler!r}")
        return DaskCluster(distributed.Client(scheduler), None)
    workers = None if workers is None else _count("workers", workers, 1)
    threads_per_worker = _count("threads_per_worker", threads_per_worker, 1)
    # No dashboard; the scheduler's small HTTP server (health routes) on a free loopback port
    # rather than 8787, so that a second cluster on the machine does not clash with the first.
    sched = dict(dashboard=False, dashboard_address="127.0.0.1:0")
    sched.update(cluster_kwargs.pop("scheduler_kwargs", None) or {})
    kw = dict(n_workers=workers, threads_per_worker=threads_per_worker, processes=True, host="127.0.0.1",
              dashboard_address=None, scheduler_kwargs=sched)
    kw.update(cluster_kwargs)
    if kw.get("processes") is False and "protocol" not in cluster_kwargs:
        # Workers in this process: Dask would pick its in-process transport, which cannot
        # listen on the host given above; loopback TCP can.
        kw["protocol"] = "tcp://"
    cluster = distributed.LocalCluster(**kw)
    try:
        client = distributed.Client(cluster)
    except BaseException:
        cluster.close()
        raise
    return DaskCluster(client, cluster)
