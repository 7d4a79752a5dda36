"""
An LQR through the Gymnasium hover task
=======================================

Does an LQR fly the Gymnasium hover task? Sixteen Crazyflies start scattered around 1 m up
and are told to hold a point 1 m away; an LQR designed on the paper's 6DOF model acts through
the environment's normalized wrench actions (no training). The distance to the target of each
vehicle, and the return of each episode. ::

    python examples/gym_hover.py [out.png]
"""

# %%
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import quadrs as qr  # noqa: E402
import quadrs.gym as qg  # noqa: E402

out = sys.argv[1] if len(sys.argv) > 1 else "gym_hover.png"

p = qr.QuadParams.preset("crazyflie")
dt, n, steps = 0.01, 16, 400
env = qg.QuadrotorVectorEnv(n, "hover", params=p, dt=dt, actions="wrench", target=(1.0, 0.5, -1.5),
                            max_episode_steps=steps)
K, _, _ = qr.dlqr(qr.model_6dof(p).discretize(dt), *qr.default_weights(p))
hover = np.array([p.weight, 0.0, 0.0, 0.0])

obs, _ = env.reset(seed=2024)
dist, ret = [np.linalg.norm(obs[:, :3], axis=1)], np.zeros(n)
for _ in range(steps):
    U = -(obs.astype(np.float64) @ K.T)                  # the observation is x − x_ref
    obs, r, term, trunc, _ = env.step(env.input_to_action(U + hover))
    ret += r
    dist.append(np.linalg.norm(obs[:, :3], axis=1))
    if (term | trunc).all():
        break
# %%
# The distance of each vehicle to the target, and each episode's return.
dist = np.array(dist)  # next-step autoreset: the last step's observation is still this episode's
t = dt * np.arange(len(dist))

fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), gridspec_kw=dict(width_ratios=(2, 1)))
axes[0].plot(t, dist, color="tab:blue", alpha=0.6, lw=1)
axes[0].set_xlabel("t (s)")
axes[0].set_ylabel("distance to the target (m)")
axes[0].set_title(f"LQR through quadrs/Hover-v0, {n} vehicles", fontsize=9)
axes[1].bar(np.arange(n), ret, color="tab:green")
axes[1].set_xlabel("vehicle")
axes[1].set_ylabel(f"return ({steps} steps)")
fig.tight_layout()
fig.savefig(out, dpi=110)
print(f"{out}: final distance {dist[-1].max():.2e} m at most, return {ret.mean():.1f} on average; "
      f"{int(term.sum())} crashed")
