"""The object's workspace: inside the arena wall, on or above the floor, no higher than the highest goal.

One test, :func:`workspace_violation` (and its fast boolean form :func:`in_workspace`), serves goal
validation, the planner's pose checks, the grasp sampler and the start repair. An object pose is in the
workspace when every corner of the object lies inside the arena circle (radius :data:`ARENA_RADIUS`
about the origin, the floor's centre), no corner lies below the floor (z = 0) and the centre is no
higher than :data:`MAX_HEIGHT`; each bound is met to :data:`EPS`.

A measured object in soft contact may sink into the floor or reach past the arena radius by a little:
:func:`repair_start` moves it back when it is off by at most :data:`START_SINK_TOLERANCE`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .geometry import Pose

__all__ = ["ARENA_RADIUS", "MAX_HEIGHT", "EPS", "START_SINK_TOLERANCE", "in_workspace", "workspace_violation",
           "repair_start"]

Array = NDArray[np.float64]

ARENA_RADIUS = 0.195
"""Radius [m] of the arena's inner wall at the floor, about the origin."""
MAX_HEIGHT = 0.1
"""Highest goal height [m] of the object's centre."""
EPS = 1e-6
"""Rounding allowance [m] on every workspace bound."""
START_SINK_TOLERANCE = 0.002
"""How far [m] the object's lowest corner may be below the floor, and its farthest corner beyond
:data:`ARENA_RADIUS`, at the start (a measured pose in soft contact) for :func:`repair_start` to move it back."""


def in_workspace(corners: Array, position: Array, rotation: Array, floor_tol: float = 0.0) -> bool:
    """Whether the object is in the workspace (see the module docstring).

    Args:
        corners: (k, 3) the object's corners in its own frame [m] (``ObjectSpec.corners``).
        position: (3,) the object's centre [m], world frame.
        rotation: (3, 3) the object's orientation.
        floor_tol: extra depth [m] the lowest corner may reach below the floor (>= 0).
    """
    C = corners @ rotation.T + position
    return bool(
        C[:, 2].min() >= -EPS - floor_tol
        and np.max(C[:, 0] ** 2 + C[:, 1] ** 2) <= (ARENA_RADIUS + EPS) ** 2
        and position[2] <= MAX_HEIGHT + EPS
    )


def workspace_violation(corners: Array, pose: Pose, floor_tol: float = 0.0) -> str:
    """"" when the object at ``pose`` is in the workspace, else which bounds it violates, with its values.

    Arguments as in :func:`in_workspace`; the same test.
    """
    C = corners @ pose.rotation.T + pose.position
    out = []
    zmin = float(C[:, 2].min())
    if zmin < -EPS - floor_tol:
        out.append(f"lowest corner z = {zmin:.4f} m (>= {-floor_tol if floor_tol else 0.0:g})")
    r = float(np.sqrt(np.max(C[:, 0] ** 2 + C[:, 1] ** 2)))
    if r > ARENA_RADIUS + EPS:
        out.append(f"corner radius {r:.4f} m (<= {ARENA_RADIUS})")
    if pose.position[2] > MAX_HEIGHT + EPS:
        out.append(f"centre z = {pose.position[2]:.4f} m (<= {MAX_HEIGHT})")
    return ", ".join(out)


def repair_start(corners: Array, pose: Pose) -> Pose:
    """``pose`` lifted out of the floor and moved in from the arena wall, each only when the object is off by
    at most :data:`START_SINK_TOLERANCE` [m] there (the same pose when it needs neither, or more than that).

    The lift is the depth of the lowest corner below the floor. The move in takes the farthest corner in
    along its radius to just inside :data:`ARENA_RADIUS`, then the next one that still reaches past, and so
    on: the object moves by its reach past the wall, up to ~10 % more when two corners are near the wall.

    Args:
        corners: (k, 3) the object's corners in its own frame [m].
        pose: the measured pose.
    """
    C = corners @ pose.rotation.T + pose.position
    sink = -float(np.min(C[:, 2]))
    out = math.sqrt(float(np.max(C[:, 0] ** 2 + C[:, 1] ** 2))) - ARENA_RADIUS
    shift = np.zeros(3)
    if 0.0 < sink <= START_SINK_TOLERANCE:
        shift[2] = sink
    for _ in range(20 if 0.0 < out <= START_SINK_TOLERANCE else 0):  # the farthest corner in, in turn
        D = C[:, :2] + shift[:2]
        r = np.hypot(D[:, 0], D[:, 1])
        far = int(np.argmax(r))
        if r[far] <= ARENA_RADIUS:
            break
        shift[:2] -= (r[far] - ARENA_RADIUS + 1e-7) * D[far] / r[far]
    return Pose(pose.position + shift, pose.orientation) if shift.any() else pose
