"""
Discretization methods compared
===============================

How far are Euler and Tustin from the continuous solution, and is ZOH really exact? The 6DOF
model flies a pitch-torque doublet at a coarse step (50 ms); the continuous solution is the exact
flow of the piecewise-constant input (ZOH at a 100× finer step, which equals it on the grid).

ZOH is exact up to rounding. So is RK4 here: the model's A is nilpotent (A⁴ = 0, a chain of
integrators), so the fourth-order Taylor polynomial of RK4's one-step map is the exponential itself.
Euler drifts at first order in dt, Tustin at second.
"""

# %%
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import quadrs as qr  # noqa: E402

p = qr.QuadParams.preset("f450")
s6 = qr.model_6dof(p)
dt, horizon, fine = 0.05, 2.0, 100
steps = int(round(horizon / dt))
u = np.zeros((steps, 4))
u[: steps // 4, 2] = 1e-3                 # +τy for a quarter of the horizon, then −τy
u[steps // 4: steps // 2, 2] = -1e-3

# %%
# The continuous solution: the same input held over each coarse step, flown exactly on a fine grid.
exact = s6.discretize(dt / fine).simulate(np.repeat(u, fine, axis=0), x0=np.zeros(12))
t_ref, x_ref = exact.t[::fine], exact.x[::fine]

runs = {m: s6.discretize(dt, method=m).simulate(u, x0=np.zeros(12)) for m in ("zoh", "euler", "tustin")}
runs["rk4"] = s6.simulate(u, np.zeros(12), dt=dt, method="rk4")
for name, tr in runs.items():
    print(f"{name:>6}: max |x error| {np.abs(tr.x[:, 0] - x_ref[:, 0]).max():.2e} m")

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
axes[0].plot(exact.t, exact.x[:, 0], color="k", lw=2, label="continuous")
for name, tr in runs.items():
    axes[0].plot(tr.t, tr.x[:, 0], marker=".", ms=4, lw=1, label=name)
    err = np.abs(tr.x[:, 0] - x_ref[:, 0])
    axes[1].semilogy(tr.t[1:], np.maximum(err[1:], 1e-18), label=name)
axes[0].set_ylabel("x [m]")
axes[0].set_title(f"position after a pitch doublet, dt = {dt * 1000:.0f} ms")
axes[1].set_ylabel("|x − x_continuous| [m]")
axes[1].set_title("error on the grid (ZOH: rounding only)")
for ax in axes:
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
fig.tight_layout()
out = sys.argv[1] if len(sys.argv) > 1 else "discretization.png"
fig.savefig(out, dpi=110)
print("wrote", out)
