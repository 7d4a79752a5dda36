"""The ``quadrs`` command line: ``quadrs model``, ``demo``, ``montecarlo``, ``validity`` (and
``python -m quadrs``).

Exit status: 0 on success; 2 for a bad flag or configuration value, printed as one line that
names the flag (``--dt: must be > 0, got 0``) or the file and key
(``study.toml: json: must be true or false, got 'false'``), with no traceback; 130 when
interrupted. Every argument, and every output path (its directory exists and is writable; an
existing file is refused without ``--force``), is checked before any work is done.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

import numpy as np

from . import _validate
from .params import QuadParams, presets


class UsageError(ValueError):
    """A bad flag, configuration value or output path; the message starts with its name."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``quadrs demo: error: --dt: ...`` (no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        m = re.match(r"argument ([^:]+): (.*)", message, re.S)
        if m:
            message = f"{m.group(1).split('/')[0]}: {m.group(2)}"
        m = re.match(r"unrecognized arguments: (.*)", message, re.S)
        if m:
            message = f"{m.group(1).split()[0]}: unknown option (unrecognized arguments: {m.group(1)})"
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _relabel(exc: BaseException, names: Mapping[str, str]) -> UsageError:
    """An API error ``"arg: what"`` as a usage error naming the flag or key ``names[arg]``."""
    msg = str(exc)
    arg, sep, rest = msg.partition(": ")
    if sep and arg in names:
        return UsageError(f"{names[arg]}: {rest}")
    return UsageError(msg)


