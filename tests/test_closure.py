"""Tests of rrc_opt.grasp.closure: the force-closure test and the closure margin.

The library's answers are checked against independent formulations: the LP
``max t s.t. W lambda = 0, sum(lambda) = 1, lambda >= t`` solved by SciPy's
HiGHS (after a separating wrench direction, where a simple one exists, settles
"not closure"), and by Clarabel through qpsolvers, and qhull convex hulls (the
Ferrari-Canny epsilon).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from force_refs import (
    A_CUBE,
    MU,
    OBJECTS,
    good_grasp,
    hull_epsilon,
    ref_closure,
    ref_lambda_min,
    ref_wrenches,
    sample_closure_grasp,
    sample_contacts,
    separating_direction,
)
from scipy.spatial import QhullError

from rrc_opt.errors import InvalidInputError
from rrc_opt.grasp import force_closure_margin, is_force_closure
from rrc_opt.model.objects import CUBE, CUBOID


def rotations_of_cube():
    """The 24 proper rotations mapping the axis-aligned cube onto itself (signed permutations, det +1)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            R = np.zeros((3, 3))
            R[np.arange(3), perm] = signs
            if np.linalg.det(R) > 0:
                out.append(R)
    return out


def rotations_of_cuboid():
    """The 8 proper rotations mapping the 2 x 8 x 2 cuboid onto itself (y is the long axis)."""
    out = []
    for R in rotations_of_cube():
        if abs(R[1, 1]) == 1.0:
            out.append(R)
    return out


# ---------------------------------------------------------------------------
# force closure
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["cube", "cuboid"])
@pytest.mark.parametrize("k, n_sets", [(3, 2000), (2, 200), (4, 400)])
def test_force_closure_agrees_with_lp_reference(name, k, n_sets):
    obj = OBJECTS[name]
    rng = np.random.default_rng({"cube": 10, "cuboid": 11}[name] * 10 + k)
    n_closed = n_ambiguous = 0
    mismatches = []
    for trial in range(n_sets):
        p, n = sample_contacts(obj, k, rng, margin=0.0 if trial % 4 == 0 else 0.002)
        ours = is_force_closure(p, n, MU)
        ref, ambiguous = ref_closure(ref_wrenches(p, n), normals=n, points=p)
        if ambiguous:
            n_ambiguous += 1
            continue
        n_closed += ref
        if ours != ref:
            mismatches.append((trial, ours, ref))
    assert not mismatches, mismatches[:5]
    assert n_ambiguous <= n_sets // 100
    if k == 2:
        assert n_closed == 0  # two point contacts never resist the torque about their line
    else:
        assert n_closed > n_sets // 50  # the sample has both outcomes


@pytest.mark.parametrize("name", ["cube", "cuboid"])
def test_force_closure_agrees_with_convex_hull(name):
    obj = OBJECTS[name]
    rng = np.random.default_rng(20 if name == "cube" else 21)
    checked = 0
    for _ in range(300):
        p, n = sample_contacts(obj, 3, rng)
        W = ref_wrenches(p, n)
        try:
            eps = hull_epsilon(W)
        except QhullError:
            continue  # flat point set: rank < 6, cannot be closure
        if abs(eps) < 1e-9:
            continue
        assert is_force_closure(p, n, MU) == (eps > 0)
        checked += 1
    assert checked > 250


def test_three_contacts_on_one_face_are_not_closure():
    a = A_CUBE
    p = np.array([[0.01, 0.0, a], [-0.01, 0.01, a], [0.0, -0.012, a]])
    n = np.tile([0.0, 0.0, -1.0], (3, 1))
    assert not is_force_closure(p, n, MU)
    assert not ref_closure(ref_wrenches(p, n))[0]
    assert force_closure_margin(p, n, MU) == 0.0
    # not even with a huge friction coefficient: nothing can pull the object down
    assert not is_force_closure(p, n, 10.0)


@pytest.mark.parametrize(
    "p",
    [
        [[A_CUBE, 0.0, 0.0], [-A_CUBE, 0.0, 0.0], [0.0, A_CUBE, 0.0]],
        [[A_CUBE, 0.01, 0.005], [-A_CUBE, 0.012, -0.004], [0.003, A_CUBE, 0.01]],
    ],
)
def test_two_opposite_faces_plus_a_third_are_closure(p):
    p = np.array(p)
    n = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0]])
    assert is_force_closure(p, n, MU)
    assert ref_closure(ref_wrenches(p, n))[0]
    assert force_closure_margin(p, n, MU) > 0.0


