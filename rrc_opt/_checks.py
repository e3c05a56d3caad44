"""Input validation shared by the public functions (internal).

Each check returns the validated value in its canonical type (a float64 array, a float, a generator) or
raises :class:`~rrc_opt.errors.InvalidInputError` naming the argument, the bad value and the valid range.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError

__all__ = ["as_array", "unit_quaternion", "positive", "number", "as_rng", "UNIT_ROUNDING"]

_F64 = np.dtype(np.float64)
_add_reduce = np.add.reduce
UNIT_ROUNDING = 4 * np.finfo(np.float64).eps
"""A quaternion norm within this of 1 is left as it is (dividing by it would only move the last bits)."""


def as_array(value: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    """Return ``value`` as a finite float64 array of ``shape``.

    ``shape`` may contain ``-1`` for an axis of any length. Raises
    :class:`InvalidInputError` naming ``name`` when the shape is wrong or a value
    is NaN or infinite. A float64 ``numpy.ndarray`` is returned as it is (not copied).
    """
    arr: NDArray[np.float64]
    if type(value) is np.ndarray and value.dtype == _F64:
        if value.shape == shape:  # the common case, checked with one reduction
            if not math.isfinite(_add_reduce(value, None)):
                raise InvalidInputError(f"{name} must be finite, got {value.tolist()}")
            return value
        arr = value
    else:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(f"{name} must be a numeric array of shape {_fmt(shape)}, got {value!r}") from exc
    if arr.shape != shape and (arr.ndim != len(shape) or any(s != -1 and s != n for s, n in zip(shape, arr.shape))):
        raise InvalidInputError(f"{name} must have shape {_fmt(shape)}, got shape {arr.shape}")
    # The sum is finite exactly when every element is (NaN and inf propagate).
    if not math.isfinite(arr.sum()):
        raise InvalidInputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def unit_quaternion(value: ArrayLike, name: str, tol: float = 1e-3) -> NDArray[np.float64]:
    """Return ``value`` as a (4,) unit quaternion (x, y, z, w), renormalised unless its norm is 1 to within
    rounding (then it is kept as given, so that a pose read from a file is written back unchanged).

    Raises :class:`InvalidInputError` when its norm differs from 1 by more than
    ``tol`` (a zero quaternion included).
    """
    q = as_array(value, (4,), name)
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > tol:
        raise InvalidInputError(f"{name} must be a unit quaternion (x, y, z, w), got {q.tolist()} with norm {n:.6g}")
    out: NDArray[np.float64] = q / n if abs(n - 1.0) > UNIT_ROUNDING else q.copy()
    return out


def positive(value: object, name: str) -> float:
    """Return ``float(value)``, raising :class:`InvalidInputError` unless it converts to a finite number > 0."""
    try:
        v = float(value)  # type: ignore[arg-type]  # any value: what float() rejects is reported below
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(f"{name} must be a positive number, got {value!r}") from exc
    if not np.isfinite(v) or v <= 0.0:
        raise InvalidInputError(f"{name} must be finite and > 0, got {value!r}")
    return v


def number(value: object, name: str, *, low: float = 0.0, strict: bool = False) -> float:
    """Return ``value`` as a float, raising :class:`InvalidInputError` unless it is a real number (not a
    bool or a string), finite and >= ``low`` (> ``low`` when ``strict``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidInputError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not np.isfinite(v) or v < low or (strict and v == low):
        raise InvalidInputError(f"{name} must be finite and {'>' if strict else '>='} {low:g}, got {value!r}")
    return v


def _fmt(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join("n" if s == -1 else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def as_rng(rng: object) -> np.random.Generator:
    """Return ``rng`` as a generator: a ``numpy.random.Generator`` passes through, an int seeds a new one."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise InvalidInputError(f"rng must be a numpy.random.Generator or an int seed, got {rng!r}")
