"""The episode loop: plan, approach, grasp, track, hold, and re-plan after a drop, in MuJoCo at 1 kHz.

:func:`plan_and_execute` runs one RRC episode (by default 2 minutes of
simulated time) on a :class:`~rrc_opt.model.platform.Platform`: the embedded MuJoCo simulation
(:class:`~rrc_opt.model.mujoco_scene.MujocoScene`, the default) or the organisers' PyBullet simulator
(:class:`~rrc_opt.model.pybullet_platform.PyBulletPlatform`):

1. **plan** a grasp and a timed trajectory from the current state
   (:meth:`~rrc_opt.planning.Planner.plan`). With ``count_planning_time`` the
   robot holds still in the simulation for as long as planning took, as the
   real robot would; after a move-to-centre, align or set-down step
   (``plan_during_release``), the plan is made from the state as the fingers
   let go and runs while they back off (and go home, with
   ``home_between_steps``), and the robot holds still only for
   what is left of its time; otherwise (``approach_while_planning``) the
   fingers set off towards the first grasp the planner tries as soon as it
   picks it;
2. **approach**: the active fingertips move above their pre-grasp points
   (``approach_clearance`` outside the contacts along their normals, lifted by
   ``approach_lift``; half or a quarter of both for a finger that cannot reach
   them; never lower than a tip radius and 3 mm above the floor), down to them
   and in to the contacts (inactive fingers stay where they are). The way there is
   checked against the object and the other fingers (capsule model, every 5 ms);
   one that hits them goes over the object instead, the tips 2 cm above its top
   (at staggered heights where they would meet). A contact lower than the
   pre-grasp points is approached at their height and reached as the tips settle:
   a tip dragged over the floor is held back by its friction;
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
   (moved along with the tips) is the reference of the object-pose feedback.
   An object held away from the goal that comes no nearer it for
   ``stall_time`` is let go and planned for again where that is worth its cost
   (``retry_cost``);
6. after a drop: **release** (forces off, the tips back along their normals
   and up, the fingers to the start configuration), wait until the object rests
   (at most ``settle_time``), and plan again from there, at most ``max_plans``
   plans per episode; from the ``firmer_after``-th drop on, each drop makes the
   controller assume less friction (``drop_friction_factor``), so it squeezes harder;
7. where a plan finds no grasp at all (the object near the rim, where one finger
   alone reaches it, or a cuboid standing on an end), or the object lies outside
   the workspace (leaning on the wall), **push** the resting object out of that
   place with one fingertip (:func:`~rrc_opt.planning.push.plan_push`: a standing
   cuboid topples, a leaning one falls off the wall; at most ``push.max_pushes``
   times) and plan again.

Goals on the floor (level 1, and move-to-centre) are planned
``carry_height`` (``centre_carry_height``) higher: the object is carried, lowered onto the floor and
released, and the fingers wait clear of it (a new plan starts when the object
leaves the goal by ``drop_distance``).

A regrasp plan (:attr:`~rrc_opt.planning.Plan.follow_up`) is executed in two turns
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
After each such step (and a regrasp's set-down) the fingers go home before the
next approach, or, without ``home_between_steps``, stay where they backed off to.

The reward is the RRC one: minus the sum over all simulation steps (1 kHz) of the
per-step cost (:func:`~rrc_opt.evaluate_state`).
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .._checks import instance
from ..clock import WORK_COSTS
from ..errors import InvalidInputError
from ..geometry import Pose
from ..model.mujoco_scene import MujocoScene
from ..model.observation import ObservedPlatform, observation_model
from ..model.perturb import FaultyPlatform, apply_physics
from ..model.platform import PLATFORMS, Platform, make_platform
from ..planning import Plan, planner_for, roadmap_for
from ..task import Goal, State
from .options import EpisodeOptions
from .runner import EpisodeOver, EpisodeRunner, orientation_correction

__all__ = ["EpisodeOptions", "EpisodeResult", "plan_and_execute", "orientation_correction", "max_plan_wait",
           "PLAN_OVERRUN"]

PLAN_OVERRUN = 0.05
"""How far past its budget [s] a plan may run on the work clock: the last unit of work it started (an RRT
step, a shortcut, a timing) ends within a few milliseconds."""


def max_plan_wait(options: EpisodeOptions) -> float:
    """The longest the robot stands still waiting for one plan [s] with ``options`` on the work clock: the
    plan's budget, the planning loop's fixed cost and :data:`PLAN_OVERRUN`. With
    ``approach_while_planning`` it usually waits only until the planner picks its first grasp."""
    return float(options.plan.budget + WORK_COSTS.plan + PLAN_OVERRUN)

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())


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
        planning_time: simulated time [s] charged for planning (the plans' time on their planning clock,
            :attr:`~rrc_opt.planning.PlanStats.work_time`, less what ran during a release): the robot stood
            still for it, or (``approach_while_planning``) moved towards the first grasp tried for part of it.
        cost_trace: (m, 2) simulated time [s] and per-step cost, every 10 ms.
        reach_time: simulated time [s] of the first step whose cost is at most
            :data:`~rrc_opt.control.runner.REACH_COST` (0.02); None when no step was.
        status: ``"ok"``, or ``"loop_error: <exception>"`` when the planner, the controller or a solver
            failed mid-episode (the robot then held still to the end; the reward covers every step).
        plan_waits: ``(simulated time [s], duration [s])`` of every stretch the robot stood still waiting for a
            plan; each is at most :func:`max_plan_wait` of the options.
        gave_up_at: simulated time [s] at which the loop stopped trying, its ``max_plans`` plans used up with
            the object away from the goal (it then held still to the end); None when it did not.
    """

    reward: float
    steps: int
    final_pose: Pose
    final_cost: float
    plans: list[Plan] = field(default_factory=list)
    drops: int = 0
    events: list[tuple[float, str]] = field(default_factory=list)
    wall_time: dict[str, float] = field(default_factory=dict)
    cost_trace: NDArray[np.float64] = field(default_factory=lambda: np.empty((0, 2)))
    reach_time: float | None = None
    planning_time: float = 0.0
    status: str = "ok"
    plan_waits: list[tuple[float, float]] = field(default_factory=list)
    gave_up_at: float | None = None

    @property
    def mean_cost(self) -> float:
        return -self.reward / max(self.steps, 1)

    def __repr__(self) -> str:
        return (f"EpisodeResult(reward={self.reward:.1f}, steps={self.steps}, final_cost={self.final_cost:.4f}, "
                f"plans={len(self.plans)}, drops={self.drops})")


