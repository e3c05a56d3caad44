"""Input generators and the call check shared by the property-based tests (tests/test_fuzz_*.py).

An argument is described by an :class:`Arg`: a maker of values its documentation allows and one of values it
does not (a wrong type or shape, a non-finite number, a bool or a string for a number, a float for an
integer, a value out of range, a non-unit quaternion, an unknown name). A maker is a function of a
``random.Random``. :func:`calls` is the Hypothesis strategy of argument sets, most with one or more bad
arguments, each value as a pair ``(value, bad)``; :func:`check_call` calls the entry point with them and
asserts the contract of the library's input checks: a call with a bad argument raises
:class:`~rrc_opt.errors.InvalidInputError` whose message names one of the bad arguments, a call without one
returns, and any other exception fails the test.

Each argument set is made from one integer that Hypothesis draws (the seed of the makers' generator):
drawing every value through Hypothesis costs about twice as much per example, which over the suite's tens of
thousands of examples would dominate its time. Hypothesis still chooses, records and replays the examples
(the profile in conftest.py fixes them), and a failure prints the argument set.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st

from rrc_opt import CUBE, CUBOID, Pose, sample_goal
from rrc_opt.errors import InvalidInputError
from rrc_opt.workspace import ARENA_RADIUS, MAX_HEIGHT

FUZZ = settings(max_examples=1000, deadline=None)
"""The settings of every property-based test: 1000 generated argument sets."""
OBJ = {"obj": ("object",)}
"""Aliases (:func:`check_call`): messages name a bad ``obj`` as the object."""
NAN, INF = math.nan, math.inf
Pair = tuple[Any, bool]
"""A generated value and whether it is bad."""
Maker = Callable[[random.Random], Any]
"""Makes a value from a random generator."""


class Arg(NamedTuple):
    """The values of one argument: allowed ones (``good``) and not allowed ones (``bad``)."""

    good: Maker
    bad: Maker


def calls(required: Mapping[str, Arg], optional: Mapping[str, Arg] | None = None,
          valid_every: int = 4) -> st.SearchStrategy[dict[str, Pair]]:
    """Argument sets: about one in ``valid_every`` with every argument good, the others with one or more bad
    ones (for expensive entry points a large ``valid_every`` keeps most calls from reaching a solver).
    Optional arguments that are good are left out half the time (their defaults are used)."""
    optional = optional or {}
    spec = {**required, **optional}
    names = list(spec)

    def make(rng: random.Random) -> dict[str, Pair]:
        wrong: set[str] = set()
        if names and rng.randrange(valid_every) != 0:
            wrong.add(rng.choice(names))
            if rng.random() < 0.25:  # sometimes a second one
                wrong.add(rng.choice(names))
        out: dict[str, Pair] = {}
        for name in names:
            if name in wrong:
                out[name] = (spec[name].bad(rng), True)
            elif name not in optional or rng.random() < 0.5:
                out[name] = (spec[name].good(rng), False)
        return out

    return seeded(make)


@st.composite
def seeded(draw: st.DrawFn, make: Maker) -> Any:
    """The values ``make(rng)`` of a ``random.Random`` seeded by one drawn integer (a composite strategy: a
    failure prints the value made, not the seed)."""
    return make(random.Random(draw(st.integers(0, 2**32 - 1))))


def values(options: Sequence[Any]) -> Maker:
    """One of ``options``."""
    return lambda rng: rng.choice(options)


def either(*makers: Maker) -> Maker:
    """A value of one of ``makers``, chosen at random."""
    return lambda rng: rng.choice(makers)(rng)


def maps(make: Maker, f: Callable[[Any], Any]) -> Maker:
    """``f`` of the values of ``make``."""
    return lambda rng: f(make(rng))


def text(rng: random.Random) -> str:
    """A short string of letters, digits, spaces or other characters."""
    return "".join(rng.choice("abcxyz_ 019.-é\n") for _ in range(rng.randrange(6)))


# ---------------------------------------------------------------- scalars

JUNK_VALUES = (None, True, False, np.bool_(True), "", "x", "1.0", "nan", b"1", object(), 1j, complex(1, 2),
               [1.0], [], (0.5,), {"a": 1}, {1.0}, np.array(["a"]), np.array([1.0, 2.0]))
"""Values of no numeric type (or bools, numeric strings, containers)."""
JUNK = values(JUNK_VALUES)
NON_FINITE = values((NAN, INF, -INF, np.float64(NAN), np.float32(INF), -np.float64(INF)))


def _uniform(rng: random.Random, low: float, high: float) -> float:
    """A float in [low, high]: uniform, or log-uniform over the part above 0 when the range spans decades."""
    if low >= 0.0 and high > 1e3 * max(low, 1e-9) and rng.random() < 0.5:
        return math.exp(rng.uniform(math.log(max(low, 1e-9)), math.log(high)))
    return rng.uniform(low, high)


def floats_in(low: float, high: float, *, low_open: bool = False, high_open: bool = False) -> Maker:
    """Finite numbers in the interval: its ends (when closed), floats, NumPy float64 and ints where they fit."""
    lo_int = math.ceil(low) + (1 if low_open and math.ceil(low) == low else 0)
    hi_int = math.floor(high) - (1 if high_open and math.floor(high) == high else 0)

    def make(rng: random.Random) -> Any:
        kind = rng.randrange(6)
        if kind == 0 and not low_open:
            return low
        if kind == 1 and not high_open:
            return high
        if kind == 2 and lo_int <= hi_int:
            return rng.randint(lo_int, min(hi_int, lo_int + 1000))
        v = _uniform(rng, low, high)
        if (low_open and v <= low) or (high_open and v >= high):
            v = (low + high) / 2.0
        return np.float64(v) if kind == 3 else v

    return make


def number(low: float = 0.0, high: float = 1e3, *, low_open: bool = False, high_open: bool = False,
           cap: float | None = None) -> Arg:
    """A number valid in [low, high] (ends open as given); bad: junk, non-finite values, numbers below
    ``low`` (or equal to it when ``low_open``) and, when given, above ``cap`` (or equal to it when
    ``high_open``: the documented upper bound, while ``high`` bounds what the test uses)."""

    def bad(rng: random.Random) -> Any:
        kind = rng.randrange(4)
        if kind == 0:
            return JUNK(rng)
        if kind == 1 or (not math.isfinite(low) and cap is None):
            return NON_FINITE(rng)
        if cap is not None and (kind == 2 or not math.isfinite(low)):
            return cap if high_open and rng.random() < 0.3 else cap + _uniform(rng, 1e-9, 10 * abs(cap) + 1e3)
        return low if low_open and rng.random() < 0.3 else low - _uniform(rng, 1e-9, 1e3 + abs(low))

    return Arg(floats_in(low, high, low_open=low_open, high_open=high_open), bad)


def integer(low: int = 0, high: int = 100, *, cap: int | None = None) -> Arg:
    """An integer valid in [low, high]; bad: junk, floats (integral ones too), integers below ``low`` and,
    when given, above ``cap``."""

    def good(rng: random.Random) -> Any:
        v = low if rng.random() < 0.2 else rng.randint(low, high)
        return np.int64(v) if rng.random() < 0.2 else v

    def bad(rng: random.Random) -> Any:
        kind = rng.randrange(6)
        if kind == 0:
            return float(rng.randint(low, high))
        if kind == 1:
            return low + rng.choice([0.25, 0.5, 0.75])
        if kind == 2 and cap is not None:
            return cap + rng.randint(1, 10 * abs(cap) + 100)
        if kind == 3:
            return JUNK(rng)
        if kind == 4:
            return NON_FINITE(rng)
        return low - rng.randint(1, 100)

    return Arg(good, bad)


def optional(a: Arg) -> Arg:
    """``a`` or None (good); bad: ``a``'s bad values but None."""

    def bad(rng: random.Random) -> Any:
        for _ in range(100):
            v = a.bad(rng)
            if v is not None:
                return v
        return "None"

    return Arg(lambda rng: None if rng.random() < 0.3 else a.good(rng), bad)


