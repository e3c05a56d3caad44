"""Options of the grasp-planning loop (:class:`PlanOptions`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Literal, get_args

from .._checks import check_fields, choice, flag, instance, integer, number
from ..clock import ClockKind
from ..errors import InvalidInputError
from ..grasp.sampler import GraspOptions
from ..traj.optimize import OptOptions
from ..traj.rrt import RRTOptions
from ..traj.timing import TimingOptions

__all__ = ["PlanOptions", "Mode", "RegraspMode", "MODES", "REGRASP"]

Mode = Literal["opt_first", "rrt_then_opt", "rrt_only"]
"""How a path is made for a grasp (see :attr:`PlanOptions.mode`)."""
RegraspMode = Literal["auto", "never", "always"]
"""When a regrasp is planned (see :attr:`PlanOptions.regrasp`)."""
MODES: tuple[Mode, ...] = get_args(Mode)
REGRASP: tuple[RegraspMode, ...] = get_args(RegraspMode)


@dataclass(frozen=True)
class PlanOptions:
    """Options of :func:`~rrc_opt.planning.plan` (validated when built).

    Attributes:
        budget: time limit of the whole loop [s] on its clock (> 0). Building an optimisation problem on its
            first use (about a second, once per process; see :meth:`~rrc_opt.planning.Planner.prepare`) is
            not counted. The loop reads the clock between units of work (a batch of grasp candidates, an RRT
            step, a shortcut attempt, an optimisation, started only with ``optimize.max_time`` left), so it
            ends within the last unit it started: a few milliseconds past the budget with the default options
            on the work clock. A regrasp's two plans, with their fixed costs, stay within the budget.
        clock: ``"work"`` (default): budgets run on a model of the work done (:class:`~rrc_opt.clock.WorkClock`,
            calibrated to this machine kind's wall time), so that a plan depends only on its inputs and
            seed; ``"wall"``: on the wall clock, for runs next to a real robot.
        grasp_share: share of the budget for sampling grasps; grasps that also hold
            at the goal (IK and collision-free there) are tried first.
        max_attempts: grasps tried at most.
        tolerance_min, tolerance_max: goal-region size for the first and the last attempt [RRC cost].
        seed: seed of the loop's random generator (same seed, same plan; on the wall clock, budgets
            permitting).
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
            object to a pose on the floor, set it down, and plan from there (see
            :attr:`~rrc_opt.planning.Plan.follow_up`); when none is found, the search for a single grasp
            goes on. ``"never"``; ``"always"``: plan the regrasp first (for comparisons).
        regrasp_after: share of the budget after which ``"auto"`` plans a regrasp (at most
            ``grasp_share``: the goal-holding search ends there).
        via_fractions: where the set-down poses lie, tried in turn: the start's position moved by these
            fractions of the way to the goal's (x, y), on the floor, in the start orientation.
        roadmap: plan with the planner's roadmap first when it has one
            (:meth:`~rrc_opt.planning.Planner.use_roadmap`); where the roadmap finds no path, the loop goes on
            without it.
        via_lift: height [m] above the set-down pose that the first plan ends at (the object is carried,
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
    mode: Mode = "opt_first"
    optimize: OptOptions = field(default_factory=OptOptions)
    timing: TimingOptions | None = field(default_factory=TimingOptions)
    time_raw: bool = False
    regrasp: RegraspMode = "auto"
    regrasp_after: float = 0.15
    via_fractions: tuple[float, ...] = (0.6, 0.3)
    via_lift: float = 0.015
    clock: ClockKind = "work"
    roadmap: bool = True

    def __post_init__(self) -> None:
        check_fields(
            self, "PlanOptions",
            clock=partial(choice, choices=("work", "wall")), mode=partial(choice, choices=MODES),
            regrasp=partial(choice, choices=REGRASP),
            rrt=partial(instance, cls=RRTOptions), grasp=partial(instance, cls=GraspOptions),
            optimize=partial(instance, cls=OptOptions), timing=partial(instance, cls=TimingOptions, allow_none=True),
            budget=partial(number, strict=True), grasp_share=partial(number, strict=True, high=1.0),
            regrasp_after=partial(number, strict=True, high=1.0), via_lift=partial(number, high=0.05),
            max_attempts=partial(integer, low=1), seed=integer, time_raw=flag, roadmap=flag,
            tolerance_min=partial(number, strict=True), tolerance_max=partial(number, strict=True),
        )
        if self.tolerance_min > self.tolerance_max:
            raise InvalidInputError(f"PlanOptions.tolerance_min must be <= tolerance_max, got {self.tolerance_min!r}"
                                    f" > {self.tolerance_max!r}")
        fr = self.via_fractions
        if not isinstance(fr, tuple):
            raise InvalidInputError(f"PlanOptions.via_fractions must be a tuple of numbers in (0, 1], got {fr!r}")
        object.__setattr__(self, "via_fractions", tuple(
            number(f, f"PlanOptions.via_fractions[{i}]", strict=True, high=1.0) for i, f in enumerate(fr)))

    def tolerance(self, attempt: int) -> float:
        """Goal-region size [RRC cost] of attempt ``attempt`` (0-based)."""
        if self.max_attempts == 1:
            return self.tolerance_min
        f = min(attempt, self.max_attempts - 1) / (self.max_attempts - 1)
        return float(self.tolerance_min * (self.tolerance_max / self.tolerance_min) ** f)
