"""Monte Carlo engine: the NumPy reference, bit-reproducibility (threads, chunks, N), streaming
statistics and divergence, sampled moments, kept runs, files, plot, Ctrl-C, bad inputs."""

import _thread
import json
import math
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
import quadrs as qr
from conftest import CF, F450, assert_same_result, rel_close
from quadrs import reference as ref

SPREAD = [0.5] * 3 + [0.1] * 3 + [0.2] * 3 + [0.1] * 3


def with_max_force(p, fmax):
    d = p.to_dict()
    d["max_rotor_force"] = fmax
    return qr.QuadParams.from_dict(d)


def dispersed_samples(p, N, seed, fmax=None):
    rng = np.random.default_rng(seed)
    s = {
        "mass": p.mass * rng.uniform(0.9, 1.1, N),
        "inertia": np.array(p.inertia) * rng.uniform(0.9, 1.1, (N, 3)),
        "arm": p.arm * rng.uniform(0.95, 1.05, N),
        "yaw_coeff": p.yaw_coeff * rng.uniform(0.95, 1.05, N),
        "x0": rng.normal(size=(N, 12)) * np.array(SPREAD),
    }
    if fmax is not None:
        s["max_rotor_force"] = rng.uniform(*fmax, N)
    return s


def noisy_study(runs, plant="nonlinear", steps=60, seed=11, **kw):
    """A study using every random stream: vehicle, start and per-step disturbances."""
    return qr.MonteCarlo(
        CF, plant=plant, dt=2e-3, steps=steps, runs=runs, seed=seed,
        dispersion=qr.Dispersion(mass=0.1, inertia=0.1, arm=0.05, yaw_coeff=0.05, max_rotor_force=0.05),
        initial=qr.InitialState(mean=[0.1] + [0.0] * 11, std=SPREAD),
        disturbance=qr.Disturbance(force_std=2e-3, torque_std=2e-6), **kw,
    )


# ---------------------------------------------------------------------------- NumPy reference


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
@pytest.mark.parametrize("case", ["hover", "setpoint"])
def test_samples_match_numpy_reference(plant, case):
    p = with_max_force(F450, 2.0)
    N, T, dt = 300, 250, 2e-3
    samples = dispersed_samples(p, N, seed=1, fmax=(1.3, 2.0))  # hover force 1.15 N: saturates
    setpoint, every = ((0.0, 0.0, 0.0, 0.0), 1) if case == "hover" else ((0.3, -0.2, -0.5, 0.1), 2)
    mc = qr.MonteCarlo(p, plant=plant, dt=dt, steps=T, samples=samples, reference=setpoint,
                       control_every=every, envelope=qr.Envelope(max_tilt=np.inf, max_position=np.inf))
    assert mc.runs == N
    res = mc.run(keep=0)
    r = ref.montecarlo(p, mc.K, samples, np.array(setpoint), dt, T, plant=plant, control_every=every)
    assert not r.diverged.any() and (res.status == "ok").all()
    assert res.metrics["saturated_runs"] > 0
    rel_close(res.final, r.final)
    for k in ("mean", "std", "min", "max"):
        rel_close(getattr(res, k), getattr(r, k))
    np.testing.assert_array_equal(res.count, r.count)
    np.testing.assert_array_equal(res.saturated_steps, r.saturated_steps)
    rel_close(res.t, r.t, 1e-15)
    # the samples given are the samples used (x0 and every parameter; the rest nominal)
    for k, v in samples.items():
        np.testing.assert_array_equal(res.samples[k], v)


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
def test_divergence_matches_numpy_reference(plant):
    """Pitch-only starts (φ stays small — only the yaw/gyroscopic coupling of the dispersed
    vehicles feeds it — so the Rust |φ|,|θ| bound and the reference's |θ| bound agree): runs
    leave the tilt or the position bound at various steps, are frozen at that state and left out
    of the statistics from that step on."""
    p = F450
    N, T, dt = 400, 300, 2e-3
    rng = np.random.default_rng(4)
    samples = dispersed_samples(p, N, seed=5)
    x0 = np.zeros((N, 12))
    x0[:, 0] = rng.normal(0, 0.1, N)
    x0[:, 3] = rng.normal(0, 1.0, N)
    x0[:, 7] = rng.normal(0, 0.2, N)
    x0[:, 10] = rng.normal(0, 1.0, N)
    samples["x0"] = x0
    mc = qr.MonteCarlo(p, plant=plant, dt=dt, steps=T, samples=samples,
                       envelope=qr.Envelope(max_tilt=0.5, max_position=0.3))
    res = mc.run(keep=0)
    r = ref.montecarlo(p, mc.K, samples, np.zeros(4), dt, T, plant=plant,
                       envelope={"theta_max": 0.5, "position_max": 0.3})
    assert max(np.nanmax(np.abs(res.min[:, 6])), np.nanmax(np.abs(res.max[:, 6])), np.abs(res.final[:, 6]).max()) < 0.05
    assert 0 < r.diverged.sum() < N and len(np.unique(r.diverged_step[r.diverged])) > 3
    np.testing.assert_array_equal(res.status != "ok", r.diverged)
    np.testing.assert_array_equal(np.where(res.status == "ok", -1, res.status_step), r.diverged_step)
    np.testing.assert_array_equal(res.count, r.count)
    rel_close(res.final, r.final)
    for k in ("mean", "std", "min", "max"):
        rel_close(getattr(res, k), getattr(r, k))
    assert res.metrics["diverged"] == r.diverged.sum()


