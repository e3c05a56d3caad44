"""The episode loop: plan, approach, grasp, track, hold, and re-plan after a drop, in MuJoCo at 1 kHz.

:func:`plan_and_execute` runs one RRC episode (by default 2 minutes of
simulated time) on a :class:`~rrc_opt.model.mujoco_scene.MujocoScene`:

1. **plan** a grasp and a timed trajectory from the current state
   (:meth:`~rrc_opt.planning.Planner.plan`). With ``count_planning_time`` the
   robot holds still in the simulation for as long as planning took, as the
   real robot would;
2. **approach**: the active fingertips move above their pre-grasp points
   (``approach_clearance`` outside the contacts along their normals, lifted by
   ``approach_lift``), down to them and in to the contacts (minimum-jerk joint
   moves of ``approach_time`` each; inactive fingers stay where they are);
3. **grasp**: the fingertip forces ramp up over ``grasp_ramp``;
4. **track** the trajectory at 1 kHz with :class:`~.controller.GraspController`
   (the trajectory's object pose and velocity, by finite differences, are the
   reference of the object-pose feedback); the object is **dropped** when it is
   farther than ``drop_distance`` from where the trajectory has it;
5. **hold** the object at the goal until the episode ends, moving the
   fingertips by ``tip_gain`` x the remaining position error every
   ``tip_period`` (tip adjustment) and, at level 4, turning them about the
   object's centre by ``tip_rotation_gain`` x the remaining orientation error
   (the long-axis error for the cuboid; at most ``tip_max_rotation`` per
   adjustment), with the same drop test against the held pose. The held pose
   (moved along with the tips) is the reference of the object-pose feedback;
6. after a drop: **release** (forces off, the tips back along their normals
   and up, the fingers to the start configuration), wait until the object rests
   (at most ``settle_time``), and plan again from there, at most ``max_plans``
   plans per episode.

Goals on the floor (level 1, and move-to-centre) are planned
``carry_height`` higher: the object is carried, lowered onto the floor and
released, and the fingers wait clear of it (a new plan starts when the object
leaves the goal by ``drop_distance``).

A regrasp plan (:attr:`~rrc_opt.planning.Plan.then`) is executed in two turns
of the loop: the object is carried to the via pose, set down and released, and
the next plan starts from where it lies (no move-to-centre or align before it).

Move-to-centre and align (the RRC 2020 system's primitives, here planned like
any other motion): while the object lies farther than ``centre_radius`` from
the arena's centre, and the goal is above level 1, the plan goes to the centre
of the floor (a level-1 goal) and the object is released there; grasps are
easier to find at the centre. At level 4 the object is first brought to the
centre resting in the orientation nearest the goal's (yaw and face down for the
cube, yaw for the cuboid: :func:`~rrc_opt.task.resting_orientation`) unless it
lies within ``align_tolerance`` (RRC cost) of that already, in steps that one
grasp can make (90 degree tilts and bounded turns about the vertical, each
planned, carried out and released: :func:`~rrc_opt.task.alignment_steps`).

The reward is the RRC one: minus the sum over all control steps of the
per-step cost (:func:`~rrc_opt.evaluate_state`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from .._checks import number
from ..errors import InvalidInputError
from ..geometry import Pose, rotation_error
from ..grasp.grasp import Grasp
from ..model.mujoco_scene import MujocoScene, build_scene
from ..model.trifinger import TriFinger
from ..planning import Plan, Planner, PlanOptions, planner_for
from ..planning.alignment import alignment_steps
from ..task import Goal, State, goal_cost
from .controller import ControlOptions, GraspController, ObjectReference

__all__ = ["EpisodeOptions", "EpisodeResult", "plan_and_execute"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())


@dataclass(frozen=True)
class EpisodeOptions:
    """Options of :func:`plan_and_execute` (validated when built). Times in seconds of simulated time.

    Attributes:
        duration: episode length [s] (RRC: 120 s = 120 000 control steps).
        plan: :class:`~rrc_opt.planning.PlanOptions` of every plan (its seed is offset per re-plan).
        control: :class:`~.controller.ControlOptions`.
        approach_time: duration of each approach move [s].
        approach_clearance: distance [m] of the pre-grasp fingertips from the contacts, along the normals.
        approach_lift: height [m] above the pre-grasp points the fingertips come from.
        grasp_ramp: time [s] over which the fingertip forces ramp up (and down when releasing).
        drop_distance: object position error [m] beyond which the object counts as dropped.
        settle_time: longest wait [s] for the object to come to rest after a drop.
        max_plans: plans per episode at most (plans from an object outside the workspace, e.g. lying on a
            fingertip, do not count: the fingers go home and the next plan starts when it has settled).
        tip_period: period [s] of the tip adjustment while holding (0 switches it off).
        tip_gain: share of the remaining position error corrected per adjustment.
        tip_rotation_gain: share of the remaining orientation error corrected per adjustment (level 4 only).
        tip_max_rotation: largest turn of the tips per adjustment [rad].
        count_planning_time: hold the robot still for as long as each plan took (wall time).
        centre_radius: an object whose centre is farther than this [m] from the arena's centre is
            first moved to the centre of the floor and released (move-to-centre; None: never).
        align_tolerance: at level 4, an object whose RRC cost against the goal's resting orientation at
            the centre exceeds this is first moved there and released (align; None: never).
        max_preliminary: move-to-centre and align plans per episode at most; then the plans go to the goal.
        carry_height: a goal on the floor (level 1, and move-to-centre) is planned this much [m] higher; the
            object is then lowered onto the floor and released (0: plan along the floor).
    """

    duration: float = 120.0
    plan: PlanOptions = field(default_factory=PlanOptions)
    control: ControlOptions = field(default_factory=ControlOptions)
    approach_time: float = 0.4
    approach_clearance: float = 0.03
    approach_lift: float = 0.05
    grasp_ramp: float = 0.2
    drop_distance: float = 0.03
    settle_time: float = 1.0
    max_plans: int = 12
    tip_period: float = 0.15
    tip_gain: float = 0.5
    tip_rotation_gain: float = 0.5
    tip_max_rotation: float = 0.1
    count_planning_time: bool = True
    centre_radius: float | None = 0.06
    align_tolerance: float | None = 0.05
    carry_height: float = 0.015
    max_preliminary: int = 5

    def __post_init__(self):
        if not isinstance(self.plan, PlanOptions):
            raise InvalidInputError(f"plan must be PlanOptions, got {type(self.plan).__name__}")
        if not isinstance(self.control, ControlOptions):
            raise InvalidInputError(f"control must be ControlOptions, got {type(self.control).__name__}")
        for name in ("duration", "approach_time", "grasp_ramp", "drop_distance", "settle_time"):
            number(getattr(self, name), f"EpisodeOptions.{name}", strict=True)
        for name in ("approach_clearance", "approach_lift", "tip_period", "carry_height", "tip_max_rotation"):
            number(getattr(self, name), f"EpisodeOptions.{name}")
        for name in ("centre_radius", "align_tolerance"):
            if getattr(self, name) is not None:
                number(getattr(self, name), f"EpisodeOptions.{name}")
        for name in ("tip_gain", "tip_rotation_gain"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not 0.0 <= v <= 1.0:
                raise InvalidInputError(f"EpisodeOptions.{name} must lie in [0, 1], got {v!r}")
        for name, low in (("max_plans", 1), ("max_preliminary", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise InvalidInputError(f"EpisodeOptions.{name} must be an integer >= {low}, got {v!r}")


@dataclass
class EpisodeResult:
    """Outcome of :func:`plan_and_execute`.

    Attributes:
        reward: minus the sum of the per-step RRC cost over the episode.
        steps: control steps run (1 ms each).
        final_pose: the object's pose at the end; final_cost: its per-step cost.
        plans: every :class:`~rrc_opt.planning.Plan` made, in order.
        drops: how many times the object was dropped.
        events: ``(simulated time [s], what happened)`` in order.
        wall_time: wall time [s] per part: ``planning``, ``simulation`` (control and physics), ``total``.
        cost_trace: (m, 2) simulated time [s] and per-step cost, every 10 ms.
    """

    reward: float
    steps: int
    final_pose: Pose
    final_cost: float
    plans: list = field(default_factory=list)
    drops: int = 0
    events: list = field(default_factory=list)
    wall_time: dict = field(default_factory=dict)
    cost_trace: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))

    @property
    def mean_cost(self) -> float:
        return -self.reward / max(self.steps, 1)

    def __repr__(self):
        return (f"EpisodeResult(reward={self.reward:.1f}, steps={self.steps}, final_cost={self.final_cost:.4f}, "
                f"plans={len(self.plans)}, drops={self.drops})")


def orientation_correction(pose: Pose, goal: Goal) -> np.ndarray:
    """(3,) rotation vector [rad], world frame, that turns ``pose`` to ``goal``'s orientation: the full
    rotation for the cube, the shortest turn of the long axis (object y) onto the goal's for the cuboid."""
    if not goal.obj.long_axis_cost:
        return rotation_error(goal.pose.orientation, pose.orientation)
    a, b = pose.rotation[:, 1], goal.pose.rotation[:, 1]
    axis = np.cross(a, b)
    s = float(np.linalg.norm(axis))
    angle = math.atan2(s, float(a @ b))
    return axis * (angle / s) if s > 1e-9 else np.zeros(3)


