"""Tests of rrc_opt.grasp.distribution: minimum-norm contact forces for a wrench.

The library's answers are checked against independent formulations: a KKT
certificate (NNLS on the multipliers), SLSQP and Clarabel (through qpsolvers)
on the QP written here, and an LP feasibility test (HiGHS).
"""

from __future__ import annotations

from typing import get_args

import numpy as np
import pytest
from force_refs import (
    A_CUBE,
    G_ACC,
    MU,
    OBJECTS,
    check_feasible,
    facet_rows,
    good_grasp,
    gravity_wrench,
    qp_data,
    sample_closure_grasp,
    sample_contacts,
)
from scipy.optimize import linprog, minimize, nnls

from rrc_opt.errors import InvalidInputError
from rrc_opt.grasp import ForceResult, ForceStatus, WrenchDistributor
from rrc_opt.model.objects import CUBE, CUBOID


def kkt_certificate(x, Aeq, beq, D, d):
    """Relative residual of the best KKT multipliers for min ||x||^2 s.t. Aeq x = beq, D x >= d.

    Stationarity 2x = Aeq^T y + D_act^T z with y free and z >= 0 on the active rows
    (within 1e-7 of their bound), solved by NNLS over (y+, y-, z). A (near) zero residual
    plus feasibility certifies that x is the optimum of this convex QP.
    """
    active = D @ x - d <= 1e-7
    M = np.hstack([Aeq.T, -Aeq.T, D[active].T])
    _, res = nnls(M, 2 * x)
    return res / max(1.0, np.linalg.norm(x))


def test_kkt_certificate_rejects_feasible_but_not_optimal_forces():
    rng = np.random.default_rng(84)
    for _ in range(20):
        p, n = sample_closure_grasp(CUBE, 3, rng)
        w = gravity_wrench(CUBE, rng)
        Aeq, beq, D, d = qp_data(p, n, w, 0.1)
        # a vertex of the feasible set, pushed well inside (any feasible point but the optimum)
        c = -np.ones(len(d)) @ D
        lp = linprog(c, A_ub=-D, b_ub=-d, A_eq=Aeq, b_eq=beq, bounds=[(-100, 100)] * 9, method="highs")
        assert lp.status == 0
        assert kkt_certificate(lp.x, Aeq, beq, D, d) > 1e-3
        x = WrenchDistributor(min_normal_force=0.1).solve(p, n, w).forces.ravel()
        assert kkt_certificate(x, Aeq, beq, D, d) < 1e-6


def slsqp_forces(p, n, w, f_min, x0):
    Aeq, beq, D, d = qp_data(p, n, w, f_min)
    # Same constraints with the torque rows in N (divided by a length): SLSQP diverges on
    # the raw centimetre lever arms.
    s = float(np.max(np.linalg.norm(p, axis=1)))
    Aeq, beq = Aeq.copy(), beq.copy()
    Aeq[3:] /= s
    beq[3:] /= s
    r = minimize(
        lambda x: x @ x,
        x0,
        jac=lambda x: 2 * x,
        constraints=[
            {"type": "eq", "fun": lambda x: Aeq @ x - beq, "jac": lambda x: Aeq},
            {"type": "ineq", "fun": lambda x: D @ x - d, "jac": lambda x: D},
        ],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 1000},
    )
    return r.x.reshape(-1, 3) if r.success else None


@pytest.mark.parametrize("name", ["cube", "cuboid"])
@pytest.mark.parametrize("f_min", [0.0, 0.3])
def test_distribution_is_feasible_and_optimal(name, f_min):
    obj = OBJECTS[name]
    rng = np.random.default_rng(70 + (name == "cuboid") + int(10 * f_min))
    dist = WrenchDistributor(3, MU, 4, f_min)
    n_slsqp = 0
    for trial in range(120):
        p, n = sample_closure_grasp(obj, 3, rng)
        w = gravity_wrench(obj, rng)
        r = dist.solve(p, n, w)
        assert isinstance(r, ForceResult)
        assert r.found and r.status == "solved", r
        assert r.forces.shape == (3, 3)
        assert r.residual < 1e-6
        check_feasible(r.forces, p, n, w, f_min)
        # Optimality: KKT multipliers with the right signs exist (sufficient for this convex QP).
        Aeq, beq, D, d = qp_data(p, n, w, f_min)
        assert kkt_certificate(r.forces.ravel(), Aeq, beq, D, d) < 1e-6
        if trial < 40:
            # Second solver. SLSQP's line search fails on grasps near the edge of closure
            # that need large squeezing forces; compare where it converges.
            ref = slsqp_forces(p, n, w, f_min, x0=np.zeros(9))
            if ref is not None:
                n_slsqp += 1
                np.testing.assert_allclose(r.forces, ref, atol=1e-5 * max(1.0, np.abs(ref).max()))
    assert n_slsqp >= 25


