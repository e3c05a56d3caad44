import numpy as np
import pytest

from rrc_opt import TriFinger


@pytest.fixture(scope="session")
def robot():
    return TriFinger.load()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
