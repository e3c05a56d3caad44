"""Goal targets of the planning loop and the random poses its RRT explores.

Goal orientation: levels 1-3 ignore it; the object keeps its start orientation (or, where that would put it
below the floor at the goal, takes the resting orientation nearest it) and the search runs over positions
only. Level 4 plans to the goal orientation; for the cuboid, whose rotation about the long axis
is free, to the goal orientation turned about its long axis in steps of :data:`SPIN_STEP`: each grasp to a
turn it holds the object at, the turn nearest the start first.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..geometry import (
    Pose,
    axis_quat,
    quat_exp,
    quat_multiply,
    quat_to_matrix,
    random_quaternions,
    rotation_angle,
    slerp,
)
from ..model.objects import ObjectSpec
from ..task import Goal
from ..workspace import ARENA_RADIUS, MAX_HEIGHT, in_workspace
from .alignment import resting_orientation

__all__ = ["Target", "goal_targets", "pose_sampler", "SPIN_STEP"]

Array = NDArray[np.float64]
Target = tuple[Array, Array]
"""A goal target: position (3,) [m] and quaternion (4,) (x, y, z, w)."""

SPIN_STEP = math.radians(30.0)
"""Step [rad] of the cuboid's level-4 goal targets about its long axis."""
_Y_AXIS = np.array([0.0, 1.0, 0.0])


def goal_targets(goal: Goal, start: Pose) -> list[Target]:
    """Goal targets, the preferred one first.

    Levels 1-3: the goal position at the start orientation, or where the object would reach below the floor
    there (a cuboid standing on an end, a goal lower than its centre), at the resting orientation nearest the
    start's (:func:`~rrc_opt.planning.alignment.resting_orientation`). Level 4: the goal pose; for the cuboid, whose
    rotation about its long (y) axis is free, the goal turned about that axis in steps of :data:`SPIN_STEP`,
    nearest the start first (those that keep the object in the workspace; the nearest when none does)."""
    if goal.level != 4:
        p, q = goal.pose.position, start.orientation
        if not in_workspace(goal.obj.corners, p, quat_to_matrix(q)):
            # (e.g. a cuboid standing on an end, and a goal lower than its centre): lying down there.
            q = resting_orientation(q, goal.obj)
        return [(p.copy(), q.copy())]
    if not goal.obj.long_axis_cost:
        return [(goal.pose.position.copy(), goal.pose.orientation.copy())]
    # The spin about the long axis nearest the start, then the others in steps, nearest first.
    th = np.linspace(-np.pi, np.pi, 721)[:-1]
    cands = quat_multiply(goal.pose.orientation, axis_quat(_Y_AXIS, th))
    best = th[np.argmin(rotation_angle(cands, start.orientation))]
    steps = np.arange(0.0, 2 * np.pi - 1e-9, SPIN_STEP)
    quats = quat_multiply(goal.pose.orientation, axis_quat(_Y_AXIS, best + steps))
    quats = quats[np.argsort(rotation_angle(quats, start.orientation), kind="stable")]
    p = goal.pose.position
    corners = goal.obj.corners
    out = [(p.copy(), q) for q in quats if in_workspace(corners, p, quat_to_matrix(q))]
    return out or [(p.copy(), quats[0])]


def pose_sampler(obj: ObjectSpec, level: int, start: Pose, target_q: Array
                 ) -> Callable[[np.random.Generator], Target]:
    """The RRT's random poses: positions uniform over the arena's cylinder (the object's centre at least its
    smallest half size inside the wall, between resting height and :data:`~rrc_opt.workspace.MAX_HEIGHT`);
    at levels 1-3 the start orientation; at level 4 a uniformly random orientation half of the time, else a
    point on the slerp from the start to ``target_q`` turned by up to 0.3 rad."""
    r_max = ARENA_RADIUS - float(np.min(obj.half_size))
    z_lo, z_hi = obj.min_height, MAX_HEIGHT
    q_start = start.orientation

    def sample(rng: np.random.Generator) -> Target:
        r = r_max * math.sqrt(rng.random())
        th = rng.uniform(0, 2 * math.pi)
        p = np.array([r * math.cos(th), r * math.sin(th), rng.uniform(z_lo, z_hi)])
        if level != 4:
            return p, q_start
        if rng.random() < 0.5:
            return p, random_quaternions(rng, 1)[0]
        base = slerp(q_start, target_q, rng.random())
        v = rng.normal(size=3)
        v *= rng.uniform(0, 0.3) / np.linalg.norm(v)
        return p, quat_multiply(quat_exp(v), base)

    return sample
