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
    effects=False, motor_tau=None, drag=None, drag_quadratic=None, wind=None, turbulence=None, altitude=10.0,
    gust=None, estimator=None, sensors=None, noise=None, sensor_bias_std=0.0, sensor_every=1, sensor_delay=0,
    process_noise=1e-6, motor_tau_dispersion=0.0, drag_dispersion=0.0, wind_speed_dispersion=0.0,
    wind_direction_dispersion=0.0, turbulence_dispersion=0.0, sensor_noise_dispersion=0.0,
    sensor_bias_dispersion=0.0,
)

_DISPERSIONS = ("mass_dispersion", "inertia_dispersion", "arm_dispersion", "yaw_dispersion", "max_force_dispersion",
                "motor_tau_dispersion", "drag_dispersion", "wind_speed_dispersion", "wind_direction_dispersion",
                "turbulence_dispersion", "sensor_noise_dispersion", "sensor_bias_dispersion")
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
    effects=_bool,
    motor_tau=_nonneg,
    drag=lambda k, v: _numbers(k, v, (1, 3)),
    drag_quadratic=_nonneg,
    wind=lambda k, v: _numbers(k, v, (3,)),
    turbulence=_text,
    altitude=_positive,
    gust=lambda k, v: _gusts(k, v),
    estimator=_text,
    sensors=_text,
    noise=lambda k, v: _numbers(k, v, tuple(range(1, 13))),
    sensor_bias_std=_nonneg,
    sensor_every=lambda k, v: _int(k, v, 1),
    sensor_delay=lambda k, v: _int(k, v, 0),
    process_noise=_nonneg,
    **{k: _nonneg for k in _DISPERSIONS + _STDS},
)


def _numbers(label: str, v: Any, sizes: tuple) -> List[float]:
    """A list of numbers of one of the lengths ``sizes`` (a flag's comma list or a TOML array)."""
    if isinstance(v, (int, float)) and not isinstance(v, bool) and 1 in sizes:
        v = [v]
    if isinstance(v, str) or not isinstance(v, (list, tuple)) or len(v) not in sizes:
        want = " or ".join(str(n) for n in sizes)
        raise UsageError(f"{label}: must be {want} comma-separated numbers, got {v!r}")
    return [float(x) for x in _checked(label, _validate.as_float_array, list(v), (1,))]


def _gusts(label: str, v: Any) -> List[List[float]]:
    """Gusts: each AMPLITUDE,NORTH,EAST,DOWN,START,LENGTH (a repeated flag or a TOML array of arrays)."""
    if isinstance(v, (list, tuple)) and v and not isinstance(v[0], (list, tuple)):
        v = [v]
    if not isinstance(v, (list, tuple)):
        raise UsageError(f"{label}: must be AMPLITUDE,NORTH,EAST,DOWN,START,LENGTH, got {v!r}")
    out = []
    for g in v:
        if not isinstance(g, (list, tuple)) or len(g) != 6:
            raise UsageError(f"{label}: each gust is AMPLITUDE,NORTH,EAST,DOWN,START,LENGTH (6 numbers), got {g!r}")
        out.append([float(x) for x in _checked(label, _validate.as_float_array, list(g), (1,))])
    return out


def _vehicle_effects(p: QuadParams, s: Dict[str, Any], lab: Dict[str, str]) -> QuadParams:
    """The nominal vehicle with the effect flags applied (--effects first: the preset's values)."""
    try:
        if s["effects"]:
            if s["params"]:
                raise UsageError(f"{lab['effects']}: takes a preset's effect values; with {lab['params']} set "
                                 f"the effects in the file")
            p = QuadParams.preset(s["preset"], effects=True, layout=p.layout)
        changes: Dict[str, Any] = {}
        if s["motor_tau"] is not None:
            changes["motor_tau"] = s["motor_tau"]
        if s["drag"] is not None:
            d = s["drag"]
            changes["drag"] = tuple(d * 3 if len(d) == 1 else d)
        if s["drag_quadratic"] is not None:
            changes["drag_quadratic"] = s["drag_quadratic"]
        return p.replace(**changes) if changes else p
    except (ValueError, TypeError) as exc:
        if isinstance(exc, UsageError):
            raise
        raise _relabel(exc, {"motor_tau": lab["motor_tau"], "drag": lab["drag"], "drag[0]": lab["drag"],
                             "drag[1]": lab["drag"], "drag[2]": lab["drag"],
                             "drag_quadratic": lab["drag_quadratic"]}) from None