def flag() -> Arg:
    """A bool; bad: numbers, strings, None."""
    return Arg(values([True, False, np.True_, np.False_]),
               values([None, 0, 1, 0.0, 1.0, "True", "", "no", np.int64(1), [True]]))


def choice(options: Sequence[Any]) -> Arg:
    """One of ``options``; bad: other strings and values."""
    strings = [o for o in options if isinstance(o, str)]
    others = [None, 0, 1, True, "", " ", b"x", *(o.upper() + "_" for o in strings), *(o + " " for o in strings),
              *(o[:-1] for o in strings if len(o) > 1)]
    return Arg(values(list(options)), values([o for o in others if o not in options]))


def instance_of(good: Maker) -> Arg:
    """Instances made by ``good``; bad: junk and what passes for options in other languages."""
    return Arg(good, either(JUNK, values([{"budget": 1.0}, ("rrt",), "PlanOptions"])))


# ---------------------------------------------------------------- arrays


def _as_container(values: np.ndarray, kind: int) -> Any:
    """The array as a list (0), a tuple or the array (1), a float32 array (2) or a float64 array (3)."""
    if kind == 0:
        return values.tolist()
    if kind == 1:
        return tuple(values.tolist()) if values.ndim == 1 else values
    if kind == 2:
        return values.astype(np.float32)
    return values


