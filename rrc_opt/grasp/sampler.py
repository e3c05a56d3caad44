"""Grasp sampling: candidate contacts, finger assignment, feasibility and force closure.

Candidates come from (a) predefined heuristic contact sets of each object,
(b) random contact points on the object's faces, away from the edges, (c) sets
drawn from a pool of random contacts, each finger's from those it reaches at
the start pose (and the goal pose, when given), and, when the grasp must also
hold at a goal pose, (d) contacts on the axis of the rotation from the start to
the goal and on the line that is horizontal at both poses
(:func:`~rrc_opt.grasp.contact_sets.axis_contacts`), tried first. Every
assignment of fingers to contacts is considered; each is realised by
closed-form IK seeded from the current configuration, then ranked by its score

    score = |q_grasp - q_current|  +  partial_penalty * (3 - active fingers)   [rad]

(the joint motion to reach the grasp; partial grasps rank after full ones) and
checked cheapest first: fingertip above the floor, no collision of any link
with the object (tips excepted), the floor (tips may touch it, not go under it),
the arena wall or another finger, force closure for full grasps, and, when
``max_hold_force`` is set, fingertip forces of at most that much that hold the
object against gravity at the start (and the goal) pose.

The contact sets themselves are built in :mod:`rrc_opt.grasp.contact_sets`. This
module is one class with its options: the sources of random sets and the batch
loop share the robot, the collision model and the options, and the loop batches
the IK of every contact for every finger once per batch, which is why it runs
past 400 lines.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from .._checks import as_rng, check_fields, flag, integer, number, optional_number
from ..clock import Clock, WallClock
from ..errors import InvalidInputError
from ..geometry import Pose
from ..model.collision import AllowedPairs, CollisionModel
from ..model.objects import ObjectSpec, get_object
from ..model.trifinger import FINGER_NAMES, TriFinger
from ..workspace import START_SINK_TOLERANCE, workspace_violation
from .closure import is_force_closure
from .contact_sets import ContactSet, axis_contacts, heuristic_contacts, pinch_holds
from .distribution import WrenchDistributor
from .grasp import MAX_PINCH_SPIN, Grasp, pinch_turn_ok

__all__ = ["GraspSampler", "GraspOptions", "MAX_CONTACT_SETS", "heuristic_contacts", "axis_contacts", "pinch_holds"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]
Pool = tuple[Array, Array, NDArray[np.bool_], NDArray[np.bool_]]
"""A pool of contacts (:meth:`GraspSampler._reachable_pool`): points, outward normals, reached, pinch."""
Candidate = tuple[float, int, tuple[int, ...], tuple[bool, ...], Array]
"""(score, contact set index, contact held by each finger, active fingers, joint configuration (9,))."""

_PERMS = list(itertools.permutations(range(3)))
MAX_CONTACT_SETS = 10_000
"""Largest :attr:`GraspOptions.n_random` and :attr:`GraspOptions.n_pool` (each batch holds arrays of the IK
of every contact for every finger)."""
_G = 9.81
"""Gravitational acceleration [m/s^2]."""


@dataclass(frozen=True)
class GraspOptions:
    """Options of :class:`GraspSampler` (validated when built).

    Attributes:
        n_random: random contact sets per batch, 0 to :data:`MAX_CONTACT_SETS`.
        edge_margin: distance [m] of random contacts from the face edges; None
            picks 0.3 x the smallest face half-width, at most 8 mm.
        use_heuristics: yield the predefined contact sets first.
        allow_partial: also yield two-finger grasps whose contacts pinch the object (:func:`pinch_holds`)
            and, given a goal pose, can turn it there along the shortest rotation
            (:func:`~rrc_opt.grasp.grasp.pinch_turn_ok`).
        pinch_offset: largest distance [m] of a two-finger grasp's contact line from the object's
            centre; None picks 0.15 x the smallest half-size (cube 4.9 mm, cuboid 1.5 mm).
        partial_penalty: score added per inactive finger [rad].
        floor_tolerance: how far [m] a fingertip sphere may reach below the floor plane
            (the tips may touch the floor, as when grasping a flat cuboid).
        require_force_closure: reject full grasps that are not in force closure.
        max_hold_force: reject grasps that cannot hold the object still against gravity, at the start
            pose and the goal pose, with fingertip forces of at most this much [N] each, every one
            pushing with at least ``hold_normal_force`` (the least-norm forces of
            :class:`~rrc_opt.grasp.WrenchDistributor`, as the controller asks for); None: no check.
            Grasps near the edge of force closure need internal forces far above the controller's
            ``max_tip_force`` (3 N, the default here); scaled down to it, their forces no longer carry the
            object, which turns in the grasp. Rejecting them leaves fewer grasps that hold at both poses
            (the cube's level 4 lost -5.4k over 20 seeds); with ``defer_heavy`` (the default) they are
            tried last instead (no cell worse, +0.15k at the cube's level 3 and +0.33k at the cuboid's
            level 2; see README).
        defer_heavy: grasps over ``max_hold_force`` are not rejected but yielded after the batch's others
            (a fallback where no lighter grasp leads to the goal; False: rejected). A grasp that no forces in
            the pyramids hold at all is rejected either way: the controller, which solves the same problem,
            would find no forces either and let the object drop (a pinch whose line lies inside the friction
            cones but outside their inscribed pyramids, :func:`pinch_holds`).
        hold_normal_force: least normal force [N] of that test and of ``max_hold_torque``'s.
        max_hold_torque: reject grasps whose joint torques, holding the object still against gravity at
            the start pose and at the goal pose (gravity on the fingers plus the least-norm holding forces,
            each pushing with at least ``hold_normal_force``, through the fingertip Jacobians), exceed this
            much [N m] on any joint; None (default): no check. The motors give 0.396 N m: a grasp whose
            squeeze alone needs about that leaves nothing for moving the object.
        budget: default time budget [s] of one :meth:`GraspSampler.sample` call.
        max_batches: random batches per call at most.
        n_pool: contact points (and as many antipodes) in the pool of contacts each finger reaches at
            every pose (see :meth:`GraspSampler.sample`), at most :data:`MAX_CONTACT_SETS`; 0 switches that
            source off.
    """

    n_random: int = 24
    edge_margin: float | None = None
    use_heuristics: bool = True
    allow_partial: bool = True
    pinch_offset: float | None = None
    partial_penalty: float = 3.0
    floor_tolerance: float = 0.002
    require_force_closure: bool = True
    max_hold_force: float | None = 3.0
    hold_normal_force: float = 1.0
    max_hold_torque: float | None = None
    defer_heavy: bool = True
    budget: float = 1.0
    max_batches: int = 50
    n_pool: int = 128

    def __post_init__(self) -> None:
        length, cap = partial(optional_number, low=0.0), partial(optional_number, strict=True)
        check_fields(self, "GraspOptions", n_random=partial(integer, high=MAX_CONTACT_SETS),
                     n_pool=partial(integer, high=MAX_CONTACT_SETS), max_batches=integer,
                     edge_margin=length, pinch_offset=length, max_hold_force=cap, max_hold_torque=cap,
                     partial_penalty=number, floor_tolerance=number, hold_normal_force=number,
                     budget=partial(number, strict=True), use_heuristics=flag, allow_partial=flag,
                     require_force_closure=flag, defer_heavy=flag)


class GraspSampler:
    """Yields feasible grasps of an object at a pose, cheapest first.

    Args:
        robot: the :class:`TriFinger`.
        obj: the object (name or spec).
        options: :class:`GraspOptions`.
        collision: a :class:`CollisionModel` for ``obj`` (built when None).
    """

    def __init__(
        self,
        robot: TriFinger,
        obj: ObjectSpec | str = "cube",
        options: GraspOptions | None = None,
        collision: CollisionModel | None = None,
    ) -> None:
        self.robot = robot
        self.obj = get_object(obj)
        opts: object = options or GraspOptions()
        if not isinstance(opts, GraspOptions):
            raise InvalidInputError(f"options must be GraspOptions, got {type(opts).__name__}")
        self.options = opts
        self.collision = collision or CollisionModel(robot, self.obj)
        if self.collision.obj != self.obj:
            raise InvalidInputError(f"collision model is for {self.collision.obj.name}, not {self.obj.name}")
        self.tip_radius = self.collision.tip_radius
        m = self.options.edge_margin
        self.edge_margin = min(0.008, 0.3 * float(np.sort(self.obj.half_size)[0])) if m is None else float(m)
        m = self.options.pinch_offset
        self.pinch_offset = 0.15 * float(np.min(self.obj.half_size)) if m is None else float(m)
        self._heuristics = heuristic_contacts(self.obj)
        # Where each finger comes from: its lower joint at the default configuration (world) [m].
        d = robot.model.createData()
        pin.forwardKinematics(robot.model, d, robot.default_q)
        self._finger_from = np.array([d.oMi[robot.model.getJointId(f"finger_middle_to_lower_joint_{n}")].translation
                                      for n in FINGER_NAMES])
        self._allowed: dict[tuple[bool, ...], AllowedPairs] = {}
        self._distributor = WrenchDistributor(3, mu=self.obj.friction, min_normal_force=self.options.hold_normal_force)

    # --------------------------------------------------------------- checks
    def allowed_pairs(self, active: Iterable[bool | np.bool_]) -> AllowedPairs:
        """Collision pairs allowed for a grasp with ``active`` fingers: their tips on the object and floor."""
        key = tuple(bool(a) for a in active)
        out = self._allowed.get(key)
        if out is None:
            fingers = [k for k in range(3) if key[k]]
            out = CollisionModel.tip_contacts(fingers) | CollisionModel.tips_on_floor(fingers)
            self._allowed[key] = out
        return out

    def hold_force(self, grasp: Grasp, pose: Pose) -> float:
        """Largest fingertip force [N] of the least-norm forces that hold the object still at ``pose``
        against gravity (each pushing with at least ``hold_normal_force``, friction pyramids in the object
        frame); inf when no such forces exist."""
        weight = pose.rotation.T @ np.array([0.0, 0.0, self.obj.mass * _G])
        res = self._distributor.solve(grasp.points, grasp.normals, np.concatenate([weight, np.zeros(3)]),
                                      active=grasp.active)
        return float(np.max(np.linalg.norm(res.forces, axis=1))) if res.found else math.inf

    def hold_torque(self, grasp: Grasp, pose: Pose, q: ArrayLike) -> float:
        """Largest joint torque [N m] that holds the object still at ``pose`` with the grasp realised by ``q``
        (9,): gravity on the fingers plus the fingertip forces of :meth:`hold_force` through the fingertip
        Jacobians; inf when no such forces exist."""
        weight = pose.rotation.T @ np.array([0.0, 0.0, self.obj.mass * _G])
        res = self._distributor.solve(grasp.points, grasp.normals, np.concatenate([weight, np.zeros(3)]),
                                      active=grasp.active)
        if not res.found:
            return math.inf
        qa = self.robot.check_q(q)
        J = self.robot.fingertip_jacobians(qa)
        tau = self.robot.gravity_torques(qa) + np.einsum("kij,ki->j", J, res.forces @ pose.rotation.T)
        return float(np.max(np.abs(tau)))

    def reset(self) -> None:
        """Forget the warm starts of the sampler's force problems, so that what it finds next does not depend
        on what it solved before (a plan then depends only on its inputs and seed)."""
        self._distributor.reset()

    def check_pose(self, pose: Pose) -> None:
        """Raise :class:`InvalidInputError` unless the object at ``pose`` is in the workspace
        (:func:`~rrc_opt.workspace.workspace_violation`; its lowest corner may sink
        :data:`~rrc_opt.workspace.START_SINK_TOLERANCE` into the floor)."""
        if not isinstance(pose, Pose):
            raise InvalidInputError(f"object pose must be a Pose, got {type(pose).__name__}")
        violation = workspace_violation(self.obj.corners, pose, START_SINK_TOLERANCE)
        if violation:
            raise InvalidInputError(f"object pose {pose!r} is outside the workspace: {violation}")

    def realise(self, grasp: Grasp, pose: Pose, seed: ArrayLike) -> Array | None:
        """Joint configuration (9,) that holds ``grasp`` at ``pose``, or None when infeasible.

        Active fingers are solved by IK seeded from ``seed`` (9,); inactive ones
        keep their seed joints. Checks: IK success within joint limits, every
        active fingertip no lower than ``tip_radius - floor_tolerance``, and no
        collision other than the active tips touching the object and the floor.
        """
        targets = grasp.tip_targets(pose)
        zmin = self.tip_radius - self.options.floor_tolerance
        q = np.array(seed, dtype=float)
        for k in grasp.fingers:
            if targets[k, 2] < zmin:
                return None
            res = self.robot.ik_finger_unchecked(int(k), targets[k], q[3 * k : 3 * k + 3], 1e-6)
            if not res.found:
                return None
            q[3 * k : 3 * k + 3] = res.q
        if self.collision.in_collision(q, pose, allowed=self.allowed_pairs(grasp.active)):
            return None
        return q

    # -------------------------------------------------------------- sampling
    def sample(
        self,
        object_pose: Pose,
        q_current: ArrayLike,
        rng: np.random.Generator | int = 0,
        budget: float | None = None,
        goal_pose: Pose | None = None,
        clock: Clock | None = None,
    ) -> Iterator[Grasp]:
        """Yield feasible grasps of the object at ``object_pose``.

        The axis sets (given a goal pose) and the heuristic sets come first, then
        batches of ``n_random`` contact sets: two drawn from the pool of contacts
        each finger reaches at the start and the goal (``n_pool`` points, drawn
        once per call) for every one whose faces face the fingers (with
        ``n_pool = 0``: facing and uniformly random sets in turn); within each
        batch the grasps are yielded in score order
        (see the module docstring). Stops when ``budget`` seconds (default
        ``options.budget``, counted from this call) have passed on ``clock`` or after
        ``options.max_batches`` batches.

        Args:
            object_pose: the object's pose (its centre inside the arena).
            q_current: (9,) current joint configuration [rad]; the IK seed and the score's reference.
            rng: ``numpy.random.Generator`` or int seed.
            goal_pose: when given, only grasps that also hold the object at
                ``goal_pose`` are yielded (IK seeded from the grasp, collision-free
                there too), and the score adds the joint motion between the two
                configurations.
            clock: the clock the budget runs on and the work is charged to (:mod:`rrc_opt.clock`; default:
                a new wall clock).
        """
        return itertools.chain.from_iterable(self.batches(object_pose, q_current, rng, budget, goal_pose, clock))

    def batches(
        self,
        object_pose: Pose,
        q_current: ArrayLike,
        rng: np.random.Generator | int = 0,
        budget: float | None = None,
        goal_pose: Pose | None = None,
        clock: Clock | None = None,
    ) -> Iterator[Iterator[Grasp]]:
        """The grasps of :meth:`sample` (same arguments), batch by batch: yields one iterator per batch
        of contact sets, over that batch's feasible grasps in score order (possibly none). Lets a caller
        interleave several searches, e.g. towards alternative goal poses. The budget runs from this
        call; bad arguments raise here."""
        self.check_pose(object_pose)
        if goal_pose is not None:
            self.check_pose(goal_pose)
        q0 = self.robot.check_q(q_current, "q_current").copy()
        gen = as_rng(rng)
        seconds = self.options.budget if budget is None else float(budget)
        if not (math.isfinite(seconds) and seconds > 0):
            raise InvalidInputError(f"budget must be finite and > 0 s, got {seconds!r}")
        clk: Clock = WallClock() if clock is None else clock
        return self._batches(object_pose, q0, gen, clk, clk.now() + seconds, goal_pose)

    def _batches(
        self, object_pose: Pose, q0: Array, rng: np.random.Generator, clock: Clock, deadline: float,
        goal_pose: Pose | None
    ) -> Iterator[Iterator[Grasp]]:
        batches: list[tuple[str, list[ContactSet]]] = []
        if goal_pose is not None:
            # Rotation from the start to the goal, as an axis in the object frame.
            R_rel = object_pose.rotation.T @ goal_pose.rotation
            w = np.array([R_rel[2, 1] - R_rel[1, 2], R_rel[0, 2] - R_rel[2, 0], R_rel[1, 0] - R_rel[0, 1]])
            # ... and the line that is horizontal both at the start and at the goal (a pinch that tilts
            # the object about it keeps both tips above the floor).
            level = np.cross(object_pose.rotation[2], goal_pose.rotation[2])
            sets = axis_contacts(self.obj, w, self.edge_margin)
            if np.linalg.norm(level) > 0.1:
                sets += axis_contacts(self.obj, level, self.edge_margin)
            if sets:
                batches.append(("axis", sets))
        if self.options.use_heuristics:
            batches.append(("heuristic", self._heuristics))
        poses = (object_pose,) if goal_pose is None else (object_pose, goal_pose)
        cycle = ("reachable", "reachable", "facing") if self.options.n_pool > 0 else ("facing", "random")
        pool: Pool | None = None
        for b in range(self.options.max_batches + 1):
            if clock.now() > deadline:
                return
            if b < len(batches):
                source, sets = batches[b]
            else:
                source = cycle[(b - len(batches)) % len(cycle)]
                if source == "facing":
                    sets = self._facing_sets(rng, poses)
                elif source == "reachable":
                    if pool is None:  # (its own stream: the other sources draw as they would without it)
                        # jumped() exists on numpy's bit generators (PCG64, MT19937, Philox), not on the base
                        # class its stubs describe.
                        pool_rng = np.random.Generator(rng.bit_generator.jumped())  # type: ignore[attr-defined]
                        pool = self._reachable_pool(pool_rng, poses, q0)
                        clock.charge("ik_point", 2 * self.options.n_pool * 3 * len(poses))
                    sets = self._reachable_sets(pool_rng, pool)
                else:
                    sets = self._random_sets(rng)
            yield self._batch(sets, source, object_pose, q0, clock, deadline, goal_pose)

    def _reachable_pool(self, rng: np.random.Generator, poses: Sequence[Pose], q0: Array) -> Pool:
        """``n_pool`` random contact points and their antipodes through the centre (object frame), which
        fingers reach each of them at every pose in ``poses`` (IK within the joint limits, seeded from
        ``q0`` and then from the previous pose's solution; tip above the floor), and whether each point
        and its antipode can pinch the object (:func:`pinch_holds`) and turn it from the first pose to the
        last (:func:`~rrc_opt.grasp.grasp.pinch_turn_ok`).

        Returns:
            (points (2 n_pool, 3) [m], outward normals (2 n_pool, 3), reached (2 n_pool, 3) bool,
            pinch (2 n_pool,) bool); row ``j + n_pool`` is the antipode of row ``j``.
        """
        pts, outward, _ = self.obj.sample_surface(self.options.n_pool, rng, self.edge_margin)
        pts, outward = np.concatenate([pts, -pts]), np.concatenate([outward, -outward])
        tips = pts + outward * self.tip_radius
        zmin = self.tip_radius - self.options.floor_tolerance
        reached = np.ones((len(pts), 3), dtype=bool)
        for k in range(3):
            seed = q0[3 * k : 3 * k + 3]
            for pose in poses:
                world = tips @ pose.rotation.T + pose.position
                seed, ok, _ = self.robot.ik_finger_batch(k, world, seed)
                reached[:, k] &= ok & (world[:, 2] >= zmin)
        u = pts / np.linalg.norm(pts, axis=1, keepdims=True)  # the pinch line's direction
        pinch = np.einsum("ij,ij->i", u, outward) >= 1.0 / math.sqrt(1.0 + self.obj.friction**2)
        R0, R1 = poses[0].rotation, poses[-1].rotation
        r = Rotation.from_matrix(R0.T @ R1).as_rotvec()  # the turn's axis (object frame) times its angle
        if np.linalg.norm(r) > 1e-9:
            pinch &= np.abs(u @ (r / np.linalg.norm(r))) <= MAX_PINCH_SPIN
        return pts, outward, reached, pinch

    def _reachable_sets(self, rng: np.random.Generator, pool: Pool) -> list[ContactSet]:
        """``n_random`` contact sets from a :meth:`_reachable_pool`, contact ``k`` one that finger ``k``
        reaches. In every other set (and in all when a finger reaches none) two fingers hold a point and
        its antipode (a centred pinch); the third contact is then any pool point when its finger reaches
        none."""
        pts, outward, reached, pinch = pool
        n = len(pts)
        anti = (np.arange(n) + n // 2) % n
        lists = [np.flatnonzero(reached[:, k]) for k in range(3)]
        pairs = [(a, b, np.flatnonzero(reached[:, a] & reached[anti, b] & pinch))
                 for a in range(3) for b in range(3) if a != b]
        pairs = [p for p in pairs if len(p[2])]
        full = all(len(c) for c in lists)
        out: list[ContactSet] = []
        for i in range(self.options.n_random):
            if (i % 2 or not full) and pairs:
                a, b, both = pairs[int(rng.integers(len(pairs)))]
                idx = [-1, -1, -1]
                idx[a] = int(rng.choice(both))
                idx[b] = int(anti[idx[a]])
                c = 3 - a - b
                idx[c] = int(rng.choice(lists[c] if len(lists[c]) else n))
            elif full:
                idx = [int(rng.choice(c)) for c in lists]
            else:
                break
            if len(set(idx)) == 3:
                out.append((pts[idx], -outward[idx]))
        return out

    def _facing_sets(self, rng: np.random.Generator, poses: Sequence[Pose]) -> list[ContactSet]:
        """``n_random`` random contact sets, finger ``k``'s contact on a face that faces the finger at
        every pose in ``poses`` (faces drawn with probability growing with the smallest cosine between
        the face's outward normal and the direction from the object to the finger); in every other set
        the second contact is the first one's antipode (a pinch through the centre)."""
        score = np.full((3, 6), np.inf)
        for pose in poses:
            normals = self.obj.face_normals @ pose.rotation.T  # (6, 3) world
            to_finger = self._finger_from - pose.position
            to_finger /= np.linalg.norm(to_finger, axis=1, keepdims=True)
            score = np.minimum(score, to_finger @ normals.T)
        weight = np.maximum(score, 0.0) ** 2 + 1e-3
        weight /= weight.sum(axis=1, keepdims=True)
        out: list[ContactSet] = []
        for i in range(self.options.n_random):
            faces = [rng.choice(6, p=weight[k]) for k in range(3)]
            pts, outward, _ = self.obj.sample_on_faces(faces, rng, self.edge_margin)
            if i % 2:  # every other set: the first two contacts antipodal through the centre (a centred pinch)
                pts[1], outward[1] = -pts[0], -outward[0]
            out.append((pts, -outward))
        return out

    def _random_sets(self, rng: np.random.Generator) -> list[ContactSet]:
        """``n_random`` contact sets drawn uniformly over the faces (:meth:`ObjectSpec.sample_surface`)."""
        out: list[ContactSet] = []
        for _ in range(self.options.n_random):
            pts, outward, _ = self.obj.sample_surface(3, rng, self.edge_margin)
            out.append((pts, -outward))
        return out

    def _batch(
        self,
        sets: Sequence[ContactSet],
        source: str,
        pose: Pose,
        q0: Array,
        clock: Clock,
        deadline: float,
        goal_pose: Pose | None = None,
    ) -> Iterator[Grasp]:
        if clock.now() > deadline:  # (a batch is computed when it is first iterated)
            return
        opts = self.options
        R, p = pose.rotation, pose.position
        S = len(sets)
        PTS = np.array([c[0] for c in sets]).reshape(S, 3, 3)
        NRM = np.array([c[1] for c in sets]).reshape(S, 3, 3)
        local = (PTS - NRM * self.tip_radius).reshape(-1, 3)
        # IK of every contact for every finger, batched and shared by the assignments (at the goal seeded
        # from the start): sol[s, contact, finger] (3,), ok[s, contact, finger].
        sol = np.empty((S, 3, 3, 3))
        gsol = np.empty((S, 3, 3, 3))
        ok = np.empty((S, 3, 3), dtype=bool)
        for k in range(3):
            qk, okk, _ = self.robot.ik_finger_batch(k, local @ R.T + p, q0[3 * k : 3 * k + 3])
            if goal_pose is not None:  # a finger only counts where it holds at both poses
                qg, okg, _ = self.robot.ik_finger_batch(k, local @ goal_pose.rotation.T + goal_pose.position, qk)
                gsol[:, :, k] = qg.reshape(S, 3, 3)
                okk = okk & okg
            sol[:, :, k] = qk.reshape(S, 3, 3)
            ok[:, :, k] = okk.reshape(S, 3)
        pinch: dict[tuple[int, int, int], bool] = {}
        cands: list[Candidate] = []
        for s in range(S):
            pts, inward = PTS[s], NRM[s]
            for perm in _PERMS:  # perm[k] = contact held by finger k
                held = [bool(ok[s, perm[k], k]) for k in range(3)]
                qs = [sol[s, perm[k], k] for k in range(3)]
                if all(held):
                    q = np.concatenate(qs)
                    score = float(np.linalg.norm(q - q0))
                    if goal_pose is not None:
                        score += float(np.linalg.norm(np.concatenate([gsol[s, perm[k], k] for k in range(3)]) - q))
                    cands.append((score, s, perm, (True, True, True), q))
                if opts.allow_partial:
                    for drop in range(3):
                        keep = [k for k in range(3) if k != drop]
                        if not (held[keep[0]] and held[keep[1]]):
                            continue
                        a, b = sorted(perm[k] for k in keep)
                        if (s, a, b) not in pinch:
                            holds = pinch_holds(pts[a], inward[a], pts[b], inward[b], self.obj.friction,
                                                self.pinch_offset)
                            if holds and goal_pose is not None:  # it must turn the object to the goal, too
                                line = (pts[b] - pts[a]) / np.linalg.norm(pts[b] - pts[a])
                                holds = pinch_turn_ok(line, pose.orientation, goal_pose.orientation)
                            pinch[s, a, b] = holds
                        if not pinch[s, a, b]:
                            continue
                        q = q0.copy()
                        for k in keep:
                            q[3 * k : 3 * k + 3] = qs[k]
                        active = tuple(k != drop for k in range(3))
                        score = float(np.linalg.norm(q - q0)) + opts.partial_penalty
                        if goal_pose is not None:
                            score += float(np.sqrt(sum(np.sum((gsol[s, perm[k], k] - qs[k]) ** 2) for k in keep)))
                        cands.append((score, s, perm, active, q))
        cands.sort(key=lambda c: c[0])
        clock.charge("ik_point", S * 9 * (1 if goal_pose is None else 2))
        clock.charge("candidate", len(cands))
        closure: dict[int, bool] = {}
        zmin = self.tip_radius - opts.floor_tolerance
        seen: set[tuple[int, tuple[int, ...], tuple[bool, ...]]] = set()
        heavy: list[Grasp] = []  # over max_hold_force, yielded last (defer_heavy)
        for score, s, perm, active, q in cands:
            if clock.now() > deadline:
                return
            pts, inward = sets[s]
            act = np.array(active)
            rows = np.array(perm)
            points, normals = pts[rows], inward[rows]
            key = (s, tuple(rows[act]), active)
            if key in seen:
                continue
            seen.add(key)
            targets = (points - normals * self.tip_radius) @ R.T + p
            if np.any(targets[act, 2] < zmin):
                continue
            if all(active) and opts.require_force_closure:
                if s not in closure:
                    closure[s] = is_force_closure(pts, inward, self.obj.friction)
                    clock.charge("closure")
                if not closure[s]:
                    continue
            clock.charge("collision")
            if self.collision.in_collision(q, pose, allowed=self.allowed_pairs(act)):
                continue
            grasp = Grasp(points, normals, act, self.obj, self.tip_radius, q, score, source)
            q_goal = None
            if goal_pose is not None:
                clock.charge("pose_check")
                q_goal = self.realise(grasp, goal_pose, q)
                if q_goal is None:
                    continue
            tcap = opts.max_hold_torque
            if tcap is not None:
                at = [(pose, q)] + ([] if goal_pose is None or q_goal is None else [(goal_pose, q_goal)])
                clock.charge("hold_force", len(at))
                if any(self.hold_torque(grasp, pz, qz) > tcap for pz, qz in at):
                    continue
            cap = opts.max_hold_force
            if cap is not None:
                at_poses = [at for at in (pose, goal_pose) if at is not None]
                clock.charge("hold_force", len(at_poses))
                force = max(self.hold_force(grasp, at) for at in at_poses)
                if force > cap:
                    if opts.defer_heavy and math.isfinite(force):  # no forces at all: the controller's none
                        heavy.append(grasp)
                    continue
            yield grasp
        yield from heavy
