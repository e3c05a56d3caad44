"""Planning: grasps, paths of object poses, their optimisation and timing.

- :mod:`.options`: :class:`PlanOptions`; :mod:`.result`: :class:`Plan`, :class:`PlanStats`.
- :mod:`.loop`: the grasp-planning loop (:class:`Planner`, :func:`plan`); its parts: :mod:`.targets` (goal
  targets, the RRT's random poses), :mod:`.schedule` (the order of grasps), :mod:`.regrasp` (set the object
  down and go on), :mod:`.timing_stage` (TOPPRA timing, densification), :mod:`.verify` (path re-verification).
- :mod:`.roadmap`: a roadmap over object poses built offline and cached on disk (:class:`Roadmap`,
  :func:`roadmap_for`), searched before the loop when the planner has one.
- :mod:`.alignment`: resting orientations and the align steps of the episode loop.
- :mod:`.push`: pushes of a resting object out of a place where no grasp exists (:func:`~.push.plan_push`).
"""

from .loop import Planner, plan, planner_for
from .options import MODES, REGRASP, Mode, PlanOptions, RegraspMode
from .result import PRODUCERS, STATUSES, Plan, PlanStats, PlanStatus, Producer, RegraspStats
from .roadmap import Roadmap, RoadmapOptions, build_roadmap, roadmap_for

__all__ = ["Plan", "PlanOptions", "PlanStats", "RegraspStats", "Planner", "plan", "planner_for", "STATUSES",
           "MODES", "PRODUCERS", "REGRASP", "PlanStatus", "Producer", "Mode", "RegraspMode",
           "Roadmap", "RoadmapOptions", "build_roadmap", "roadmap_for"]