def test_distribution_with_world_points_and_center():
    rng = np.random.default_rng(80)
    dist = WrenchDistributor()
    p, n = sample_closure_grasp(CUBE, 3, rng)
    w = gravity_wrench(CUBE, rng)
    c = np.array([0.05, -0.02, 0.0325])
    r1 = dist.solve(p, n, w)
    r2 = WrenchDistributor().solve(p + c, n, w, center=c)
    np.testing.assert_allclose(r1.forces, r2.forces, atol=1e-8)


def test_distribution_warm_start_follows_a_moving_problem():
    """A slowly rotating grasp and a varying wrench: warm solves equal cold ones."""
    rng = np.random.default_rng(81)
    p0, n0 = sample_closure_grasp(CUBE, 3, rng)
    warm = WrenchDistributor(min_normal_force=0.1)
    cold = WrenchDistributor(min_normal_force=0.1, warm_start=False)
    iterations = {"warm": 0, "cold": 0}
    for step in range(200):
        th = 0.005 * step
        R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
        w = np.r_[0.0, 0.0, CUBE.mass * G_ACC, 0.0, 0.0, 0.0] + 0.1 * np.sin(0.05 * step) * np.r_[1, 0, 0, 0, 0, 0.01]
        rw = warm.solve(p0 @ R.T, n0 @ R.T, w)
        rc = cold.solve(p0 @ R.T, n0 @ R.T, w)
        assert rw.found and rc.found
        np.testing.assert_allclose(rw.forces, rc.forces, atol=1e-6)
        iterations["warm"] += rw.iterations
        iterations["cold"] += rc.iterations
    assert iterations["warm"] < iterations["cold"]


def test_distribution_after_unrelated_problems():
    """Warm solves across unrelated problems (penalty parameters reset) agree with cold solves."""
    rng = np.random.default_rng(83)
    warm = WrenchDistributor(min_normal_force=0.05)
    cold = WrenchDistributor(min_normal_force=0.05, warm_start=False)
    for _ in range(60):
        p, n = sample_closure_grasp(CUBOID, 3, rng)
        w = gravity_wrench(CUBOID, rng)
        rw, rc = warm.solve(p, n, w), cold.solve(p, n, w)
        assert rw.found and rc.found
        np.testing.assert_allclose(rw.forces, rc.forces, atol=1e-6 * max(1.0, np.abs(rc.forces).max()))


def test_distribution_active_mask():
    rng = np.random.default_rng(82)
    p3, n3 = sample_closure_grasp(CUBE, 3, rng)
    extra_p, extra_n = sample_contacts(CUBE, 1, rng)
    p = np.vstack([p3[:1], extra_p, p3[1:]])
    n = np.vstack([n3[:1], extra_n, n3[1:]])
    w = gravity_wrench(CUBE, rng)
    r4 = WrenchDistributor(4).solve(p, n, w, active=[True, False, True, True])
    r3 = WrenchDistributor(3).solve(p3, n3, w)
    assert r4.found and r3.found
    np.testing.assert_array_equal(r4.forces[1], 0.0)
    np.testing.assert_allclose(r4.forces[[0, 2, 3]], r3.forces, atol=1e-7)
    # an inactive contact may carry a zero normal or repeat another's point
    n_bad = n.copy()
    n_bad[1] = 0.0
    p_bad = p.copy()
    p_bad[1] = p[0]
    assert WrenchDistributor(4).solve(p_bad, n_bad, w, active=np.array([1, 0, 1, 1])).found
    # no active contact: only a zero wrench is feasible
    none = WrenchDistributor(4).solve(p, n, w, active=[False] * 4)
    assert not none.found and none.status == "no_active_contacts"
    np.testing.assert_array_equal(none.forces, 0.0)
    assert WrenchDistributor(4).solve(p, n, np.zeros(6), active=[False] * 4).found


