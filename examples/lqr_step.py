"""
LQR design and a step
=====================

How do I design an LQR for the f450 and fly a step with it? :func:`quadrs.default_weights`
gives Bryson's-rule weights, :func:`quadrs.dlqr` the gain on the exact discrete model, and
:func:`quadrs.closed_loop` flies it on the nonlinear plant through the mixer, with the rotor
forces clipped to what the rotors can do.
"""

# %%
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import quadrs as qr  # noqa: E402

p = qr.QuadParams.preset("f450")
dt = 2e-3
Q, R = qr.default_weights(p)
K, S, E = qr.dlqr(qr.model_6dof(p).discretize(dt), Q, R)
print("gain", K.shape, "slowest closed-loop pole |z| =", np.abs(E).max().round(5))

# %%
# A 1 m step in x, y and z (z down: z = 1 m is one metre lower), on the nonlinear plant.
cl = qr.closed_loop(p, K, plant="nonlinear", x0=np.zeros(12), reference=(1.0, 1.0, 1.0, 0.0),
                    dt=dt, steps=3000)
print("status", cl.status, "- saturated steps", cl.saturated_steps)

fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
for j, name in ((0, "x"), (1, "y"), (2, "z")):
    axes[0].plot(cl.t, cl.x[:, j], label=name)
axes[0].axhline(1.0, color="0.5", ls="--", lw=1)
axes[0].set_ylabel("m")
axes[0].set_title("position (reference 1 m)")
axes[1].plot(cl.t, np.degrees(cl.x[:, 6]), label="roll φ")
axes[1].plot(cl.t, np.degrees(cl.x[:, 7]), label="pitch θ")
axes[1].set_ylabel("deg")
axes[1].set_title("attitude")
axes[2].plot(cl.t[:-1], cl.F, lw=1)
axes[2].axhline(p.hover_force, color="0.5", ls="--", lw=1, label="hover m g / 4")
axes[2].set_ylabel("N")
axes[2].set_title("rotor forces F1..F4")
for ax in axes:
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
fig.tight_layout()
out = sys.argv[1] if len(sys.argv) > 1 else "lqr_step.png"
fig.savefig(out, dpi=110)
print("wrote", out)