def array(shape: tuple[int, ...], low: float = -1.0, high: float = 1.0) -> Maker:
    """Finite arrays of ``shape`` with values in [low, high] (to float32 rounding), as lists, tuples or arrays:
    uniform values, or one of the bounds everywhere."""
    n = int(np.prod(shape))

    def make(rng: random.Random) -> Any:
        kind = rng.randrange(10)
        if kind < 2:
            values = np.full(shape, low if kind == 0 else high)
        else:
            values = np.array([rng.uniform(low, high) for _ in range(n)]).reshape(shape)
        return _as_container(values, kind % 4)

    return make


def bad_array(shape: tuple[int, ...]) -> Maker:
    """Not a finite numeric array of ``shape``: another shape, a NaN or an infinity in it, strings, bools,
    complex numbers, None, ragged lists."""
    n = int(np.prod(shape))
    wrong = [np.zeros(s) for s in ((), (0,), (n + 1,), (1, n), (*shape, 1), (2, *shape)) if s != shape]
    if len(shape) > 1:
        wrong.append(np.zeros(shape[::-1]) if shape[::-1] != shape else np.zeros((n,)))
    if len(shape) == 2:
        wrong.append(np.zeros((shape[0], shape[1] + 1)))
    fixed = [*wrong, np.full(shape, "a", dtype=object), np.ones(shape, dtype=bool), np.ones(shape, dtype=complex),
             np.full(shape, None), [[1.0, 2.0], [3.0]], "abc", None, True, 1.0]

    def bad(rng: random.Random) -> Any:
        if rng.random() < 0.5:
            return rng.choice(fixed)
        a = np.array([rng.uniform(-1.0, 1.0) for _ in range(n)])
        a[rng.randrange(n)] = NON_FINITE(rng)
        return a.reshape(shape).tolist() if rng.random() < 0.5 else a.reshape(shape)

    return bad


def vector(shape: tuple[int, ...], low: float = -1.0, high: float = 1.0) -> Arg:
    """An array of ``shape`` (good: finite values in [low, high])."""
    return Arg(array(shape, low, high), bad_array(shape))


def unit_quaternion(rng: random.Random) -> np.ndarray:
    """A uniformly random unit quaternion (x, y, z, w), off the unit norm by at most 1e-4 (or exact)."""
    kind = rng.randrange(8)
    if kind == 0:
        return np.array([0.0, 0.0, 0.0, 1.0])
    if kind == 1:
        q = np.zeros(4)
        q[rng.randrange(4)] = rng.choice([1.0, -1.0])
        return q
    q = np.array([rng.gauss(0.0, 1.0) for _ in range(4)])
    return q / np.linalg.norm(q) * (1.0 + rng.uniform(-1e-4, 1e-4))


def quaternion() -> Arg:
    """A unit quaternion; bad: zero, off the unit norm by more than 1e-3, or not a (4,) array."""

    def off_unit(rng: random.Random) -> Any:
        scale = rng.choice([0.0, rng.uniform(0.0, 1.0 - 2e-3), rng.uniform(1.0 + 2e-3, 1e3)])
        return (unit_quaternion(rng) * scale).tolist()

    return Arg(lambda rng: unit_quaternion(rng).tolist(), either(off_unit, bad_array((4,))))


