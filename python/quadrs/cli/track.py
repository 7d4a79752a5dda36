"""``quadrs track``: a Monte Carlo study of the dispersed fleet tracking a trajectory (a
figure-eight, a circle, or a minimum-snap path through the waypoints of a file), with the
flatness feed-forward and the LQR on the error; prints the summary with the tracking statistics
and writes the result (``.npz``) and a plot with the reference in the envelope.

Every option of ``quadrs montecarlo`` but ``--reference`` applies (also from ``--config``), plus
``--shape``, ``--size``, ``--period``, ``--speed``, ``--tolerance``. ``--steps`` defaults to the
trajectory's duration.
"""

from __future__ import annotations

import argparse
import os
from typing import Any, Dict, List

import numpy as np

from .common import UsageError, _positive, _relabel, _text
from .montecarlo import (
    _MC_CHECKS,
    MC_DEFAULTS,
    _floats,
    _mc_settings,
    _vehicle,
    add_study_options,
    build_study,
    run_study,
)

SHAPES = ("figure8", "circle", "waypoints")

TRACK_DEFAULTS: Dict[str, Any] = {
    **MC_DEFAULTS, "steps": None, "position_std": 0.05, "attitude_std": 0.0, "out": "track.npz",
    "plot": "track.png", "shape": None, "size": None, "period": 5.0, "speed": 1.0, "tolerance": 0.1,
}
del TRACK_DEFAULTS["reference"]

_TRACK_CHECKS = {**_MC_CHECKS, "shape": lambda k, v: _shape(k, v), "size": lambda k, v: _sizes(k, v),
                 "period": _positive, "speed": _positive, "tolerance": _positive}


def _shape(label: str, v: Any) -> List[str]:
    """``figure8``, ``circle`` or ``waypoints FILE`` (a flag's words or a TOML string/array)."""
    words = v.split() if isinstance(v, str) else v
    if not isinstance(words, (list, tuple)) or not words or words[0] not in SHAPES:
        raise UsageError(f"{label}: must be figure8, circle or waypoints FILE, got {v!r}")
    want = 2 if words[0] == "waypoints" else 1
    if len(words) != want:
        raise UsageError(f"{label}: {words[0]} takes {'one file' if want == 2 else 'no file'}, got {v!r}")
    return [_text(label, w) for w in words]


def _sizes(label: str, v: Any) -> List[float]:
    vals = [v] if isinstance(v, (int, float)) and not isinstance(v, bool) else v
    if not isinstance(vals, (list, tuple)) or len(vals) not in (1, 2):
        raise UsageError(f"{label}: must be one or two numbers (m), got {v!r}")
    return [_positive(label, x) for x in vals]


def _waypoints(label: str, path: str) -> np.ndarray:
    """Waypoints (M, 3) or (M, 4: yaw) from a text file: one per line, comma- or space-separated
    x y z [yaw] (NED, m, rad); '#' starts a comment."""
    if not os.path.isfile(path):
        raise UsageError(f"{label}: no such file {path!r}")
    try:
        with open(path, encoding="utf-8") as f:
            rows = [r for r in (line.split("#", 1)[0].replace(",", " ").split() for line in f) if r]
        values = [[float(x) for x in r] for r in rows]
    except (ValueError, UnicodeDecodeError) as exc:
        raise UsageError(f"{label}: {path}: not a table of numbers ({exc})") from None
    if len({len(r) for r in values}) > 1:
        raise UsageError(f"{label}: {path}: every line must hold the same columns x y z [yaw]")
    w = np.array(values, dtype=float)
    if w.ndim != 2 or w.shape[1] not in (3, 4):
        raise UsageError(f"{label}: {path}: each line must hold x y z [yaw], got shape {w.shape}")
    return w


def trajectory(s: Dict[str, Any]) -> Any:
    """The trajectory of the settings."""
    from .. import trajectory as tj

    lab = s["_labels"]
    shape = s["shape"]
    if shape is None:
        raise UsageError(f"{lab['shape']}: give the path to track: figure8, circle or waypoints FILE")
    size = s["size"]
    try:
        if shape[0] == "figure8":
            a = (2.0, 1.0) if size is None else (size * 2 if len(size) == 1 else size)
            return tj.Lissajous(amplitude=(a[0], a[1], 0.0), period=s["period"], duration=s["period"])
        if shape[0] == "circle":
            if size is not None and len(size) != 1:
                raise UsageError(f"{lab['size']}: a circle takes one radius, got {size}")
            return tj.Circle(radius=1.0 if size is None else size[0], period=s["period"], duration=s["period"])
        if size is not None:
            raise UsageError(f"{lab['size']}: waypoints take no size (the file has the points)")
        return tj.MinimumSnap(_waypoints(lab["shape"], shape[1]), speed=s["speed"])
    except (ValueError, TypeError) as exc:
        if isinstance(exc, UsageError):
            raise
        raise _relabel(exc, {"waypoints": lab["shape"], "radius": lab["size"], "amplitude": lab["size"],
                             "period": lab["period"], "speed": lab["speed"]}) from None


def cmd_track(args: argparse.Namespace) -> int:
    s = _mc_settings(args, TRACK_DEFAULTS, _TRACK_CHECKS)
    lab = s["_labels"]
    traj = trajectory(s)
    s["_vehicle"] = _vehicle(s)
    duration = traj.t_end
    if s["steps"] is None:
        s["steps"] = max(1, int(np.floor(duration / s["dt"] * (1 + 1e-12))))
    elif s["steps"] * s["dt"] > duration * (1 + 1e-12):
        raise UsageError(f"{lab['steps']}: {s['steps']} steps of {s['dt']:g} s fly past the trajectory's end "
                         f"(t = {duration:g} s)")
    s["reference"] = None
    lab["reference"] = lab["shape"]
    return run_study(s, build_study(s, reference=traj, tolerance=s["tolerance"]))


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``quadrs track`` to the subcommands ``sub``."""
    tr = sub.add_parser("track", help="a Monte Carlo study tracking a trajectory (figure8, circle, waypoints FILE)",
                        description="A dispersed fleet flies a trajectory with the flatness feed-forward and the LQR "
                                    "on the error. Every option can also come from --config FILE.toml (keys as the "
                                    "option names with underscores); flags given on the command line win.")
    a = tr.add_argument
    a("--shape", nargs="+", metavar="SHAPE",
      help="figure8, circle, or waypoints FILE (one waypoint x y z [yaw] per line, NED m, rad)")
    a("--size", type=_floats, help="figure8: amplitudes ax,ay (default 2,1 m); circle: radius (default 1 m)")
    a("--period", type=float, help="figure8 / circle: period and duration, s (default 5)")
    a("--speed", type=float, help="waypoints: mean speed of the time allocation, m/s (default 1)")
    a("--tolerance", type=float, help="a step is within tolerance when |p - p_ref| <= this, m (default 0.1)")
    add_study_options(tr, TRACK_DEFAULTS, steps="the trajectory's duration")
    tr.set_defaults(func=cmd_track, _parser=tr)
    return tr


__all__ = ["cmd_track", "add_parser", "TRACK_DEFAULTS", "SHAPES", "trajectory"]
