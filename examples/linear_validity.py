"""
Where the paper's linear model stops being valid
================================================

The paper says its small-angle model holds for θ < 0.5 rad. Does it? :func:`quadrs.validity`
flies the linear model (exact ZOH) and the nonlinear model (RK4) from the same tilt and
compares them over a sweep of amplitudes.
"""

# %%
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import quadrs as qr  # noqa: E402

SMALL = os.environ.get("QUADRS_GALLERY_SMALL") == "1"
p = qr.QuadParams.preset("f450")
amplitudes = [0.05, 0.1, 0.2, 0.5, 1.0] if SMALL else [0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0]
res = qr.validity(p, amplitudes=amplitudes, mode="tilt", dt=2e-3 if SMALL else 1e-3)
print(res.table())
print(res.verdict())

# %%
# The relative position error against the amplitude, and the two trajectories at 0.5 rad:
# most of the error is vertical (a tilted rotor disc carries only m g cos θ).
i = amplitudes.index(0.5)
fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
axes[0].loglog(res.amplitudes, res.pos_rel, "o-", label="position")
axes[0].loglog(res.amplitudes, res.att_rel, "s-", label="attitude")
axes[0].axhline(res.threshold, color="tab:red", ls="--", lw=1, label=f"{res.threshold:.0%}")
axes[0].axvline(0.5, color="0.4", ls="-.", lw=1, label="paper: θ < 0.5 rad")
axes[0].set_xlabel("initial pitch [rad]")
axes[0].set_ylabel("max error / max linear excursion")
axes[0].set_title("relative error of the linear model")
for j, name in ((0, "x"), (2, "z")):
    axes[1].plot(res.t, res.x_linear[i, :, j], label=f"{name}, linear")
    axes[1].plot(res.t, res.x_nonlinear[i, :, j], "--", label=f"{name}, nonlinear")
axes[1].set_xlabel("t [s]")
axes[1].set_ylabel("m (z down)")
axes[1].set_title("held pitch of 0.5 rad at hover thrust")
for ax in axes:
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
fig.tight_layout()
out = sys.argv[1] if len(sys.argv) > 1 else "linear_validity.png"
fig.savefig(out, dpi=110)
print("wrote", out)
