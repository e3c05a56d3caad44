"""Property-based tests of the grasp entry points: force closure, its margin and the wrench distribution.

Each test feeds 1000 generated argument sets, most with one or more bad arguments (see fuzz_inputs), and
checks that a call either returns a result of the documented type and shape or raises InvalidInputError
naming a bad argument.
"""

import math

import fuzz_inputs as fz
import numpy as np
import pytest
from fuzz_inputs import FUZZ, Arg, calls, check_call, either, maps, values
from hypothesis import given

from rrc_opt.grasp import ForceResult, WrenchDistributor, force_closure_margin, is_force_closure
from rrc_opt.model.objects import CUBE

K = 3
"""Contacts of the generated grasps."""


def _points(rng):
    """K distinct contact points (object frame [m]): on the cube's faces, or anywhere near it."""
    if rng.random() < 0.7:
        faces = [rng.randrange(6) for _ in range(K)]
        return CUBE.sample_on_faces(faces, np.random.default_rng(rng.randrange(2**32)), 0.005)[0]
    return np.array([[rng.uniform(-0.1, 0.1) for _ in range(3)] for _ in range(K)])


def _normals(rng):
    """K non-zero normals: axis-aligned (as on the cube's faces) or any, of any length."""
    if rng.random() < 0.5:
        return np.eye(3)[[rng.randrange(3) for _ in range(K)]] * rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 10.0)
    return np.array([[rng.gauss(0.0, 1.0) for _ in range(3)] for _ in range(K)])


POINTS = Arg(_points, either(fz.bad_array((K, 3)), maps(fz.array((K, 3)), lambda p: np.repeat(
    np.asarray(p, dtype=float)[:1], K, axis=0))))  # the same point K times
NORMALS = Arg(_normals, either(fz.bad_array((K, 3)), maps(fz.array((K, 3)), lambda n: np.vstack(
    [np.zeros(3), np.asarray(n, dtype=float)[1:]]))))  # the first one zero


def grasps(required, optional_args=None):
    """Calls with contact points and normals (distinct points, non-zero normals when good) and the other
    arguments."""
    return calls({"points": POINTS, "normals": NORMALS, **required}, optional_args)


MU = fz.number(0.0, 2.0, low_open=True)
N_EDGES = fz.integer(3, 12, cap=64)


@FUZZ
@given(args=grasps({"mu": MU}, {"n_edges": N_EDGES, "tol": fz.number(0.0, 1e-6)}))
def test_is_force_closure(args):
    failed, closed = check_call(is_force_closure, args)
    assert failed or isinstance(closed, bool)


@FUZZ
@given(args=grasps({"mu": MU}, {"n_edges": N_EDGES, "scale": fz.optional(fz.number(0.0, 1.0, low_open=True))}))
def test_force_closure_margin(args):
    failed, margin = check_call(force_closure_margin, args)
    if not failed:
        assert isinstance(margin, float) and math.isfinite(margin) and margin >= 0.0
        closed = is_force_closure(args["points"][0], args["normals"][0], args["mu"][0],
                                  args.get("n_edges", (4, False))[0])
        assert (margin > 0.0) == closed


@FUZZ
@given(args=calls({}, {"n_contacts": fz.integer(1, 4), "mu": MU, "n_edges": N_EDGES,
                       "min_normal_force": fz.number(0.0, 5.0),
                       "length_scale": fz.optional(fz.number(0.0, 1.0, low_open=True)),
                       "eps_abs": fz.number(0.0, 1e-6, low_open=True), "max_iter": fz.integer(1, 500),
                       "warm_start": fz.flag(), "tol": fz.number(0.0, 1e-6, low_open=True)}))
def test_wrench_distributor(args):
    failed, dist = check_call(WrenchDistributor, args)
    assert failed or isinstance(dist, WrenchDistributor)


@pytest.fixture(scope="module")
def distributor():
    return WrenchDistributor(K, mu=0.5, min_normal_force=0.5)


MASKS = Arg(lambda rng: [rng.random() < 0.8 for _ in range(K)],
            values([[True, False], [], [0.5, 1.0, 0.0], ["yes", "no", "no"], [None] * K, "abc",
                             [np.nan, 1.0, 1.0], 3, [2, 0, 1], np.ones(K + 1, bool)]))


@FUZZ
@given(args=grasps({"wrench": fz.vector((6,), -2.0, 2.0)}, {"active": fz.optional(MASKS),
                                                         "center": fz.optional(fz.vector((3,), -0.2, 0.2))}))
def test_distribute(args, distributor):
    active = args.get("active", (None, False))
    if active[0] is not None and not active[1]:  # inactive rows need only be finite: judge the arrays again
        rows = np.flatnonzero(active[0])
        for name, bad_rows in (("points", lambda a: len({tuple(r) for r in a[rows]}) < len(rows)),
                               ("normals", lambda a: not np.all(np.any(a[rows], axis=1)))):
            a = args[name][0]
            if isinstance(a, np.ndarray) and a.dtype.kind == "f" and a.shape == (K, 3) and np.all(np.isfinite(a)):
                args[name] = (a, bool(bad_rows(a)))
    center = args.get("center", (None, False))
    if center[0] is not None and not center[1] and not args["points"][1]:  # absolute points
        args["points"] = (np.asarray(args["points"][0]) + np.asarray(center[0], dtype=float), False)
    failed, res = check_call(distributor.solve, args)
    if not failed:
        assert isinstance(res, ForceResult) and res.forces.shape == (K, 3) and isinstance(res.found, bool)
        assert np.all(np.isfinite(res.forces))
