"""What the grasp-planning loop returns: :class:`Plan` and its :class:`PlanStats`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

from ..geometry import Pose, path_length
from ..grasp.grasp import Grasp
from ..traj.trajectory import Trajectory

__all__ = ["Plan", "PlanStats", "RegraspStats", "PlanStatus", "Producer", "STATUSES", "PRODUCERS"]

Array = NDArray[np.float64]

PlanStatus = Literal["success", "no_feasible_grasp", "budget_exceeded", "goal_not_reached", "start_infeasible",
                     "at_goal"]
"""How planning ended. ``success``: a path into the goal region; ``no_feasible_grasp``: no grasp was found;
``budget_exceeded``: the budget ran out before a path was found; ``goal_not_reached``: every grasp was tried
and no path came close enough; ``start_infeasible``: the object lies outside the workspace
(:attr:`PlanStats.start_violation` says where); ``at_goal``: the start already lies within the smallest goal
region (``tolerance_min``), nothing to do."""
Producer = Literal["opt", "rrt+opt", "rrt", "roadmap+opt", "roadmap", ""]
"""What produced a plan's path: the optimisation from a straight line, the optimised RRT path, the RRT path,
the optimised roadmap path, the roadmap path (:mod:`~rrc_opt.planning.roadmap`; empty on failure)."""
STATUSES: tuple[PlanStatus, ...] = get_args(PlanStatus)
PRODUCERS: tuple[Producer, ...] = get_args(Producer)


def _empty(d: int) -> Array:
    return np.empty((0, d))


@dataclass
class PlanStats:
    """Counters and wall times [s] of one run of the planning loop, filled while it runs.

    Attributes:
        planner, mode: the RRT variant and the mode of the run.
        grasps_sampled: grasps the sampler returned; grasps_tried: grasps a path was searched for.
        nodes, checks: RRT nodes and pose checks (IK + collision) over all searches and shortcuts.
        opt_runs, opt_iterations: trajectory optimisations run and their IPOPT iterations.
        opt_status: IPOPT's return status of each optimisation; opt_fallback: why each optimised path was
            not used (solver status, end outside the goal region, failed re-verification, budget).
        time_grasp, time_rrt, time_shortcut, time_opt, time_timing: wall time per stage [s];
        time_build: building optimisation problems on first use (not charged to the budget);
        time_total: the whole run.
        work_time: the run's time [s] on its planning clock (:attr:`~rrc_opt.planning.PlanOptions.clock`):
            the modelled time of its work on the work clock, its wall time (builds excluded) on the wall
            clock; what an episode charges to the simulated clock for the plan.
        work: the units of work done, by kind (:data:`~rrc_opt.clock.Work`).
        timing_status: the timing stage's status ("" when it did not run), timing_reason: what made it fail
            ("" when it did not); timing_drift: the largest
            fingertip distance [m] from its contact on the timed trajectory between waypoints (nan when not
            timed); timing_densified: waypoints inserted to bring that drift down; raw_timing_status: the
            status of timing the raw path (``time_raw``).
        start_violation: for ``start_infeasible``, the workspace bounds the start violates, with its values.
        regrasp_tries: set-down poses tried for a regrasp; regrasp: the regrasp that was planned, if any.
        first_grasp: the first grasp a path was searched for (None when none was); first_grasp_time: when
            that search began [s], on the planning clock from the run's start (nan when none did). A robot
            may start towards that grasp then, while the rest of the plan is made.
        roadmap_segments: for a plan from the roadmap, its grasps (the object set down between them; 0 for a
            plan made without the roadmap).
    """

    planner: str = ""
    mode: str = ""
    grasps_sampled: int = 0
    grasps_tried: int = 0
    nodes: int = 0
    checks: int = 0
    opt_runs: int = 0
    opt_iterations: int = 0
    opt_status: list[str] = field(default_factory=list)
    opt_fallback: list[str] = field(default_factory=list)
    time_grasp: float = 0.0
    time_rrt: float = 0.0
    time_shortcut: float = 0.0
    time_opt: float = 0.0
    time_build: float = 0.0
    time_timing: float = 0.0
    time_total: float = 0.0
    work_time: float = 0.0
    work: dict[str, float] = field(default_factory=dict)
    timing_status: str = ""
    timing_reason: str = ""
    timing_drift: float = math.nan
    timing_densified: int = 0
    raw_timing_status: str = ""
    start_violation: str = ""
    regrasp_tries: int = 0
    regrasp: RegraspStats | None = None
    first_grasp: Grasp | None = None
    first_grasp_time: float = math.nan
    roadmap_segments: int = 0


@dataclass(frozen=True)
class RegraspStats:
    """How a regrasp plan was found.

    Attributes:
        fraction: the share of the way to the goal's (x, y) at which the object is set down.
        first_goal: (3,) the goal position [m] of the first plan (``via_lift`` above the set-down pose).
        first_cost, first_tolerance: RRC cost of the first plan's end and its goal region.
        first: the first plan's statistics; follow_up: those of the plan from the set-down pose.
    """

    fraction: float
    first_goal: Array
    first_cost: float
    first_tolerance: float
    first: PlanStats
    follow_up: PlanStats


@dataclass(frozen=True, eq=False)
class Plan:
    """Result of :func:`~rrc_opt.planning.plan` (built once; its arrays are not to be written to).

    Attributes:
        status: one of :data:`STATUSES`.
        grasp: the grasp the path keeps (None when none was feasible).
        positions (n, 3) [m], quaternions (n, 4) (x, y, z, w), joints (n, 9) [rad]:
            the final path (optimised when the optimisation succeeded and passed
            re-verification, else the shortcut RRT path), start first; consecutive
            configurations differ by at most the joint step bound.
        raw_positions, raw_quaternions, raw_joints: the shortcut RRT path (empty
            when the optimisation from a straight line succeeded first).
        cost: RRC cost of the path's last pose (of the follow-up's last pose for a regrasp plan).
        tolerance: goal region used [RRC cost].
        stats: :class:`PlanStats` of the run.
        produced_by: one of :data:`PRODUCERS`.
        trajectory: the final path timed by TOPPRA (None when timing is off or failed, or the path
            does not move: ``stats.timing_status`` says why).
        raw_trajectory: the raw path timed the same way (when ``time_raw``, or when
            the final path is the raw one).
        set_down_pose: for a regrasp plan, the pose on the floor the object is set down at; this plan's path
            ends ``via_lift`` above it. None otherwise.
        follow_up: for a regrasp plan, the plan from ``set_down_pose`` to the goal (with another grasp).
            None otherwise.
    """

    status: PlanStatus
    grasp: Grasp | None = None
    positions: Array = field(default_factory=lambda: _empty(3))
    quaternions: Array = field(default_factory=lambda: _empty(4))
    joints: Array = field(default_factory=lambda: _empty(9))
    raw_positions: Array = field(default_factory=lambda: _empty(3))
    raw_quaternions: Array = field(default_factory=lambda: _empty(4))
    raw_joints: Array = field(default_factory=lambda: _empty(9))
    cost: float = math.inf
    tolerance: float = math.nan
    stats: PlanStats = field(default_factory=PlanStats)
    produced_by: Producer = ""
    trajectory: Trajectory | None = None
    raw_trajectory: Trajectory | None = None
    set_down_pose: Pose | None = None
    follow_up: Plan | None = None

    @property
    def found(self) -> bool:
        """Whether the plan reaches its goal region (``status == "success"``)."""
        return self.status == "success"

    @property
    def poses(self) -> list[Pose]:
        """The path's object poses, start first."""
        return [Pose(p, q) for p, q in zip(self.positions, self.quaternions)]

    @property
    def length(self) -> float:
        """Path length in pose-distance units (:func:`~rrc_opt.geometry.distance`)."""
        return path_length(self.positions, self.quaternions)

    def __repr__(self) -> str:
        via = "" if self.set_down_pose is None else f", set_down={np.round(self.set_down_pose.position, 4).tolist()}"
        return (
            f"Plan(status={self.status!r}, by={self.produced_by!r}, nodes={len(self.positions)}, cost={self.cost:.4f}, "
            f"tolerance={self.tolerance:.4f}{via}, time={self.stats.time_total * 1e3:.1f} ms)"
        )
