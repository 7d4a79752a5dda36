"""Argument checks shared by the public functions: every error names the argument."""

from __future__ import annotations

import math
import os
from typing import Any, Optional, Sequence

import numpy as np

#: Largest integer accepted for a count (steps, runs, threads, …): the core's signed 64-bit range.
MAX_COUNT = 2**63 - 1


class FileFormatError(ValueError):
    """A file is not what it should be: not a quadrs file, truncated, corrupt, of a newer format,
    or with arrays that do not match its configuration. The message names the file first."""


def as_float_array(name: str, value: Any, ndims: Sequence[int], finite: bool = True) -> np.ndarray:
    """Convert ``value`` to a C-contiguous float64 array with one of ``ndims`` dimensions.

    Raises ``TypeError`` when the values are not real numbers (complex, strings — numeric
    strings too —, objects) and ``ValueError`` for a wrong number of dimensions or (unless
    ``finite=False``, for arrays the Rust core checks itself) non-finite entries. A scalar is
    kept 0-D when 0 is in ``ndims``, else read as one entry (1-D). The result may share memory
    with ``value``: copy what you keep.
    """
    if value is None:
        raise TypeError(f"{name}: an array is required, got None")
    arr = np.asarray(value)
    kind = arr.dtype.kind
    if kind == "c":
        raise TypeError(f"{name}: complex values are not supported (dtype {arr.dtype})")
    if kind in "USV" or (kind == "O" and any(isinstance(v, (str, bytes)) for v in arr.flat)):
        raise TypeError(f"{name}: must be real numbers, not strings (dtype {arr.dtype})")
    if kind not in "biuf":
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{name}: cannot be read as real numbers (dtype {arr.dtype})") from exc
    arr = np.asarray(arr, dtype=np.float64, order="C")
    if arr.ndim == 0 and 0 not in ndims:
        arr = arr.reshape(1)
    if arr.ndim not in ndims:
        want = " or ".join(f"{d}-D" for d in ndims)
        raise ValueError(f"{name}: must be {want}, got shape {arr.shape}")
    # Fast path: a sum of finite numbers is finite unless it overflows; only then look closer.
    if finite and arr.size and not np.isfinite(np.add.reduce(arr, axis=None)) and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name}: must be finite; entry {tuple(int(i) for i in bad)} is {arr[tuple(bad)]}")
    return arr


def as_matrix(name: str, value: Any, shape: Optional[tuple] = None) -> np.ndarray:
    """A finite 2-D float64 array, optionally of an exact ``shape`` (None entries: any)."""
    arr = as_float_array(name, value, (2,))
    if shape is not None:
        for got, want in zip(arr.shape, shape):
            if want is not None and got != want:
                raise ValueError(f"{name}: must have shape {shape}, got {arr.shape}")
    return arr


def positive_float(name: str, value: Any) -> float:
    """A finite float > 0."""
    x = real(name, value)
    if not x > 0:
        raise ValueError(f"{name}: must be > 0, got {x}")
    return x


def real(name: str, value: Any) -> float:
    """A finite real number (bools, strings — numeric strings too — and complex rejected)."""
    if isinstance(value, (bool, np.bool_, str, bytes, complex, np.complexfloating)) or value is None:
        raise TypeError(f"{name}: must be a real number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: must be a real number, got {value!r}") from exc
    if not math.isfinite(x):
        raise ValueError(f"{name}: must be finite, got {x}")
    return x


def count(name: str, value: Any, minimum: int = 0, maximum: int = MAX_COUNT) -> int:
    """A whole number in [``minimum``, ``maximum``] (default at most 2**63 − 1)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: must be an integer, got {value!r}")
    v = int(value)
    if v < minimum:
        raise ValueError(f"{name}: must be >= {minimum}, got {v}")
    if v > maximum:
        bound = "2**63 - 1" if maximum == MAX_COUNT else str(maximum)
        raise ValueError(f"{name}: must be <= {bound}, got {v}")
    return v


def threads(value: Any) -> Optional[int]:
    """A thread count: None (default) or an integer ≥ 1."""
    if value is None:
        return None
    return count("threads", value, 1)


def path(name: str, value: Any) -> str:
    """A file system path: a non-empty ``str`` or ``os.PathLike`` (never a file descriptor)."""
    if isinstance(value, (bool, int, np.integer)) or not isinstance(value, (str, os.PathLike)):
        raise TypeError(f"{name}: must be a path (str or os.PathLike), got {value!r}")
    p = os.fspath(value)
    if not isinstance(p, str):
        raise TypeError(f"{name}: must be a str path, got {p!r}")
    if not p:
        raise ValueError(f"{name}: must not be empty")
    return p


def vector3(name: str, value: Any, what: str = "three numbers") -> tuple:
    """Three finite real numbers (a 3-vector field), each checked and named ``name[i]``."""
    if isinstance(value, (str, bytes)) or np.ndim(value) == 0:
        raise TypeError(f"{name}: must be {what}, got {value!r}")
    items = tuple(np.asarray(value, dtype=object).ravel().tolist())
    if len(items) != 3:
        raise ValueError(f"{name}: must be {what}, got {len(items)}")
    return tuple(real(f"{name}[{i}]", v) for i, v in enumerate(items))


def toml_table(name: str, value: Any, table: str) -> Any:
    """The data of the TOML file ``value``: its ``[table]`` table if it has one, else the top
    level (errors name ``name``)."""
    import sys

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - exercised only on Python < 3.11
        import tomli as tomllib
    file = path(name, value)
    with open(file, "rb") as f:
        try:
            data = tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{name}: {file} is not valid TOML ({exc})") from None
    if table in data and isinstance(data[table], dict):
        data = data[table]
    return data


def image_path(name: str, value: Any) -> str:
    """A path for a plot: :func:`path`, ending in an image type that matplotlib writes (so that
    the file written is exactly the one named). Without matplotlib only :func:`path` is checked."""
    p = path(name, value)
    try:
        from matplotlib.backend_bases import FigureCanvasBase
    except ImportError:
        return p
    types = sorted(FigureCanvasBase.get_supported_filetypes())
    if os.path.splitext(p)[1].lower().lstrip(".") not in types:
        raise ValueError(f"{name}: {p!r} must end in an image type matplotlib writes "
                         f"({', '.join('.' + t for t in types)})")
    return p


def flag(name: str, value: Any) -> bool:
    """A switch: True or False (a NumPy bool too); not an array, a number or a string."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: must be True or False, got {value!r}")
    return bool(value)


def choice(name: str, value: Any, options: Sequence[str]) -> str:
    """One of ``options``."""
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"{name}: must be one of {', '.join(map(repr, options))}; got {value!r}")
    return value


def check_output_size(name: str, *dims: int) -> None:
    """Raise MemoryError before allocating a float64 array of ``dims`` that cannot exist."""
    total = 8
    for d in dims:
        total *= int(d)
    if total > 2**62:
        raise MemoryError(f"{name}: {total / 2**30:.3g} GiB would be needed; reduce the runs or steps")
