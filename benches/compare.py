"""Benchmarks of quadrs against the NumPy reference (and scipy), printed as one table.

    python benches/compare.py            # the full workloads of the issues
    python benches/compare.py --quick    # smaller sizes, for a smoke run

Each row: workload, quadrs time, baseline time, speed-up, quadrs rate (state steps per second).
The workloads are those named in the issues (W1–W3 of "Core"; nonlinear, closed loop and Monte
Carlo ones are added by their issues). Times are the best of a few repeats (the baselines, which
take seconds, run fewer times).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

import numpy as np
import quadrs as qr
import scipy.signal
from quadrs import reference as ref
from quadrs.reference import tracking as ref_tracking
from quadrs.reference import trajectory as ref_trajectory


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def paired(fn_q, fn_b, reps, scale=1.0):
    """Best-of-``reps`` times of quadrs (``fn_q``) and of the baseline (``fn_b``, its time
    multiplied by ``scale``), measured alternately: the host is shared and its speed drifts, so
    both sides are sampled in the same periods."""
    tq, tb = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn_b()
        tb.append((time.perf_counter() - t0) * scale)
        t0 = time.perf_counter()
        fn_q()
        tq.append(time.perf_counter() - t0)
    return min(tq), min(tb)


def _spin(seconds, out):
    n, t_end = 0, time.perf_counter() + seconds
    while time.perf_counter() < t_end:
        for _ in range(10_000):
            pass
        n += 1
    out.put(n)


def parallel_ceiling(seconds):
    """Throughput of 2 concurrent CPU-bound processes over 1, sustained for ``seconds``: the
    most that 1 -> 2 threads can give on this machine (below 2 when the host steals time)."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_spin, args=(seconds, q))
    p.start()
    one = q.get()
    p.join()
    ps = [ctx.Process(target=_spin, args=(seconds, q)) for _ in range(2)]
    for p in ps:
        p.start()
    two = q.get() + q.get()
    for p in ps:
        p.join()
    return two / one


def machine():
    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} logical cores, {platform.system()} {platform.machine()}, Python {platform.python_version()}, numpy {np.__version__}"


ROWS = []


def row(name, t_rust, t_base, base_name, steps):
    ROWS.append((name, t_rust, t_base, base_name, steps))
    speed = t_base / t_rust if t_base else float("nan")
    print(f"{name:<46} {t_rust * 1e3:>10.2f} ms {t_base * 1e3:>11.1f} ms  {base_name:<22} {speed:>8.1f}x  {steps / t_rust:>10.3g} steps/s",
          flush=True)


_PEAK = """
def _status(key):
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key):
                return int(line.split()[1]) / 1024
def reset_peak():
    with open("/proc/self/clear_refs", "w") as f:  # resets VmHWM (the peak RSS) on Linux
        f.write("5")
"""


def _peak_rss(setup, call):
    """(RSS before the call, peak RSS during it) in MiB, in a fresh process (Linux)."""
    code = _PEAK + setup + "\nreset_peak()\nbefore = _status('VmRSS')\n" + call + "\nprint(before, _status('VmHWM'))\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    return float(out[0]), float(out[1])


def peak_rss_w3(runs, steps):
    setup = f"""
import numpy as np, quadrs as qr
d = qr.model_6dof(qr.QuadParams.preset("f450")).discretize(2e-3)
X0 = np.random.default_rng(0).normal(size=({runs}, 12))
Acl = qr.StateSpace(d.A * 0.999, np.zeros((12, 0)), dt=2e-3)
Acl.propagate(None, X0[:10], steps=2)
"""
    return _peak_rss(setup, f"Acl.propagate(None, X0, steps={steps})")


