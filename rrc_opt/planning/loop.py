"""The grasp-planning loop: grasps in score order, an RRT over object poses for each.

``plan(state, goal)`` samples grasps of the object at its current pose
(:class:`~rrc_opt.grasp.GraspSampler`), and for each searches a path of object
poses to the goal along which that grasp stays feasible
(:func:`~rrc_opt.traj.rrt.plan_rrt`). The goal region grows with each grasp
tried, geometrically from ``tolerance_min`` to ``tolerance_max`` (in RRC cost
units) over ``max_attempts`` grasps, as in the RRC 2020 system. The first path
found is shortcut and returned; when the budget or the grasps run out first,
the path that came nearest the goal is returned as found when its end lies
within ``tolerance_max`` (or, earlier, within the goal region of the next attempt).

Grasps that hold the object at the goal too are tried first. When none turns up
early (``PlanOptions.regrasp_after``), a regrasp is planned: the object is carried
to a via pose on the floor part of the way to the goal, set down, and a second
plan with another grasp goes on from there (:attr:`Plan.then`).

Two point contacts cannot turn the object about the line through them (they exert no torque about it):
the path of a two-finger grasp turns the object only about axes nearly perpendicular to that line
(:func:`pinch_turn_check`).

Goal orientation: levels 1-3 ignore it; the object keeps its start orientation
and the search runs over positions only. Level 4 plans to the goal
orientation; for the cuboid, whose rotation about the long axis is free, to the
goal orientation turned about its long axis, in steps of ``SPIN_STEP``: each grasp
to a turn it holds the object at, the turn nearest the start first.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from .. import geometry as se3
from .._checks import as_rng
from ..errors import InvalidInputError
from ..geometry import Pose, axis_quat, path_length, quat_exp, quat_multiply, quat_to_matrix
from ..grasp.grasp import Grasp, pinch_turn_check
from ..grasp.sampler import GraspOptions, GraspSampler
from ..model.collision import CollisionModel
from ..model.objects import ObjectSpec
from ..model.trifinger import TriFinger
from ..task import Goal, State, goal_cost
from ..traj.optimize import OptOptions, TrajectoryOptimizer, resample
from ..traj.rrt import PoseChecker, RRTOptions, plan_rrt, shortcut
from ..traj.timing import DUPLICATE_TOLERANCE, TimingOptions, Trajectory, time_parametrize
from ..workspace import ARENA_RADIUS, MAX_HEIGHT, in_workspace, repair_start, workspace_violation

__all__ = ["Plan", "PlanOptions", "Planner", "plan", "planner_for", "STATUSES", "MODES", "PRODUCERS", "REGRASP"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

STATUSES = ("success", "no_feasible_grasp", "budget_exceeded", "goal_not_reached", "start_infeasible", "at_goal")
"""``at_goal``: the start already lies within the smallest goal region (``tolerance_min``); nothing to do."""
MODES = ("opt_first", "rrt_then_opt", "rrt_only")
PRODUCERS = ("opt", "rrt+opt", "rrt")
REGRASP = ("auto", "never", "always")
"""What produced a plan's path: the optimisation from a straight line, the optimised RRT path, the RRT path."""


