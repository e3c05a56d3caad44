"""Grasps: fingertip contacts on the object, in the object frame.

A :class:`Grasp` holds, for each finger (rows: finger 0, 120, 240), a contact
point on the object's surface and the inward surface normal there, both in the
object frame, so the grasp moves with the object. A finger may be inactive
(partial grasps with one or two fingers); its row is then unused. The fingertip
is a sphere of radius ``tip_radius`` (read from the URDF's tip mesh) whose
centre, the fingertip frame, sits on the outward normal at ``tip_radius`` from
the contact: the sphere touches the face.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, positive
from ..errors import InvalidInputError
from ..geometry import Pose, quat_to_matrix, rotation_error
from ..model.objects import ObjectSpec, get_object

__all__ = ["Grasp", "contacts_from_fingertips", "pinch_turn_check", "pinch_turn_ok", "MAX_PINCH_SPIN"]

Array = NDArray[np.float64]
PinchTurnCheck = Callable[[ArrayLike, ArrayLike], bool]
"""``ok(q0, q1)``: whether a grasp can turn the object from orientation ``q0`` to ``q1`` (quaternions (4,))."""

MAX_PINCH_SPIN = 0.1
"""Largest cosine between a two-finger grasp's contact line and the axis it turns the object about (the turn
about the line, which the grasp cannot drive, stays within 10 % of the whole turn)."""


@dataclass(frozen=True, eq=False)
class Grasp:
    """Fingertip contacts on an object.

    Attributes:
        points: (3, 3) contact points in the object frame [m], one row per finger.
        normals: (3, 3) inward unit surface normals at the contacts (object frame).
        active: (3,) bool, the fingers that touch the object.
        obj: the object.
        tip_radius: fingertip sphere radius [m].
        q: (9,) joint configuration that realises the grasp at the pose it was
            found for (inactive fingers at their given joints), or None.
        score: the sampler's ranking value (lower is better), 0 when unranked.
        source: where the contacts came from ("heuristic", "random", "fingertips").
    """

    points: Array
    normals: Array
    active: NDArray[np.bool_]
    obj: ObjectSpec
    tip_radius: float = 0.01
    q: Array | None = None
    score: float = 0.0
    source: str = ""
    margin: float = field(default=0.0)

    def __post_init__(self) -> None:
        pts = as_array(self.points, (3, 3), "points").copy()
        nrm = as_array(self.normals, (3, 3), "normals").copy()
        act = np.asarray(self.active, dtype=bool).copy()
        if act.shape != (3,):
            raise InvalidInputError(f"active must have shape (3,), got {act.shape}")
        if not act.any():
            raise InvalidInputError("a grasp needs at least one active finger, got active = [False, False, False]")
        lengths = np.linalg.norm(nrm[act], axis=1)
        if np.any(lengths < 1e-9):
            raise InvalidInputError(f"normals of active fingers must be non-zero, got {nrm[act].tolist()}")
        nrm[act] /= lengths[:, None]
        for a in (pts, nrm, act):
            a.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "normals", nrm)
        object.__setattr__(self, "active", act)
        object.__setattr__(self, "obj", get_object(self.obj))
        object.__setattr__(self, "tip_radius", positive(self.tip_radius, "tip_radius"))
        if self.q is not None:
            q = as_array(self.q, (9,), "q").copy()
            q.setflags(write=False)
            object.__setattr__(self, "q", q)

    @property
    def n_active(self) -> int:
        """Number of active fingers (1-3)."""
        return int(self.active.sum())

    @property
    def fingers(self) -> NDArray[np.intp]:
        """Indices (0-2) of the active fingers."""
        return np.flatnonzero(self.active)

    def tip_targets(self, pose: Pose) -> Array:
        """(3, 3) world positions [m] of the fingertip centres for the object at ``pose``.

        Rows of inactive fingers are the contact rows mapped too (unused).
        """
        local = self.points - self.normals * self.tip_radius
        out: Array = local @ pose.rotation.T + pose.position
        return out

    def contact_points_world(self, pose: Pose) -> Array:
        """(3, 3) contact points in the world frame [m]."""
        out: Array = self.points @ pose.rotation.T + pose.position
        return out

    def normals_world(self, pose: Pose) -> Array:
        """(3, 3) inward normals in the world frame."""
        out: Array = self.normals @ pose.rotation.T
        return out

    def with_q(self, q: Array | None) -> Grasp:
        """A copy realised by joint configuration ``q`` (9,) [rad]."""
        return Grasp(self.points, self.normals, self.active, self.obj, self.tip_radius, q, self.score, self.source,
                     self.margin)

    def __repr__(self) -> str:
        return (
            f"Grasp(fingers={self.fingers.tolist()}, source={self.source!r}, score={self.score:.4g}, "
            f"points={np.round(self.points[self.active], 4).tolist()})"
        )


def contacts_from_fingertips(
    tips_world: ArrayLike, pose: Pose, obj: ObjectSpec | str, tip_radius: float, active: ArrayLike | None = None
) -> Grasp:
    """The grasp made by fingertip centres ``tips_world`` (3, 3) [m] on the object at ``pose``.

    Each tip centre is projected on the nearest face of the object (as the RRC
    2020 system does); the contact is the projected point, the normal the
    face's inward normal.
    """
    spec = get_object(obj)
    tips = as_array(tips_world, (3, 3), "tips_world")
    local = (tips - pose.position) @ pose.rotation
    proj, outward = spec.project_to_surface(local)
    act = np.ones(3, bool) if active is None else np.asarray(active, dtype=bool)
    return Grasp(proj, -outward, act, spec, tip_radius, source="fingertips")


def pinch_turn_ok(line: ArrayLike, q0: ArrayLike, q1: ArrayLike, max_spin: float = MAX_PINCH_SPIN) -> bool:
    """Whether the rotation from orientation ``q0`` to ``q1`` (quaternions (4,), x, y, z, w) turns about an axis
    within ``max_spin`` (cosine) of perpendicular to ``line`` (3,), a unit direction in the object frame, taken
    with the object at ``q0``. (Along a slerp the axis is fixed in the world and in the object alike, so the test
    holds for the whole slerp.)"""
    r = rotation_error(q1, q0)  # the world-frame rotation axis times the angle
    s = math.sqrt(float(r @ r))
    if s < 1e-12:
        return True
    d = quat_to_matrix(q0) @ np.asarray(line, dtype=float)
    return abs(float(r @ d)) <= max_spin * s


def pinch_turn_check(grasp: Grasp, max_spin: float = MAX_PINCH_SPIN) -> PinchTurnCheck | None:
    """For a two-finger grasp, ``ok(q0, q1) -> bool`` (:func:`pinch_turn_ok` about its contact line): two point
    contacts exert no torque about the line through them, so they cannot turn the object about it. None for
    other grasps."""
    if grasp.n_active != 2:
        return None
    a, b = grasp.points[grasp.active]
    line = (b - a) / np.linalg.norm(b - a)
    return lambda q0, q1: pinch_turn_ok(line, q0, q1, max_spin)
