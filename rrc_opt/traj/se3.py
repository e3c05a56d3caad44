"""Object poses in SE(3) as arrays: distance, interpolation, sampling.

Poses are stored as positions (n, 3) [m] and unit quaternions (n, 4) (x, y, z, w).
The distance weighs position and rotation like the RRC cost:

    d = |dp| / POSITION_SCALE + angle / pi

with ``POSITION_SCALE`` = 0.39 m (the arena's diameter, the RRC xy range) and
``angle`` the rotation angle between the orientations [rad]. Interpolation is a
straight line in position and a slerp in rotation.
"""

from __future__ import annotations

import numpy as np

__all__ = ["POSITION_SCALE", "distance", "distances_to", "interpolate", "rotation_angle", "slerp", "random_quaternions"]

POSITION_SCALE = 0.39
"""Position length [m] equivalent to a rotation of pi in :func:`distance`."""


def rotation_angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] in [0, pi] between unit quaternions (..., 4)."""
    d = np.abs(np.sum(q1 * q2, axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def distance(p1, q1, p2, q2) -> float:
    """Pose distance (see the module docstring) between (p1, q1) and (p2, q2)."""
    return float(np.linalg.norm(np.subtract(p1, p2)) / POSITION_SCALE + rotation_angle(np.asarray(q1), np.asarray(q2)) / np.pi)


def distances_to(P: np.ndarray, Q: np.ndarray, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distances (n,) from the poses (P (n, 3), Q (n, 4)) to the pose (p, q) (vectorised)."""
    dp = np.sqrt(np.sum((P - p) ** 2, axis=1))
    return dp / POSITION_SCALE + rotation_angle(Q, q) / np.pi


def slerp(q1: np.ndarray, q2: np.ndarray, t) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions, shortest arc; ``t`` scalar or (m,) -> (4,) or (m, 4)."""
    t = np.asarray(t, dtype=float)
    dot = float(np.dot(q1, q2))
    if dot < 0.0:
        q2, dot = -q2, -dot
    if dot > 0.9995:
        out = q1 + np.multiply.outer(t, q2 - q1)
    else:
        theta = np.arccos(dot)
        s = np.sin(theta)
        out = np.multiply.outer(np.sin((1 - t) * theta) / s, q1) + np.multiply.outer(np.sin(t * theta) / s, q2)
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def interpolate(p1, q1, p2, q2, t):
    """Poses at fractions ``t`` (m,) along the segment: positions (m, 3), quaternions (m, 4)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    P = np.asarray(p1) + np.multiply.outer(t, np.subtract(p2, p1))
    return P, slerp(np.asarray(q1, float), np.asarray(q2, float), t)


def random_quaternions(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 4) uniformly distributed unit quaternions (x, y, z, w)."""
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)