@dataclass(frozen=True)
class PlanOptions:
    """Options of :func:`plan` (validated when built).

    Attributes:
        budget: wall-time limit of the whole loop [s]. Building an optimisation problem on its first
            use (about a second, once per process; see :meth:`Planner.prepare`) is not counted.
        grasp_share: share of the budget for sampling grasps; grasps that also hold
            at the goal (IK and collision-free there) are tried first.
        max_attempts: grasps tried at most.
        tolerance_min, tolerance_max: goal-region size for the first and the last attempt [RRC cost].
        seed: seed of the loop's random generator (same seed, same plan, budgets permitting).
        rrt: :class:`~rrc_opt.traj.rrt.RRTOptions` (its ``budget`` caps each search).
        grasp: :class:`~rrc_opt.grasp.sampler.GraspOptions`.
        mode: ``"opt_first"`` (for each grasp, optimise a straight-line guess first;
            RRT + optimisation when that fails), ``"rrt_then_opt"`` (RRT, shortcut,
            optimise) or ``"rrt_only"`` (RRT and shortcut).
        optimize: :class:`~rrc_opt.traj.optimize.OptOptions`.
        timing: :class:`~rrc_opt.traj.timing.TimingOptions` for the TOPPRA stage, or None to skip it.
        time_raw: also time the raw (RRT) path when the final path is an optimised one.
        regrasp: one of :data:`REGRASP`. ``"auto"``: when no grasp that holds the object at both the
            start and the goal turns up within ``regrasp_after`` of the budget, plan a regrasp: carry the
            object to a via pose on the floor, set it down, and plan from there (see :attr:`Plan.then`);
            when none is found, the search for a single grasp goes on. ``"never"``; ``"always"``: plan the
            regrasp first (for comparisons).
        regrasp_after: share of the budget after which ``"auto"`` plans a regrasp (at most
            ``grasp_share``: the goal-holding search ends there).
        via_fractions: where the via poses lie, tried in turn: the start's position moved by these
            fractions of the way to the goal's (x, y), on the floor, in the start orientation.
        via_lift: height [m] above the via pose that the first plan ends at (the object is carried,
            not dragged over the floor, and then lowered by this much).
    """

    budget: float = 1.0
    grasp_share: float = 0.35
    max_attempts: int = 10
    tolerance_min: float = 0.01
    tolerance_max: float = 0.73
    seed: int = 0
    rrt: RRTOptions = field(default_factory=RRTOptions)
    grasp: GraspOptions = field(default_factory=GraspOptions)
    mode: str = "opt_first"
    optimize: OptOptions = field(default_factory=OptOptions)
    timing: TimingOptions | None = field(default_factory=TimingOptions)
    time_raw: bool = False
    regrasp: str = "auto"
    regrasp_after: float = 0.15
    via_fractions: tuple = (0.6, 0.3)
    via_lift: float = 0.015

    def __post_init__(self):
        if self.mode not in MODES:
            raise InvalidInputError(f"mode must be one of {MODES}, got {self.mode!r}")
        if not isinstance(self.optimize, OptOptions):
            raise InvalidInputError(f"optimize must be OptOptions, got {type(self.optimize).__name__}")
        if self.timing is not None and not isinstance(self.timing, TimingOptions):
            raise InvalidInputError(f"timing must be TimingOptions or None, got {type(self.timing).__name__}")
        if not (isinstance(self.budget, (int, float)) and math.isfinite(self.budget) and self.budget > 0):
            raise InvalidInputError(f"budget must be finite and > 0 s, got {self.budget!r}")
        if not 0.0 < self.grasp_share <= 1.0:
            raise InvalidInputError(f"grasp_share must lie in (0, 1], got {self.grasp_share!r}")
        if int(self.max_attempts) != self.max_attempts or self.max_attempts < 1:
            raise InvalidInputError(f"max_attempts must be an integer >= 1, got {self.max_attempts!r}")
        if not (0 < self.tolerance_min <= self.tolerance_max and math.isfinite(self.tolerance_max)):
            raise InvalidInputError(
                f"need 0 < tolerance_min <= tolerance_max, got {self.tolerance_min!r}, {self.tolerance_max!r}"
            )
        if not isinstance(self.rrt, RRTOptions) or not isinstance(self.grasp, GraspOptions):
            raise InvalidInputError("rrt must be RRTOptions and grasp GraspOptions")
        if not (isinstance(self.regrasp_after, (int, float)) and 0.0 < self.regrasp_after <= 1.0):
            raise InvalidInputError(f"regrasp_after must lie in (0, 1], got {self.regrasp_after!r}")
        if self.regrasp not in REGRASP:
            raise InvalidInputError(f"regrasp must be one of {REGRASP}, got {self.regrasp!r}")
        fr = self.via_fractions
        if not (isinstance(fr, tuple) and all(isinstance(f, (int, float)) and 0.0 < f <= 1.0 for f in fr)):
            raise InvalidInputError(f"via_fractions must be a tuple of numbers in (0, 1], got {fr!r}")
        if not (isinstance(self.via_lift, (int, float)) and 0.0 <= self.via_lift <= 0.05):
            raise InvalidInputError(f"via_lift must lie in [0, 0.05] m, got {self.via_lift!r}")

    def tolerance(self, attempt: int) -> float:
        """Goal-region size [RRC cost] of attempt ``attempt`` (0-based)."""
        if self.max_attempts == 1:
            return self.tolerance_min
        f = min(attempt, self.max_attempts - 1) / (self.max_attempts - 1)
        return float(self.tolerance_min * (self.tolerance_max / self.tolerance_min) ** f)


