"""Time this build against another quadrs (a wheel of an earlier commit), alternately, in one run.

    python benches/against_wheel.py /path/to/other/venv/bin/python [--repeats 5] [--threads 1]

Each workload runs in a fresh process of each interpreter in turn (the current one and the
other), ``--repeats`` times; the best time of each is kept and their ratio printed. Timing the
two builds alternately, on the same machine in the same minutes, is what makes the ratio
meaningful on a shared machine (see the README's benchmark notes).
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys

WORK = r'''
import json, sys, time
import numpy as np
import quadrs as qr
name, threads = sys.argv[1], int(sys.argv[2]) or None
p, cf = qr.QuadParams.preset("f450"), qr.QuadParams.preset("crazyflie")
X0 = np.random.default_rng(0).normal(scale=0.1, size=(10_000, 12))
clock = time.perf_counter if threads != 1 else time.process_time
if name == "nonlinear propagate N=1e4 T=1000":
    nl = qr.NonlinearQuad(p)
    F = np.full(4, p.hover_force)
    f = lambda: nl.propagate(F, X0, dt=2e-3, steps=1000, threads=threads)
elif name == "closed loop crazyflie N=1e4 T=1000":
    Q, R = qr.default_weights(cf)
    K = qr.dlqr(qr.model_6dof(cf).discretize(2e-3), Q, R)[0]
    f = lambda: qr.closed_loop(cf, K, x0=X0 * 4, dt=2e-3, steps=1000, full=False, threads=threads)
elif name == "monte carlo nonlinear N=2e4 T=1000":
    mc = qr.MonteCarlo(params=p, runs=20_000, steps=1000, dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
                       initial=qr.InitialState(std=[0.5] * 3 + [0] * 3 + [0.2] * 3 + [0] * 3))
    f = lambda: mc.run(keep=0, threads=threads)
elif name == "monte carlo linear N=2e4 T=1000":
    mc = qr.MonteCarlo(params=p, plant="linear", runs=20_000, steps=1000,
                       dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
                       initial=qr.InitialState(std=[0.5] * 3 + [0] * 3 + [0.2] * 3 + [0] * 3))
    f = lambda: mc.run(keep=0, threads=threads)
else:
    raise SystemExit(f"unknown workload {name!r}")
f()
t0 = clock()
f()
print(json.dumps(clock() - t0))
'''

WORKLOADS = [
    "nonlinear propagate N=1e4 T=1000",
    "closed loop crazyflie N=1e4 T=1000",
    "monte carlo nonlinear N=2e4 T=1000",
    "monte carlo linear N=2e4 T=1000",
]


def once(python: str, name: str, threads: int) -> float:
    out = subprocess.run([python, "-c", WORK, name, str(threads)], capture_output=True, text=True, check=True)
    return float(json.loads(out.stdout.strip().splitlines()[-1]))


def version(python: str) -> str:
    out = subprocess.run([python, "-c", "import quadrs; print(quadrs.__version__, quadrs.__file__)"],
                         capture_output=True, text=True, check=True)
    return out.stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", help="the python interpreter of the other quadrs (e.g. a venv with its wheel)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1, help="engine threads (1: CPU time of one thread)")
    a = ap.parse_args()
    if a.repeats < 1:
        ap.error("--repeats: must be >= 1")
    if a.threads < 0:
        ap.error("--threads: must be >= 0")
    cpu = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    print(f"machine: {cpu}, {platform.system()} {platform.release()}; threads={a.threads}")
    print(f"this:  {version(sys.executable)}\nother: {version(a.other)}")
    print("| workload | other (s) | this (s) | this / other speed |\n|---|---|---|---|")
    for name in WORKLOADS:
        mine, theirs = [], []
        for _ in range(a.repeats):
            theirs.append(once(a.other, name, a.threads))
            mine.append(once(sys.executable, name, a.threads))
        print(f"| {name} | {min(theirs):.3f} | {min(mine):.3f} | {min(theirs) / min(mine):.2f}x |", flush=True)


if __name__ == "__main__":
    main()