def core(quick):
    p = qr.QuadParams.preset("f450")
    s6 = qr.model_6dof(p)
    rng = np.random.default_rng(1)
    T = 100_000 if quick else 1_000_000
    u = rng.normal(scale=1e-3, size=(T, 4))
    x0 = np.zeros(12)
    d = s6.discretize(1e-3)

    # W1: one discrete run, all states.
    t_rust = best(lambda: d.simulate(u, x0), 5)
    sub = min(T, 200_000)
    t_ref, _ = _ref_time(lambda k: ref.dsim(d.A, d.B, u[:k], x0), T, sub)
    row(f"W1 discrete 6DOF, T={T:,}, all states", t_rust, t_ref, "NumPy reference loop", T)
    t_dlsim, _ = _ref_time(lambda k: scipy.signal.dlsim((d.A, d.B, d.C, d.D, d.dt), u[:k], x0=x0), T, sub)
    row(f"W1 discrete 6DOF, T={T:,}, all states", t_rust, t_dlsim, "scipy.signal.dlsim", T)

    # W2: one RK4 run, all states.
    t_rust = best(lambda: s6.simulate(u, x0, dt=1e-3, method="rk4"), 5)
    t_ref, _ = _ref_time(lambda k: ref.rk4(s6.A, s6.B, u[:k], x0, 1e-3), T, min(T, 50_000))
    row(f"W2 RK4 6DOF, T={T:,}, all states", t_rust, t_ref, "NumPy reference RK4", T)

    # W3: closed-loop batch, final states only.
    dd = s6.discretize(2e-3)
    Q = np.diag([1, 1, 1, 0.1, 0.1, 0.1, 1, 1, 1, 0.1, 0.1, 0.1])
    R = np.eye(4)
    S = scipy.linalg.solve_discrete_are(dd.A, dd.B, Q, R)
    K = np.linalg.solve(R + dd.B.T @ S @ dd.B, dd.B.T @ S @ dd.A)
    Acl = dd.A - dd.B @ K
    cl = qr.StateSpace(Acl, np.zeros((12, 0)), dt=2e-3)
    steps = 1000
    sizes = [100, 1_000, 10_000, 100_000] + ([] if quick else [1_000_000])
    for N in sizes:
        X0 = rng.normal(size=(N, 12))
        reps = 5 if N <= 100_000 else 2
        t1 = best(lambda: cl.propagate(None, X0, steps=steps, threads=1), reps)
        t2 = best(lambda: cl.propagate(None, X0, steps=steps, threads=2), reps)
        if N >= 100_000:
            t_np, _ = _ref_time(lambda k: ref.propagate_batch_closed(Acl, X0, k), steps, 100)
        else:
            t_np = best(lambda: ref.propagate_batch_closed(Acl, X0, steps), 3)
        row(f"W3 closed loop N={N:,} T={steps} final, 2 threads", t2, t_np, "NumPy X @ Acl.T", N * steps)
        row(f"W3 closed loop N={N:,} T={steps} final, 1 thread", t1, t_np, "NumPy X @ Acl.T", N * steps)
    before, peak = peak_rss_w3(100_000, steps)
    print(f"W3 N=100,000 T=1000: RSS {before:.1f} MiB before the call, peak {peak:.1f} MiB during it "
          f"(x0 and the result are 9.2 MiB each; O(N T n) would be {100_000 * 1001 * 12 * 8 / 2**30:.1f} GiB)")


def _gain(p, dt):
    Q, R = qr.default_weights(p)
    return qr.dlqr(qr.model_6dof(p).discretize(dt), Q, R)[0]


def _ref_time(fn, steps, sub_steps):
    """Time a NumPy baseline on ``sub_steps`` of ``steps`` and scale linearly (its cost per step
    is constant); returns (seconds for all steps, note)."""
    if sub_steps >= steps:
        return best(lambda: fn(steps), 1), ""
    t = best(lambda: fn(sub_steps), 1)
    return t * steps / sub_steps, f" (timed on {sub_steps} steps, scaled)"


def nonlinear(quick):
    p = qr.QuadParams.preset("f450")
    nl = qr.NonlinearQuad(p)
    rng = np.random.default_rng(2)
    T, dt = 1000, 2e-3
    for N in ([1_000, 10_000] if quick else [1_000, 10_000, 100_000]):
        X0 = rng.normal(scale=0.1, size=(N, 12))
        F = np.full((T, 4), p.hover_force) * (1 + 0.01 * rng.normal(size=(T, 4)))
        reps = 5 if N <= 10_000 else 2
        sub = 100 if N >= 10_000 else T
        base = lambda: ref.nl_propagate(p, F[:sub], X0, dt)
        t2, t_np = paired(lambda: nl.propagate(F, X0, dt=dt, threads=2), base, reps, T / sub)
        t1, t_np1 = paired(lambda: nl.propagate(F, X0, dt=dt, threads=1), base, reps, T / sub)
        row(f"NL RK4 N={N:,} T={T} final, 2 threads", t2, t_np, "NumPy vectorized", N * T)
        row(f"NL RK4 N={N:,} T={T} final, 1 thread", t1, t_np1, "NumPy vectorized", N * T)


def closedloop(quick):
    p = qr.QuadParams.preset("crazyflie")  # has a rotor limit: saturation is on
    K = _gain(p, 2e-3)
    rng = np.random.default_rng(3)
    T, dt = 1000, 2e-3
    for N in ([10_000] if quick else [1_000, 10_000, 100_000]):
        X0 = np.zeros((N, 12))
        X0[:, 0:3] = rng.normal(scale=0.3, size=(N, 3))
        X0[:, 6:9] = rng.normal(scale=0.2, size=(N, 3))
        reps = 5 if N <= 10_000 else 2
        sub = 100 if N >= 10_000 else T
        base = lambda: ref.closed_loop_final(p, K, X0, np.zeros(4), dt, sub)
        fly = lambda th: (lambda: qr.closed_loop(p, K, x0=X0, dt=dt, steps=T, full=False, threads=th))
        t2, t_np = paired(fly(2), base, reps, T / sub)
        t1, t_np1 = paired(fly(1), base, reps, T / sub)
        row(f"CL nonlinear+sat N={N:,} T={T} final, 2 thr", t2, t_np, "NumPy vectorized", N * T)
        row(f"CL nonlinear+sat N={N:,} T={T} final, 1 thr", t1, t_np1, "NumPy vectorized", N * T)