@dataclass
class Plan:
    """Result of :func:`plan`.

    Attributes:
        status: one of :data:`STATUSES`.
        grasp: the grasp the path keeps (None when none was feasible).
        positions (n, 3) [m], quaternions (n, 4) (x, y, z, w), joints (n, 9) [rad]:
            the final path (optimised when the optimisation succeeded and passed
            re-verification, else the shortcut RRT path), start first; consecutive
            configurations differ by at most the joint step bound.
        raw_positions, raw_quaternions, raw_joints: the shortcut RRT path (empty
            when the optimisation from a straight line succeeded first).
        produced_by: one of :data:`PRODUCERS` (empty on failure).
        trajectory: the final path timed by TOPPRA (None when timing is off or failed, or the path
            does not move: ``stats["timing_status"]`` says why).
        raw_trajectory: the raw path timed the same way (when ``time_raw``, or when
            the final path is the raw one).
        cost: RRC cost of the path's last pose (of ``then``'s last pose for a regrasp plan).
        tolerance: goal region used.
        stats: grasps tried, nodes, pose checks, wall time per stage [s]; for ``start_infeasible``,
            ``start_violation`` names the workspace bounds and the start's values.
        via: for a regrasp plan, the pose on the floor the object is set down at; this plan's path ends
            ``via_lift`` above it. None otherwise.
        then: for a regrasp plan, the plan from ``via`` to the goal (with another grasp). None otherwise.
    """

    status: str
    grasp: Grasp | None = None
    positions: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    quaternions: np.ndarray = field(default_factory=lambda: np.empty((0, 4)))
    joints: np.ndarray = field(default_factory=lambda: np.empty((0, 9)))
    raw_positions: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    raw_quaternions: np.ndarray = field(default_factory=lambda: np.empty((0, 4)))
    raw_joints: np.ndarray = field(default_factory=lambda: np.empty((0, 9)))
    cost: float = math.inf
    tolerance: float = math.nan
    stats: dict = field(default_factory=dict)
    produced_by: str = ""
    trajectory: Trajectory | None = None
    raw_trajectory: Trajectory | None = None
    via: Pose | None = None
    then: Plan | None = None

    @property
    def found(self) -> bool:
        return self.status == "success"

    @property
    def poses(self) -> list[Pose]:
        return [Pose(p, q) for p, q in zip(self.positions, self.quaternions)]

    @property
    def length(self) -> float:
        """Path length in pose-distance units (:mod:`rrc_opt.traj.se3`)."""
        return path_length(self.positions, self.quaternions)

    def __repr__(self):
        via = "" if self.then is None else f", via={np.round(self.via.position, 4).tolist()}"
        return (
            f"Plan(status={self.status!r}, by={self.produced_by!r}, nodes={len(self.positions)}, cost={self.cost:.4f}, "
            f"tolerance={self.tolerance:.4f}{via}, time={self.stats.get('time_total', math.nan) * 1e3:.1f} ms)"
        )