def _checked(label: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(label, *args)`` (a check of :mod:`quadrs._validate`) with its error as a usage error."""
    try:
        return fn(label, *args)
    except (TypeError, ValueError) as exc:
        raise UsageError(str(exc)) from None


def _positive(label: str, v: Any) -> float:
    return _checked(label, _validate.positive_float, v)


def _nonneg(label: str, v: Any) -> float:
    x = _checked(label, _validate.real, v)
    if x < 0:
        raise UsageError(f"{label}: must be >= 0, got {x}")
    return x


def _int(label: str, v: Any, minimum: int = 0) -> int:
    return _checked(label, _validate.count, v, minimum)


def _bool(label: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise UsageError(f"{label}: must be true or false, got {v!r}")
    return v


def _text(label: str, v: Any) -> str:
    if not isinstance(v, str):
        raise UsageError(f"{label}: must be a string, got {v!r}")
    return v


def _output(label: str, path: Any, force: bool, kind: str = "file") -> Optional[str]:
    """Check an output path before any work: a string ('' for none), its directory exists and is
    writable, it is not a directory, and it does not exist unless ``force``; ``kind="npz"``: a
    result file (the rules of :meth:`MonteCarloResult.save`), ``"image"``: a known image type."""
    path = _text(label, path)
    if not path:
        return None
    if kind == "npz":
        from .mc_result import _check_save_path

        try:
            _check_save_path(path, True)  # the rules of save (.npz); existing files are checked below
        except (OSError, ValueError, TypeError) as exc:
            raise _relabel(exc, {"path": label}) from None
    elif kind == "image":
        _checked(label, _validate.image_path, path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise UsageError(f"{label}: the directory {directory} does not exist")
    if os.path.isdir(path):
        raise UsageError(f"{label}: {path} is a directory")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise UsageError(f"{label}: cannot write in {directory}")
    if not force and os.path.lexists(path):
        raise UsageError(f"{label}: {path} exists; use --force to replace it")
    return path


#: QuadParams fields named by an error, as the flags that set them.
_VEHICLE_FLAGS = {"layout": "--layout", "max_rotor_force": "--max-rotor-force"}


def _read_params(label: str, path: Any) -> QuadParams:
    """The vehicle of a TOML file; errors name ``label``, the file and the key."""
    path = _text(label, path)
    try:
        return QuadParams.from_toml(path)
    except OSError as exc:
        raise UsageError(f"{label}: cannot read {path}: {exc.strerror or exc}") from None
    except (ValueError, TypeError) as exc:
        msg = str(exc)
        if msg.startswith("path: "):  # the file itself (not TOML)
            raise UsageError(f"{label}: {msg[len('path: '):]}") from None
        raise UsageError(f"{label}: {path}: {msg}") from None  # a key of the file


def _add_vehicle_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="f450", choices=presets(), help="vehicle preset (default f450)")
    p.add_argument("--params", metavar="FILE.toml", help="vehicle parameters from a TOML file (overrides --preset)")
    p.add_argument("--layout", choices=("plus", "x"), help="rotor layout (default: the preset's)")


def _vehicle(args: argparse.Namespace) -> QuadParams:
    p = _read_params("--params", args.params) if args.params else QuadParams.preset(args.preset)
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
    from .control import closed_loop, default_weights, dlqr
    from .statespace import model_6dof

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
        print(f"{label:<8}{m['rise']:>10.3f}{m['overshoot']:>10.1f}%{m['settle']:>12.3f}{sign * cl.x[-1, j]:>10.4f}")
    tilt = float(np.abs(cl.x[:, 6:8]).max())
    sat = cl.saturated.any(axis=1)
    print()
    print(f"max tilt: {tilt:.3f} rad ({np.degrees(tilt):.1f} deg); rotor saturation: {int(sat.sum())} of {T} steps "
          f"({sat.mean() * 100:.1f} %); rotor forces {cl.F.min():.3f} … {cl.F.max():.3f} N (hover {p.hover_force:.3f} N)")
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


# -- quadrs montecarlo ---------------------------------------------------------------------------

MC_DEFAULTS: Dict[str, Any] = dict(
    preset="f450", params=None, layout=None, runs=10_000, steps=1000, dt=2e-3, seed=7, plant="nonlinear",
    mass_dispersion=0.1, inertia_dispersion=0.1, arm_dispersion=0.0, yaw_dispersion=0.0,
    max_force_dispersion=0.0, dispersion_kind="uniform", position_std=0.5, velocity_std=0.0,
    attitude_std=0.2, rate_std=0.0, force_std=0.0, torque_std=0.0, reference=[0.0, 0.0, 0.0, 0.0],
    max_tilt=1.4, max_position=1000.0, control_every=1, keep=16, threads=None, chunk_runs=None,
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


def _flag(key: str) -> str:
    return "--" + key.replace("_", "-")


def _mc_settings(args: argparse.Namespace) -> Dict[str, Any]:
    """Defaults < --config FILE.toml < explicit flags, every value checked and named.

    Returns the settings and, under ``"_labels"``, where each came from (its flag, or
    ``FILE: key`` for a value of the configuration file)."""
    cfg: Dict[str, Any] = {}
    if args.config:
        if sys.version_info >= (3, 11):
            import tomllib
        else:  # pragma: no cover - Python < 3.11
            import tomli as tomllib

        name = _text("--config", args.config)
        try:
            with open(name, "rb") as f:
                cfg = tomllib.load(f)
        except OSError as exc:
            raise UsageError(f"--config: cannot read {name}: {exc.strerror or exc}") from None
        except tomllib.TOMLDecodeError as exc:
            raise UsageError(f"--config: cannot read {name}: not valid TOML ({exc})") from None
        cfg = {k.replace("-", "_"): v for k, v in cfg.items()}
        unknown = sorted(set(cfg) - set(MC_DEFAULTS))
        if unknown:
            raise UsageError(f"--config: {name}: unknown key(s) {unknown}; known: {sorted(MC_DEFAULTS)}")
    for key, v in cfg.items():  # every value of the file is checked, also those a flag overrides
        _MC_CHECKS[key](f"{args.config}: {key}", v)
    out: Dict[str, Any] = {}
    labels: Dict[str, str] = {}
    for key, default in MC_DEFAULTS.items():
        v = getattr(args, key, None)
        if v is not None:
            out[key], labels[key] = v, _flag(key)
        elif key in cfg:
            out[key], labels[key] = cfg[key], f"{args.config}: {key}"
        else:
            out[key], labels[key] = default, _flag(key)
        if out[key] is not None:
            out[key] = _MC_CHECKS[key](labels[key], out[key])
    if out["scheduler"] is not None and out["workers"] is not None:
        raise UsageError(f"{labels['workers']}: give either a scheduler (a running cluster) or workers (a local one)")
    out["_labels"] = labels
    return out


def cmd_montecarlo(args: argparse.Namespace) -> int:
    from .control import Envelope
    from .montecarlo import Dispersion, Disturbance, InitialState, MonteCarlo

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
        raise _relabel(exc, {"preset": lab["preset"], "layout": lab["layout"]}) from None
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
        from .distributed import make_client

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


# -- quadrs validity ----------------------------------------------------------------------------


def _amplitude_list(text: str) -> List[float]:
    try:
        vals = [float(s) for s in text.replace(" ", "").split(",") if s]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers in rad, e.g. 0.1,0.2,0.5; got {text!r}")
    if not vals:
        raise argparse.ArgumentTypeError("at least one amplitude is needed")
    return vals


def configure_validity_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the options of ``quadrs validity`` to ``parser`` (and make :func:`cmd_validity` its handler)."""
    from .validity import _AXES, _MODES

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
    from .validity import validity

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


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="quadrs", description="Quadcopter state-space models and simulation.")
    sub = parser.add_subparsers(dest="command", required=True)

    pm = sub.add_parser("model", help="print the model matrices with state/input names")
    _add_vehicle_args(pm)
    pm.add_argument("--dof", type=int, choices=(3, 6), default=6)
    pm.add_argument("--inputs", choices=("wrench", "rotor"), default="wrench", help="6DOF inputs (default wrench)")
    pm.add_argument("--dt", type=float, help="discretize with this step (s)")
    pm.add_argument("--method", choices=("zoh", "euler", "tustin"), default="zoh")
    pm.add_argument("--json", action="store_true", help="print JSON")
    pm.set_defaults(func=cmd_model, _parser=pm)

    pd = sub.add_parser("demo", help="LQR step of 1 m in x, y, z on the nonlinear model: table and plot")
    _add_vehicle_args(pd)
    pd.add_argument("--duration", type=float, default=6.0, help="seconds (default 6)")
    pd.add_argument("--dt", type=float, default=2e-3, help="plant and control step (default 0.002 s)")
    pd.add_argument("--max-rotor-force", type=float, help="rotor force limit (N) to fly with")
    pd.add_argument("--plot", default="demo.png", help="PNG to write (default demo.png)")
    pd.add_argument("--no-plot", action="store_true", help="do not write a plot")
    pd.add_argument("--force", action="store_true", help="replace an existing --plot file")
    pd.set_defaults(func=cmd_demo, _parser=pd)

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
    a("--workers", type=int, help="start a local Dask cluster with this many worker processes (>= 1)")
    a("--out", help="result file, .npz (default mc.npz; '' for none)")
    a("--plot", help="plot file (default mc.png)")
    a("--no-plot", action="store_true", default=None, help="do not write a plot")
    a("--no-progress", action="store_true", default=None, help="no progress bar")
    a("--json", action="store_true", default=None, help="print the metrics as JSON instead of the table")
    a("--force", action="store_true", default=None, help="replace existing --out / --plot files")
    mc.set_defaults(func=cmd_montecarlo, _parser=mc)

    pv = sub.add_parser("validity", help="how far the paper's linear model can be trusted: linear vs nonlinear "
                                         "over a sweep of tilt amplitudes")
    configure_validity_parser(pv)
    pv.set_defaults(_parser=pv)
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