def montecarlo(quick):
    p = qr.QuadParams.preset("f450")
    T, dt = 1000, 2e-3
    Ns = [10_000] if quick else [10_000, 100_000]
    std = [0.5] * 3 + [0.0] * 3 + [0.2] * 3 + [0.0] * 3
    for plant in ("nonlinear", "linear"):
        for N in Ns:
            mc = qr.MonteCarlo(p, plant=plant, dt=dt, steps=T, runs=N, seed=7,
                               dispersion=qr.Dispersion(mass=0.1, inertia=0.1), initial=qr.InitialState(std=std))
            res = mc.run(keep=0)
            samples = {k: v for k, v in res.samples.items() if k != "max_rotor_force"}
            base = lambda: ref.montecarlo(p, mc.K, samples, np.zeros(4), dt, 50, plant=plant)
            # each repeat: the baseline, then 2 threads, then 1 thread (best of the repeats)
            tb, t2s, t1s = [], [], []
            for _ in range(3):
                t_2, t_b = paired(lambda: mc.run(threads=2, keep=0), base, 1, T / 50)
                t1s.append(best(lambda: mc.run(threads=1, keep=0), 1))
                tb.append(t_b)
                t2s.append(t_2)
            t2, t1, t_np = min(t2s), min(t1s), min(tb)
            row(f"MC {plant} N={N:,} T={T}, 2 threads", t2, t_np, "NumPy reference MC", N * T)
            row(f"MC {plant} N={N:,} T={T}, 1 thread", t1, t_np, "NumPy reference MC", N * T)
            ceiling = parallel_ceiling(t2)
            print(f"   threads 1 -> 2 speed-up: {t1 / t2:.2f}x; this machine's ceiling for {t2:.1f} s of "
                  f"2-core load (two CPU-bound processes over one): {ceiling:.2f}x")
    # Scaling with the number of steps (N = 10,000, nonlinear, 2 threads).
    for T2 in ([250, 2000] if not quick else [250]):
        mc = qr.MonteCarlo(p, dt=dt, steps=T2, runs=10_000, seed=7,
                           dispersion=qr.Dispersion(mass=0.1, inertia=0.1), initial=qr.InitialState(std=std))
        t2 = best(lambda: mc.run(threads=2, keep=0), 2)
        print(f"MC nonlinear N=10,000 T={T2:,}: {t2 * 1e3:.1f} ms, {10_000 * T2 / t2:.3g} run-steps/s")
    N = 100_000 if not quick else 10_000
    setup = f"""
import numpy as np, quadrs as qr
mc = qr.MonteCarlo(qr.QuadParams.preset("f450"), runs={N}, steps=1000, seed=7,
                   dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
                   initial=qr.InitialState(std=[0.5]*3+[0]*3+[0.2]*3+[0]*3))
"""
    before, peak = _peak_rss(setup, "mc.run(keep=16)")
    print(f"MC nonlinear N={N:,} T=1000 keep=16: RSS {before:.1f} MiB before the run, peak {peak:.1f} MiB during it "
          f"(O(N T 12) would be {N * 1001 * 12 * 8 / 2**30:.1f} GiB)")


# ---- issue 13: vehicle effects ------------------------------------------------------------


def effects(quick):
    """Monte Carlo with motors, drag and Dryden turbulence on vs the same study with the effects
    off (alternated), and vs the NumPy reference with the same effects (same wind series)."""
    T, dt = 1000, 2e-3
    N = 10_000 if quick else 100_000
    std = [0.5] * 3 + [0.0] * 3 + [0.2] * 3 + [0.0] * 3
    off = qr.QuadParams.preset("f450")
    on = qr.QuadParams.preset("f450", effects=True, motor_tau=0.02)
    wind = qr.Wind(mean=(5.0, 0.0, 0.0), turbulence=qr.Dryden(intensity="moderate"))
    kw = dict(dt=dt, steps=T, runs=N, seed=7, dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
              initial=qr.InitialState(std=std))
    mc_off = qr.MonteCarlo(off, **kw)
    mc_on = qr.MonteCarlo(on, controller=mc_off.K, wind=wind, **kw)
    for th in (2, 1):
        t_on, t_off = paired(lambda: mc_on.run(threads=th, keep=0), lambda: mc_off.run(threads=th, keep=0), 2)
        row(f"MC effects on N={N:,} T={T}, {th} thread{'s' if th > 1 else ''}", t_on, t_off,
            "same study, effects off", N * T)
    res = mc_on.run(keep=0)
    n_ref, sub = 2_000, 50
    samples = {k: v[:n_ref] for k, v in res.samples.items() if k not in ("max_rotor_force", "wind", "turbulence")}
    series = wind.series(dt, sub, n_ref)  # the reference flies a given wind series
    base = lambda: ref.montecarlo(on, mc_on.K, samples, np.zeros(4), dt, sub, wind=series)
    mc_small = qr.MonteCarlo(on, controller=mc_off.K, wind=wind, **{**kw, "runs": n_ref})
    for th in (2, 1):
        t_q, t_b = paired(lambda: mc_small.run(threads=th, keep=0), base, 2, T / sub)
        row(f"MC effects on N={n_ref:,} T={T}, {th} thread{'s' if th > 1 else ''}", t_q, t_b,
            "NumPy reference, same effects", n_ref * T)


