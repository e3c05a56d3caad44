"""The episode's state machine: the primitives (approach, track, hold, place, release) and the loop that
plans and chains them (see :mod:`rrc_opt.control.episode` for what an episode does).

The primitives share the runner's state (the step counter, the summed cost, the object's pose, the plans
and drops so far), so they stay methods of one class, and the module runs past 400 lines."""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import logging
import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..clock import WorkClock
from ..geometry import Pose, rotation_angle, rotation_error
from ..grasp.grasp import Grasp
from ..model.platform import Platform
from ..model.trifinger import TriFinger
from ..planning import Plan, Planner
from ..planning.alignment import alignment_steps
from ..planning.push import Push, back_off, plan_push
from ..task import Goal, State, goal_cost, goal_costs
from ..traj.timing import DUPLICATE_TOLERANCE, TimingOptions, time_parametrize
from ..traj.trajectory import Trajectory
from ..workspace import ARENA_RADIUS
from .controller import GraspController, ObjectReference
from .options import EpisodeOptions

__all__ = ["EpisodeRunner", "EpisodeOver", "orientation_correction", "REACH_COST"]

logger = logging.getLogger("rrc_opt.control.episode")
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]

_COST_BLOCK = 2000
"""Steps whose object poses are kept before their costs are summed."""

_XYZW = [4, 5, 6, 3]
"""Columns of the quaternion (x, y, z, w) in an object ``qpos`` row (position, then MuJoCo's (w, x, y, z))."""

REACH_COST = 0.02
"""Per-step RRC cost at or below which the object counts as at its goal (about 4 mm at levels 1-3)."""

_FLOOR_CLEARANCE = 0.003
"""Height [m] of the fingertip spheres above the floor at the pre-grasp points."""
_OVER_CLEARANCE = 0.02
"""Height [m] of the fingertip spheres above the object's top on an approach over it."""
_ROUTE_CHECK = 0.005
"""Period [s] at which an approach is checked for collisions."""
_PROGRESS = 0.005
"""A fall of the RRC cost by this much counts as coming nearer the goal (``EpisodeOptions.retry_cost``)."""
_AT_PRE_GRASP = 0.002
"""Fingertips this close [m] to their pre-grasp points are there already: an approach goes in from them."""
_AHEAD_DISTANCE = 0.002
"""Largest move [m] of a released object, from the forces going off to the next plan, for which that plan may
be the one made from where it lay then (``EpisodeOptions.plan_during_release``)."""
_AHEAD_ANGLE = math.radians(2.0)
"""Largest turn [rad] of it, likewise."""
_LEVEL_TOLERANCE = math.radians(2.0)
"""An object held for placing counts as level within this [rad] (:func:`tilt_correction`): tilted by more, it
lands on an edge and falls flat, several millimetres from where it was set down."""


def orientation_correction(pose: Pose, goal: Goal) -> Array:
    """(3,) rotation vector [rad], world frame, that turns ``pose`` to ``goal``'s orientation: the full
    rotation for the cube, the shortest turn of the long axis (object y) onto the goal's for the cuboid."""
    if not goal.obj.long_axis_cost:
        return rotation_error(goal.pose.orientation, pose.orientation)
    a, b = pose.rotation[:, 1], goal.pose.rotation[:, 1]
    axis = np.cross(a, b)
    s = float(np.linalg.norm(axis))
    angle = math.atan2(s, float(a @ b))
    return np.asarray(axis * (angle / s), dtype=float) if s > 1e-9 else np.zeros(3)


def tilt_correction(pose: Pose) -> Array:
    """(3,) rotation vector [rad], world frame, that turns ``pose`` level: the object axis nearest the vertical
    onto it (a face down, the turn about the vertical kept)."""
    R = pose.rotation
    k = int(np.argmax(np.abs(R[2])))
    a = R[:, k] * math.copysign(1.0, float(R[2, k]))  # that axis, pointing up
    axis = np.array([a[1], -a[0], 0.0])  # a x z
    s = float(np.linalg.norm(axis))
    return np.asarray(axis * (math.atan2(s, float(a[2])) / s), dtype=float) if s > 1e-9 else np.zeros(3)


def _inner_points(active: NDArray[np.bool_], tips: Array, pre: Array) -> tuple[Array, NDArray[np.bool_]]:
    """Where an approach's move in ends for the ``active`` fingers: the tip centres at the contacts ``tips``
    (3, 3) [m], those lower than their pre-grasp points ``pre`` (3, 3) at those points' height; and which."""
    inner = tips.copy()
    low = active & (tips[:, 2] < pre[:, 2] - 1e-4)
    inner[low, 2] = pre[low, 2]
    return inner, low


def _moved_less(a: Pose, b: Pose) -> bool:
    """Whether ``b`` lies within :data:`_AHEAD_DISTANCE` and :data:`_AHEAD_ANGLE` of ``a``."""
    d = b.position - a.position
    turn = float(rotation_angle(a.orientation, b.orientation))
    return math.sqrt(d @ d) <= _AHEAD_DISTANCE and turn <= _AHEAD_ANGLE


class EpisodeOver(Exception):
    """Raised inside the loop when the episode's steps are used up, or at the stop event."""


@dataclass(frozen=True)
class _Executable:
    """A found plan with what executing it needs: its grasp and its timed trajectory."""

    plan: Plan
    grasp: Grasp
    grasp_q: Array
    trajectory: Trajectory

    @property
    def end_q(self) -> Array:
        """(9,) joints at the end of the trajectory [rad]."""
        return np.array(self.trajectory.q(self.trajectory.duration), dtype=float)

    @property
    def end_pose(self) -> tuple[Array, Array]:
        """Object position (3,) and quaternion (4,) at the end of the trajectory."""
        p, q = self.trajectory.object_pose(self.trajectory.duration)
        return np.asarray(p, dtype=float), np.asarray(q, dtype=float)


@dataclass(frozen=True)
class _FreePath:
    """A move of the fingers alone through the joint positions ``qs``: ``samples`` (q, dq, ddq), each (n, 9),
    one per simulation step of ``dt`` [s], or None for fixed minimum-jerk moves of ``duration`` [s] from each to
    the next."""

    qs: list[Array]
    duration: float
    samples: tuple[Array, Array, Array] | None
    dt: float

    def configurations(self, every: int) -> Iterator[Array]:
        """The joint positions of the move, one every ``every`` simulation steps (and its end)."""
        if self.samples is not None:
            Sq = self.samples[0]
            yield from Sq[every - 1 :: every]
            if len(Sq) % every:
                yield Sq[-1]
            return
        n = max(1, int(round(self.duration / self.dt)))  # steps per move
        u = np.append(np.arange(every, n, every), n) / n
        for q0, q1 in itertools.pairwise(self.qs):
            yield from q0 + u[:, None] * (q1 - q0)  # a minimum-jerk move stays on its segment