class Planner:
    """Models and samplers for one object, built once and reused by :meth:`plan`."""

    def __init__(self, obj, robot: TriFinger | None = None):
        self.robot = robot or TriFinger.load()
        self.collision = CollisionModel(self.robot, obj)
        self.obj: ObjectSpec = self.collision.obj
        self._samplers: dict = {}
        self._optimizers: dict = {}

    def optimizer(self, options: OptOptions) -> TrajectoryOptimizer:
        o = self._optimizers.get(options)
        if o is None:
            o = self._optimizers[options] = TrajectoryOptimizer(self.robot, self.collision, options)
        return o

    def sampler(self, options: GraspOptions) -> GraspSampler:
        s = self._samplers.get(options)
        if s is None:
            s = self._samplers[options] = GraspSampler(self.robot, self.obj, options, self.collision)
        return s

    # ----------------------------------------------------------------- checks
    def object_ok(self, p, R, tol: float = 0.0) -> bool:
        """The object at (p, R) is inside the arena, on or above the floor (to ``tol`` [m] + 1 µm) and
        below the height limit."""
        return in_workspace(self.obj.corners, p, R, tol)

    def _goal_targets(self, goal: Goal, start: Pose) -> list:
        """Goal targets [(position (3,), quaternion (4,))], the preferred one first.

        Levels 1-3: the goal position at the start orientation. Level 4: the goal pose; for the
        cuboid, whose rotation about its long (y) axis is free, the goal turned about that axis in steps
        of ``SPIN_STEP``, nearest the start first (those that keep the object in the workspace)."""
        if goal.level != 4:
            return [(goal.pose.position.copy(), start.orientation.copy())]
        if not goal.obj.long_axis_cost:
            return [(goal.pose.position.copy(), goal.pose.orientation.copy())]
        # The spin about the long axis nearest the start, then the others in steps, nearest first.
        th = np.linspace(-np.pi, np.pi, 721)[:-1]
        cands = quat_multiply(goal.pose.orientation, axis_quat(_Y_AXIS, th))
        best = th[np.argmin(se3.rotation_angle(cands, start.orientation))]
        steps = np.arange(0.0, 2 * np.pi - 1e-9, SPIN_STEP)
        quats = quat_multiply(goal.pose.orientation, axis_quat(_Y_AXIS, best + steps))
        quats = quats[np.argsort(se3.rotation_angle(quats, start.orientation), kind="stable")]
        p = goal.pose.position
        out = [(p.copy(), q) for q in quats if self.object_ok(p, quat_to_matrix(q))]
        return out or [(p.copy(), quats[0])]

    def _pose_sampler(self, goal: Goal, start: Pose, target_q: np.ndarray):
        r_max = ARENA_RADIUS - float(np.min(self.obj.half_size))
        z_lo, z_hi = self.obj.min_height, MAX_HEIGHT
        q_start = start.orientation

        def sample(rng):
            r = r_max * math.sqrt(rng.random())
            th = rng.uniform(0, 2 * math.pi)
            p = np.array([r * math.cos(th), r * math.sin(th), rng.uniform(z_lo, z_hi)])
            if goal.level != 4:
                return p, q_start
            if rng.random() < 0.5:
                return p, se3.random_quaternions(rng, 1)[0]
            base = se3.slerp(q_start, target_q, rng.random())
            v = rng.normal(size=3)
            v *= rng.uniform(0, 0.3) / np.linalg.norm(v)
            return p, quat_multiply(quat_exp(v), base)

        return sample

    # ------------------------------------------------------------------- plan
    def plan(self, state: State, goal: Goal, options: PlanOptions | None = None) -> Plan:
        """Run the grasp-planning loop (see the module docstring)."""
        options = options or PlanOptions()
        if not isinstance(options, PlanOptions):
            raise InvalidInputError(f"options must be PlanOptions, got {type(options).__name__}")
        if not isinstance(state, State) or not isinstance(goal, Goal):
            raise InvalidInputError("plan needs a State and a Goal")
        if goal.obj != self.obj or state.obj != self.obj:
            raise InvalidInputError(f"this planner is for the {self.obj.name}; got state {state.obj.name}, goal {goal.obj.name}")
        t0 = time.perf_counter()
        deadline = t0 + options.budget
        rng = as_rng(options.seed)
        start = state.object_pose
        stats = {"grasps_tried": 0, "nodes": 0, "checks": 0, "time_grasp": 0.0, "time_rrt": 0.0, "time_shortcut": 0.0,
                 "time_opt": 0.0, "opt_runs": 0, "opt_iterations": 0, "opt_status": [], "opt_fallback": [],
                 "planner": options.rrt.planner, "mode": options.mode}

        def done(plan: Plan) -> Plan:
            if plan.found and options.timing is not None and plan.then is None:  # (a regrasp plan is timed)
                self._time(plan, options, stats)
            stats["time_total"] = time.perf_counter() - t0
            plan.stats = stats
            logger.info("plan: %r", plan)
            return plan

        # A measured object may sink into the floor by a little (soft contacts), or reach beyond the arena
        # radius by a little (the simulated wall is a polygon whose vertices lie outside that radius): plan
        # from it lifted out and moved in.
        repaired = repair_start(self.obj.corners, start)
        if repaired is not start:
            start = repaired
            state = State(state.q, state.dq, start, state.obj)
        violation = workspace_violation(self.obj.corners, start)
        if violation:
            stats["start_violation"] = violation
            return done(Plan("start_infeasible"))
        cost = goal_cost(goal)
        if cost(start.position, start.orientation) <= options.tolerance_min:
            P, Q = start.position[None].copy(), start.orientation[None].copy()
            return done(Plan("at_goal", None, P, Q, state.q[None].copy(), cost=cost(P[0], Q[0]),
                             tolerance=options.tolerance_min))
        targets = self._goal_targets(goal, start)
        samplers = {}
        sampler = self.sampler(options.grasp)
        kind = "position" if goal.level != 4 else ("long_axis" if goal.obj.long_axis_cost else "orientation")
        best = None  # (grasp, target, checker, tolerance, RRTResult) of the path that came nearest the goal
        stopped_early, tol_next = False, math.nan

        def finish(grasp, target, checker, res, tol) -> Plan:
            """A successful plan from an RRT path: shortcut (while budget is left) and optimised (unless
            ``rrt_only`` or too little budget is left)."""
            nonlocal deadline
            P, Q, J = res.positions, res.quaternions, res.joints
            if time.perf_counter() < deadline:
                ts = time.perf_counter()
                n0 = checker.checks
                P, Q, J = shortcut(checker, P, Q, J, options.rrt.n_shortcuts, rng)
                stats["time_shortcut"] += time.perf_counter() - ts
                stats["checks"] += checker.checks - n0
            plan = Plan("success", grasp, P, Q, J, P, Q, J, cost(P[-1], Q[-1]), tol, produced_by="rrt")
            if options.mode != "rrt_only" and deadline - time.perf_counter() < options.optimize.max_time:
                stats["opt_fallback"].append("skipped: budget")
            elif options.mode != "rrt_only":
                n = self.optimizer(options.optimize).n_knots(path_length(P, Q))
                deadline += self._build(n, options, stats)
                Po, Qo, Jo = self._optimise(sampler, grasp, resample(P, Q, J, n), target, kind, tol, cost, options, stats)
                if Po is not None:
                    plan.positions, plan.quaternions, plan.joints = Po, Qo, Jo
                    plan.cost, plan.produced_by = cost(Po[-1], Qo[-1]), "rrt+opt"
            return plan

        if options.regrasp == "always":
            plan = self._regrasp(state, goal, options, deadline, stats)
            if plan is not None:
                return done(plan)
        attempt = -1
        for grasp, t_index in self._grasps(sampler, state, targets, options, t0, stats):
            if grasp is None:  # the goal-holding grasps are used up
                if options.regrasp == "auto" and stats.get("grasps_sampled", 0) == 0:
                    plan = self._regrasp(state, goal, options, deadline, stats)
                    if plan is not None:
                        return done(plan)
                continue
            attempt += 1
            if attempt >= options.max_attempts or time.perf_counter() >= deadline:
                break
            tol = options.tolerance(attempt)
            if best is not None and best[4].cost <= tol:
                stopped_early, tol_next = True, tol  # the nearest path so far ends inside this goal region
                break
            stats["grasps_tried"] += 1
            target = targets[t_index]
            if t_index not in samplers:
                samplers[t_index] = self._pose_sampler(goal, start, target[1])
            sample_pose = samplers[t_index]
            realise = self._realiser(sampler, grasp)
            checker = PoseChecker(realise, options.rrt.max_joint_step, options.rrt.edge_resolution,
                                  pinch_turn_check(grasp))
            opt_time = deadline - time.perf_counter() >= options.optimize.max_time
            if options.mode == "opt_first" and opt_time:
                guess = self._straight_guess(sampler, grasp, start, target, options)
                deadline += self._build(len(guess[0]), options, stats)
                P, Q, J = self._optimise(sampler, grasp, guess, target, kind, tol, cost, options, stats)
                if P is not None:
                    return done(Plan("success", grasp, P, Q, J, cost=cost(P[-1], Q[-1]), tolerance=tol, produced_by="opt"))
            tr = time.perf_counter()
            # The goal tree's root: the grasp held at the goal target (IK seeded from the grasp).
            j_goal = realise(*target, grasp.q) if options.rrt.planner == "birrt" else None
            res = plan_rrt(checker, (start.position, start.orientation, grasp.q), target, cost, tol, sample_pose,
                           rng, options.rrt, deadline, goal_joints=j_goal)
            stats["time_rrt"] += time.perf_counter() - tr
            stats["nodes"] += res.nodes
            stats["checks"] += res.checks
            if res.found:
                return done(finish(grasp, target, checker, res, tol))
            if best is None or res.cost < best[4].cost:
                best = (grasp, target, checker, tol, res)
        if best is None:
            status = "budget_exceeded" if time.perf_counter() >= deadline else "no_feasible_grasp"
            return done(Plan(status))
        grasp, target, checker, tol_used, res = best
        # The path that came nearest the goal, accepted when it ends inside the goal region the loop has
        # grown to: that of the next attempt, or at the end of the budget or the grasps the largest one.
        tol = tol_next if stopped_early else options.tolerance_max
        if res.cost <= tol:
            return done(finish(grasp, target, checker, res, tol))
        plan = Plan("goal_not_reached", grasp, res.positions, res.quaternions, res.joints,
                    res.positions, res.quaternions, res.joints, res.cost, tol_used)
        if time.perf_counter() >= deadline:
            plan.status = "budget_exceeded"
        return done(plan)

    def _regrasp(self, state: State, goal: Goal, options: PlanOptions, deadline: float, stats: dict) -> Plan | None:
        """A regrasp plan (see :attr:`PlanOptions.regrasp`), or None when none is found in time.

        For each of ``via_fractions`` in turn: plan the object from the start to ``via_lift`` above the
        via point on the floor (start orientation), then from the pose set down there to the goal, with
        grasps that hold at both. The second plan counts only when it reaches its goal region by search,
        not by the largest region."""
        start = state.object_pose
        lowest = -float(np.min((self.obj.corners @ start.rotation.T)[:, 2]))
        fractions = options.via_fractions
        for i, f in enumerate(fractions):
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                return None
            # Half of what is left for each via pose in turn ("auto": the search for a single grasp goes on
            # after the last one); all of it for the last one of "always".
            share = remaining if (options.regrasp == "always" and i == len(fractions) - 1) else remaining / 2
            xy = start.position[:2] + f * (goal.pose.position[:2] - start.position[:2])
            lifted = Pose([xy[0], xy[1], lowest + options.via_lift], start.orientation)
            if not self.object_ok(lifted.position, lifted.rotation):
                continue
            sub = dataclasses.replace(options, regrasp="never", seed=options.seed + 101 * (i + 1))
            first = self.plan(state, Goal(lifted, 3, self.obj), dataclasses.replace(sub, budget=0.3 * share))
            if (not first.found or first.tolerance >= options.tolerance_max
                    or (options.timing is not None and first.trajectory is None)):
                continue
            end, q_end = first.positions[-1], first.quaternions[-1]
            low = -float(np.min((self.obj.corners @ quat_to_matrix(q_end).T)[:, 2]))
            via = Pose([end[0], end[1], low], q_end)
            rest = max(share - first.stats["time_total"], 1e-3)
            # Only grasps that hold at the via pose and at the goal: others would not reach the goal region.
            then = self.plan(State(state.q, np.zeros(9), via, self.obj), goal,
                             dataclasses.replace(sub, budget=rest, grasp_share=1.0, regrasp_after=1.0))
            stats["regrasp_tries"] = stats.get("regrasp_tries", 0) + 1
            if then.found and then.tolerance < options.tolerance_max:
                stats["regrasp"] = {"fraction": f, "first_goal": lifted.position, "first_cost": first.cost,
                                    "first_tolerance": first.tolerance, "first": first.stats, "then": then.stats}
                first.via, first.then = via, then
                first.cost, first.tolerance = then.cost, then.tolerance
                for key in ("grasps_tried", "nodes", "checks"):
                    stats[key] += first.stats.get(key, 0) + then.stats.get(key, 0)
                return first
        return None

    def _time(self, plan: Plan, options: PlanOptions, stats: dict) -> None:
        """Timing stage: time the final path (and the raw one when asked).

        The timed path is a spline through the waypoints; where its fingertips stray more than
        ``MAX_CONTACT_DRIFT`` from the contacts between waypoints, midpoints held by IK are inserted
        (at most ``_DENSIFY_ROUNDS`` times) and the path is timed again."""
        t = time.perf_counter()
        P, Q, J = plan.positions, plan.quaternions, plan.joints
        if np.max(np.abs(J - J[0])) <= DUPLICATE_TOLERANCE:  # the start lay inside the goal region
            stats["timing_status"] = "no_motion"
            stats["time_timing"] = time.perf_counter() - t
            return
        for rounds in range(_DENSIFY_ROUNDS + 1):
            res = time_parametrize(J, P, Q, self.robot, options.timing)
            if not res.ok:
                break
            drift = self.spline_drift(res.trajectory, plan.grasp)
            stats["timing_drift"] = drift
            if drift <= MAX_CONTACT_DRIFT or rounds == _DENSIFY_ROUNDS:
                break
            P, Q, J = self._densify(plan.grasp, P, Q, J, options.grasp)
        if len(P) != len(plan.positions):
            stats["timing_densified"] = len(P) - len(plan.positions)
            if plan.produced_by == "rrt":
                plan.raw_positions, plan.raw_quaternions, plan.raw_joints = P, Q, J
            plan.positions, plan.quaternions, plan.joints = P, Q, J
        stats["timing_status"] = res.status
        plan.trajectory = res.trajectory if res.ok else None
        if plan.produced_by == "rrt":
            plan.raw_trajectory = plan.trajectory
        elif options.time_raw and len(plan.raw_joints) >= 2:
            raw = time_parametrize(plan.raw_joints, plan.raw_positions, plan.raw_quaternions, self.robot, options.timing)
            plan.raw_trajectory = raw.trajectory if raw.ok else None
            stats["raw_timing_status"] = raw.status
        stats["time_timing"] = time.perf_counter() - t

    def spline_drift(self, traj: Trajectory, grasp: Grasp) -> float:
        """Largest distance [m] of an active fingertip from its contact on ``traj`` at a quarter, half and
        three quarters of every waypoint interval (where the splines stray most)."""
        tw = np.unique(traj.waypoint_times)
        ts = (tw[:-1, None] + np.diff(tw)[:, None] * np.array([0.25, 0.5, 0.75])).ravel()
        tips = self.robot.fingertip_positions_batch(traj.q(ts))
        pos, quat = traj.object_pose(ts)
        R = Rotation.from_quat(quat).as_matrix()
        local = grasp.points - grasp.normals * grasp.tip_radius
        targets = np.einsum("mij,kj->mki", R, local) + pos[:, None, :]
        return float(np.max(np.linalg.norm(tips[:, grasp.active] - targets[:, grasp.active], axis=2)))

    def _densify(self, grasp: Grasp, P, Q, J, grasp_options: GraspOptions):
        """The path with a midpoint inserted in every interval: the interpolated pose, held by IK seeded from
        the mean of the neighbours' joints (the mean itself where IK or the collision check fails there, or
        where IK lands farther from the mean than half the neighbours' joint distance + 0.05 rad)."""
        sampler = self.sampler(grasp_options)
        Pm, Qm = [], []
        for i in range(len(P) - 1):
            a, b = se3.interpolate(P[i], Q[i], P[i + 1], Q[i + 1], [0.5])
            Pm.append(a[0])
            Qm.append(b[0])
        Jm = []
        for i, (p, q) in enumerate(zip(Pm, Qm)):
            seed = 0.5 * (J[i] + J[i + 1])
            j = sampler.realise(grasp, Pose(p, q), seed)
            near = 0.5 * float(np.max(np.abs(J[i + 1] - J[i]))) + 0.05  # on the same IK branch as the chord
            Jm.append(seed if j is None or np.max(np.abs(j - seed)) > near else j)
        n = len(P)
        out = [np.empty((2 * n - 1, d)) for d in (3, 4, 9)]
        for X, A, M in zip(out, (P, Q, J), (Pm, Qm, Jm)):
            X[0::2], X[1::2] = A, np.array(M)
        return tuple(out)

    # ----------------------------------------------------------- optimisation
    def prepare(self, options: PlanOptions | None = None) -> None:
        """Build the trajectory-optimisation problems ahead (a one-time cost of a few seconds that
        :meth:`plan` otherwise pays on first use, outside its budget)."""
        self.optimizer((options or PlanOptions()).optimize).prepare()

    def _build(self, n: int, options: PlanOptions, stats: dict) -> float:
        """Build the ``n``-knot problem if needed; its build time [s] (not counted in the budget)."""
        opt = self.optimizer(options.optimize)
        if opt.is_built(n):
            return 0.0
        t = time.perf_counter()
        opt.problem(n)
        dt = time.perf_counter() - t
        stats["time_build"] = stats.get("time_build", 0.0) + dt
        return dt

    def _straight_guess(self, sampler: GraspSampler, grasp: Grasp, start: Pose, target, options: PlanOptions):
        """Knots on the straight line (slerp in rotation) from the start to the goal target, joints by IK
        seeded along the line (an unreachable knot repeats the previous configuration)."""
        opt = self.optimizer(options.optimize)
        n = opt.n_knots(se3.distance(start.position, start.orientation, *target))
        P, Q = se3.interpolate(start.position, start.orientation, target[0], target[1], np.linspace(0.0, 1.0, n))
        J = np.empty((n, 9))
        J[0] = grasp.q
        for i in range(1, n):
            tips = grasp.tip_targets(Pose(P[i], Q[i]))
            J[i] = self.robot.ik(tips, seed=J[i - 1], active=grasp.active).q
        return P, Q, J

    def _optimise(self, sampler, grasp, guess, target, kind, tol, cost, options, stats):
        """Optimise ``guess``; the result only when it converged, ends within ``tol`` and passes re-verification."""
        opt = self.optimizer(options.optimize)
        # Goal region in position and angle such that the RRC cost stays within tol (see PlanOptions).
        eps_p = tol / _POSITION_COST_GAIN
        eps_a = tol * math.pi
        res = opt.solve(guess, grasp.points - grasp.normals * grasp.tip_radius, grasp.active, target, kind, eps_p, eps_a)
        stats["time_opt"] += res.solve_time
        stats["opt_runs"] += 1
        stats["opt_iterations"] += res.iterations
        stats["opt_status"].append(res.status)
        if not res.ok:
            stats["opt_fallback"].append(f"solver: {res.status}")
            return None, None, None
        P, Q, J = res.positions, res.quaternions, res.joints
        if cost(P[-1], Q[-1]) > tol + 1e-9:
            stats["opt_fallback"].append("end outside the goal region")
            return None, None, None
        reason = self.verify_path(sampler, grasp, P, Q, J, options.optimize.max_joint_step)
        if reason:
            stats["opt_fallback"].append(f"re-verification: {reason}")
            logger.info("optimised path failed re-verification (%s); keeping the RRT path", reason)
            return None, None, None
        return P, Q, J

    def verify_path(self, sampler: GraspSampler, grasp: Grasp, P, Q, J, max_step: float, substeps: int = 4,
                    max_drift: float = 1e-3) -> str:
        """Check a path with Coal: "" when every knot holds the grasp collision-free (floor, arena,
        fingers), the linear joint interpolation between knots keeps the contacts within ``max_drift``
        [m] and collision-free, and a two-finger grasp turns the object only about axes it can drive
        (:func:`pinch_turn_check`); else the reason."""
        allowed = sampler.allowed_pairs(grasp.active)
        act = grasp.active
        zmin = sampler.tip_radius - sampler.options.floor_tolerance
        if np.any(np.abs(np.diff(J, axis=0)) > max_step + 1e-9):
            return "joint step"
        if np.any(self.robot.lower - 1e-9 > J) or np.any(self.robot.upper + 1e-9 < J):
            return "joint limits"
        turn_ok = pinch_turn_check(grasp)
        if turn_ok is not None and not all(turn_ok(Q[i], Q[i + 1]) for i in range(len(Q) - 1)):
            return "turn about the contact line"
        for i in range(len(P)):
            for t in (np.arange(substeps) / substeps if i + 1 < len(P) else (0.0,)):
                if t == 0.0:
                    p, q, j = P[i], Q[i], J[i]
                else:
                    Pi, Qi = se3.interpolate(P[i], Q[i], P[i + 1], Q[i + 1], [t])
                    p, q, j = Pi[0], Qi[0], (1 - t) * J[i] + t * J[i + 1]
                pose = Pose(p, q)
                # Between knots the object may dip by the interpolation's chord error (< 1 mm).
                if not self.object_ok(p, pose.rotation, 0.0 if t == 0.0 else 1e-3):
                    return "object outside the workspace"
                targets = grasp.tip_targets(pose)
                tips = self.robot.fingertip_positions(j)
                if np.max(np.linalg.norm(tips[act] - targets[act], axis=1)) > max_drift:
                    return "contact drift"
                if np.any(tips[act, 2] < zmin):
                    return "fingertip below the floor"
                if self.collision.in_collision(j, pose, allowed=allowed):
                    pairs = self.collision.colliding_pairs(j, pose, allowed=allowed)
                    return f"collision {pairs} at knot {i + t:.2f}"
        return ""

    def _grasps(self, sampler: GraspSampler, state: State, targets, options: PlanOptions, t0: float, stats: dict):
        """``(grasp, target index)`` pairs to try, in order: grasps that also hold the object at a goal
        target, found within ``grasp_share`` of the budget, then grasps at the start alone (with the first
        target). ``(None, -1)`` comes once, after ``regrasp_after`` of the budget without a grasp or at
        the end of the goal-holding search, whichever is first. The goal-holding search takes one batch of
        contact sets at a time (each batch in score order): every other batch for the first target, the
        others for the alternative targets in turn."""
        rng = as_rng(options.seed + 1)
        ok = [i for i, t in enumerate(targets) if self.object_ok(t[0], quat_to_matrix(t[1]))]
        pause = True  # (None, -1) is still to come
        for indices, share in ((ok, options.grasp_share), ([None], 1.0)):
            budget = t0 + share * options.budget - time.perf_counter()
            if budget <= 0 or not indices:
                if pause:
                    pause = False
                    yield None, -1
                continue
            streams = {i: sampler.batches(state.object_pose, state.q, rng, budget,
                                          None if i is None else Pose(*targets[i])) for i in indices}
            others = indices[1:]
            turn = 0
            while streams:
                if pause and time.perf_counter() > t0 + options.regrasp_after * options.budget:
                    pause = False
                    yield None, -1
                live = [i for i in others if i in streams]
                if indices[0] in streams and (turn % 2 == 0 or not live):
                    i = indices[0]
                elif live:
                    i = live[(turn // 2) % len(live)]
                else:
                    break
                turn += 1
                tg = time.perf_counter()
                batch = next(streams[i], None)
                if batch is None:
                    del streams[i]
                    continue
                while True:
                    grasp = next(batch, None)
                    stats["time_grasp"] += time.perf_counter() - tg
                    if grasp is None:
                        break
                    stats["grasps_sampled"] = stats.get("grasps_sampled", 0) + 1
                    pause = False
                    yield grasp, (0 if i is None else i)
                    tg = time.perf_counter()
            if pause:
                pause = False
                yield None, -1

    def _realiser(self, sampler: GraspSampler, grasp: Grasp):
        def realise(p, q, seed):
            R = quat_to_matrix(q)
            if not self.object_ok(p, R):
                return None
            return sampler.realise(grasp, Pose(p, q), seed)

        return realise


# max over directions of the RRC position cost per metre of position error: sqrt(1/0.39^2 + 1/0.1^2) / 2
_POSITION_COST_GAIN = math.hypot(1 / (2 * ARENA_RADIUS), 1 / MAX_HEIGHT) / 2

_Y_AXIS = np.array([0.0, 1.0, 0.0])

MAX_CONTACT_DRIFT = 1e-3
"""Largest fingertip distance [m] from its contact on a timed trajectory before the path is densified."""
_DENSIFY_ROUNDS = 2

SPIN_STEP = math.radians(30.0)
"""Step [rad] of the cuboid's level-4 goal targets about its long axis (see ``Planner._goal_targets``)."""

_PLANNER_CACHE: dict = {}


def planner_for(obj) -> Planner:
    """The process-wide :class:`Planner` of ``obj`` (an :class:`~rrc_opt.ObjectSpec` or its name), built on first use."""
    from ..model.objects import get_object

    obj = get_object(obj)
    planner = _PLANNER_CACHE.get(obj)
    if planner is None:
        planner = _PLANNER_CACHE[obj] = Planner(obj)
    return planner


def plan(state: State, goal: Goal, *, options: PlanOptions | None = None) -> Plan:
    """Plan a grasp and a path of object poses from ``state`` to ``goal`` (models cached per object)."""
    if not isinstance(goal, Goal):
        raise InvalidInputError(f"goal must be a Goal, got {type(goal).__name__}")
    return planner_for(goal.obj).plan(state, goal, options)
