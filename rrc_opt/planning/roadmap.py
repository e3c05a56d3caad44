"""A roadmap over object poses: grasps fixed in the object frame, poses that hold them, and the moves between.

Built once per object offline (:func:`build_roadmap`, ``rrc-opt roadmap build``) and cached on disk
(:func:`roadmap_for`), the roadmap makes a plan a graph search plus a few checked connections. It holds

- a set of **grasps** (contacts in the object frame), the best that the grasp sampler finds with the
  object resting at the centre of the floor in each rest orientation (each resting face down, at each of
  ``rest_yaws`` turns about the vertical);
- for each grasp, **nodes**: object poses with the joints that hold the grasp there, grown outward from
  the pose the grasp was found at (random steps of up to ``step_position`` and ``step_rotation``), and
  the **rest poses** it holds (the object resting on a resting face at one of ``rest_yaws`` turns about the
  vertical, at the centre and on a ring of ``rest_ring`` radius);
- **edges** between each node and its ``neighbours`` nearest nodes of the same grasp (no farther than
  ``max_edge``), checked like an RRT edge (:class:`~rrc_opt.traj.rrt.PoseChecker`) and kept when the
  joints at its end continue into the node's;
- **regrasps**: at a rest pose held by two grasps the object may be set down and taken up with the
  other, at a cost of ``regrasp_cost`` (pose-distance units, :func:`rrc_opt.geometry.distance`).

A query (:meth:`Roadmap.query`) joins the start (held by each grasp that holds it there) and each goal
target to their nearest nodes with edges left unchecked, finds the cheapest path (Dijkstra), and then
walks it forward from the start's joints with the caller's pose checks; an edge that fails is removed and
the search runs again (a lazy roadmap). A path is a list of :class:`Segment`: one grasp each, the object
set down at the end of every segment but the last.

A roadmap file records :data:`ROADMAP_VERSION` and a fingerprint of everything the roadmap was built from
(object, robot model, grasp and pose-check options, build options); :meth:`Roadmap.load` refuses a file
whose version or fingerprint differ, or that cannot be read, with a :class:`~rrc_opt.errors.RoadmapError`,
and :func:`roadmap_for` then builds it again. The planner works without a roadmap.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from .._checks import as_rng, check_fields, integer, number
from ..clock import WorkClock
from ..errors import InvalidInputError, RoadmapError
from ..geometry import Pose, distance, distances_to, quat_exp, quat_multiply, quat_to_matrix, yaw_quat
from ..grasp.grasp import Grasp, pinch_turn_check
from ..grasp.sampler import GraspOptions
from ..model.objects import ObjectSpec
from ..model.trifinger import TriFinger, urdf_path
from ..task import resting_faces
from ..traj.rrt import MAX_SHORTCUTS, PoseChecker, RRTOptions
from ..workspace import in_workspace
from .targets import Target

if TYPE_CHECKING:
    from .loop import Planner

__all__ = ["Roadmap", "RoadmapOptions", "Segment", "build_roadmap", "roadmap_for", "default_roadmap_path",
           "ROADMAP_VERSION", "BUILD_FIELDS", "load_cached"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]

ROADMAP_VERSION = 1
"""Format version of roadmap files; a file of another version is refused."""


@dataclass(frozen=True)
class RoadmapOptions:
    """Options of :func:`build_roadmap` (validated when built).

    Attributes:
        grasps_per_rest: grasps taken (best first, distinct contacts) in each rest orientation.
        nodes: free nodes per grasp (rest poses come on top).
        attempts: pose draws per free node at most (a grasp that holds few poses stops early).
        step_position: largest position step [m] from the node a new node grows from.
        step_rotation: largest rotation step [rad] from that node.
        neighbours: nearest nodes of the same grasp each node is joined to (edges checked at build).
        max_edge: longest edge [pose distance].
        rest_yaws: turns about the vertical of the rest poses (evenly spaced over a full turn).
        rest_ring: radius [m] of the ring of four rest positions around the centre (0: the centre alone).
        regrasp_cost: cost of setting the object down and taking it up with another grasp [pose distance].
            This and the options below are those of the queries (:data:`BUILD_FIELDS` those of the build).
        connect: nearest nodes each query joins the start and each goal target to, per grasp.
        connect_radius: farthest such node [pose distance] (its edge is checked only when a path uses it).
        connect_grasps: grasps each query joins the start and each goal target with at most (those with the
            nearest nodes).
        shortcuts: shortcut attempts per segment of a path found (:func:`~rrc_opt.traj.rrt.shortcut`).
        seed: seed of the build's random draws.
    """

    grasps_per_rest: int = 1
    nodes: int = 150
    attempts: int = 20
    step_position: float = 0.04
    step_rotation: float = 0.6
    neighbours: int = 20
    max_edge: float = 0.3
    rest_yaws: int = 12
    rest_ring: float = 0.04
    regrasp_cost: float = 0.5
    connect: int = 4
    connect_radius: float = 0.5
    connect_grasps: int = 12
    shortcuts: int = 5
    seed: int = 0

    def __post_init__(self) -> None:
        positive = partial(number, strict=True)
        check_fields(self, "RoadmapOptions", grasps_per_rest=partial(integer, low=1, high=50),
                     nodes=partial(integer, low=0, high=100_000), attempts=partial(integer, low=1, high=1000),
                     step_position=partial(number, strict=True, high=0.2),
                     step_rotation=partial(number, strict=True, high=math.pi), neighbours=partial(integer, low=1,
                                                                                                 high=100),
                     max_edge=partial(number, strict=True, high=2.0), rest_yaws=partial(integer, low=1, high=72),
                     rest_ring=partial(number, high=0.15), regrasp_cost=positive,
                     connect=partial(integer, low=1, high=100), connect_radius=partial(number, strict=True, high=4.0),
                     shortcuts=partial(integer, low=0, high=MAX_SHORTCUTS),
                     connect_grasps=partial(integer, low=1, high=1000),
                     seed=integer)


BUILD_FIELDS = ("grasps_per_rest", "nodes", "attempts", "step_position", "step_rotation", "neighbours", "max_edge",
                "rest_yaws", "rest_ring", "seed")
"""The :class:`RoadmapOptions` a roadmap is built with (its fingerprint covers them); the others are options of
its queries."""


@dataclass
class Segment:
    """One grasp's part of a roadmap path: the grasp (its ``q`` the joints at the segment's start), its index
    among the roadmap's grasps, and the checked poses it holds the object along: positions (n, 3) [m],
    quaternions (n, 4), joints (n, 9) [rad]. ``target`` is the goal target's index for the last segment, -1
    for a segment that ends set down."""

    grasp: Grasp
    index: int
    positions: Array
    quaternions: Array
    joints: Array
    target: int


def _rest_poses(obj: ObjectSpec, options: RoadmapOptions) -> tuple[Array, Array]:
    """The rest poses: positions (r, 3) [m], quaternions (r, 4)."""
    faces, low = resting_faces(obj)
    yaws = 2 * math.pi * np.arange(options.rest_yaws) / options.rest_yaws
    ring = [(0.0, 0.0)] + ([] if options.rest_ring <= 0 else
                           [(options.rest_ring * math.cos(a), options.rest_ring * math.sin(a))
                            for a in (0.0, math.pi / 2, math.pi, 1.5 * math.pi)])
    P, Q = [], []
    for face in faces:
        f = face.as_quat()
        for y in yaws:
            q = quat_multiply(yaw_quat(y), f)
            for x, yy in ring:
                P.append([x, yy, low])
                Q.append(q)
    return np.array(P, float), np.array(Q, float)


def fingerprint(robot: TriFinger, obj: ObjectSpec, grasp: GraspOptions, rrt: RRTOptions,
                options: RoadmapOptions) -> str:
    """A digest of everything a roadmap depends on (see the module docstring): the robot's URDF and joint
    limits, the object, the grasp options, the pose checks' step bounds and the build options
    (:data:`BUILD_FIELDS`; the query options may differ). (A roadmap is safe with changed code too: every
    edge of a path is checked again when it is used.)"""
    h = hashlib.sha256(urdf_path().read_bytes())
    for a in (robot.lower, robot.upper, robot.default_q):
        h.update(np.asarray(a, float).tobytes())
    text = json.dumps({"version": ROADMAP_VERSION, "robot": h.hexdigest(), "object": repr(obj),
                       "grasp": repr(grasp), "max_joint_step": rrt.max_joint_step,
                       "edge_resolution": rrt.edge_resolution,
                       "options": {k: v for k, v in asdict(options).items() if k in BUILD_FIELDS}}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


class Roadmap:
    """Grasps, the poses they hold, and the checked moves between (see the module docstring).

    Attributes:
        obj: the object's name. fingerprint: digest of what the roadmap was built from.
        options: the :class:`RoadmapOptions` it was built with.
        points (m, 3, 3), normals (m, 3, 3), active (m, 3): the grasps' contacts (object frame).
        grasp (n,): each node's grasp index; positions (n, 3), quaternions (n, 4), joints (n, 9): its pose
            and joints; rest (n,): its rest pose's index, -1 for a free node.
        edges (e, 2): node pairs joined by a checked edge (both ways); lengths (e,): their pose distances.
    """

    def __init__(self, obj: str, fingerprint: str, options: RoadmapOptions, points: Array, normals: Array,
                 active: NDArray[np.bool_], grasp: NDArray[np.int64], positions: Array, quaternions: Array,
                 joints: Array, rest: NDArray[np.int64], edges: NDArray[np.int64], lengths: Array) -> None:
        self.obj, self.fingerprint, self.options = obj, fingerprint, options
        self.points, self.normals, self.active = points, normals, active
        self.grasp, self.positions, self.quaternions = grasp, positions, quaternions
        self.joints, self.rest = joints, rest
        self.edges, self.lengths = edges, lengths
        self._by_grasp = [np.flatnonzero(grasp == g) for g in range(len(points))]
        self._regrasps: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None
        self._graph: csr_matrix | None = None
        self._graph_cost = math.nan

    def graph(self) -> csr_matrix:
        """The roadmap as a directed graph over its nodes (n, n): each edge both ways (its length) and each
        regrasp (``regrasp_cost``), all weights 1e-12 more (a stored zero would be no edge); built once."""
        if self._graph is None or self._graph_cost != self.options.regrasp_cost:
            ra, rb = self.regrasps()
            e = self.edges
            R, C = np.concatenate([e[:, 0], e[:, 1], ra]), np.concatenate([e[:, 1], e[:, 0], rb])
            W = np.concatenate([self.lengths, self.lengths, np.full(len(ra), self.options.regrasp_cost)])
            n = self.n_nodes
            self._graph = coo_matrix((W + 1e-12, (R, C)), shape=(n, n)).tocsr()
            self._graph_cost = self.options.regrasp_cost
        return self._graph

    def regrasps(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Node pairs (a, b) of two grasps at one rest pose: where the object may change grasps."""
        if self._regrasps is None:
            rested = np.flatnonzero(self.rest >= 0)
            a, b = np.meshgrid(rested, rested, indexing="ij")
            keep = (self.rest[a] == self.rest[b]) & (self.grasp[a] != self.grasp[b])
            self._regrasps = a[keep], b[keep]
        return self._regrasps

    @property
    def n_grasps(self) -> int:
        return len(self.points)

    @property
    def n_nodes(self) -> int:
        return len(self.grasp)

    def __repr__(self) -> str:
        return (f"Roadmap({self.obj}: {self.n_grasps} grasps, {self.n_nodes} nodes, {len(self.edges)} edges, "
                f"{int(np.sum(self.rest >= 0))} rest nodes)")

    def grasps(self, spec: ObjectSpec, tip_radius: float) -> list[Grasp]:
        """The roadmap's grasps (without joints)."""
        return [Grasp(self.points[g], self.normals[g], self.active[g], spec, tip_radius, source="roadmap")
                for g in range(self.n_grasps)]

    # ------------------------------------------------------------------ files
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the roadmap to ``path`` (NumPy ``.npz``, written to a temporary file and renamed)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = json.dumps({"version": ROADMAP_VERSION, "object": self.obj, "fingerprint": self.fingerprint,
                           "options": asdict(self.options)})
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as f:
            np.savez_compressed(f, meta=np.array(meta), points=self.points, normals=self.normals, active=self.active,
                                grasp=self.grasp, positions=self.positions, quaternions=self.quaternions,
                                joints=self.joints, rest=self.rest, edges=self.edges, lengths=self.lengths)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str], fingerprint: str | None = None) -> Roadmap:
        """Read a roadmap file; with ``fingerprint``, only one built from that (see the module docstring).

        Raises:
            RoadmapError: the file is missing, cannot be read, has another format version or fingerprint, or its
                arrays do not fit together (the message says which).
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                arrays = {k: z[k] for k in ("points", "normals", "active", "grasp", "positions", "quaternions",
                                            "joints", "rest", "edges", "lengths")}
        except FileNotFoundError as e:
            raise RoadmapError(f"no roadmap file at {path}") from e
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as e:
            raise RoadmapError(f"roadmap file {path} cannot be read ({type(e).__name__}: {e})") from e
        if not isinstance(meta, dict) or meta.get("version") != ROADMAP_VERSION:
            got = meta.get("version") if isinstance(meta, dict) else meta
            raise RoadmapError(f"roadmap file {path} has format version {got!r}, this library reads "
                               f"{ROADMAP_VERSION}: build it again")
        if fingerprint is not None and meta.get("fingerprint") != fingerprint:
            raise RoadmapError(f"roadmap file {path} was built for other models or options (fingerprint "
                               f"{str(meta.get('fingerprint'))[:12]}..., expected {fingerprint[:12]}...): "
                               "build it again")
        try:
            options = RoadmapOptions(**meta["options"])
            rm = cls(str(meta["object"]), str(meta["fingerprint"]), options, **arrays)
            rm._validate()
        except (InvalidInputError, TypeError, KeyError, ValueError) as e:
            raise RoadmapError(f"roadmap file {path} is inconsistent: {e}") from e
        return rm

    def _validate(self) -> None:
        m, n = self.n_grasps, self.n_nodes
        shapes = {"points": (m, 3, 3), "normals": (m, 3, 3), "active": (m, 3), "positions": (n, 3),
                  "quaternions": (n, 4), "joints": (n, 9), "rest": (n,), "lengths": (len(self.edges),)}
        for name, shape in shapes.items():
            a = getattr(self, name)
            if a.shape != shape:
                raise ValueError(f"{name} has shape {a.shape}, expected {shape}")
            if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                raise ValueError(f"{name} holds non-finite numbers")
        kinds = {"active": "b", "grasp": "i", "rest": "i", "edges": "i", "points": "f", "normals": "f",
                 "positions": "f", "quaternions": "f", "joints": "f", "lengths": "f"}
        for name, kind in kinds.items():
            if getattr(self, name).dtype.kind != kind:
                raise ValueError(f"{name} has dtype {getattr(self, name).dtype}, expected kind {kind!r}")
        if self.edges.ndim != 2 or self.edges.shape[1:] != (2,):
            raise ValueError(f"edges has shape {self.edges.shape}, expected (e, 2)")
        if n and (self.grasp.min() < 0 or self.grasp.max() >= m):
            raise ValueError("a node's grasp index is out of range")
        if len(self.edges) and (self.edges.min() < 0 or self.edges.max() >= n):
            raise ValueError("an edge's node index is out of range")
        if np.any(self.lengths < 0):
            raise ValueError("an edge has a negative length")

    # ----------------------------------------------------------------- queries
    def query(self, start: Pose, q_start: Array, targets: Sequence[Target], grasps: Sequence[Grasp],
              realise: Callable[[int, Array, Array, Array], Array | None],
              checker: Callable[[int], PoseChecker], max_rounds: int = 8) -> list[Segment] | None:
        """The cheapest checked path from ``start`` to one of ``targets`` (see the module docstring), or None.

        Args:
            start: the object's pose; q_start: (9,) the joints now [rad] (the IK seed of the grasps at the start).
            targets: goal targets (position (3,), quaternion (4,)), any of which ends the path.
            grasps: :meth:`grasps` (one per roadmap grasp).
            realise: ``realise(g, position, quaternion, seed) -> joints (9,) or None``: grasp ``g`` at that pose.
            checker: the pose checks of grasp ``g`` (its clock charged for every pose checked).
            max_rounds: searches at most (each after an edge failed its check).
        """
        n, m = self.n_nodes, self.n_grasps
        S, T = n, n + 1 + m * len(targets)  # the start, goal states (grasp g at target t: n + 1 + g * k + t), sink
        # The connections of this query (the roadmap's own edges and regrasps: :meth:`graph`).
        rows: list[NDArray[np.int64]] = []
        cols: list[NDArray[np.int64]] = []
        w: list[Array] = []

        def join(a: ArrayLike, b: ArrayLike, length: ArrayLike) -> None:
            """Graph edges a -> b (node indices, arrays of one length or scalars) of the given lengths."""
            src = np.atleast_1d(np.asarray(a, np.int64))
            rows.append(src)
            cols.append(np.broadcast_to(np.asarray(b, np.int64), src.shape))
            w.append(np.broadcast_to(np.asarray(length, float), src.shape))

        start_q: dict[int, Array] = {}
        straight = [(t, dg) for t, (p, q) in enumerate(targets)
                    if (dg := distance(start.position, start.orientation, p, q)) <= self.options.connect_radius]
        for g, near, d in self._nearest(start.position, start.orientation, bool(straight)):
            j = realise(g, start.position, start.orientation, q_start)
            if j is None:
                continue
            start_q[g] = j
            join(np.full(len(near), S), near, d)
            for t, dg in straight:
                join(S, n + 1 + g * len(targets) + t, dg)
        if not start_q:
            return None
        for t, (p, q) in enumerate(targets):
            for g, near, d in self._nearest(p, q):
                if realise(g, p, q, self.joints[near[0]]) is None:
                    continue
                gs = n + 1 + g * len(targets) + t
                join(near, gs, d)
                join(gs, T, 0.0)
        R, C, W = np.concatenate(rows).astype(int), np.concatenate(cols).astype(int), np.concatenate(w).astype(float)
        alive = np.ones(len(R), bool)
        size = T + 1
        own = self.graph()  # (its rows padded to this query's size; its weights copied, to cut failed edges)
        base = csr_matrix((own.data.copy(), own.indices, np.r_[own.indptr, np.full(size - n, own.indptr[-1])]),
                          shape=(size, size))
        for _ in range(max_rounds):
            graph = base + coo_matrix((W[alive] + 1e-12, (R[alive], C[alive])), shape=(size, size)).tocsr()
            dist, pred = dijkstra(graph, indices=S, return_predecessors=True)
            if not math.isfinite(dist[T]):
                return None
            chain = [T]
            while chain[-1] != S:
                chain.append(int(pred[chain[-1]]))
            chain = chain[::-1][1:-1]  # start's successors ... goal state
            failed, segments = self._walk(chain, start, start_q, targets, grasps, checker)
            if segments is not None:
                return segments
            a, b = failed
            if a < n and b < n:  # an edge or a regrasp of the roadmap
                k = base.indptr[a] + np.flatnonzero(base.indices[base.indptr[a] : base.indptr[a + 1]] == b)
                base.data[k] = np.inf
            else:
                alive &= ~((a == R) & (b == C))
        return None

    def _nearest(self, p: Array, q: Array, keep_empty: bool = False) -> list[tuple[int, NDArray[np.int64], Array]]:
        """The ``connect_grasps`` grasps with the nodes nearest (p, q), nearest first: for each, its index, its
        ``connect`` nearest nodes within ``connect_radius`` (node indices) and their distances. With
        ``keep_empty``, grasps with no node that near come too (with none), after the others."""
        o = self.options
        d = distances_to(self.positions, self.quaternions, p, q)
        found = []
        for g, nodes in enumerate(self._by_grasp):
            if not len(nodes):
                continue
            dn = d[nodes]
            near = np.argsort(dn)[: o.connect]
            near = near[dn[near] <= o.connect_radius]
            if len(near) or keep_empty:
                found.append((float(dn[near[0]]) if len(near) else math.inf, g, nodes[near], dn[near]))
        found.sort(key=lambda f: (f[0], f[1]))
        return [(g, near, dn) for _, g, near, dn in found[: o.connect_grasps]]

    def _walk(self, chain: list[int], start: Pose, start_q: dict[int, Array], targets: Sequence[Target],
              grasps: Sequence[Grasp], checker: Callable[[int], PoseChecker]
              ) -> tuple[tuple[int, int], list[Segment] | None]:
        """Check ``chain`` (node indices, the goal state last) forward; the segments, or the failed edge."""
        n, k = self.n_nodes, len(targets)
        goal_state = chain[-1]
        g_last, t_goal = divmod(goal_state - n - 1, k)
        segments: list[Segment] = []
        prev = self.n_nodes  # the start
        g = g_last if len(chain) == 1 else int(self.grasp[chain[0]])
        p, q, j = start.position, start.orientation, start_q.get(g)
        if j is None:
            return (prev, chain[0]), None
        P, Q, J = [p[None]], [q[None]], [j[None]]
        for node in chain:
            if node == goal_state:
                tp, tq = targets[t_goal]
            elif int(self.grasp[node]) != g:  # a regrasp at a rest pose: the new grasp held there, checked
                segments.append(self._segment(grasps[g], g, P, Q, J, -1))
                g = int(self.grasp[node])
                p, q = self.positions[node], self.quaternions[node]
                j = checker(g).pose(p, q, self.joints[node])
                if j is None:
                    return (prev, node), None
                P, Q, J = [p[None]], [q[None]], [j[None]]
                prev = node
                continue
            else:
                tp, tq = self.positions[node], self.quaternions[node]
            e = checker(g).edge(p, q, j, tp, tq)
            if e is None:
                return (prev, node), None
            P.append(e[0])
            Q.append(e[1])
            J.append(e[2])
            p, q, j, prev = tp, tq, e[2][-1], node
        segments.append(self._segment(grasps[g], g, P, Q, J, t_goal))
        return (-1, -1), segments

    @staticmethod
    def _segment(grasp: Grasp, index: int, P: list[Array], Q: list[Array], J: list[Array], target: int) -> Segment:
        Pa, Qa, Ja = np.concatenate(P), np.concatenate(Q), np.concatenate(J)
        held = Grasp(grasp.points, grasp.normals, grasp.active, grasp.obj, grasp.tip_radius, Ja[0], source="roadmap")
        return Segment(held, index, Pa, Qa, Ja, target)


def build_roadmap(planner: object, options: RoadmapOptions | None = None, grasp_options: GraspOptions | None = None,
                  rrt: RRTOptions | None = None, progress: Callable[[int, int], None] | None = None) -> Roadmap:
    """Build the roadmap of ``planner``'s object (see the module docstring).

    Args:
        planner: a :class:`~rrc_opt.planning.Planner` (its robot, collision model and grasp sampler are used).
        options: :class:`RoadmapOptions`; grasp_options: the sampler's options; rrt: the pose checks' step bounds
            (``max_joint_step``, ``edge_resolution``).
        progress: called as ``progress(grasps done, grasps)``.
    """
    planner = _planner(planner)
    o = RoadmapOptions() if options is None else options
    go = GraspOptions() if grasp_options is None else grasp_options
    ro = RRTOptions() if rrt is None else rrt
    for value, name, cls in ((o, "options", RoadmapOptions), (go, "grasp_options", GraspOptions),
                             (ro, "rrt", RRTOptions)):
        if not isinstance(value, cls):
            raise InvalidInputError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")
    spec, robot = planner.obj, planner.robot
    sampler = planner.sampler(go)
    rng = as_rng(o.seed)
    rest_P, rest_Q = _rest_poses(spec, o)
    corners = spec.corners

    def realise(grasp: Grasp, p: Array, q: Array, seed: Array) -> Array | None:
        if not in_workspace(corners, p, quat_to_matrix(q)):
            return None
        return sampler.realise(grasp, Pose(p, q), seed)

    # The grasps: the sampler's best at the centre of the floor in each rest orientation.
    grasps: list[Grasp] = []
    centre = np.flatnonzero(np.all(rest_P[:, :2] == 0.0, axis=1))
    for c in centre:
        pose = Pose(rest_P[c], rest_Q[c])
        taken = 0
        # (on the work clock: the same grasps on any machine, whatever its load)
        for grasp in sampler.sample(pose, robot.default_q, rng=rng, budget=2.0, clock=WorkClock()):
            if taken >= o.grasps_per_rest:
                break
            if any(np.allclose(grasp.points, h.points, atol=0.01) and np.array_equal(grasp.active, h.active)
                   for h in grasps):
                continue
            grasps.append(grasp)
            taken += 1
    G: list[int] = []
    REST: list[int] = []
    P: list[Array] = []
    Q: list[Array] = []
    J: list[Array] = []
    edges: list[tuple[int, int]] = []
    lengths: list[float] = []
    for gi, grasp in enumerate(grasps):
        assert grasp.q is not None
        first = len(G)
        start = grasp.q.copy()
        nodes: list[tuple[Array, Array, Array, int]] = []  # (position, quaternion, joints, rest pose or -1)
        for r in range(len(rest_P)):
            seed = start
            if nodes:
                k = int(np.argmin(distances_to(np.array([v[0] for v in nodes]), np.array([v[1] for v in nodes]),
                                               rest_P[r], rest_Q[r])))
                seed = nodes[k][2]
            j = realise(grasp, rest_P[r], rest_Q[r], seed)
            if j is None and seed is not start:
                j = realise(grasp, rest_P[r], rest_Q[r], start)
            if j is not None:
                nodes.append((rest_P[r], rest_Q[r], j, int(r)))
        if not nodes:
            continue
        for _ in range(o.nodes):
            for _ in range(o.attempts):
                pa, qa, ja, _r = nodes[int(rng.integers(len(nodes)))]
                u = rng.normal(size=3)
                p = pa + o.step_position * rng.random() ** (1 / 3) * u / np.linalg.norm(u)
                v = rng.normal(size=3)
                q = quat_multiply(quat_exp(o.step_rotation * rng.random() * v / np.linalg.norm(v)), qa)
                j = realise(grasp, p, q, ja)
                if j is not None:
                    nodes.append((p, q, j, -1))
                    break
        REST += [v[3] for v in nodes]
        Pg, Qg, Jg = (np.array([v[i] for v in nodes]) for i in range(3))
        checker = PoseChecker(partial(realise, grasp), ro.max_joint_step, ro.edge_resolution, pinch_turn_check(grasp))
        seen: set[tuple[int, int]] = set()
        for a in range(len(Pg)):
            d = distances_to(Pg, Qg, Pg[a], Qg[a])
            for b in map(int, np.argsort(d)[1 : o.neighbours + 1]):
                if d[b] > o.max_edge or (min(a, b), max(a, b)) in seen:
                    continue
                seen.add((min(a, b), max(a, b)))
                e = checker.edge(Pg[a], Qg[a], Jg[a], Pg[b], Qg[b])
                if e is not None and np.max(np.abs(e[2][-1] - Jg[b])) <= ro.max_joint_step:
                    edges.append((first + a, first + b))
                    lengths.append(float(d[b]))
        G += [gi] * len(Pg)
        P.append(Pg)
        Q.append(Qg)
        J.append(Jg)
        logger.info("roadmap grasp %d/%d: %d nodes, %d edges so far", gi + 1, len(grasps), len(Pg), len(edges))
        if progress is not None:
            progress(gi + 1, len(grasps))
    fp = fingerprint(robot, spec, go, ro, o)
    return Roadmap(spec.name, fp, o, np.array([g.points for g in grasps]).reshape(-1, 3, 3),
                   np.array([g.normals for g in grasps]).reshape(-1, 3, 3),
                   np.array([g.active for g in grasps], bool).reshape(-1, 3), np.array(G, np.int64),
                   np.concatenate(P) if P else np.empty((0, 3)), np.concatenate(Q) if Q else np.empty((0, 4)),
                   np.concatenate(J) if J else np.empty((0, 9)), np.array(REST, np.int64),
                   np.array(edges, np.int64).reshape(-1, 2), np.array(lengths, float))


def default_roadmap_path(obj: str) -> Path:
    """Where :func:`roadmap_for` keeps ``obj``'s roadmap: ``$RRC_OPT_CACHE`` (default ``~/.cache/rrc_opt``)
    ``/roadmap-<obj>-v<version>.npz``."""
    root = Path(os.environ.get("RRC_OPT_CACHE", Path.home() / ".cache" / "rrc_opt"))
    return root / f"roadmap-{obj}-v{ROADMAP_VERSION}.npz"


def _file(planner: Planner, path: str | os.PathLike[str] | None) -> Path:
    return default_roadmap_path(planner.obj.name) if path is None else Path(path)


def _planner(value: object) -> Planner:
    """``value``, checked to be a :class:`~rrc_opt.planning.Planner`."""
    from .loop import Planner  # (the loop imports this module)

    if not isinstance(value, Planner):
        raise InvalidInputError(f"planner must be a Planner, got {type(value).__name__}")
    return value


def load_cached(planner: object, path: str | os.PathLike[str] | None = None,
                options: RoadmapOptions | None = None) -> Roadmap:
    """The roadmap file of ``planner``'s object (default: :func:`default_roadmap_path`) built with ``options``
    (default options; the query options of ``options`` are applied to it).

    Raises:
        RoadmapError: there is none there, or it is refused (:meth:`Roadmap.load`).
    """
    p = _planner(planner)
    o = RoadmapOptions() if options is None else options
    rm = Roadmap.load(_file(p, path), fingerprint(p.robot, p.obj, GraspOptions(), RRTOptions(), o))
    rm.options = o  # (the build options are the file's; the query options the caller's)
    return rm


def roadmap_for(planner: object, path: str | os.PathLike[str] | None = None, options: RoadmapOptions | None = None,
                build: bool = True, progress: Callable[[int, int], None] | None = None) -> Roadmap | None:
    """The cached roadmap of ``planner``'s object and options (:func:`load_cached`), built and saved when there
    is none or the file is refused (the reason logged as a warning); None when there is none and not ``build``."""
    p = _planner(planner)
    file = _file(p, path)
    try:
        return load_cached(p, file, options)
    except RoadmapError as e:
        if not build:
            logger.warning("%s; planning without a roadmap", e)
            return None
        if file.exists():
            logger.warning("%s; building it again", e)
    rm = build_roadmap(p, options, progress=progress)
    rm.save(file)
    logger.info("roadmap saved to %s: %r", file, rm)
    return rm
