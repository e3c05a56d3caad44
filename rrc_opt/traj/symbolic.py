"""CasADi expressions of the TriFinger's kinematics, built from the Pinocchio model.

The PyPI build of Pinocchio has no CasADi bindings, so the fingertip positions
are rebuilt symbolically by walking the model's joints: each joint's placement
in its parent and its rotation about its axis (revolute joints about x, y or
z, the only kind the TriFinger has). Built once per model and cached.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import casadi as ca
import numpy as np

from ..errors import ModelError
from ..model.trifinger import TriFinger

__all__ = ["fingertip_function", "points_function", "rotation_expr"]

_AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


def _rot(axis: int, c: ca.SX, s: ca.SX) -> ca.SX:
    """Rotation matrix (CasADi SX) about a coordinate axis with cosine ``c`` and sine ``s``."""
    if axis == 0:
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if axis == 1:
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def rotation_expr(quat: ca.SX) -> ca.SX:
    """(3, 3) rotation matrix of the unit quaternion ``quat`` (4,) = (x, y, z, w), as a CasADi expression."""
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def fingertip_function(robot: TriFinger) -> ca.Function:
    """CasADi function ``tips(q (9,)) -> (9,)``: fingertip positions [m] stacked finger 0, 120, 240."""
    return _build(id(robot.model), robot)


def points_function(robot: TriFinger, points: Sequence[tuple[int, Sequence[float]]]) -> ca.Function:
    """CasADi function ``q (9,) -> (3, m)``: world positions [m] of ``points``.

    ``points`` is a tuple of (joint id, (x, y, z) in that joint's frame).
    """
    q, R, t = _frames(robot)
    cols = [t[j] + R[j] @ ca.SX(np.asarray(p, dtype=float)) for j, p in points]
    return ca.Function("points", [q], [ca.horzcat(*cols)], ["q"], ["points"])


def _frames(robot: TriFinger) -> tuple[ca.SX, list[ca.SX], list[ca.SX]]:
    """Symbolic joint placements (rotation, translation) of every joint, in the world frame."""
    m = robot.model
    q = ca.SX.sym("q", m.nq)
    R = [ca.SX.eye(3)] * m.njoints
    t = [ca.SX.zeros(3)] * m.njoints
    for j in range(1, m.njoints):
        kind = m.joints[j].shortname()
        if kind not in _AXES:
            raise ModelError(f"joint {m.names[j]} is a {kind}; symbolic kinematics supports RX, RY, RZ joints")
        M = m.jointPlacements[j]
        parent = m.parents[j]
        Rp = R[parent] @ ca.SX(np.asarray(M.rotation))
        tp = t[parent] + R[parent] @ ca.SX(np.asarray(M.translation))
        qi = q[m.joints[j].idx_q]
        R[j] = Rp @ _rot(_AXES[kind], ca.cos(qi), ca.sin(qi))
        t[j] = tp
    return q, R, t


@lru_cache(maxsize=4)
def _build(_key: int, robot: TriFinger) -> ca.Function:
    m = robot.model
    q, R, t = _frames(robot)
    tips = []
    for fid in robot.tip_frame_ids:
        f = m.frames[fid]
        tips.append(t[f.parentJoint] + R[f.parentJoint] @ ca.SX(np.asarray(f.placement.translation)))
    return ca.Function("fingertips", [q], [ca.vertcat(*tips)], ["q"], ["tips"])
