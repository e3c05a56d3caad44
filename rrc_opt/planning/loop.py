"""The grasp-planning loop: grasps in score order, an optimised path or an RRT over object poses for each.

``plan(state, goal)`` samples grasps of the object at its current pose
(:class:`~rrc_opt.grasp.sampler.GraspSampler`, in the order of :mod:`~rrc_opt.planning.schedule`), and for
each tries to reach the goal: in mode ``opt_first`` by a trajectory optimisation from a straight line
first; by a search for a path of object poses along which that grasp stays feasible
(:func:`~rrc_opt.traj.rrt.plan_rrt`) when that fails. The goal region grows with each grasp tried,
geometrically from ``tolerance_min`` to ``tolerance_max`` (in RRC cost units) over ``max_attempts``
grasps, as in the RRC 2020 system. The first RRT path found is shortcut, optimised (modes other than
``rrt_only``), timed (:mod:`~rrc_opt.planning.timing_stage`) and returned; when the budget or the grasps
run out first, the path that came nearest the goal is returned as found when its end lies within
``tolerance_max`` (or, earlier, within the goal region of the next attempt).

When no grasp that holds the object at the goal too turns up early (``PlanOptions.regrasp_after``), a
regrasp is planned (:mod:`~rrc_opt.planning.regrasp`).

Two point contacts cannot turn the object about the line through them (they exert no torque about it):
the path of a two-finger grasp turns the object only about axes nearly perpendicular to that line
(:func:`~rrc_opt.grasp.grasp.pinch_turn_check`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .._checks import as_rng, instance
from ..clock import Clock, WallClock, make_clock
from ..errors import InvalidInputError
from ..geometry import Pose, distance, interpolate, path_length, quat_to_matrix, rotation_angle
from ..grasp.grasp import Grasp, pinch_turn_check
from ..grasp.sampler import GraspOptions, GraspSampler
from ..model.collision import CollisionModel
from ..model.objects import ObjectSpec, get_object
from ..model.trifinger import TriFinger
from ..task import Goal, State, goal_cost, resting_faces
from ..traj.optimize import GoalKind, OptOptions, TrajectoryOptimizer, resample
from ..traj.rrt import PoseChecker, RRTResult, plan_rrt, shortcut
from ..workspace import ARENA_RADIUS, MAX_HEIGHT, in_workspace, repair_start, workspace_violation
from .alignment import resting_orientation
from .options import PlanOptions
from .regrasp import plan_regrasp
from .result import Plan, PlanStats
from .roadmap import Roadmap, Segment
from .schedule import Candidate, grasp_schedule
from .targets import Target, goal_targets, pose_sampler
from .timing_stage import time_plan
from .verify import verify_path

__all__ = ["Planner", "plan", "planner_for"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]
Path = tuple[Array, Array, Array]
"""Positions (n, 3) [m], quaternions (n, 4), joints (n, 9) [rad]."""

# max over directions of the RRC position cost per metre of position error: sqrt(1/0.39^2 + 1/0.1^2) / 2
_POSITION_COST_GAIN = math.hypot(1 / (2 * ARENA_RADIUS), 1 / MAX_HEIGHT) / 2
_REST_ALIGNED = math.radians(5.0)
"""A start turned less than this [rad] from the resting orientation nearest the goal's (for an object whose
cost compares only its long axis: whose long axis is that close to that orientation's) is aligned: the
roadmap is not searched from there."""


class Planner:
    """Models, samplers and optimisers for one object, built once and reused by :meth:`plan`.

    Args:
        obj: ``"cube"``, ``"cuboid"`` or an :class:`~rrc_opt.ObjectSpec`.
        robot: the :class:`~rrc_opt.TriFinger` (loaded when None).
    """

    def __init__(self, obj: ObjectSpec | str, robot: TriFinger | None = None, roadmap: Roadmap | None = None) -> None:
        self.robot = TriFinger.load() if robot is None else instance(robot, "robot", TriFinger)
        self.collision = CollisionModel(self.robot, obj)
        self.obj: ObjectSpec = self.collision.obj
        self._samplers: dict[GraspOptions, GraspSampler] = {}
        self._optimizers: dict[tuple[OptOptions, bool], TrajectoryOptimizer] = {}
        self.roadmap: Roadmap | None = None
        self._roadmap_grasps: list[Grasp] = []
        self.use_roadmap(roadmap)

    def use_roadmap(self, roadmap: Roadmap | None) -> None:
        """Plan with ``roadmap`` first (:mod:`~rrc_opt.planning.roadmap`; where it finds no path, the loop
        goes on as without it), or without one (None)."""
        instance(roadmap, "roadmap", Roadmap, allow_none=True)
        if roadmap is not None and roadmap.obj != self.obj.name:
            raise InvalidInputError(f"this planner is for the {self.obj.name}; got a roadmap of the {roadmap.obj}")
        self.roadmap = roadmap
        self._roadmap_grasps = [] if roadmap is None else roadmap.grasps(self.obj, self.collision.tip_radius)

    def optimizer(self, options: OptOptions, wall_limit: bool = False) -> TrajectoryOptimizer:
        """The trajectory optimiser for ``options`` (built on first use); ``wall_limit``: IPOPT stops at
        ``options.max_time`` of wall time (for a planner on the wall clock)."""
        key = (options, bool(wall_limit))
        o = self._optimizers.get(key)
        if o is None:
            o = self._optimizers[key] = TrajectoryOptimizer(self.robot, self.collision, options, wall_limit)
        return o

    def sampler(self, options: GraspOptions) -> GraspSampler:
        """The grasp sampler for ``options`` (built on first use)."""
        s = self._samplers.get(options)
        if s is None:
            s = self._samplers[options] = GraspSampler(self.robot, self.obj, options, self.collision)
        return s

    def prepare(self, options: PlanOptions | None = None) -> None:
        """Build the trajectory-optimisation problems ahead (a one-time cost of a few seconds that
        :meth:`plan` otherwise pays on first use, outside its budget)."""
        o = PlanOptions() if options is None else instance(options, "options", PlanOptions)
        self.optimizer(o.optimize, o.clock == "wall").prepare()

    def plan(self, state: State, goal: Goal, *, options: PlanOptions | None = None, clock: Clock | None = None) -> Plan:
        """Run the grasp-planning loop (see the module docstring) from ``state`` to ``goal``.

        Args:
            state: the start; its object must be this planner's.
            goal: the goal; its object must be this planner's.
            options: :class:`~rrc_opt.planning.PlanOptions` (defaults when None).
            clock: the clock to run the budget on and charge the work to (default: a new one of
                ``options.clock``); a caller that plans in parts passes its own.
        """
        options = PlanOptions() if options is None else instance(options, "options", PlanOptions)
        instance(state, "state", State)
        instance(goal, "goal", Goal)
        instance(clock, "clock", Clock, allow_none=True)  # type: ignore[type-abstract]  # a runtime-checkable protocol
        if goal.obj != self.obj or state.obj != self.obj:
            raise InvalidInputError(f"this planner is for the {self.obj.name}; got a state of the "
                                    f"{state.obj.name} and a goal for the {goal.obj.name}")
        return _Run(self, state, goal, options, clock).run()

    def verify_path(self, sampler: GraspSampler, grasp: Grasp, P: Array, Q: Array, J: Array, max_step: float,
                    substeps: int = 4, max_drift: float = 1e-3) -> str:
        """:func:`~rrc_opt.planning.verify.verify_path` with this planner's models."""
        return verify_path(self.robot, self.collision, sampler, grasp, P, Q, J, max_step, substeps, max_drift)

    def straight_guess(self, grasp: Grasp, start: Pose, target: Target, options: OptOptions) -> Path:
        """Knots on the straight line (slerp in rotation) from the start to the goal target, joints by IK
        seeded along the line (an unreachable knot repeats the previous configuration)."""
        n = self.optimizer(options).n_knots(distance(start.position, start.orientation, *target))
        P, Q = interpolate(start.position, start.orientation, target[0], target[1], np.linspace(0.0, 1.0, n))
        J = np.empty((n, 9))
        J[0] = grasp.q
        for i in range(1, n):
            tips = grasp.tip_targets(Pose(P[i], Q[i]))
            J[i] = self.robot.ik(tips, seed=J[i - 1], active=grasp.active).q
        return P, Q, J


