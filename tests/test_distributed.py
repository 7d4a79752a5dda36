"""Distributed Monte Carlo on Dask: the same study on a (loopback) cluster, the same answer to the bit."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import quadrs as qr
from conftest import RESULT_FIELDS, STATISTICS, assert_same_bits, assert_same_result, small_study
from quadrs.distributed import DaskCluster, default_chunk_runs, make_client, run_distributed

distributed = pytest.importorskip("distributed")

pytestmark = [
    # The nanny of a killed worker, and a cluster shutting down, may leave sockets to the garbage
    # collector (ResourceWarning) and report the closed comms; nothing of quadrs' own.
    pytest.mark.filterwarnings("ignore:unclosed <socket:ResourceWarning"),
    pytest.mark.filterwarnings("ignore:unclosed event loop:ResourceWarning"),
    pytest.mark.filterwarnings("ignore:Creating scratch directories is taking a surprisingly long time:UserWarning"),
]

RUNS, STEPS = 5500, 200  # 5.5 blocks: the last chunk is a partial block


def study(plant="nonlinear", runs=RUNS, steps=STEPS, **kw):
    return small_study(
        plant=plant, steps=steps, runs=runs, seed=11,
        dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
        # attitude spread 0.5 rad: some runs leave the envelope (diverged, excluded from later stats)
        initial=qr.InitialState(std=[0.5] * 3 + [0.1] * 3 + [0.5] * 3 + [0.1] * 3),
        disturbance=qr.Disturbance(force_std=0.05, torque_std=1e-3),
        **kw,
    )


def assert_identical(res, ref, per_run=True):
    """Bit-identical statistics, metrics and config, and with ``per_run`` the per-run arrays."""
    assert_same_result(res, ref, fields=RESULT_FIELDS if per_run else STATISTICS, samples=per_run, meta=True)
    assert res.config == ref.config
    if not per_run:
        assert res.final is None and res.status is None and res.samples == {}


_LOCAL = {}


def local(plant, keep=16, keep_final=True):
    key = (plant, keep, keep_final)
    if key not in _LOCAL:
        _LOCAL[key] = study(plant).run(keep=keep, keep_final=keep_final)
    return _LOCAL[key]


@pytest.fixture(scope="module")
def client():
    with make_client(workers=2, threads_per_worker=1) as (c, cluster):
        assert isinstance(cluster, distributed.LocalCluster)
        c.wait_for_workers(2, timeout=60)
        yield c
    assert cluster.status.name == "closed"


@pytest.mark.slow
@pytest.mark.parametrize("chunk_runs", [1000, 3000])
@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
def test_bit_identical_to_local(client, plant, chunk_runs):
    ref = local(plant)
    assert ref.metrics["diverged"] > 0 and ref.count[-1] < RUNS  # the envelope is exercised
    res = study(plant).run(client=client, chunk_runs=chunk_runs, keep=16)
    assert_identical(res, ref)


@pytest.mark.slow
def test_default_chunks_and_progress(client, capsys):
    res = run_distributed(study(), client, keep=16, progress=True)
    assert_identical(res, local("nonlinear"))
    assert "quadrs montecarlo" in capsys.readouterr().err  # the tqdm bar
    # about runs / (4 x worker threads), rounded up to blocks, at least one block
    assert default_chunk_runs(RUNS, STEPS, 2) == 1000
    assert default_chunk_runs(1_000_000, 1000, 2) == 125_000
    assert default_chunk_runs(10_000_000, 1000, 2) == 200_000  # capped: a chunk's result < 128 MiB
    assert default_chunk_runs(500, 10, 8) == 1000
    assert default_chunk_runs(1_000_000, 1000, 2, sample_columns=13) == 40_000  # samples in a task < 4 MiB


@pytest.mark.slow
def test_keep_final_false_same_statistics(client):
    ref = local("linear", keep=5, keep_final=False)
    res = study("linear").run(client=client, keep_final=False, keep=5, chunk_runs=2000)
    assert_identical(res, ref, per_run=False)
    full = local("linear")
    for k in ("mean", "std", "min", "max", "count"):
        assert_same_bits(getattr(res, k), getattr(full, k), k)
    assert res.metrics == full.metrics


@pytest.mark.slow
def test_store_memory_mapped(client, tmp_path):
    ref = local("nonlinear")
    res = run_distributed(study(), client, chunk_runs=2000, keep=16, store=tmp_path / "mc")
    assert_identical(res, ref)
    assert isinstance(res.final, np.memmap) and not res.final.flags.writeable
    assert_same_bits(np.load(tmp_path / "mc" / "final.npy"), ref.final, "final.npy")
    meta = json.loads((tmp_path / "mc" / "meta.json").read_text())
    assert meta["config"] == ref.config and meta["metrics"] == ref.metrics
    res.save(tmp_path / "mc.npz")  # a store-backed result saves like any other
    assert_identical(qr.MonteCarloResult.load(tmp_path / "mc.npz"), ref)
    with pytest.raises(ValueError, match=r"^store: .*keep_final=True"):
        run_distributed(study(), client, keep_final=False, store=tmp_path / "x")


@pytest.mark.slow
def test_explicit_samples(client):
    rng = np.random.default_rng(3)
    n = 4200
    samples = dict(mass=1.2 * (1 + 0.1 * rng.uniform(-1, 1, n)), x0=rng.normal(0, 0.3, (n, 12)))
    mc = study(runs=None, samples=samples)  # inertia still drawn from the per-run streams
    ref = mc.run(keep=3)
    res = mc.run(client=client, chunk_runs=1000, keep=3)
    assert_identical(res, ref)
    assert_same_bits(res.samples["mass"], samples["mass"], "mass")


@pytest.mark.slow
def test_interrupted_run_then_rerun(client, monkeypatch):
    """Ctrl-C while folding: the futures are released, the cluster stays usable, and running the
    same study again (same pure task keys) gives the local result."""
    import quadrs.distributed as qd

    mc = study(runs=4000, steps=100)
    fold = qd._fold

    def interrupted(acc, futures, i):
        if i == 1:
            raise KeyboardInterrupt
        return fold(acc, futures, i)

    monkeypatch.setattr(qd, "_fold", interrupted)
    with pytest.raises(KeyboardInterrupt):
        mc.run(client=client, chunk_runs=1000, keep=2)
    monkeypatch.setattr(qd, "_fold", fold)
    assert_identical(mc.run(client=client, chunk_runs=1000, keep=2), mc.run(keep=2))


@pytest.mark.slow
def test_connect_to_scheduler_address(client):
    with make_client(scheduler=client.scheduler.address) as handle:
        assert isinstance(handle, DaskCluster) and handle.cluster is None
        c2, cluster = handle
        small = study(runs=2000, steps=50)
        assert_identical(small.run(client=c2, chunk_runs=1000, keep=2), small.run(keep=2))


@pytest.mark.slow
def test_bad_arguments(client):
    with pytest.raises(TypeError, match=r"^client: must be a dask\.distributed\.Client"):
        run_distributed(study(), object())
    with pytest.raises(ValueError, match=r"^workers: give either scheduler"):
        make_client(scheduler="tcp://127.0.0.1:1", workers=2)
    with pytest.raises(ValueError, match=r"^workers: "):
        make_client(workers=0)


@pytest.mark.slow
def test_worker_killed_mid_study(client):
    """A worker process dies while it runs a chunk: Dask recomputes the lost chunks (pure tasks)
    and the result is still the local one."""
    mc = study(runs=6000, steps=600)
    ref = mc.run(keep=4)
    box = {}

    def target():
        try:
            box["res"] = run_distributed(mc, client, chunk_runs=1000, keep=4)
        except BaseException as exc:  # pragma: no cover - reported below
            box["error"] = exc

    pids = client.run(os.getpid)  # {worker address: pid}, before the study starts
    th = threading.Thread(target=target)
    th.start()
    victim, deadline = None, time.monotonic() + 60
    while victim is None and time.monotonic() < deadline:
        busy = {w: keys for w, keys in client.processing().items() if any("_run_chunk" in str(k) for k in keys)}
        victim = next(iter(busy), None)
        time.sleep(0.01)
    assert victim is not None, "no chunk ever ran"
    assert th.is_alive()
    os.kill(pids[victim], signal.SIGKILL)  # the worker process dies mid-chunk (its nanny restarts it)
    th.join(180)
    assert not th.is_alive()
    assert "error" not in box, box.get("error")
    assert victim not in client.scheduler_info()["workers"]  # it really died
    assert_identical(box["res"], ref)

    def starts(dask_scheduler, keys=tuple(busy[victim])):  # how often each chunk of the victim started
        log = getattr(dask_scheduler, "transition_log", None)
        return None if log is None else {k: sum(t[0] == k and t[2] == "processing" for t in log) for k in keys}

    started = client.run_on_scheduler(starts)
    assert started is None or max(started.values()) >= 2, started  # the lost chunk was recomputed
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it


def test_missing_dask_says_what_to_install(monkeypatch):
    for mod in ("distributed", "dask"):
        monkeypatch.setitem(sys.modules, mod, None)  # `import distributed` raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'quadrs\[dask\]'"):
        make_client(workers=2)
    with pytest.raises(ImportError, match=r"pip install 'quadrs\[dask\]'"):
        study(runs=1000, steps=5).run(client=object())


@pytest.mark.slow
def test_cli_workers(tmp_path):
    out, png = tmp_path / "mc.npz", tmp_path / "mc.png"
    cmd = [sys.executable, "-m", "quadrs", "montecarlo", "--workers", "2", "--runs", "3000", "--steps", "200",
           "--out", str(out), "--plot", str(png)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=170, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "settled" in p.stdout and str(out) in p.stdout
    assert png.stat().st_size > 0
    res = qr.MonteCarloResult.load(out)
    assert res.metrics["runs"] == 3000 and res.final.shape == (3000, 12)
    again = qr.MonteCarlo.from_result(res).run(keep=res.trajectories.shape[0])
    assert_identical(res, again)


def test_make_client_with_workers_in_this_process():
    """processes=False: the workers share this process and talk TCP on loopback (Dask's
    in-process transport cannot listen on the loopback host make_client sets)."""
    mc = study(runs=100, steps=50)
    with make_client(workers=1, processes=False) as (client, _):
        remote = mc.run(client=client, keep=0, chunk_runs=100)
    np.testing.assert_array_equal(remote.mean, mc.run(keep=0).mean)
