"""Re-verification of a path of object poses held by a grasp (used on every optimised path)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..clock import Clock
from ..geometry import Pose, interpolate
from ..grasp.grasp import Grasp, pinch_turn_check
from ..grasp.sampler import GraspSampler
from ..model.collision import CollisionModel
from ..model.trifinger import TriFinger
from ..workspace import in_workspace

__all__ = ["verify_path"]

Array = NDArray[np.float64]


def verify_path(robot: TriFinger, collision: CollisionModel, sampler: GraspSampler, grasp: Grasp, P: Array,
                Q: Array, J: Array, max_step: float, substeps: int = 4, max_drift: float = 1e-3,
                clock: Clock | None = None) -> str:
    """Check a path with Pinocchio and Coal; "" when it holds, else the first reason it does not.

    The path holds when consecutive joint configurations differ by at most ``max_step`` [rad] per joint,
    every configuration lies within the joint limits, a two-finger grasp turns the object only about axes
    it can drive (:func:`~rrc_opt.grasp.grasp.pinch_turn_check`), and at every knot and at ``substeps``
    points of each interval (poses interpolated, joints linearly) the object is in the workspace (between
    knots it may dip 1 mm into the floor, the interpolation's chord error), the active fingertips lie within
    ``max_drift`` [m] of their contacts and above the floor, and nothing collides but the active tips with
    the object and the floor.

    Args:
        robot, collision, sampler: the models of the planner.
        grasp: the grasp the path keeps.
        P, Q, J: the path: positions (n, 3) [m], quaternions (n, 4), joints (n, 9) [rad].
        clock: charged one pose check per checked pose (None: nothing charged).
    """
    allowed = sampler.allowed_pairs(grasp.active)
    act = grasp.active
    zmin = sampler.tip_radius - sampler.options.floor_tolerance
    corners = sampler.obj.corners
    if np.any(np.abs(np.diff(J, axis=0)) > max_step + 1e-9):
        return "joint step"
    if np.any(robot.lower - 1e-9 > J) or np.any(robot.upper + 1e-9 < J):
        return "joint limits"
    turn_ok = pinch_turn_check(grasp)
    if turn_ok is not None and not all(turn_ok(Q[i], Q[i + 1]) for i in range(len(Q) - 1)):
        return "turn about the contact line"
    for i in range(len(P)):
        for t in (np.arange(substeps) / substeps if i + 1 < len(P) else (0.0,)):
            if t == 0.0:
                p, q, j = P[i], Q[i], J[i]
            else:
                Pi, Qi = interpolate(P[i], Q[i], P[i + 1], Q[i + 1], [t])
                p, q, j = Pi[0], Qi[0], (1 - t) * J[i] + t * J[i + 1]
            pose = Pose(p, q)
            if clock is not None:
                clock.charge("pose_check")
            if not in_workspace(corners, p, pose.rotation, 0.0 if t == 0.0 else 1e-3):
                return "object outside the workspace"
            targets = grasp.tip_targets(pose)
            tips = robot.fingertip_positions(j)
            if np.max(np.linalg.norm(tips[act] - targets[act], axis=1)) > max_drift:
                return "contact drift"
            if np.any(tips[act, 2] < zmin):
                return "fingertip below the floor"
            if collision.in_collision(j, pose, allowed=allowed):
                pairs = collision.colliding_pairs(j, pose, allowed=allowed)
                return f"collision {pairs} at knot {i + t:.2f}"
    return ""
