"""
LQG in a Monte Carlo study
==========================

Is the Kalman filter consistent when the loop flies on its estimate? The f450 hovers on the
paper's outputs (x, y, z, φ, θ, ψ) measured with noise, a steady-state Kalman filter in the loop,
10,000 runs; the same study with a per-run sensor bias the filter does not model. The figure
shows the band of the estimation error and the average NEES (docs/img/lqg_estimation.png). ::

    python examples/lqg_estimation.py [PATH]
"""

# %%
# The exact period model, the LQR and the filter, and three studies.
import os
import sys

import numpy as np
import quadrs as qr

SMALL = os.environ.get("QUADRS_GALLERY_SMALL") == "1"
runs = 2_000 if SMALL else 10_000
p = qr.QuadParams.preset("f450")
dt, fs, ts = 0.01, 0.05, 5e-4
Phi, Gamma, Qd = qr.period_model(p, dt, 1, force_std=fs, torque_std=ts)    # exact for the linear plant
K, kf = qr.lqg((Phi, Gamma), *qr.default_weights(p), Qd, G=np.eye(12))     # LQR + current-form KF
common = dict(controller=K, dt=dt, steps=500, runs=runs, seed=1, estimator=kf,
              initial=qr.InitialState(std=[0.1] * 3 + [0] * 9),
              disturbance=qr.Disturbance(force_std=fs, torque_std=ts))
lin = qr.MonteCarlo(p, plant="linear", **common).run(keep=4)
nl = qr.MonteCarlo(p, plant="nonlinear", **common).run(keep=4)
biased = qr.MonteCarlo(p, plant="linear", sensors=qr.Sensors(bias_std=0.02), **common).run(keep=0)
print(lin.summary())
for name, r in (("linear", lin), ("nonlinear", nl), ("linear, 2 cm bias", biased)):
    print(f"{name:>18}: final NEES {r.estimation['nees'][-1]:.3f}, final |x - x̂| std "
          f"{r.estimation['std'][-1, 0] * 100:.3f} cm")

# %%
# The estimation error of x and θ against the filter's ± 3 √P, and the average NEES (12 for a
# consistent filter of 12 states).
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
for ax, j, label, unit in ((axes[0], 0, "x − x̂", "cm"), (axes[1], 7, "θ − θ̂", "mrad")):
    scale = 100 if unit == "cm" else 1000
    e = lin.estimation
    lo, hi = (e["mean"][:, j] - 3 * e["std"][:, j]) * scale, (e["mean"][:, j] + 3 * e["std"][:, j]) * scale
    ax.fill_between(lin.t, lo, hi, color="tab:orange", alpha=0.3, label=f"mean ± 3 std ({runs:,} runs)")
    ax.plot(lin.t, 3 * np.sqrt(kf.P[j, j]) * scale * np.ones_like(lin.t), "k--", lw=1, label="± 3 √P (filter)")
    ax.plot(lin.t, -3 * np.sqrt(kf.P[j, j]) * scale * np.ones_like(lin.t), "k--", lw=1)
    for tr, x in zip(e["trajectories"], lin.trajectories):
        ax.plot(lin.t, (x[:, j] - tr[:, j]) * scale, color="0.4", lw=0.5)
    ax.set_title(f"estimation error {label}")
    ax.set_ylabel(unit)
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
ax = axes[2]
for r, name in ((lin, "linear plant"), (nl, "nonlinear plant"), (biased, "linear, 2 cm bias")):
    ax.plot(r.t, r.estimation["nees"], lw=1.2, label=name)
ax.axhline(12, color="k", ls="--", lw=1, label="12 = consistent")
ax.set_yscale("log")
ax.set_title("average NEES")
ax.set_xlabel("t [s]")
ax.grid(alpha=0.3)
ax.legend(fontsize=8)
fig.tight_layout()
out = sys.argv[1] if len(sys.argv) > 1 else "docs/img/lqg_estimation.png"
fig.savefig(out, dpi=110)
print("wrote", out)
