"""``quadrs montecarlo``: a Monte Carlo study of the LQR closed loop, from flags or a
``--config FILE.toml`` (flags win), run locally or on a Dask cluster (``--scheduler``,
``--workers``); prints the summary (or JSON) and writes the result (``.npz``) and a plot."""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any, Callable, Dict, List

import numpy as np

from .. import _core, _validate
from ..params import QuadParams, presets
from .common import (
    UsageError,
    _bool,
    _checked,
    _int,
    _nonneg,
    _output,
    _positive,
    _read_params,
    _relabel,
    _settings,
    _text,
)

MC_DEFAULTS: Dict[str, Any] = dict(
    preset="f450", params=None, layout=None, runs=10_000, steps=1000, dt=2e-3, seed=7, plant="nonlinear",
    mass_dispersion=0.1, inertia_dispersion=0.1, arm_dispersion=0.0, yaw_dispersion=0.0,
    max_force_dispersion=0.0, dispersion_kind="uniform", position_std=0.5, velocity_std=0.0,
    attitude_std=0.2, rate_std=0.0, force_std=0.0, torque_std=0.0, reference=[0.0, 0.0, 0.0, 0.0],
    max_tilt=_core.ENVELOPE_DEFAULT[0], max_position=_core.ENVELOPE_DEFAULT[1], control_every=1, keep=16,
    threads=None, chunk_runs=None,
    out="mc.npz", plot="mc.png", no_plot=False, no_progress=False, json=False, scheduler=None, workers=None,
    force=False,
)

_DISPERSIONS = ("mass_dispersion", "inertia_dispersion", "arm_dispersion", "yaw_dispersion", "max_force_dispersion")
_STDS = ("position_std", "velocity_std", "attitude_std", "rate_std", "force_std", "torque_std")

#: How each setting is checked (the value may come from a flag or a TOML file: types are strict).
#: The allowed values of names and bounds (presets, plants, layouts, dispersion kinds and limits,
#: envelope bounds) are the API's own rules: its errors are relabelled with the flag or key.
_MC_CHECKS: Dict[str, Callable[[str, Any], Any]] = dict(
    preset=_text,
    params=_text,
    layout=_text,
    runs=lambda k, v: _int(k, v, 1),
    steps=lambda k, v: _int(k, v, 1),
    dt=_positive,
    seed=lambda k, v: _checked(k, _validate.count, v, 0, 2**64 - 1),
    plant=_text,
    dispersion_kind=_text,
    reference=lambda k, v: _reference4(k, v),
    max_tilt=lambda k, v: v,  # Envelope checks it (a number > 0, inf allowed)
    max_position=lambda k, v: v,
    control_every=lambda k, v: _int(k, v, 1),
    keep=lambda k, v: _int(k, v, 0),
    threads=lambda k, v: _int(k, v, 1),
    chunk_runs=lambda k, v: _int(k, v, 1),
    out=_text,
    plot=_text,
    no_plot=_bool,
    no_progress=_bool,
    json=_bool,
    force=_bool,
    scheduler=lambda k, v: _scheduler(k, v),
    workers=lambda k, v: _int(k, v, 1),
    **{k: _nonneg for k in _DISPERSIONS + _STDS},
)


def _reference4(label: str, v: Any) -> List[float]:
    if isinstance(v, str) or not isinstance(v, (list, tuple)) or len(v) != 4:
        raise UsageError(f"{label}: must be 4 numbers x, y, z, yaw, got {v!r}")
    return [float(x) for x in _checked(label, _validate.as_float_array, v, (1,))]


def _scheduler(label: str, v: Any) -> str:
    if not isinstance(v, str) or not v:
        raise UsageError(f"{label}: must be a scheduler address like tcp://HOST:8786, got {v!r}")
    return v


def _floats(text: str) -> List[float]:
    try:
        return [float(v) for v in str(text).replace(" ", "").split(",") if v]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from exc


def _mc_settings(args: argparse.Namespace) -> Dict[str, Any]:
    """Defaults < --config FILE.toml < explicit flags, every value checked and named.

    Returns the settings and, under ``"_labels"``, where each came from (its flag, or
    ``FILE: key`` for a value of the configuration file)."""
    out, labels = _settings(args, MC_DEFAULTS, _MC_CHECKS)
    if out["scheduler"] is not None and out["workers"] is not None:
        raise UsageError(f"{labels['workers']}: give either a scheduler (a running cluster) or workers (a local one)")
    out["_labels"] = labels
    return out


