"""Collision model of the TriFinger, the object, the floor and the arena wall (Coal).

The fingers are represented by one capsule per link (upper, middle, lower, tip),
fitted at load time to the URDF's collision meshes so that each capsule contains
every vertex of its mesh, then inflated by ``margin``. Capsule pairs and
capsule-box pairs cost well under a microsecond in Coal, where the meshes cost
hundreds. The queries run in C++ through Pinocchio's ``computeCollisions`` /
``computeDistances`` (one call for all pairs).

The floor is a box whose top face is the plane z = 0. The arena wall (the
package's ``high_table_boundary.stl``: inner radius 0.195 m at the floor,
widening in steps up to its top at 0.175 m) bounds the free space from outside,
which no convex shape expresses; it is read as a profile "inner radius versus
height" (:class:`WallProfile`, from the mesh) and checked on the capsules'
segments in closed form.

Geometry names: ``"<link>_<finger>"`` with link in ``upper, middle, lower, tip``
and finger in ``0, 120, 240``, plus ``"object"`` and ``"floor"``.
"""

from __future__ import annotations

import bisect
import logging
import math
import warnings
from collections.abc import Iterable
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from .._checks import as_array
from ..errors import InvalidInputError, ModelError
from .objects import ObjectSpec, get_object
from .trifinger import FINGER_NAMES, TriFinger, package_dir, urdf_path, wall_mesh_path

