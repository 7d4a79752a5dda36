"""
Figure-eight tracking
=====================

How closely does a dispersed fleet follow an aggressive figure-eight? 2,000 F450s (mass and
inertia dispersed by 10 %, starts scattered by 5 cm, a white force disturbance) fly a 2 m by 1 m
figure-eight in 5 s (tilt up to 0.56 rad) with the flatness feed-forward and the hover LQR on the
error. The figure shows the path from above with the envelope of the runs, and the per-step
envelope of the position error. ::

    python examples/figure8_tracking.py [out.png]
"""

# %%
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import quadrs as qr  # noqa: E402

p = qr.QuadParams.preset("f450")
path = qr.trajectory.Lissajous(amplitude=(2.0, 1.0, 0.0), period=5.0, duration=5.0)
SMALL = os.environ.get("QUADRS_GALLERY_SMALL") == "1"
runs = 200 if SMALL else 2000
mc = qr.MonteCarlo(p, reference=path, dt=2e-3, steps=2500, runs=runs, seed=8,
                   dispersion=qr.Dispersion(mass=0.1, inertia=0.1),
                   initial=qr.InitialState(std=[0.05] * 3 + [0.0] * 9),
                   disturbance=qr.Disturbance(force_std=0.2), tolerance=0.05)
res = mc.run(keep=20)
print(res.summary())

# %%
# Left: the path seen from above (north up, east right) with the kept runs. Right: the
# error envelope over all runs, per axis (mean ± std and min..max), and the tolerance.
trk = res.tracking
fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
ax = axes[0]
for tr in res.trajectories:
    ax.plot(tr[:, 1], tr[:, 0], color="0.5", lw=0.5, alpha=0.7)
ax.plot(trk["positions"][:, 1], trk["positions"][:, 0], "k--", lw=1.2, label="reference")
ax.set_xlabel("east y (m)")
ax.set_ylabel("north x (m)")
ax.set_aspect("equal")
ax.legend(loc="upper right", fontsize=8)
ax = axes[1]
norm = np.sqrt(np.sum(trk["error_mean"] ** 2 + trk["error_std"] ** 2, axis=1))
for j, color in ((0, "tab:blue"), (1, "tab:orange"), (2, "tab:green")):
    ax.fill_between(res.t, trk["error_min"][:, j], trk["error_max"][:, j], color=color, alpha=0.15, lw=0)
    ax.plot(res.t, trk["error_mean"][:, j], color=color, lw=1, label=f"{'xyz'[j]} error (mean, min..max)")
ax.plot(res.t, norm, color="k", lw=1.2, label="RMS |p − p_ref| over runs")
ax.axhline(0.05, color="0.3", ls=":", lw=1)
ax.set_xlabel("t (s)")
ax.set_ylabel("m")
ax.legend(loc="upper right", fontsize=7)
m = res.metrics
fig.suptitle(f"{runs:,} runs: RMS error p95 {m['tracking_rms_p95'] * 100:.1f} cm, "
             f"max error p99 {m['tracking_max_p99'] * 100:.1f} cm")
fig.tight_layout()
out = sys.argv[1] if len(sys.argv) > 1 else "figure8_tracking.png"
fig.savefig(out, dpi=110)
print(out)
