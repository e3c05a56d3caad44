"""The episodes of a sweep: episode ``i`` of an (object, level) cell always gets the same start, goal and
seeds, whatever the variant, the platform or the order in which a sweep runs them."""

from __future__ import annotations

import numpy as np

from ..errors import InvalidInputError
from ..geometry import Pose
from ..model.objects import get_object
from ..model.trifinger import DEFAULT_Q
from ..task import LEVELS, Goal, State, sample_goal, sample_initial_pose

__all__ = ["episode_problem", "OBJECT_IDS"]

OBJECT_IDS = {"cube": 0, "cuboid": 1}
"""Stable numbers of the objects in the seed sequences."""


def episode_problem(obj: str, level: int, index: int, base_seed: int = 0) -> tuple[State, Goal]:
    """The start (fingers at the default configuration, the object resting at a random pose on the floor)
    and the goal of episode ``index`` of the cell (``obj``, ``level``).

    Drawn from ``numpy.random.default_rng([base_seed, object id, level, index])``: the start as
    :func:`~rrc_opt.sample_initial_pose`, then the goal as :func:`~rrc_opt.sample_goal`.
    """
    if obj not in OBJECT_IDS:
        raise InvalidInputError(f"object must be one of {tuple(OBJECT_IDS)}, got {obj!r}")
    if isinstance(level, bool) or level not in LEVELS:
        raise InvalidInputError(f"level must be one of {LEVELS}, got {level!r}")
    for name, v in (("index", index), ("base_seed", base_seed)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise InvalidInputError(f"{name} must be an integer >= 0, got {v!r}")
    rng = np.random.default_rng([int(base_seed), OBJECT_IDS[obj], int(level), int(index)])
    spec = get_object(obj)
    start: Pose = sample_initial_pose(spec, rng)
    goal = sample_goal(level, spec, rng)
    return State(DEFAULT_Q, np.zeros(9), start, spec), goal