def cmd_montecarlo(args: argparse.Namespace) -> int:
    from ..control import Envelope
    from ..montecarlo import Dispersion, Disturbance, InitialState, MonteCarlo

    s = _mc_settings(args)
    lab = s["_labels"]
    out = _output(lab["out"], s["out"], s["force"], "npz")
    plot = None if s["no_plot"] else _output(lab["plot"], s["plot"], s["force"], "image")
    if out and plot and os.path.abspath(out) == os.path.abspath(plot):
        raise UsageError(f"{lab['plot']}: the same file as {lab['out']}")
    try:
        p = _read_params(lab["params"], s["params"]) if s["params"] else QuadParams.preset(s["preset"])
        if s["layout"]:
            p = p.replace(layout=s["layout"])
    except (ValueError, TypeError) as exc:
        if isinstance(exc, UsageError):
            raise
        raise _relabel(exc, {"name": lab["preset"], "layout": lab["layout"]}) from None
    std = [s["position_std"]] * 3 + [s["velocity_std"]] * 3 + [s["attitude_std"]] * 3 + [s["rate_std"]] * 3
    names = {
        "dt": lab["dt"], "steps": lab["steps"], "runs": lab["runs"], "seed": lab["seed"], "plant": lab["plant"],
        "reference": lab["reference"], "control_every": lab["control_every"], "kind": lab["dispersion_kind"],
        "dispersion.mass": lab["mass_dispersion"], "dispersion.inertia": lab["inertia_dispersion"],
        "dispersion.arm": lab["arm_dispersion"], "dispersion.yaw_coeff": lab["yaw_dispersion"],
        "dispersion.max_rotor_force": lab["max_force_dispersion"], "max_tilt": lab["max_tilt"],
        "max_position": lab["max_position"], "disturbance.force_std": lab["force_std"],
        "disturbance.torque_std": lab["torque_std"], "controller": lab["dt"],
    }
    try:
        mc = MonteCarlo(
            p, plant=s["plant"], reference=np.asarray(s["reference"], dtype=float), dt=s["dt"], steps=s["steps"],
            runs=s["runs"], seed=s["seed"],
            dispersion=Dispersion(mass=s["mass_dispersion"], inertia=s["inertia_dispersion"],
                                  arm=s["arm_dispersion"], yaw_coeff=s["yaw_dispersion"],
                                  max_rotor_force=s["max_force_dispersion"], kind=s["dispersion_kind"]),
            initial=InitialState(std=std),
            disturbance=Disturbance(force_std=s["force_std"], torque_std=s["torque_std"]),
            envelope=Envelope(max_tilt=s["max_tilt"], max_position=s["max_position"]),
            control_every=s["control_every"],
        )
    except (ValueError, TypeError) as exc:
        raise _relabel(exc, names) from None
    client = cluster = None
    if s["scheduler"] is not None or s["workers"] is not None:
        from ..distributed import make_client

        where = lab["scheduler"] if s["scheduler"] is not None else lab["workers"]
        try:
            client, cluster = make_client(scheduler=s["scheduler"], workers=s["workers"])
        except (ValueError, TypeError, OSError, RuntimeError) as exc:  # OSError: a scheduler that does not answer
            raise UsageError(f"{where}: cannot start or reach the Dask cluster ({exc})") from None
    t0 = time.perf_counter()
    try:
        res = mc.run(progress=not s["no_progress"], threads=s["threads"], keep=s["keep"], chunk_runs=s["chunk_runs"],
                     client=client)
    except (ValueError, TypeError, MemoryError) as exc:  # e.g. sizes checked before the first step
        names.update(keep=lab["keep"], threads=lab["threads"], chunk_runs=lab["chunk_runs"])
        raise _relabel(exc, names) from None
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
    if out:
        print(f"results written to {res.save(out, overwrite=s['force'])}")
    if plot:
        try:
            res.plot(plot)
            print(f"plot written to {plot}")
        except ImportError as exc:
            print(f"({exc}: no plot)")
    return 0



def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> argparse.ArgumentParser:
    """Add ``quadrs montecarlo`` to the subcommands ``sub``."""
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
    a("--max-tilt", type=float, help=f"envelope: largest |roll|, |pitch| (default {_core.ENVELOPE_DEFAULT[0]:g} rad)")
    a("--max-position", type=float, help="envelope: largest |x|, |y|, |z| (default 1000 m)")
    a("--control-every", type=int, help="control period in plant steps (default 1)")
    a("--keep", type=int, help="runs kept in full for the plot (default 16)")
    a("--threads", type=int, help="worker threads (default: all cores)")
    a("--chunk-runs", type=int, help="runs per chunk (default: automatic)")
    a("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask scheduler")
    a("--workers", type=int, help="start a local Dask cluster with this many worker processes (>= 1)")
    a("--out", help="result file, .npz (default mc.npz; '' for none)")
    a("--plot", help="plot file (default mc.png)")
    a("--no-plot", action="store_true", default=None, help="do not write a plot")
    a("--no-progress", action="store_true", default=None, help="no progress bar")
    a("--json", action="store_true", default=None, help="print the metrics as JSON instead of the table")
    a("--force", action="store_true", default=None, help="replace existing --out / --plot files")
    mc.set_defaults(func=cmd_montecarlo, _parser=mc)
    return mc
