"""Independent re-verification of grasps and paths, shared by the tests.

Deliberately written without the library's checking code: FK through Pinocchio
frames, the object as a box signed-distance function, force closure as a SciPy
linear programme, collisions through Coal's distance query on the geometry model.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation


def tips_pinocchio(robot, q):
    m = robot.model
    d = m.createData()
    pin.framesForwardKinematics(m, d, np.asarray(q))
    return np.array([d.oMf[f].translation for f in robot.tip_frame_ids])


def box_distance(points, position, quat, half):
    """Signed distance of world points (n, 3) to a box (negative inside)."""
    R = Rotation.from_quat(quat).as_matrix()
    local = (np.atleast_2d(points) - position) @ R
    q = np.abs(local) - half
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return outside + inside


def force_closure_lp(points, inward, mu, n_edges=4):
    """Origin strictly inside the convex hull of the primitive wrenches (SciPy LP: max t, W l = 0, sum l = 1, l >= t),
    with cone edges built here, not by the library."""
    cols = []
    scale = np.max(np.linalg.norm(points, axis=1))
    for p, n in zip(points, inward):
        n = n / np.linalg.norm(n)
        a = np.cross(n, [1.0, 0, 0]) if abs(n[0]) < 0.9 else np.cross(n, [0, 1.0, 0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        for k in range(n_edges):
            th = 2 * np.pi * k / n_edges
            f = n + mu * (np.cos(th) * a + np.sin(th) * b)
            cols.append(np.concatenate([f, np.cross(p, f) / scale]))
    W = np.array(cols).T
    t = lambda_min_lp(W)
    return t is not None and t > 1e-9


def squeeze_lp(points, inward, mu, n_edges=64, circumscribed=True):
    """Whether two contacts can squeeze the object in equilibrium: forces in their friction pyramids
    (``n_edges`` edges, circumscribing the cone or inscribed in it), summing to zero force and torque,
    with unit normal force at the first contact (SciPy LP)."""
    mu_edge = mu / np.cos(np.pi / n_edges) if circumscribed else mu
    E = []
    for n in inward:
        n = n / np.linalg.norm(n)
        a = np.cross(n, [1.0, 0, 0]) if abs(n[0]) < 0.9 else np.cross(n, [0, 1.0, 0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        th = 2 * np.pi * np.arange(n_edges) / n_edges
        E.append(n[None] + mu_edge * (np.cos(th)[:, None] * a + np.sin(th)[:, None] * b))
    cols = [np.concatenate([e, np.cross(p, e)], axis=1) for p, e in zip(points, E)]
    A = np.concatenate(cols).T  # (6, 2 n_edges)
    normal = np.concatenate([E[0] @ (inward[0] / np.linalg.norm(inward[0])), np.zeros(n_edges)])
    A_eq = np.vstack([A, normal])
    b_eq = np.r_[np.zeros(6), 1.0]
    r = linprog(np.zeros(A.shape[1]), A_eq=A_eq, b_eq=b_eq, bounds=[(0, None)] * A.shape[1], method="highs")
    return r.status == 0


def lambda_min_lp(W):
    """max t s.t. W lam = 0, sum lam = 1, lam >= t (lam free), by SciPy's HiGHS; None if infeasible."""
    N = W.shape[1]
    c = np.zeros(N + 1)
    c[-1] = -1.0
    A_eq = np.zeros((7, N + 1))
    A_eq[:6, :N] = W
    A_eq[6, :N] = 1.0
    b_eq = np.r_[np.zeros(6), 1.0]
    A_ub = np.hstack([-np.eye(N), np.ones((N, 1))])
    r = linprog(c, A_ub=A_ub, b_ub=np.zeros(N), A_eq=A_eq, b_eq=b_eq, bounds=[(None, None)] * (N + 1), method="highs")
    return float(r.x[-1]) if r.status == 0 else None


def collision_free(cm, q, pose, allowed):
    """All non-allowed pairs at a non-negative distance (Coal distance query) and no wall contact."""
    d = cm.distances(q, pose, allowed=allowed)
    return all(v >= -1e-9 for v in d.values()), d


def verify_grasp_at(robot, cm, grasp, q, pose, tol=1e-6, floor_tol=0.002):
    """Raise AssertionError unless ``q`` holds ``grasp`` at ``pose`` by the independent checks."""
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9), "joint limits"
    tips = tips_pinocchio(robot, q)
    R = Rotation.from_quat(pose.orientation).as_matrix()
    for k in np.flatnonzero(grasp.active):
        contact = R @ grasp.points[k] + pose.position
        outward = -(R @ grasp.normals[k])
        target = contact + outward * grasp.tip_radius
        assert np.linalg.norm(tips[k] - target) < tol, ("IK residual", k, np.linalg.norm(tips[k] - target))
        # The tip sphere touches the object's surface: its centre is one radius away from the box.
        dist = box_distance(tips[k], pose.position, pose.orientation, grasp.obj.half_size)[0]
        assert abs(dist - grasp.tip_radius) < 1e-6, ("tip not on the surface", k, dist)
        assert tips[k][2] >= grasp.tip_radius - floor_tol - 1e-9, ("tip below floor", k)
    allowed = [(f"tip_{n}", other) for k, n in enumerate(("0", "120", "240")) if grasp.active[k] for other in ("object", "floor")]
    ok, d = collision_free(cm, q, pose, allowed)
    assert ok, ("collision", {p: v for p, v in d.items() if v < 0})
