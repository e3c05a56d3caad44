"""The order in which the planning loop tries grasps.

Grasps that also hold the object at a goal target are tried first, found within ``grasp_share`` of the
budget; then grasps at the start alone (with the first target). The goal-holding search takes one batch of
contact sets at a time (each batch in score order): every other batch for the first target, the others for
the alternative targets in turn. Once, after ``regrasp_after`` of the budget without a grasp or at the end
of the goal-holding search, whichever is first, the schedule hands over a :class:`RegraspCue`: the moment
for the loop to plan a regrasp (setting the object down) before it goes on.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass

from .._checks import as_rng
from ..clock import Clock
from ..geometry import Pose, quat_to_matrix
from ..grasp.grasp import Grasp
from ..grasp.sampler import GraspSampler
from ..task import State
from ..workspace import in_workspace
from .options import PlanOptions
from .result import PlanStats
from .targets import Target

__all__ = ["Candidate", "RegraspCue", "grasp_schedule"]


@dataclass(frozen=True)
class Candidate:
    """A grasp to try and the index of the goal target it holds the object at (0 for grasps found at the
    start alone)."""

    grasp: Grasp
    target: int


@dataclass(frozen=True)
class RegraspCue:
    """The goal-holding grasps are used up, or late: the moment to plan a regrasp."""


def grasp_schedule(sampler: GraspSampler, state: State, targets: list[Target], options: PlanOptions, clock: Clock,
                   t0: float, stats: PlanStats) -> Iterator[Candidate | RegraspCue]:
    """Grasps to try in order (see the module docstring), with one :class:`RegraspCue` among them.

    Args:
        sampler: the grasp sampler of the object.
        state: the start (robot joints and object pose).
        targets: the goal targets (:func:`~rrc_opt.planning.targets.goal_targets`).
        options: the loop's options (budget shares, seed).
        clock: the loop's planning clock; t0: the loop's start time on it [s].
        stats: counters to update (``grasps_sampled``, ``time_grasp``).
    """
    rng = as_rng(options.seed + 1)
    corners = sampler.obj.corners
    holding: list[int | None] = [i for i, t in enumerate(targets) if in_workspace(corners, t[0], quat_to_matrix(t[1]))]
    cue_due = True  # the regrasp cue is still to come
    for indices, share in ((holding, options.grasp_share), ([None], 1.0)):
        budget = t0 + share * options.budget - clock.now()
        if budget <= 0 or not indices:
            if cue_due:
                cue_due = False
                yield RegraspCue()
            continue
        streams = {i: sampler.batches(state.object_pose, state.q, rng, budget,
                                      None if i is None else Pose(*targets[i]), clock=clock) for i in indices}
        others = indices[1:]
        turn = 0
        while streams:
            if cue_due and clock.now() > t0 + options.regrasp_after * options.budget:
                cue_due = False
                yield RegraspCue()
            live = [i for i in others if i in streams]
            if indices[0] in streams and (turn % 2 == 0 or not live):
                i = indices[0]
            elif live:
                i = live[(turn // 2) % len(live)]
            else:
                break
            turn += 1
            tg = time.perf_counter()
            batch = next(streams[i], None)
            if batch is None:
                del streams[i]
                continue
            for grasp in batch:
                stats.time_grasp += time.perf_counter() - tg
                stats.grasps_sampled += 1
                cue_due = False
                yield Candidate(grasp, 0 if i is None else i)
                tg = time.perf_counter()
            stats.time_grasp += time.perf_counter() - tg
        if cue_due:
            cue_due = False
            yield RegraspCue()