def _run(sim: Platform, state: State, goal: Goal, options: EpisodeOptions) -> tuple[EpisodeRunner, str]:
    """Reset ``sim`` to ``state`` and run the episode: (its runner, the result's status)."""
    sim.reset(state.q, state.dq, state.object_pose)
    planner = planner_for(goal.obj)
    if options.plan.mode != "rrt_only":
        planner.prepare(options.plan)  # the one-off CasADi builds stay off the simulated clock
    roadmap = None
    if options.roadmap:
        roadmap = roadmap_for(planner, build=False)
        if roadmap is None:
            raise InvalidInputError(f"EpisodeOptions.roadmap needs the {goal.obj.name}'s roadmap in the cache: "
                                    f"run `rrc-opt roadmap build --object {goal.obj.name}` first")
    before = planner.roadmap
    planner.use_roadmap(roadmap)
    runner = EpisodeRunner(sim, goal, options, planner)
    try:
        with contextlib.suppress(EpisodeOver):
            runner.run()
    except Exception as exc:
        # A planner, controller or solver failure mid-episode: the robot holds still to the end, and the
        # result says so (its reward still covers every step).
        logger.exception("episode loop failed at t=%.3f s; holding still", runner.steps * runner.dt)
        runner.log(f"loop error ({type(exc).__name__}); holding still to the end", final=True)
        runner.hold_still()
        return runner, f"loop_error: {type(exc).__name__}: {exc}"
    finally:
        planner.use_roadmap(before)
    return runner, "ok"