# ---- issue 14: sensors and state estimation --------------------------------------------------


def estimation(quick):
    """LQG Monte Carlo (steady-state Kalman filter, current form, the paper's outputs) vs the same
    study with full-state feedback (alternated), and vs the NumPy reference loop with the same
    sensor normals."""
    T, dt = 1000, 2e-3
    N = 10_000 if quick else 100_000
    p = qr.QuadParams.preset("f450")
    std = [0.5] * 3 + [0.0] * 3 + [0.2] * 3 + [0.0] * 3
    Phi, Gamma, Qd = qr.period_model(p, dt, 1, 0.05, 5e-4)
    kf = qr.kalman((Phi, Gamma), Qd, G=np.eye(12), sensors=qr.Sensors(bias_std=0.01))
    kw = dict(dt=dt, steps=T, runs=N, seed=7, dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
              initial=qr.InitialState(std=std), disturbance=qr.Disturbance(force_std=0.05, torque_std=5e-4))
    mc_full = qr.MonteCarlo(p, **kw)
    mc_lqg = qr.MonteCarlo(p, controller=mc_full.K, estimator=kf, **kw)
    t_lqg, t_full = paired(lambda: mc_lqg.run(threads=2, keep=0), lambda: mc_full.run(threads=2, keep=0), 2)
    row(f"MC LQG (KF) N={N:,} T={T}, 2 threads", t_lqg, t_full, "same study, full state", N * T)
    # The workload is N = 10^5; N = 10^4 too (where the vectorized NumPy loop is cheaper
    # per run-step, its arrays fitting in cache). The reference is timed on `sub` steps, scaled.
    for n_ref, sub in sorted({(10_000, 50), (N, 50 if N <= 10_000 else 10)}):
        mc_small = mc_lqg if n_ref == N else qr.MonteCarlo(p, controller=mc_full.K, estimator=kf,
                                                           **{**kw, "runs": n_ref})
        res = mc_small.run(keep=0)
        x0 = res.samples["x0"]
        pt = dict(mass=res.samples["mass"], inertia=res.samples["inertia"], arm=res.samples["arm"],
                  yaw_coeff=res.samples["yaw_coeff"], layout=p.layout)
        s = kf.sensors
        sens = dict(rows=s.rows, noise=s.noise, bias=s.bias, bias_std=s.bias_std, every=s.every, delay=s.delay)
        filt = dict(form=kf.form, Phi=kf.Phi, Gamma=kf.Gamma, L=kf.L)
        q = ref.normals_needed(len(s.rows), sub, s.every)
        z = np.stack([qr._core.sensor_normals(7, i, q) for i in range(n_ref)])
        base = lambda: ref.lqg_closed_loop(p, mc_full.K, x0, np.zeros(12), dt, sub, "nonlinear", sens, filt, z,
                                           p_true=pt, xhat0=np.zeros(12))
        t_q, t_b = paired(lambda: mc_small.run(threads=2, keep=0), base, 2, T / sub)
        row(f"MC LQG (KF) N={n_ref:,} T={T}, 2 threads", t_q, t_b, "NumPy reference loop", n_ref * T)
    ekf_row(p, mc_full.K, kw, Qd)


def ekf_row(p, K, kw, Qd, N=10_000, sub=20):
    """EKF Monte Carlo (the extended Kalman filter on the rigid body) vs the NumPy reference's EKF
    loop with the same sensor normals (timed on ``sub`` steps and scaled, alternated)."""
    T, dt = kw["steps"], kw["dt"]
    ekf = qr.ExtendedKalmanFilter(p, qr.Sensors(bias_std=0.01), Qd, P0=np.diag([0.5**2] * 3 + [0.1**2] * 3
                                                                            + [0.2**2] * 3 + [0.1**2] * 3))
    mc = qr.MonteCarlo(p, controller=K, estimator=ekf, **{**kw, "runs": N})
    res = mc.run(keep=0)
    x0 = res.samples["x0"]
    pt = dict(mass=res.samples["mass"], inertia=res.samples["inertia"], arm=res.samples["arm"],
              yaw_coeff=res.samples["yaw_coeff"], layout=p.layout)
    s = ekf.sensors
    sens = dict(rows=s.rows, noise=s.noise, bias=s.bias, bias_std=s.bias_std, every=s.every, delay=s.delay)
    q = ref.normals_needed(len(s.rows), sub, s.every)
    z = np.stack([qr._core.sensor_normals(kw["seed"], i, q) for i in range(N)])
    filt = dict(Qd=ekf.Qd, P0=ekf.P0, R=ekf.R)
    base = lambda: ref.ekf_closed_loop(p, K, x0, np.zeros(12), dt, sub, sens, filt, z, p_true=pt,
                                       xhat0=np.zeros(12))
    t_q, t_b = paired(lambda: mc.run(threads=2, keep=0), base, 2, T / sub)
    row(f"MC EKF N={N:,} T={T}, 2 threads", t_q, t_b, "NumPy reference EKF loop", N * T)


