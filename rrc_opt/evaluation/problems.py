"""The episodes of a sweep: episode ``i`` of an (object, level) cell always gets the same start, goal and
seeds, whatever the variant, the platform or the order in which a sweep runs them.

Two start distributions (:data:`STARTS`): ``"standard"``, the RRC's (:func:`~rrc_opt.sample_initial_pose`:
resting on a largest face, the centre no farther out than the object's bounding radius allows), and
``"anywhere"`` (:func:`sample_start_anywhere`), which also starts the object against the wall and the
cuboid standing on its end."""

from __future__ import annotations

import math
from typing import Literal, get_args

import numpy as np
from scipy.spatial.transform import Rotation

from .._checks import as_rng
from ..errors import InvalidInputError
from ..geometry import Pose
from ..model.objects import ObjectSpec, get_object
from ..model.trifinger import DEFAULT_Q
from ..task import LEVELS, Goal, State, resting_faces, sample_goal, sample_initial_pose
from ..workspace import ARENA_RADIUS

__all__ = ["episode_problem", "OBJECT_IDS", "STARTS", "Starts", "sample_start_anywhere", "NEAR_WALL"]

Starts = Literal["standard", "anywhere"]
"""A start distribution (see the module docstring)."""
STARTS: tuple[Starts, ...] = get_args(Starts)
NEAR_WALL = 0.02
"""A start near the wall has its outermost corner this close to the wall or closer [m]."""

OBJECT_IDS = {"cube": 0, "cuboid": 1}
"""Stable numbers of the objects in the seed sequences."""


def sample_start_anywhere(obj: ObjectSpec | str, rng: np.random.Generator | int = 0) -> Pose:
    """A start pose on the floor anywhere in the arena, turned at random about the vertical.

    A third of the starts lie against the wall (the outermost corner within :data:`NEAR_WALL` of it); a
    quarter of the cuboid's stand on an end (the long axis vertical), the others rest on a largest face.
    Where not against the wall, the centre is uniform over the disc the object fits in at that orientation
    (so some of those lie near the wall too)."""
    spec = get_object(obj)
    gen = as_rng(rng)
    u = gen.random()
    faces, low = resting_faces(spec)
    if spec.long_axis_cost and u < 0.25:  # on an end: the long (y) axis vertical
        face, height = Rotation.from_euler("x", math.pi / 2), float(spec.half_size[1])
    else:
        face, height = faces[int(gen.integers(len(faces)))], low
    rot = Rotation.from_euler("z", gen.uniform(0.0, 2.0 * math.pi)) * face
    xy = rot.apply(spec.corners)[:, :2]
    theta = gen.uniform(0.0, 2.0 * math.pi)
    direction = np.array([math.cos(theta), math.sin(theta)])

    def farthest(reach: float, hi: float = ARENA_RADIUS) -> float:
        """The largest distance (up to ``hi``) of the centre from the arena's along ``direction`` at which the
        outermost corner lies within ``reach`` of it (bisection: the corner's distance grows with the centre's)."""
        lo = 0.0
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if np.max(np.linalg.norm(xy + mid * direction, axis=1)) <= reach else (lo, mid)
        return lo

    r_fit = farthest(ARENA_RADIUS)  # where the object just fits
    if not 1 / 3 <= u < 2 / 3:  # not against the wall: uniform over the disc it fits in
        r = r_fit * math.sqrt(gen.random())
    else:  # the outermost corner within NEAR_WALL of the wall
        r = farthest(ARENA_RADIUS - gen.uniform(0.0, NEAR_WALL), r_fit)
    return Pose(np.array([r * direction[0], r * direction[1], height]), rot.as_quat())


def episode_problem(obj: str, level: int, index: int, base_seed: int = 0,
                    starts: Starts = "standard") -> tuple[State, Goal]:
    """The start (fingers at the default configuration, the object resting at a random pose on the floor)
    and the goal of episode ``index`` of the cell (``obj``, ``level``).

    Drawn from ``numpy.random.default_rng([base_seed, object id, level, index])``: the start as
    :func:`~rrc_opt.sample_initial_pose`, then the goal as :func:`~rrc_opt.sample_goal`. With ``starts``
    ``"anywhere"`` the same goal, and the start from :func:`sample_start_anywhere` with its own generator
    (``[base_seed, object id, level, index, 1]``).
    """
    if starts not in STARTS:
        raise InvalidInputError(f"starts must be one of {STARTS}, got {starts!r}")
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
    if starts == "anywhere":
        start = sample_start_anywhere(spec, np.random.default_rng([int(base_seed), OBJECT_IDS[obj], int(level),
                                                                   int(index), 1]))
    return State(DEFAULT_Q, np.zeros(9), start, spec), goal
