"""Input validation shared by the public functions (internal).

Each check returns the validated value in its canonical type (a float64 array, a float, a generator) or
raises :class:`~rrc_opt.errors.InvalidInputError` naming the argument, the bad value and the valid range.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InvalidInputError

__all__ = ["as_array", "unit_quaternion", "positive", "number", "optional_number", "integer", "flag", "choice",
           "instance", "check_fields", "as_mask", "as_rng", "UNIT_ROUNDING"]

T = TypeVar("T")
S = TypeVar("S", bound=str)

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
            raw = np.asarray(value)
            if raw.dtype.kind not in "fiu":  # no bools, complex numbers, strings or objects
                raise TypeError(f"dtype {raw.dtype}")
            arr = raw.astype(np.float64, copy=False)
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(
                f"{name} must be a numeric array of shape {_fmt(shape)}, got {_short(value)}") from exc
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
    """Return ``value`` as a float, raising :class:`InvalidInputError` unless it is a real number (not a bool or
    a string), finite and > 0."""
    return number(value, name, strict=True)


def number(value: object, name: str, *, low: float = 0.0, strict: bool = False, high: float = math.inf) -> float:
    """Return ``value`` as a float, raising :class:`InvalidInputError` unless it is a real number (not a
    bool or a string), finite and >= ``low`` (> ``low`` when ``strict``) and <= ``high``."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
    v = float(value) if ok else math.nan  # type: ignore[arg-type]  # a real number, checked above
    if not (math.isfinite(v) and (v > low if strict else v >= low) and v <= high):
        bound = f"{'>' if strict else '>='} {low:g}" if high == math.inf else (
            f"in {'(' if strict else '['}{low:g}, {high:g}]")
        raise InvalidInputError(f"{name} must be a finite number {bound}, got {_short(value)}")
    return v


def optional_number(value: object, name: str, *, low: float = 0.0, strict: bool = False,
                    high: float = math.inf) -> float | None:
    """None, or :func:`number` of ``value`` (the message says that None is valid too)."""
    if value is None:
        return None
    try:
        return number(value, name, low=low, strict=strict, high=high)
    except InvalidInputError as exc:
        raise InvalidInputError(f"{exc} (or None)") from None


def integer(value: object, name: str, *, low: int = 0, high: int | None = None) -> int:
    """Return ``value`` as an int, raising :class:`InvalidInputError` unless it is an integer (an ``int`` or a
    NumPy integer: not a bool, a float or a string) in [``low``, ``high``]."""
    v = int(value) if isinstance(value, (int, np.integer)) and not isinstance(value, bool) else None
    if v is None or v < low or (high is not None and v > high):
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise InvalidInputError(f"{name} must be an integer {bound}, got {_short(value)}")
    return v


def flag(value: object, name: str) -> bool:
    """Return ``value`` as a bool, raising :class:`InvalidInputError` unless it is a ``bool`` or a NumPy bool."""
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidInputError(f"{name} must be a bool (True or False), got {value!r}")
    return bool(value)


def choice(value: object, name: str, choices: Sequence[S]) -> S:
    """Return ``value``, raising :class:`InvalidInputError` unless it is one of the strings ``choices``."""
    for c in choices:
        if isinstance(value, str) and value == c:
            return c
    raise InvalidInputError(f"{name} must be one of {tuple(choices)}, got {value!r}")


def instance(value: object, name: str, cls: type[T], *, allow_none: bool = False) -> T:
    """Return ``value``, raising :class:`InvalidInputError` unless it is an instance of ``cls`` (or None, when
    ``allow_none``)."""
    if not isinstance(value, cls) and not (allow_none and value is None):
        what = f"a {cls.__name__}" + (" or None" if allow_none else "")
        raise InvalidInputError(f"{name} must be {what}, got {type(value).__name__} {_short(value)}")
    return value  # type: ignore[return-value]  # None only when allowed


def check_fields(obj: object, prefix: str, **checks: Callable[[object, str], object]) -> None:
    """Check fields of the frozen dataclass ``obj`` when it is built: each named field's value goes through its
    check (called with the value and the name ``prefix.field``) and is replaced by what the check returns (the
    value in its canonical type: a float, an int, a bool)."""
    for field, check in checks.items():
        object.__setattr__(obj, field, check(getattr(obj, field), f"{prefix}.{field}"))


def as_mask(value: ArrayLike, n: int, name: str) -> NDArray[np.bool_]:
    """Return ``value`` as an (n,) bool array, raising :class:`InvalidInputError` unless it holds n booleans
    (bools, or the integers 0 and 1)."""
    try:
        arr = np.asarray(value) if not isinstance(value, str) else np.empty(0)
    except (TypeError, ValueError):  # ragged sequences
        arr = np.empty(0)
    if arr.shape != (n,) or not (arr.dtype.kind == "b" or (arr.dtype.kind in "iu" and np.all((arr == 0) | (arr == 1)))):
        raise InvalidInputError(f"{name} must be ({n},) booleans, got {_short(value)}")
    return arr.astype(bool, copy=False)


def _short(value: object) -> str:
    """``repr(value)``, cut to 80 characters."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _fmt(shape: tuple[int, ...]) -> str:
    return "(" + ", ".join("n" if s == -1 else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def as_rng(rng: object) -> np.random.Generator:
    """Return ``rng`` as a generator: a ``numpy.random.Generator`` passes through, an int seeds a new one."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise InvalidInputError(f"rng must be a numpy.random.Generator or an int seed >= 0, got {_short(rng)}")
