import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from rrc_opt import TriFinger
from rrc_opt.planning import PlanOptions, planner_for
from rrc_opt.traj.optimize import OptOptions

SLOW_OK = OptOptions(max_time=20.0)
"""Optimisation limited by iterations rather than wall time, so that results do not depend on the load."""


@pytest.fixture(scope="session")
def robot():
    return TriFinger.load()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def _planner(name):
    p = planner_for(name)  # the process-wide planner that plan_and_execute uses too
    p.prepare(PlanOptions(optimize=SLOW_OK))
    return p


@pytest.fixture(scope="session")
def cube_planner():
    return _planner("cube")


@pytest.fixture(scope="session")
def cuboid_planner():
    return _planner("cuboid")


@pytest.fixture(scope="session", params=["cube", "cuboid"])
def planner(request):
    return request.getfixturevalue(f"{request.param}_planner")


# Property-based tests (tests/test_fuzz_*.py): a fixed profile, so that every run (CI's included) draws the same
# examples; HYPOTHESIS_PROFILE=explore draws new ones on each run (and keeps failures in .hypothesis/).
settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("explore", deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
