"""The ``quadrs`` command line: ``quadrs model``, ``quadrs demo`` (and ``python -m quadrs``)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import List, Optional, Sequence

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


def cmd_demo(args: argparse.Namespace) -> int:
    from .statespace import model_6dof

    p = _vehicle(args)
    dt, T = 0.01, int(round(args.duration / 0.01))
    d = model_6dof(p).discretize(dt)
    # A pitch-torque doublet: +τ for 0.1 s, −τ for 0.1 s, then nothing. The vehicle pitches
    # nose-up and drifts backwards (x'' = −g θ), showing the open-loop double integrators.
    tau = 1e-3 * p.inertia[1] / 4.856e-3
    u = np.zeros((T, 4))
    u[:10, 2] = tau
    u[10:20, 2] = -tau
    tr = d.simulate(u, np.zeros(12))
    print(f"quadrs demo: open-loop 6DOF {args.preset if not args.params else args.params}, "
          f"pitch-torque doublet ±{tau:.3g} N·m, ZOH dt = {dt} s, {T} steps")
    print(f"{'t [s]':>7} {'x [m]':>11} {'z [m]':>9} {'theta [rad]':>12} {'theta_dot':>11}")
    for k in np.linspace(0, T, 11).astype(int):
        x = tr.x[k]
        print(f"{tr.t[k]:7.2f} {x[0]:11.5f} {x[2]:9.5f} {x[7]:12.6f} {x[10]:11.6f}")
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

    pd = sub.add_parser("demo", help="a short 6DOF simulation with a table of the response")
    _add_vehicle_args(pd)
    pd.add_argument("--duration", type=float, default=2.0, help="seconds (default 2)")
    pd.set_defaults(func=cmd_demo)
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