def _estimator(p: QuadParams, s: Dict[str, Any], lab: Dict[str, str]) -> Any:
    """(K, filter) of --estimator kf: LQR and a steady-state Kalman filter designed on the exact
    period model of the linear plant with the study's disturbances plus --process-noise on every
    state (so the filter keeps listening to its sensors), read by --sensors; (None, None) without."""
    from ..control import default_weights
    from ..estimation import Sensors, lqg, period_model

    extra = ("noise", "sensors", "sensor_bias_std", "sensor_every", "sensor_delay")
    if s["estimator"] is None:
        for k in extra:
            if s[k] != MC_DEFAULTS[k]:
                raise UsageError(f"{lab[k]}: sensors feed an estimator; give {lab['estimator']} kf")
        return None, None
    if s["estimator"] not in ("kf", "ekf"):
        raise UsageError(f"{lab['estimator']}: must be 'kf' (the steady-state Kalman filter) or 'ekf' (the extended "
                         f"one), got {s['estimator']!r}")
    if s["estimator"] == "ekf" and s["plant"] != "nonlinear":
        raise UsageError(f"{lab['estimator']}: the extended Kalman filter flies on the nonlinear plant "
                         f"({lab['plant']} nonlinear)")
    kinds = set((s["sensors"] or "outputs").replace(" ", "").split(","))
    unknown = sorted(kinds - {"outputs", "gyro", "velocity"})
    if unknown:
        raise UsageError(f"{lab['sensors']}: unknown sensors {unknown}; expected outputs, gyro, velocity")
    try:
        sens = Sensors(gyro="gyro" in kinds, velocity="velocity" in kinds,
                       noise=None if s["noise"] is None else (s["noise"][0] if len(s["noise"]) == 1 else s["noise"]),
                       bias_std=s["sensor_bias_std"], every=s["sensor_every"], delay=s["sensor_delay"])
        Phi, Gamma, Qd = period_model(p, s["dt"], s["control_every"], s["force_std"], s["torque_std"])
        Qn = Qd + s["process_noise"] ** 2 * np.eye(12)
        K, steady = lqg((Phi, Gamma), *default_weights(p), Qn, G=np.eye(12), sensors=sens)
        kf: Any = steady
        if s["estimator"] == "ekf":
            from ..estimation import ExtendedKalmanFilter

            kf = ExtendedKalmanFilter(p, sens, Qn)
    except (ValueError, TypeError) as exc:
        raise _relabel(exc, {"sensors.noise": lab["noise"], "sensors.bias_std": lab["sensor_bias_std"],
                             "sensors.every": lab["sensor_every"], "sensors.delay": lab["sensor_delay"],
                             "QN": lab["process_noise"], "sensors": lab["sensors"]}) from None
    return K, kf


def _study_wind(s: Dict[str, Any], lab: Dict[str, str]) -> Any:
    """The study's wind from --wind, --turbulence, --altitude, --gust (None: still air)."""
    from ..wind import Dryden, Gust, Wind

    if s["wind"] is None and s["turbulence"] is None and s["gust"] is None:
        return None
    try:
        turb = None
        if s["turbulence"] is not None and not any(s["wind"] or ()):
            raise UsageError(f"{lab['turbulence']}: needs a mean wind ({lab['wind']}) to carry it past the vehicle")
        if s["turbulence"] is not None:
            try:
                turb = Dryden(intensity=s["turbulence"], altitude=s["altitude"])
            except (ValueError, TypeError) as exc:
                raise _relabel(exc, {"intensity": lab["turbulence"], "altitude": lab["altitude"]}) from None
        gusts = []
        for g in s["gust"] or ():
            try:
                gusts.append(Gust(g[0], direction=tuple(g[1:4]), start=g[4], length=g[5]))
            except (ValueError, TypeError) as exc:
                raise UsageError(f"{lab['gust']}: {exc}") from None
        mean: Any = tuple(s["wind"] or (0.0, 0.0, 0.0))  # any length: Wind words the error
        return Wind(mean=mean, turbulence=turb, gusts=tuple(gusts))
    except ValueError as exc:
        if isinstance(exc, UsageError):
            raise
        raise _relabel(exc, {"mean": lab["wind"], "turbulence": lab["turbulence"]}) from None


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