@dataclass
class _Attempt:
    """The RRT search of one grasp."""

    grasp: Grasp
    target: Target
    checker: PoseChecker
    tolerance: float
    result: RRTResult


class _Run:
    """One run of the planning loop: the problem, the deadline and the statistics."""

    def __init__(self, planner: Planner, state: State, goal: Goal, options: PlanOptions,
                 clock: Clock | None = None) -> None:
        self.planner, self.goal, self.o = planner, goal, options
        self.clock: Clock = make_clock(options.clock) if clock is None else clock
        self.wall_clock = isinstance(self.clock, WallClock)
        self.wall0 = time.perf_counter()
        self.counts0 = dict(self.clock.counts)
        t_start = self.clock.now()
        self.clock.charge("plan")
        self.t0 = self.clock.now()
        self.setup = self.t0 - t_start  # the fixed cost of a run on its clock (outside its budget)
        self.deadline = self.t0 + options.budget  # on the wall clock, extended by the (uncharged) builds
        self.rng = as_rng(options.seed)
        self.stats = PlanStats(planner=options.rrt.planner, mode=options.mode)
        self.sampler = planner.sampler(options.grasp)
        if clock is None:  # a new plan (not a part of one): nothing carried over from earlier plans
            self.sampler.reset()
        self.cost = goal_cost(goal)
        self.kind: GoalKind = "position" if goal.level != 4 else (
            "long_axis" if goal.obj.long_axis_cost else "orientation")
        # A measured object may sink into the floor by a little (soft contacts), or reach beyond the arena
        # radius by a little (the simulated wall is a polygon whose vertices lie outside that radius): plan
        # from it lifted out and moved in.
        start = repair_start(planner.obj.corners, state.object_pose)
        self.state = state if start is state.object_pose else State(state.q, state.dq, start, state.obj)
        self.start = start

    def left(self) -> float:
        """Budget left [s]."""
        return self.deadline - self.clock.now()

    def done(self, plan: Plan) -> Plan:
        """Time a found plan (a regrasp plan's parts are timed already) and finish the statistics."""
        if plan.found and self.o.timing is not None and plan.follow_up is None:
            plan = time_plan(self.planner.robot, self.sampler, plan, self.o.timing, self.o.time_raw, self.stats,
                             self.clock)
        stats = self.stats
        stats.time_total = time.perf_counter() - self.wall0
        stats.work_time = self.clock.now() - self.t0 - (stats.time_build if self.wall_clock else 0.0)
        stats.work = {k: v - self.counts0.get(k, 0.0) for k, v in self.clock.counts.items()
                      if v != self.counts0.get(k, 0.0)}
        if plan.stats is not self.stats:
            plan = dataclasses.replace(plan, stats=self.stats)
        logger.info("plan: %r", plan)
        return plan

    def run(self) -> Plan:
        o, stats = self.o, self.stats
        violation = workspace_violation(self.planner.obj.corners, self.start)
        if violation:
            stats.start_violation = violation
            return self.done(Plan("start_infeasible", stats=stats))
        start = self.start
        if self.cost(start.position, start.orientation) <= o.tolerance_min:
            P, Q = start.position[None].copy(), start.orientation[None].copy()
            return self.done(Plan("at_goal", None, P, Q, self.state.q[None].copy(), cost=self.cost(P[0], Q[0]),
                                  tolerance=o.tolerance_min, stats=stats))
        if o.regrasp == "always":
            regrasp = self.regrasp()
            if regrasp is not None:
                return self.done(regrasp)
        targets = goal_targets(self.goal, start)
        if o.roadmap and self.planner.roadmap is not None:
            plan = self.roadmap_plan(targets)
            if plan is not None:
                return self.done(plan)
        best: _Attempt | None = None  # the search whose path came nearest the goal
        stopped_early, tol_next = False, math.nan
        attempt = -1
        for item in grasp_schedule(self.sampler, self.state, targets, o, self.clock, self.t0, stats):
            if not isinstance(item, Candidate):  # the goal-holding grasps are used up
                if o.regrasp == "auto" and stats.grasps_sampled == 0:
                    regrasp = self.regrasp()
                    if regrasp is not None:
                        return self.done(regrasp)
                continue
            attempt += 1
            if attempt >= o.max_attempts or self.left() <= 0:
                break
            tol = o.tolerance(attempt)
            if best is not None and best.result.cost <= tol:
                stopped_early, tol_next = True, tol  # the nearest path so far ends inside this goal region
                break
            if stats.first_grasp is None and item.grasp.q is not None:
                stats.first_grasp, stats.first_grasp_time = item.grasp, self.clock.now() - self.t0
            stats.grasps_tried += 1
            plan, search = self.try_grasp(item.grasp, targets[item.target], tol)
            if plan is not None:
                return self.done(plan)
            if search is not None and (best is None or search.result.cost < best.result.cost):
                best = search
        if best is None:
            return self.done(Plan("budget_exceeded" if self.left() <= 0 else "no_feasible_grasp", stats=stats))
        # The path that came nearest the goal, accepted when it ends inside the goal region the loop has
        # grown to: that of the next attempt, or at the end of the budget or the grasps the largest one.
        tol = tol_next if stopped_early else o.tolerance_max
        if best.result.cost <= tol:
            return self.done(self.finish(best, tol))
        r = best.result
        return self.done(Plan("budget_exceeded" if self.left() <= 0 else "goal_not_reached", best.grasp,
                              r.positions, r.quaternions, r.joints, r.positions, r.quaternions, r.joints, r.cost,
                              best.tolerance, stats=stats))

    def try_grasp(self, grasp: Grasp, target: Target, tol: float) -> tuple[Plan | None, _Attempt | None]:
        """A plan with ``grasp`` (optimised from a straight line, or by RRT), or the RRT search that failed."""
        o, stats, start = self.o, self.stats, self.start
        if grasp.q is None:  # not realised: nothing holds it at the start
            return None, None
        realise = self.realiser(grasp)
        checker = PoseChecker(realise, o.rrt.max_joint_step, o.rrt.edge_resolution, pinch_turn_check(grasp),
                              self.clock)
        if o.mode == "opt_first" and self.left() >= o.optimize.max_time:
            guess = self.planner.straight_guess(grasp, start, target, o.optimize)
            self.clock.charge("ik_point", 3 * (len(guess[0]) - 1))
            self.build(len(guess[0]))
            path = self.optimise(grasp, guess, target, tol)
            if path is not None:
                P, Q, J = path
                return Plan("success", grasp, P, Q, J, cost=self.cost(P[-1], Q[-1]), tolerance=tol, produced_by="opt",
                            stats=stats), None
        tr = time.perf_counter()
        # The goal tree's root: the grasp held at the goal target (IK seeded from the grasp).
        j_goal = realise(target[0], target[1], grasp.q) if o.rrt.planner == "birrt" else None
        res = plan_rrt(checker, (start.position, start.orientation, grasp.q), target, self.cost, tol,
                       pose_sampler(self.planner.obj, self.goal.level, start, target[1]), self.rng, o.rrt,
                       self.deadline, goal_joints=j_goal)
        stats.time_rrt += time.perf_counter() - tr
        stats.nodes += res.nodes
        stats.checks += res.checks
        search = _Attempt(grasp, target, checker, tol, res)
        if res.found:
            return self.finish(search, tol), None
        return None, search

    def roadmap_plan(self, targets: list[Target]) -> Plan | None:
        """A plan from the planner's roadmap (:meth:`~rrc_opt.planning.roadmap.Roadmap.query`), or None.

        Only at level 4 from a start that is not resting in the orientation nearest the goal's
        (:func:`~rrc_opt.planning.alignment.resting_orientation`): from there the loop's own search does
        better. A path straight to a goal target ends like an RRT path (:meth:`finish`). Failing that, a
        path to the start's place on the floor in that resting orientation, and from there a plan of the
        loop without the roadmap. Each segment is shortcut (``shortcuts`` attempts of the roadmap's
        options), each that ends set down timed."""
        rm, o, stats = self.planner.roadmap, self.o, self.stats
        assert rm is not None
        grasps = self.planner._roadmap_grasps
        realisers = [self.realiser(g) for g in grasps]
        checkers: dict[int, PoseChecker] = {}

        def realise(g: int, p: Array, q: Array, seed: Array) -> Array | None:
            self.clock.charge("pose_check")
            return realisers[g](p, q, seed)

        def checker(g: int) -> PoseChecker:
            if g not in checkers:
                checkers[g] = PoseChecker(realisers[g], o.rrt.max_joint_step, o.rrt.edge_resolution,
                                          pinch_turn_check(grasps[g]), self.clock)
            return checkers[g]

        def query(goals: list[Target]) -> list[Segment] | None:
            tr = time.perf_counter()
            self.clock.charge("rrt_node", rm.n_nodes)  # (the nearest-node scans and the graph search)
            found = rm.query(self.start, self.state.q, goals, grasps, realise, checker)
            stats.time_rrt += time.perf_counter() - tr
            return found

        if self.goal.level != 4:
            return None
        start, obj = self.start, self.planner.obj
        rest = resting_orientation(self.goal.pose.orientation, obj)
        if obj.long_axis_cost:  # (the cost does not see a spin about the long axis)
            off = math.acos(max(-1.0, min(1.0, float(quat_to_matrix(rest)[:, 1] @ start.rotation[:, 1]))))
        else:
            off = float(rotation_angle(rest, start.orientation))
        if off <= _REST_ALIGNED:
            return None
        segments, tail = query(targets), None
        if segments is None:
            via = Pose([start.position[0], start.position[1], resting_faces(obj)[1]], rest)
            segments = query([(via.position, via.orientation)])
            if segments is not None:
                # The rest of the budget: from an aligned start the loop's own search is the better one.
                sub = dataclasses.replace(o, roadmap=False, regrasp="never", seed=o.seed + 1,
                                          budget=max(self.left() - self.setup, 1e-3))
                tail = self.planner.plan(State(self.state.q, np.zeros(9), via, obj), self.goal, options=sub,
                                         clock=self.clock)
                if not tail.found or tail.follow_up is not None or tail.tolerance >= o.tolerance_max:
                    segments = None
        stats.checks += sum(c.checks for c in checkers.values())
        if segments is None:
            return None
        stats.roadmap_segments = len(segments)
        stats.grasps_tried += len(segments)
        if stats.first_grasp is None:
            stats.first_grasp, stats.first_grasp_time = segments[0].grasp, self.clock.now() - self.t0
        if tail is None:
            *segments, last = segments
            tol = o.tolerance_min
            res = RRTResult(True, last.positions, last.quaternions, last.joints,
                            self.cost(last.positions[-1], last.quaternions[-1]), 0, 0, 0.0)
            tail = self.finish(_Attempt(last.grasp, targets[last.target], checker(last.index), tol, res), tol,
                               "roadmap", rm.options.shortcuts)
            if segments and o.timing is not None:
                tail = time_plan(self.planner.robot, self.sampler, tail, o.timing, o.time_raw, stats, self.clock)
        plan = tail
        for seg in reversed(segments):
            P, Q, J = shortcut(checker(seg.index), seg.positions, seg.quaternions, seg.joints, rm.options.shortcuts,
                               self.rng, self.deadline)
            part = Plan("success", seg.grasp, P, Q, J, P, Q, J, plan.cost, plan.tolerance, produced_by="roadmap",
                        stats=stats, set_down_pose=Pose(P[-1], Q[-1]), follow_up=plan)
            if o.timing is not None:
                part = time_plan(self.planner.robot, self.sampler, part, o.timing, o.time_raw, stats, self.clock)
            plan = part
        return plan

    def finish(self, search: _Attempt, tol: float, source: Literal["rrt", "roadmap"] = "rrt",
               shortcuts: int | None = None) -> Plan:
        """A successful plan from an RRT (or roadmap) path: shortcut (while budget is left; ``shortcuts``
        attempts, default ``rrt.n_shortcuts``) and optimised (unless ``rrt_only`` or too little budget is
        left)."""
        o, stats, res = self.o, self.stats, search.result
        P, Q, J = res.positions, res.quaternions, res.joints
        if self.left() > 0:
            ts = time.perf_counter()
            n0 = search.checker.checks
            n = o.rrt.n_shortcuts if shortcuts is None else shortcuts
            P, Q, J = shortcut(search.checker, P, Q, J, n, self.rng, self.deadline)
            stats.time_shortcut += time.perf_counter() - ts
            stats.checks += search.checker.checks - n0
        if o.mode != "rrt_only" and self.left() < o.optimize.max_time:
            stats.opt_fallback.append("skipped: budget")
        elif o.mode != "rrt_only":
            n = self.optimizer().n_knots(path_length(P, Q))
            self.build(n)
            path = self.optimise(search.grasp, resample(P, Q, J, n), search.target, tol)
            if path is not None:
                Po, Qo, Jo = path
                return Plan("success", search.grasp, Po, Qo, Jo, P, Q, J, self.cost(Po[-1], Qo[-1]), tol,
                            produced_by="rrt+opt" if source == "rrt" else "roadmap+opt", stats=stats)
        return Plan("success", search.grasp, P, Q, J, P, Q, J, self.cost(P[-1], Q[-1]), tol, produced_by=source,
                    stats=stats)

    def optimizer(self) -> TrajectoryOptimizer:
        return self.planner.optimizer(self.o.optimize, self.wall_clock)

    def build(self, n: int) -> None:
        """Build the ``n``-knot problem if needed; its build time is not charged (on the wall clock the
        deadline moves)."""
        opt = self.optimizer()
        if opt.is_built(n):
            return
        t = time.perf_counter()
        opt.problem(n)
        dt = time.perf_counter() - t
        self.stats.time_build += dt
        if self.wall_clock:
            self.deadline += dt

    def optimise(self, grasp: Grasp, guess: Path, target: Target, tol: float) -> Path | None:
        """Optimise ``guess``; the result only when it converged, ends within ``tol`` and passes
        re-verification."""
        o, stats = self.o, self.stats
        opt = self.optimizer()
        # Goal region in position and angle such that the RRC cost stays within tol.
        eps_p = tol / _POSITION_COST_GAIN
        eps_a = tol * math.pi
        res = opt.solve(guess, grasp.points - grasp.normals * grasp.tip_radius, list(grasp.active), target, self.kind,
                        eps_p, eps_a)
        stats.time_opt += res.solve_time
        stats.opt_runs += 1
        stats.opt_iterations += res.iterations
        stats.opt_status.append(res.status)
        self.clock.charge("opt_iteration", res.iterations * len(guess[0]))
        if not res.found:
            stats.opt_fallback.append(f"solver: {res.status}")
            return None
        P, Q, J = res.positions, res.quaternions, res.joints
        if self.cost(P[-1], Q[-1]) > tol + 1e-9:
            stats.opt_fallback.append("end outside the goal region")
            return None
        reason = verify_path(self.planner.robot, self.planner.collision, self.sampler, grasp, P, Q, J,
                             o.optimize.max_joint_step, clock=self.clock)
        if reason:
            stats.opt_fallback.append(f"re-verification: {reason}")
            logger.info("optimised path failed re-verification (%s); keeping the RRT path", reason)
            return None
        return P, Q, J

    def regrasp(self) -> Plan | None:
        def plan_part(state: State, goal: Goal, options: PlanOptions) -> Plan:
            return self.planner.plan(state, goal, options=options, clock=self.clock)

        return plan_regrasp(plan_part, self.planner.obj, self.state, self.goal, self.o, self.clock, self.deadline,
                            self.stats, self.setup)

    def realiser(self, grasp: Grasp) -> Callable[[Array, Array, Array], Array | None]:
        """``realise(position (3,), quaternion (4,), seed (9,))``: the joints holding ``grasp`` at that pose
        (continuous from the seed), or None outside the workspace or where the grasp is infeasible."""
        corners, sampler = self.planner.obj.corners, self.sampler

        def realise(p: Array, q: Array, seed: Array) -> Array | None:
            R = quat_to_matrix(q)
            if not in_workspace(corners, p, R):
                return None
            return sampler.realise(grasp, Pose(p, q), seed)

        return realise


_PLANNER_CACHE: dict[ObjectSpec, Planner] = {}


def planner_for(obj: ObjectSpec | str) -> Planner:
    """The process-wide :class:`Planner` of ``obj`` (an :class:`~rrc_opt.ObjectSpec` or its name), built on
    first use."""
    spec = get_object(obj)
    planner = _PLANNER_CACHE.get(spec)
    if planner is None:
        planner = _PLANNER_CACHE[spec] = Planner(spec)
    return planner


def plan(state: State, goal: Goal, *, options: PlanOptions | None = None) -> Plan:
    """Plan a grasp and a path of object poses from ``state`` to ``goal`` (models cached per object)."""
    instance(goal, "goal", Goal)
    return planner_for(goal.obj).plan(state, goal, options=options)
