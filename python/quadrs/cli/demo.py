"""``quadrs demo``: an LQR step of 1 m in x, y and z on the nonlinear model; prints the poles,
rise, overshoot and settling per axis, tilt and rotor saturation, and writes a plot."""

from __future__ import annotations

import argparse
from typing import Dict, Optional

import numpy as np

from ..params import QuadParams
from .common import _VEHICLE_FLAGS, UsageError, _add_vehicle_args, _output, _positive, _relabel, _vehicle

#: Most steps ``quadrs demo`` flies (its trajectory is kept in memory and plotted).
DEMO_MAX_STEPS = 10_000_000


def _step_metrics(t: np.ndarray, y: np.ndarray, target: float) -> Dict[str, float]:
    """Rise time (10→90 %), overshoot (%), 2 % settling time of a step response y(t) from 0 to target."""
    s = y / target
    i10 = int(np.argmax(s >= 0.1)) if np.any(s >= 0.1) else None
    i90 = int(np.argmax(s >= 0.9)) if np.any(s >= 0.9) else None
    rise = t[i90] - t[i10] if i10 is not None and i90 is not None else float("nan")
    overshoot = max(0.0, float(s.max()) - 1.0) * 100
    outside = np.flatnonzero(np.abs(s - 1.0) > 0.02)
    if outside.size == 0:
        settle = 0.0
    elif outside[-1] == len(s) - 1:
        settle = float("nan")
    else:
        settle = float(t[outside[-1] + 1])
    return dict(rise=rise, overshoot=overshoot, settle=settle)


def cmd_demo(args: argparse.Namespace) -> int:
    from ..control import closed_loop, default_weights, dlqr
    from ..statespace import model_6dof

    dt, duration = _positive("--dt", args.dt), _positive("--duration", args.duration)
    T = round(duration / dt)
    if T < 1:
        raise UsageError(f"--duration: {duration:g} s is shorter than one step (--dt {dt:g} s)")
    if T > DEMO_MAX_STEPS:
        raise UsageError(f"--duration: {duration:g} s / --dt {dt:g} s is {T:.3g} steps, more than the demo's "
                         f"{DEMO_MAX_STEPS:,}")
    plot = None if args.no_plot else _output("--plot", args.plot, args.force, "image")
    p = _vehicle(args)
    if args.max_rotor_force is not None:
        try:
            p = p.replace(max_rotor_force=_positive("--max-rotor-force", args.max_rotor_force))
        except ValueError as exc:
            raise _relabel(exc, _VEHICLE_FLAGS) from None
    Q, R = default_weights(p)
    K, _, E = dlqr(model_6dof(p).discretize(dt), Q, R)
    target = np.array([1.0, 1.0, -1.0, 0.0])  # 1 m forward, 1 m right, 1 m up (z is down)
    cl = closed_loop(p, K, plant="nonlinear", x0=np.zeros(12), reference=target, dt=dt, steps=T)
    name = args.params or args.preset
    print(f"quadrs demo: LQR (dlqr, Bryson weights, dt = {dt:g} s) on the nonlinear {name} "
          f"({p.layout} layout), step of 1 m in x, y and z (up), {T * dt:g} s")
    print(f"closed-loop poles: |z| max = {np.abs(E).max():.5f} (stable: {bool(np.all(np.abs(E) < 1))}); "
          f"status: {cl.status}")
    print()
    print(f"{'axis':<8}{'rise [s]':>10}{'overshoot':>11}{'settle [s]':>12}{'final':>10}")
    for label, j, sign in (("x", 0, 1.0), ("y", 1, 1.0), ("z (up)", 2, -1.0)):
        m = _step_metrics(cl.t, sign * cl.x[:, j], 1.0)
        print(f"{label:<8}{m['rise']:>10.3f}{m['overshoot']:>10.1f}%{m['settle']:>12.3f}"
              f"{sign * cl.x[-1, j]:>10.4f}")
    tilt = float(np.abs(cl.x[:, 6:8]).max())
    forces, saturated = cl.F, cl.saturated
    assert forces is not None and saturated is not None  # a full closed loop keeps both
    sat = saturated.any(axis=1)
    print()
    print(f"max tilt: {tilt:.3f} rad ({np.degrees(tilt):.1f} deg); rotor saturation: {int(sat.sum())} of {T} steps "
          f"({sat.mean() * 100:.1f} %); rotor forces {forces.min():.3f} … {forces.max():.3f} N "
          f"(hover {p.hover_force:.3f} N)")
    if plot:
        path = _plot_demo(cl, p, plot)
        if path:
            print(f"plot written to {path}")
    return 0


def _plot_demo(cl, p: QuadParams, path: str) -> Optional[str]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("(matplotlib is not installed: no plot; pip install 'quadrs[plot]')")
        return None
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for j, lab in ((0, "x"), (1, "y"), (2, "z (down)")):
        axes[0].plot(cl.t, cl.x[:, j], label=lab)
    axes[0].set_ylabel("position [m]")
    for j, lab in ((6, "roll φ"), (7, "pitch θ"), (8, "yaw ψ")):
        axes[1].plot(cl.t, cl.x[:, j], label=lab)
    axes[1].set_ylabel("attitude [rad]")
    for i in range(4):
        axes[2].step(cl.t[:-1], cl.F[:, i], where="post", label=f"F{i + 1}")
    axes[2].axhline(p.hover_force, color="0.5", ls=":", lw=1)
    axes[2].set_ylabel("rotor force [N]")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle("quadrs demo: LQR step of 1 m in x, y, z on the nonlinear model")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``quadrs demo`` to the subcommands ``sub``."""
    pd = sub.add_parser("demo", help="LQR step of 1 m in x, y, z on the nonlinear model: table and plot")
    _add_vehicle_args(pd)
    pd.add_argument("--duration", type=float, default=6.0, help="seconds (default 6)")
    pd.add_argument("--dt", type=float, default=2e-3, help="plant and control step (default 0.002 s)")
    pd.add_argument("--max-rotor-force", type=float, help="rotor force limit (N) to fly with")
    pd.add_argument("--plot", default="demo.png", help="PNG to write (default demo.png)")
    pd.add_argument("--no-plot", action="store_true", help="do not write a plot")
    pd.add_argument("--force", action="store_true", help="replace an existing --plot file")
    pd.set_defaults(func=cmd_demo, _parser=pd)
    return pd
