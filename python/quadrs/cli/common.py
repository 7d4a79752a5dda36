"""What every ``quadrs`` command shares: the usage error (exit status 2, one line naming the flag
or the file and key), the one-line argparse errors, the strict type checks of values from flags
or TOML files, the layering of defaults, ``--config FILE.toml`` and flags, the output-path
checks, the relabelling of API errors with the flag or key, and the vehicle options.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from typing import Any, Callable, Dict, Mapping, Optional, Tuple

from .. import _validate
from ..params import QuadParams, presets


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


def _flag(key: str) -> str:
    return "--" + key.replace("_", "-")


# -- strict checks of one value (from a flag or a TOML file) ---------------------------------------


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


# -- --config FILE.toml ----------------------------------------------------------------------------


def _load_config(path: Any, known: Mapping[str, Any]) -> Dict[str, Any]:
    """The keys of the TOML file ``path`` (given as ``--config``), ``-`` read as ``_``; a key
    that is not in ``known`` is refused."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python < 3.11
        import tomli as tomllib

    name = _text("--config", path)
    try:
        with open(name, "rb") as f:
            cfg = tomllib.load(f)
    except OSError as exc:
        raise UsageError(f"--config: cannot read {name}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"--config: cannot read {name}: not valid TOML ({exc})") from None
    cfg = {k.replace("-", "_"): v for k, v in cfg.items()}
    unknown = sorted(set(cfg) - set(known))
    if unknown:
        raise UsageError(f"{path}: {unknown[0]}: unknown key (unknown: {unknown}); "
                         f"known: {sorted(known)}")
    return cfg


def _settings(args: argparse.Namespace, defaults: Mapping[str, Any],
              checks: Mapping[str, Callable[[str, Any], Any]]) -> Tuple[Dict[str, Any], Dict[str, str]]:
    """Defaults < ``--config FILE.toml`` (``args.config``) < explicit flags (not None), every
    value checked by ``checks[key]`` and named.

    Returns the settings and where each came from (its flag, or ``FILE: key`` for a value of the
    configuration file)."""
    cfg: Dict[str, Any] = _load_config(args.config, defaults) if args.config else {}
    for key, v in cfg.items():  # every value of the file is checked, also those a flag overrides
        checks[key](f"{args.config}: {key}", v)
    out: Dict[str, Any] = {}
    labels: Dict[str, str] = {}
    for key, default in defaults.items():
        v = getattr(args, key, None)
        if v is not None:
            out[key], labels[key] = v, _flag(key)
        elif key in cfg:
            out[key], labels[key] = cfg[key], f"{args.config}: {key}"
        else:
            out[key], labels[key] = default, _flag(key)
        if out[key] is not None:
            out[key] = checks[key](labels[key], out[key])
    return out, labels


# -- output paths ----------------------------------------------------------------------------------


def _output(label: str, path: Any, force: bool, kind: str = "file") -> Optional[str]:
    """Check an output path before any work: a string ('' for none), its directory exists and is
    writable, it is not a directory, and it does not exist unless ``force``; ``kind="npz"``: a
    result file (the rules of :meth:`MonteCarloResult.save`), ``"image"``: a known image type."""
    path = _text(label, path)
    if not path:
        return None
    if kind == "npz":
        from ..mc_result import _check_save_path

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


# -- the vehicle: --preset, --params FILE.toml, --layout -------------------------------------------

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
