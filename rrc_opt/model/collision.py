"""Collision model of the TriFinger, the object, the floor and the arena wall (Coal).

The fingers are represented by one capsule per link (upper, middle, lower, tip),
fitted at load time to the URDF's collision meshes so that each capsule contains
every vertex of its mesh, then inflated by ``margin`` (:mod:`rrc_opt.model.capsules`).
Capsule pairs and capsule-box pairs cost well under a microsecond in Coal, where
the meshes cost hundreds. The queries run in C++ through Pinocchio's
``computeCollisions`` / ``computeDistances`` (one call for all pairs).

The floor is a box whose top face is the plane z = 0. The arena wall (the
package's ``high_table_boundary.stl``: inner radius 0.195 m at the floor,
widening in steps up to its top at 0.175 m) bounds the free space from outside,
which no convex shape expresses; it is read as a profile "inner radius versus
height" (:class:`~rrc_opt.model.wall.WallProfile`, from the mesh) and checked on
the capsules' segments in closed form.

Geometry names: ``"<link>_<finger>"`` with link in ``upper, middle, lower, tip``
and finger in ``0, 120, 240``, plus ``"object"`` and ``"floor"``.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Iterable, Iterator

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, instance, number
from ..errors import InvalidInputError
from ..geometry import Pose
from .capsules import LINKS, Capsule, _link_meshes, fit_capsule, link_meshes
from .objects import ObjectSpec, get_object
from .trifinger import FINGER_NAMES, TriFinger
from .wall import WallProfile, _wall_profile

__all__ = ["CollisionModel", "AllowedPairs", "Capsule", "WallProfile", "LINKS", "WALL_LINKS", "fit_capsule",
           "link_meshes"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]
Point = tuple[float, float, float]
AllowedPairs = frozenset[frozenset[str]]
"""Pairs of geometry names a query skips, in the normalised form the queries cache on."""

WALL_LINKS = ("lower", "tip")
"""Links checked against the arena wall. The upper and middle links hang from
z = 0.29 m and, within the joint limits, stay inside the wall's widening profile
(a property of the mechanism, checked by the tests on random configurations)."""
_FLOOR_HALF = np.array([0.5, 0.5, 0.05])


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

    def __init__(self, robot: TriFinger, obj: ObjectSpec | str = "cube", margin: float = 0.001) -> None:
        self.margin = number(margin, "margin [m]")
        self.robot = instance(robot, "robot", TriFinger)
        self.obj: ObjectSpec = get_object(obj)
        meshes = _link_meshes(robot)
        base = {link: fit_capsule(V) for link, V in meshes.items()}
        self.capsules = {
            link: Capsule(c.a, c.b, c.radius + self.margin) for link, c in base.items()
        }
        # Radius of the fingertip's spherical end: the mesh below the tip frame's centre.
        centre = robot.model.frames[robot.tip_frame_ids[0]].placement.translation
        tip = meshes["tip"]
        self.tip_radius = float(np.max(np.linalg.norm(tip[tip[:, 2] <= centre[2]] - centre, axis=1)))
        self.wall: WallProfile = _wall_profile()
        self._object_placement: pin.SE3 | None = None
        self._build()

    # --------------------------------------------------------------- building
    def _build(self) -> None:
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
        floor_placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, -_FLOOR_HALF[2]]))
        self.floor_id = gm.addGeometryObject(
            pin.GeometryObject("floor", 0, floor_placement, coal.Box(*(2 * _FLOOR_HALF)))
        )
        self.names.append("floor")
        self._index = {n: i for i, n in enumerate(self.names)}
        pairs: list[tuple[str, str]] = []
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
        # Keyed by (allowed pairs as the caller passed them, with an object): see _geometry_data.
        self._gdata: dict[tuple[object, bool], pin.GeometryData] = {}
        # Wall test: the wall links of each finger hang from one joint; keep their segments in its frame,
        # plus one capsule that bounds them all (tested first: the links are checked only when it touches).
        self._wall_seg: list[tuple[int, int, Point, Point, float]] = []
        for gid in self._wall_geoms:
            go = gm.geometryObjects[gid]
            link = self.names[gid].split("_")[0]
            cap = self.capsules[link]
            self._wall_seg.append((gid, go.parentJoint, _point(cap.a), _point(cap.b), cap.radius))
        caps = [self.capsules[link] for link in WALL_LINKS]
        ea, eb = caps[0].a, caps[-1].b
        bound = Capsule(ea, eb, 0.0)
        radius = max(float(bound.distance(np.stack([c.a, c.b])).max()) + c.radius for c in caps)
        self._wall_bound_np = (ea.copy(), eb.copy(), radius)
        self._wall_joints = sorted({seg[1] for seg in self._wall_seg})

    def _geometry_data(self, allowed: AllowedPairs, with_object: bool) -> pin.GeometryData:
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

    def _normalise_allowed(self, allowed: Iterable[Iterable[str]] | None) -> AllowedPairs:
        if allowed is None:
            return frozenset()
        if isinstance(allowed, frozenset) and all(p.__class__ is frozenset and p in self._pair_index for p in allowed):
            return allowed
        if isinstance(allowed, (str, bytes)) or not isinstance(allowed, Iterable):
            raise InvalidInputError(f"allowed must be pairs of geometry names, got {allowed!r}")
        out: set[frozenset[str]] = set()
        for pair in allowed:
            p = frozenset(pair) if isinstance(pair, Iterable) and not isinstance(pair, (str, bytes)) else None
            if p is None or p not in self._pair_index:
                raise InvalidInputError(
                    f"allowed pair {pair!r} is not a checked pair; geometry names are {self.names}"
                )
            out.add(p)
        return frozenset(out)

    @staticmethod
    def tip_contacts(fingers: Iterable[int] = (0, 1, 2)) -> AllowedPairs:
        """Allowed pairs that let the tips of ``fingers`` (indices 0-2) touch the object."""
        return frozenset(frozenset((f"tip_{FINGER_NAMES[k]}", "object")) for k in fingers)

    @staticmethod
    def tips_on_floor(fingers: Iterable[int] = (0, 1, 2)) -> AllowedPairs:
        """Allowed pairs that let the tips of ``fingers`` touch the floor (grasping a flat object)."""
        return frozenset(frozenset((f"tip_{FINGER_NAMES[k]}", "floor")) for k in fingers)

    # ---------------------------------------------------------------- queries
    def _update(
        self, q: ArrayLike, object_pose: Pose | None, allowed: Iterable[Iterable[str]] | None
    ) -> tuple[Array, pin.GeometryData]:
        qa = as_array(q, (9,), "q")
        if object_pose is not None:
            instance(object_pose, "object_pose", Pose)
        gd = self._gdata.get((allowed, object_pose is not None)) if isinstance(allowed, frozenset) else None
        if gd is None:
            gd = self._geometry_data(self._normalise_allowed(allowed), object_pose is not None)
        self._object_placement = (
            None if object_pose is None else pin.SE3(object_pose.rotation, object_pose.position)
        )
        return qa, gd

    def in_collision(
        self, q: ArrayLike, object_pose: Pose | None = None, allowed: Iterable[Iterable[str]] | None = None,
        wall: bool = True,
    ) -> bool:
        """True when any checked pair collides or (with ``wall``) a link crosses the arena wall.

        Args:
            q: (9,) joint positions [rad].
            object_pose: the object's :class:`~rrc_opt.Pose`, or None for no object.
            allowed: pairs of geometry names to skip (see :meth:`tip_contacts`).
            wall: check the links against the arena wall too.
        """
        # The body of _update and _compute, inlined: this is the planners' inner loop.
        qa = as_array(q, (9,), "q")
        with_object = object_pose is not None
        if with_object and object_pose.__class__ is not Pose:
            instance(object_pose, "object_pose", Pose)
        gd = self._gdata.get((allowed, with_object)) if allowed.__class__ is frozenset else None
        if gd is None:
            gd = self._geometry_data(self._normalise_allowed(allowed), with_object)
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, qa)
        pin.updateGeometryPlacements(m, d, self.geom_model, gd)
        if object_pose is not None:  # written in place: the element is a reference into the C++ vector
            M = gd.oMg[self.object_id]
            M.rotation = object_pose.rotation
            M.translation = object_pose.position
        if pin.computeCollisions(self.geom_model, gd, True):
            return True
        if not wall:
            return False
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

    def colliding_pairs(
        self, q: ArrayLike, object_pose: Pose | None = None, allowed: Iterable[Iterable[str]] | None = None
    ) -> list[tuple[str, str]]:
        """All colliding pairs of geometry names; ``("<link>", "wall")`` for wall crossings (arguments as in
        :meth:`in_collision`)."""
        qa, gd = self._update(q, object_pose, allowed)
        self._compute(qa, gd, stop_at_first=False)
        out = [
            self.pairs[k]
            for k, res in enumerate(gd.collisionResults)
            if gd.activeCollisionPairs[k] and res.isCollision()
        ]
        for gid, depth in self._wall_depths(gd):
            if depth > 0:
                out.append((self.names[gid], "wall"))
        return out

    def distances(
        self, q: ArrayLike, object_pose: Pose | None = None, allowed: Iterable[Iterable[str]] | None = None
    ) -> dict[tuple[str, str], float]:
        """Distance [m] of every active pair (negative: penetration depth), keyed by name pair (arguments
        as in :meth:`in_collision`).

        Entries ``("<link>", "wall")`` hold a lower bound on the link's clearance to the wall
        (exact when the link is near it, conservative when far).
        """
        qa, gd = self._update(q, object_pose, allowed)
        self._compute(qa, gd, stop_at_first=False)
        pin.computeDistances(self.geom_model, gd)
        out = {
            self.pairs[k]: float(res.min_distance)
            for k, res in enumerate(gd.distanceResults)
            if gd.activeCollisionPairs[k]
        }
        for gid, depth in self._wall_depths(gd):
            out[(self.names[gid], "wall")] = -depth
        return out

    def min_distance(
        self, q: ArrayLike, object_pose: Pose | None = None, allowed: Iterable[Iterable[str]] | None = None
    ) -> tuple[float, tuple[str, str]]:
        """The smallest of :meth:`distances` [m] and the pair that has it."""
        d = self.distances(q, object_pose, allowed)
        pair = min(d, key=d.__getitem__)
        return d[pair], pair

    def _compute(self, q: Array, gd: pin.GeometryData, stop_at_first: bool) -> bool:
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q)
        pin.updateGeometryPlacements(m, d, self.geom_model, gd)
        if self._object_placement is not None:
            gd.oMg[self.object_id] = self._object_placement
        hit: bool = pin.computeCollisions(self.geom_model, gd, stop_at_first)
        return hit

    def _wall_depths(self, gd: pin.GeometryData) -> Iterator[tuple[int, float]]:
        """(geometry id, :meth:`WallProfile.penetration` [m]) of each wall link at the last placement."""
        for gid, jid, a, b, radius in self._wall_seg:
            H = self.data.oMi[jid].homogeneous.tolist()
            yield gid, self.wall.penetration(_apply(H, a), _apply(H, b), radius)


def _point(v: Array) -> Point:
    """A (3,) array as a tuple of floats."""
    x, y, z = (float(c) for c in v)
    return (x, y, z)


def _apply(H: list[list[float]], p: Point) -> Point:
    """Apply a homogeneous transform given as nested lists to a point (plain floats, no numpy overhead)."""
    x, y, z = p
    return (
        H[0][0] * x + H[0][1] * y + H[0][2] * z + H[0][3],
        H[1][0] * x + H[1][1] * y + H[1][2] * z + H[1][3],
        H[2][0] * x + H[2][1] * y + H[2][2] * z + H[2][3],
    )


def _rotation_z_to(u: Array) -> Array:
    """A rotation matrix whose third column is the unit vector ``u``."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, u)
    s, c = np.linalg.norm(v), float(z @ u)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    R: Array = np.eye(3) + K + K @ K * ((1 - c) / s**2)
    return R
