"""rrc_opt: grasp and motion planning for dexterous manipulation with the TriFinger robot.

Conventions: SI units; quaternions (x, y, z, w); joint order finger 0, 120, 240,
upper, middle, lower joint each.
"""

import logging
from typing import Any

from . import _proxsuite  # noqa: F401  (first: ProxSuite's baseline build, see rrc_opt._proxsuite)
from .errors import InvalidInputError, ModelError, RoadmapError, RrcOptError
from .geometry import Pose
from .model.objects import CUBE, CUBOID, ObjectSpec
from .model.trifinger import TriFinger
from .task import Goal, State, evaluate_state, sample_goal, sample_initial_pose, validate_goal

logging.getLogger(__name__).addHandler(logging.NullHandler())

__version__ = "0.1.0"

# The planning and episode entry points import CasADi, TOPPRA and MuJoCo: loaded on first use.
_LAZY = {
    "plan": ("planning", "plan"),
    "PlanOptions": ("planning", "PlanOptions"),
    "Planner": ("planning", "Planner"),
    "plan_and_execute": ("control.episode", "plan_and_execute"),
    "EpisodeOptions": ("control.options", "EpisodeOptions"),
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(f".{module}", __name__), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "TriFinger",
    "ObjectSpec",
    "CUBE",
    "CUBOID",
    "Pose",
    "Goal",
    "State",
    "sample_goal",
    "sample_initial_pose",
    "evaluate_state",
    "validate_goal",
    "RrcOptError",
    "InvalidInputError",
    "RoadmapError",
    "ModelError",
    *_LAZY,
]
