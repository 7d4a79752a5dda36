"""The ``quadrs`` command line: ``quadrs model``, ``quadrs demo`` (and ``python -m quadrs``)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from .params import QuadParams, presets


def _add_vehicle_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="f450", choices=presets(), help="vehicle preset (default f450)")
    p.add_argument("--params", metavar="FILE.toml", help="vehicle parameters from a TOML file (overrides --preset)")
    p.add_argument("--layout", choices=("plus", "x"), help="rotor layout (default: the preset's)")


def _vehicle(args: argparse.Namespace) -> QuadParams:
    p = QuadParams.from_toml(args.params) if args.params else QuadParams.preset(args.preset)
    if args.layout:
        p = p.replace(layout=args.layout)
    return p


def _format_matrix(name: str, M: np.ndarray, rows: Sequence[str], cols: Sequence[str]) -> str:
    width = max(11, max((len(c) for c in cols), default=0) + 1)
    head = " " * 10 + "".join(f"{c:>{width}}" for c in cols)
    lines = [f"{name} ({M.shape[0]}x{M.shape[1]})", head]
    for r, row in zip(rows, M):
        lines.append(f"{r:>10}" + "".join(f"{v:>{width}.5g}" for v in row))
    return "\n".join(lines)


def cmd_model(args: argparse.Namespace) -> int:
    from .statespace import model_3dof, model_6dof

    p = _vehicle(args)
    s = model_3dof(p) if args.dof == 3 else model_6dof(p, inputs=args.inputs)
    if args.dt is not None:
        s = s.discretize(args.dt, method=args.method)
    if args.json:
        out = {
            "params": p.to_dict(),
            "dof": args.dof,
            "dt": s.dt,
            "method": args.method if s.dt is not None else None,
            "states": list(s.states),
            "inputs": list(s.inputs),
            "outputs": list(s.outputs),
            "A": s.A.tolist(),
            "B": s.B.tolist(),
            "C": s.C.tolist(),
            "D": s.D.tolist(),
        }
        print(json.dumps(out, indent=2))
        return 0
    kind = f"discrete ({args.method}, dt = {s.dt:g} s)" if s.dt else "continuous"
    print(f"{args.dof}DOF model, {kind}, layout {p.layout!r}, m = {p.mass:g} kg, g = {p.g:g} m/s^2")
    print(_format_matrix("A", s.A, s.states, s.states))
    print(_format_matrix("B", s.B, s.states, s.inputs))
    print(_format_matrix("C", s.C, s.outputs, s.states))
    print(_format_matrix("D", s.D, s.outputs, s.inputs))
    return 0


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
    from .control import closed_loop, default_weights, dlqr
    from .statespace import model_6dof

    p = _vehicle(args)
    if args.max_rotor_force is not None:
        p = p.replace(max_rotor_force=args.max_rotor_force)
    dt, T = args.dt, int(round(args.duration / args.dt))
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
        print(f"{label:<8}{m['rise']:>10.3f}{m['overshoot']:>10.1f}%{m['settle']:>12.3f}{sign * cl.x[-1, j]:>10.4f}")
    tilt = float(np.abs(cl.x[:, 6:8]).max())
    sat = cl.saturated.any(axis=1)
    print()
    print(f"max tilt: {tilt:.3f} rad ({np.degrees(tilt):.1f} deg); rotor saturation: {int(sat.sum())} of {T} steps "
          f"({sat.mean() * 100:.1f} %); rotor forces {cl.F.min():.3f} … {cl.F.max():.3f} N (hover {p.hover_force:.3f} N)")
    if not args.no_plot:
        path = _plot_demo(cl, p, args.plot)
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


# -- quadrs montecarlo ---------------------------------------------------------------------------

MC_DEFAULTS: Dict[str, Any] = dict(
    preset="f450", params=None, layout=None, runs=10_000, steps=1000, dt=2e-3, seed=7, plant="nonlinear",
    mass_dispersion=0.1, inertia_dispersion=0.1, arm_dispersion=0.0, yaw_dispersion=0.0,
    max_force_dispersion=0.0, dispersion_kind="uniform", position_std=0.5, velocity_std=0.0,
    attitude_std=0.2, rate_std=0.0, force_std=0.0, torque_std=0.0, reference=[0.0, 0.0, 0.0, 0.0],
    max_tilt=1.4, max_position=1000.0, control_every=1, keep=16, threads=None, chunk_runs=None,
    out="mc.npz", plot="mc.png", no_plot=False, no_progress=False, json=False, scheduler=None, workers=None,
)


def _floats(text: str) -> List[float]:
    try:
        return [float(v) for v in str(text).replace(" ", "").split(",") if v]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from exc


def _mc_settings(args: argparse.Namespace, parser: argparse.ArgumentParser) -> Dict[str, Any]:
    """Defaults < --config FILE.toml < explicit flags."""
    cfg: Dict[str, Any] = {}
    if args.config:
        if sys.version_info >= (3, 11):
            import tomllib
        else:  # pragma: no cover - Python < 3.11
            import tomli as tomllib

        try:
            with open(args.config, "rb") as f:
                cfg = tomllib.load(f)
        except (OSError, tomllib.TOMLDecodeError) as exc:
            parser.error(f"--config: cannot read {args.config}: {exc}")
        cfg = {k.replace("-", "_"): v for k, v in cfg.items()}
        unknown = sorted(set(cfg) - set(MC_DEFAULTS))
        if unknown:
            parser.error(f"--config: unknown key(s) {unknown}; known: {sorted(MC_DEFAULTS)}")
    out = {}
    for key, default in MC_DEFAULTS.items():
        v = getattr(args, key, None)
        out[key] = v if v is not None and v is not False else cfg.get(key, default if v is None else v)
    if isinstance(out["reference"], str):
        out["reference"] = _floats(out["reference"])
    return out


def cmd_montecarlo(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from .control import Envelope
    from .montecarlo import Dispersion, Disturbance, InitialState, MonteCarlo

    s = _mc_settings(args, parser)
    p = QuadParams.from_toml(s["params"]) if s["params"] else QuadParams.preset(s["preset"])
    if s["layout"]:
        p = p.replace(layout=s["layout"])
    ref = np.asarray(s["reference"], dtype=float)
    if ref.shape != (4,):
        parser.error(f"--reference: expected x,y,z,yaw (4 numbers), got {s['reference']!r}")
    std = [s["position_std"]] * 3 + [s["velocity_std"]] * 3 + [s["attitude_std"]] * 3 + [s["rate_std"]] * 3
    mc = MonteCarlo(
        p, plant=s["plant"], reference=ref, dt=s["dt"], steps=s["steps"], runs=s["runs"], seed=s["seed"],
        dispersion=Dispersion(mass=s["mass_dispersion"], inertia=s["inertia_dispersion"], arm=s["arm_dispersion"],
                              yaw_coeff=s["yaw_dispersion"], max_rotor_force=s["max_force_dispersion"],
                              kind=s["dispersion_kind"]),
        initial=InitialState(std=std),
        disturbance=Disturbance(force_std=s["force_std"], torque_std=s["torque_std"]),
        envelope=Envelope(max_tilt=s["max_tilt"], max_position=s["max_position"]),
        control_every=s["control_every"],
    )
    client = cluster = None
    if s["scheduler"] or s["workers"]:
        from .distributed import make_client

        client, cluster = make_client(scheduler=s["scheduler"], workers=s["workers"])
    t0 = time.perf_counter()
    try:
        res = mc.run(progress=not s["no_progress"], threads=s["threads"], keep=s["keep"], chunk_runs=s["chunk_runs"],
                     client=client)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    elapsed = time.perf_counter() - t0
    if s["json"]:
        print(json.dumps(dict(metrics=res.metrics, seconds=elapsed), indent=2))
    else:
        print(res.summary())
        rate = s["runs"] * s["steps"] / elapsed
        print(f"\n{s['runs']:,} runs x {s['steps']:,} steps in {elapsed:.2f} s ({rate:.3g} run-steps/s)")
    if s["out"]:
        res.save(s["out"])
        print(f"results written to {s['out']}")
    if s["plot"] and not s["no_plot"]:
        try:
            res.plot(s["plot"])
            print(f"plot written to {s['plot']}")
        except ImportError as exc:
            print(f"({exc}: no plot)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="quadrs", description="Quadcopter state-space models and simulation.")
    sub = parser.add_subparsers(dest="command", required=True)

    pm = sub.add_parser("model", help="print the model matrices with state/input names")
    _add_vehicle_args(pm)
    pm.add_argument("--dof", type=int, choices=(3, 6), default=6)
    pm.add_argument("--inputs", choices=("wrench", "rotor"), default="wrench", help="6DOF inputs (default wrench)")
    pm.add_argument("--dt", type=float, help="discretize with this step (s)")
    pm.add_argument("--method", choices=("zoh", "euler", "tustin"), default="zoh")
    pm.add_argument("--json", action="store_true", help="print JSON")
    pm.set_defaults(func=cmd_model)

    pd = sub.add_parser("demo", help="LQR step of 1 m in x, y, z on the nonlinear model: table and plot")
    _add_vehicle_args(pd)
    pd.add_argument("--duration", type=float, default=6.0, help="seconds (default 6)")
    pd.add_argument("--dt", type=float, default=2e-3, help="plant and control step (default 0.002 s)")
    pd.add_argument("--max-rotor-force", type=float, help="rotor force limit (N) to fly with")
    pd.add_argument("--plot", default="demo.png", help="PNG to write (default demo.png)")
    pd.add_argument("--no-plot", action="store_true", help="do not write a plot")
    pd.set_defaults(func=cmd_demo)

    mc = sub.add_parser("montecarlo", help="a Monte Carlo study of the LQR closed loop (progress, summary, npz, png)",
                        description="Every option can also come from --config FILE.toml (keys as the option "
                                    "names with underscores); flags given on the command line win.")
    a = mc.add_argument
    a("--config", metavar="FILE.toml", help="take the options from a TOML file")
    a("--preset", choices=presets(), default=None, help="nominal vehicle (default f450)")
    a("--params", metavar="FILE.toml", default=None, help="nominal vehicle from a TOML file")
    a("--layout", choices=("plus", "x"), default=None)
    a("--runs", type=int, help="number of runs (default 10000)")
    a("--steps", type=int, help="steps per run (default 1000)")
    a("--dt", type=float, help="plant step, s (default 0.002)")
    a("--seed", type=int, help="seed (default 7)")
    a("--plant", choices=("nonlinear", "linear"), help="plant model (default nonlinear)")
    a("--mass-dispersion", type=float, help="relative mass dispersion (default 0.1)")
    a("--inertia-dispersion", type=float, help="relative inertia dispersion (default 0.1)")
    a("--arm-dispersion", type=float, help="relative arm dispersion (default 0)")
    a("--yaw-dispersion", type=float, help="relative yaw-coefficient dispersion (default 0)")
    a("--max-force-dispersion", type=float, help="relative rotor-limit dispersion (default 0)")
    a("--dispersion-kind", choices=("uniform", "normal"), help="uniform half-width or normal std (default uniform)")
    a("--position-std", type=float, help="initial position std per axis, m (default 0.5)")
    a("--velocity-std", type=float, help="initial velocity std, m/s (default 0)")
    a("--attitude-std", type=float, help="initial roll/pitch/yaw std, rad (default 0.2)")
    a("--rate-std", type=float, help="initial body-rate std, rad/s (default 0)")
    a("--force-std", type=float, help="white force disturbance std per axis, N (default 0)")
    a("--torque-std", type=float, help="white torque disturbance std per axis, N m (default 0)")
    a("--reference", type=_floats, help="hover setpoint x,y,z,yaw (default 0,0,0,0)")
    a("--max-tilt", type=float, help="envelope: largest |roll|, |pitch| (default 1.4 rad)")
    a("--max-position", type=float, help="envelope: largest |x|, |y|, |z| (default 1000 m)")
    a("--control-every", type=int, help="control period in plant steps (default 1)")
    a("--keep", type=int, help="runs kept in full for the plot (default 16)")
    a("--threads", type=int, help="worker threads (default: all cores)")
    a("--chunk-runs", type=int, help="runs per chunk (default: automatic)")
    a("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask scheduler")
    a("--workers", type=int, help="start a local Dask cluster with this many worker processes")
    a("--out", help="result file (default mc.npz; '' for none)")
    a("--plot", help="plot file (default mc.png)")
    a("--no-plot", action="store_true", default=None, help="do not write a plot")
    a("--no-progress", action="store_true", default=None, help="no progress bar")
    a("--json", action="store_true", default=None, help="print the metrics as JSON instead of the table")
    mc.set_defaults(func=lambda args: cmd_montecarlo(args, mc))

    from .validity import configure_parser as _validity_parser

    pv = sub.add_parser("validity", help="how far the paper's linear model can be trusted: linear vs nonlinear "
                                         "over a sweep of tilt amplitudes")
    _validity_parser(pv)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, TypeError, OSError, MemoryError) as exc:
        parser.exit(2, f"quadrs: error: {exc}\n")
    return 0  # pragma: no cover


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
