"""Independent re-verification of grasps and paths, shared by the tests.

Deliberately written without the library's checking code: FK through Pinocchio
frames (looked up by name), the object as a box signed-distance function, force
closure as a SciPy linear programme with its own friction-cone edges, collisions
through Coal's distance and collision queries called here, pair by pair, on the
collision model's geometries placed by Pinocchio's joint placements, against the
arena wall's own mesh (not the library's wall profile).
"""

from __future__ import annotations

import math

import coal
import numpy as np
import pinocchio as pin
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from rrc_opt.model.trifinger import package_dir

FINGERS = ("0", "120", "240")
NEAR = 0.01
"""Pairs whose bounding spheres are farther apart than this [m] report that gap (a lower bound on their
distance) instead of Coal's exact distance."""


def tips_pinocchio(robot, q):
    """(3, 3) fingertip positions [m] at ``q`` (9,): the frames ``finger_tip_link_<n>`` of the URDF model."""
    m = robot.model
    d = m.createData()
    pin.framesForwardKinematics(m, d, np.asarray(q))
    return np.array([d.oMf[m.getFrameId(f"finger_tip_link_{n}")].translation for n in FINGERS])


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


# ---------------------------------------------------------------- collisions
_WALL = {}
_GEOMETRY = {}


def wall_mesh():
    """The arena wall mesh of the robot package (Coal BVH), its top [m] and the smallest distance [m] of its
    surface from the z axis (Coal's distance to a long segment on the axis)."""
    if not _WALL:
        mesh = coal.MeshLoader().load(str(package_dir() / "meshes" / "high_table_boundary.stl"))
        axis = coal.Capsule(0.0, 10.0)  # the z axis from -5 m to 5 m
        origin = coal.Transform3s()
        r = coal.distance(mesh, origin, axis, origin, coal.DistanceRequest(), coal.DistanceResult())
        _WALL.update(mesh=mesh, top=float(np.asarray(mesh.vertices())[:, 2].max()), r=float(r))
    return _WALL["mesh"], _WALL["top"], _WALL["r"]


def _geometries(cm):
    """The collision model's geometries (name, shape, parent joint, placement, bounding radius), every pair of
    them on different bodies (the fingers, the object, the floor; the object and the floor excepted) and
    the pairs' indices by name."""
    gm = cm.geom_model
    entry = _GEOMETRY.get(id(gm))
    if entry is None or entry[0] is not gm:
        geoms = []
        for go in gm.geometryObjects:
            g = go.geometry
            if isinstance(g, coal.Capsule):
                bound = g.halfLength + g.radius
            elif go.name == "object":
                bound = float(np.linalg.norm(g.halfSide))
            else:
                bound = math.inf
            geoms.append((go.name, g, go.parentJoint, pin.SE3(go.placement), bound))
        body = [name.rsplit("_", 1)[-1] for name, *_ in geoms]
        pairs = [(i, j) for i in range(len(geoms)) for j in range(i + 1, len(geoms))
                 if body[i] != body[j] and {geoms[i][0], geoms[j][0]} != {"object", "floor"}]
        index = {frozenset((geoms[i][0], geoms[j][0])): k for k, (i, j) in enumerate(pairs)}
        entry = (gm, geoms, pairs, index, cm.robot.model.createData())
        _GEOMETRY[id(gm)] = entry
    return entry[1:]


def collision_free(cm, q, pose, allowed):
    """Whether no geometry of the collision model ``cm`` touches another body at ``q`` (9,) with the object at
    ``pose`` (None: no object), except the ``allowed`` name pairs, and no finger link touches the wall mesh.

    Checked: every finger link against the links of the other fingers, the object and the floor (also the
    pairs the model itself skips), with Coal's distance query; every link against the wall mesh with Coal's
    collision query. Returns (ok, distances [m] keyed by name pair, ``("<link>", "wall")`` for the wall):
    Coal's distance where the pair is near, a lower bound where its bounding spheres are more than
    :data:`NEAR` apart (the floor: the lowest point of the other body, the floor lying below z = 0), and for
    the wall the collision query's lower bound (or the signed distance in contact).
    """
    geoms, pairs, index, d = _geometries(cm)
    m = cm.robot.model
    pin.forwardKinematics(m, d, np.asarray(q, dtype=float))
    skip = {index[frozenset(p)] for p in allowed if frozenset(p) in index}
    placed = []  # world placement and centre of each geometry (None: the object, absent)
    for name, _, joint, placement, _ in geoms:
        if name == "object":
            if pose is None:
                placed.append(None)
                continue
            x, y, z, w = (float(v) for v in pose.orientation)
            M = pin.SE3(pin.Quaternion(w, x, y, z).normalized().toRotationMatrix(), np.array(pose.position, float))
        else:
            M = d.oMi[joint] * placement
        placed.append((M, M.translation.tolist()))
    transforms = {}

    def transform(i):
        if i not in transforms:
            M = placed[i][0]
            transforms[i] = coal.Transform3s(M.rotation, M.translation)
        return transforms[i]

    req = coal.DistanceRequest()
    out = {}
    for k, (i, j) in enumerate(pairs):
        if k in skip or placed[i] is None or placed[j] is None:
            continue
        (a, ga, _, _, ra), (b, gb, _, _, rb) = geoms[i], geoms[j]
        if b == "floor":
            gap = placed[i][1][2] - ra
        else:
            gap = math.dist(placed[i][1], placed[j][1]) - ra - rb
        if gap > NEAR:
            out[(a, b)] = gap
        else:
            out[(a, b)] = coal.distance(ga, transform(i), gb, transform(j), req, coal.DistanceResult())
    mesh, top, r_wall = wall_mesh()
    for i, ((name, g, _, _, _), p) in enumerate(zip(geoms, placed)):
        if not isinstance(g, coal.Capsule):
            continue
        (cx, cy, cz), axis = p[1], p[0].rotation[:, 2].tolist()
        hx, hy, hz = (g.halfLength * v for v in axis)
        # The capsule lies within this radius of the z axis, and above this height.
        reach = max(math.hypot(cx + hx, cy + hy), math.hypot(cx - hx, cy - hy)) + g.radius
        low = cz - abs(hz) - g.radius
        if reach < r_wall or low > top:
            out[(name, "wall")] = max(r_wall - reach, low - top)
            continue
        res = coal.CollisionResult()
        if coal.collide(g, transform(i), mesh, coal.Transform3s(), coal.CollisionRequest(), res):
            dist = coal.distance(g, transform(i), mesh, coal.Transform3s(), req, coal.DistanceResult())
            out[(name, "wall")] = min(dist, 0.0)
        else:
            out[(name, "wall")] = float(res.distance_lower_bound)
    return all(v >= -1e-9 for v in out.values()), out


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
    allowed = [(f"tip_{n}", other) for k, n in enumerate(FINGERS) if grasp.active[k] for other in ("object", "floor")]
    ok, d = collision_free(cm, q, pose, allowed)
    assert ok, ("collision", {p: v for p, v in d.items() if v < 0})