def test_exactly_antipodal_pair_plus_third_face_is_closure_for_any_friction():
    # Squeezing the antipodal pair harder buys friction for any mu > 0; the margin shrinks with mu.
    a = A_CUBE
    p = np.array([[a, 0.0, 0.0], [-a, 0.0, 0.0], [0.0, a, 0.0]])
    n = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0]])
    margins = [force_closure_margin(p, n, mu, scale=a) for mu in (1e-3, 0.1, 0.5)]
    assert is_force_closure(p, n, 1e-3)
    assert 0 < margins[0] < margins[1] < margins[2]


def test_cuboid_pinch_plus_end_face_is_closure():
    h = CUBOID.half_size
    p = np.array([[h[0], 0.01, 0.0], [-h[0], 0.01, 0.0], [0.0, h[1], 0.0]])
    n = np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0]])
    assert is_force_closure(p, n, MU) and ref_closure(ref_wrenches(p, n))[0]


@pytest.mark.parametrize("mu", [0.5, 2.0, 50.0])
def test_two_antipodal_contacts_are_not_closure(mu):
    a = A_CUBE
    p = np.array([[a, 0.0, 0.0], [-a, 0.0, 0.0]])
    n = np.array([[-1.0, 0, 0], [1.0, 0, 0]])
    assert not is_force_closure(p, n, mu)
    assert force_closure_margin(p, n, mu) == 0.0
    W = ref_wrenches(p, n, mu)
    assert np.linalg.matrix_rank(W, tol=1e-9) == 5  # no torque about the contact line


def test_corner_and_edge_contacts():
    a = A_CUBE
    tetra = a * np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    diag = -tetra / np.linalg.norm(tetra, axis=1, keepdims=True)
    cases = [
        # four corners of a tetrahedron, pushing towards the centre: friction resists every torque
        (tetra, diag, True),
        # three of them: all normal lines meet at the centre and the pushes do not balance
        (tetra[:3], diag[:3], False),
        # corners pinched along a body diagonal
        (np.array([[a, a, a], [-a, -a, -a]]), np.array([[-1.0, 0, 0], [1.0, 0, 0]]), False),
        # three contacts on one edge line: collinear, rank 5
        (
            np.array([[a, a, 0.01], [a, a, -0.01], [a, a, 0.02]]),
            np.array([[-1.0, 0, 0], [0, -1.0, 0], [-1.0, 0, 0]]),
            False,
        ),
        # opposite faces plus a third face, with the contacts on edges
        (np.array([[a, 0.0, a], [-a, 0.0, a], [0.0, a, a]]), np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0]]), True),
    ]
    for p, n, expected in cases:
        ref, ambiguous = ref_closure(ref_wrenches(p, n))
        assert not ambiguous
        assert ref == expected
        assert is_force_closure(p, n, MU) == expected
        assert (force_closure_margin(p, n, MU) > 0) == expected


@pytest.mark.parametrize("n_edges", [3, 6, 8])
def test_force_closure_with_other_pyramids(n_edges):
    rng = np.random.default_rng(30 + n_edges)
    for _ in range(200):
        p, n = sample_contacts(CUBE, 3, rng)
        ref, ambiguous = ref_closure(ref_wrenches(p, n, MU, n_edges), normals=n, points=p)
        if not ambiguous:
            assert is_force_closure(p, n, MU, n_edges) == ref


def test_force_closure_is_scale_free_and_accepts_unnormalised_normals():
    rng = np.random.default_rng(4)
    for _ in range(100):
        p, n = sample_contacts(CUBE, 3, rng)
        assert is_force_closure(p, n, MU) == is_force_closure(p, 7.5 * n, MU)
        s = force_closure_margin(p, n, MU, scale=0.02)
        assert (s > 0) == is_force_closure(p, n, MU) == (force_closure_margin(p, n, MU, scale=0.2) > 0)


# ---------------------------------------------------------------------------
# margin
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["cube", "cuboid"])
def test_margin_definition_and_bounds(name):
    """margin = t* sigma_min / 2 exactly; 0 outside closure; 0 < margin <= epsilon inside."""
    obj = OBJECTS[name]
    scale = float(np.max(obj.half_size))
    rng = np.random.default_rng(40 if name == "cube" else 41)
    n_closed = 0
    for _ in range(400):
        p, n = sample_contacts(obj, 3, rng)
        m = force_closure_margin(p, n, MU, scale=scale)
        W = ref_wrenches(p, n, scale=scale)
        closed, ambiguous = ref_closure(W, normals=n, points=p)
        if ambiguous:
            continue
        if not closed:
            assert m == 0.0
            continue
        n_closed += 1
        t = ref_lambda_min(W)
        sigma = np.linalg.svd(W, compute_uv=False)[-1]
        assert m == pytest.approx(0.5 * t * sigma, rel=1e-6, abs=1e-12)
        eps = hull_epsilon(W)
        assert 0.0 < m <= eps * (1 + 1e-9)
    assert n_closed > 20


