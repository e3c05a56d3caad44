"""Candidate contact sets of the grasp sampler, and the test whether two contacts can pinch the object.

A contact set is a pair (points (3, 3) [m], inward unit normals (3, 3)), one row per contact, in the
object frame. :func:`heuristic_contacts` gives each object's predefined sets, :func:`axis_contacts` the
sets that turn the object about an axis like a knob, and :func:`pinch_holds` whether two point contacts
can hold the object between them (friction cones, a line through the centre).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model.objects import ObjectSpec, get_object

__all__ = ["ContactSet", "heuristic_contacts", "axis_contacts", "pinch_holds"]

ContactSet = tuple[NDArray[np.float64], NDArray[np.float64]]
"""(points (3, 3) [m], inward unit normals (3, 3)) in the object frame, one row per contact."""


def heuristic_contacts(obj: ObjectSpec | str) -> list[ContactSet]:
    """Predefined contact sets [(points (3, 3), inward normals (3, 3))] in the object frame.

    Cube (all faces alike): two opposite face centres plus the centre of a third
    face, for each of the 3 opposite pairs and 4 third faces (12 sets).
    Elongated box (the cuboid): one contact at the centre of a long face and two
    on the opposite face, offset along the long axis by 0.3 x its length, for
    each of the four long faces (4 sets).
    """
    spec = get_object(obj)
    h = spec.half_size
    N = spec.face_normals  # outward, order +x, -x, +y, -y, +z, -z
    sets: list[ContactSet] = []
    long_axis = int(np.argmax(spec.size))
    elongated = spec.size[long_axis] > 1.5 * np.sort(spec.size)[1]
    if not elongated:
        for axis in range(3):
            pair = (2 * axis, 2 * axis + 1)
            for third in range(6):
                if third in pair:
                    continue
                faces = [pair[0], pair[1], third]
                pts = np.array([N[f] * h for f in faces])
                sets.append((pts, -N[faces]))
    else:
        offset = 0.3 * spec.size[long_axis]
        e = np.eye(3)[long_axis]
        for f in range(6):
            if f // 2 == long_axis:
                continue
            opp = f + 1 if f % 2 == 0 else f - 1
            pts = np.array([N[f] * h, N[opp] * h + offset * e, N[opp] * h - offset * e])
            sets.append((pts, -N[[f, opp, opp]]))
    return sets


def axis_contacts(
    obj: ObjectSpec | str, axis: ArrayLike, margin: float, friction: float | None = None
) -> list[ContactSet]:
    """Contact sets for turning the object about ``axis`` (3,) (object frame, through its centre).

    Two contacts on the line through the centre along the axis, where it leaves
    the box through a pair of opposite faces (the object turns about the line
    through them, like a knob). Where the line meets a face outside the friction
    cone (angle to the normal above atan(``friction``), default the object's),
    it is tilted towards the face normal to 0.9 x the cone's half-angle, so that
    the two tips can pinch the object; the points are kept ``margin`` [m] inside
    the face edges. The third contact is the centre of each face that the line
    does not leave through (up to four sets). Empty for a zero axis.
    """
    spec = get_object(obj)
    h = spec.half_size
    u = np.asarray(axis, dtype=float)
    n = float(np.linalg.norm(u))
    if n < 1e-9:
        return []
    u = u / n
    ax = int(np.argmax(np.abs(u) / h))
    mu = spec.friction if friction is None else float(friction)
    tangential = u.copy()
    tangential[ax] = 0.0
    t_norm = float(np.linalg.norm(tangential)) / abs(u[ax])  # tan of the angle to the face normal
    if t_norm > 0.9 * mu:
        u = u * (0.9 * mu / t_norm)
        u[ax] = np.sign(u[ax])
    pt = u * (h[ax] / abs(u[ax]))
    lim = np.maximum(h - margin, 0.0)
    pt = np.clip(pt, -lim, lim)
    pt[ax] = np.sign(u[ax]) * h[ax]
    N = spec.face_normals
    f_pos = 2 * ax + (0 if u[ax] > 0 else 1)
    f_neg = 2 * ax + (1 if u[ax] > 0 else 0)
    sets: list[ContactSet] = []
    for third in range(6):
        if third in (f_pos, f_neg):
            continue
        pts = np.array([pt, -pt, N[third] * h])
        sets.append((pts, -N[[f_pos, f_neg, third]]))
    return sets


def pinch_holds(
    p_a: ArrayLike, n_a: ArrayLike, p_b: ArrayLike, n_b: ArrayLike, friction: float, max_offset: float = math.inf
) -> bool:
    """Whether two point contacts (points (3,), inward normals (3,), object frame) can pinch the object:
    the line between them lies inside both friction cones (half-angle atan(``friction``)) and passes
    within ``max_offset`` [m] of the object's centre (two point contacts cannot resist a torque about
    their line, so gravity turns the object about a line that misses its centre of mass)."""
    d = np.subtract(p_b, p_a)
    L = float(np.linalg.norm(d))
    if L < 1e-12:
        return False
    c = 1.0 / math.sqrt(1.0 + friction * friction)  # cos of the cone's half-angle
    if not (d @ n_a >= c * L and -(d @ n_b) >= c * L):
        return False
    return float(np.linalg.norm(np.cross(np.asarray(p_a, float), d))) / L <= max_offset
