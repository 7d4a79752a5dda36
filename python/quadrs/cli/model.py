"""``quadrs model``: print the state-space matrices (3DOF or 6DOF, continuous or discretized)
with their state, input and output names, as a table or as JSON."""

from __future__ import annotations

import argparse
import json
from typing import Sequence

import numpy as np

from .common import _add_vehicle_args, _positive, _relabel, _vehicle


def _format_matrix(name: str, M: np.ndarray, rows: Sequence[str], cols: Sequence[str]) -> str:
    width = max(11, max((len(c) for c in cols), default=0) + 1)
    head = " " * 10 + "".join(f"{c:>{width}}" for c in cols)
    lines = [f"{name} ({M.shape[0]}x{M.shape[1]})", head]
    for r, row in zip(rows, M):
        lines.append(f"{r:>10}" + "".join(f"{v:>{width}.5g}" for v in row))
    return "\n".join(lines)


def cmd_model(args: argparse.Namespace) -> int:
    from ..statespace import model_3dof, model_6dof

    p = _vehicle(args)
    if args.dt is not None:
        _positive("--dt", args.dt)
    s = model_3dof(p) if args.dof == 3 else model_6dof(p, inputs=args.inputs)
    if args.dt is not None:
        try:
            s = s.discretize(args.dt, method=args.method)
        except ValueError as exc:
            raise _relabel(exc, {"dt": "--dt", "method": "--method"}) from None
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


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``quadrs model`` to the subcommands ``sub``."""
    pm = sub.add_parser("model", help="print the model matrices with state/input names")
    _add_vehicle_args(pm)
    pm.add_argument("--dof", type=int, choices=(3, 6), default=6)
    pm.add_argument("--inputs", choices=("wrench", "rotor"), default="wrench", help="6DOF inputs (default wrench)")
    pm.add_argument("--dt", type=float, help="discretize with this step (s)")
    pm.add_argument("--method", choices=("zoh", "euler", "tustin"), default="zoh")
    pm.add_argument("--json", action="store_true", help="print JSON")
    pm.set_defaults(func=cmd_model, _parser=pm)
    return pm
