"""The grasp-planning loop and its parts (see :mod:`rrc_opt.planning.loop`)."""

from .loop import MODES, PRODUCERS, REGRASP, STATUSES, Plan, Planner, PlanOptions, plan, planner_for

__all__ = ["Plan", "PlanOptions", "Planner", "plan", "planner_for", "STATUSES", "MODES", "PRODUCERS", "REGRASP"]
