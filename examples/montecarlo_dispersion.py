"""
A Monte Carlo dispersion study
==============================

How much do a 10 % mass and inertia dispersion and a spread of starts change the LQR-flown
f450's flight? :class:`quadrs.MonteCarlo` flies every run from its own random stream and streams
the statistics, so only the runs asked for (``keep``) are kept in full.
"""

# %%
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import quadrs as qr  # noqa: E402

SMALL = os.environ.get("QUADRS_GALLERY_SMALL") == "1"
mc = qr.MonteCarlo(
    qr.QuadParams.preset("f450"), plant="nonlinear", controller=qr.LQR(),
    dt=2e-3, steps=1000, runs=2_000 if SMALL else 20_000, seed=7,
    dispersion=qr.Dispersion(mass=0.10, inertia=0.10, kind="uniform"),
    initial=qr.InitialState(std=[0.5] * 3 + [0] * 3 + [0.2] * 3 + [0] * 3),
)
res = mc.run(keep=20)
print(res.summary())

# %%
# The mean ± std band and min/max envelope of x and pitch over all runs, with the kept runs, and
# where the runs end up against their mass.
fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
for ax, j, name in ((axes[0], 0, "x [m]"), (axes[1], 7, "pitch θ [rad]")):
    ax.fill_between(res.t, res.min[:, j], res.max[:, j], color="tab:blue", alpha=0.12, label="min/max")
    ax.fill_between(res.t, res.mean[:, j] - res.std[:, j], res.mean[:, j] + res.std[:, j],
                    color="tab:blue", alpha=0.3, label="mean ± std")
    for tr in res.trajectories:
        ax.plot(res.t, tr[:, j], color="0.35", lw=0.5, alpha=0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(name)
    ax.grid(alpha=0.3)
axes[0].legend(fontsize=8)
axes[0].set_title(f"{res.metrics['runs']:,} runs")
axes[1].set_title("attitude")
miss = np.linalg.norm(res.final[:, :3], axis=1)
axes[2].scatter(res.samples["mass"], miss * 1000, s=3, alpha=0.4)
axes[2].set_xlabel("mass of the run [kg]")
axes[2].set_ylabel("distance from the origin at 2 s [mm]")
axes[2].set_title("final position against mass")
axes[2].grid(alpha=0.3)
fig.tight_layout()
out = sys.argv[1] if len(sys.argv) > 1 else "montecarlo_dispersion.png"
fig.savefig(out, dpi=110)
print("wrote", out)
