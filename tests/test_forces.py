"""Tests of rrc_opt.grasp.forces: cones, grasp matrix, force closure, wrench distribution.

The library's answers are checked against independent formulations: scipy's
HiGHS LP and qhull convex hulls for force closure, an LP feasibility test, SLSQP
and a KKT certificate (NNLS on the multipliers) for the wrench distribution.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linprog, minimize, nnls
from scipy.spatial import ConvexHull, QhullError
from verify import lambda_min_lp

from rrc_opt.errors import InvalidInputError
from rrc_opt.grasp import ForceResult, WrenchDistributor, force_closure_margin, is_force_closure
from rrc_opt.grasp.forces import friction_cone_edges, grasp_matrix, primitive_wrenches
from rrc_opt.model.objects import CUBE, CUBOID

MU = 0.5
G_ACC = 9.81
OBJECTS = {"cube": CUBE, "cuboid": CUBOID}
A_CUBE = float(CUBE.half_size[0])


# ---------------------------------------------------------------------------
# independent references
# ---------------------------------------------------------------------------


def ref_wrenches(points, normals, mu=MU, n_edges=4, scale=None):
    """(6, k m) primitive wrenches built with np.cross from the library's edges."""
    p = np.asarray(points, float)
    n = np.asarray(normals, float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    if scale is None:
        scale = max(float(np.max(np.linalg.norm(p, axis=1))), 0.0) or 1.0
    E = friction_cone_edges(n, mu, n_edges)  # (k, m, 3)
    T = np.cross(p[:, None, :], E) / scale
    return np.concatenate([E, T], axis=2).reshape(-1, 6).T


ref_lambda_min = lambda_min_lp


def ref_closure(W, band=1e-7):
    """(closure, ambiguous): full rank and origin strictly inside conv(W), by SVD + HiGHS.

    t* = 0 exactly is common and not ambiguous: e.g. two contacts squeezing along
    their joining line inside both pyramids balance each other while the third
    contact cannot join in; the origin is then on the boundary of conv(W).
    ``ambiguous`` flags the rank ratio or 0 < t* <= ``band``.
    """
    s = np.linalg.svd(W, compute_uv=False)
    ratio = s[-1] / s[0] if W.shape[1] >= 6 else 0.0
    t = ref_lambda_min(W)
    full = ratio > 1e-9
    closed = bool(full and t is not None and t > band)
    ambiguous = (1e-11 < ratio < 1e-7) or (full and t is not None and 1e-12 <= t <= band)
    return closed, ambiguous


def hull_epsilon(W):
    """Ferrari-Canny epsilon from qhull: min distance from the origin to a facet (<= 0 outside)."""
    h = ConvexHull(W.T)
    # equations: normal . x + offset <= 0 inside, unit normals.
    return float(-np.max(h.equations[:, -1]))


def sample_contacts(obj, k, rng, margin=0.002):
    p, outward, _ = obj.sample_surface(k, rng, margin)
    return p, -outward


def sample_closure_grasp(obj, k, rng, margin=0.002):
    while True:
        p, n = sample_contacts(obj, k, rng, margin)
        if is_force_closure(p, n, MU):
            return p, n


def facet_rows(normals, mu=MU, n_edges=4):
    """(k, m, 3) inward facet normals v of the pyramids, from consecutive edges: v . f >= 0 inside."""
    n = np.asarray(normals, float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    E = friction_cone_edges(n, mu, n_edges)
    V = np.cross(E, np.roll(E, -1, axis=1))
    V *= np.sign(np.einsum("kmi,ki->km", V, n))[..., None]
    return V / np.linalg.norm(V, axis=2, keepdims=True)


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
# friction cone edges and grasp matrix
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("n_edges", [3, 4, 6, 8])
def test_friction_cone_edges_lie_on_the_cone(n_edges):
    rng = np.random.default_rng(1)
    normals = rng.normal(size=(50, 3)) * rng.uniform(0.1, 5.0, size=(50, 1))  # not unit on purpose
    E = friction_cone_edges(normals, 0.7, n_edges)
    assert E.shape == (50, n_edges, 3)
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    # Unit normal component, tangential part of length mu: the edges lie on the cone surface.
    np.testing.assert_allclose(np.einsum("kmi,ki->km", E, n), 1.0, atol=1e-12)
    tang = E - n[:, None, :]
    np.testing.assert_allclose(np.linalg.norm(tang, axis=2), 0.7, atol=1e-12)
    # Evenly spaced around the normal.
    cosines = np.einsum("kmi,kmi->km", tang, np.roll(tang, -1, axis=1)) / 0.49
    np.testing.assert_allclose(cosines, np.cos(2 * np.pi / n_edges), atol=1e-12)
    # Same winding for every contact: (t_j x t_j+1) along +n.
    assert np.all(np.einsum("kmi,ki->km", np.cross(tang, np.roll(tang, -1, axis=1)), n) > 0)


def test_friction_cone_edges_small_and_large_batches_agree():
    # few contacts go through a plain-float path, many through numpy
    rng = np.random.default_rng(5)
    normals = rng.normal(size=(40, 3))
    normals[:4] = [[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [0, -1.0, 0]]
    np.testing.assert_allclose(friction_cone_edges(normals[:3], MU), friction_cone_edges(normals, MU)[:3], atol=1e-15)
    np.testing.assert_allclose(friction_cone_edges(normals[3:9], MU), friction_cone_edges(normals, MU)[3:9], atol=1e-15)


def test_friction_cone_edges_axis_aligned_for_face_normals():
    E = friction_cone_edges(-CUBE.face_normals, MU, 4)
    for face in range(6):
        tang = E[face] + CUBE.face_normals[face]
        # each tangential part is +-mu along one coordinate axis
        assert np.all(np.sort(np.abs(tang), axis=1)[:, :2] == 0.0)
        np.testing.assert_allclose(np.abs(tang).max(axis=1), MU)


def test_grasp_matrix_maps_forces_to_scaled_wrench():
    rng = np.random.default_rng(2)
    for k in (1, 2, 3, 5):
        p = rng.uniform(-0.05, 0.05, size=(k, 3))
        f = rng.normal(size=(k, 3))
        scale = 0.0325
        G = grasp_matrix(p, scale)
        assert G.shape == (6, 3 * k)
        w = G @ f.ravel()
        np.testing.assert_allclose(w[:3], f.sum(axis=0), atol=1e-12)
        np.testing.assert_allclose(w[3:] * scale, np.cross(p, f).sum(axis=0), atol=1e-12)


def test_primitive_wrenches_match_reference():
    rng = np.random.default_rng(3)
    p, n = sample_contacts(CUBE, 3, rng)
    np.testing.assert_allclose(primitive_wrenches(p, n, MU, 4, 0.04), ref_wrenches(p, n, MU, 4, 0.04), atol=1e-12)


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
        ref, ambiguous = ref_closure(ref_wrenches(p, n))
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
        ref, ambiguous = ref_closure(ref_wrenches(p, n, MU, n_edges))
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
        closed, ambiguous = ref_closure(W)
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
# wrench distribution
# ---------------------------------------------------------------------------


def gravity_wrench(obj, rng, extra_force=0.2, extra_torque=0.005):
    w = np.zeros(6)
    w[2] = obj.mass * G_ACC
    w[:3] += rng.uniform(-extra_force, extra_force, size=3)
    w[3:] += rng.uniform(-extra_torque, extra_torque, size=3)
    return w


def check_feasible(forces, p, n, w, f_min, mu=MU, n_edges=4):
    wrench = np.r_[forces.sum(axis=0), np.cross(p, forces).sum(axis=0)]
    assert np.linalg.norm(wrench - w) < 1e-6
    nu = n / np.linalg.norm(n, axis=1, keepdims=True)
    assert np.all(np.einsum("ki,ki->k", forces, nu) >= f_min - 1e-7)
    V = facet_rows(nu, mu, n_edges)
    assert np.all(np.einsum("kmi,ki->km", V, forces) >= -1e-7)


def qp_data(p, n, w, f_min, mu=MU, n_edges=4):
    """Independent QP data: equality (6, 3k) in N and N m, inequalities D f >= d (facets, normal)."""
    k = len(p)
    nu = n / np.linalg.norm(n, axis=1, keepdims=True)
    Aeq = np.zeros((6, 3 * k))
    for i in range(k):
        Aeq[:3, 3 * i : 3 * i + 3] = np.eye(3)
        Aeq[3:, 3 * i : 3 * i + 3] = np.cross(p[i], np.eye(3)).T  # column c: p_i x e_c
    V = facet_rows(nu, mu, n_edges)
    D = np.zeros((k * (n_edges + 1), 3 * k))
    d = np.zeros(k * (n_edges + 1))
    for i in range(k):
        r = i * (n_edges + 1)
        D[r : r + n_edges, 3 * i : 3 * i + 3] = V[i]
        D[r + n_edges, 3 * i : 3 * i + 3] = nu[i]
        d[r + n_edges] = f_min
    return Aeq, w, D, d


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
        lp = linprog(-np.ones(len(d)) @ D, A_ub=-D, b_ub=-d, A_eq=Aeq, b_eq=beq, bounds=[(-100, 100)] * 9, method="highs")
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


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------


def good_grasp():
    a = A_CUBE
    return np.array([[a, 0.0, 0.0], [-a, 0.0, 0.0], [0.0, a, 0.0]]), np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0]])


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


def test_other_bad_input():
    p, n = good_grasp()
    with pytest.raises(InvalidInputError, match="tol"):
        is_force_closure(p, n, MU, tol=-1.0)
    with pytest.raises(InvalidInputError, match="scale"):
        force_closure_margin(p, n, MU, scale=0.0)
    with pytest.raises(InvalidInputError, match="scale"):
        grasp_matrix(p, -1.0)
    with pytest.raises(InvalidInputError, match=r"normals\[1\]"):
        friction_cone_edges([[0, 0, 1.0], [0, 0, 0]], MU)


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
