"""Resting orientations and alignment steps: the align-yaw and align-pitch strategy of the episode loop.

An object at level 4 is first brought, on the floor, to the resting orientation nearest the goal's
(:func:`resting_orientation`), in steps that one grasp can make (:func:`alignment_steps`); the goal plan
then has the least turning left to do.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from .._checks import unit_quaternion
from ..errors import InvalidInputError
from ..geometry import matrix_to_quat, quat_to_matrix, yaw_quat
from ..model.objects import ObjectSpec, get_object
from ..task import resting_faces

__all__ = ["resting_orientation", "alignment_steps", "ALIGN_MAX_YAW"]

Array = NDArray[np.float64]


def resting_orientation(goal_orientation: ArrayLike, obj: ObjectSpec | str = "cube",
                        start_orientation: ArrayLike | None = None) -> Array:
    """The orientation (x, y, z, w) resting on the floor that is nearest to ``goal_orientation``.

    The object rests on one of its largest faces (see :func:`~rrc_opt.task.resting_faces`)
    turned about the vertical. With ``start_orientation`` given, the face that is
    down in it stays down and only the yaw is chosen (the align-yaw motion);
    without, the face is chosen too (align-yaw and align-pitch). Nearest as the
    level-4 cost measures it: by the rotation angle, the closed-form maximiser of
    ``trace(R_goal^T R_z(yaw) F)``; for an object whose cost compares only the long
    (y) axis, by the angle between the long axes (the yaw that turns the long axis
    towards the goal's), ties (a vertical goal axis) broken by the rotation angle.
    """
    spec = get_object(obj)
    Rg = quat_to_matrix(unit_quaternion(goal_orientation, "goal_orientation"))
    if start_orientation is not None:
        Rs = quat_to_matrix(unit_quaternion(start_orientation, "start_orientation"))
        faces = [Rs]
    else:
        faces = [r.as_matrix() for r in resting_faces(spec)[0]]
    g = Rg[:, 1]
    best, best_key = Rg, (-math.inf, -math.inf)
    for F in faces:
        M = F @ Rg.T
        yaw = np.arctan2(M[0, 1] - M[1, 0], M[0, 0] + M[1, 1])
        v = F[:, 1]
        if spec.long_axis_cost and math.hypot(v[0], v[1]) > 1e-9 and math.hypot(g[0], g[1]) > 1e-9:
            yaw = np.arctan2(g[1], g[0]) - np.arctan2(v[1], v[0])
        R = Rotation.from_euler("z", yaw).as_matrix() @ F
        key = (round(float(R[:, 1] @ g), 9) if spec.long_axis_cost else 0.0, float(np.trace(Rg.T @ R)))
        if key > best_key:
            best, best_key = R, key
    return matrix_to_quat(best)


ALIGN_MAX_YAW = {"cube": math.radians(45.0), "cuboid": math.radians(90.0)}
"""Default largest turn about the vertical [rad] of one step of :func:`alignment_steps`, per object: the
grasp planner finds the cube's in-hand turns about the vertical reliably up to about 45 degrees, the
cuboid's (whose cost ignores the spin about its long axis) up to about 135 degrees."""


def alignment_steps(orientation: ArrayLike, goal_orientation: ArrayLike, obj: ObjectSpec | str = "cube",
                    max_yaw: float | None = None) -> list[Array]:
    """Resting orientations (x, y, z, w) that take the object from ``orientation`` to the resting
    orientation nearest ``goal_orientation``, one grasp at a time (the align-yaw and align-pitch motions).

    Each step is a 90 degree tilt about a horizontal axis of the object (a neighbouring face goes down;
    the cube only) or a turn about the vertical of at most ``max_yaw`` [rad] (None: the object's
    :data:`ALIGN_MAX_YAW`, the cube's for other objects); in-hand turns beyond these are rare to find.
    The target is :func:`resting_orientation` of the goal (face and yaw for the cube; yaw only for the
    cuboid, which keeps its face down). ``orientation`` is first snapped to the nearest resting
    orientation. The search runs breadth-first over up to three tilts.

    Returns:
        The orientations after each step, the target last; fewest steps (ties: the smaller total turn
        about the vertical, then fewer tilts). Empty when the object rests in the target already.
    """
    spec = get_object(obj)
    if max_yaw is None:
        max_yaw = ALIGN_MAX_YAW.get(spec.name, ALIGN_MAX_YAW["cube"])
    if isinstance(max_yaw, bool) or not (isinstance(max_yaw, (int, float)) and math.isfinite(max_yaw)
                                         and 0.0 < max_yaw <= math.pi):
        raise InvalidInputError(f"max_yaw must lie in (0, pi] rad, got {max_yaw!r}")
    here = quat_to_matrix(resting_orientation(orientation, spec))
    face = None if not spec.long_axis_cost else matrix_to_quat(here)
    target = quat_to_matrix(resting_orientation(goal_orientation, spec, face))

    def yaw_to_target(M: Array) -> float | None:  # the turn about the vertical to the target; None: other face
        D = target @ M.T
        return math.atan2(D[1, 0], D[0, 0]) if D[2, 2] > math.cos(math.radians(1.0)) else None

    def tilts(M: Array) -> Iterator[Array]:  # 90 degree turns about the object's horizontal axes
        for i in range(3):
            a = M[:, i]
            if abs(a[2]) < 1e-6:
                for sign in (1.0, -1.0):
                    yield np.asarray(Rotation.from_rotvec(sign * math.pi / 2 * a / np.linalg.norm(a)).as_matrix() @ M)

    best: tuple[tuple[int, float, int], list[Array], Array, float, int] | None = None
    frontier: list[tuple[Array, list[Array]]] = [(here, [])]
    max_tilts = 0 if spec.long_axis_cost else 3  # two tilts reach any face; three vary the yaw
    for depth in range(max_tilts + 1):
        nxt: list[tuple[Array, list[Array]]] = []
        for M, seq in frontier:
            yaw = yaw_to_target(M)
            if yaw is not None:
                turns = math.ceil(abs(yaw) / max_yaw - 1e-9)
                key = (depth + turns, round(abs(yaw), 9), depth)
                if best is None or key < best[0]:
                    best = (key, seq, M, yaw, turns)
            if depth < max_tilts:
                nxt += [(T, seq + [T]) for T in tilts(M)]
        frontier = nxt
    if best is None:  # the target's face is always reachable: by tilts (cube) or the same face (cuboid)
        raise RuntimeError("alignment search found no sequence of steps")
    _, out, M, yaw, turns = best
    for k in range(1, turns + 1):
        out.append(quat_to_matrix(yaw_quat(yaw * k / turns)) @ M)
    if out:
        out[-1] = target
    return [matrix_to_quat(R) for R in out]


