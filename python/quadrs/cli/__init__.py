"""The ``quadrs`` command line: ``quadrs model``, ``demo``, ``montecarlo``, ``track``, ``validity`` (and
``python -m quadrs``); ``quadrs --version`` prints ``quadrs X.Y.Z``.

Exit status: 0 on success; 2 for a bad flag or configuration value, printed as one line that
names the flag (``--dt: must be > 0, got 0``) or the file and key
(``study.toml: json: must be true or false, got 'false'``), with no traceback; 130 when
interrupted. Every argument, and every output path (its directory exists and is writable; an
existing file is refused without ``--force``), is checked before any work is done.

Layout: :mod:`.common` holds what the commands share (the usage error, the strict value checks,
``--config`` files, output paths, relabelling of API errors, the vehicle options); each command
is one module (:mod:`.model`, :mod:`.demo`, :mod:`.montecarlo`, :mod:`.track`, :mod:`.validity`) with its
handler ``cmd_<name>`` and ``add_parser(sub)``; this module assembles the parser and runs it.
"""

from __future__ import annotations

import argparse
from typing import List, Optional

from .. import __version__
from . import demo, model, montecarlo, track, validity
from .common import UsageError, _Parser
from .demo import DEMO_MAX_STEPS, cmd_demo
from .model import cmd_model
from .montecarlo import MC_DEFAULTS, cmd_montecarlo
from .validity import cmd_validity, configure_validity_parser

__all__ = [
    "main",
    "build_parser",
    "UsageError",
    "cmd_model",
    "cmd_demo",
    "cmd_montecarlo",
    "cmd_validity",
    "configure_validity_parser",
    "DEMO_MAX_STEPS",
    "MC_DEFAULTS",
]


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="quadrs", description="Quadcopter state-space models and simulation.")
    parser.add_argument("--version", action="version", version=f"quadrs {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in (model, demo, montecarlo, track, validity):
        command.add_parser(sub)
    return parser


def main(argv: Optional[List[str]] = None) -> int:
    """Run the command line; exit status 2 (one line, no traceback) for any bad input."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # reported by the subcommand's parser, one line naming the option
        args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    prog = f"quadrs {args.command}"
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        parser.exit(130, f"{prog}: interrupted\n")
    except (ValueError, TypeError, OSError, MemoryError) as exc:
        parser.exit(2, f"{prog}: error: {' '.join(str(exc).split())}\n")
    return 0  # pragma: no cover
