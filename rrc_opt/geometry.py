"""Rigid-body geometry: poses, unit quaternions and the pose distance of the planner.

Every rotation helper of the library lives here, so that the quaternion
convention is written down once: unit quaternions are **(x, y, z, w)**, as in
SciPy's ``Rotation`` and the RRC tools (MuJoCo's (w, x, y, z) is converted at
the MuJoCo boundary only, :mod:`rrc_opt.model.mujoco_scene`).

Functions taking arrays broadcast over leading axes: a quaternion argument is
(..., 4), a rotation vector (..., 3). The scalar fast paths
(:func:`quat_to_matrix`, :func:`rotation_error`) are written out in plain
floats for the controller's and the planner's hot loops, where SciPy's
``Rotation`` objects cost ~10 µs each; the rest goes through SciPy.

Pose distance (the planner's metric, weighing position like the RRC cost)::

    d = |dp| / POSITION_SCALE + angle / pi

with ``POSITION_SCALE`` = 0.39 m (the arena's diameter, the RRC xy range) and
``angle`` the rotation angle between the orientations [rad]. Interpolation is a
straight line in position and a slerp in rotation.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from ._checks import as_array, unit_quaternion
from .errors import InvalidInputError

__all__ = [
    "POSITION_SCALE",
    "Pose",
    "quat_to_matrix",
    "matrix_to_quat",
    "quat_multiply",
    "quat_conjugate",
    "quat_exp",
    "quat_log",
    "rotation_error",
    "rotation_angle",
    "axis_quat",
    "yaw_quat",
    "slerp",
    "random_quaternions",
    "distance",
    "distances_to",
    "interpolate",
    "segment_lengths",
    "path_length",
]

Array = NDArray[np.float64]

POSITION_SCALE = 0.39
"""Position length [m] equivalent to a rotation of pi in :func:`distance`."""
_ORTHONORMAL_TOL = 1e-6
"""Largest entry of ``R^T R - I`` of a rotation matrix given to :meth:`Pose.from_matrix`."""


# ------------------------------------------------------------------ quaternions
def quat_to_matrix(q: ArrayLike) -> Array:
    """(3, 3) rotation matrix of the unit quaternion ``q`` (4,) = (x, y, z, w) (scalar fast path)."""
    x, y, z, w = np.asarray(q, dtype=float).reshape(4).tolist()
    R = np.array(
        (
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        )
    )
    return R.reshape(3, 3)


def matrix_to_quat(R: ArrayLike) -> Array:
    """Unit quaternions (..., 4) of the rotation matrices ``R`` (..., 3, 3)."""
    return np.asarray(Rotation.from_matrix(R).as_quat(), dtype=float)


def quat_multiply(a: ArrayLike, b: ArrayLike) -> Array:
    """Hamilton product ``a * b`` of quaternions (..., 4) (broadcast): the rotation ``b`` first, then ``a``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> Array:
    """Conjugates (the inverse rotations) of unit quaternions (..., 4)."""
    out = np.array(q, dtype=float, copy=True)
    out[..., :3] *= -1.0
    return out


def quat_exp(rotvec: ArrayLike) -> Array:
    """Unit quaternions (..., 4) of rotation vectors (..., 3) [rad] (axis times angle)."""
    v = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(a / 2) / a, with its series near 0
    k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0), 0.5 - angle**2 / 48.0)
    return np.concatenate([k * v, np.cos(half)], axis=-1)