# ---------------------------------------------------------------------------- reproducibility


@pytest.fixture(scope="module")
def noisy_runs():
    """One 5,500-run study (not a multiple of STAT_BLOCK), run in several ways."""
    mc = noisy_study(5500)
    base = mc.run(threads=1, keep=5)
    return mc, base


@pytest.mark.parametrize("how", [dict(threads=2), dict(threads=1, chunk_runs=1000), dict(threads=2, chunk_runs=3000),
                                 dict(threads=2, chunk_runs=1), dict(threads=None)])
def test_bit_identical_for_threads_and_chunks(noisy_runs, how):
    mc, base = noisy_runs
    assert_same_result(mc.run(keep=5, **how), base)


def test_chunks_are_block_aligned():
    from quadrs.montecarlo import STAT_BLOCK

    assert STAT_BLOCK == 1000
    mc = qr.MonteCarlo(F450, runs=5500, steps=1)
    assert mc.chunks(1000) == mc.chunks(1) == [(0, 1000), (1000, 1000), (2000, 1000), (3000, 1000),
                                                (4000, 1000), (5000, 500)]
    assert mc.chunks(3000) == mc.chunks(2001) == [(0, 3000), (3000, 2500)]
    assert mc.chunks(10**9) == [(0, 5500)]


def test_default_chunk_size_is_whole_blocks_shared_evenly():
    from quadrs.mc_engine import STAT_BLOCK
    from quadrs.mc_engine import chunk_size as _chunk_size

    # about half a second of work, in whole blocks
    assert _chunk_size(1_000.0, 2) == STAT_BLOCK  # 0.5 block: at least one
    assert _chunk_size(6_000.0, 2) == 3 * STAT_BLOCK  # 3 blocks: fewer than 2 per thread, kept
    # from 2 blocks per thread on: a multiple of 2 blocks per thread
    assert _chunk_size(20_000.0, 2) == 8 * STAT_BLOCK  # 10 blocks -> 8
    assert _chunk_size(20_000.0, 1) == 10 * STAT_BLOCK
    assert _chunk_size(20_000.0, 3) == 6 * STAT_BLOCK
    assert _chunk_size(1e12, 2) == 1000 * STAT_BLOCK  # capped
    assert _chunk_size(20_000.0, None) % STAT_BLOCK == 0


