"""``quadrs validity``: how far the paper's linear model can be trusted; the linear and the
nonlinear model flown open loop over a sweep of tilt (or torque-doublet) amplitudes, as a table
and a verdict (or JSON), with an optional plot. The study itself is :func:`quadrs.validity.validity`;
:func:`quadrs.validity.configure_parser` and :func:`quadrs.validity.main` are aliases of
:func:`configure_validity_parser` and :func:`cmd_validity`."""

from __future__ import annotations

import argparse
import json
import sys
from typing import List

from .common import _add_vehicle_args, _output, _positive, _relabel, _vehicle


def _amplitude_list(text: str) -> List[float]:
    try:
        vals = [float(s) for s in text.replace(" ", "").split(",") if s]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers in rad, e.g. 0.1,0.2,0.5; got {text!r}") from None
    if not vals:
        raise argparse.ArgumentTypeError("at least one amplitude is needed")
    return vals


def configure_validity_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the options of ``quadrs validity`` to ``parser`` (and make :func:`cmd_validity` its handler)."""
    from ..validity import _AXES, _MODES

    _add_vehicle_args(parser)
    parser.add_argument("--mode", choices=_MODES, default="tilt",
                        help="tilt: initial tilt at hover thrust; doublet: torque doublet from level (default tilt)")
    parser.add_argument("--axis", choices=_AXES, default="pitch", help="tilted axis (default pitch)")
    parser.add_argument("--amplitudes", type=_amplitude_list, metavar="A1,A2,...",
                        help="amplitudes in rad, comma-separated (default 0.05,0.1,0.2,0.3,0.4,0.5,0.6,0.8,1.0)")
    parser.add_argument("--horizon", type=float, default=2.0, help="seconds flown open loop (default 2)")
    parser.add_argument("--dt", type=float, default=1e-3, help="step in s (default 1e-3)")
    parser.add_argument("--threshold", type=float, default=0.1,
                        help="relative position error taken as invalid (default 0.1)")
    parser.add_argument("--plot", metavar="PATH", help="write a PNG of error vs amplitude (needs matplotlib)")
    parser.add_argument("--force", action="store_true", help="replace an existing --plot file")
    parser.add_argument("--json", action="store_true", help="print JSON instead of the table")
    parser.set_defaults(func=cmd_validity)
    return parser


def cmd_validity(args: argparse.Namespace) -> int:
    """Run the study from parsed arguments; print the table and the verdict (or JSON).

    Every value is checked before the study runs; a bad one raises :class:`UsageError` (a
    ValueError) naming the flag (the ``quadrs`` CLI prints it, exit status 2).
    """
    from ..validity import validity

    for flag, v in (("--horizon", args.horizon), ("--dt", args.dt), ("--threshold", args.threshold)):
        _positive(flag, v)
    plot = _output("--plot", args.plot, getattr(args, "force", False), "image") if args.plot else None
    p = _vehicle(args)
    names = {k: "--" + k for k in ("amplitudes", "mode", "axis", "horizon", "dt", "threshold")}
    try:
        res = validity(p, amplitudes=args.amplitudes, mode=args.mode, horizon=args.horizon, dt=args.dt,
                       axis=args.axis, threshold=args.threshold)
    except (ValueError, TypeError) as exc:
        raise _relabel(exc, names) from None
    if plot:
        res.plot(plot)
    name = args.params if args.params else args.preset
    if args.json:
        out = res.to_dict()
        out["vehicle"] = name
        print(json.dumps(out, indent=2))
        if plot:
            print(f"plot written to {plot}", file=sys.stderr)
        return 0
    print(f"quadrs validity: {name} (m = {p.mass:g} kg, layout {p.layout!r}), mode {res.mode}, axis {res.axis}")
    print(res.table())
    print()
    print(res.verdict())
    if plot:
        print(f"plot written to {plot}")
    return 0



def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``quadrs validity`` to the subcommands ``sub``."""
    pv = sub.add_parser("validity", help="how far the paper's linear model can be trusted: linear vs nonlinear "
                                         "over a sweep of tilt amplitudes")
    configure_validity_parser(pv)
    pv.set_defaults(_parser=pv)
    return pv
