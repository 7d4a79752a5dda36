"""Local engine vs a 2-worker Dask LocalCluster on the same Monte Carlo study, in one run.

    python benches/distributed.py                          # N = 1,000,000 runs, T = 1000 (the issue's size)
    python benches/distributed.py --runs 200000            # smaller
    python benches/distributed.py --workers 2 --repeat 3   # best of 3

Study: f450, nonlinear plant, default LQR, mass/inertia dispersion 0.1 (uniform), initial
position std 0.5 m and attitude std 0.2 rad, dt = 2 ms, ``keep_final=False`` (statistics and
metrics only). The local engine uses as many threads as the cluster has worker threads (one per
core here); the cluster is started (and warmed up: quadrs imported on every worker) before the
clock starts, and its start-up time is printed separately. The two results are checked to be
bit-identical.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

# This script's own name would shadow Dask's `distributed` package: drop its directory from the path.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402
import quadrs as qr  # noqa: E402
from quadrs.distributed import default_chunk_runs, make_client, run_distributed  # noqa: E402


def study(runs: int, steps: int) -> qr.MonteCarlo:
    return qr.MonteCarlo(
        params=qr.QuadParams.preset("f450"), plant="nonlinear", controller=qr.LQR(), dt=2e-3, steps=steps,
        runs=runs, seed=7, dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
        initial=qr.InitialState(std=[0.5] * 3 + [0.0] * 3 + [0.2] * 3 + [0.0] * 3),
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1_000_000)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2, help="worker processes (1 thread each)")
    ap.add_argument("--chunk-runs", type=int, default=None, help="runs per task (default: automatic)")
    ap.add_argument("--repeat", type=int, default=1, help="best of this many (alternating local / cluster)")
    args = ap.parse_args()

    mc = study(args.runs, args.steps)
    work = args.runs * args.steps
    print(f"quadrs {qr.__version__}; {os.cpu_count()} logical cores, {platform.system()} {platform.machine()}, "
          f"Python {platform.python_version()}")
    print(f"study: {args.runs:,} runs x {args.steps:,} steps, nonlinear, LQR, mass/inertia dispersion 0.1, "
          f"keep_final=False")

    t0 = time.perf_counter()
    with make_client(workers=args.workers, threads_per_worker=1) as (client, cluster):
        client.wait_for_workers(args.workers)
        run_distributed(study(2000, 10), client, chunk_runs=1000, keep_final=False)  # import quadrs on workers
        startup = time.perf_counter() - t0
        slots = sum(client.nthreads().values())
        chunk = args.chunk_runs or default_chunk_runs(args.runs, args.steps, slots)
        n_chunks = len(mc.chunks(chunk))
        print(f"cluster: {args.workers} worker processes x 1 thread, started and warmed up in {startup:.1f} s; "
              f"{n_chunks} tasks of {chunk:,} runs")

        t_local, t_dist = [], []
        for _ in range(args.repeat):
            t = time.perf_counter()
            loc = mc.run(threads=slots, keep_final=False)
            t_local.append(time.perf_counter() - t)
            print(f"  local   ({slots} threads): {t_local[-1]:8.2f} s", flush=True)
            t = time.perf_counter()
            dist = run_distributed(mc, client, chunk_runs=chunk, keep_final=False)
            t_dist.append(time.perf_counter() - t)
            print(f"  cluster ({args.workers} workers): {t_dist[-1]:8.2f} s", flush=True)

    same = all(np.asarray(getattr(loc, k)).tobytes() == np.asarray(getattr(dist, k)).tobytes()
               for k in ("mean", "std", "min", "max", "count", "trajectories")) and loc.metrics == dist.metrics
    tl, td = min(t_local), min(t_dist)
    print()
    print(f"{'':<28}{'time [s]':>10}{'run-steps/s':>14}")
    print(f"{'local engine':<28}{tl:>10.2f}{work / tl:>14.3g}")
    print(f"{'Dask LocalCluster':<28}{td:>10.2f}{work / td:>14.3g}")
    print(f"overhead of distribution: {(td / tl - 1) * 100:+.1f} %   (bit-identical statistics: {same})")


if __name__ == "__main__":
    main()