class EpisodeRunner:
    """One episode on ``sim`` towards ``goal``; :meth:`run` until :class:`EpisodeOver`.

    Attributes after the run: ``total_cost`` (summed per-step cost), ``steps``, ``plans``, ``drops``,
    ``events`` ((simulated time [s], text) in order), ``trace`` ((time, cost) every 10 ms), ``t_plan``
    (planning wall time [s]).
    """

    def __init__(self, sim: Platform, goal: Goal, options: EpisodeOptions, planner: Planner) -> None:
        self.sim, self.goal, self.o = sim, goal, options
        self.planner = planner
        self.robot: TriFinger = planner.robot
        self.dt = float(sim.timestep)
        self.n_steps = int(round(options.duration / self.dt))
        c = options.control
        self.friction0 = float(sim.obj.friction if c.friction is None else c.friction)  # the controller's, at first
        self.friction = self.friction0  # and now
        self.ctrl = GraspController(self.robot, sim.obj.mass, self.friction, c)
        self.feedback = bool(c.kp_pos or c.kd_pos or c.kp_rot or c.kd_rot)  # object-pose references needed
        self.cost = goal_cost(goal)
        self.costs = goal_costs(goal)
        # Simulation steps per control period (no more than the episode has).
        self.k = min(max(1, int(round(options.control_period / self.dt))), max(1, self.n_steps))
        # The object's qpos after each step, position and quaternion (w, x, y, z), until their costs are summed.
        self._poses = np.empty((max(_COST_BLOCK, self.k), 7))
        self._kept = 0  # rows of _poses not summed yet
        self._kept_from = 0  # the step of the first of them
        self._kp, self._kd = float(c.kp), float(c.kd)
        self.steps = 0
        self.pose = sim.object_pose()  # the object's pose after the last step
        self.total_cost = 0.0
        self.reach_step: int | None = None  # the first step whose cost is at most REACH_COST
        self.trace: list[tuple[float, float]] = []
        self.events: list[tuple[float, str]] = []
        self.plans: list[Plan] = []
        self.drops = 0
        self.plan_waits: list[tuple[float, float]] = []  # (when [s], how long [s]) the robot stood still for a plan
        self.gave_up_at: float | None = None  # when the loop stopped trying (its plans used up), None: it did not
        self.pushes = 0
        self.preliminary = 0  # move-to-centre and align plans made
        self.direct_failed = False  # a plan straight to the goal failed from where the object lies now
        self.direct_dropped = False  # a plan straight to the goal was carried out and dropped the object
        self.stalled = False  # the last hold at the goal was given up: held away from it, no nearer for a while
        self.set_down = False  # the object was set down for a regrasp (and not dropped since)
        self.t_plan = 0.0  # planning wall time [s]
        self.planning_time = 0.0  # simulated time [s] charged for planning
        # The state the next plan is made from, taken as the forces went off at a release, and how long the
        # release took [s] (plan_during_release); None: the next plan starts from the state it finds.
        self.ahead: tuple[State, float] | None = None
        # The grasp a move made while planning went all the way towards, what to_pre_grasp returned for it (the
        # tips at the contacts, the pre-grasp points, the joint reference the move ended at) and the step it
        # ended on: the approach to that grasp goes on from that reference.
        self.approached: tuple[Grasp, tuple[Array, Array, Array], int] | None = None
        # The collision pairs an approach may touch: those with the floor.
        self._floor_pairs = frozenset(frozenset(p) for p in planner.collision.pairs if "floor" in p)

    # -------------------------------------------------------------- stepping
    def log(self, text: str, final: bool = False) -> None:
        """Record an event; raise :class:`EpisodeOver` at the stop event (unless ``final``)."""
        self.events.append((self.steps * self.dt, text))
        logger.info("t=%.3f s: %s", self.steps * self.dt, text)
        if not final and self.o.stop_at is not None and text.startswith(self.o.stop_at):
            raise EpisodeOver

    def object_velocity(self) -> Array:
        """(6,) measured object velocity, linear [m/s] and angular [rad/s], both world frame."""
        v = self.sim.object_velocity()
        v[3:] = self.pose.rotation @ v[3:]  # MuJoCo gives the angular part in the object frame
        return v

    def step(self, q_ref: Array, dq_ref: Array | None = None, ddq_ref: Array | None = None,
             grasp: Grasp | None = None, acc: Array | None = None, force_scale: float = 1.0,
             reference: ObjectReference | None = None, n: int | None = None) -> Pose:
        """One control period: the controller's feed-forward (inverse dynamics at the reference, fingertip
        forces) and the joint set point at the reference (9,) ``q_ref``, ``dq_ref``, ``ddq_ref`` [rad, rad/s,
        rad/s^2], then ``n`` simulation steps (default the period's; fewer at the episode's end) in which the
        scene's joint PD tracks the set point moving on at ``dq_ref`` (and ``dq_ref`` at ``ddq_ref``). The
        RRC cost is summed over every step. Returns the object's pose after the last step; raises
        :class:`EpisodeOver` when no step is left."""
        left = self.n_steps - self.steps
        if left <= 0:
            raise EpisodeOver
        k = self.k if n is None else n
        if k > left:
            k = left
        sim = self.sim
        vel = self.object_velocity() if reference is not None else None
        # The loop's own arrays: the controller's and the scene's unchecked entry points. The motors' controls
        # are tau_ff + kp q_ref + kd dq_ref; the scene subtracts kp q + kd dq and clamps to the torque limit.
        u = self.ctrl.feedforward_unchecked(sim.joint_positions(), dq_ref, ddq_ref, grasp, self.pose, acc,
                                            force_scale, vel, reference)
        kp, kd = self._kp, self._kd
        u += kp * q_ref
        increment = None
        if dq_ref is not None:
            u += kd * dq_ref
            if k > 1:
                increment = (self.dt * kp) * dq_ref
                if ddq_ref is not None:
                    increment += (self.dt * kd) * ddq_ref
        sim.set_torques_unchecked(u)
        kept = self._kept
        if kept + k > len(self._poses):
            self.sum_costs()
            kept = 0
        sim.advance(k, increment, self._poses[kept:])
        self._kept = kept + k
        self.steps += k
        self.pose = pose = sim.object_pose()
        return pose

    def sum_costs(self) -> None:
        """Add the RRC cost of the steps kept since the last call to ``total_cost``, ``reach_step`` and
        ``trace`` (the costs are summed in blocks of steps, vectorised)."""
        n, s0 = self._kept, self._kept_from
        if n:
            rows = self._poses[:n]
            c = self.costs(rows[:, :3], rows[:, _XYZW])
            self.total_cost += float(c.sum())
            if self.reach_step is None:
                hit = np.flatnonzero(c <= REACH_COST)
                if len(hit):
                    self.reach_step = s0 + int(hit[0]) + 1
            first = 10 * (s0 // 10) + 10  # the cost every 10 steps
            self.trace.extend(zip((np.arange(first, s0 + n + 1, 10) * self.dt).tolist(),
                                  c[first - s0 - 1 :: 10].tolist()))
        self._kept, self._kept_from = 0, s0 + n

    def periods(self, n: int) -> Iterator[tuple[int, int]]:
        """``n`` simulation steps as control periods: (first step, steps) pairs, made as they are used (a
        hold or a move longer than the episode ends with it, at :class:`EpisodeOver`)."""
        k = self.k
        return ((i, min(k, n - i)) for i in range(0, n, k))

    def hold(self, q_ref: Array, duration: float, grasp: Grasp | None = None) -> None:
        for _, k in self.periods(max(1, int(round(duration / self.dt)))):
            self.step(q_ref, grasp=grasp, n=k)

    def move(self, q0: Array, q1: Array, duration: float, grasp: Grasp | None = None, force_scale: float = 0.0) -> None:
        """Minimum-jerk joint move from q0 to q1 (the reference of each period at its first step's end)."""
        n = max(1, int(round(duration / self.dt)))
        d = q1 - q0
        for i, k in self.periods(n):
            u = (i + 1) / n
            s = u**3 * (10 - 15 * u + 6 * u * u)
            sd = 30 * u * u * (1 - u) ** 2 / duration
            sdd = 60 * u * (1 - u) * (1 - 2 * u) / duration**2
            self.step(q0 + s * d, sd * d, sdd * d, grasp, None, force_scale, n=k)

    def free_move(self, qs: list[Array], duration: float) -> None:
        """A move of the fingers alone (no fingertip forces) through the joint positions ``qs`` (each (9,)
        [rad], the first where the fingers are), timed by ``EpisodeOptions.motion_timing``: one move through
        them all without stopping (a joint spline; leg by leg where it would swing a fingertip into the wall,
        :meth:`swings_out`), the shortest of its profile within its joint speed, acceleration and torque
        limits. Where that is None or fails: fixed minimum-jerk moves of ``duration`` [s] from each to the
        next."""
        self.run_free(self.free_path(qs, duration))

    def free_path(self, qs: list[Array], duration: float) -> _FreePath:
        """The move :meth:`free_move` makes through ``qs``, timed but not run."""
        timing = self.o.free_motion(self.sim.obj.name)
        if timing is not None:
            Q = np.stack(qs)
            # A via point that repeats the one before (within the timing's tolerance) is no leg of its own.
            Q = Q[np.concatenate([[True], np.linalg.norm(np.diff(Q, axis=0), axis=1) > DUPLICATE_TOLERANCE])]
            if len(Q) < 2:
                return _FreePath(qs[:1], duration, (Q[:0], Q[:0], Q[:0]), self.dt)
            samples = self.timed(Q, timing)
            if samples is not None and len(Q) > 2 and self.swings_out(Q, samples[0]):
                # Each leg alone, from rest to rest, as the fixed moves go.
                legs = [leg for i in range(len(Q) - 1) if (leg := self.timed(Q[i : i + 2], timing)) is not None]
                samples = None
                if len(legs) == len(Q) - 1:  # each leg's first sample is the one before's last
                    q, dq, ddq = (np.concatenate([leg[j][1 if i else 0 :] for i, leg in enumerate(legs)])
                                  for j in range(3))
                    samples = (q, dq, ddq)
            if samples is not None:
                return _FreePath(qs, duration, samples, self.dt)
            logger.debug("free move: timing failed; fixed %.2f s moves", duration)
        return _FreePath(qs, duration, None, self.dt)

    def swings_out(self, Q: Array, Sq: Array) -> bool:
        """Whether the joint spline ``Sq`` (m, 9) [rad] through the via points ``Q`` (n, 9) takes a fingertip into
        the wall: farther from the arena's centre than its via points and than the arena's radius less the tip's.
        (A spline through three points or more swings out a little beyond them.)"""
        reach = ARENA_RADIUS - self.planner.collision.tip_radius

        def radii(qs: Iterable[Array]) -> Array:
            tips = np.stack([self.robot.fingertip_positions(q) for q in qs])
            out: Array = np.max(np.hypot(tips[..., 0], tips[..., 1]), axis=0)  # per finger
            return out

        every = max(1, int(round(_ROUTE_CHECK / self.dt)))
        return bool(np.any(radii(itertools.chain(Sq[::every], Sq[-1:])) > np.maximum(radii(Q), reach)))

    def timed(self, Q: Array, timing: TimingOptions) -> tuple[Array, Array, Array] | None:
        """The joint path through ``Q`` (n, 9) [rad] timed by ``timing`` and sampled at each simulation step (q,
        dq, ddq), or None where the timing fails."""
        pose = self.pose
        res = time_parametrize(Q, np.tile(pose.position, (len(Q), 1)), np.tile(pose.orientation, (len(Q), 1)),
                               self.robot, timing)
        if not res.found or res.trajectory is None:
            logger.debug("free move: timing failed (%s)", res.status)
            return None
        S = res.trajectory.sample(1.0 / self.dt)
        return S["q"], S["dq"], S["ddq"]

    def run_free(self, path: _FreePath, steps: int | None = None) -> Array:
        """Run a move of :meth:`free_path` (a timed one for at most ``steps`` simulation steps); returns the
        joint reference (9,) [rad] it ended at."""
        if path.samples is None:
            for q0, q1 in itertools.pairwise(path.qs):
                self.move(q0, q1, path.duration)
            return path.qs[-1]
        Sq, Sdq, Sddq = path.samples
        n = len(Sq) if steps is None else max(1, min(steps, len(Sq)))
        for i, k in self.periods(n):
            self.step(Sq[i], Sdq[i], Sddq[i], n=k)
        return path.qs[-1] if n == len(Sq) else Sq[n - 1]

    def touches(self, path: _FreePath, pose: Pose, tips: NDArray[np.bool_] | None = None) -> bool:
        """Whether a finger of the move ``path`` hits the object at ``pose`` or another finger on the way
        (the capsule model, every :data:`_ROUTE_CHECK` s of the move; the floor and the wall not counted; nor,
        for the fingers of the mask ``tips`` (3,), their tips touching the object)."""
        collision, allowed = self.planner.collision, self._floor_pairs
        if tips is not None:
            allowed = allowed | collision.tip_contacts(int(k) for k in np.flatnonzero(tips))
        return any(collision.in_collision(q, pose, allowed, wall=False)
                   for q in path.configurations(max(1, int(round(_ROUTE_CHECK / self.dt)))))

    # -------------------------------------------------------------- phases
    def state(self) -> State:
        sim = self.sim
        return State(sim.joint_positions().copy(), sim.joint_velocities().copy(), sim.object_pose(), sim.obj)

    def plan(self, goal: Goal, preliminary: bool = False, direct: bool = False) -> Plan:
        """A plan from the current state to ``goal``; ``preliminary``: a move-to-centre or align step;
        ``direct``: a try straight to the goal (see ``EpisodeOptions.direct_first``), kept only when it ends
        within ``direct_tolerance`` of it: its goal regions no larger than that, its budget at most
        ``direct_budget``."""
        k = len(self.plans)
        # After a set-down for a regrasp, plan straight on (no regrasp after a regrasp); move-to-centre and
        # align steps are single grasps (on a failure the next plan starts from where the object lies).
        opts = dataclasses.replace(self.o.plan, seed=self.o.plan.seed + 1000 * k)
        if self.set_down or preliminary:
            opts = dataclasses.replace(opts, regrasp="never")
        if direct:
            budget = opts.budget if self.o.direct_budget is None else min(opts.budget, self.o.direct_budget)
            opts = dataclasses.replace(opts, budget=budget, tolerance_max=max(
                opts.tolerance_min, min(opts.tolerance_max, self.o.direct_tolerance)))
        state, overlap = self.state(), 0.0
        if self.ahead is not None:  # made during the release, from where the object lay when it began
            before, took = self.ahead
            self.ahead = None
            if _moved_less(before.object_pose, state.object_pose):
                state, overlap = before, took
        t = time.perf_counter()
        plan = self.planner.plan(state, goal, options=opts)
        dt = time.perf_counter() - t
        self.t_plan += dt
        self.plans.append(plan)
        wait = max(0.0, plan.stats.work_time - overlap)
        self.log(f"plan {k + 1}: {plan.status} by {plan.produced_by or '-'}, cost {plan.cost:.4f}, "
                 f"{1e3 * plan.stats.work_time:.0f} ms" + (f" ({1e3 * wait:.0f} ms after the release)"
                                                          if overlap > 0.0 else ""))
        if self.o.count_planning_time and wait > 0.0:
            self.planning_time += wait
            q = self.sim.joint_positions().copy()
            first, lead = plan.stats.first_grasp, plan.stats.first_grasp_time
            if self.o.approach_while_planning and overlap == 0.0 and first is not None and lead < wait:
                # Towards the first grasp tried as soon as it was chosen, while the rest of the plan was made;
                # on from there where the plan holds that grasp, stopped when the plan came out without it.
                if lead > 0.0:
                    self.wait_for_plan(q, lead)
                on = plan.grasp is first and not self.rejected(plan, direct)
                t = self.steps
                moved = self.to_pre_grasp(first, state.object_pose, None if on else
                                          max(1, int(round((wait - lead) / self.dt))),
                                          into=first.q if on and self.o.approach_in_one else None)
                q = moved[2]
                if on:
                    self.approached = (first, moved, self.steps)
                wait -= lead + (self.steps - t) * self.dt
            if wait >= 0.5 * self.dt:  # a wait shorter than half a step rounds to none
                self.wait_for_plan(q, wait)
        return plan

    def wait_for_plan(self, q: Array, seconds: float) -> None:
        """Hold still at ``q`` for ``seconds`` of planning, recorded in :attr:`plan_waits`."""
        self.plan_waits.append((self.steps * self.dt, seconds))
        self.hold(q, seconds)

    def rejected(self, plan: Plan, direct: bool) -> bool:
        """Whether ``plan``, a plan straight to the goal where ``direct``, is not carried out: it failed or ends
        farther than ``direct_tolerance`` from the goal."""
        return direct and plan.status not in ("at_goal", "start_infeasible") and not (
            plan.found and plan.cost <= self.o.direct_tolerance)

    def approach(self, ex: _Executable) -> None:
        """The active fingertips above their pre-grasp points, down to them and in to the contacts; then the
        forces ramp up. A way there on which a finger would hit the object (or another finger) goes over the
        object instead: up from where the tips are, across above the object's top, then down."""
        grasp, pose = ex.grasp, ex.plan.poses[0]
        q = self.sim.joint_positions().copy()
        act = grasp.active
        q1 = np.where(np.repeat(act, 3), ex.grasp_q, q)
        done, self.approached = self.approached, None
        if done is not None and done[0] is grasp and done[2] == self.steps:
            # Moved there while the plan was made: on from the reference that move ended at (the measured tips
            # may lag it by more than _AT_PRE_GRASP, pressing on the object, or held back by it).
            tips, pre, at = done[1]
        else:
            tips, pre, at = self.to_pre_grasp(grasp, pose, into=ex.grasp_q if self.o.approach_in_one else None)
        end, inner = self.in_leg(grasp, tips, pre, at, q1)
        if np.max(np.linalg.norm(self.robot.fingertip_positions(at)[act] - inner[act], axis=1)) > _AT_PRE_GRASP:
            self.free_move([at, end], self.o.approach_time)
        q = q1
        self.hold(q, self.o.contact_settle)  # let the tips settle on the contacts
        n = max(1, int(round(self.o.grasp_ramp / self.dt)))
        for i, k in self.periods(n):  # each period at the scale of its end
            self.step(q, grasp=grasp, force_scale=(i + k) / n, n=k)
        self.sim.grasped(grasp.active)

    def in_leg(self, grasp: Grasp, tips: Array, pre: Array, q: Array, q_grasp: Array) -> tuple[Array, Array]:
        """The move in from the pre-grasp points ``pre`` (3, 3) [m], with the fingers at ``q`` (9,) [rad], to the
        contacts (tip centres ``tips`` (3, 3) [m], the grasp's joints ``q_grasp`` (9,)): the joints (9,) it ends
        at and the tip centres (3, 3) [m] there. To contacts lower than the pre-grasp points (where the tips may
        touch the floor, the grasp sampler's floor_tolerance) it goes at the pre-grasp points' height, and the
        tips go down as they settle."""
        act = grasp.active
        inner, low = _inner_points(act, tips, pre)
        if low.any():
            inside = self.via(q, (inner,), act)
            if len(inside) > 1:
                return inside[-1], inner
        return q_grasp, inner

    def to_pre_grasp(self, grasp: Grasp, pose: Pose, steps: int | None = None,
                     into: Array | None = None) -> tuple[Array, Array, Array]:
        """Move the active fingertips above their pre-grasp points for ``grasp`` of the object at ``pose`` and
        down to them (over the object where the way there would hit it); none of that where they are within
        :data:`_AT_PRE_GRASP` of those points already. With ``into``, the grasp's joints (9,) [rad], a timed
        move goes on in to the contacts (:meth:`in_leg`) without stopping at the pre-grasp points, where that
        way hits no other finger. With ``steps``, a timed move for at most that many simulation steps (an
        untimed one not at all). Returns the tip centres at the contacts and the pre-grasp points (each (3, 3)
        [m]) and the joint reference (9,) [rad] the move ended at."""
        q = self.sim.joint_positions().copy()
        act = grasp.active
        tips, pre, above = self.pre_grasp(grasp, pose, q)
        now = self.robot.fingertip_positions(q)[act]
        if np.max(np.linalg.norm(now - pre[act], axis=1)) <= _AT_PRE_GRASP or (into is not None and np.max(
                np.linalg.norm(now - _inner_points(act, tips, pre)[0][act], axis=1)) <= _AT_PRE_GRASP):
            return tips, pre, q
        path = self.free_path(self.via(q, (above, pre), act), self.o.approach_time)
        if self.touches(path, pose):
            path = self.over(q, pose, above, pre, act, grasp.tip_radius) or path
        if steps is not None and path.samples is None:
            return tips, pre, q
        if into is not None and path.samples is not None:
            end = self.in_leg(grasp, tips, pre, path.qs[-1], np.where(np.repeat(act, 3), into, q))[0]
            merged = self.free_path([*path.qs, end], self.o.approach_time)
            if merged.samples is not None and not self.touches(merged, pose, act):
                path = merged
        return tips, pre, self.run_free(path, steps)

    def over(self, q: Array, pose: Pose, above: Array, pre: Array, active: NDArray[np.bool_],
             tip_radius: float) -> _FreePath | None:
        """An approach from ``q`` (9,) to the fingertip points ``above`` and ``pre`` (each (3, 3) [m]) of the
        ``active`` fingers over the object at ``pose``: up from where the tips are, across and down, the tips'
        spheres :data:`_OVER_CLEARANCE` above the object's top; where the fingers would meet on the way, each
        at its own height, :data:`_OVER_CLEARANCE` apart (every order tried). None when every such way hits
        the object or a finger."""
        top = float(pose.position[2] + np.abs(pose.rotation[2]) @ self.sim.obj.half_size)
        height = top + tip_radius + _OVER_CLEARANCE
        start = self.robot.fingertip_positions(q)
        fingers = [int(k) for k in np.flatnonzero(active)]
        orders = [()] + list(itertools.permutations(fingers)) if len(fingers) > 1 else [()]
        for order in orders:
            h = np.full(3, height)
            for rank, k in enumerate(order):
                h[k] += rank * _OVER_CLEARANCE
            up, across = start.copy(), above.copy()
            np.maximum(up[:, 2], h, out=up[:, 2])
            np.maximum(across[:, 2], h, out=across[:, 2])
            path = self.free_path(self.via(q, (up, 0.5 * (up + across), across, above, pre), active),
                                  self.o.approach_time)
            if not self.touches(path, pose):
                logger.debug("approach over the object (tips up to %.3f m, order %s)", float(h.max()), order)
                return path
        return None

    def pre_grasp(self, grasp: Grasp, pose: Pose, q: Array) -> tuple[Array, Array, Array]:
        """Where an approach to ``grasp`` of the object at ``pose`` takes the fingertips, each (3, 3) [m]: the
        tip centres at the contacts; the pre-grasp points, out from them along the contact normals by
        ``approach_clearance`` (at least a tip radius and :data:`_FLOOR_CLEARANCE` above the floor: a tip
        dragged over the floor is held back by its friction); the points ``approach_lift`` above those. A
        finger that cannot reach both points from ``q`` (9,) gets them at half (a quarter) of both distances
        (near the rim, a finger's pre-grasp point may lie beyond its reach)."""
        R, p = pose.rotation, pose.position
        tips = (grasp.points - grasp.normals * grasp.tip_radius) @ R.T + p
        out = -(grasp.normals @ R.T)
        floor = grasp.tip_radius + _FLOOR_CLEARANCE
        pre, above = tips.copy(), tips.copy()
        ik = self.robot.ik_finger_unchecked
        for k in np.flatnonzero(grasp.active):
            seed = q[3 * k : 3 * k + 3]
            for share in (1.0, 0.5, 0.25):
                pk = tips[k] + (share * self.o.approach_clearance) * out[k]
                pk[2] = max(pk[2], floor)
                ak = pk + [0.0, 0.0, share * self.o.approach_lift]
                if ik(int(k), ak, seed).found and ik(int(k), pk, seed).found:
                    break
            pre[k], above[k] = pk, ak
        return tips, pre, above

    def via(self, q: Array, targets: tuple[Array, ...], active: NDArray[np.bool_]) -> list[Array]:
        """Joint positions from ``q`` (9,) through the fingertip ``targets`` (each (3, 3) [m]) of the
        ``active`` fingers (the others stay), each finger's solved by IK from its one before; a finger whose
        target is out of reach stays where it was for that one."""
        via = [q]
        fingers = [int(k) for k in np.flatnonzero(active)]
        for t in targets:
            nxt = via[-1].copy()
            for k in fingers:
                r = self.robot.ik_finger_unchecked(k, t[k], nxt[3 * k : 3 * k + 3], 1e-6)
                if r.found:
                    nxt[3 * k : 3 * k + 3] = r.q
            if np.any(nxt != via[-1]):
                via.append(nxt)
        return via

    def track(self, ex: _Executable) -> bool:
        """Follow the trajectory; False when the object was dropped."""
        S = ex.trajectory.sample(1.0 / self.dt)
        P, Q = S["positions"], S["quaternions"]
        acc = np.zeros_like(P)
        vel = np.zeros((len(P), 6))  # reference velocity: linear, angular (world), forward differences
        if len(P) >= 3:
            acc[1:-1] = (P[2:] - 2 * P[1:-1] + P[:-2]) / self.dt**2
        if self.feedback:
            for i in range(len(P) - 1):
                vel[i, :3] = (P[i + 1] - P[i]) / self.dt
                vel[i, 3:] = rotation_error(Q[i + 1], Q[i]) / self.dt
        g = ex.grasp
        drop = self.o.drop_distance
        Sq, Sdq, Sddq = S["q"], S["dq"], S["ddq"]
        sim, start = self.sim, self.steps
        for i, k in self.periods(len(P)):  # one step per sample, a period from every k-th
            ref = ObjectReference(Pose(P[i], Q[i]), vel[i], acc[i]) if self.feedback else None
            pose = self.step(Sq[i], Sdq[i], Sddq[i], g, acc[i], reference=ref, n=k)
            # Against the reference of the step the observed pose was taken after (a camera's pose is late).
            seen = int(round(sim.observed_at / self.dt)) - start - 1
            d = pose.position - P[i + k - 1 if seen >= i + k - 1 else max(seen, 0)]
            if math.sqrt(d @ d) > drop:  # np.linalg.norm's numbers
                return False
        return True

    def hold_at_goal(self, ex: _Executable) -> bool:
        """Hold until the episode ends, adjusting the tips; False when the object was dropped."""
        return self.hold_adjusting(ex, self.goal.pose.position, at_goal=True)[0]

    def hold_adjusting(self, ex: _Executable, target: Array, max_time: float | None = None,
                       tolerance: float = 0.0, horizontal: bool = False,
                       at_goal: bool = False, level: bool = False) -> tuple[bool, Array, Pose]:
        """Hold the object, adjusting the tips towards ``target`` (3,) [m] (and at level 4 turning it towards
        the goal's orientation; with ``level``, turning it level, :func:`tilt_correction`) every
        ``tip_period``; until the episode ends or, with ``max_time`` [s], until a pose taken after the last
        adjustment lies within ``tolerance`` [m] of ``target`` (and, with ``level``, within
        :data:`_LEVEL_TOLERANCE` of level) or the time is over; ``horizontal``: only the horizontal error counts
        and is corrected. Returns (False when the object was dropped, the tips' joint reference, the pose they
        hold the object at).

        The object counts as dropped when it lies more than ``drop_distance`` from the pose the tips' reference
        holds it at, unless (``at_goal``) it lies in the goal region (RRC cost at most :data:`REACH_COST`):
        there, letting go cannot help, and where the object does not follow adjustments of a fraction of a
        millimetre, the reference moves on without it. At the goal, with ``retry_cost``, the hold also ends
        (False, with ``stalled`` set) where the object has come no nearer the goal for ``stall_time`` while its
        cost times the episode's remaining time exceeds ``retry_cost``."""
        g = ex.grasp
        q_ref = ex.end_q
        held = Pose(*ex.end_pose)  # where the tips' reference holds the object
        period = max(1, int(round(self.o.tip_period / self.dt))) if self.o.tip_period > 0 else 0
        turn = self.o.tip_rotation_gain if self.goal.level == 4 else 0.0
        drop = self.o.drop_distance
        end = None if max_time is None else self.steps + int(round(max_time / self.dt))
        i, adjust_at = 0, period
        sim, adjusted = self.sim, self.steps  # the step of the last change of the held pose
        retry = self.o.retry_cost if at_goal else None
        best, best_at = math.inf, self.steps  # the lowest cost seen (by _PROGRESS) while holding, and when
        while end is None or self.steps < end:
            pose = self.step(q_ref, grasp=g, reference=ObjectReference(held) if self.feedback else None)
            i += self.k
            if round(sim.observed_at / self.dt) <= adjusted:  # a pose taken before that (a camera's is late)
                continue
            if retry is not None:
                c = self.cost(pose.position, pose.orientation)
                if c < best - _PROGRESS:
                    best, best_at = c, self.steps
                elif (c > REACH_COST and (self.steps - best_at) * self.dt >= self.o.stall_time
                      and c * (self.o.duration - self.steps * self.dt) > retry):
                    self.stalled = True
                    return False, q_ref, held
            d = pose.position - held.position
            if math.sqrt(d @ d) > drop and not (  # np.linalg.norm's numbers
                    at_goal and self.cost(pose.position, pose.orientation) <= REACH_COST):
                return False, q_ref, held
            e = target - pose.position
            if horizontal:
                e[2] = 0.0
            tilt = tilt_correction(pose) if level else None
            if end is not None and math.sqrt(e @ e) <= tolerance and (
                    tilt is None or math.sqrt(tilt @ tilt) <= _LEVEL_TOLERANCE):
                break
            if (period and i >= adjust_at and (self.o.tip_gain > 0 or turn > 0 or level)
                    and sim.pose_confidence >= self.o.min_pose_confidence):
                adjust_at += period
                shift = self.o.tip_gain * e
                cap = self.o.tip_max_shift
                size = math.sqrt(shift @ shift)
                if cap is not None and size > cap:  # far from the target (a plan that ended short): in steps
                    shift *= cap / size
                tips = self.robot.fingertip_positions(q_ref)
                quat = held.orientation
                if turn > 0 or tilt is not None:  # turn the tips about the object's centre
                    rotvec = (turn * orientation_correction(pose, self.goal) if tilt is None
                              else self.o.tip_rotation_gain * tilt)
                    rotvec *= min(1.0, self.o.tip_max_rotation / max(float(np.linalg.norm(rotvec)), 1e-12))
                    turn_by = Rotation.from_rotvec(rotvec)
                    tips = turn_by.apply(tips - pose.position) + pose.position
                    quat = (turn_by * Rotation.from_quat(quat)).as_quat()
                r = self.robot.ik(tips + shift, seed=q_ref, active=g.active)
                if r.found and np.max(np.abs(r.q - q_ref)) < 0.2:
                    q_ref = r.q
                    held = Pose(held.position + shift, quat)
                    adjusted = self.steps
                else:
                    logger.debug("t=%.3f s: tip adjustment refused (%s)", self.steps * self.dt,
                                 "out of reach" if not r.found else "a joint step over 0.2 rad")
        return True, q_ref, held

    def carry_height(self, goal: Goal) -> float:
        """How high [m] above a goal on the floor the object is carried: ``carry_height`` for the episode's
        goal, ``centre_carry_height`` for a move-to-centre."""
        return self.o.carry_height if goal is self.goal else self.o.centre_carry_height

    def goal_is_carried(self, goal: Goal) -> bool:
        return goal.level == 1 and self.carry_height(goal) > 0.0

    def carried(self, goal: Goal) -> Goal:
        """The goal to plan to: a goal on the floor (level 1) raised by :meth:`carry_height`, so that the
        object is carried, not dragged over the floor; other goals unchanged."""
        if not self.goal_is_carried(goal):
            return goal
        p = goal.pose.position + [0.0, 0.0, self.carry_height(goal)]
        return Goal(Pose(p, goal.pose.orientation), 3, goal.obj)

    def place(self, ex: _Executable, height: float, q: Array | None = None, held: Pose | None = None) -> bool:
        """Lower the held object onto the floor, ``height`` [m] below the tips' joint reference ``q`` holding
        it at ``held`` (default: the trajectory's end), by as much as it is seen above where it would rest
        there (an object that sags in the grasp is lowered less); False when it was dropped."""
        q = ex.end_q if q is None else q
        start = ex.end_pose[0] if held is None else held.position
        rest = float(ex.end_pose[0][2]) - height  # the height of the centre resting there
        if self.sim.pose_confidence >= self.o.min_pose_confidence:
            height = max(0.0, float(self.sim.object_pose().position[2]) - rest)
        tips = self.robot.fingertip_positions(q) - [0.0, 0.0, height]
        r = self.robot.ik(tips, seed=q, active=ex.grasp.active)
        if r.found:
            self.move(q, np.where(np.repeat(ex.grasp.active, 3), r.q, q), self.o.approach_time, ex.grasp, 1.0)
        p_end = start - [0.0, 0.0, height]
        return bool(np.linalg.norm(self.sim.object_pose().position - p_end) <= self.o.drop_distance)

    def wait_released(self, goal: Goal) -> bool:
        """Keep the fingers still until the episode ends; False when the object leaves the goal (re-plan)."""
        q = self.sim.joint_positions().copy()
        goal_position, drop = goal.pose.position, self.o.drop_distance
        i, check_at = 0, 100
        while True:
            pose = self.step(q)
            i += self.k
            if i >= check_at:  # every 100 steps
                check_at += 100
                d = pose.position - goal_position
                if math.sqrt(d @ d) > drop:  # np.linalg.norm's numbers
                    return False

    def release(self, grasp: Grasp | None, q_back: Array | None, legs: list[Array] | None = None) -> None:
        """Forces off, the active tips back along their normals and up (``legs``: :meth:`back_off_legs` of the
        joints now, when the caller has them already), the fingers to ``q_back`` (None: they stay there, above the
        object); then wait (at most ``settle_time``) for the object to rest."""
        q = self.sim.joint_positions().copy()
        self.sim.grasped(None)
        if grasp is not None:
            n = max(1, int(round(self.o.grasp_ramp / self.dt)))
            if legs is None:
                legs = self.back_off_legs(grasp, q)
            for i, k in self.periods(n):  # each period at the scale of its end
                self.step(q, grasp=grasp, force_scale=1.0 - (i + k) / n, n=k)
            if legs:
                self.free_move([q, legs[0]], self.o.approach_time)
                q = legs[0]
            if len(legs) > 1 and (self.o.free_motion(self.sim.obj.name) is None or q_back is None):
                self.free_move([q, legs[1]], self.o.approach_time)
                q = legs[1]
            elif len(legs) > 1 and q_back is not None:  # up and home in one move
                self.free_move([q, legs[1], q_back], 2 * self.o.approach_time)
                q = q_back
        if q_back is not None:
            self.free_move([q, q_back], 2 * self.o.approach_time)
            q = q_back
        t_end = self.steps * self.dt + self.o.settle_time
        while self.steps * self.dt < t_end:
            self.step(q)
            v = self.sim.object_velocity()
            if math.sqrt(v @ v) < 0.01:  # np.linalg.norm's numbers
                break

    def back_off_legs(self, grasp: Grasp, q: Array) -> list[Array]:
        """The joints (each (9,) [rad]) a release from the tips' reference ``q`` backs off to: the active tips out
        along their contact normals by ``approach_clearance``, then up by ``approach_lift``; a leg out of reach is
        left out."""
        out = (grasp.normals @ self.sim.object_pose().rotation.T) * self.o.approach_clearance  # inward normals
        tips = self.robot.fingertip_positions(q)
        legs: list[Array] = []
        for targets in (tips - out, tips - out + [0.0, 0.0, self.o.approach_lift]):
            r = self.robot.ik(targets, seed=legs[-1] if legs else q, active=grasp.active)
            if r.found:
                legs.append(np.where(np.repeat(grasp.active, 3), r.q, q))
        return legs

    def release_for_next(self, grasp: Grasp, q_back: Array | None) -> None:
        """:meth:`release` before the next plan. With ``plan_during_release``, that plan is made from the state
        as the forces go off (the object where it lies then, the fingers at rest where the release takes them:
        ``q_back``, or where it backs them off to when that is None) and runs while the fingers move away: the
        robot waits only for what of its planning time is left after the release. It is used only where the
        object has moved no more than :data:`_AHEAD_DISTANCE` and :data:`_AHEAD_ANGLE` since (otherwise the
        plan starts afresh)."""
        if not self.o.plan_during_release:
            self.release(grasp, q_back)
            return
        q_end, legs = q_back, None
        if q_end is None:
            q = self.sim.joint_positions().copy()
            legs = self.back_off_legs(grasp, q)
            q_end = legs[-1] if legs else q
        state = State(q_end.copy(), np.zeros(9), self.sim.object_pose(), self.sim.obj)
        start = self.steps
        self.release(grasp, q_back, legs)
        self.ahead = (state, (self.steps - start) * self.dt)

    def firmer_grip(self) -> None:
        """After a drop (from the ``firmer_after``-th on): the controller assumes less friction from now on
        (``drop_friction_factor``, down to ``min_friction_share`` of where it started), so its fingertips
        squeeze harder."""
        if self.drops < self.o.firmer_after or self.goal.level not in self.o.firmer_levels:
            return
        mu = max(self.friction * self.o.drop_friction_factor, self.friction0 * self.o.min_friction_share)
        if mu < self.friction:
            self.friction = mu
            control = dataclasses.replace(self.o.control, friction=mu)
            self.ctrl = GraspController(self.robot, self.sim.obj.mass, mu, control)
            self.log(f"firmer grip: friction {mu:.3f} assumed")

    def try_push(self, q_home: Array) -> bool:
        """Where no grasp exists: plan a push of the resting object towards the arena's centre
        (:func:`~rrc_opt.planning.push.plan_push`, its work charged as planning time) and carry it out, the
        fingers home after it; False when there is none to make."""
        o = self.o.push
        pose = self.sim.object_pose()
        v = self.sim.object_velocity()
        if self.pushes >= o.max_pushes or math.sqrt(v @ v) >= 0.01:
            return False
        clock = WorkClock()
        push = plan_push(self.robot, self.planner.collision, pose, q_home, options=o, clock=clock)
        if self.o.count_planning_time and clock.now() > 0.0:
            self.planning_time += clock.now()
            self.hold(self.sim.joint_positions().copy(), clock.now())
        if push is None:
            return False
        self.pushes += 1
        self.log(f"push {self.pushes}: finger {push.finger}, {1e3 * push.distance:.0f} mm towards "
                 f"{np.round(push.direction[:2], 2).tolist()}")
        self.push(push)
        self.release(None, q_home)
        return True

    def push(self, push: Push) -> None:
        """Carry out ``push``: the tip down onto its start from above, along the push at ``push.speed``, then
        back off the object and up. Stops early when the object leaves the push's line by more than its
        smallest half size (the tip slid off it), and backs off from there."""
        q = self.sim.joint_positions().copy()
        self.free_move([q, push.above, push.path[0]], self.o.approach_time)
        u, c0 = push.direction, self.sim.object_pose().position
        off_line = float(np.min(self.sim.obj.half_size))
        n = max(1, int(round(push.distance / (len(push.path) - 1) / self.o.push.speed / self.dt)))
        q = push.path[0]
        for a, b in itertools.pairwise(push.path):
            dq = (b - a) / (n * self.dt)
            for i, k in self.periods(n):
                self.step(a + (i / n) * (b - a), dq, n=k)
            q = b
            d = self.pose.position - c0
            if abs(d[0] * u[1] - d[1] * u[0]) > off_line:
                break
        back = None if q is push.path[-1] else back_off(self.robot, push.finger, q, u, self.o.push)  # stopped early
        self.free_move([q, push.back if back is None else back], self.o.approach_time)

    def preliminary_target(self, goal: Goal) -> tuple[Goal, str] | None:
        """The preliminary goal the object would be moved to and released at first, with the event's text,
        or None: a goal on the floor at the centre (move-to-centre; at level 4 also aligned with ``goal``)."""
        pose = self.sim.object_pose()
        obj = self.sim.obj
        if self.preliminary >= self.o.max_preliminary or self.set_down:
            return None
        if goal.level == 4 and self.o.align_tolerance is not None:
            # The cube: face and yaw; the cuboid: yaw. In steps the grasps can make (tilts, turns).
            steps = alignment_steps(pose.orientation, goal.pose.orientation, obj)
            centre = [0.0, 0.0, float(obj.min_height)]
            if steps and goal_cost(Goal(Pose(centre, steps[-1]), 4, obj))(
                    pose.position, pose.orientation) > self.o.align_tolerance:
                return Goal(Pose(centre, steps[0]), 4, obj), (
                    f"aligning the object with the goal at the centre ({len(steps)} step"
                    f"{'s' if len(steps) > 1 else ''} to go)")
        if (self.o.centre_radius is not None and goal.level > 1
                and math.hypot(pose.position[0], pose.position[1]) > self.o.centre_radius):
            return Goal(Pose([0.0, 0.0, float(obj.min_height)]), 1, obj), "moving the object to the centre"
        return None

    def preliminary_goal(self, goal: Goal) -> Goal:
        """The goal of the next plan: :meth:`preliminary_target` (counted and logged), or ``goal``."""
        found = self.preliminary_target(goal)
        if found is None:
            return goal
        self.preliminary += 1
        self.log(found[1])
        return found[0]

    def run(self) -> None:
        """The episode (see the module docstring), with the scene's joint PD on for its duration."""
        sim = self.sim
        gains = sim.pd_gains
        sim.set_pd_gains(self._kp, self._kd)
        try:
            self._run()
        finally:
            sim.set_pd_gains(*gains)
            self.sum_costs()

    def hold_still(self) -> None:
        """Hold the fingers where they are until the episode ends (after a failure of the loop)."""
        sim = self.sim
        gains = sim.pd_gains
        sim.set_pd_gains(self._kp, self._kd)
        q = sim.joint_positions().copy()
        try:
            with contextlib.suppress(EpisodeOver):
                while True:
                    self.step(q)
        finally:
            sim.set_pd_gains(*gains)
            self.sum_costs()

    def _run(self) -> None:
        q_home = self.sim.joint_positions().copy()
        q_step = q_home if self.o.home_between_steps else None  # where the fingers go after a preliminary step
        final_goal = self.goal
        uncounted = 0  # plans from outside the workspace (they do not count towards max_plans)
        while len(self.plans) - uncounted < self.o.max_plans:
            # Straight to the goal first where a move-to-centre or an align step would come next.
            direct = (self.o.goes_direct(self.sim.obj.name) and not self.direct_failed and not self.direct_dropped
                      and self.preliminary_target(final_goal) is not None)
            target = final_goal if direct else self.preliminary_goal(final_goal)
            centring = target is not final_goal
            plan = self.plan(self.carried(target), centring, direct)
            if self.rejected(plan, direct):
                # Not from here: move-to-centre or align next (this plan does not count towards max_plans).
                self.direct_failed = True
                uncounted += 1
                continue
            if plan.status == "at_goal" or (plan.found and plan.stats.timing_status == "no_motion"):
                if centring:  # close enough to the preliminary goal: on to the goal itself
                    self.preliminary = self.o.max_preliminary
                    continue
                self.log("the object lies in the goal region; waiting")
                if self.wait_released(target):
                    return
                continue
            if plan.status == "start_infeasible":  # e.g. lying on a fingertip or against the wall
                self.log(f"the object lies outside the workspace ({plan.stats.start_violation}); "
                         "fingers home, waiting")
                uncounted += 1
                self.release(None, q_home)
                if not self.try_push(q_home):  # e.g. leaning on the wall: pushed off it, it falls into the arena
                    self.hold(q_home, 0.5)
                continue
            if plan.status == "no_feasible_grasp" and self.try_push(q_home):
                continue
            if not plan.found or plan.trajectory is None or plan.grasp is None or plan.grasp.q is None:
                self.log("no executable plan; waiting")
                self.hold(self.sim.joint_positions().copy(), 0.5)
                continue
            ex = _Executable(plan, plan.grasp, plan.grasp.q, plan.trajectory)
            self.approach(ex)
            self.log("grasped")
            if self.track(ex):
                if plan.set_down_pose is not None:  # a regrasp: set the object down, then plan again
                    if self.place(ex, float(plan.positions[-1][2] - plan.set_down_pose.position[2])):
                        self.log("set down for a regrasp")
                        self.release_for_next(ex.grasp, q_step)
                        self.set_down = True
                        continue
                elif self.goal_is_carried(target):
                    kept, q_held, held = True, ex.end_q, Pose(*ex.end_pose)
                    if not centring and self.o.place_adjust_time > 0.0:  # above the goal first, then down
                        above = self.carried(target).pose.position
                        kept, q_held, held = self.hold_adjusting(ex, above, self.o.place_adjust_time,
                                                                 self.o.place_tolerance, horizontal=True,
                                                                 level=self.o.place_level)
                    if kept and self.place(ex, self.carry_height(target), q_held, held):
                        if centring:
                            self.release_for_next(ex.grasp, q_step)
                            continue
                        self.release(ex.grasp, q_home)
                        self.log("placed at the goal; waiting")
                        if self.wait_released(target):
                            return
                        continue
                elif centring:
                    self.log("at the centre; releasing")
                    self.release_for_next(ex.grasp, q_step)
                    continue
                else:
                    self.log("trajectory done; holding")
                    if self.hold_at_goal(ex):
                        return
            self.set_down = False
            self.direct_failed = False  # from where the object falls, a plan straight to the goal may work
            if self.stalled:
                self.stalled = False
                self.log("held away from the goal and no nearer to it; letting go to try again")
                self.release(ex.grasp, q_home)
                continue
            self.drops += 1
            self.firmer_grip()
            if direct:  # no more shortcuts: move-to-centre and align from now on
                self.direct_dropped = True
            self.log("object dropped; releasing")
            self.release(ex.grasp, q_home)
        self.log(f"{self.o.max_plans} plans used; holding still")
        self.gave_up_at = self.steps * self.dt
        self.hold(self.sim.joint_positions().copy(), self.o.duration)