def quat_log(q: ArrayLike) -> Array:
    """Rotation vectors (..., 3) [rad], norm in [0, pi], of unit quaternions (..., 4) (the shorter way round)."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., 3:4] < 0.0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:4])
    k = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0)
    return np.asarray(k * v, dtype=float)


def rotation_error(q_ref: ArrayLike, q: ArrayLike) -> Array:
    """(3,) rotation vector [rad] of ``R_ref R^T`` (world frame; norm in [0, pi]): the turn that takes the
    orientation ``q`` (4,) to ``q_ref`` (4,). Scalar fast path of ``quat_log(q_ref * conj(q))``."""
    x1, y1, z1, w1 = np.asarray(q_ref, dtype=float).reshape(4).tolist()
    x0, y0, z0, w0 = np.asarray(q, dtype=float).reshape(4).tolist()
    x2, y2, z2, w2 = -x0, -y0, -z0, w0
    vx = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    vy = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    vz = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    if w < 0.0:  # the shorter way round
        vx, vy, vz, w = -vx, -vy, -vz, -w
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    k = 2.0 if s < 1e-12 else 2.0 * math.atan2(s, w) / s
    return np.array([vx * k, vy * k, vz * k])


def rotation_angle(q1: ArrayLike, q2: ArrayLike) -> Array:
    """Rotation angles [rad] in [0, pi] between unit quaternions (..., 4) (broadcast).

    ``4 atan2(|a - b|, |a + b|)`` with ``b`` = ±``q2`` on the hemisphere of ``a`` = ``q1`` (the angle between
    the unit vectors a and b is half the rotation angle): accurate near 0 and pi, where ``2 acos(|a . b|)``
    loses half its digits (1e-8 rad for equal quaternions)."""
    a, b = np.asarray(q1, dtype=float), np.asarray(q2, dtype=float)
    if a.shape == (4,) and b.shape == (4,):  # the scalar fast path (the RRT's steering)
        x1, y1, z1, w1 = a.tolist()
        x2, y2, z2, w2 = b.tolist()
        if x1 * x2 + y1 * y2 + z1 * z2 + w1 * w2 < 0.0:
            x2, y2, z2, w2 = -x2, -y2, -z2, -w2
        d = math.sqrt((x1 - x2) ** 2 + (y1 - y2) ** 2 + (z1 - z2) ** 2 + (w1 - w2) ** 2)
        s = math.sqrt((x1 + x2) ** 2 + (y1 + y2) ** 2 + (z1 + z2) ** 2 + (w1 + w2) ** 2)
        return np.asarray(4.0 * math.atan2(d, s))
    b = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0.0, -b, b)
    d = np.sqrt(np.sum((a - b) ** 2, axis=-1))
    s = np.sqrt(np.sum((a + b) ** 2, axis=-1))
    return np.asarray(4.0 * np.arctan2(d, s), dtype=float)


def axis_quat(axis: ArrayLike, angle: ArrayLike) -> Array:
    """Quaternions (..., 4) of rotations by ``angle`` (...) [rad] about the unit ``axis`` (3,)."""
    a = np.asarray(angle, dtype=float)[..., None]
    return np.concatenate([np.sin(a / 2.0) * np.asarray(axis, dtype=float), np.cos(a / 2.0)], axis=-1)


def yaw_quat(yaw: ArrayLike) -> Array:
    """Quaternions (..., 4) of rotations by ``yaw`` (...) [rad] about the world z axis."""
    return axis_quat((0.0, 0.0, 1.0), yaw)


def slerp(q1: ArrayLike, q2: ArrayLike, t: ArrayLike) -> Array:
    """Spherical linear interpolation of unit quaternions along the shorter arc.

    ``q1``, ``q2`` (..., 4) and the fractions ``t`` (...) broadcast against each other: one pair at
    many fractions (``q1`` (4,), ``t`` (m,) -> (m, 4)), or row by row (``q1``, ``q2`` (m, 4), ``t`` (m,)).
    ``t`` = 0 gives ``q1``, ``t`` = 1 gives ``q2`` (or ``-q2``, the same rotation).
    """
    q1, q2 = np.asarray(q1, dtype=float), np.asarray(q2, dtype=float)
    f = np.asarray(t, dtype=float)[..., None]
    if q1.shape == (4,) and q2.shape == (4,):  # one pair: the weights from one scalar angle
        c = float(q1 @ q2)
        if c < 0.0:
            q2, c = -q2, -c
        theta = math.acos(min(c, 1.0))
        sin = math.sin(theta)
        if f.size == 1:  # one fraction: scalar weights
            u = float(f.reshape(-1)[0])
            a1, a2 = (1.0 - u, u) if sin < 1e-6 else (math.sin((1.0 - u) * theta) / sin, math.sin(u * theta) / sin)
            one = a1 * q1 + a2 * q2
            one /= math.sqrt(float(one @ one))
            return one.reshape(f.shape[:-1] + (4,))
        if sin < 1e-6:
            out1 = (1.0 - f) * q1 + f * q2
        else:
            out1 = (np.sin((1.0 - f) * theta) / sin) * q1 + (np.sin(f * theta) / sin) * q2
        return np.asarray(out1 / np.sqrt(np.sum(out1 * out1, axis=-1, keepdims=True)), dtype=float)
    dot = np.sum(q1 * q2, axis=-1, keepdims=True)
    q2 = np.where(dot < 0.0, -q2, q2)
    theta = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
    sin = np.sin(theta)
    small = sin < 1e-6
    safe = np.where(small, 1.0, sin)
    w1 = np.where(small, 1.0 - f, np.sin((1.0 - f) * theta) / safe)
    w2 = np.where(small, f, np.sin(f * theta) / safe)
    out = w1 * q1 + w2 * q2
    return np.asarray(out / np.linalg.norm(out, axis=-1, keepdims=True), dtype=float)


def random_quaternions(rng: np.random.Generator, n: int) -> Array:
    """(n, 4) unit quaternions drawn uniformly over the rotations."""
    q = rng.normal(size=(n, 4))
    return np.asarray(q / np.linalg.norm(q, axis=1, keepdims=True), dtype=float)


# ------------------------------------------------------------------ poses
class Pose:
    """A rigid transform: position (3,) [m] and unit quaternion orientation (4,) as (x, y, z, w).

    Immutable: both arrays are read-only copies, validated when built (a wrong shape, a non-finite value
    or a quaternion whose norm is off by more than 1e-3 raises :class:`~rrc_opt.InvalidInputError`; the
    quaternion is renormalised). Two poses are equal when their arrays are.
    """

    __slots__ = ("_R", "orientation", "position")

    position: Array
    orientation: Array
    _R: Array | None

    def __init__(self, position: ArrayLike, orientation: ArrayLike = (0.0, 0.0, 0.0, 1.0)) -> None:
        p = as_array(position, (3,), "position").copy()
        q = unit_quaternion(orientation, "orientation")
        p.setflags(write=False)
        q.setflags(write=False)
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "orientation", q)
        object.__setattr__(self, "_R", None)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"Pose is immutable: cannot set {name!r}")

    @classmethod
    def unchecked(cls, position: Array, orientation: Array) -> Pose:
        """A pose of arrays the library computed itself, for hot loops: neither validated nor copied.

        ``position`` must be a finite float64 (3,) array and ``orientation`` a unit float64 (4,) quaternion
        (x, y, z, w), both owned by the caller and never written again: they are made read-only here.
        """
        pose = object.__new__(cls)
        position.setflags(write=False)
        orientation.setflags(write=False)
        _set_position(pose, position)
        _set_orientation(pose, orientation)
        _set_rotation(pose, None)
        return pose

    @classmethod
    def identity(cls) -> Pose:
        """The identity transform."""
        return cls(np.zeros(3))

    @property
    def rotation(self) -> Array:
        """(3, 3) rotation matrix (read-only, computed once)."""
        R: Array | None = self._R
        if R is None:
            R = quat_to_matrix(self.orientation)
            R.setflags(write=False)
            _set_rotation(self, R)
        return R

    def matrix(self) -> Array:
        """(4, 4) homogeneous transform."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position
        return T

    @classmethod
    def from_matrix(cls, T: ArrayLike) -> Pose:
        """Build from a (4, 4) homogeneous transform: a rotation matrix (orthonormal to 1e-6, determinant +1),
        a translation [m] and the last row (0, 0, 0, 1); :class:`~rrc_opt.InvalidInputError` otherwise."""
        M = as_array(T, (4, 4), "T")
        R = M[:3, :3]
        if not (np.abs(R.T @ R - np.eye(3)).max() <= _ORTHONORMAL_TOL and np.linalg.det(R) > 0.0
                and np.array_equal(M[3], [0.0, 0.0, 0.0, 1.0])):
            raise InvalidInputError(f"T must be a homogeneous transform (a rotation matrix, a translation, the last "
                                    f"row (0, 0, 0, 1)), got {np.round(M, 6).tolist()}")
        return cls(M[:3, 3], matrix_to_quat(R))

    def transform(self, points: ArrayLike) -> Array:
        """Map (k, 3) (or (3,)) points from this pose's frame to the parent frame."""
        pts = np.asarray(points, dtype=float)
        return np.asarray(pts @ self.rotation.T + self.position, dtype=float)

    def compose(self, other: Pose) -> Pose:
        """The transform ``self * other`` (``other`` expressed in this pose's frame)."""
        return Pose(self.transform(other.position), quat_multiply(self.orientation, other.orientation))

    def inverse(self) -> Pose:
        """The inverse transform."""
        return Pose(-(self.rotation.T @ self.position), quat_conjugate(self.orientation))

    def __eq__(self, other: object) -> bool:
        return (
            isinstance(other, Pose)
            and np.array_equal(self.position, other.position)
            and np.array_equal(self.orientation, other.orientation)
        )

    def __hash__(self) -> int:
        return hash((self.position.tobytes(), self.orientation.tobytes()))

    def __reduce__(self) -> tuple[Any, ...]:
        return (Pose, (self.position.copy(), self.orientation.copy()))

    def __repr__(self) -> str:
        return (f"Pose(position={np.round(self.position, 5).tolist()}, "
                f"orientation={np.round(self.orientation, 5).tolist()})")


