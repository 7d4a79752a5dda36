"""Cancellation, fork safety and bounded thread pools (the reliability guarantees of the kernel).

Each test would hang, leak or fail on the build before the kernel reshape: Monte Carlo used one
process-wide cancel flag, long non-Monte-Carlo calls could not be interrupted, a forked child
deadlocked on the parent's thread pools, and every distinct ``threads=k`` kept a pool alive.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time

import numpy as np
import pytest
import quadrs as qr
from conftest import F450, same_bits, small_study
from quadrs import _core


def _study(runs: int = 4000, steps: int = 400) -> qr.MonteCarlo:
    return small_study(runs=runs, steps=steps, dispersion=qr.Dispersion(mass=0.1),
                       initial=qr.InitialState(std=[0.2] * 3 + [0] * 3 + [0.1] * 3 + [0] * 3))


def _same(a: qr.MonteCarloResult, b: qr.MonteCarloResult) -> bool:
    return all(same_bits(getattr(a, k), getattr(b, k)) for k in ("final", "mean", "std", "min", "max", "count"))


@pytest.mark.slow
def test_two_studies_in_two_threads_one_cancelled() -> None:
    alone = _study().run(keep=0, threads=1)
    slow = _study(runs=200_000, steps=1000)
    token = qr.CancelToken()
    out: dict = {}

    def victim() -> None:
        try:
            slow.run(keep=0, threads=1, cancel=token)
            out["victim"] = "finished"
        except KeyboardInterrupt:
            out["victim"] = "interrupted"

    def survivor() -> None:
        out["survivor"] = _study().run(keep=0, threads=1)

    a, b = threading.Thread(target=victim), threading.Thread(target=survivor)
    a.start()
    b.start()
    time.sleep(0.3)
    token.cancel()
    a.join(30)
    b.join(60)
    assert not a.is_alive() and not b.is_alive()
    assert out["victim"] == "interrupted"
    assert token.cancelled
    assert _same(out["survivor"], alone)


def test_a_cancelled_study_leaves_nothing_behind() -> None:
    token = qr.CancelToken()
    token.cancel()
    with pytest.raises(KeyboardInterrupt):
        _study().run(cancel=token)
    # A later study (and a later chunk) of this process runs as usual.
    assert _same(_study().run(keep=0), _study().run(keep=0, threads=1))
    part = _study().chunk(0, 1000)
    assert part.count == 1000


def test_cancel_must_be_a_token() -> None:
    with pytest.raises(TypeError, match=r"^cancel: "):
        _study().run(cancel=True)


def _interrupt_after(seconds: float) -> threading.Timer:
    t = threading.Timer(seconds, lambda: os.kill(os.getpid(), signal.SIGINT))
    t.start()
    return t


LONG_CALLS = {
    "linear one run": lambda: qr.model_6dof(F450).discretize(0.01).propagate(None, np.zeros(12), steps=10**12),
    "linear batch": lambda: qr.model_6dof(F450).discretize(0.01).propagate(np.zeros(4), np.zeros((64, 12)),
                                                                           steps=10**10),
    "linear rk4 one run": lambda: qr.model_3dof(F450).propagate(np.zeros(4), np.zeros(6), dt=1e-3, method="rk4",
                                                                steps=10**12),
    "nonlinear propagate": lambda: qr.NonlinearQuad(F450).propagate(
        np.full(4, F450.hover_force), np.zeros((16, 12)), dt=1e-3, steps=10**9),
    "nonlinear one run": lambda: qr.NonlinearQuad(F450).propagate(np.full(4, F450.hover_force), dt=1e-3,
                                                                  steps=10**10),
    "closed loop": lambda: qr.closed_loop(F450, np.zeros((4, 12)), x0=np.zeros((16, 12)), steps=10**8,
                                          full=False),
    "monte carlo chunk": lambda: _study(runs=10**6, steps=10**4).chunk(0, 10**6),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(LONG_CALLS))
def test_ctrl_c_stops_a_long_call(name: str) -> None:
    signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = _interrupt_after(0.3)
    t0 = time.perf_counter()
    try:
        with pytest.raises(KeyboardInterrupt):
            LONG_CALLS[name]()
    finally:
        timer.cancel()
    # The work would take minutes to hours; the call returns within a fraction of a second of the
    # signal (bound generous for a loaded machine).
    assert time.perf_counter() - t0 < 5.0


def _child_propagate(_: int) -> float:
    d = qr.model_6dof(F450).discretize(0.01)
    x = d.propagate(np.zeros((10, 4)), np.ones((1000, 12)))
    nl = qr.NonlinearQuad(F450).propagate(np.full(4, F450.hover_force), np.zeros((64, 12)), dt=1e-3, steps=50)
    return float(x.sum() + nl.sum())


@pytest.mark.slow
def test_a_forked_child_runs_batch_calls() -> None:
    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork on this platform")
    here = _child_propagate(0)  # the parent has made batch calls (and built its pools)
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(2) as pool:
        res = pool.map_async(_child_propagate, range(4))
        assert res.get(timeout=60) == [here] * 4


def test_thread_pools_are_bounded() -> None:
    for k in range(1, 3 * _core.MAX_POOLS):
        qr.NonlinearQuad(F450).propagate(np.full(4, F450.hover_force), np.zeros((8, 12)), dt=1e-3, steps=2,
                                         threads=k)
    if os.path.exists("/proc/self/status"):
        with open("/proc/self/status") as f:
            n = int(next(line for line in f if line.startswith("Threads:")).split()[1])
        # at most MAX_POOLS pools of fewer than 3 * MAX_POOLS threads each, plus Python's own
        assert n < _core.MAX_POOLS * 3 * _core.MAX_POOLS + 50
    with pytest.raises(ValueError, match=r"^threads: "):
        qr.NonlinearQuad(F450).propagate(np.full(4, F450.hover_force), dt=1e-3, steps=2,
                                         threads=_core.MAX_THREADS + 1)


def test_a_dispersion_that_cannot_hover_is_refused_naming_the_dispersion() -> None:
    cf = qr.QuadParams.preset("crazyflie")
    # Uniform: refused up front (the heaviest vehicle cannot hover on the weakest rotors).
    with pytest.raises(ValueError, match=r"^dispersion\.mass: some runs could not hover"):
        qr.MonteCarlo(cf, runs=100, steps=5, dispersion=qr.Dispersion(mass=0.9))
    with pytest.raises(ValueError, match=r"^dispersion\.max_rotor_force: "):
        qr.MonteCarlo(cf, runs=100, steps=5, dispersion=qr.Dispersion(max_rotor_force=0.5))
    # Normal: unbounded draws, so a run that draws such a vehicle is refused when it is drawn,
    # naming the dispersion (no samples were given).
    mc = qr.MonteCarlo(cf, runs=3000, steps=5, dispersion=qr.Dispersion(mass=0.45, kind="normal"))
    with pytest.raises(ValueError, match=r"^dispersion: run \d+ draws a vehicle that cannot fly"):
        mc.run(keep=0)
    # Explicit samples that cannot hover still name the samples.
    heavy = np.full(4, 2.0)
    with pytest.raises(ValueError, match=r"^samples\[0\]\.max_rotor_force: "):
        qr.MonteCarlo(cf, steps=5, samples={"mass": heavy}).run(keep=0)


def test_a_pitch_rate_that_leaps_across_the_singularity_is_singular() -> None:
    # A pitch rate that moves θ by 4π + 0.02 rad in one 2 ms step: the RK4 stages see θ = 0,
    # 2π + 0.01, 2π + 0.01 and 4π + 0.02, all with cos θ > 0, although θ crossed ±π/2 four
    # times. The step is flagged singular, not taken.
    x0 = np.zeros(12)
    x0[10] = 4 * np.pi / 2e-3 + 10.0
    nl = qr.NonlinearQuad(F450)
    x, status, step, _ = nl.propagate(np.full(4, F450.hover_force), x0, dt=2e-3, steps=3, return_status=True)
    assert status == "singular" and step == 0
    assert x.tobytes() == x0.tobytes()


def test_the_rust_study_refuses_empty_samples_and_zero_steps() -> None:
    mc = _study(runs=10, steps=5)
    cfg = mc.config()
    from quadrs.mc_engine import core_study

    with pytest.raises(ValueError, match=r"^samples\[mass\]: "):
        core_study(cfg, {"mass": np.zeros(0)})
    cfg0 = dict(cfg, steps=0, reference=np.zeros((0, 12)))
    with pytest.raises(ValueError, match=r"^steps: "):
        core_study(cfg0)


def test_a_pickled_chunk_round_trips_and_a_tampered_one_is_refused() -> None:
    import pickle

    mc = _study(runs=1200, steps=20)
    part = mc.chunk(0, 1000, keep=2)
    back = pickle.loads(pickle.dumps(part))
    for k in ("final_states", "x0", "params", "status", "status_step", "saturated_steps", "max_tilt", "kept"):
        assert np.asarray(getattr(back, k)).tobytes() == np.asarray(getattr(part, k)).tobytes(), k
    assert back.metrics == part.metrics
    ctor, (state,) = part.__reduce__()
    bad = dict(state, m2=state["m2"][:-1])
    with pytest.raises(ValueError, match=r"^state: "):
        ctor(bad)
    bad = dict(state, status=np.full(1000, 7, dtype=np.int32))
    with pytest.raises(ValueError, match=r"^state: "):
        ctor(bad)


@pytest.mark.slow
def test_a_batch_whose_runs_all_stopped_returns_at_once() -> None:
    x0 = np.zeros((4, 12))
    x0[:, 7] = np.pi / 2  # every run singular at step 0
    t0 = time.perf_counter()
    _, status, _, _ = qr.NonlinearQuad(F450).propagate(np.full(4, F450.hover_force), x0, dt=1e-3, steps=10**11,
                                                       return_status=True)
    assert list(status) == ["singular"] * 4
    assert time.perf_counter() - t0 < 5.0  # the loop ends with the last run, not after 10¹¹ steps
