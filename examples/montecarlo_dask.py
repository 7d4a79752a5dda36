"""
The same study on a local Dask cluster
======================================

Does a study give the same answer on a cluster? :func:`quadrs.distributed.make_client` starts a
local Dask cluster (here 2 workers in this process, which starts in a fraction of a second; use
``processes=True``, the default, or a real scheduler for real work), and ``mc.run(client=...)``
cuts the study into chunks of runs, one task each, and folds them in order: the statistics are
the same to the bit as a local run.
"""

# %%
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import quadrs as qr  # noqa: E402
from quadrs.distributed import make_client  # noqa: E402

SMALL = os.environ.get("QUADRS_GALLERY_SMALL") == "1"
mc = qr.MonteCarlo(
    qr.QuadParams.preset("f450"), plant="nonlinear", controller=qr.LQR(),
    dt=2e-3, steps=1000, runs=4_000 if SMALL else 40_000, seed=7,
    dispersion=qr.Dispersion(mass=0.10, inertia=0.10, kind="uniform"),
    initial=qr.InitialState(std=[0.5] * 3 + [0] * 3 + [0.2] * 3 + [0] * 3),
)
local = mc.run(keep=4)

# %%
# The cluster: 2 workers of 1 thread each, in this process, talking TCP on loopback; the ``with``
# block closes the client and the cluster.
with make_client(workers=2, processes=False) as (client, cluster):
    dist = mc.run(client=client, keep=4, chunk_runs=1_000 if SMALL else 10_000)
    print(len(client.scheduler_info()["workers"]), "workers")

same = all(np.array_equal(getattr(local, k), getattr(dist, k)) for k in ("mean", "std", "min", "max", "final"))
print("bit-identical to the local run:", same)

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
for res, label, style in ((local, "local engine", "-"), (dist, "Dask, 2 workers", "--")):
    axes[0].plot(res.t, res.std[:, 0], style, label=f"std x, {label}")
    axes[0].plot(res.t, res.std[:, 2], style, label=f"std z, {label}")
axes[0].set_xlabel("t [s]")
axes[0].set_ylabel("m")
axes[0].set_title("spread of the positions")
axes[0].legend(fontsize=8)
diff = np.abs(local.std - dist.std).max(axis=1)
axes[1].plot(local.t, diff)
axes[1].set_xlabel("t [s]")
axes[1].set_title(f"|std local − std Dask|: max {diff.max():.1e} (bit-identical: {same})")
for ax in axes:
    ax.grid(alpha=0.3)
fig.tight_layout()
out = sys.argv[1] if len(sys.argv) > 1 else "montecarlo_dask.png"
fig.savefig(out, dpi=110)
print("wrote", out)