__all__ = ["CollisionModel", "Capsule", "WallProfile", "LINKS", "fit_capsule", "link_meshes"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

LINKS = ("upper", "middle", "lower", "tip")
"""Finger links, base to tip."""
WALL_LINKS = ("lower", "tip")
"""Links checked against the arena wall. The upper and middle links hang from
z = 0.29 m and, within the joint limits, stay inside the wall's widening profile
(a property of the mechanism, checked by the tests on random configurations)."""
_FLOOR_HALF = np.array([0.5, 0.5, 0.05])


@dataclass(frozen=True)
class Capsule:
    """A capsule in a link frame: the segment ``a``-``b`` (3,) [m] swept by a ball of ``radius`` [m]."""

    a: np.ndarray
    b: np.ndarray
    radius: float

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance (n,) [m] of (n, 3) points to the capsule surface (negative inside)."""
        ab = self.b - self.a
        L2 = float(ab @ ab)
        t = np.zeros(len(points)) if L2 == 0 else np.clip((points - self.a) @ ab / L2, 0.0, 1.0)
        return np.linalg.norm(points - (self.a + t[:, None] * ab), axis=1) - self.radius


def fit_capsule(vertices: np.ndarray) -> Capsule:
    """Smallest-radius capsule along the principal axis of (n, 3) ``vertices`` that contains them all.

    The axis is the direction of largest variance, through the centre of the
    vertices' bounding rectangle across it; the radius is the largest distance of
    a vertex from that axis, and the segment is the shortest one whose capsule
    still covers every vertex.
    """
    V = np.asarray(vertices, dtype=float)
    c = V.mean(axis=0)
    _, _, Wt = np.linalg.svd(V - c, full_matrices=False)
    u, e1, e2 = Wt[0], Wt[1], Wt[2]
    P = (V - c) @ np.stack([e1, e2], axis=1)
    mid = (P.min(axis=0) + P.max(axis=0)) / 2.0
    centre = c + mid[0] * e1 + mid[1] * e2
    t = (V - centre) @ u
    d = np.linalg.norm((V - centre) - np.outer(t, u), axis=1)
    r = float(d.max())
    reach = np.sqrt(np.maximum(r * r - d * d, 0.0))
    lo, hi = float(np.max(t - reach)), float(np.min(t + reach))
    # The segment [ta, tb] must satisfy ta <= t + reach and tb >= t - reach for every vertex.
    ta, tb = hi, lo
    if ta > tb:
        ta = tb = (ta + tb) / 2.0
        r = float(np.max(np.linalg.norm(V - (centre + ta * u), axis=1)))
    return Capsule(centre + ta * u, centre + tb * u, r)


def link_meshes(robot: TriFinger) -> dict[str, np.ndarray]:
    """Vertices (n, 3) of the URDF collision mesh of each link of finger 0, in the link's joint frame.

    Keys are :data:`LINKS`. The three fingers share their meshes.
    """
    return {k: v.copy() for k, v in _link_meshes(robot).items()}


_MESH_CACHE: dict = {}


def _link_meshes(robot: TriFinger) -> dict[str, np.ndarray]:
    # The meshes come from the one URDF: load them once per process.
    if "v" in _MESH_CACHE:
        return _MESH_CACHE["v"]
    gm = pin.buildGeomFromUrdf(
        robot.model, str(urdf_path()), pin.GeometryType.COLLISION, package_dirs=[str(package_dir().parent)]
    )
    out = {}
    for go in gm.geometryObjects:
        for link in LINKS:
            if go.name.startswith(f"finger_{link}_link_0"):
                V = np.asarray(go.geometry.vertices(), dtype=float)
                M = go.placement  # mesh frame in the parent joint frame
                out[link] = V @ M.rotation.T + M.translation
    if set(out) != set(LINKS):
        raise ModelError(f"collision meshes missing for links {sorted(set(LINKS) - set(out))}")
    _MESH_CACHE["v"] = out
    return out


class WallProfile:
    """The arena wall as a lower bound on its inner radius at each height.

    ``heights`` (m,) ascending and ``radii`` (m,): for ``heights[i] <= z <
    heights[i+1]`` (or up to ``top`` for the last tier) no wall material lies
    at a radius below ``radii[i]``. Built from the mesh's triangles, sampled on
    a grid no coarser than ``spacing`` [m]: each height bin takes the smallest
    radius of the samples in it and in its neighbours, less ``spacing``. Tiers
    whose radius exceeds the tier below by less than ``merge`` [m] are merged
    into it, keeping the smaller radius.
    """

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray, spacing: float = 0.002, merge: float = 0.005):
        P = _sample_triangles(np.asarray(vertices, dtype=float), np.asarray(triangles, dtype=int), spacing)
        r = np.hypot(P[:, 0], P[:, 1])
        self.top = float(P[:, 2].max())
        edges = np.arange(0.0, self.top + spacing, spacing)
        idx = np.clip(np.searchsorted(edges, P[:, 2], side="right") - 1, 0, len(edges) - 1)
        rmin = np.full(len(edges), np.inf)
        np.minimum.at(rmin, idx, r)
        padded = np.concatenate([[np.inf], rmin, [np.inf]])
        rmin = np.minimum(rmin, np.minimum(padded[:-2], padded[2:])) - spacing
        heights, radii = [float(edges[0])], [float(rmin[0])]
        for h, rad in zip(edges[1:], rmin[1:]):
            if rad < radii[-1] or rad - radii[-1] >= merge:
                heights.append(float(h))
                radii.append(float(rad))
        self.heights: list[float] = heights
        self.radii: list[float] = radii
        self.r_min = min(radii)
        # A line r = cone_offset + cone_slope z that lies below every tier (over its whole height).
        z = np.array(heights)
        r = np.array(radii)
        upper = np.append(z[1:], self.top)
        k = max(float(np.polyfit(z, r, 1)[0]), 0.0) if len(z) > 1 else 0.0
        self.cone_slope = k
        self.cone_offset = float(np.min(r - k * upper))
        self.cone_gain = math.sqrt(1.0 + k * k)  # perpendicular offset of a radius in the (r, z) plane

    @classmethod
    def load(cls) -> WallProfile:
        return _wall_profile()

    def radius_at(self, z: float) -> float:
        """Inner radius [m] at height ``z`` [m] (``inf`` above the top, the bottom radius below the floor)."""
        if z > self.top:
            return math.inf
        return self.radii[max(bisect.bisect_right(self.heights, z) - 1, 0)]

    def penetration(self, p0, p1, radius: float) -> float:
        """A bound [m] on how far a capsule (segment ``p0``-``p1`` (3,), ``radius``) reaches into the wall;
        <= 0 means clear (never clear when the capsule touches the wall).

        The wall is bounded from inside by ``max(r_min, cone(z))``: ``r_min`` the
        narrowest tier, ``cone`` a line ``r = r_c + k z`` below every tier (the
        wall widens upwards). In a meridian half-plane (radius, height) both are
        half-planes, and the radius along a segment is convex, so the largest
        reach past each lies at an end of the segment (clipped to the wall's
        height); the smaller of the two reaches bounds the reach past their
        maximum. Two closed-form evaluations, no loop.
        """
        x0, y0, z0 = p0
        x1, y1, z1 = p1
        top = self.top + radius
        if min(z0, z1) > top:
            return -math.inf
        if max(z0, z1) > top:  # clip the segment to the wall's height
            t = (top - z0) / (z1 - z0)
            xc, yc, zc = x0 + t * (x1 - x0), y0 + t * (y1 - y0), top
            if z0 > top:
                x0, y0, z0 = xc, yc, zc
            else:
                x1, y1, z1 = xc, yc, zc
        r0, r1 = math.hypot(x0, y0), math.hypot(x1, y1)
        cyl = max(r0, r1) + radius - self.r_min
        if cyl <= 0.0:
            return cyl
        k, rc, g = self.cone_slope, self.cone_offset, self.cone_gain
        cone = max(r0 - rc - k * z0, r1 - rc - k * z1) + radius * g
        return min(cyl, cone)


_WALL_CACHE: dict = {}


def _sample_triangles(V: np.ndarray, T: np.ndarray, spacing: float) -> np.ndarray:
    """Points on every triangle on a barycentric grid whose steps are at most ``spacing`` [m]."""
    A, B, C = V[T[:, 0]], V[T[:, 1]], V[T[:, 2]]
    longest = np.max(np.stack([np.linalg.norm(B - A, axis=1), np.linalg.norm(C - B, axis=1), np.linalg.norm(A - C, axis=1)]), axis=0)
    n = np.maximum(1, np.ceil(longest / spacing).astype(int))
    out = [V]
    for k in np.unique(n):
        sel = n == k
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = i + j <= k
        u, v = i[keep] / k, j[keep] / k
        a, b, c = A[sel], B[sel], C[sel]
        pts = a[:, None] + u[None, :, None] * (b - a)[:, None] + v[None, :, None] * (c - a)[:, None]
        out.append(pts.reshape(-1, 3))
    return np.concatenate(out)


def _wall_profile() -> WallProfile:
    if "w" not in _WALL_CACHE:
        mesh = coal.MeshLoader().load(str(wall_mesh_path()))
        tris = np.array([[mesh.tri_indices(i)[j] for j in range(3)] for i in range(mesh.num_tris)])
        _WALL_CACHE["w"] = WallProfile(np.asarray(mesh.vertices()), tris)
    return _WALL_CACHE["w"]


class CollisionModel:
    """Capsule model of the fingers with the object, floor and wall, and its queries.

    Args:
        robot: the :class:`TriFinger`.
        obj: the object (``"cube"``, ``"cuboid"`` or an ObjectSpec); its box is
            placed at each query's ``object_pose``.
        margin: inflation of the finger capsules beyond the meshes [m] (>= 0).

    The pairs checked are the middle, lower and tip links against the object, the middle,
    lower and tip links against the floor, the lower and tip links against
    the wall (:data:`WALL_LINKS`), and the links of
    different fingers against each other (except upper-upper, which the
    mechanism keeps apart). Pass ``allowed`` pairs to a query to skip them, e.g.
    :meth:`tip_contacts` for the fingertips that grasp the object.
    """

    def __init__(self, robot: TriFinger, obj="cube", margin: float = 0.001):
        if not np.isfinite(margin) or margin < 0:
            raise InvalidInputError(f"margin must be finite and >= 0 m, got {margin!r}")
        self.robot = robot
        self.obj: ObjectSpec = get_object(obj)
        self.margin = float(margin)
        meshes = _link_meshes(robot)
        base = {link: fit_capsule(V) for link, V in meshes.items()}
        self.capsules = {
            link: Capsule(c.a, c.b, c.radius + self.margin) for link, c in base.items()
        }
        # Radius of the fingertip's spherical end: the mesh below the tip frame's centre.
        centre = robot.model.frames[robot.tip_frame_ids[0]].placement.translation
        tip = meshes["tip"]
        self.tip_radius = float(np.max(np.linalg.norm(tip[tip[:, 2] <= centre[2]] - centre, axis=1)))
        self.wall = _wall_profile()
        self._build()

    # --------------------------------------------------------------- building
    def _build(self):
        model = self.robot.model
        self.model = model
        self.data = model.createData()
        gm = pin.GeometryModel()
        self.names: list[str] = []
        self._wall_geoms: list[int] = []
        for fname in FINGER_NAMES:
            joints = [
                model.getJointId(f"finger_{s}_joint_{fname}")
                for s in ("base_to_upper", "upper_to_middle", "middle_to_lower", "middle_to_lower")
            ]
            for link, jid in zip(LINKS, joints):
                cap = self.capsules[link]
                axis = cap.b - cap.a
                length = float(np.linalg.norm(axis))
                R = _rotation_z_to(axis / length if length > 0 else np.array([0.0, 0.0, 1.0]))
                placement = pin.SE3(R, (cap.a + cap.b) / 2.0)
                name = f"{link}_{fname}"
                geom = coal.Capsule(cap.radius, length)
                gid = gm.addGeometryObject(pin.GeometryObject(name, jid, placement, geom))
                self.names.append(name)
                if link in WALL_LINKS:
                    self._wall_geoms.append(gid)
        self.object_id = gm.addGeometryObject(
            pin.GeometryObject("object", 0, pin.SE3.Identity(), coal.Box(*self.obj.size))
        )
        self.names.append("object")
        self.floor_id = gm.addGeometryObject(
            pin.GeometryObject("floor", 0, pin.SE3(np.eye(3), np.array([0.0, 0.0, -_FLOOR_HALF[2]])), coal.Box(*(2 * _FLOOR_HALF)))
        )
        self.names.append("floor")
        self._index = {n: i for i, n in enumerate(self.names)}
        pairs = []
        for i, fa in enumerate(FINGER_NAMES):
            for link in LINKS:
                # The upper links turn about their own axis at z = 0.29 m and stay above 0.25 m; the object
                # (centre <= 0.1 m) never reaches them.
                if link != "upper":
                    pairs.append((f"{link}_{fa}", "object"))
                if link != "upper":
                    pairs.append((f"{link}_{fa}", "floor"))
            for fb in FINGER_NAMES[i + 1 :]:
                for la in LINKS:
                    for lb in LINKS:
                        if la == lb == "upper":
                            continue
                        pairs.append((f"{la}_{fa}", f"{lb}_{fb}"))
        for a, b in pairs:
            gm.addCollisionPair(pin.CollisionPair(self._index[a], self._index[b]))
        self.geom_model = gm
        self.pairs: list[tuple[str, str]] = [
            (self.names[p.first], self.names[p.second]) for p in gm.collisionPairs
        ]
        self._pair_index = {frozenset(p): k for k, p in enumerate(self.pairs)}
        self._gdata: dict = {}
        # Capsule segment end points in their geometry frame, for the wall test.
        # Wall test: the wall links of each finger hang from one joint; keep their segments in its frame,
        # plus one capsule that bounds them all (tested first: the links are checked only when it touches).
        self._wall_seg = []
        for gid in self._wall_geoms:
            go = gm.geometryObjects[gid]
            link = self.names[gid].split("_")[0]
            cap = self.capsules[link]
            self._wall_seg.append((gid, go.parentJoint, tuple(cap.a.tolist()), tuple(cap.b.tolist()), cap.radius))
        caps = [self.capsules[link] for link in WALL_LINKS]
        a, b = caps[0].a, caps[-1].b
        bound = Capsule(a, b, 0.0)
        radius = max(float(bound.distance(np.stack([c.a, c.b])).max()) + c.radius for c in caps)
        self._wall_bound = (tuple(a.tolist()), tuple(b.tolist()), radius)
        self._wall_bound_np = (a.copy(), b.copy(), radius)
        self._wall_joints = sorted({seg[1] for seg in self._wall_seg})

    def _geometry_data(self, allowed: frozenset, with_object: bool) -> pin.GeometryData:
        """GeometryData with the ``allowed`` pairs (and, without an object, the object's) switched off;
        one per distinct set, cached (keys are the normalised sets, which callers pass again)."""
        key = (allowed, with_object)
        gd = self._gdata.get(key)
        if gd is None:
            gd = pin.GeometryData(self.geom_model)
            # GJK started from the last query's separating direction (on by default) can miss a deep
            # penetration: the lower link of a finger reaching through the cube came out collision-free
            # after other queries, and in collision on fresh data. Start every query afresh.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                for req in gd.collisionRequests:
                    req.enable_cached_gjk_guess = False
            for k, (a, b) in enumerate(self.pairs):
                skip = frozenset((a, b)) in allowed or (not with_object and "object" in (a, b))
                if skip:
                    gd.deactivateCollisionPair(k)
            self._gdata[key] = gd
        return gd

    def _normalise_allowed(self, allowed) -> frozenset:
        if allowed is None:
            return frozenset()
        if isinstance(allowed, frozenset) and all(isinstance(p, frozenset) for p in allowed):
            return allowed
        out = set()
        for pair in allowed:
            p = frozenset(pair)
            if p not in self._pair_index:
                raise InvalidInputError(
                    f"allowed pair {tuple(pair)!r} is not a checked pair; geometry names are {self.names}"
                )
            out.add(p)
        return frozenset(out)

    @staticmethod
    def tip_contacts(fingers: Iterable[int] = (0, 1, 2)) -> frozenset:
        """Allowed pairs that let the tips of ``fingers`` (indices 0-2) touch the object."""
        return frozenset(frozenset((f"tip_{FINGER_NAMES[k]}", "object")) for k in fingers)

    @staticmethod
    def tips_on_floor(fingers: Iterable[int] = (0, 1, 2)) -> frozenset:
        """Allowed pairs that let the tips of ``fingers`` touch the floor (grasping a flat object)."""
        return frozenset(frozenset((f"tip_{FINGER_NAMES[k]}", "floor")) for k in fingers)

    # ---------------------------------------------------------------- queries
    def _update(self, q, object_pose, allowed):
        q = as_array(q, (9,), "q")
        gd = self._gdata.get((allowed, object_pose is not None)) if isinstance(allowed, frozenset) else None
        if gd is None:
            gd = self._geometry_data(self._normalise_allowed(allowed), object_pose is not None)
        self._object_placement = (
            None if object_pose is None else pin.SE3(object_pose.rotation, object_pose.position)
        )
        return q, gd

    def in_collision(self, q, object_pose=None, allowed=None) -> bool:
        """True when any checked pair collides or a link crosses the arena wall.

        Args:
            q: (9,) joint positions [rad].
            object_pose: the object's :class:`~rrc_opt.Pose`, or None for no object.
            allowed: pairs of geometry names to skip (see :meth:`tip_contacts`).
        """
        # The body of _update and _compute, inlined: this is the planners' inner loop.
        q = as_array(q, (9,), "q")
        with_object = object_pose is not None
        gd = self._gdata.get((allowed, with_object)) if allowed.__class__ is frozenset else None
        if gd is None:
            gd = self._geometry_data(self._normalise_allowed(allowed), with_object)
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q)
        pin.updateGeometryPlacements(m, d, self.geom_model, gd)
        if with_object:  # written in place: the element is a reference into the C++ vector
            M = gd.oMg[self.object_id]
            M.rotation = object_pose.rotation
            M.translation = object_pose.position
        if pin.computeCollisions(self.geom_model, gd, True):
            return True
        oMi = d.oMi
        penetration = self.wall.penetration
        ba, bb, br = self._wall_bound_np
        for jid in self._wall_joints:
            M = oMi[jid]
            if penetration(M.act(ba).tolist(), M.act(bb).tolist(), br) <= 0.0:
                continue
            H = M.homogeneous.tolist()
            for _, j, a, b, radius in self._wall_seg:
                if j == jid and penetration(_apply(H, a), _apply(H, b), radius) > 0.0:
                    return True
        return False

    def colliding_pairs(self, q, object_pose=None, allowed=None) -> list[tuple[str, str]]:
        """All colliding pairs of geometry names; ``("<link>", "wall")`` for wall crossings."""
        q, gd = self._update(q, object_pose, allowed)
        self._compute(q, gd, stop_at_first=False)
        out = [
            self.pairs[k]
            for k, res in enumerate(gd.collisionResults)
            if gd.activeCollisionPairs[k] and res.isCollision()
        ]
        for gid, depth in self._wall_depths(gd):
            if depth > 0:
                out.append((self.names[gid], "wall"))
        return out

    def distances(self, q, object_pose=None, allowed=None) -> dict[tuple[str, str], float]:
        """Distance [m] of every active pair (negative: penetration depth), keyed by name pair.

        Entries ``("<link>", "wall")`` hold a lower bound on the link's clearance to the wall
        (exact when the link is near it, conservative when far).
        """
        q, gd = self._update(q, object_pose, allowed)
        self._compute(q, gd, stop_at_first=False)
        pin.computeDistances(self.geom_model, gd)
        out = {
            self.pairs[k]: float(res.min_distance)
            for k, res in enumerate(gd.distanceResults)
            if gd.activeCollisionPairs[k]
        }
        for gid, depth in self._wall_depths(gd):
            out[(self.names[gid], "wall")] = -depth
        return out

    def min_distance(self, q, object_pose=None, allowed=None) -> tuple[float, tuple[str, str]]:
        """The smallest of :meth:`distances` [m] and the pair that has it."""
        d = self.distances(q, object_pose, allowed)
        pair = min(d, key=d.get)
        return d[pair], pair

    def _compute(self, q, gd, stop_at_first: bool) -> bool:
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q)
        pin.updateGeometryPlacements(m, d, self.geom_model, gd)
        if self._object_placement is not None:
            gd.oMg[self.object_id] = self._object_placement
        return pin.computeCollisions(self.geom_model, gd, stop_at_first)

    def _wall_depths(self, gd):
        for gid, jid, a, b, radius in self._wall_seg:
            H = self.data.oMi[jid].homogeneous.tolist()
            yield gid, self.wall.penetration(_apply(H, a), _apply(H, b), radius)


def _apply(H: list, p: tuple) -> tuple:
    """Apply a homogeneous transform given as nested lists to a point (plain floats, no numpy overhead)."""
    x, y, z = p
    return (
        H[0][0] * x + H[0][1] * y + H[0][2] * z + H[0][3],
        H[1][0] * x + H[1][1] * y + H[1][2] * z + H[1][3],
        H[2][0] * x + H[2][1] * y + H[2][2] * z + H[2][3],
    )


def _rotation_z_to(u: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is the unit vector ``u``."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, u)
    s, c = np.linalg.norm(v), float(z @ u)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K * ((1 - c) / s**2)