def _mc_settings(args: argparse.Namespace, defaults: Dict[str, Any] = MC_DEFAULTS,
                 checks: Dict[str, Callable[[str, Any], Any]] = _MC_CHECKS) -> Dict[str, Any]:
    """Defaults < --config FILE.toml < explicit flags, every value checked and named.

    Returns the settings and, under ``"_labels"``, where each came from (its flag, or
    ``FILE: key`` for a value of the configuration file)."""
    out, labels = _settings(args, defaults, checks)
    if out["scheduler"] is not None and out["workers"] is not None:
        raise UsageError(f"{labels['workers']}: give either a scheduler (a running cluster) or workers (a local one)")
    out["_labels"] = labels
    return out


def cmd_montecarlo(args: argparse.Namespace) -> int:
    s = _mc_settings(args)
    return run_study(s, build_study(s))


def _vehicle(s: Dict[str, Any]) -> QuadParams:
    """The nominal vehicle of the settings (--preset or --params, --layout, the effect flags)."""
    lab = s["_labels"]
    try:
        p = _read_params(lab["params"], s["params"]) if s["params"] else QuadParams.preset(s["preset"])
        if s["layout"]:
            p = p.replace(layout=s["layout"])
    except (ValueError, TypeError) as exc:
        if isinstance(exc, UsageError):
            raise
        raise _relabel(exc, {"name": lab["preset"], "layout": lab["layout"]}) from None
    return _vehicle_effects(p, s, lab)


def build_study(s: Dict[str, Any], reference: Any = None, **extra: Any) -> Any:
    """The study of the settings ``s`` (:func:`_mc_settings`); ``reference``: a trajectory to
    track instead of the ``reference`` setting; ``extra``: more MonteCarlo arguments (tolerance)."""
    from ..control import Envelope
    from ..montecarlo import Dispersion, Disturbance, InitialState, MonteCarlo

    lab = s["_labels"]
    p = s["_vehicle"] if "_vehicle" in s else _vehicle(s)
    wind = _study_wind(s, lab)
    K, kf = _estimator(p, s, lab)
    std = [s["position_std"]] * 3 + [s["velocity_std"]] * 3 + [s["attitude_std"]] * 3 + [s["rate_std"]] * 3
    names = _api_names(lab)
    try:
        return MonteCarlo(
            p, plant=s["plant"], dt=s["dt"], steps=s["steps"], runs=s["runs"], seed=s["seed"],
            reference=np.asarray(s["reference"], dtype=float) if reference is None else reference,
            dispersion=Dispersion(mass=s["mass_dispersion"], inertia=s["inertia_dispersion"],
                                  arm=s["arm_dispersion"], yaw_coeff=s["yaw_dispersion"],
                                  max_rotor_force=s["max_force_dispersion"], kind=s["dispersion_kind"],
                                  motor_tau=s["motor_tau_dispersion"], drag=s["drag_dispersion"],
                                  wind_speed=s["wind_speed_dispersion"],
                                  wind_direction=s["wind_direction_dispersion"],
                                  turbulence=s["turbulence_dispersion"],
                                  sensor_noise=s["sensor_noise_dispersion"],
                                  sensor_bias=s["sensor_bias_dispersion"]),
            initial=InitialState(std=std),
            disturbance=Disturbance(force_std=s["force_std"], torque_std=s["torque_std"]),
            envelope=Envelope(max_tilt=s["max_tilt"], max_position=s["max_position"]),
            control_every=s["control_every"],
            wind=wind,
            controller=K,
            estimator=kf,
            **extra,
        )
    except (ValueError, TypeError) as exc:
        raise _relabel(exc, names) from None


