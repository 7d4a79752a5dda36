"""
Gust rejection
==============

How well does the LQR hold the f450 in wind? The same LQR-flown F450 (with its drag and a 20 ms
motor lag) hovers in still air and in a 5 m/s wind with moderate Dryden turbulence and a 4 m/s
lateral gust; the figure shows the envelope (min..max over 200 dispersed runs) of the north and
east positions. ::

    python examples/gust_rejection.py [out.png]
"""

# %%
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import quadrs as qr  # noqa: E402

p = qr.QuadParams.preset("f450", effects=True, motor_tau=0.02)
wind = qr.Wind(mean=(5.0, 0.0, 0.0), turbulence=qr.Dryden(intensity="moderate", altitude=10.0),
               gusts=[qr.Gust(4.0, direction=(0, 1, 0), start=3.0, length=1.0)])
SMALL = os.environ.get("QUADRS_GALLERY_SMALL") == "1"
runs = 50 if SMALL else 200
common = dict(dt=0.005, steps=2000, runs=runs, seed=1, dispersion=qr.Dispersion(mass=0.05, inertia=0.05))
still = qr.MonteCarlo(p, **common).run(keep=runs)
windy = qr.MonteCarlo(p, wind=wind, **common).run(keep=runs)

# %%
# The envelope of the runs; the gust blows from t = 3 s to 4 s (shaded).
fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), sharex=True)
for ax, j, name in ((axes[0], 0, "north x (m)"), (axes[1], 1, "east y (m)")):
    for res, label, color in ((still, "still air", "tab:blue"), (windy, "wind, turbulence, gust", "tab:red")):
        x = res.trajectories[:, :, j]
        ax.fill_between(res.t, x.min(0), x.max(0), color=color, alpha=0.3, lw=0)
        ax.plot(res.t, x.mean(0), color=color, label=label)
    ax.axvspan(3.0, 4.0, color="0.9", zorder=-1)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(name)
axes[0].legend(loc="upper left", fontsize=8)
fig.tight_layout()
out = sys.argv[1] if len(sys.argv) > 1 else "gust_rejection.png"
fig.savefig(out, dpi=110)
print(out)