# ---------------------------------------------------------------- the task

OBJECTS = Arg(values(["cube", "cuboid", CUBE, CUBOID]),
              either(values(["", "Cube", "CUBOID", "cube ", "sphere", None, 0, 1, True, b"cube", ("cube",)]), text))
LEVELS = Arg(values([1, 2, 3, 4, np.int64(3)]),
             values([0, 5, -1, 2**40, 1.0, 4.0, 2.5, True, False, "1", None, [1], np.float64(2.0)]))
SEEDS = Arg(either(lambda rng: rng.randrange(2**64), lambda rng: np.random.default_rng(rng.randrange(100))),
            values([-1, -(2**40), 0.0, 1.5, True, None, "1", [1], np.random.RandomState(0)]))

# Object poses inside the workspace of both objects (their bounding spheres inside the arena, above the
# floor), and poses outside it: under the floor, beyond the arena wall, above the highest goal.
_R_IN = ARENA_RADIUS - float(np.linalg.norm(CUBE.half_size)) - 1e-3
_Z_IN = float(np.linalg.norm(CUBE.half_size)) + 1e-3


def _pose(rng: random.Random, where: str) -> Pose:
    r, z = rng.uniform(0.0, _R_IN), rng.uniform(_Z_IN, MAX_HEIGHT)
    if where == "floor":
        z = rng.uniform(-1.0, 0.0)
    elif where == "wall":
        r = rng.uniform(ARENA_RADIUS + 1e-4, 2.0)
    elif where == "high":
        z = rng.uniform(MAX_HEIGHT + 1e-5, 10.0)
    a = rng.uniform(0.0, 2.0 * math.pi)
    return Pose([r * math.cos(a), r * math.sin(a), z], unit_quaternion(rng))


def inside(rng: random.Random) -> Pose:
    """A pose inside the workspace of either object."""
    return _pose(rng, "inside")


def outside(rng: random.Random) -> Pose:
    """A pose outside the workspace of both objects: under the floor, beyond the wall or too high."""
    return _pose(rng, rng.choice(["floor", "wall", "high"]))


NOT_A_POSE = either(JUNK, array((3,)), maps(inside, lambda p: (p.position, p.orientation)))
GOAL_POSES = Arg(inside, either(outside, NOT_A_POSE))
"""Poses valid as goals of either object, and the others."""
ANY_POSES = Arg(either(inside, outside), NOT_A_POSE)
"""Poses (in the workspace or not), and what is not a pose."""


def sampled_goal(rng: random.Random) -> Any:
    """A goal of a random level for one of the objects."""
    return sample_goal(rng.randint(1, 4), rng.choice(["cube", "cuboid"]), rng.randrange(2**32))


GOALS = Arg(sampled_goal, either(JUNK, inside, maps(sampled_goal, lambda g: g.to_dict())))


# ---------------------------------------------------------------- the check


def check_call(fn: Callable[..., Any], args: Mapping[str, Pair], *, positional: Sequence[str] = (),
               aliases: Mapping[str, Sequence[str]] | None = None) -> tuple[bool, Any]:
    """Call ``fn`` with the values of ``args`` (those named in ``positional`` by position, in that order;
    the others by keyword) and check the contract of the input checks (see the module docstring).

    Args:
        aliases: further words by which a message may name an argument (e.g. ``obj``: ``("object",)``).

    Returns:
        (whether an argument was bad, the result or the error raised).
    """
    values = {k: v for k, (v, _) in args.items()}
    bad_names = [k for k, (_, b) in args.items() if b]
    pos = [values.pop(k) for k in positional if k in values]
    try:
        result = fn(*pos, **values)
    except InvalidInputError as exc:
        assert bad_names, f"valid arguments rejected: {exc}"
        text = str(exc)
        words = [w for k in bad_names for w in (k, *(aliases or {}).get(k, ()))]
        assert any(w in text for w in words), f"the message {text!r} names none of {words}"
        return True, exc
    assert not bad_names, f"bad arguments {bad_names} accepted: {args}"
    return False, result