# The slots' own setters (Pose.__setattr__ refuses every assignment).
_set_position = Pose.__dict__["position"].__set__
_set_orientation = Pose.__dict__["orientation"].__set__
_set_rotation = Pose.__dict__["_R"].__set__


# ------------------------------------------------------------------ pose distance
def distance(p1: ArrayLike, q1: ArrayLike, p2: ArrayLike, q2: ArrayLike) -> float:
    """Pose distance (see the module docstring) between (p1 (3,), q1 (4,)) and (p2, q2)."""
    d = np.subtract(p1, p2)
    dp = math.sqrt(float(d @ d))
    return dp / POSITION_SCALE + float(rotation_angle(q1, q2)) / math.pi


def distances_to(P: Array, Q: Array, p: Array, q: Array) -> Array:
    """Distances (n,) from the poses (P (n, 3), Q (n, 4)) to the pose (p (3,), q (4,)) (vectorised)."""
    dp = np.sqrt(np.sum((P - p) ** 2, axis=1))
    return np.asarray(dp / POSITION_SCALE + rotation_angle(Q, q) / math.pi, dtype=float)


def interpolate(p1: ArrayLike, q1: ArrayLike, p2: ArrayLike, q2: ArrayLike, t: ArrayLike) -> tuple[Array, Array]:
    """Poses at fractions ``t`` (m,) along the segment: positions (m, 3), quaternions (m, 4)."""
    f = np.atleast_1d(np.asarray(t, dtype=float))
    a = np.asarray(p1, dtype=float)
    P = a + f[:, None] * (np.asarray(p2, dtype=float) - a)
    return P, slerp(q1, q2, f)


def segment_lengths(P: Array, Q: Array) -> Array:
    """Pose distances (n - 1,) between consecutive poses of a path (P (n, 3), Q (n, 4))."""
    dp = np.linalg.norm(np.diff(P, axis=0), axis=1) / POSITION_SCALE
    return np.asarray(dp + rotation_angle(Q[:-1], Q[1:]) / math.pi, dtype=float)


def path_length(P: Array, Q: Array) -> float:
    """Length of a path of poses in pose-distance units (0 for fewer than two poses)."""
    return float(np.sum(segment_lengths(P, Q))) if len(P) > 1 else 0.0
