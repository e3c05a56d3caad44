"""Planning clocks: the time that planning budgets are measured on, and that an episode charges for a plan.

Two clocks with one interface (:class:`Clock`):

- :class:`WorkClock` (the default): the time is a model of the work done so far, the sum over the
  planner's units of work (a pose checked by IK and collision, a fingertip position solved by batched IK,
  a candidate grasp examined, a force-closure test, an optimiser iteration per knot, a timing grid point,
  ...) of their counts times a cost per unit (:class:`WorkCosts`). Plans, and so episodes, depend only on
  their inputs and seeds, never on the machine's load; the time is still about the wall time the work
  takes on the machine kind the costs were calibrated on (``benchmarks/calibrate_work.py`` prints the
  model against the measured wall time).
- :class:`WallClock`: ``time.perf_counter()``; for runs next to a real robot, where the planner must stop
  when the time is up. Its counts are kept too.

Code that does work calls :meth:`Clock.charge`; code that decides by time reads :meth:`Clock.now`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, fields
from typing import Literal, Protocol, runtime_checkable

from ._checks import check_fields, number
from .errors import InvalidInputError

__all__ = ["Clock", "ClockKind", "WorkCosts", "WORK_COSTS", "WorkClock", "WallClock", "make_clock", "Work"]

ClockKind = Literal["work", "wall"]
"""Which clock a planner's budgets run on."""

Work = Literal["pose_check", "rrt_step", "rrt_node", "ik_point", "candidate", "closure", "collision",
               "hold_force", "opt_iteration", "timing_point", "plan"]
"""Units of work the planner charges (see :class:`WorkCosts`)."""


@dataclass(frozen=True)
class WorkCosts:
    """Modelled cost [s] of one unit of each kind of work (the defaults: :data:`WORK_COSTS`).

    The costs include the Python around each unit (the RRT's nearest-neighbour search in a pose check, the
    sampler's bookkeeping in a candidate), which is why they exceed the bare library calls.

    Attributes:
        pose_check: one object pose held by a grasp: IK of the active fingers and a collision query.
        rrt_step: one step of an RRT towards a target (interpolation, the grasp's motion check, the edge).
        rrt_node: one tree node scanned by the RRT's nearest-neighbour search.
        ik_point: one fingertip position solved by batched IK (the grasp sampler's contact pools).
        candidate: one candidate grasp (contact set and finger assignment) scored by the sampler.
        closure: one force-closure test.
        collision: one collision query on its own.
        hold_force: one force distribution (can the grasp hold the object against gravity).
        opt_iteration: one optimiser (IPOPT) iteration, per knot of the problem.
        timing_point: one grid point of a time parametrisation.
        plan: the fixed cost of one run of the planning loop (set-up, goal targets, bookkeeping).
    """

    pose_check: float = 175e-6
    rrt_step: float = 217e-6
    rrt_node: float = 0.0
    ik_point: float = 7.5e-6
    candidate: float = 24e-6
    closure: float = 234e-6
    collision: float = 15e-6
    hold_force: float = 0.0
    opt_iteration: float = 298e-6
    timing_point: float = 0.0
    plan: float = 29.5e-3

    def __post_init__(self) -> None:
        check_fields(self, "WorkCosts", **dict.fromkeys((f.name for f in fields(self)), number))


WORK_COSTS = WorkCosts()
"""Costs per unit of work on this project's reference machine kind (2 CPU cores, x86_64, Python 3.11), fitted by
``benchmarks/calibrate_work.py --fit`` (non-negative least squares on 288 plans' wall times, each weighted by
1 / its wall time; the model's median over them then lies within 2 % of the measured one). The fit lumps
the work it cannot tell apart: the timing stage, which every found plan runs once, is in the fixed cost
per ``plan``; the hold-force distributions in the candidates' cost; the nearest-neighbour scans in the RRT's
steps."""


@runtime_checkable
class Clock(Protocol):
    """What the planner needs of a clock."""

    counts: dict[str, float]

    def now(self) -> float:
        """The current time [s] (an arbitrary origin)."""
        ...

    def charge(self, work: Work, units: float = 1.0) -> None:
        """Record ``units`` of ``work`` done."""
        ...


class WorkClock:
    """A clock that advances by the modelled cost of the work charged to it (see the module docstring)."""

    def __init__(self, costs: WorkCosts = WORK_COSTS) -> None:
        self.costs = costs
        self.counts: dict[str, float] = {}
        self._t = 0.0

    def now(self) -> float:
        return self._t

    def charge(self, work: Work, units: float = 1.0) -> None:
        self.counts[work] = self.counts.get(work, 0.0) + units
        self._t += getattr(self.costs, work) * units


class WallClock:
    """``time.perf_counter()``; the work charged to it is counted but does not move it."""

    def __init__(self) -> None:
        self.counts: dict[str, float] = {}

    def now(self) -> float:
        return time.perf_counter()

    def charge(self, work: Work, units: float = 1.0) -> None:
        self.counts[work] = self.counts.get(work, 0.0) + units


def make_clock(kind: ClockKind, costs: WorkCosts = WORK_COSTS) -> WorkClock | WallClock:
    """A new clock of ``kind``."""
    if kind == "work":
        return WorkClock(costs)
    if kind == "wall":
        return WallClock()
    raise InvalidInputError(f"clock must be 'work' or 'wall', got {kind!r}")