# ---- issue 15: trajectory tracking -----------------------------------------------------------


def tracking(quick):
    """A Monte Carlo study tracking the figure-eight (flatness feed-forward at the stage times,
    per-run tracking metrics) vs the same study holding a setpoint (alternated); and the tracked
    closed loop against the NumPy reference's tracked loop."""
    T, dt = 2000, 2e-3
    N = 10_000 if quick else 100_000
    p = qr.QuadParams.preset("f450")
    path = qr.trajectory.Lissajous(amplitude=(2.0, 1.0, 0.0), period=5.0, duration=T * dt)
    kw = dict(dt=dt, steps=T, runs=N, seed=7, dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
              initial=qr.InitialState(std=[0.05] * 3 + [0.0] * 9),
              disturbance=qr.Disturbance(force_std=0.05, torque_std=5e-4))
    mc_set = qr.MonteCarlo(p, **kw)
    mc_trk = qr.MonteCarlo(p, reference=path, **kw)
    t_trk, t_set = paired(lambda: mc_trk.run(threads=2, keep=0), lambda: mc_set.run(threads=2, keep=0), 2)
    row(f"MC tracking figure-8 N={N:,} T={T}, 2 threads", t_trk, t_set, "same study, setpoint", N * T)
    n, sub = 1000, 200
    K = mc_set.K
    x0 = np.tile(path.feedforward(np.array([0.0]), p).state[0], (n, 1))
    rpath = ref_trajectory.Lissajous(amplitude=(2.0, 1.0, 0.0), period=5.0, duration=T * dt)
    base = lambda: ref_tracking.tracked_closed_loop(p, K, x0, rpath, dt, sub)
    t_q, t_b = paired(lambda: qr.closed_loop(p, K, reference=path, x0=x0, dt=dt, steps=T, full=False),
                      base, 2, T / sub)
    row(f"closed loop tracking N={n:,} T={T}, 2 threads", t_q, t_b, "NumPy reference loop", n * T)


# ---- issue 12: the paths users call (batches with inputs, small calls, one long run) --------


def _np_batch(A, B, X0, u, steps):
    """The vectorized NumPy loop a user writes: X @ A.T + u[k] @ B.T (u: (T, m) shared, (m,)
    constant or (N, T, m) per run)."""
    X, At, Bt = X0.copy(), A.T.copy(), B.T.copy()
    for k in range(steps):
        if u is None:
            X = X @ At
            continue
        uk = u if u.ndim == 1 else (u[k] if u.ndim == 2 else u[:, k])
        X = X @ At + uk @ Bt
    return X


def batches(quick):
    """Issue 12 item 1: propagate with shared, constant and per-run inputs, against the same
    system with no input columns and against the vectorized NumPy loop (alternated, best of 3;
    NumPy timed on 100 steps and scaled)."""
    p = qr.QuadParams.preset("f450")
    d = qr.model_6dof(p).discretize(1e-3)
    rng = np.random.default_rng(12)
    N, T = (20_000, 300) if quick else (100_000, 1000)
    Np = N // 10  # per-run inputs: N T m values (320 MB at N = 10^4, T = 1000)
    X0 = rng.normal(size=(N, 12))
    u = rng.normal(scale=1e-3, size=(T, 4))
    U = rng.normal(scale=1e-3, size=(Np, T, 4))
    K = qr.dlqr(d, *qr.default_weights(p))[0]
    Acl = d.A - d.B @ K
    dense1 = qr.StateSpace(Acl, d.B[:, :1].copy(), dt=1e-3)
    dense0 = qr.StateSpace(Acl, np.zeros((12, 0)), dt=1e-3)
    sparse0 = qr.StateSpace(d.A, np.zeros((12, 0)), dt=1e-3)
    sub = min(T, 100)
    cases = [
        ("f450 ZOH, no input (B 12x0)", N, lambda: sparse0.propagate(None, X0, steps=T),
         lambda: _np_batch(d.A, np.zeros((12, 0)), X0, None, sub), None),
        ("f450 ZOH, shared u (T, 4)", N, lambda: d.propagate(u, X0),
         lambda: _np_batch(d.A, d.B, X0, u, sub), "f450 ZOH, no input (B 12x0)"),
        ("f450 ZOH, constant u (4,)", N, lambda: d.propagate(u[0], X0, steps=T),
         lambda: _np_batch(d.A, d.B, X0, u[0], sub), "f450 ZOH, no input (B 12x0)"),
        ("f450 ZOH, no input", Np, lambda: sparse0.propagate(None, X0[:Np], steps=T),
         lambda: _np_batch(d.A, np.zeros((12, 0)), X0[:Np], None, sub), None),
        ("f450 ZOH, per-run u (N, T, 4)", Np, lambda: d.propagate(U, X0[:Np]),
         lambda: _np_batch(d.A, d.B, X0[:Np], U, sub), "f450 ZOH, no input"),
        ("dense Acl, no input (B 12x0)", N, lambda: dense0.propagate(None, X0, steps=T),
         lambda: _np_batch(Acl, np.zeros((12, 0)), X0, None, sub), None),
        ("dense Acl, B 12x1, u = zeros(1)", N, lambda: dense1.propagate(np.zeros(1), X0, steps=T),
         lambda: _np_batch(Acl, d.B[:, :1], X0, np.zeros(1), sub), "dense Acl, no input (B 12x0)"),
    ]
    calls = {}
    for name, runs, fq, fb, ref_name in cases:
        tq, tb = paired(fq, fb, 3, scale=T / sub)
        calls[name] = fq
        row(f"{name}, N={runs:,} T={T}", tq, tb, "NumPy X@A.T+u[k]@B.T", runs * T)
        if ref_name:
            # The ratio from the two quadrs calls alternated with each other: right after a NumPy
            # matrix product, OpenBLAS's threads still spin on the other core for a while, which
            # slows whichever call follows (short ones the most).
            tq, t0 = paired(fq, calls[ref_name], 5)
            print(f"   {runs * T / tq:.3g} run-steps/s = {t0 / tq:.2f}x the no-input path ({runs * T / t0:.3g}),"
                  " the two alternated")
    _per_run_bound(d, sparse0, U, X0[:Np], calls["f450 ZOH, per-run u (N, T, 4)"], calls["f450 ZOH, no input"])