def test_distribution_infeasible_wrenches_are_reported():
    a = A_CUBE
    single = WrenchDistributor(1)
    p1, n1 = np.array([[a, 0.01, 0.0]]), np.array([[-1.0, 0, 0]])
    cases = [
        (single, p1, n1, np.r_[0, 0, 0, 5.0, 2.0, 1.0]),  # huge torque, one contact
        (single, p1, n1, np.r_[1.0, 0, 0, 0, 0, 0]),  # pull along the outward normal
    ]
    top = np.array([[0.01, 0.0, a], [-0.01, 0.01, a], [0.0, -0.012, a]])
    down = np.tile([0.0, 0.0, -1.0], (3, 1))
    cases.append((WrenchDistributor(3), top, down, np.r_[0, 0, 1.0, 0, 0, 0]))  # lift by pushing down
    cases.append((WrenchDistributor(3, min_normal_force=1.0), top, down, np.zeros(6)))  # squeeze from one side
    for dist, p, n, w in cases:
        r = dist.solve(p, n, w)
        assert not r.found
        assert r.status == "infeasible", r.status
        np.testing.assert_array_equal(r.forces, 0.0)
        assert r.residual == pytest.approx(np.linalg.norm(w))
    # the distributor still works after a failure
    ok = single.solve(p1, n1, np.r_[-1.0, 0, 0, 0, 0, 0.01])  # push at (a, 0.01, 0): torque p x f
    assert ok.found
    np.testing.assert_allclose(ok.forces, [[-1.0, 0, 0]], atol=1e-7)


@pytest.mark.parametrize("k", [2, 3])
def test_distribution_feasibility_agrees_with_lp(k):
    """found == (the constraints admit a solution), by an LP with a slack s:
    max s s.t. G f = w, facet rows >= s, normal rows >= f_min + s, s <= 1."""
    rng = np.random.default_rng(90 + k)
    f_min = 0.05
    dist = WrenchDistributor(k, MU, 4, f_min)
    counts = {True: 0, False: 0}
    for _ in range(300):
        p, n = sample_contacts(CUBE, k, rng)
        w = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-0.02, 0.02, 3)]
        Aeq, beq, D, d = qp_data(p, n, w, f_min)
        N = Aeq.shape[1]
        c = np.r_[np.zeros(N), -1.0]
        res = linprog(
            c,
            A_ub=np.hstack([-D, np.ones((len(d), 1))]),
            b_ub=-d,
            A_eq=np.hstack([Aeq, np.zeros((6, 1))]),
            b_eq=beq,
            bounds=[(None, None)] * N + [(None, 1.0)],
            method="highs",
        )
        r = dist.solve(p, n, w)
        if res.status == 2:  # equality or constraints infeasible
            assert not r.found
            counts[False] += 1
        elif res.status == 0 and abs(res.x[-1]) > 1e-6:
            assert r.found == (res.x[-1] > 0), (res.x[-1], r.status)
            counts[r.found] += 1
        if r.found:
            check_feasible(r.forces, p, n, w, f_min)
    assert counts[False] > 10
    if k == 3:
        assert counts[True] > 10



