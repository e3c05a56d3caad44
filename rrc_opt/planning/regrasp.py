"""Regrasp plans: carry the object part of the way, set it down, and go on with another grasp.

When no grasp holds the object at both the start and the goal, the planning loop tries, for each of
``via_fractions`` in turn, a plan from the start to ``via_lift`` above a pose on the floor that far along
the way to the goal's (x, y) (in the start orientation), then a plan from the object set down there to the
goal, with grasps that hold at both. The second plan counts only when it reaches its goal region by search,
not by the largest region.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from ..clock import Clock
from ..geometry import Pose, quat_to_matrix
from ..model.objects import ObjectSpec
from ..task import Goal, State
from ..workspace import in_workspace
from .options import PlanOptions
from .result import Plan, PlanStats, RegraspStats

__all__ = ["plan_regrasp"]

PlanFunction = Callable[[State, Goal, PlanOptions], Plan]


def plan_regrasp(plan: PlanFunction, obj: ObjectSpec, state: State, goal: Goal, options: PlanOptions,
                 clock: Clock, deadline: float, stats: PlanStats, setup: float = 0.0) -> Plan | None:
    """A regrasp plan (see the module docstring), or None when none is found before ``deadline``.

    Args:
        plan: the planning loop (planning ``State`` -> ``Goal`` under ``PlanOptions``, on ``clock``), run for
            both parts.
        obj: the object.
        state, goal, options: the problem and the options of the enclosing run.
        clock: the enclosing run's planning clock; deadline: the time on it [s] by which to give up.
        stats: the enclosing run's statistics (regrasp tries; the parts' counters are added to it).
        setup: the fixed cost [s] of a run of the loop on ``clock``, which each part pays outside its budget:
            a set-down pose is tried only while the parts and their set-ups fit before ``deadline``.

    Returns:
        The first part's plan, whose ``set_down_pose`` and ``follow_up`` hold the pose set down at and the
        plan from there; its ``cost`` and ``tolerance`` are those of the follow-up.
    """
    start = state.object_pose
    lowest = -float(np.min((obj.corners @ start.rotation.T)[:, 2]))
    fractions = options.via_fractions
    for i, f in enumerate(fractions):
        remaining = deadline - clock.now()
        # Half of what is left for each set-down pose in turn ("auto": the search for a single grasp goes on
        # after the last one), the parts' two set-ups within the other half; all of it but the set-ups for the
        # last one of "always".
        last = options.regrasp == "always" and i == len(fractions) - 1
        share = remaining - 2.0 * setup if last else min(remaining / 2, remaining - 2.0 * setup)
        if share <= 0.0:
            return None
        xy = start.position[:2] + f * (goal.pose.position[:2] - start.position[:2])
        lifted = Pose([xy[0], xy[1], lowest + options.via_lift], start.orientation)
        if not in_workspace(obj.corners, lifted.position, lifted.rotation):
            continue
        sub = dataclasses.replace(options, regrasp="never", roadmap=False, seed=options.seed + 101 * (i + 1))
        first = plan(state, Goal(lifted, 3, obj), dataclasses.replace(sub, budget=0.3 * share))
        if (not first.found or first.tolerance >= options.tolerance_max
                or (options.timing is not None and first.trajectory is None)):
            continue
        end, q_end = first.positions[-1], first.quaternions[-1]
        low = -float(np.min((obj.corners @ quat_to_matrix(q_end).T)[:, 2]))
        set_down = Pose([end[0], end[1], low], q_end)
        rest = max(share - first.stats.work_time, 1e-3)
        # Only grasps that hold at the set-down pose and at the goal: others would not reach the goal region.
        then = plan(State(state.q, np.zeros(9), set_down, obj), goal,
                    dataclasses.replace(sub, budget=rest, grasp_share=1.0, regrasp_after=1.0))
        stats.regrasp_tries += 1
        if then.found and then.tolerance < options.tolerance_max:
            stats.regrasp = RegraspStats(f, lifted.position, first.cost, first.tolerance, first.stats, then.stats)
            for part in (first.stats, then.stats):
                stats.grasps_tried += part.grasps_tried
                stats.nodes += part.nodes
                stats.checks += part.checks
            return dataclasses.replace(first, set_down_pose=set_down, follow_up=then, cost=then.cost,
                                       tolerance=then.tolerance)
    return None
