"""Tests of rrc_opt._checks: the input validation shared by the public functions."""

import math

import numpy as np
import pytest

from rrc_opt._checks import (
    as_array,
    as_mask,
    as_rng,
    check_fields,
    choice,
    flag,
    instance,
    integer,
    number,
    optional_number,
    positive,
    unit_quaternion,
)
from rrc_opt.errors import InvalidInputError


@pytest.mark.parametrize("value, shape", [
    ([1, 2, 3], (3,)), (np.arange(6.0).reshape(2, 3), (-1, 3)), (np.zeros((0, 3)), (-1, 3)), (2.5, ()),
    (np.ones((4, 2, 3), dtype=np.float32), (4, -1, 3)), ((1, 2), (-1,)), ([[1, 2, 3]], (1, 3)),
])
def test_as_array_returns_finite_float64_of_the_shape(value, shape):
    arr = as_array(value, shape, "x")
    assert arr.dtype == np.float64 and arr.ndim == len(shape)
    assert all(s in (-1, n) for s, n in zip(shape, arr.shape))
    np.testing.assert_array_equal(arr, np.asarray(value, dtype=float))


def test_as_array_passes_float64_arrays_through_and_converts_others():
    a = np.arange(3.0)
    assert as_array(a, (3,), "a") is a  # no copy
    ints = np.arange(3)
    out = as_array(ints, (3,), "ints")
    assert out.dtype == np.float64 and out is not ints


@pytest.mark.parametrize("value, shape, message", [
    ([1, 2], (3,), r"x must have shape \(3,\), got shape \(2,\)"),
    (np.zeros((2, 3)), (3,), r"x must have shape \(3,\), got shape \(2, 3\)"),
    (np.zeros((2, 4)), (-1, 3), r"x must have shape \(n, 3\), got shape \(2, 4\)"),
    (np.zeros(3), (-1, 3), r"shape \(n, 3\)"),
    (1.0, (3,), r"shape \(3,\), got shape \(\)"),
    ([1, np.nan, 3], (3,), r"x must be finite, got \[1.0, nan, 3.0\]"),
    ([1, np.inf, 3], (3,), "finite"),
    ([[0, 0, -np.inf]], (-1, 3), "finite"),
    (np.full(3, np.nan), (3,), "finite"),
    (["a", "b", "c"], (3,), "numeric array"),
    ([[1, 2], [3]], (-1, 2), "numeric array"),
    (None, (3,), "x must"),
    ({"a": 1}, (3,), "x must"),
])
def test_as_array_rejects_wrong_shapes_and_non_finite_values(value, shape, message):
    with pytest.raises(InvalidInputError, match=message):
        as_array(value, shape, "x")


def test_unit_quaternion_norms():
    q = unit_quaternion([0.0, 0.0, 0.0, 1.0], "q")
    np.testing.assert_array_equal(q, [0, 0, 0, 1])
    for scale in (1 - 9e-4, 1 + 9e-4, 1 - 1e-12):
        v = scale * np.array([0.5, -0.5, 0.5, 0.5])
        out = unit_quaternion(v, "q")
        assert np.linalg.norm(out) == pytest.approx(1.0, abs=1e-15)
        np.testing.assert_allclose(out, [0.5, -0.5, 0.5, 0.5], atol=1e-15)
    for bad in ([0, 0, 0, 0], [0, 0, 0, 1.0011], [0, 0, 0, 0.9989], [1, 1, 1, 1]):
        with pytest.raises(InvalidInputError, match=r"orientation must be a unit quaternion \(x, y, z, w\).*norm"):
            unit_quaternion(bad, "orientation")
    assert np.linalg.norm(unit_quaternion([0, 0, 0, 1.05], "q", tol=0.1)) == pytest.approx(1.0)
    with pytest.raises(InvalidInputError, match="shape"):
        unit_quaternion([0, 0, 1], "q")
    with pytest.raises(InvalidInputError, match="finite"):
        unit_quaternion([0, 0, np.nan, 1], "q")


@pytest.mark.parametrize("value", [1, 2.5, 1e-300, np.float32(0.5), np.int64(3), np.float64(7.0)])
def test_positive_accepts_positive_numbers(value):
    v = positive(value, "mass")
    assert type(v) is float and v == float(value)


@pytest.mark.parametrize("value", [0, 0.0, -1, -1e-9, math.nan, math.inf, -math.inf, np.nan, "abc", "", None,
                                   [1.0, 2.0], object()])
def test_positive_rejects_non_positive_non_finite_and_non_numbers(value):
    with pytest.raises(InvalidInputError, match="mass must be"):
        positive(value, "mass")


@pytest.mark.parametrize("value", [0, 1, 2.5, np.float32(0.5), np.int64(3), np.float64(7.0)])
def test_number_accepts_real_numbers(value):
    v = number(value, "gain")
    assert type(v) is float and v == float(value)


@pytest.mark.parametrize("value", [True, False, np.bool_(True), "1.0", "abc", None, [1.0], math.nan, math.inf,
                                   -math.inf, -1, -1e-12])
def test_number_rejects_bools_strings_non_finite_and_negative(value):
    with pytest.raises(InvalidInputError, match="gain must be"):
        number(value, "gain")