def _api_names(lab: Dict[str, str]) -> Dict[str, str]:
    """The API's argument names and the flags (or file keys) that set them."""
    return {
        "dt": lab["dt"], "steps": lab["steps"], "runs": lab["runs"], "seed": lab["seed"], "plant": lab["plant"],
        "reference": lab["reference"], "control_every": lab["control_every"], "kind": lab["dispersion_kind"],
        "dispersion.mass": lab["mass_dispersion"], "dispersion.inertia": lab["inertia_dispersion"],
        "dispersion.arm": lab["arm_dispersion"], "dispersion.yaw_coeff": lab["yaw_dispersion"],
        "dispersion.max_rotor_force": lab["max_force_dispersion"], "max_tilt": lab["max_tilt"],
        "max_position": lab["max_position"], "disturbance.force_std": lab["force_std"],
        "disturbance.torque_std": lab["torque_std"], "controller": lab["dt"],
        "dispersion.motor_tau": lab["motor_tau_dispersion"], "dispersion.drag": lab["drag_dispersion"],
        "dispersion.wind_speed": lab["wind_speed_dispersion"],
        "dispersion.wind_direction": lab["wind_direction_dispersion"],
        "dispersion.turbulence": lab["turbulence_dispersion"],
        "dispersion.sensor_noise": lab["sensor_noise_dispersion"],
        "dispersion.sensor_bias": lab["sensor_bias_dispersion"],
        "tolerance": lab.get("tolerance", "--tolerance"),
    }


def run_study(s: Dict[str, Any], mc: Any) -> int:
    """Run ``mc`` as the settings say (locally or on Dask), print the summary (or JSON), write
    the result and the plot."""
    lab = s["_labels"]
    out = _output(lab["out"], s["out"], s["force"], "npz")
    plot = None if s["no_plot"] else _output(lab["plot"], s["plot"], s["force"], "image")
    if out and plot and os.path.abspath(out) == os.path.abspath(plot):
        raise UsageError(f"{lab['plot']}: the same file as {lab['out']}")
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
        names = _api_names(lab)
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
    add_study_options(mc)
    mc.add_argument("--reference", type=_floats, help="hover setpoint x,y,z,yaw (default 0,0,0,0)")
    mc.set_defaults(func=cmd_montecarlo, _parser=mc)
    return mc