def _read(U):
    """Read every value of U once (NumPy sums, one thread per core; they release the GIL)."""
    import threading

    parts = np.array_split(U.reshape(-1), os.cpu_count() or 1)
    threads = [threading.Thread(target=np.add.reduce, args=(p,)) for p in parts]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def _per_run_bound(d, sparse0, U, X0, f_per_run, f_none):
    """Per-run inputs are N T m values read once each: at large N memory bandwidth dominates the
    call. Prints, alternated with both paths, the time NumPy takes to sum U (a read of every
    value at the rate NumPy reaches, not a strict floor) and the ratio to the no-input path that
    reading alone at that rate would leave; then the ratio with U in cache (one chunk of 32 runs,
    1 MB)."""
    Np, T = U.shape[:2]
    t_read, t_u, t_0 = [], [], []
    for _ in range(5):
        for f, ts in ((lambda: _read(U), t_read), (f_per_run, t_u), (f_none, t_0)):
            t = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t)
    read, tu, t0 = min(t_read), min(t_u), min(t_0)
    print(f"   NumPy summing U ({U.nbytes / 1e6:.0f} MB, {os.cpu_count()} threads): {read * 1e3:.1f} ms"
          f" = {U.nbytes / read / 1e9:.1f} GB/s; quadrs per-run u {tu * 1e3:.1f} ms ({U.nbytes / tu / 1e9:.1f} GB/s),"
          f" no input {t0 * 1e3:.1f} ms: reading U alone at NumPy's rate would be {t0 / read:.2f}x the no-input path,"
          f" quadrs is {t0 / tu:.2f}x")
    n = 32
    Us, Xs = np.ascontiguousarray(U[:n]), X0[:n]
    calls = 20
    tq, t0 = paired(lambda: [d.propagate(Us, Xs) for _ in range(calls)],
                    lambda: [sparse0.propagate(None, Xs, steps=T) for _ in range(calls)], 7)
    print(f"   with U in cache (N={n}, T={T}, {Us.nbytes / 1e6:.0f} MB): per-run u {calls * n * T / tq:.3g} run-steps/s"
          f" = {t0 / tq:.2f}x the no-input path ({calls * n * T / t0:.3g})")


def _np_derivative(x, F, M, m, g, inertia):
    """The Newton-Euler derivative as a NumPy expression (rotor forces F)."""
    W = M @ F
    ph, th, ps = x[6:9]
    om = x[9:12]
    c, s = np.cos(x[6:9]), np.sin(x[6:9])
    R = np.array([[c[1] * c[2], s[0] * s[1] * c[2] - c[0] * s[2], c[0] * s[1] * c[2] + s[0] * s[2]],
                  [c[1] * s[2], s[0] * s[1] * s[2] + c[0] * c[2], c[0] * s[1] * s[2] - s[0] * c[2]],
                  [-s[1], s[0] * c[1], c[0] * c[1]]])
    acc = np.array([0.0, 0.0, g]) + R @ np.array([0.0, 0.0, -W[0]]) / m
    E = np.array([[1.0, s[0] * np.tan(th), c[0] * np.tan(th)], [0.0, c[0], -s[0]], [0.0, s[0] / c[1], c[0] / c[1]]])
    omd = (W[1:] - np.cross(om, inertia * om)) / inertia
    return np.concatenate([x[3:6], acc, E @ om, omd])