def plan_and_execute(state: State, goal: Goal, *, options: EpisodeOptions | None = None,
                     platform: Platform | str | None = None) -> EpisodeResult:
    """Run one episode from ``state`` towards ``goal`` on a platform (see the module docstring).

    Args:
        state: the start: joints (9,) [rad], joint velocities, the object's pose (resting).
        goal: the :class:`~rrc_opt.Goal` (pose, level, object).
        options: :class:`EpisodeOptions` (default: a 2-minute episode).
        platform: a :class:`~rrc_opt.model.platform.Platform` of the goal's object (a
            :class:`~rrc_opt.model.mujoco_scene.MujocoScene`, a
            :class:`~rrc_opt.model.pybullet_platform.PyBulletPlatform`), or the name of one
            (``"mujoco"``, ``"pybullet"``); None: ``options.platform``. A platform given by name (or None) is
            built here, the MuJoCo scene with ``options.scene``; a platform object is used as it is. It is
            reset to ``state``.

    Returns:
        An :class:`EpisodeResult` with the reward (on the object's true pose), the final pose, the plans and
        the log of events.
    """
    options = EpisodeOptions() if options is None else instance(options, "options", EpisodeOptions)
    instance(state, "state", State)
    instance(goal, "goal", Goal)
    if state.obj != goal.obj:
        raise InvalidInputError(f"state is for the {state.obj.name}, goal for the {goal.obj.name}")
    t0 = time.perf_counter()
    name = options.platform if platform is None else platform
    if isinstance(name, str):
        if name not in PLATFORMS:
            raise InvalidInputError(f"platform must be one of {PLATFORMS} or a Platform, got {name!r}")
        sim = options.scene.build(goal.obj) if name == "mujoco" else make_platform(name, goal.obj)
    elif isinstance(name, Platform) and getattr(name, "obj", None) == goal.obj:
        sim = name
    else:
        raise InvalidInputError(f"platform must be a Platform of the {goal.obj.name} or one of {PLATFORMS}, "
                                f"got {name!r}")
    seed = options.plan.seed if options.noise_seed is None else options.noise_seed
    if (options.randomise is not None or options.faults) and not isinstance(sim, MujocoScene):
        raise InvalidInputError(f"randomise and faults need the MuJoCo platform, got {type(sim).__name__}")
    scene = sim if isinstance(sim, MujocoScene) else None
    model = observation_model(options.observation, goal.obj)
    blackouts = [(f.time, f.time + f.duration) for f in options.faults if f.kind == "blackout"]
    if blackouts and model.camera_rate == 0.0:
        raise InvalidInputError("a blackout fault needs a camera observation model (EpisodeOptions.observation)")
    if scene is not None and any(f.kind != "blackout" for f in options.faults):
        sim = FaultyPlatform(scene, options.faults)
    if not model.exact:
        sim = ObservedPlatform(sim, model, seed)
        sim.blackouts = blackouts
    if scene is not None and options.randomise is not None:
        apply_physics(scene, options.randomise.sample(np.random.default_rng([seed, 1])))
    try:
        runner, status = _run(sim, state, goal, options)
    finally:
        if scene is not None and options.randomise is not None:
            apply_physics(scene, None)  # the scene as built again
    runner.log("episode over", final=True)
    pose = sim.true_object_pose()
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
        reach_time=None if runner.reach_step is None else runner.reach_step * runner.dt,
        planning_time=runner.planning_time,
        status=status,
        plan_waits=runner.plan_waits,
        gave_up_at=runner.gave_up_at,
    )