def test_number_bounds():
    assert number(0.0, "x") == 0.0
    with pytest.raises(InvalidInputError, match=r"x must be a finite number > 0, got 0.0"):
        number(0.0, "x", strict=True)
    assert number(2.0, "x", low=2.0) == 2.0
    with pytest.raises(InvalidInputError, match=r"> 2"):
        number(2.0, "x", low=2.0, strict=True)
    with pytest.raises(InvalidInputError, match=r">= 2"):
        number(1.5, "x", low=2.0)
    assert number(-3, "x", low=-5.0) == -3.0
    with pytest.raises(InvalidInputError, match="x must be a finite number >= 0, got True"):
        number(True, "x")


def test_as_rng():
    g = np.random.default_rng(1)
    assert as_rng(g) is g
    for seed in (0, 7, np.int64(7), 2**40):
        a, b = as_rng(seed), np.random.default_rng(int(seed))
        assert isinstance(a, np.random.Generator)
        np.testing.assert_array_equal(a.uniform(size=5), b.uniform(size=5))
    assert as_rng(5) is not as_rng(5)
    for bad in (True, 1.0, "1", None, np.random.RandomState(0), [1], -1):
        with pytest.raises(InvalidInputError, match=r"rng must be a numpy\.random\.Generator or an int seed >= 0"):
            as_rng(bad)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_as_array_checks_float64_arrays_of_the_exact_shape(bad):
    """A float64 array of the very shape asked for is returned as it is, and still checked for finiteness."""
    for shape in ((3,), (2, 3), ()):
        a = np.zeros(shape)
        assert as_array(a, shape, "x") is a
        a[...] = bad
        with pytest.raises(InvalidInputError, match="x must be finite"):
            as_array(a, shape, "x")
    with pytest.raises(InvalidInputError, match=r"x must have shape \(3,\)"):
        as_array(np.zeros(4), (3,), "x")


@pytest.mark.parametrize("value", [[True, False, True], np.ones(3, bool), [1j, 0, 0], ["1", "2", "3"], [None, 1, 2]])
def test_as_array_rejects_bools_complex_numbers_strings_and_objects(value):
    with pytest.raises(InvalidInputError, match=r"x must be a numeric array of shape \(3,\)"):
        as_array(value, (3,), "x")


def test_positive_rejects_bools_and_numeric_strings():
    for bad in (True, np.bool_(True), "1.5", "2"):
        with pytest.raises(InvalidInputError, match=r"mass must be a finite number > 0"):
            positive(bad, "mass")


def test_number_upper_bound_and_optional_number():
    assert number(1.0, "x", high=1.0) == 1.0
    with pytest.raises(InvalidInputError, match=r"x must be a finite number in \(0, 1\], got 1.5"):
        number(1.5, "x", strict=True, high=1.0)
    assert optional_number(None, "x") is None and optional_number(2, "x") == 2.0
    with pytest.raises(InvalidInputError, match=r"x must be a finite number >= 0, got -1 \(or None\)"):
        optional_number(-1, "x")


def test_integer():
    assert integer(3, "n") == 3 and type(integer(np.int64(3), "n")) is int
    assert integer(5, "n", low=1, high=5) == 5
    for bad in (2.0, True, "3", -1, None):
        with pytest.raises(InvalidInputError, match=r"n must be an integer >= 0, got "):
            integer(bad, "n")
    with pytest.raises(InvalidInputError, match=r"n must be an integer in \[1, 5\], got 7"):
        integer(7, "n", low=1, high=5)


def test_flag_choice_and_instance():
    assert flag(np.bool_(True), "f") is True and flag(False, "f") is False
    for bad in (0, 1, "True", None):
        with pytest.raises(InvalidInputError, match=r"f must be a bool"):
            flag(bad, "f")
    assert choice("b", "mode", ("a", "b")) == "b"
    for bad in ("c", None, 1, ["a"]):
        with pytest.raises(InvalidInputError, match=r"mode must be one of \('a', 'b'\)"):
            choice(bad, "mode", ("a", "b"))
    assert instance(2.5, "x", float) == 2.5 and instance(None, "x", float, allow_none=True) is None
    with pytest.raises(InvalidInputError, match=r"x must be a float or None, got str 'a'"):
        instance("a", "x", float, allow_none=True)


def test_as_mask():
    np.testing.assert_array_equal(as_mask([True, False, 1], 3, "active"), [True, False, True])
    for bad in ([True, False], [2, 0, 1], [0.5, 1, 0], "abc", [None] * 3, [[True], [False, True], []]):
        with pytest.raises(InvalidInputError, match=r"active must be \(3,\) booleans"):
            as_mask(bad, 3, "active")


def test_check_fields_replaces_the_values_by_the_checked_ones():
    from dataclasses import dataclass
    from functools import partial

    @dataclass(frozen=True)
    class Options:
        n: object = 1
        x: object = 0.5

        def __post_init__(self):
            check_fields(self, "Options", n=partial(integer, low=1), x=number)

    o = Options(np.int64(2), np.float32(0.25))
    assert type(o.n) is int and o.n == 2 and type(o.x) is float and o.x == 0.25
    with pytest.raises(InvalidInputError, match=r"Options.n must be an integer >= 1, got 0"):
        Options(n=0)