def small(quick):
    """Issue 12 item 2: per-call times of small calls against NumPy/scipy doing the same (best of
    7 alternated repeats of a few thousand calls)."""
    import scipy.linalg

    p = qr.QuadParams.preset("f450")
    s6 = qr.model_6dof(p)
    d = s6.discretize(1e-3)
    rng = np.random.default_rng(13)
    u, x0 = rng.normal(scale=1e-3, size=(10, 4)), np.zeros(12)
    A, B = d.A, d.B
    calls = 500 if quick else 3000

    def per_call(fn):
        def run():
            for _ in range(calls):
                fn()
        return run

    def np_loop():
        x = x0
        for k in range(10):
            x = A @ x + B @ u[k]
        return x

    nl = qr.NonlinearQuad(p)
    xs = np.zeros(12)
    xs[6:9] = 0.1
    F = np.full(4, p.hover_force)
    M, I = p.mixer(), np.array(p.inertia)
    blk = np.zeros((16, 16))
    blk[:12, :12], blk[:12, 12:] = s6.A, s6.B
    rows = [
        ("10-step d.simulate(u, x0)", lambda: d.simulate(u, x0), np_loop, "NumPy loop x = A@x + B@u"),
        ("10-step d.propagate(u, x0)", lambda: d.propagate(u, x0), np_loop, "NumPy loop x = A@x + B@u"),
        ("NonlinearQuad.derivative(x, F)", lambda: nl.derivative(xs, F),
         lambda: _np_derivative(xs, F, M, p.mass, p.g, I), "NumPy expression"),
        ("discretize(1e-3) (ZOH)", lambda: s6.discretize(1e-3),
         lambda: scipy.signal.cont2discrete((s6.A, s6.B, s6.C, s6.D), 1e-3), "scipy cont2discrete"),
        ("discretize(1e-3) (ZOH)", lambda: s6.discretize(1e-3), lambda: scipy.linalg.expm(blk * 1e-3),
         "scipy.linalg.expm 16x16"),
        ("model_6dof(p)", lambda: qr.model_6dof(p), lambda: ref.model_6dof(p), "NumPy reference"),
    ]
    for name, fq, fb, base in rows:
        fq(), fb()
        tq, tb = paired(per_call(fq), per_call(fb), 7)
        speed = tb / tq
        print(f"{name:<46} {tq / calls * 1e6:>10.2f} us {tb / calls * 1e6:>11.2f} us  {base:<26} {speed:>6.1f}x",
              flush=True)
        ROWS.append((name, tq / calls, tb / calls, base, 1))


def stepper(quick):
    """Issue 12 item 3: one step of qr.Stepper per call, against NumPy doing the same step (best
    of 7 alternated repeats)."""
    p = qr.QuadParams.preset("f450")
    d = qr.model_6dof(p).discretize(1e-2)
    A, B = d.A, d.B
    x1, u1 = np.zeros(12), np.full(4, 1e-3)
    one = qr.Stepper(d, np.zeros(12))
    calls = 2000 if quick else 20000

    def per_call(fn, n):
        def run():
            for _ in range(n):
                fn()
        return run

    step1 = one.step
    tq, tb = paired(per_call(lambda: step1(u1), calls), per_call(lambda: A @ x1 + B @ u1, calls), 7)
    print(f"{'Stepper.step, N=1, linear 6DOF':<46} {tq / calls * 1e6:>10.2f} us {tb / calls * 1e6:>11.2f} us  "
          f"{'NumPy A @ x + B @ u':<26} {tb / tq:>6.1f}x", flush=True)
    ROWS.append(("Stepper.step, N=1, linear 6DOF", tq / calls, tb / calls, "NumPy A @ x + B @ u", 1))
    n = 1000 if quick else 10_000
    h = 2e-3
    X = np.random.default_rng(3).normal(scale=0.1, size=(n, 12))
    F = np.full((n, 4), p.hover_force)
    fleet = qr.Stepper(qr.NonlinearQuad(p), X, dt=h)

    def np_rk4():
        f = lambda x: ref.nl_derivative(p, x, F)
        k1 = f(X)
        k2 = f(X + h / 2 * k1)
        k3 = f(X + h / 2 * k2)
        k4 = f(X + h * k3)
        return X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    reps = 5 if quick else 20
    tq, tb = paired(per_call(lambda: fleet.step(F), reps), per_call(np_rk4, 2), 5)
    tq, tb = tq / reps, tb / 2
    name = f"Stepper.step, N={n:.0e}, nonlinear RK4"
    print(f"{name:<46} {tq * 1e3:>10.3f} ms {tb * 1e3:>11.3f} ms  {'vectorized NumPy RK4 step':<26} {tb / tq:>6.1f}x",
          flush=True)
    ROWS.append((name, tq, tb, "vectorized NumPy RK4 step", n))