class _EpisodeOver(Exception):
    """Raised inside the loop when the episode's steps are used up."""


class _Runner:
    def __init__(self, sim: MujocoScene, goal: Goal, options: EpisodeOptions, planner: Planner):
        self.sim, self.goal, self.o = sim, goal, options
        self.planner = planner
        self.robot: TriFinger = planner.robot
        self.ctrl = GraspController(self.robot, sim.obj.mass, sim.obj.friction, options.control)
        c = options.control
        self.feedback = bool(c.kp_pos or c.kd_pos or c.kp_rot or c.kd_rot)  # object-pose references needed
        self.cost = goal_cost(goal)
        self.n_steps = int(round(options.duration / sim.model.opt.timestep))
        self.dt = float(sim.model.opt.timestep)
        self.steps = 0
        self.pose = sim.object_pose()  # the object's pose after the last step
        self.total_cost = 0.0
        self.trace: list = []
        self.events: list = []
        self.plans: list = []
        self.drops = 0
        self.preliminary = 0  # move-to-centre and align plans made
        self.set_down = False  # the object was set down for a regrasp (and not dropped since)
        self.t_plan = 0.0

    # -------------------------------------------------------------- stepping
    def log(self, text: str) -> None:
        self.events.append((self.steps * self.dt, text))
        logger.info("t=%.3f s: %s", self.steps * self.dt, text)

    def object_velocity(self) -> np.ndarray:
        """(6,) measured object velocity, linear [m/s] and angular [rad/s], both world frame."""
        v = self.sim.object_velocity()
        v[3:] = self.pose.rotation @ v[3:]  # MuJoCo gives the angular part in the object frame
        return v

    def step(self, q_ref, dq_ref=None, ddq_ref=None, grasp=None, acc=None, force_scale=1.0,
             reference: ObjectReference | None = None) -> Pose:
        if self.steps >= self.n_steps:
            raise _EpisodeOver
        sim = self.sim
        vel = self.object_velocity() if reference is not None else None
        tau = self.ctrl.torques(sim.joint_positions(), sim.joint_velocities(), q_ref, dq_ref, ddq_ref, grasp,
                                self.pose, acc, force_scale, vel, reference)
        sim.set_torques(tau)
        sim.step()
        self.steps += 1
        self.pose = pose = sim.object_pose()
        c = self.cost(pose.position, pose.orientation)
        self.total_cost += c
        if self.steps % 10 == 0:
            self.trace.append((self.steps * self.dt, c))
        return pose

    def hold(self, q_ref, duration: float, grasp=None) -> None:
        for _ in range(max(1, int(round(duration / self.dt)))):
            self.step(q_ref, grasp=grasp)

    def move(self, q0, q1, duration: float, grasp=None, force_scale=0.0) -> None:
        """Minimum-jerk joint move from q0 to q1."""
        n = max(1, int(round(duration / self.dt)))
        d = q1 - q0
        for i in range(1, n + 1):
            u = i / n
            s = u**3 * (10 - 15 * u + 6 * u * u)
            sd = 30 * u * u * (1 - u) ** 2 / duration
            sdd = 60 * u * (1 - u) * (1 - 2 * u) / duration**2
            self.step(q0 + s * d, sd * d, sdd * d, grasp, None, force_scale)

    # -------------------------------------------------------------- phases
    def state(self) -> State:
        sim = self.sim
        return State(sim.joint_positions().copy(), sim.joint_velocities().copy(), sim.object_pose(), sim.obj)

    def plan(self, preliminary: bool = False) -> Plan:
        k = len(self.plans)
        # After a set-down for a regrasp, plan straight on (no regrasp after a regrasp); move-to-centre and
        # align steps are single grasps (on a failure the next plan starts from where the object lies).
        extra = {"regrasp": "never"} if self.set_down or preliminary else {}
        opts = dataclasses.replace(self.o.plan, seed=self.o.plan.seed + 1000 * k, **extra)
        t = time.perf_counter()
        plan = self.planner.plan(self.state(), self.goal, opts)
        dt = time.perf_counter() - t
        self.t_plan += dt
        self.plans.append(plan)
        self.log(f"plan {k + 1}: {plan.status} by {plan.produced_by or '-'}, cost {plan.cost:.4f}, "
                 f"{1e3 * plan.stats.get('time_total', dt):.0f} ms")
        if self.o.count_planning_time:
            self.hold(self.sim.joint_positions().copy(), dt)
        return plan

    def approach(self, grasp: Grasp, pose: Pose) -> None:
        q = self.sim.joint_positions().copy()
        act = grasp.active
        pre = (grasp.points - grasp.normals * (grasp.tip_radius + self.o.approach_clearance)) @ pose.rotation.T + pose.position
        legs = []
        seed = q
        for targets in (pre + [0.0, 0.0, self.o.approach_lift], pre):
            r = self.robot.ik(targets, seed=seed, active=act)
            if r.found:
                legs.append(r.q)
                seed = r.q
        legs.append(grasp.q)
        for q1 in legs:
            q1 = np.where(np.repeat(act, 3), q1, q)
            self.move(q, q1, self.o.approach_time)
            q = q1
        self.hold(q, self.o.grasp_ramp)  # let the tips settle on the contacts
        n = max(1, int(round(self.o.grasp_ramp / self.dt)))
        for i in range(1, n + 1):
            self.step(q, grasp=grasp, force_scale=i / n)

    def track(self, plan: Plan) -> bool:
        """Follow the trajectory; False when the object was dropped."""
        S = plan.trajectory.sample(1.0 / self.dt)
        P, Q = S["positions"], S["quaternions"]
        acc = np.zeros_like(P)
        vel = np.zeros((len(P), 6))  # reference velocity: linear, angular (world), forward differences
        if len(P) >= 3:
            acc[1:-1] = (P[2:] - 2 * P[1:-1] + P[:-2]) / self.dt**2
        if self.feedback:
            for i in range(len(P) - 1):
                vel[i, :3] = (P[i + 1] - P[i]) / self.dt
                vel[i, 3:] = rotation_error(Q[i + 1], Q[i]) / self.dt
        g = plan.grasp
        for i in range(len(S["t"])):
            ref = ObjectReference(Pose(P[i], Q[i]), vel[i], acc[i]) if self.feedback else None
            pose = self.step(S["q"][i], S["dq"][i], S["ddq"][i], g, acc[i], reference=ref)
            if np.linalg.norm(pose.position - P[i]) > self.o.drop_distance:
                return False
        return True

    def hold_at_goal(self, plan: Plan) -> bool:
        """Hold until the episode ends, adjusting the tips; False when the object was dropped."""
        g = plan.grasp
        q_ref = plan.trajectory.q(plan.trajectory.duration).copy()
        p_ref, quat_ref = plan.trajectory.object_pose(plan.trajectory.duration)
        held = Pose(p_ref, quat_ref)  # where the tips' reference holds the object
        period = max(1, int(round(self.o.tip_period / self.dt))) if self.o.tip_period > 0 else 0
        turn = self.o.tip_rotation_gain if self.goal.level == 4 else 0.0
        i = 0
        while True:
            pose = self.step(q_ref, grasp=g, reference=ObjectReference(held) if self.feedback else None)
            i += 1
            if np.linalg.norm(pose.position - held.position) > self.o.drop_distance:
                return False
            if period and i % period == 0 and (self.o.tip_gain > 0 or turn > 0):
                shift = self.o.tip_gain * (self.goal.pose.position - pose.position)
                tips = self.robot.fingertip_positions(q_ref)
                quat = held.orientation
                if turn > 0:  # turn the tips about the object's centre
                    rotvec = turn * orientation_correction(pose, self.goal)
                    rotvec *= min(1.0, self.o.tip_max_rotation / max(float(np.linalg.norm(rotvec)), 1e-12))
                    turn_by = Rotation.from_rotvec(rotvec)
                    tips = turn_by.apply(tips - pose.position) + pose.position
                    quat = (turn_by * Rotation.from_quat(quat)).as_quat()
                r = self.robot.ik(tips + shift, seed=q_ref, active=g.active)
                if r.found and np.max(np.abs(r.q - q_ref)) < 0.2:
                    q_ref = r.q
                    held = Pose(held.position + shift, quat)

    def goal_is_carried(self, goal: Goal) -> bool:
        return goal.level == 1 and self.o.carry_height > 0.0

    def carried(self, goal: Goal) -> Goal:
        """The goal to plan to: a goal on the floor (level 1) raised by ``carry_height``, so that the object
        is carried, not dragged over the floor; other goals unchanged."""
        if not self.goal_is_carried(goal):
            return goal
        p = goal.pose.position + [0.0, 0.0, self.o.carry_height]
        return Goal(Pose(p, goal.pose.orientation), 3, goal.obj)

    def place(self, plan: Plan, height: float) -> bool:
        """Lower the held object by ``height`` [m] onto the floor; False when it was dropped."""
        q = plan.trajectory.q(plan.trajectory.duration).copy()
        tips = self.robot.fingertip_positions(q) - [0.0, 0.0, height]
        r = self.robot.ik(tips, seed=q, active=plan.grasp.active)
        if r.found:
            self.move(q, np.where(np.repeat(plan.grasp.active, 3), r.q, q), self.o.approach_time, plan.grasp, 1.0)
        p_end = plan.trajectory.object_pose(plan.trajectory.duration)[0] - [0.0, 0.0, height]
        return bool(np.linalg.norm(self.sim.object_pose().position - p_end) <= self.o.drop_distance)

    def wait_released(self, goal: Goal) -> bool:
        """Keep the fingers still until the episode ends; False when the object leaves the goal (re-plan)."""
        q = self.sim.joint_positions().copy()
        i = 0
        while True:
            pose = self.step(q)
            i += 1
            if i % 100 == 0 and np.linalg.norm(pose.position - goal.pose.position) > self.o.drop_distance:
                return False

    def release(self, grasp: Grasp | None, q_back) -> None:
        """Forces off, the active tips back along their normals and up, the fingers to ``q_back``; then
        wait (at most ``settle_time``) for the object to rest."""
        q = self.sim.joint_positions().copy()
        if grasp is not None:
            n = max(1, int(round(self.o.grasp_ramp / self.dt)))
            pose = self.sim.object_pose()
            for i in range(n):
                self.step(q, grasp=grasp, force_scale=1.0 - (i + 1) / n)
            out = (grasp.normals @ pose.rotation.T) * self.o.approach_clearance  # inward normals: step back
            tips = self.robot.fingertip_positions(q)
            for targets in (tips - out, tips - out + [0.0, 0.0, self.o.approach_lift]):
                r = self.robot.ik(targets, seed=q, active=grasp.active)
                if r.found:
                    q1 = np.where(np.repeat(grasp.active, 3), r.q, q)
                    self.move(q, q1, self.o.approach_time)
                    q = q1
        self.move(q, q_back, 2 * self.o.approach_time)
        t_end = self.steps * self.dt + self.o.settle_time
        while self.steps * self.dt < t_end:
            self.step(q_back)
            if np.linalg.norm(self.sim.object_velocity()) < 0.01:
                break

    def preliminary_goal(self, goal: Goal) -> Goal:
        """The goal of the next plan: ``goal``, or a goal on the floor at the centre that the object is
        moved to and released at first (move-to-centre; for level 4 also aligned with ``goal``)."""
        pose = self.sim.object_pose()
        obj = self.sim.obj
        if self.preliminary >= self.o.max_preliminary or self.set_down:
            return goal
        if goal.level == 4 and self.o.align_tolerance is not None:
            # The cube: face and yaw; the cuboid: yaw. In steps the grasps can make (tilts, turns).
            steps = alignment_steps(pose.orientation, goal.pose.orientation, obj)
            centre = [0.0, 0.0, float(obj.min_height)]
            if steps and goal_cost(Goal(Pose(centre, steps[-1]), 4, obj))(
                    pose.position, pose.orientation) > self.o.align_tolerance:
                self.preliminary += 1
                self.log(f"aligning the object with the goal at the centre ({len(steps)} step"
                         f"{'s' if len(steps) > 1 else ''} to go)")
                return Goal(Pose(centre, steps[0]), 4, obj)
        if (self.o.centre_radius is not None and goal.level > 1
                and math.hypot(pose.position[0], pose.position[1]) > self.o.centre_radius):
            self.preliminary += 1
            self.log("moving the object to the centre")
            return Goal(Pose([0.0, 0.0, float(obj.min_height)]), 1, obj)
        return goal

    def run(self) -> None:
        q_home = self.sim.joint_positions().copy()
        final_goal = self.goal
        uncounted = 0  # plans from outside the workspace (they do not count towards max_plans)
        while len(self.plans) - uncounted < self.o.max_plans:
            target = self.preliminary_goal(final_goal)
            centring = target is not final_goal
            self.goal = self.carried(target)
            plan = self.plan(centring)
            self.goal = final_goal
            if plan.status == "at_goal" or (plan.found and plan.stats.get("timing_status") == "no_motion"):
                if centring:  # close enough to the preliminary goal: on to the goal itself
                    self.preliminary = self.o.max_preliminary
                    continue
                self.log("the object lies in the goal region; waiting")
                if self.wait_released(target):
                    return
                continue
            if plan.status == "start_infeasible":  # e.g. lying on a fingertip or against the wall
                self.log(f"the object lies outside the workspace ({plan.stats.get('start_violation', '')}); "
                         "fingers home, waiting")
                uncounted += 1
                self.release(None, q_home)
                self.hold(q_home, 0.5)
                continue
            if not plan.found or plan.trajectory is None:
                self.log("no executable plan; waiting")
                self.hold(self.sim.joint_positions().copy(), 0.5)
                continue
            self.approach(plan.grasp, plan.poses[0])
            self.log("grasped")
            if self.track(plan):
                if plan.then is not None:  # a regrasp: set the object down at the via pose, then plan again
                    if self.place(plan, float(plan.positions[-1][2] - plan.via.position[2])):
                        self.log("set down for a regrasp")
                        self.release(plan.grasp, q_home)
                        self.set_down = True
                        continue
                elif self.goal_is_carried(target):
                    if self.place(plan, self.o.carry_height):
                        self.release(plan.grasp, q_home)
                        if centring:
                            continue
                        self.log("placed at the goal; waiting")
                        if self.wait_released(target):
                            return
                        continue
                elif centring:
                    self.log("at the centre; releasing")
                    self.release(plan.grasp, q_home)
                    continue
                else:
                    self.log("trajectory done; holding")
                    if self.hold_at_goal(plan):
                        return
            self.drops += 1
            self.set_down = False
            self.log("object dropped; releasing")
            self.release(plan.grasp, q_home)
        self.log(f"{self.o.max_plans} plans used; holding still")
        self.hold(self.sim.joint_positions().copy(), self.o.duration)


