"""Argument checks shared by the public functions: every error names the argument."""

from __future__ import annotations

import math
from typing import Any, Optional, Sequence

import numpy as np


def as_float_array(name: str, value: Any, ndims: Sequence[int], finite: bool = True) -> np.ndarray:
    """Convert ``value`` to a C-contiguous float64 array with one of ``ndims`` dimensions.

    Raises ``TypeError`` when the values cannot be read as real numbers (complex, strings,
    objects) and ``ValueError`` for a wrong number of dimensions or (unless ``finite=False``,
    for arrays the Rust core checks itself) non-finite entries.
    """
    if value is None:
        raise TypeError(f"{name}: an array is required, got None")
    arr = np.asarray(value)
    if arr.dtype.kind == "c":
        raise TypeError(f"{name}: complex values are not supported (dtype {arr.dtype})")
    if arr.dtype.kind not in "biuf":
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{name}: cannot be read as real numbers (dtype {arr.dtype})") from exc
    arr = np.ascontiguousarray(arr, dtype=np.float64)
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
    """A finite real number (bools rejected)."""
    if isinstance(value, (bool, np.bool_)) or value is None:
        raise TypeError(f"{name}: must be a real number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name}: must be a real number, got {value!r}") from exc
    if not math.isfinite(x):
        raise ValueError(f"{name}: must be finite, got {x}")
    return x


def count(name: str, value: Any, minimum: int = 0) -> int:
    """A whole number ≥ ``minimum``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: must be an integer, got {value!r}")
    v = int(value)
    if v < minimum:
        raise ValueError(f"{name}: must be >= {minimum}, got {v}")
    return v


def threads(value: Any) -> Optional[int]:
    """A thread count: None (default) or an integer ≥ 1."""
    if value is None:
        return None
    return count("threads", value, 1)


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