def test_margin_ranks_grasps_like_the_ferrari_canny_epsilon():
    from scipy.stats import spearmanr

    rng = np.random.default_rng(42)
    margins, eps = [], []
    while len(margins) < 60:
        p, n = sample_closure_grasp(CUBE, 3, rng)
        margins.append(force_closure_margin(p, n, MU, scale=A_CUBE))
        eps.append(hull_epsilon(ref_wrenches(p, n, scale=A_CUBE)))
    assert spearmanr(margins, eps)[0] > 0.85


@pytest.mark.parametrize("name", ["cube", "cuboid"])
def test_margin_invariant_to_contact_order(name):
    obj = OBJECTS[name]
    rng = np.random.default_rng(50 if name == "cube" else 51)
    for k in (3, 4):
        for _ in range(15):
            p, n = sample_closure_grasp(obj, k, rng)
            m0 = force_closure_margin(p, n, MU)
            assert m0 > 0
            for perm in itertools.permutations(range(k)):
                perm = list(perm)
                assert force_closure_margin(p[perm], n[perm], MU) == pytest.approx(m0, rel=1e-6, abs=1e-12)
                assert is_force_closure(p[perm], n[perm], MU)


@pytest.mark.parametrize("name", ["cube", "cuboid"])
def test_margin_invariant_to_symmetry_rotations_of_the_object_frame(name):
    """Rotating points and normals by a rotation that maps the pyramids onto themselves
    (object symmetries, face contacts with 4-edge pyramids) leaves the margin unchanged."""
    obj = OBJECTS[name]
    rotations = rotations_of_cube() if name == "cube" else rotations_of_cuboid()
    assert len(rotations) == (24 if name == "cube" else 8)
    rng = np.random.default_rng(60 if name == "cube" else 61)
    for _ in range(6):
        p, n = sample_closure_grasp(obj, 3, rng)
        m0 = force_closure_margin(p, n, MU)
        for R in rotations:
            assert force_closure_margin(p @ R.T, n @ R.T, MU) == pytest.approx(m0, rel=1e-6, abs=1e-12)


def test_margin_single_and_zero_contacts():
    assert force_closure_margin([[A_CUBE, 0, 0]], [[-1.0, 0, 0]], MU) == 0.0
    assert not is_force_closure([[0.0, 0, 0]], [[-1.0, 0, 0]], MU)


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("fn", [is_force_closure, force_closure_margin])
def test_closure_bad_input(fn):
    p, n = good_grasp()
    n0 = n.copy()
    n0[2] = 0.0
    with pytest.raises(InvalidInputError, match=r"normals\[2\]"):
        fn(p, n0, MU)
    p2 = p.copy()
    p2[2] = p2[0]
    with pytest.raises(InvalidInputError, match=r"points\[0\] and points\[2\]"):
        fn(p2, n, MU)
    for mu in (0.0, -0.5, np.nan, np.inf):
        with pytest.raises(InvalidInputError, match="mu"):
            fn(p, n, mu)
    with pytest.raises(InvalidInputError):
        fn(p[:, :2], n, MU)
    with pytest.raises(InvalidInputError):
        fn(p, n[:2], MU)
    with pytest.raises(InvalidInputError):
        fn(np.zeros((0, 3)), np.zeros((0, 3)), MU)
    p_nan = p.copy()
    p_nan[1, 1] = np.nan
    with pytest.raises(InvalidInputError):
        fn(p_nan, n, MU)
    with pytest.raises(InvalidInputError, match="n_edges"):
        fn(p, n, MU, 2)
    assert isinstance(InvalidInputError("x"), ValueError)


def test_closure_tol_and_scale_bad_input():
    p, n = good_grasp()
    with pytest.raises(InvalidInputError, match="tol"):
        is_force_closure(p, n, MU, tol=-1.0)
    with pytest.raises(InvalidInputError, match="scale"):
        force_closure_margin(p, n, MU, scale=0.0)