@pytest.mark.parametrize("name", ["cube", "cuboid"])
def test_distribution_agrees_with_clarabel(name):
    """The QP written here (torque rows divided by a length for conditioning, which does not change the
    solution) solved by Clarabel, an interior-point method, through qpsolvers: the same forces."""
    pytest.importorskip("clarabel")
    from qpsolvers import Problem, solve_problem
    from scipy.sparse import csc_matrix

    obj = OBJECTS[name]
    rng = np.random.default_rng(75 if name == "cube" else 76)
    for trial in range(40):
        f_min = 0.0 if trial % 2 else 0.2
        p, n = sample_closure_grasp(obj, 3, rng)
        w = gravity_wrench(obj, rng)
        r = WrenchDistributor(3, MU, 4, f_min).solve(p, n, w)
        assert r.found
        Aeq, beq, D, d = qp_data(p, n, w, f_min)
        s = float(np.max(np.linalg.norm(p, axis=1)))
        Aeq, beq = Aeq.copy(), beq.copy()
        Aeq[3:] /= s
        beq[3:] /= s
        problem = Problem(csc_matrix(2.0 * np.eye(9)), np.zeros(9), csc_matrix(-D), -d, csc_matrix(Aeq), beq)
        sol = solve_problem(problem, "clarabel", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        assert sol.found
        ref = sol.x.reshape(3, 3)
        np.testing.assert_allclose(r.forces, ref, atol=1e-6 * max(1.0, np.abs(ref).max()))


def ref_residual(forces, p, w):
    """||(sum f_i, sum p_i x f_i) - w|| [N, N m]."""
    return float(np.linalg.norm(np.r_[forces.sum(axis=0), np.cross(p, forces).sum(axis=0)] - w))


def ref_violation(forces, n, f_min, mu=MU, n_edges=4):
    """Largest violation [N] of ``c . f <= mu cos(pi/m) n . f`` (c the unit tangent towards a facet) and
    ``n . f >= f_min``, from the unit inward facet normals v of :func:`facet_rows`: v is
    ``mu cos(pi/m) n - c`` normalised, so ``c . f - mu cos(pi/m) n . f = -(v . f) sqrt(1 + (mu cos(pi/m))^2)``."""
    nu = n / np.linalg.norm(n, axis=1, keepdims=True)
    facets = -np.einsum("kmi,ki->km", facet_rows(nu, mu, n_edges), forces) * np.hypot(1.0, mu * np.cos(np.pi / n_edges))
    normals = f_min - np.einsum("ki,ki->k", forces, nu)
    return max(0.0, float(facets.max()), float(normals.max()))


def test_result_residual_and_violation_are_those_of_the_returned_forces():
    """On solved problems (tight and loose tolerances, new contacts and repeated ones) and on unsolved ones,
    ``residual`` and ``violation`` equal the wrench error and the constraint violation computed here."""
    rng = np.random.default_rng(86)
    distributors = [
        WrenchDistributor(3, MU, 4, 0.2),
        WrenchDistributor(3, MU, 4, 0.2, eps_abs=1e-3, tol=1e-2, warm_start=False),  # visible violations
    ]
    n_visible = 0
    for dist in distributors:
        for trial in range(30):
            if trial % 3 == 0 or trial == 1:
                p, n = sample_closure_grasp(CUBE if trial % 2 else CUBOID, 3, rng)
            w = gravity_wrench(CUBE, rng)  # repeated contacts: only the wrench changes
            r = dist.solve(p, n, w)
            assert r.found and r.status == "solved" and r.status in get_args(ForceStatus)
            assert r.residual == pytest.approx(ref_residual(r.forces, p, w), rel=1e-9, abs=1e-12)
            assert r.violation == pytest.approx(ref_violation(r.forces, n, 0.2), rel=1e-9, abs=1e-12)
            assert r.residual <= dist.tol * max(1.0, np.linalg.norm(w))
            assert r.violation <= dist.tol
            n_visible += r.violation > 1e-6
    assert n_visible > 5
    # unsolved: zero forces, the whole wrench missing, the normal forces short by min_normal_force
    a = A_CUBE
    top = np.array([[0.01, 0.0, a], [-0.01, 0.01, a], [0.0, -0.012, a]])
    down = np.tile([0.0, 0.0, -1.0], (3, 1))
    for f_min, w in ((0.0, np.r_[0, 0, 1.0, 0, 0, 0]), (1.0, np.zeros(6)), (0.5, np.r_[0, 0, 1.0, 0, 0, 0.01])):
        r = WrenchDistributor(3, MU, 4, f_min).solve(top, down, w)
        assert not r.found and r.status == "infeasible" and r.status in get_args(ForceStatus)
        assert r.residual == pytest.approx(ref_residual(r.forces, top, w), abs=1e-15)
        assert r.violation == ref_violation(r.forces, down, f_min) == f_min
    # active mask: the inactive contact is not constrained
    p, n = good_grasp()
    r = WrenchDistributor(3, MU, 4, 0.3).solve(p, n, np.r_[0, 0, 1.0, 0, 0, 0], active=[True, True, False])
    assert r.found
    assert r.violation == pytest.approx(ref_violation(r.forces[:2], n[:2], 0.3), abs=1e-12)
    assert r.residual == pytest.approx(ref_residual(r.forces, p, np.r_[0, 0, 1.0, 0, 0, 0]), abs=1e-12)
    none = WrenchDistributor(3, MU, 4, 0.3).solve(p, n, np.r_[0, 0, 1.0, 0, 0, 0], active=[False] * 3)
    assert not none.found and none.status == "no_active_contacts" and none.status in get_args(ForceStatus)
    assert none.residual == 1.0 and none.violation == 0.0

# ---------------------------------------------------------------------------
# bad input, the same-contacts path
# ---------------------------------------------------------------------------


def test_distributor_bad_input():
    p, n = good_grasp()
    w = np.r_[0, 0, 1.0, 0, 0, 0]
    for mu in (0.0, -1.0, np.nan):
        with pytest.raises(InvalidInputError, match="mu"):
            WrenchDistributor(mu=mu)
    with pytest.raises(InvalidInputError, match="min_normal_force"):
        WrenchDistributor(min_normal_force=-0.1)
    with pytest.raises(InvalidInputError, match="n_contacts"):
        WrenchDistributor(n_contacts=0)
    with pytest.raises(InvalidInputError, match="n_edges"):
        WrenchDistributor(n_edges=2)
    dist = WrenchDistributor()
    with pytest.raises(InvalidInputError, match="wrench"):
        dist.solve(p, n, np.r_[0, 0, np.nan, 0, 0, 0])
    with pytest.raises(InvalidInputError, match="wrench"):
        dist.solve(p, n, np.zeros(5))
    n0 = n.copy()
    n0[1] = 0.0
    with pytest.raises(InvalidInputError, match=r"normals\[1\]"):
        dist.solve(p, n0, w)
    p2 = p.copy()
    p2[1] = p2[2]
    with pytest.raises(InvalidInputError, match=r"points\[1\] and points\[2\]"):
        dist.solve(p2, n, w)
    with pytest.raises(InvalidInputError, match="points"):
        dist.solve(p[:2], n[:2], w)
    with pytest.raises(InvalidInputError, match="active"):
        dist.solve(p, n, w, active=[True, False])
    # the distributor is still usable
    assert dist.solve(p, n, w).found


def test_same_contacts_fast_path_matches_cold_solves():
    """A rigid grasp given in the object frame: only the wrench changes between solves."""
    from rrc_opt.grasp.sampler import heuristic_contacts

    rng = np.random.default_rng(8)
    pts, inward = heuristic_contacts(CUBE)[0]
    warm = WrenchDistributor(3, mu=0.5)
    n_fast = 0
    for _ in range(100):
        w = np.concatenate([rng.normal(0, 0.3, 3) + [0, 0, CUBE.mass * 9.81], rng.normal(0, 0.004, 3)])
        a = warm.solve(pts, inward, w)
        b = WrenchDistributor(3, mu=0.5).solve(pts, inward, w)
        assert a.found == b.found
        if a.found:
            n_fast += 1
            np.testing.assert_allclose(a.forces, b.forces, atol=1e-6)
            assert a.residual < 1e-6
    assert n_fast > 50


@pytest.mark.parametrize("active", [None, [True, True, False]])
def test_unchecked_solve_gives_the_forces_of_solve(active):
    """solve_unchecked on a grasp's arrays, step after step, gives the forces of solve on a twin distributor
    fed the same sequence, to the solver's tolerance (None where solve finds none)."""
    from rrc_opt.grasp.sampler import heuristic_contacts

    rng = np.random.default_rng(9)
    if active is None:
        pts, inward = (np.array(a, dtype=float) for a in heuristic_contacts(CUBE)[0])
    else:  # a pinch across x; the third contact is not used
        h = CUBE.half_size[0]
        pts = np.array([[-h, 0.0, 0.0], [h, 0.0, 0.0], [0.0, h, 0.0]])
        inward = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    mask = np.ones(3, bool) if active is None else np.array(active)
    fast, checked = (WrenchDistributor(3, mu=0.5, min_normal_force=0.5) for _ in range(2))
    found = 0
    for i in range(200):
        w = np.concatenate([rng.normal(0, 0.3, 3) + [0, 0, CUBE.mass * 9.81], rng.normal(0, 0.004, 3)])
        if active is not None:
            w[3] = 0.0  # a pinch cannot turn the object about its line
        if i % 50 == 49:
            w[3:] = 5.0  # an infeasible torque now and then
        got = fast.solve_unchecked(pts, inward, w, mask)
        ref = checked.solve(pts, inward, w, active=mask)
        assert (got is not None) == ref.found
        if got is not None:
            found += 1
            # Where ProxSuite runs (the infeasible wrenches and the steps after them) its iterates depend on the
            # alignment of its work arrays, which differs between two instances: equal to its tolerance.
            np.testing.assert_allclose(got, ref.forces, rtol=0, atol=1e-7)
    assert found > 150