def gym(quick):
    """Issue 16 item 5: the hover VectorEnv's throughput (env-steps/s) under random actions, against
    a plain-NumPy vectorized env of the same dynamics, observation, reward and envelope (the
    reference's nonlinear derivative in an RK4 step; no autoreset draws), alternated, best of 3."""
    import quadrs.gym as qg

    dt, steps = 0.01, (20 if quick else 100)
    for n in (1, 100, 10_000):
        env = qg.QuadrotorVectorEnv(n, max_episode_steps=10**6)
        env.reset(seed=0)
        p, cfg = env.cfg.params, env.cfg
        acts = np.random.default_rng(0).uniform(-1, 1, size=(steps, n, 4)).astype(np.float32)
        lo, hi, ah = cfg.lo, cfg.hi, cfg.a_hover
        ref_x = np.zeros(12)
        ref_x[:3] = cfg.targets[0]
        X = env.states
        tilt, pos = cfg.envelope.max_tilt, cfg.envelope.max_position

        def run_env():
            for k in range(steps):
                env.step(acts[k])

        def run_np():
            x = X.copy()
            for k in range(steps):
                a = np.clip(acts[k], -1, 1)
                F = lo + (a + 1) * (0.5 * (hi - lo))
                f = lambda y: ref.nl_derivative(p, y, F)
                k1 = f(x)
                k2 = f(x + dt / 2 * k1)
                k3 = f(x + dt / 2 * k2)
                k4 = f(x + dt * k3)
                x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                e = x - ref_x
                _r = 1 - (e[:, :3] ** 2).sum(1) - 0.1 * (e[:, 3:9] ** 2).sum(1) - 0.01 * (e[:, 9:] ** 2).sum(1) \
                    - 0.01 * ((a - ah) ** 2).sum(1)
                _out = (np.abs(x[:, 6:8]) > tilt).any(1) | (np.abs(x[:, :3]) > pos).any(1)
                _obs = e.astype(np.float32)

        tq, tb = paired(run_env, run_np, 3)
        row(f"gym VectorEnv hover, N={n:,}, {steps} steps", tq, tb, "NumPy vectorized env", n * steps)


def w1(quick):
    """Issue 12 item 5: one discrete 6DOF ZOH run, all states, against scipy.signal.dlsim on the
    same run (dlsim timed on a tenth of the steps and scaled; alternated, best of 3)."""
    p = qr.QuadParams.preset("f450")
    d = qr.model_6dof(p).discretize(1e-3)
    T = 100_000 if quick else 1_000_000
    u = np.random.default_rng(1).normal(scale=1e-3, size=(T, 4))
    x0 = np.zeros(12)
    sub = T // 10
    dl = (d.A, d.B, d.C, d.D, d.dt)
    tq, tb = paired(lambda: d.simulate(u, x0), lambda: scipy.signal.dlsim(dl, u[:sub], x0=x0), 3, scale=T / sub)
    row(f"W1 discrete 6DOF, T={T:,}, all states (paired)", tq, tb, "scipy.signal.dlsim", T)


def mckernel(quick):
    """Issue 12 item 4: the Monte Carlo engine (sampling, the closed loop, per-step mean, M2, min
    and max of every state) against the bare closed loop flying the same initial states with the
    same gain (final states only), one thread each, alternated, best of 4."""
    p = qr.QuadParams.preset("f450")
    N, T = (4_000 if quick else 20_000), 1000
    mc = qr.MonteCarlo(p, dt=2e-3, steps=T, runs=N, seed=7, dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
                       initial=qr.InitialState(std=[0.5] * 3 + [0.0] * 3 + [0.2] * 3 + [0.0] * 3))
    x0 = mc.run(keep=0).samples["x0"]
    tq, tb = paired(lambda: mc.run(threads=1, keep=0),
                    lambda: qr.closed_loop(p, mc.K, x0=x0, dt=mc.dt, steps=T, full=False, threads=1), 4)
    row(f"MC engine N={N:,} T={T}, 1 thread (paired)", tq, tb, "bare closed_loop", N * T)
    print(f"   the engine costs {tq / tb:.2f}x the bare closed loop per run")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="smaller sizes")
    ap.add_argument("--only", choices=["core", "nonlinear", "closedloop", "montecarlo", "batches", "small", "stepper",
                                       "w1", "mckernel", "effects", "estimation", "gym", "tracking"],
                    nargs="*",
                    help="run only these groups")
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    if hasattr(os, "getloadavg"):
        print("load average (1, 5, 15 min) at the start: " + ", ".join(f"{v:.2f}" for v in os.getloadavg()))
    print(f"quadrs {qr.__version__}, default threads {qr.get_num_threads()}")
    print(f"{'workload':<46} {'quadrs':>13} {'baseline':>14}  {'(baseline)':<22} {'speed-up':>9}  {'quadrs rate':>18}")
    groups = {"core": core, "nonlinear": nonlinear, "closedloop": closedloop, "montecarlo": montecarlo,
              "stepper": stepper,
              "batches": batches, "small": small, "w1": w1, "mckernel": mckernel, "effects": effects,
              "estimation": estimation, "gym": gym, "tracking": tracking}
    for name in args.only or groups:
        groups[name](args.quick)
    if args.json:
        with open(args.json, "w") as f:
            json.dump([dict(workload=r[0], quadrs_s=r[1], baseline_s=r[2], baseline=r[3], steps=r[4]) for r in ROWS], f, indent=1)


if __name__ == "__main__":
    main()