def plan_and_execute(state: State, goal: Goal, *, options: EpisodeOptions | None = None,
                     sim: MujocoScene | None = None) -> EpisodeResult:
    """Run one episode from ``state`` towards ``goal`` on the MuJoCo simulation (see the module docstring).

    Args:
        state: the start: joints (9,) [rad], joint velocities, the object's pose (resting).
        goal: the :class:`~rrc_opt.Goal` (pose, level, object).
        options: :class:`EpisodeOptions` (default: a 2-minute episode).
        sim: a :class:`~rrc_opt.model.mujoco_scene.MujocoScene` of the goal's object; built when None.
            It is reset to ``state``.

    Returns:
        An :class:`EpisodeResult` with the reward, the final pose, the plans and the log of events.
    """
    options = options or EpisodeOptions()
    if not isinstance(options, EpisodeOptions):
        raise InvalidInputError(f"options must be EpisodeOptions, got {type(options).__name__}")
    if not isinstance(state, State) or not isinstance(goal, Goal):
        raise InvalidInputError("plan_and_execute needs a State and a Goal")
    if state.obj != goal.obj:
        raise InvalidInputError(f"state is for the {state.obj.name}, goal for the {goal.obj.name}")
    t0 = time.perf_counter()
    if sim is None:
        sim = build_scene(goal.obj)
    elif not isinstance(sim, MujocoScene) or sim.obj != goal.obj:
        raise InvalidInputError(f"sim must be a MujocoScene of the {goal.obj.name}")
    sim.reset(state.q, state.dq, state.object_pose)
    planner = planner_for(goal.obj)
    if options.plan.mode != "rrt_only":
        planner.prepare(options.plan)  # the one-off CasADi builds stay off the simulated clock
    runner = _Runner(sim, goal, options, planner)
    try:
        runner.run()
    except _EpisodeOver:
        pass
    runner.log("episode over")
    pose = sim.object_pose()
    total = time.perf_counter() - t0
    return EpisodeResult(
        reward=-runner.total_cost,
        steps=runner.steps,
        final_pose=pose,
        final_cost=float(runner.cost(pose.position, pose.orientation)),
        plans=runner.plans,
        drops=runner.drops,
        events=runner.events,
        wall_time={"planning": runner.t_plan, "simulation": total - runner.t_plan, "total": total},
        cost_trace=np.array(runner.trace).reshape(-1, 2),
    )
