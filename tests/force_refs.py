"""Independent references and random contacts shared by the tests of rrc_opt.grasp's cones, closure
and distribution modules (and the grasp sampler's tests).

The references are written here with np.cross, SciPy's HiGHS LP and qhull, not
with the library's kernels; only the pyramid edges come from
``friction_cone_edges``, whose own test checks them against their definition.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull
from verify import lambda_min_lp

from rrc_opt.grasp import friction_cone_edges, is_force_closure
from rrc_opt.model.objects import CUBE, CUBOID

MU = 0.5
G_ACC = 9.81
OBJECTS = {"cube": CUBE, "cuboid": CUBOID}
A_CUBE = float(CUBE.half_size[0])

ref_lambda_min = lambda_min_lp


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


_SEPARATING = np.vstack([np.eye(6), -np.eye(6)])


def separating_direction(W, normals=None, points=None):
    """A wrench direction u != 0 with ``u . w >= 0`` for every column w of W, among simple candidates
    (the force and torque axes, the contact normals, the torque axes along the lines joining two
    contacts), or None. Such a u proves that the origin is not inside conv(W): any ``lambda >= t 1``
    with ``W lambda = 0`` then has ``t <= 0`` unless every ``u . w`` is 0 (then rank W < 6)."""
    cands = [_SEPARATING]
    if normals is not None:
        n = np.asarray(normals, float)
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        forces = np.vstack([n, -n, n.sum(axis=0, keepdims=True)])
        cands.append(np.hstack([forces, np.zeros_like(forces)]))
    if points is not None:
        p = np.asarray(points, float)
        lines = [p[j] - p[i] for i in range(len(p)) for j in range(i + 1, len(p))]
        if lines:
            d = np.array(lines)
            d = d / np.linalg.norm(d, axis=1, keepdims=True)
            cands.append(np.hstack([np.zeros((2 * len(d), 3)), np.vstack([d, -d])]))
    U = np.vstack(cands)
    U = U[np.linalg.norm(U, axis=1) > 1e-6]  # the sum of the normals may vanish
    hit = np.all(U @ W >= 0.0, axis=1)
    return U[np.argmax(hit)] if hit.any() else None


def ref_closure(W, band=1e-7, normals=None, points=None):
    """(closure, ambiguous): full rank and origin strictly inside conv(W), by SVD + HiGHS.

    t* = 0 exactly is common and not ambiguous: e.g. two contacts squeezing along
    their joining line inside both pyramids balance each other while the third
    contact cannot join in; the origin is then on the boundary of conv(W).
    ``ambiguous`` flags the rank ratio or 0 < t* <= ``band``. With ``normals`` and
    ``points``, a :func:`separating_direction` (t* <= 0 at full rank) saves the LP.
    """
    s = np.linalg.svd(W, compute_uv=False)
    ratio = s[-1] / s[0] if W.shape[1] >= 6 else 0.0
    full = ratio > 1e-9
    ratio_ambiguous = 1e-11 < ratio < 1e-7
    if normals is not None and separating_direction(W, normals, points) is not None:
        return False, bool(ratio_ambiguous)
    t = ref_lambda_min(W)
    closed = bool(full and t is not None and t > band)
    ambiguous = ratio_ambiguous or (full and t is not None and 1e-12 <= t <= band)
    return closed, ambiguous


def hull_epsilon(W):
    """Ferrari-Canny epsilon from qhull: min distance from the origin to a facet (<= 0 outside)."""
    h = ConvexHull(W.T)
    # equations: normal . x + offset <= 0 inside, unit normals.
    return float(-np.max(h.equations[:, -1]))


def sample_contacts(obj, k, rng, margin=0.002):
    """k random surface points of ``obj`` at least ``margin`` [m] from the edges, inward normals."""
    p, outward, _ = obj.sample_surface(k, rng, margin)
    return p, -outward


def sample_closure_grasp(obj, k, rng, margin=0.002):
    while True:
        p, n = sample_contacts(obj, k, rng, margin)
        if is_force_closure(p, n, MU):
            return p, n


def good_grasp():
    """Two opposite faces and a third of the cube, at the face centres: in force closure."""
    a = A_CUBE
    return np.array([[a, 0.0, 0.0], [-a, 0.0, 0.0], [0.0, a, 0.0]]), np.array([[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0]])


def facet_rows(normals, mu=MU, n_edges=4):
    """(k, m, 3) inward facet normals v of the pyramids, from consecutive edges: v . f >= 0 inside."""
    n = np.asarray(normals, float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    E = friction_cone_edges(n, mu, n_edges)
    V = np.cross(E, np.roll(E, -1, axis=1))
    V *= np.sign(np.einsum("kmi,ki->km", V, n))[..., None]
    return V / np.linalg.norm(V, axis=2, keepdims=True)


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
