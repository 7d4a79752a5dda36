"""
The paper's models and their step responses
===========================================

What do the paper's 3DOF and 6DOF models look like, and how does the f450 answer a small input
step? Both models are chains of integrators about hover (every pole is at 0), so a held torque
makes the angle grow as t² and, through the tilted thrust, the position as t⁴.
"""

# %%
# The two models of the f450, and their poles
# -------------------------------------------
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import quadrs as qr  # noqa: E402

p = qr.QuadParams.preset("f450")
s6 = qr.model_6dof(p)            # 12 states, inputs U1..U4 = [T - m g, τx, τy, τz]
s3 = qr.model_3dof(p)            # 6 attitude states, inputs F1..F4 (rotor forces)
print(s6.A.shape, s6.B.shape, "poles:", np.unique(s6.poles()))
print("controllable:", s6.is_controllable(), s3.is_controllable())

# %%
# Steps, flown exactly (zero-order hold)
# --------------------------------------
# A 1 mN·m pitch-torque step U3 on the 6DOF model; a 10 mN step on rotor 1 of the 3DOF model
# (it pitches the nose up, θ'' = d F1 / Iy, and yaws, ψ'' = −c F1 / Iz).
dt, steps = 0.01, 200
d6 = s6.discretize(dt)           # exact ZOH
d3 = s3.discretize(dt)
u6 = np.zeros((steps, 4))
u6[:, 2] = 1e-3
u3 = np.zeros((steps, 4))
u3[:, 0] = 1e-2
tr6 = d6.simulate(u6, x0=np.zeros(12))
tr3 = d3.simulate(u3, x0=np.zeros(6))

fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
axes[0].plot(tr6.t, tr6.x[:, 7], label="θ (6DOF, U3 step)")
axes[0].plot(tr3.t, tr3.x[:, 1], "--", label="θ (3DOF, F1 step)")
axes[0].plot(tr3.t, tr3.x[:, 2], ":", label="ψ (3DOF, F1 step)")
axes[0].set_ylabel("angle [rad]")
axes[0].set_title("attitude")
axes[1].plot(tr6.t, tr6.x[:, 0], color="tab:red")
axes[1].set_ylabel("x [m]")
axes[1].set_title("6DOF: x'' = −g θ")
axes[2].semilogy(tr6.t[1:], np.abs(tr6.x[1:, 7]), label="|θ| ∝ t²")
axes[2].semilogy(tr6.t[1:], np.abs(tr6.x[1:, 0]), label="|x| ∝ t⁴")
axes[2].set_title("the integrator chain")
for ax in axes:
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
axes[0].legend(fontsize=8)
axes[2].legend(fontsize=8)
fig.tight_layout()
out = sys.argv[1] if len(sys.argv) > 1 else "models_step.png"
fig.savefig(out, dpi=110)
print("wrote", out)