def add_study_options(mc: argparse.ArgumentParser, defaults: Dict[str, Any] = MC_DEFAULTS,
                      steps: str = "1000") -> None:
    """The options of a study (every one but the reference), shared by ``montecarlo`` and
    ``track`` (whose ``defaults`` differ in the start's spread and the output files)."""
    d = defaults
    out = os.path.splitext(d["out"])[0]
    a = mc.add_argument
    a("--config", metavar="FILE.toml", help="take the options from a TOML file")
    a("--preset", choices=presets(), default=None, help="nominal vehicle (default f450)")
    a("--params", metavar="FILE.toml", default=None, help="nominal vehicle from a TOML file")
    a("--layout", choices=("plus", "x"), default=None)
    a("--runs", type=int, help="number of runs (default 10000)")
    a("--steps", type=int, help=f"steps per run (default {steps})")
    a("--dt", type=float, help="plant step, s (default 0.002)")
    a("--seed", type=int, help="seed (default 7)")
    a("--plant", choices=("nonlinear", "linear"), help="plant model (default nonlinear)")
    a("--mass-dispersion", type=float, help="relative mass dispersion (default 0.1)")
    a("--inertia-dispersion", type=float, help="relative inertia dispersion (default 0.1)")
    a("--arm-dispersion", type=float, help="relative arm dispersion (default 0)")
    a("--yaw-dispersion", type=float, help="relative yaw-coefficient dispersion (default 0)")
    a("--max-force-dispersion", type=float, help="relative rotor-limit dispersion (default 0)")
    a("--dispersion-kind", choices=("uniform", "normal"), help="uniform half-width or normal std (default uniform)")
    a("--position-std", type=float, help=f"initial position std per axis, m (default {d['position_std']:g})")
    a("--velocity-std", type=float, help="initial velocity std, m/s (default 0)")
    a("--attitude-std", type=float, help=f"initial roll/pitch/yaw std, rad (default {d['attitude_std']:g})")
    a("--rate-std", type=float, help="initial body-rate std, rad/s (default 0)")
    a("--force-std", type=float, help="white force disturbance std per axis, N (default 0)")
    a("--torque-std", type=float, help="white torque disturbance std per axis, N m (default 0)")
    a("--effects", action="store_true", default=None, help="the preset's sourced motor lag and drag (off by default)")
    a("--motor-tau", type=float, help="rotor time constant, s (default 0: instant)")
    a("--drag", type=_floats, help="rotor drag kx,ky,kz (or one value for the three), N s/m (default 0)")
    a("--drag-quadratic", type=float, help="parasitic drag 1/2 rho Cd A, kg/m (default 0)")
    a("--wind", type=_floats, help="mean wind north,east,down, m/s (felt through drag only)")
    a("--turbulence", choices=("light", "moderate", "severe"), help="Dryden turbulence intensity")
    a("--altitude", type=float, help="altitude of the Dryden scales, m (default 10)")
    a("--gust", type=_floats, action="append",
      help="a 1-cos gust AMPLITUDE,NORTH,EAST,DOWN,START,LENGTH (m/s, direction, s, s); repeatable")
    a("--estimator", choices=("kf", "ekf"),
      help="output feedback: LQG with a steady-state (kf) or extended (ekf) Kalman filter (default: full state)")
    a("--sensors", help="what the filter measures: outputs (x, y, z, roll, pitch, yaw), plus gyro and/or velocity, "
                        "e.g. outputs,gyro (default outputs)")
    a("--noise", type=_floats, help="sensor noise std, one value or one per output (default: the Sensors defaults)")
    a("--sensor-bias-std", type=float, help="std of each run's random sensor bias (default 0)")
    a("--sensor-every", type=int, help="sensor sample period in plant steps (default 1)")
    a("--sensor-delay", type=int, help="sensor delay in samples (default 0)")
    a("--process-noise", type=float, help="the filter's extra process-noise std on every state (default 1e-6)")
    a("--motor-tau-dispersion", type=float, help="relative motor time-constant dispersion (default 0)")
    a("--drag-dispersion", type=float, help="relative dispersion of each drag coefficient (default 0)")
    a("--wind-speed-dispersion", type=float, help="relative mean-wind speed dispersion (default 0)")
    a("--wind-direction-dispersion", type=float, help="mean-wind direction dispersion, degrees (default 0)")
    a("--turbulence-dispersion", type=float, help="relative turbulence-intensity dispersion (default 0)")
    a("--sensor-noise-dispersion", type=float,
      help="relative dispersion of each sensor output's noise std, per run (default 0; needs --estimator)")
    a("--sensor-bias-dispersion", type=float,
      help="relative dispersion of each sensor output's bias, per run (default 0; needs --estimator)")
    a("--max-tilt", type=float, help=f"envelope: largest |roll|, |pitch| (default {_core.ENVELOPE_DEFAULT[0]:g} rad)")
    a("--max-position", type=float, help="envelope: largest |x|, |y|, |z| (default 1000 m)")
    a("--control-every", type=int, help="control period in plant steps (default 1)")
    a("--keep", type=int, help="runs kept in full for the plot (default 16)")
    a("--threads", type=int, help="worker threads (default: all cores)")
    a("--chunk-runs", type=int, help="runs per chunk (default: automatic)")
    a("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask scheduler")
    a("--workers", type=int, help="start a local Dask cluster with this many worker processes (>= 1)")
    a("--out", help=f"result file, .npz (default {out}.npz; '' for none)")
    a("--plot", help=f"plot file (default {out}.png)")
    a("--no-plot", action="store_true", default=None, help="do not write a plot")
    a("--no-progress", action="store_true", default=None, help="no progress bar")
    a("--json", action="store_true", default=None, help="print the metrics as JSON instead of the table")
    a("--force", action="store_true", default=None, help="replace existing --out / --plot files")