# ---------------------------------------------------------------------------
# the references themselves, the boundary of closure, a second LP solver
# ---------------------------------------------------------------------------


def test_separating_directions_of_the_reference_agree_with_the_lp():
    """Where the reference finds a separating wrench direction, the LP has t* <= 0 (or W is rank
    deficient): the shortcut never decides differently from the LP."""
    rng = np.random.default_rng(12)
    n_separated = 0
    for trial in range(300):
        obj = CUBE if trial % 2 else CUBOID
        p, n = sample_contacts(obj, 3 + trial % 2, rng, margin=0.0 if trial % 4 == 0 else 0.002)
        W = ref_wrenches(p, n)
        if separating_direction(W, n, p) is None:
            continue
        n_separated += 1
        t = ref_lambda_min(W)
        s = np.linalg.svd(W, compute_uv=False)
        assert t is None or t <= 1e-12 or s[-1] <= 1e-9 * s[0]
        assert not is_force_closure(p, n, MU)
    assert n_separated > 100


# Random contacts (seeded sampling) on which the NNLS cone test is inconclusive, with t* = 0 exactly:
# two contacts on opposite faces squeeze each other within their pyramids, the third cannot help.
BOUNDARY_GRASPS = [
    (
        "cube",
        [
            [0.0325, 0.013264569196412007, -0.023480232295860486],
            [-0.00403873407667278, 0.0325, -0.004382652046772384],
            [0.003307964563330371, -0.0325, 0.02066346346765886],
        ],
        [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0]],
    ),
    (
        "cuboid",
        [
            [-0.01, 0.018263716903180263, 0.003076212520325001],
            [-0.002105217973115295, 0.023155834920460742, 0.01],
            [-0.0009892466785318562, 0.03201851310163875, -0.01],
        ],
        [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 0.0, 1.0]],
    ),
]


@pytest.mark.parametrize("name, p, n", BOUNDARY_GRASPS)
def test_grasps_on_the_boundary_of_closure_are_settled_by_the_lp(name, p, n, monkeypatch):
    import rrc_opt.grasp.closure as closure

    p, n = np.array(p), np.array(n)
    assert OBJECTS[name].half_size.max() > 0
    W = ref_wrenches(p, n)
    assert abs(ref_lambda_min(W)) <= 1e-12  # the origin is on the boundary of conv(W)
    assert np.linalg.svd(W, compute_uv=False)[-1] > 1e-3  # at full rank
    lp_calls = []
    lp_t = closure._lp_t

    def spy(W, x0):
        t = lp_t(W, x0)
        lp_calls.append((x0, t))
        return t

    monkeypatch.setattr(closure, "_lp_t", spy)
    assert not is_force_closure(p, n, MU)
    assert force_closure_margin(p, n, MU) == 0.0
    assert len(lp_calls) == 2 and all(x0 is None and t is not None and abs(t) < 1e-9 for x0, t in lp_calls)


@pytest.mark.parametrize("name", ["cube", "cuboid"])
def test_margin_agrees_with_clarabel(name):
    """t* by Clarabel (an interior-point method, through qpsolvers) on the LP in (lambda, t):
    ``max t  s.t.  W lambda = 0, sum(lambda) = 1, t - lambda_ij <= 0``; the margin is t* sigma_min / 2."""
    pytest.importorskip("clarabel")
    from qpsolvers import Problem, solve_problem
    from scipy.sparse import csc_matrix

    obj = OBJECTS[name]
    scale = float(np.max(obj.half_size))
    rng = np.random.default_rng(46 if name == "cube" else 47)
    for trial in range(40):
        p, n = sample_closure_grasp(obj, 3 + trial % 2, rng)
        W = ref_wrenches(p, n, scale=scale)
        N = W.shape[1]
        q = np.r_[np.zeros(N), -1.0]
        G = np.hstack([-np.eye(N), np.ones((N, 1))])
        A = np.vstack([np.hstack([W, np.zeros((6, 1))]), np.r_[np.ones(N), 0.0]])
        b = np.r_[np.zeros(6), 1.0]
        problem = Problem(csc_matrix((N + 1, N + 1)), q, csc_matrix(G), np.zeros(N), csc_matrix(A), b)
        sol = solve_problem(problem, "clarabel", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        assert sol.found
        t = sol.x[-1]
        assert 0.0 < t <= 1.0 / N + 1e-12
        sigma = np.linalg.svd(W, compute_uv=False)[-1]
        assert force_closure_margin(p, n, MU, scale=scale) == pytest.approx(0.5 * t * sigma, rel=1e-6)
