"""Tests of rrc_opt.errors: the exception hierarchy."""

import pytest

import rrc_opt
from rrc_opt.errors import InvalidInputError, ModelError, RrcOptError


def test_hierarchy():
    assert issubclass(InvalidInputError, RrcOptError) and issubclass(InvalidInputError, ValueError)
    assert issubclass(ModelError, RrcOptError) and issubclass(ModelError, RuntimeError)
    assert issubclass(RrcOptError, Exception) and not issubclass(RrcOptError, ValueError)
    assert rrc_opt.InvalidInputError is InvalidInputError and rrc_opt.ModelError is ModelError
    assert rrc_opt.RrcOptError is RrcOptError


@pytest.mark.parametrize("cls, builtin", [(InvalidInputError, ValueError), (ModelError, RuntimeError)])
def test_caught_as_the_builtin_or_the_base(cls, builtin):
    for catch in (builtin, RrcOptError, cls):
        with pytest.raises(catch, match="the message"):
            raise cls("the message")
