"""Options of the episode loop (:class:`EpisodeOptions`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import numpy as np

from .._checks import check_fields, choice, flag, instance, integer, number, optional_number
from ..errors import InvalidInputError
from ..model.mujoco_scene import SceneOptions
from ..model.objects import get_object
from ..model.observation import PROFILES, ObservationModel
from ..model.perturb import Fault, Randomisation
from ..model.platform import PLATFORMS
from ..planning import PlanOptions
from ..planning.push import PushOptions
from ..traj.timing import TimingOptions
from .controller import ControlOptions

__all__ = ["EpisodeOptions", "FREE_MOTION", "MAX_CONTROL_PERIOD"]


def _for_object(value: bool | tuple[str, ...], obj: str) -> bool:
    """A per-object switch: True or False for every object, or the names it is on for."""
    return value if isinstance(value, bool) else obj in value

MAX_CONTROL_PERIOD = 1.0
"""Longest :attr:`EpisodeOptions.control_period` [s]."""

FREE_MOTION = TimingOptions(profile="time_optimal", velocity_limit=10.0, acceleration_limit=200.0, torque_margin=0.05)
"""Limits of the fingers' moves without the object: the robot's joint speed limit, and the torque limit less
0.05 N m for the joint PD (the torques, not the acceleration bound, set the pace of most moves). Time-optimal:
an approach's move to the pre-grasp points takes about 0.33 s where the minimum-jerk profile within the same
limits takes 0.48 s (README's figures)."""


@dataclass(frozen=True)
class EpisodeOptions:
    """Options of :func:`plan_and_execute` (validated when built). Times in seconds of simulated time.

    Attributes:
        duration: episode length [s] (RRC: 120 s = 120 000 control steps).
        plan: :class:`~rrc_opt.planning.PlanOptions` of every plan (its seed is offset per re-plan).
        control: :class:`~.controller.ControlOptions`.
        approach_time: duration of each approach move [s] where ``motion_timing`` is None (and of the way
            back home after a release, twice this).
        motion_timing: :class:`~rrc_opt.traj.timing.TimingOptions` of the fingers' moves without the object
            (approach, back off, home) for the objects of ``timed_moves``: each move is the shortest move of
            its profile within their joint speed, acceleration and torque limits (default
            :data:`FREE_MOTION`, time-optimal); None (or an object not in ``timed_moves``): minimum-jerk moves
            of fixed duration (``approach_time``).
        timed_moves: the objects (names) whose episodes time the fingers' free moves by ``motion_timing``;
            True or False: every object or none. The default, every object, is measured (README's figures):
            timed moves bring both objects to their goals sooner. The cuboid lost by them until a timed
            approach that swings a fingertip into the wall is timed leg by leg.
        approach_in_one: a timed approach goes through the pre-grasp points in to the contacts without stopping
            there (one move through the points above them, them and the contacts); False: it stops at the
            pre-grasp points, then moves in. The default is measured: the cube is grasped about 0.08 s sooner
            (levels 2-3 +0.02k to +0.04k over 20 seeds; see README).
        approach_clearance: distance [m] of the pre-grasp fingertips from the contacts, along the normals.
        approach_lift: height [m] above the pre-grasp points the fingertips come from.
        grasp_ramp: time [s] over which the fingertip forces ramp up (and down when releasing).
        contact_settle: time [s] the fingertips rest on their contacts before the forces ramp up. The
            defaults (no rest and a 0.05 s ramp, from 0.05 s and 0.1 s, and 0.2 s each before that) are
            measured: over 20 seeds per object and level, levels 2-3 gained +0.04k to +0.13k (cube level 2
            +0.039k +- 0.002k) and no cell got worse beyond its spread (see README).
        drop_distance: object position error [m] beyond which the object counts as dropped.
        settle_time: longest wait [s] for the object to come to rest after a drop.
        max_plans: plans per episode at most (plans from an object outside the workspace, e.g. lying on a
            fingertip, do not count: the fingers go home and the next plan starts when it has settled). The
            default, 30, leaves room for the tries of ``retry_cost``: at 12, a traced episode used its plans
            up at 37 s and held the cube still, away from its goal, for the rest.
        tip_period: period [s] of the tip adjustment while holding (0 switches it off).
        tip_gain: share of the remaining position error corrected per adjustment.
        tip_rotation_gain: share of the remaining orientation error corrected per adjustment (level 4 only).
        tip_max_rotation: largest turn of the tips per adjustment [rad].
        tip_max_shift: largest move of the tips per adjustment [m] (None: no limit). With a limit, an object
            held centimetres from its goal (a plan that ended short of it) is moved there in steps small
            enough for the joints to follow; without, such a step is refused (more than 0.2 rad at a joint)
            and the object stays where the plan left it. Off by default: 1 cm cost the cube -0.2k +- 0.2k
            (level 3) and -0.3k +- 0.2k (level 4) over 20 seeds and changed nothing else (see README).
        count_planning_time: hold the robot still for as long as each plan took on its planning clock (the
            plan options' ``clock``: by default the modelled time of its work, so that episodes are
            deterministic; ``PlanOptions(clock="wall")`` for the measured wall time).
        centre_radius: an object whose centre is farther than this [m] from the arena's centre is
            first moved to the centre of the floor and released (move-to-centre; None: never).
        align_tolerance: at level 4, an object whose RRC cost against the goal's resting orientation at
            the centre exceeds this is first moved there and released (align; None: never).
        max_preliminary: move-to-centre and align plans per episode at most; then the plans go to the goal.
        direct_first: the objects (names) for which a plan goes straight to the goal first, with
            move-to-centre and align only when that plan fails or ends farther than ``direct_tolerance``
            (RRC cost) from it (such a plan is not carried out and does not count towards ``max_plans``; it
            is tried again after a drop, not between the steps of a move-to-centre and align sequence, and
            never again once such a plan dropped the object); True or False: for every object or none. The
            default, every object, is measured: straight plans bring the cube to its goal sooner at every
            level, and the cuboid at levels 2 and 3 in about half the time (median 1.3-1.6 s against 3.1 s;
            +0.28k and +0.25k over 20 seeds), its level 4 no worse beyond its spread (see README).
        direct_budget: planning budget [s] of a plan straight to the goal (``direct_first``; None: the plan
            options' budget). The default, 0.3 s, is measured: such plans, where they succeed, take 0.15-0.3 s
            of modelled planning time; where they fail, they used the whole 1 s budget (17 of 20 cube level-4
            episodes), and the robot stood still for it (README's figures).
        carry_height: the episode's goal on the floor (level 1) is planned this much [m] higher; the object
            is then lowered onto the floor and released (0: plan along the floor). A level-1 goal is reached
            (RRC cost 0.02) within 4 mm of the floor's height at most, so at the default, 3 mm, the carry ends
            in the goal region, and levelling and lowering the object happen inside it: over 20 seeds the cube
            reached its level-1 goal in a median 1.17 s instead of 2.14 s at 15 mm, +0.12k +- 0.08k, the
            cuboid in 1.40 s instead of 2.44 s, +0.13k +- 0.16k (README's figures).
        centre_carry_height: the same for a move-to-centre's goal [m]: a way point, whose cost does not count,
            carried clear of the floor (at 3 mm, an object turned in the grasp drags a corner over it).
        place_adjust_time: before an object carried to a goal on the floor is lowered, the tips are adjusted
            horizontally towards the point above the goal for at most this long [s] (0: lowered at once),
            until the pose seen lies within ``place_tolerance`` [m] of it horizontally: what the carry missed
            is made up in the air, not left on the floor.
        place_tolerance: [m], see ``place_adjust_time``. Each millimetre the object ends away from a level-1
            goal costs about 0.15k over an episode; the default, 1 mm (from 3 mm), gained the cube +0.04k +-
            0.02k over 20 seeds (the cuboid +0.003k +- 0.004k).
        place_level: while adjusting above the goal (``place_adjust_time``), also turn the tips about the
            object's centre until it is level (a face down, within 2 degrees): an object that turned in the
            grasp on the way (by 6-19 degrees in traced cube level-1 episodes) lands on an edge and falls flat,
            several millimetres from where it was set down.
        control_period: period [s] of the controller, at most :data:`MAX_CONTROL_PERIOD` (a multiple of the
            simulation step, rounded to the nearest; at least one step): the inverse dynamics, the fingertip
            forces and the joint set point are computed once per period, while the joint PD law runs in the
            simulation at every step, its set point moving on at the reference's velocity in between. One
            simulation step reproduces a controller that computes everything every step.
        scene: :class:`~rrc_opt.model.mujoco_scene.SceneOptions`: the simulated world (friction, mass,
            fingertip contacts) of the scene :func:`plan_and_execute` builds (a scene passed to it is used
            as it is); the planner and the controller keep the object's nominal values.
        platform: where the episode runs when :func:`plan_and_execute` is given no platform: ``"mujoco"``
            (the embedded MuJoCo scene, built with ``scene``) or ``"pybullet"`` (the organisers'
            ``trifinger_simulation``; see :mod:`rrc_opt.model.pybullet_platform`).
        observation: how the loop sees the platform: an
            :class:`~rrc_opt.model.observation.ObservationModel` or a profile name: ``"exact"`` (what the
            platform reports, the default), ``"cube"``, ``"cuboid"`` (camera models with noise, see
            :data:`~rrc_opt.model.observation.PROFILES`) or ``"tracker"`` (the profile of the episode's
            object). Any but ``"exact"`` puts the platform behind an
            :class:`~rrc_opt.model.observation.ObservedPlatform`; the reward keeps the true pose.
        noise_seed: the seed of the observation noise and of the randomised world (None: the plan options'
            seed).
        randomise: a :class:`~rrc_opt.model.perturb.Randomisation` of the MuJoCo scene's physics, drawn per
            episode (True: the default ranges; None or False: the scene as built).
        faults: :class:`~rrc_opt.model.perturb.Fault` s injected (on the MuJoCo scene; a ``blackout`` needs a
            camera ``observation``), or mappings of their fields.
        min_pose_confidence: tip adjustments only on a pose whose confidence (``Platform.pose_confidence``) is
            at least this.
        push: :class:`~rrc_opt.planning.push.PushOptions`: where planning finds no grasp at all (the object
            near the rim, where one finger alone reaches it), one fingertip pushes the resting object towards
            the arena's centre, at most ``push.max_pushes`` times per episode (0: never).
        drop_friction_factor: from the ``firmer_after``-th drop of an episode on, each drop multiplies the
            friction coefficient the controller's force distribution assumes by this (1: kept), so that the
            next grasps squeeze harder: an object heavier or more slippery than its nominal model, or motors
            weaker than theirs, drops again and again on the nominal grip.
        min_friction_share: the assumed friction never falls below this share of the one it started from.
        firmer_after: see ``drop_friction_factor``. A single drop is left alone: in the nominal world most
            are not a grip too weak, and a firmer grip then drops the object more often (cube level 2 #13:
            one drop with the nominal grip, nine with a firmer one after it).
        firmer_levels: the levels whose episodes get the firmer grip. Not level 4 by default: there the
            object drops as it turns in the grasp, and squeezing harder made it drop more (cube level 4, 20
            seeds: -3.7k ± 2.2k, seeds #4, #9, #19 from 2 drops to 6-10).
        plan_during_release: after a move-to-centre, align or set-down step, the next plan is made while the
            fingers let go and go home, from the state as they let go (see
            :meth:`~.runner.EpisodeRunner.release_for_next`); False: after the release, from the state then.
        approach_while_planning: the fingers start towards the pre-grasp points of the first grasp a plan
            tries when the planner picks it (``PlanStats.first_grasp_time``), while the rest of the plan is
            made; the approach then goes in from there (or, for another grasp, from there to that one's). Where
            the plan comes out without that grasp (it failed, or a plan straight to the goal is not kept), a
            timed move stops when the plan is done and an untimed one is not made. False: they wait where they
            are for the whole plan.
        retry_cost: an object held at the end of its plan away from the goal (RRC cost above 0.02) that has
            come no nearer it (by 0.005) for ``stall_time`` is let go and planned for again, where its cost
            times the episode's remaining time exceeds this [cost s] (the cost of trying again: about the
            cost an episode integrates until it first reaches its goal); None: held to the end.
        stall_time: see ``retry_cost`` [s].
        roadmap: plan with the object's cached roadmap (:func:`~rrc_opt.planning.roadmap_for`, built by
            ``rrc-opt roadmap build``; an episode without one raises): at level 4 from a start not resting in
            the orientation nearest the goal's, a chain of grasps with set-downs instead of the align steps'
            separate plans (set ``align_tolerance`` to None for those not to come first).
        home_between_steps: after a move-to-centre, align or set-down step the fingers go home before the
            next approach (False, the default: they stay where they backed off to, above the object, and the
            next approach starts from there; the release then takes about 0.45 s instead of 0.65 s).
        stop_at: end the episode early at the first event whose text starts with this (None: run the
            whole ``duration``); the reward then covers the steps run.
    """

    duration: float = 120.0
    plan: PlanOptions = field(default_factory=PlanOptions)
    control: ControlOptions = field(default_factory=ControlOptions)
    approach_time: float = 0.4
    motion_timing: TimingOptions | None = field(default_factory=lambda: FREE_MOTION)
    timed_moves: bool | tuple[str, ...] = True
    approach_in_one: bool = True
    approach_clearance: float = 0.03
    approach_lift: float = 0.05
    grasp_ramp: float = 0.05
    contact_settle: float = 0.0
    drop_distance: float = 0.03
    settle_time: float = 1.0
    max_plans: int = 30
    tip_period: float = 0.15
    tip_gain: float = 0.5
    tip_rotation_gain: float = 0.5
    tip_max_rotation: float = 0.1
    tip_max_shift: float | None = None
    count_planning_time: bool = True
    centre_radius: float | None = 0.06
    align_tolerance: float | None = 0.05
    carry_height: float = 0.003
    centre_carry_height: float = 0.015
    place_adjust_time: float = 1.0
    place_tolerance: float = 0.001
    place_level: bool = True
    max_preliminary: int = 5
    direct_first: bool | tuple[str, ...] = True
    direct_tolerance: float = 0.05
    direct_budget: float | None = 0.3
    control_period: float = 0.005
    scene: SceneOptions = field(default_factory=SceneOptions)
    platform: str = "mujoco"
    observation: str | ObservationModel = "exact"
    noise_seed: int | None = None
    randomise: Randomisation | None = None
    faults: tuple[Fault, ...] = ()
    min_pose_confidence: float = 0.5
    push: PushOptions = field(default_factory=PushOptions)
    drop_friction_factor: float = 0.8
    min_friction_share: float = 0.6
    firmer_after: int = 2
    firmer_levels: tuple[int, ...] = (1, 2, 3)
    home_between_steps: bool = False
    plan_during_release: bool = True
    approach_while_planning: bool = True
    retry_cost: float | None = 5.0
    stall_time: float = 3.0
    stop_at: str | None = None
    roadmap: bool = False

    def goes_direct(self, obj: str) -> bool:
        """Whether plans for the object named ``obj`` go straight to the goal first (``direct_first``)."""
        return _for_object(self.direct_first, obj)

    def free_motion(self, obj: str) -> TimingOptions | None:
        """The timing of the fingers' free moves in episodes of the object named ``obj`` (None: fixed)."""
        return self.motion_timing if _for_object(self.timed_moves, obj) else None

    def __post_init__(self) -> None:
        positive = partial(number, strict=True)
        fraction = partial(number, high=1.0)
        check_fields(
            self, "EpisodeOptions", plan=partial(instance, cls=PlanOptions), scene=partial(instance, cls=SceneOptions),
            control=partial(instance, cls=ControlOptions), push=partial(instance, cls=PushOptions),
            motion_timing=partial(instance, cls=TimingOptions, allow_none=True),
            control_period=partial(number, strict=True, high=MAX_CONTROL_PERIOD),
            **dict.fromkeys(("duration", "approach_time", "grasp_ramp", "drop_distance", "settle_time"), positive),
            tip_max_shift=partial(optional_number, strict=True),
            **dict.fromkeys(("approach_clearance", "approach_lift", "tip_period", "carry_height",
                             "centre_carry_height", "tip_max_rotation", "contact_settle", "direct_tolerance",
                             "place_adjust_time", "place_tolerance"), number),
            centre_radius=optional_number, align_tolerance=optional_number,
            direct_budget=partial(optional_number, strict=True),
            tip_gain=fraction, drop_friction_factor=partial(number, strict=True, high=1.0),
            min_friction_share=partial(number, strict=True, high=1.0), firmer_after=partial(integer, low=1),
            firmer_levels=_levels,
            tip_rotation_gain=fraction, max_plans=partial(integer, low=1), max_preliminary=integer,
            count_planning_time=flag, home_between_steps=flag, place_level=flag, approach_in_one=flag,
            plan_during_release=flag,
            approach_while_planning=flag, roadmap=flag, retry_cost=partial(optional_number, strict=True),
            stall_time=positive,
            direct_first=_object_switch, timed_moves=_object_switch,
            platform=partial(choice, choices=PLATFORMS), observation=_observation,
            noise_seed=_optional_integer, randomise=_randomisation, faults=_faults, min_pose_confidence=fraction,
        )
        if self.stop_at is not None and not isinstance(self.stop_at, str):
            raise InvalidInputError(f"EpisodeOptions.stop_at must be a string or None, got {self.stop_at!r}")


def _levels(value: object, name: str) -> tuple[int, ...]:
    """A tuple of RRC levels (1-4), from a tuple or list."""
    if not isinstance(value, (tuple, list)):
        raise InvalidInputError(f"{name} must be a tuple of levels 1-4, got {value!r}")
    return tuple(integer(v, name, low=1, high=4) for v in value)


def _observation(value: object, name: str) -> str | ObservationModel:
    """An observation model or the name of a profile (checked against :data:`PROFILES` and ``"tracker"``)."""
    if isinstance(value, ObservationModel):
        return value
    names = (*PROFILES, "tracker")
    if not isinstance(value, str) or value not in names:
        raise InvalidInputError(f"{name} must be an ObservationModel or one of {names}, got {value!r}")
    return value


def _randomisation(value: object, name: str) -> Randomisation | None:
    """None (or False), True (the default ranges), a Randomisation or a mapping of its fields."""
    if value is None or value is False:
        return None
    if value is True:
        return Randomisation()
    if isinstance(value, Randomisation):
        return value
    if isinstance(value, dict):
        try:
            return Randomisation(**{k: tuple(v) if isinstance(v, list) else v for k, v in value.items()})
        except (TypeError, InvalidInputError) as exc:
            raise InvalidInputError(f"{name}: {exc}") from None
    raise InvalidInputError(f"{name} must be None, a bool, a Randomisation or a mapping, got {value!r}")


def _faults(value: object, name: str) -> tuple[Fault, ...]:
    """A sequence of faults (or of mappings of their fields)."""
    if not isinstance(value, (tuple, list)):
        raise InvalidInputError(f"{name} must be a sequence of faults, got {value!r}")
    try:
        return tuple(Fault.of(v) for v in value)
    except InvalidInputError as exc:
        raise InvalidInputError(f"{name}: {exc}") from None


def _optional_integer(value: object, name: str) -> int | None:
    """None, or an integer >= 0."""
    return None if value is None else integer(value, name)


def _object_switch(value: object, name: str) -> bool | tuple[str, ...]:
    """A per-object switch (see :func:`_for_object`): a bool, or a tuple of object names."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if not (isinstance(value, tuple) and all(isinstance(n, str) for n in value)):
        raise InvalidInputError(f"{name} must be a bool or a tuple of object names, got {value!r}")
    for obj in value:
        try:
            get_object(obj)
        except InvalidInputError as exc:  # an unknown name: the message names the known ones
            raise InvalidInputError(f"{name}: {exc}") from None
    return value