def test_chunks_folded_by_hand_equal_run(noisy_runs):
    """chunk() is a pure function of (start, count): chunks computed in any order (and any
    thread count) and folded in order give the run's bits."""
    from quadrs.mc_engine import Accumulator as _Accumulator

    mc, base = noisy_runs
    parts = {s: mc.chunk(s, n, threads=1 + (s // 1000) % 2, keep=5) for s, n in reversed(mc.chunks(2000))}
    acc = _Accumulator(mc, 5, True)
    for s in sorted(parts):
        acc.add(parts[s])
    assert_same_result(acc.result(), base)


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
def test_run_i_independent_of_N(plant):
    big = noisy_study(1000, plant).run(keep=10, threads=2)
    small = noisy_study(10, plant).run(keep=10, threads=1)
    np.testing.assert_array_equal(big.final[:10], small.final)
    np.testing.assert_array_equal(big.trajectories, small.trajectories)
    np.testing.assert_array_equal(big.status[:10], small.status)
    for k, v in small.samples.items():
        np.testing.assert_array_equal(big.samples[k][:10], v)
    # and a different seed gives different runs
    other = noisy_study(10, plant, seed=12).run(keep=0)
    assert not np.any(other.final == small.final)


def test_disturbance_changes_only_the_step_draws():
    """Disturbances come after the vehicle and start in each run's stream: switching them on
    keeps the sampled vehicles and starts, and changes the flight."""
    def study(force, torque):
        return qr.MonteCarlo(F450, steps=100, runs=50, seed=3, dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
                             initial=qr.InitialState(std=SPREAD),
                             disturbance=qr.Disturbance(force_std=force, torque_std=torque)).run(keep=0)

    calm, windy, twisty = study(0.0, 0.0), study(0.05, 0.0), study(0.0, 1e-3)
    for r in (windy, twisty):
        for k in calm.samples:
            np.testing.assert_array_equal(r.samples[k], calm.samples[k])
        assert np.all(np.any(r.final != calm.final, axis=1))
    # a perfect vehicle at hover stays exactly at hover unless pushed
    still = qr.MonteCarlo(F450, steps=50, runs=20, seed=3).run(keep=0)
    assert np.all(still.final == 0) and np.all(still.std == 0)
    pushed = qr.MonteCarlo(F450, steps=50, runs=2000, seed=3, disturbance=qr.Disturbance(force_std=0.05)).run(keep=0)
    assert np.all(pushed.std[-1, 0:6] > 0)
    rel_close(pushed.mean[-1], pushed.final.mean(axis=0), 1e-12)


def test_seed_bounds_accepted():
    for seed in (0, 2**64 - 1, np.uint64(2**64 - 1)):
        r = qr.MonteCarlo(F450, steps=5, runs=3, seed=seed, initial=qr.InitialState(std=SPREAD)).run(keep=0)
        assert np.isfinite(r.final).all()


# ---------------------------------------------------------------------------- statistics


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
def test_last_step_statistics_equal_numpy(plant):
    res = noisy_study(3500, plant, steps=80).run(keep=0)
    assert (res.status == "ok").all() and (res.count == 3500).all()
    rel_close(res.mean[-1], res.final.mean(axis=0))
    rel_close(res.std[-1], res.final.std(axis=0))
    np.testing.assert_array_equal(res.min[-1], res.final.min(axis=0))
    np.testing.assert_array_equal(res.max[-1], res.final.max(axis=0))
    x0 = res.samples["x0"]
    rel_close(res.mean[0], x0.mean(axis=0))
    rel_close(res.std[0], x0.std(axis=0))
    np.testing.assert_array_equal(res.min[0], x0.min(axis=0))


def test_diverged_runs_are_excluded_and_counted():
    N, T = 3000, 400
    mc = qr.MonteCarlo(F450, steps=T, runs=N, seed=1, dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
                       initial=qr.InitialState(std=[0.1] * 3 + [1.0, 1.0, 0.0] + [0.15, 0.15, 0.0] + [0.0] * 3),
                       envelope=qr.Envelope(max_tilt=0.5, max_position=0.3))
    res = mc.run(keep=8)
    ok = res.status == "ok"
    diverged = int(np.count_nonzero(~ok))
    assert 0.05 * N < diverged < 0.8 * N
    assert set(np.unique(res.status)) <= {"ok", "diverged"}
    assert res.metrics["diverged"] == diverged and res.metrics["active_at_end"] == N - diverged
    assert res.count[-1] == N - diverged
    assert np.all(np.diff(res.count) <= 0)
    # count[k]: runs still in the envelope at state k (a run stopped at k is out from k on)
    k = np.arange(T + 1)
    stopped_by = np.where(ok, T + 1, res.status_step)
    np.testing.assert_array_equal(res.count, (stopped_by[None, :] > k[:, None]).sum(axis=1))
    assert len(np.unique(res.status_step[~ok])) > 5  # divergences at many different steps
    # the statistics of the last step are those of the runs still flying, never NaN
    assert np.isfinite(res.mean).all() and np.isfinite(res.std).all()
    rel_close(res.mean[-1], res.final[ok].mean(axis=0))
    rel_close(res.std[-1], res.final[ok].std(axis=0))
    np.testing.assert_array_equal(res.min[-1], res.final[ok].min(axis=0))
    np.testing.assert_array_equal(res.max[-1], res.final[ok].max(axis=0))
    # a diverged run is frozen: its final state is out of the envelope; kept runs repeat it
    out = np.max(np.abs(res.final[~ok][:, 6:8]), axis=1) > 0.5
    out |= np.max(np.abs(res.final[~ok][:, 0:3]), axis=1) > 0.3
    assert out.all()
    for i in np.flatnonzero(~ok[:8]):
        s = res.status_step[i]
        assert (res.trajectories[i, s:] == res.final[i]).all()
    assert np.all(res.max_tilt <= np.maximum(0.5, np.max(np.abs(res.final[:, 6:8]), axis=1)) + 1e-15)


def test_all_runs_diverged_gives_nan_statistics_without_warnings(tmp_path):
    x0 = np.zeros((5, 12))
    x0[:, 7] = 1.0
    res = qr.MonteCarlo(F450, steps=10, samples={"x0": x0}, envelope=qr.Envelope(max_tilt=0.5)).run()
    assert (res.count == 0).all() and (res.status == "diverged").all() and (res.status_step == 0).all()
    assert np.isnan(res.mean).all() and np.isnan(res.std).all() and np.isnan(res.min).all()
    np.testing.assert_array_equal(res.final, x0)
    assert res.metrics["active_at_end"] == 0 and res.metrics["settled_fraction"] == 0
    assert "5 runs" in res.summary()
    res.save(tmp_path / "dead.npz")  # NaN statistics and metrics survive the file
    back = qr.MonteCarloResult.load(tmp_path / "dead.npz")
    assert_same_result(back, res)
    assert math.isnan(back.metrics["final_position_rms"])


def test_keep_final_false_keeps_the_statistics():
    mc = noisy_study(2100)
    a, b = mc.run(keep=3), mc.run(keep=3, keep_final=False)
    assert b.final is None and b.status is None and b.samples == {}
    assert_same_result(a, b, ("mean", "std", "min", "max", "count", "trajectories", "t"), samples=False)
    assert a.metrics == b.metrics


N_MOM = 40_000


def _se_check(est, want, se, what, k=5.0):
    assert abs(est - want) < k * se, f"{what}: {est} vs {want} (± {k} × {se})"


@pytest.fixture(scope="module")
def uniform_draws():
    w = dict(mass=0.2, inertia=0.3, arm=0.1, yaw_coeff=0.15, max_rotor_force=0.25)
    mean = np.arange(12) * 0.01
    std = np.array([0.5, 0.0, 0.2, 0.1, 0.0, 0.3, 0.05, 0.05, 0.0, 1.0, 2.0, 0.0])
    res = qr.MonteCarlo(CF, steps=1, runs=N_MOM, seed=2024, dispersion=qr.Dispersion(**w),
                        initial=qr.InitialState(mean=mean, std=std)).run(keep=0)
    return w, mean, std, res


def _nominals(p):
    return dict(mass=[p.mass], inertia=list(p.inertia), arm=[p.arm], yaw_coeff=[p.yaw_coeff],
                max_rotor_force=[p.max_rotor_force])


def test_uniform_dispersion_moments(uniform_draws):
    w, _, _, res = uniform_draws
    n = N_MOM
    for key, nominals in _nominals(CF).items():
        v = np.asarray(res.samples[key]).reshape(n, -1)
        for j, nom in enumerate(nominals):
            x = v[:, j]
            sd = nom * w[key] / math.sqrt(3)
            _se_check(x.mean(), nom, sd / math.sqrt(n), f"{key}[{j}] mean")
            # sd of the sample std of a uniform: sd · sqrt((kurtosis − 1) / 4n), kurtosis 9/5
            _se_check(x.std(), sd, sd * math.sqrt(0.8 / (4 * n)), f"{key}[{j}] std")
            assert nom * (1 - w[key]) <= x.min() and x.max() <= nom * (1 + w[key])
            assert x.min() < nom * (1 - 0.99 * w[key]) and x.max() > nom * (1 + 0.99 * w[key])
    # Ix, Iy, Iz independent; mass independent of the inertia
    c = np.corrcoef(np.column_stack([res.samples["inertia"], res.samples["mass"]]).T)
    assert np.max(np.abs(c - np.eye(4))) < 5 / math.sqrt(n)


def test_initial_state_moments(uniform_draws):
    _, mean, std, res = uniform_draws
    n = N_MOM
    x0 = res.samples["x0"]
    for j in range(12):
        if std[j] == 0:
            assert (x0[:, j] == mean[j]).all()
            continue
        _se_check(x0[:, j].mean(), mean[j], std[j] / math.sqrt(n), f"x0[{j}] mean")
        _se_check(x0[:, j].std(), std[j], std[j] / math.sqrt(2 * n), f"x0[{j}] std")
    z = (x0[:, std > 0] - mean[std > 0]) / std[std > 0]
    c = np.corrcoef(z.T)
    assert np.max(np.abs(c - np.eye(c.shape[0]))) < 5 / math.sqrt(n)
    # normal: kurtosis 3
    kurt = np.mean(z**4, axis=0) / np.mean(z**2, axis=0) ** 2
    assert np.all(np.abs(kurt - 3) < 5 * math.sqrt(24 / n))


def test_normal_dispersion_moments():
    n = N_MOM
    s = dict(mass=0.1, inertia=0.05, arm=0.08, yaw_coeff=0.12, max_rotor_force=0.07)
    res = qr.MonteCarlo(CF, steps=1, runs=n, seed=99, dispersion=qr.Dispersion(kind="normal", **s)).run(keep=0)
    for key, nominals in _nominals(CF).items():
        v = np.asarray(res.samples[key]).reshape(n, -1)
        for j, nom in enumerate(nominals):
            x = v[:, j]
            sd = nom * s[key]
            _se_check(x.mean(), nom, sd / math.sqrt(n), f"{key}[{j}] mean")
            _se_check(x.std(), sd, sd / math.sqrt(2 * n), f"{key}[{j}] std")
            z = (x - nom) / sd
            assert abs(np.mean(z**4) / np.mean(z**2) ** 2 - 3) < 5 * math.sqrt(24 / n)
    # wide normal: redrawn while ≤ 0, so every value is physical
    wide = qr.MonteCarlo(F450, steps=1, runs=n, seed=5, dispersion=qr.Dispersion(mass=0.45, inertia=0.45,
                                                                                kind="normal")).run(keep=0)
    assert wide.samples["mass"].min() > 0 and wide.samples["inertia"].min() > 0
    assert wide.samples["mass"].min() < 0.1 * F450.mass  # the lower tail is really reached


def test_no_dispersion_means_nominal_samples():
    res = qr.MonteCarlo(F450, steps=3, runs=7, seed=1).run(keep=0)
    np.testing.assert_array_equal(res.samples["mass"], F450.mass)
    np.testing.assert_array_equal(res.samples["inertia"], np.tile(F450.inertia, (7, 1)))
    np.testing.assert_array_equal(res.samples["arm"], F450.arm)
    np.testing.assert_array_equal(res.samples["yaw_coeff"], F450.yaw_coeff)
    assert np.isinf(res.samples["max_rotor_force"]).all()  # f450: no limit
    np.testing.assert_array_equal(res.samples["x0"], 0)
    # partial samples: given keys used, the others drawn as usual
    part = qr.MonteCarlo(F450, steps=3, seed=1, samples={"mass": np.full(7, 0.5)},
                         dispersion=qr.Dispersion(inertia=0.1)).run(keep=0)
    np.testing.assert_array_equal(part.samples["mass"], 0.5)
    assert len(np.unique(part.samples["inertia"])) == 21


# ---------------------------------------------------------------------------- kept runs


@pytest.mark.parametrize("plant", ["nonlinear", "linear"])
def test_kept_runs_equal_closed_loop(plant):
    """No disturbance: the kept run i is the closed loop of its sampled vehicle and start."""
    mc = qr.MonteCarlo(CF, plant=plant, steps=200, runs=1500, seed=8, control_every=2,
                       reference=(0.1, 0.0, -0.2, 0.0),
                       dispersion=qr.Dispersion(mass=0.1, inertia=0.1, arm=0.05, yaw_coeff=0.05, max_rotor_force=0.1),
                       initial=qr.InitialState(std=SPREAD))
    k = 12
    res = mc.run(keep=k, threads=2)
    assert res.trajectories.shape == (k, 201, 12)
    s = res.samples
    p_true = {key: s[key][:k] for key in ("mass", "inertia", "arm", "yaw_coeff", "max_rotor_force")}
    cl = qr.closed_loop(CF, mc.K, plant=plant, x0=s["x0"][:k], reference=(0.1, 0.0, -0.2, 0.0), dt=mc.dt,
                        steps=mc.steps, control_every=2, p_true=p_true, envelope=mc.envelope)
    rel_close(res.trajectories, cl.x, 1e-12)
    np.testing.assert_array_equal(res.status[:k], cl.status)
    np.testing.assert_array_equal(res.saturated_steps[:k], cl.saturated_steps)
    assert res.saturated_steps[:k].any()
    np.testing.assert_array_equal(res.trajectories[:, -1], res.final[:k])
    np.testing.assert_array_equal(res.trajectories[:, 0], s["x0"][:k])


def test_keep_larger_than_runs_and_zero():
    mc = noisy_study(10, steps=20)
    r = mc.run(keep=16)
    assert r.trajectories.shape == (10, 21, 12)
    np.testing.assert_array_equal(r.trajectories[:, -1], r.final)
    assert mc.run(keep=0).trajectories.shape == (0, 21, 12)


def test_keep_across_chunks():
    """More kept runs than a statistics block: the kept runs span chunks, for any chunking."""
    mc = noisy_study(3500, steps=20)
    a = mc.run(keep=1500, chunk_runs=1000, threads=2)
    b = mc.run(keep=1500, chunk_runs=3000, threads=1)
    assert a.trajectories.shape == (1500, 21, 12)
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    np.testing.assert_array_equal(a.trajectories[:, -1], a.final[:1500])
    np.testing.assert_array_equal(a.trajectories[:, 0], a.samples["x0"][:1500])


def test_progress_bar(capsys):
    mc = noisy_study(2500, steps=10)
    quiet = mc.run(keep=2)
    shown = mc.run(keep=2, progress=True)
    assert_same_result(shown, quiet)
    err = capsys.readouterr().err
    assert "quadrs montecarlo" in err and "100%" in err and "2.50k" in err


# ---------------------------------------------------------------------------- files


@pytest.mark.parametrize("with_samples", [False, True])
def test_save_load_round_trip_and_rerun(tmp_path, with_samples):
    if with_samples:
        x0 = np.zeros((1200, 12))
        x0[:, 7] = np.linspace(-0.7, 0.7, 1200)  # some out of Envelope(max_tilt=0.6) from the start
        mc = qr.MonteCarlo(CF, steps=40, seed=4, samples={"x0": x0, "mass": np.linspace(0.025, 0.03, 1200)},
                           dispersion=qr.Dispersion(inertia=0.1), disturbance=qr.Disturbance(force_std=1e-3),
                           envelope=qr.Envelope(max_tilt=0.6, max_position=np.inf), reference=np.zeros((40, 4)))
    else:
        mc = noisy_study(1200, steps=40, envelope=qr.Envelope(max_position=np.inf))
    res = mc.run(keep=4)
    path = tmp_path / "mc.npz"
    res.save(path)
    with np.load(path, allow_pickle=False) as z:  # a plain npz, no pickles
        assert {"final", "mean", "std", "count", "trajectories", "meta"} <= set(z.files)
        meta = json.loads(str(z["meta"]))
        assert meta["quadrs_version"] == qr.__version__
    back = qr.MonteCarloResult.load(path)
    assert_same_result(back, res, meta=True)
    assert back.config == res.config
    # the study re-runs from the result (and from the file), bit for bit
    again = qr.MonteCarlo.from_result(res).run(keep=4)
    assert_same_result(again, res, meta=True)
    assert_same_result(qr.MonteCarlo.from_result(back).run(keep=4, threads=1, chunk_runs=1000), res, meta=True)
    assert qr.MonteCarlo.from_config(mc.config(), mc.samples).config() == mc.config()
    if with_samples:
        assert res.config["samples"] == ["mass", "x0"]
        assert (res.status[:10] == "diverged").all()


def test_load_rejects_other_files(tmp_path):
    np.savez(tmp_path / "x.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match=r"^path: .*x\.npz: not a quadrs Monte Carlo result"):
        qr.MonteCarloResult.load(tmp_path / "x.npz")
    np.savez(tmp_path / "obj.npz", meta=np.array([{"a": 1}], dtype=object))
    with pytest.raises(ValueError, match=r"^path: .*obj\.npz: .*pickles are never loaded"):
        qr.MonteCarloResult.load(tmp_path / "obj.npz")


# ---------------------------------------------------------------------------- plot, summary


def test_plot_and_summary(tmp_path):
    pytest.importorskip("matplotlib")
    res = noisy_study(2345, steps=50).run(keep=4)
    out = tmp_path / "mc.png"
    res.plot(out)
    data = out.read_bytes()
    assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"
    s = res.summary()
    assert "2,345 runs" in s and "50 steps" in s and "nonlinear" in s and "seed 11" in s
    for name in ("settled", "diverged", "max tilt", "saturation", "final position RMS", "theta"):
        assert name in s
    assert f"{res.mean[-1, 0]:.4g}" in s


# ---------------------------------------------------------------------------- Ctrl-C

CHILD = textwrap.dedent("""
    import signal, sys, threading, time
    import quadrs as qr
    mc = qr.MonteCarlo(qr.QuadParams.preset("f450"), runs=1_000_000, steps=1000, seed=1,
                       dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
                       initial=qr.InitialState(std=[0.5] * 3 + [0] * 3 + [0.2] * 3 + [0] * 3))
    got = {}
    def on_sigint(sig, frame):
        got["t"] = time.perf_counter()
        signal.default_int_handler(sig, frame)
    signal.signal(signal.SIGINT, on_sigint)
    print("started", flush=True)
    try:
        mc.run(threads=2)
    except KeyboardInterrupt:
        alive = [t.name for t in threading.enumerate() if t.name.startswith("quadrs")]
        print(f"stopped after {time.perf_counter() - got['t']:.4f} s, threads {alive}", file=sys.stderr, flush=True)
        raise
    print("finished", flush=True)
""")


@pytest.mark.slow
def test_ctrl_c_stops_a_long_study_quickly():
    proc = subprocess.Popen([sys.executable, "-c", CHILD], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    watchdog = threading.Timer(120, proc.kill)
    watchdog.start()
    try:
        line = proc.stdout.readline()
        assert line.strip() == "started", (line, proc.stderr.read() if proc.poll() is not None else "")
        time.sleep(1.0)  # well inside the run: the first chunks are in flight
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
            pytest.fail(f"the study did not stop within 10 s of SIGINT; stderr:\n{err}")
        elapsed = time.monotonic() - t0
    finally:
        watchdog.cancel()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode != 0
    assert "KeyboardInterrupt" in err and "finished" not in out
    assert "threads []" in err, err
    stopped = float(err.split("stopped after ")[1].split(" s")[0])
    assert stopped < 0.5, err  # the issue: within 0.5 s
    assert elapsed < 3.0, (elapsed, err)


@pytest.mark.slow
def test_interrupt_in_process_leaves_nothing_running():
    """KeyboardInterrupt in the main thread (as Ctrl-C): the worker stops, no CPU is burnt
    afterwards, and the next study runs normally (the cancel flag does not leak)."""
    small = noisy_study(1500, steps=30)
    before = small.run(keep=2)
    big = qr.MonteCarlo(F450, runs=1_000_000, steps=1000, seed=2, dispersion=qr.Dispersion(mass=0.1),
                        initial=qr.InitialState(std=SPREAD))
    # A process started in the background by a non-interactive shell (as CI may be) inherits
    # SIGINT ignored, and then Python installs no handler that interrupt_main could trigger:
    # install the default one for this test, as an interactive session has it.
    old_handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    timer = threading.Timer(0.4, _thread.interrupt_main)
    try:
        timer.start()
        t0 = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            big.run(threads=2, keep_final=False)
        assert time.monotonic() - t0 < 0.4 + 0.5 + 0.5
        timer.join()
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, old_handler)
    assert not [t for t in threading.enumerate() if t.name.startswith("quadrs")]
    cpu = time.process_time()
    time.sleep(0.5)
    assert time.process_time() - cpu < 0.2  # no worker still flying runs
    assert_same_result(small.run(keep=2), before)


# ---------------------------------------------------------------------------- bad inputs


def _mc(**kw):
    kw.setdefault("runs", 4)
    return qr.MonteCarlo(F450, steps=kw.pop("steps", 5), **kw)


def _samples(**over):
    s = {"mass": np.full(4, 0.5), "inertia": np.full((4, 3), 5e-3), "x0": np.zeros((4, 12))}
    s.update(over)
    return s


# (call, exception, the argument the message starts with, as a regular expression)
BAD = [
    (lambda: _mc(runs=-1), ValueError, "runs"),
    (lambda: _mc(runs=0), ValueError, "runs"),
    (lambda: _mc(runs=2.5), TypeError, "runs"),
    (lambda: _mc(runs=True), TypeError, "runs"),
    (lambda: _mc(runs=None), ValueError, "runs"),
    (lambda: _mc(steps=0), ValueError, "steps"),
    (lambda: _mc(steps=-3), ValueError, "steps"),
    (lambda: qr.Dispersion(mass=1.0), ValueError, r"dispersion\.mass"),
    (lambda: qr.Dispersion(mass=1.5), ValueError, r"dispersion\.mass"),
    (lambda: qr.Dispersion(inertia=0.5, kind="normal"), ValueError, r"dispersion\.inertia"),
    (lambda: qr.Dispersion(arm=-0.1), ValueError, r"dispersion\.arm"),
    (lambda: qr.Dispersion(yaw_coeff=float("nan")), ValueError, r"dispersion\.yaw_coeff"),
    (lambda: qr.Dispersion(mass="big"), TypeError, r"dispersion\.mass"),
    (lambda: qr.Dispersion(kind="triangular"), ValueError, "kind"),
    (lambda: _mc(samples={"mass": np.ones((4, 1))}, runs=None), ValueError, r"samples\['mass'\]"),
    (lambda: _mc(samples={"inertia": np.ones((4, 2))}, runs=None), ValueError, r"samples\['inertia'\]"),
    (lambda: _mc(samples={"inertia": np.ones(12)}, runs=None), ValueError, r"samples\['inertia'\]"),
    (lambda: _mc(samples={"x0": np.zeros((4, 11))}, runs=None), ValueError, r"samples\['x0'\]"),
    (lambda: _mc(samples={"x0": np.zeros(12)}, runs=None), ValueError, r"samples\['x0'\]"),
    (lambda: _mc(samples={"masses": np.ones(4)}, runs=None), ValueError, r"samples\['masses'\]"),
    (lambda: _mc(samples={"g": np.ones(4)}, runs=None), ValueError, r"samples\['g'\]"),
    (lambda: _mc(samples=_samples(mass=np.array([0.5, np.nan, 0.5, 0.5])), runs=None), ValueError,
     r"samples\['mass'\]"),
    (lambda: _mc(samples=_samples(x0=np.full((4, 12), np.inf)), runs=None), ValueError, r"samples\['x0'\]"),
    (lambda: _mc(samples={"max_rotor_force": np.array([1.0, np.nan, 1, 1])}, runs=None), ValueError,
     r"samples\['max_rotor_force'\]"),
    (lambda: _mc(samples=_samples(mass=np.array([0.5, 0.0, 0.5, 0.5])), runs=None), ValueError, r"samples\['mass'\]"),
    (lambda: _mc(samples=_samples(inertia=-np.ones((4, 3))), runs=None), ValueError, r"samples\['inertia'\]"),
    (lambda: _mc(samples={"arm": np.array([0.2, -0.2, 0.2, 0.2])}, runs=None), ValueError, r"samples\['arm'\]"),
    (lambda: _mc(samples=_samples(x0=np.zeros((5, 12))), runs=None), ValueError, "samples"),
    (lambda: _mc(samples=_samples(), runs=3), ValueError, "samples"),
    (lambda: _mc(samples={"mass": ["a"] * 4}, runs=None), TypeError, r"samples\['mass'\]"),
    (lambda: _mc(samples=[1, 2], runs=None), TypeError, "samples"),
    (lambda: _mc(seed=-1), ValueError, "seed"),
    (lambda: _mc(seed=2**64), ValueError, "seed"),
    (lambda: _mc(seed=1.0), ValueError, "seed"),
    (lambda: _mc(seed="7"), ValueError, "seed"),
    (lambda: _mc(dt=0.0), ValueError, "dt"),
    (lambda: _mc(dt=-2e-3), ValueError, "dt"),
    (lambda: _mc(dt=float("inf")), ValueError, "dt"),
    (lambda: _mc(plant="quadratic"), ValueError, "plant"),
    (lambda: _mc(controller=np.zeros((12, 4))), ValueError, "controller"),
    (lambda: _mc(controller=np.zeros((4, 13))), ValueError, "controller"),
    (lambda: _mc(controller=np.zeros(48)), ValueError, "controller"),
    (lambda: _mc(controller=np.full((4, 12), np.nan)), ValueError, "controller"),
    (lambda: _mc(dispersion=qr.Dispersion(max_rotor_force=0.1)), ValueError, r"dispersion\.max_rotor_force"),
    (lambda: _mc(dispersion={"mass": 0.1}), TypeError, "dispersion"),
    (lambda: qr.InitialState(std=[-0.1] + [0.0] * 11), ValueError, r"initial\.std"),
    (lambda: qr.InitialState(std=[0.1] * 11), ValueError, r"initial\.std"),
    (lambda: qr.InitialState(std=[[0.1] * 12]), ValueError, r"initial\.std"),
    (lambda: qr.InitialState(std=[np.nan] * 12), ValueError, r"initial\.std"),
    (lambda: qr.InitialState(mean=[0.0] * 13), ValueError, r"initial\.mean"),
    (lambda: _mc(initial=np.zeros(12)), TypeError, "initial"),
    (lambda: qr.Disturbance(force_std=-1.0), ValueError, r"disturbance\.force_std"),
    (lambda: qr.Disturbance(torque_std=float("nan")), ValueError, r"disturbance\.torque_std"),
    (lambda: _mc(envelope=qr.Envelope(max_tilt=0.0)), ValueError, "max_tilt"),
    (lambda: _mc(reference=np.zeros(5)), ValueError, "reference"),
    (lambda: _mc(reference=np.zeros((4, 4))), ValueError, "reference"),
    (lambda: _mc(control_every=0), ValueError, "control_every"),
    (lambda: qr.MonteCarlo("f450", runs=4), TypeError, "params"),
    (lambda: _mc().run(keep=-1), ValueError, "keep"),
    (lambda: _mc().run(threads=0), ValueError, "threads"),
    (lambda: _mc().run(chunk_runs=0), ValueError, "chunk_runs"),
    (lambda: _mc().chunk(500, 4), ValueError, "start"),
]


@pytest.mark.parametrize("make, exc, arg", BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_bad_inputs_give_clear_errors(make, exc, arg):
    with pytest.raises(exc, match=rf"^{arg}: "):
        make()


def test_impossible_sizes_fail_before_allocating():
    with pytest.raises(MemoryError):
        qr.MonteCarlo(F450, runs=10**13, steps=10).run(keep=0)
    with pytest.raises(MemoryError):
        qr.MonteCarlo(F450, runs=4, steps=10**13).run(keep=4)


def test_the_rust_study_names_an_unknown_sample_key():
    # bypass MonteCarlo's own checks: the Rust study validates its samples too
    from quadrs.mc_engine import core_study

    with pytest.raises(ValueError, match=r"^samples\['masses'\]: unknown key"):
        core_study(_mc().config(), {"masses": np.ones(4)})
