"""Options of the episode loop (:class:`EpisodeOptions`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._checks import number
from ..errors import InvalidInputError
from ..planning import PlanOptions
from .controller import ControlOptions

__all__ = ["EpisodeOptions"]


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
        count_planning_time: hold the robot still for as long as each plan took on its planning clock (the
            plan options' ``clock``: by default the modelled time of its work, so that episodes are
            deterministic; ``PlanOptions(clock="wall")`` for the measured wall time).
        centre_radius: an object whose centre is farther than this [m] from the arena's centre is
            first moved to the centre of the floor and released (move-to-centre; None: never).
        align_tolerance: at level 4, an object whose RRC cost against the goal's resting orientation at
            the centre exceeds this is first moved there and released (align; None: never).
        max_preliminary: move-to-centre and align plans per episode at most; then the plans go to the goal.
        carry_height: a goal on the floor (level 1, and move-to-centre) is planned this much [m] higher; the
            object is then lowered onto the floor and released (0: plan along the floor).
        control_period: period [s] of the controller (a multiple of the simulation step, rounded to the
            nearest; at least one step): the inverse dynamics, the fingertip forces and the joint set point
            are computed once per period, while the joint PD law runs in the simulation at every step, its set
            point moving on at the reference's velocity in between. One simulation step reproduces a
            controller that computes everything every step.
        stop_at: end the episode early at the first event whose text starts with this (None: run the
            whole ``duration``); the reward then covers the steps run.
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
    control_period: float = 0.005
    stop_at: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.plan, PlanOptions):
            raise InvalidInputError(f"plan must be PlanOptions, got {type(self.plan).__name__}")
        if not isinstance(self.control, ControlOptions):
            raise InvalidInputError(f"control must be ControlOptions, got {type(self.control).__name__}")
        for name in ("duration", "approach_time", "grasp_ramp", "drop_distance", "settle_time", "control_period"):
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
        if self.stop_at is not None and not isinstance(self.stop_at, str):
            raise InvalidInputError(f"EpisodeOptions.stop_at must be a string or None, got {self.stop_at!r}")
