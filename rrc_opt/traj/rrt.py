"""RRT over object poses that keeps a grasp feasible.

Every node is an object pose with the joint configuration that holds the grasp
there, found by IK seeded from its parent (joint continuity: consecutive
configurations differ by at most ``max_joint_step`` per joint). Edges are
checked at poses no farther apart than ``edge_resolution`` (pose distance, see
:func:`rrc_opt.geometry.distance`). Three variants: ``"rrt"`` (goal-biased, one step per
iteration), ``"rrt_connect"`` (goal-biased, greedy: steps towards each sample
until blocked) and ``"birrt"`` (bidirectional RRT-Connect: a second tree grows
from the goal pose held by the grasp; each tree steers greedily towards a
sample, or with probability ``goal_bias`` towards the other tree's newest
node, and the other tree then steers greedily towards the new node).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .. import geometry
from .._checks import check_fields, choice, integer, number
from ..clock import Clock, WallClock

__all__ = ["RRTOptions", "RRTResult", "PoseChecker", "plan_rrt", "shortcut", "PlannerName", "PLANNERS",
           "MAX_NODES", "MAX_SHORTCUTS", "Realise", "MotionCheck", "Path"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]

PlannerName = Literal["rrt", "rrt_connect", "birrt"]
"""Search variant of :class:`RRTOptions` (see the module docstring)."""
PLANNERS: tuple[PlannerName, ...] = ("rrt", "rrt_connect", "birrt")
"""Every search variant."""
MAX_NODES = 1_000_000
"""Largest :attr:`RRTOptions.max_nodes` (a search of that many nodes takes minutes of pose checks)."""
MAX_SHORTCUTS = 1000
"""Largest :attr:`RRTOptions.n_shortcuts` (an attempt that finds nothing to shorten costs no work on the
planning clock, so the deadline does not end a long run of them)."""
Realise = Callable[[Array, Array, Array], Array | None]
"""``realise(position (3,) [m], quaternion (4,), seed joints (9,) [rad]) -> joints (9,) or None``."""
MotionCheck = Callable[[Array, Array], bool]
"""``motion_ok(quaternion (4,), quaternion (4,)) -> bool``."""
Path = tuple[Array, Array, Array]
"""A path of poses held by the grasp: positions (n, 3) [m], quaternions (n, 4), joints (n, 9) [rad]."""


@dataclass(frozen=True)
class RRTOptions:
    """Options of :func:`plan_rrt` (validated when built).

    Attributes:
        planner: one of :data:`PLANNERS`.
        step_position: largest position step between nodes [m].
        step_rotation: largest rotation step between nodes [rad].
        goal_bias: probability of steering towards the goal.
        edge_resolution: largest pose distance between checked poses on an edge.
        max_joint_step: largest joint change between consecutive checked poses [rad].
        max_nodes: tree size limit, 1 to :data:`MAX_NODES` (for ``"birrt"`` both trees together; the trees'
            arrays are allocated for this many nodes).
        budget: time limit of one search [s] on the checker's clock (:mod:`rrc_opt.clock`).
        n_shortcuts: random shortcut attempts after a path is found, 0 to :data:`MAX_SHORTCUTS` (they stop at the
            planner's deadline).

    Raises:
        InvalidInputError: a value outside its range (named in the message).
    """

    planner: PlannerName = "rrt_connect"
    step_position: float = 0.009
    step_rotation: float = 0.03
    goal_bias: float = 0.66
    edge_resolution: float = 0.01
    max_joint_step: float = 0.2
    max_nodes: int = 3000
    budget: float = 0.15
    n_shortcuts: int = 20

    def __post_init__(self) -> None:
        positive = partial(number, strict=True)
        check_fields(self, "RRTOptions", planner=partial(choice, choices=PLANNERS), step_position=positive,
                     step_rotation=positive, edge_resolution=positive, max_joint_step=positive, budget=positive,
                     goal_bias=partial(number, high=1.0), max_nodes=partial(integer, low=1, high=MAX_NODES),
                     n_shortcuts=partial(integer, high=MAX_SHORTCUTS))


class PoseChecker:
    """Feasibility of object poses under a grasp, with counters.

    Args:
        realise: ``realise(position (3,), quaternion (4,), seed q (9,)) -> q (9,) or None``.
        max_joint_step: largest joint change [rad] allowed from the seed.
        edge_resolution: largest pose distance between checked poses on an edge.
        motion_ok: optional ``motion_ok(quaternion (4,), quaternion (4,)) -> bool``, whether the grasp
            can turn the object from the first orientation to the second along their slerp (checked once
            per edge, between its end orientations).
        clock: the clock each pose check is charged to and the searches' deadlines are read on
            (default: a new :class:`~rrc_opt.clock.WallClock`).

    Attributes:
        checks: poses checked so far (calls of ``realise``).
    """

    def __init__(self, realise: Realise, max_joint_step: float, edge_resolution: float,
                 motion_ok: MotionCheck | None = None, clock: Clock | None = None) -> None:
        self._realise = realise
        self.max_joint_step = max_joint_step
        self.edge_resolution = edge_resolution
        self._motion_ok = motion_ok
        self.clock: Clock = WallClock() if clock is None else clock
        self.checks = 0

    def pose(self, p: Array, q: Array, seed: Array) -> Array | None:
        """Joint configuration holding the grasp at (p, q), continuous from ``seed``; None when infeasible."""
        self.checks += 1
        self.clock.charge("pose_check")
        j = self._realise(p, q, seed)
        if j is None or np.max(np.abs(j - seed)) > self.max_joint_step:
            return None
        return j

    def edge(self, p0: Array, q0: Array, j0: Array, p1: Array, q1: Array) -> Path | None:
        """Check the segment from (p0, q0) held by ``j0`` to (p1, q1).

        Returns the checked poses after the start (positions (m, 3), quaternions
        (m, 4), joints (m, 9)), the last one at (p1, q1), or None when any is infeasible.
        """
        d = geometry.distance(p0, q0, p1, q1)
        m = max(1, int(math.ceil(d / self.edge_resolution - 1e-9)))
        P, Q = geometry.interpolate(p0, q0, p1, q1, np.arange(1, m + 1) / m)
        J = np.empty((m, 9))
        seed = j0
        if self._motion_ok is not None and not self._motion_ok(q0, q1):  # (the whole slerp turns about one axis)
            return None
        for i in range(m):
            j = self.pose(P[i], Q[i], seed)
            if j is None:
                return None
            J[i] = seed = j
        return P, Q, J


@dataclass
class RRTResult:
    """Outcome of one RRT search.

    Attributes:
        found: a node reached the goal region.
        positions (n, 3), quaternions (n, 4), joints (n, 9): the path from the
            start to the goal node (or to the node nearest the goal when not found).
        cost: goal cost of the last node.
        nodes: tree size (for ``"birrt"``: both trees when they met, the start tree's otherwise).
        checks: poses checked. time: wall time [s].
        iterations: search iterations (samples drawn or goal steers).
        stats: further figures by name (none are recorded by the search itself).
    """

    found: bool
    positions: Array
    quaternions: Array
    joints: Array
    cost: float
    nodes: int
    checks: int
    time: float
    iterations: int = 0
    stats: dict[str, float] = field(default_factory=dict)


class _Tree:
    """A tree of poses held by the grasp, in preallocated arrays of ``capacity`` nodes."""

    def __init__(self, capacity: int) -> None:
        self.P = np.empty((capacity, 3))
        self.Q = np.empty((capacity, 4))
        self.J = np.empty((capacity, 9))
        self.parent = np.full(capacity, -1, dtype=int)
        self.cost = np.empty(capacity)
        self.n = 0
        self.best = 0

    def add(self, p: Array, q: Array, j: Array, parent: int, cost: float) -> int:
        i = self.n
        self.P[i], self.Q[i], self.J[i], self.parent[i], self.cost[i] = p, q, j, parent, cost
        self.n += 1
        return i

    def nearest(self, p: Array, q: Array) -> int:
        n = self.n
        return int(np.argmin(geometry.distances_to(self.P[:n], self.Q[:n], p, q)))

    def path(self, i: int) -> Path:
        """The poses from the root to node ``i``."""
        idx: list[int] = []
        while i >= 0:
            idx.append(i)
            i = int(self.parent[i])
        idx = idx[::-1]
        return self.P[idx].copy(), self.Q[idx].copy(), self.J[idx].copy()


def plan_rrt(
    checker: PoseChecker,
    start: tuple[Array, Array, Array],
    goal: tuple[Array, Array],
    cost: Callable[[Array, Array], float],
    tolerance: float,
    sample: Callable[[np.random.Generator], tuple[Array, Array]],
    rng: np.random.Generator,
    options: RRTOptions,
    deadline: float | None = None,
    goal_joints: Array | None = None,
) -> RRTResult:
    """Search a path of object poses from ``start`` into the goal region ``cost <= tolerance``.

    Args:
        checker: feasibility of poses and edges.
        start: (position (3,), quaternion (4,), joints (9,)) of the start; must be feasible.
        goal: (position, quaternion) to steer towards with probability ``goal_bias``.
        cost: ``cost(position, quaternion)``, the goal cost of a pose.
        tolerance: the goal region's size in cost units.
        sample: draws a random (position, quaternion) from the free space.
        rng: random generator.
        options: :class:`RRTOptions`.
        deadline: time on ``checker.clock`` to stop at (default: now + options.budget).
        goal_joints: (9,) joints holding the grasp at ``goal`` [rad]; needed by ``"birrt"``, which
            otherwise runs as ``"rrt_connect"``.

    Returns:
        An :class:`RRTResult`; the search stops at ``max_nodes`` nodes or at the deadline.
    """
    t0 = time.perf_counter()
    now = checker.clock.now()
    deadline = now + options.budget if deadline is None else min(deadline, now + options.budget)
    checks0 = checker.checks
    tree = _Tree(options.max_nodes)
    p0, q0, j0 = start
    tree.best = tree.add(p0, q0, j0, -1, cost(p0, q0))
    if tree.cost[tree.best] <= tolerance:
        return _result(tree, tree.best, True, checker.checks - checks0, t0, 0)
    if options.planner == "birrt" and goal_joints is not None:
        return _birrt(checker, tree, goal, np.asarray(goal_joints, float), cost, tolerance, sample, rng, options,
                      deadline, t0, checks0)
    gp, gq = goal
    greedy = options.planner != "rrt"
    it = 0
    while tree.n < options.max_nodes and checker.clock.now() < deadline:
        it += 1
        tp, tq = (gp, gq) if rng.random() < options.goal_bias else sample(rng)
        i, _ = _steer(checker, tree, _nearest(checker, tree, tp, tq), tp, tq, options, greedy, deadline, cost,
                      tolerance)
        if tree.cost[i] <= tolerance:
            return _result(tree, i, True, checker.checks - checks0, t0, it)
    return _result(tree, tree.best, False, checker.checks - checks0, t0, it)


def _steer(checker: PoseChecker, tree: _Tree, i: int, tp: Array, tq: Array, options: RRTOptions, greedy: bool,
           deadline: float, cost: Callable[[Array, Array], float] | None = None,
           tolerance: float = -1.0) -> tuple[int, bool]:
    """Extend ``tree`` from node ``i`` towards (tp, tq): one step, or steps until blocked when ``greedy``.

    With ``cost``, tracks the tree's best node and stops at a node within ``tolerance``.
    Returns (last node, whether it is at the target).
    """
    sp, sr = options.step_position, options.step_rotation
    while True:
        checker.clock.charge("rrt_step")
        p, q = tree.P[i], tree.Q[i]
        k = max(float(np.linalg.norm(tp - p)) / sp, float(geometry.rotation_angle(q, tq)) / sr)
        if k < 1e-9:
            return i, True
        t = min(1.0, 1.0 / k)
        P, Q = geometry.interpolate(p, q, tp, tq, [t])
        e = checker.edge(p, q, tree.J[i], P[0], Q[0])
        if e is None:
            return i, False
        c = cost(P[0], Q[0]) if cost is not None else math.inf
        i = tree.add(P[0], Q[0], e[2][-1], i, c)
        if c < tree.cost[tree.best]:
            tree.best = i
        if c <= tolerance or t >= 1.0:
            return i, t >= 1.0
        if not greedy or tree.n >= options.max_nodes or checker.clock.now() >= deadline:
            return i, False


def _birrt(checker: PoseChecker, ta: _Tree, goal: tuple[Array, Array], goal_joints: Array,
           cost: Callable[[Array, Array], float], tolerance: float,
           sample: Callable[[np.random.Generator], tuple[Array, Array]], rng: np.random.Generator,
           options: RRTOptions, deadline: float, t0: float, checks0: int) -> RRTResult:
    """Bidirectional RRT-Connect: a start tree and a goal tree, grown in turn towards random samples and
    then greedily towards each other. A connection is accepted once the goal tree's branch, walked from the
    meeting pose to the goal, passes the edge checks forward from the start tree's configuration."""
    gp, gq = goal
    tb = _Tree(options.max_nodes)
    tb.best = tb.add(gp, gq, goal_joints, -1, cost(gp, gq))
    start_tree, it = ta, 0
    while ta.n + tb.n < options.max_nodes and checker.clock.now() < deadline:
        it += 1
        # Goal bias: steer towards the other tree's newest node.
        tp, tq = (tb.P[tb.n - 1], tb.Q[tb.n - 1]) if rng.random() < options.goal_bias else sample(rng)
        is_start, n0 = ta is start_tree, ta.n
        i, _ = _steer(checker, ta, _nearest(checker, ta, tp, tq), tp, tq, options, True, deadline,
                      cost if is_start else None, tolerance)
        if is_start and ta.cost[i] <= tolerance:
            return _result(ta, i, True, checker.checks - checks0, t0, it)
        if ta.n > n0:
            j, met = _steer(checker, tb, _nearest(checker, tb, ta.P[i], ta.Q[i]), ta.P[i], ta.Q[i], options, True,
                            deadline)
            if met:
                s, g = (i, j) if is_start else (j, i)
                sa, sb = (ta, tb) if is_start else (tb, ta)
                path = _join(checker, sa, s, sb, g)
                if path is not None:
                    return RRTResult(True, *path, float(cost(path[0][-1], path[1][-1])), ta.n + tb.n,
                                     checker.checks - checks0, time.perf_counter() - t0, it)
        ta, tb = tb, ta
    return _result(start_tree, start_tree.best, False, checker.checks - checks0, t0, it)


def _nearest(checker: PoseChecker, tree: _Tree, p: Array, q: Array) -> int:
    """The node of ``tree`` nearest (p, q), its scan charged to the checker's clock."""
    checker.clock.charge("rrt_node", tree.n)
    return tree.nearest(p, q)


def _join(checker: PoseChecker, sa: _Tree, i: int, sb: _Tree, j: int) -> Path | None:
    """Start-tree path to node ``i`` followed by the goal-tree branch from node ``j`` (same pose) to its
    root, re-checked forward; None when a forward check fails."""
    P, Q, J = sa.path(i)
    Pb, Qb, _ = sb.path(j)
    Pb, Qb = Pb[::-1][1:], Qb[::-1][1:]
    Ps, Qs, Js = [P], [Q], [J]
    p, q, jq = P[-1], Q[-1], J[-1]
    for k in range(len(Pb)):
        e = checker.edge(p, q, jq, Pb[k], Qb[k])
        if e is None:
            return None
        p, q, jq = Pb[k], Qb[k], e[2][-1]
        Ps.append(Pb[k][None])
        Qs.append(Qb[k][None])
        Js.append(jq[None])
    return np.concatenate(Ps), np.concatenate(Qs), np.concatenate(Js)


def _result(tree: _Tree, i: int, found: bool, checks: int, t0: float, it: int) -> RRTResult:
    P, Q, J = tree.path(i)
    return RRTResult(found, P, Q, J, float(tree.cost[i]), tree.n, checks, time.perf_counter() - t0, it)


def shortcut(checker: PoseChecker, P: Array, Q: Array, J: Array, n: int, rng: np.random.Generator,
             deadline: float | None = None) -> Path:
    """Random shortcutting: ``n`` attempts to replace a stretch of the path by a straight checked edge.

    A stretch is replaced only when the edge is shorter (pose distance), passes the edge checks and
    its last configuration joins the rest of the path within the joint-step bound. The path keeps
    checked poses no farther apart than the edge resolution, and the end pose is kept.

    Args:
        checker: the feasibility checks of the search; P (m, 3), Q (m, 4), J (m, 9): the path.
        n: attempts. rng: random generator.
        deadline: time on ``checker.clock`` after which no attempt starts (default: none).

    Returns:
        The new (P, Q, J).
    """
    for _ in range(n):
        m = len(P)
        if m < 3 or (deadline is not None and checker.clock.now() >= deadline):
            break
        a, b = sorted(rng.choice(m, size=2, replace=False))
        if b - a < 2:
            continue
        old = geometry.path_length(P[a : b + 1], Q[a : b + 1])
        new = geometry.distance(P[a], Q[a], P[b], Q[b])
        if new >= old - 1e-9:
            continue
        e = checker.edge(P[a], Q[a], J[a], P[b], Q[b])
        if e is None:
            continue
        Pe, Qe, Je = e
        # Keep continuity into the rest of the path from the new configuration at b.
        if b + 1 < m and np.max(np.abs(J[b + 1] - Je[-1])) > checker.max_joint_step:
            continue
        P = np.concatenate([P[: a + 1], Pe, P[b + 1 :]])
        Q = np.concatenate([Q[: a + 1], Qe, Q[b + 1 :]])
        J = np.concatenate([J[: a + 1], Je, J[b + 1 :]])
    return P, Q, J
