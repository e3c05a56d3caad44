"""The RRC 2020 task: poses, goals, robot state, goal sampling and the reward.

Conventions: SI units; quaternions are (x, y, z, w) as in scipy and the RRC tools;
the world frame has its origin at the arena centre on the floor, z up.

Goal sampling follows the organisers' ``move_cube`` / ``move_cuboid`` rules:
positions are drawn uniformly over a disc whose radius keeps the object's
bounding sphere inside the arena, heights uniformly up to :data:`MAX_HEIGHT`;
level 4 draws a uniform random orientation and lifts the lower height bound to
the bounding-sphere radius so that no corner can reach below the floor.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ._checks import as_array, unit_quaternion
from .errors import InvalidInputError
from .model.objects import CUBE, ObjectSpec, get_object

__all__ = [
    "ARENA_RADIUS",
    "MAX_HEIGHT",
    "EPISODE_STEPS",
    "Pose",
    "Goal",
    "State",
    "sample_goal",
    "sample_initial_pose",
    "validate_goal",
    "evaluate_state",
    "as_rng",
    "quat_to_matrix",
    "resting_orientation",
    "alignment_steps",
    "ALIGN_MAX_YAW",
]

ARENA_RADIUS = 0.195
"""Radius of the arena's inner wall around the origin [m]."""
MAX_HEIGHT = 0.1
"""Highest goal height of the object's centre [m]."""
EPISODE_STEPS = 120_000
"""Control steps of an episode at 1 kHz (two minutes)."""
LEVELS = (1, 2, 3, 4)
_TOL = 1e-6


def quat_to_matrix(q) -> np.ndarray:
    """(3, 3) rotation matrix of the unit quaternion ``q`` = (x, y, z, w)."""
    x, y, z, w = (float(v) for v in q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def as_rng(rng) -> np.random.Generator:
    """Return ``rng`` as a generator: a ``numpy.random.Generator`` passes through, an int seeds a new one."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise InvalidInputError(f"rng must be a numpy.random.Generator or an int seed, got {rng!r}")


@dataclass(frozen=True, eq=False)
class Pose:
    """A rigid transform: position (3,) [m] and unit quaternion orientation (4,) as (x, y, z, w)."""

    position: np.ndarray
    orientation: np.ndarray = (0.0, 0.0, 0.0, 1.0)

    def __post_init__(self):
        p = as_array(self.position, (3,), "position").copy()
        q = unit_quaternion(self.orientation, "orientation")
        p.setflags(write=False)
        q.setflags(write=False)
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "orientation", q)
        object.__setattr__(self, "_R", None)

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation matrix (read-only, computed once)."""
        if self._R is None:
            R = quat_to_matrix(self.orientation)
            R.setflags(write=False)
            object.__setattr__(self, "_R", R)
        return self._R

    def matrix(self) -> np.ndarray:
        """(4, 4) homogeneous transform."""
        T = np.eye(4)
        T[:3, :3] = self.rotation
        T[:3, 3] = self.position
        return T

    @classmethod
    def from_matrix(cls, T) -> "Pose":
        """Build from a (4, 4) homogeneous transform."""
        T = as_array(T, (4, 4), "T")
        return cls(T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat())

    def transform(self, points) -> np.ndarray:
        """Map (k, 3) (or (3,)) points from this pose's frame to the parent frame."""
        pts = np.asarray(points, dtype=float)
        return pts @ self.rotation.T + self.position

    def __eq__(self, other):
        return (
            isinstance(other, Pose)
            and np.array_equal(self.position, other.position)
            and np.array_equal(self.orientation, other.orientation)
        )

    def __repr__(self):
        return f"Pose(position={np.round(self.position, 5).tolist()}, orientation={np.round(self.orientation, 5).tolist()})"


@dataclass(frozen=True)
class Goal:
    """A goal pose for ``obj`` at difficulty ``level`` (1-4). Validated when built (see :func:`validate_goal`)."""

    pose: Pose
    level: int
    obj: ObjectSpec = CUBE

    def __post_init__(self):
        object.__setattr__(self, "obj", get_object(self.obj))
        if not isinstance(self.pose, Pose):
            raise InvalidInputError(f"pose must be a Pose, got {type(self.pose).__name__}")
        validate_goal(self.pose, self.level, self.obj)
        object.__setattr__(self, "level", int(self.level))

    def to_dict(self) -> dict:
        """The RRC goal format ``{"difficulty": ..., "goal": {"position": ..., "orientation": ...}}``."""
        return {
            "difficulty": self.level,
            "goal": {"position": self.pose.position.tolist(), "orientation": self.pose.orientation.tolist()},
        }

    def to_json(self, path: str | os.PathLike | None = None) -> str:
        """Serialise to the RRC goal JSON format; also write it to ``path`` when given."""
        text = json.dumps(self.to_dict())
        if path is not None:
            with open(path, "w", encoding="utf-8") as f:
                f.write(text)
        return text

    @classmethod
    def from_dict(cls, data: dict, obj="cube") -> "Goal":
        """Read the RRC goal format (see :meth:`to_dict`). The format does not name the object: pass ``obj``."""
        try:
            goal = data["goal"]
            return cls(Pose(goal["position"], goal["orientation"]), data["difficulty"], obj)
        except (KeyError, TypeError) as exc:
            raise InvalidInputError(
                'goal data must look like {"difficulty": 4, "goal": {"position": [x, y, z], '
                f'"orientation": [x, y, z, w]}}}}, got {data!r}'
            ) from exc

    @classmethod
    def from_json(cls, source: str | os.PathLike, obj="cube") -> "Goal":
        """Read a goal from a JSON string or from a file path."""
        text = str(source)
        if not text.lstrip().startswith("{"):
            with open(source, encoding="utf-8") as f:
                text = f.read()
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InvalidInputError(f"goal is not valid JSON: {exc}") from exc
        return cls.from_dict(data, obj)


@dataclass(frozen=True, eq=False)
class State:
    """Robot and object state.

    Attributes:
        q: (9,) joint positions [rad], finger 0, 120, 240; upper, middle, lower joint each.
        dq: (9,) joint velocities [rad/s].
        object_pose: pose of the object's centre in the world frame.
        obj: the object being manipulated.
    """

    q: np.ndarray
    dq: np.ndarray
    object_pose: Pose
    obj: ObjectSpec = CUBE

    def __post_init__(self):
        q = as_array(self.q, (9,), "q").copy()
        dq = as_array(self.dq, (9,), "dq").copy()
        q.setflags(write=False)
        dq.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "dq", dq)
        object.__setattr__(self, "obj", get_object(self.obj))
        if not isinstance(self.object_pose, Pose):
            raise InvalidInputError(f"object_pose must be a Pose, got {type(self.object_pose).__name__}")


def _check_level(level) -> int:
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or int(level) not in LEVELS:
        raise InvalidInputError(f"level must be one of {LEVELS}, got {level!r}")
    return int(level)


def bounding_radius(obj: ObjectSpec) -> float:
    """Radius of the object's bounding sphere (centre to corner) [m]."""
    return float(np.linalg.norm(obj.half_size))


def _random_xy(obj: ObjectSpec, rng: np.random.Generator) -> np.ndarray:
    r = (ARENA_RADIUS - bounding_radius(obj)) * np.sqrt(rng.uniform())
    theta = rng.uniform(0.0, 2.0 * np.pi)
    return np.array([r * np.cos(theta), r * np.sin(theta)])


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(yaw / 2.0), np.cos(yaw / 2.0)])


def sample_goal(level: int, obj="cube", rng=0) -> Goal:
    """Sample a goal of difficulty ``level`` for ``obj``.

    Level 1: random xy on the floor; 2: fixed at (0, 0, min_height + 0.05);
    3: random xy and height in [min_height, 0.1]; 4: random xy, height in
    [bounding radius, 0.1] and a uniformly random orientation. Levels 1-3 carry
    a random yaw orientation, which the reward ignores.

    Args:
        level: 1-4.
        obj: ``"cube"``, ``"cuboid"`` or an :class:`~rrc_opt.ObjectSpec`.
        rng: ``numpy.random.Generator`` or int seed.
    """
    level = _check_level(level)
    obj = get_object(obj)
    rng = as_rng(rng)
    h = obj.min_height
    if level == 2:
        pos = np.array([0.0, 0.0, h + 0.05])
    else:
        xy = _random_xy(obj, rng)
        if level == 1:
            z = h
        elif level == 3:
            z = rng.uniform(h, MAX_HEIGHT)
        else:
            z = rng.uniform(bounding_radius(obj), MAX_HEIGHT)
        pos = np.array([xy[0], xy[1], z])
    if level == 4:
        quat = Rotation.random(random_state=rng).as_quat()
    else:
        quat = _yaw_quat(rng.uniform(0.0, 2.0 * np.pi))
    return Goal(Pose(pos, quat), level, obj)


# The six rotations that turn each face of the object up (the object's +z, -z, -x, +x, -y, +y axes).
_FACE_UP = (
    Rotation.identity(),
    Rotation.from_euler("x", np.pi),
    Rotation.from_euler("y", np.pi / 2),
    Rotation.from_euler("y", -np.pi / 2),
    Rotation.from_euler("x", -np.pi / 2),
    Rotation.from_euler("x", np.pi / 2),
)


def sample_initial_pose(obj="cube", rng=0) -> Pose:
    """Sample an initial object pose resting on the floor with a random face up and random yaw.

    The position is drawn like a level-1 goal. The object rests on one of its
    largest faces: any face for the cube, one of the four long faces for the
    cuboid (never on a 2 x 2 cm end).
    """
    obj = get_object(obj)
    rng = as_rng(rng)
    xy = _random_xy(obj, rng)
    # Centre height when resting in each orientation: the rotated half-extent along world z.
    heights = np.array([np.abs(r.apply(np.diag(obj.half_size))[:, 2]).max() for r in _FACE_UP])
    allowed = np.flatnonzero(heights <= heights.min() + 1e-12)
    face = _FACE_UP[allowed[rng.integers(len(allowed))]]
    rot = Rotation.from_euler("z", rng.uniform(0.0, 2.0 * np.pi)) * face
    return Pose(np.array([xy[0], xy[1], heights.min()]), rot.as_quat())


def resting_orientation(goal_orientation, obj="cube", start_orientation=None) -> np.ndarray:
    """The orientation (x, y, z, w) resting on the floor that is nearest to ``goal_orientation``.

    The object rests on one of its largest faces (see :func:`sample_initial_pose`)
    turned about the vertical. With ``start_orientation`` given, the face that is
    down in it stays down and only the yaw is chosen (the align-yaw motion);
    without, the face is chosen too (align-yaw and align-pitch). Nearest as the
    level-4 cost measures it: by the rotation angle, the closed-form maximiser of
    ``trace(R_goal^T R_z(yaw) F)``; for an object whose cost compares only the long
    (y) axis, by the angle between the long axes (the yaw that turns the long axis
    towards the goal's), ties (a vertical goal axis) broken by the rotation angle.
    """
    obj = get_object(obj)
    Rg = quat_to_matrix(unit_quaternion(goal_orientation, "goal_orientation"))
    if start_orientation is not None:
        Rs = quat_to_matrix(unit_quaternion(start_orientation, "start_orientation"))
        faces = [Rs]
    else:
        heights = np.array([np.abs(r.apply(np.diag(obj.half_size))[:, 2]).max() for r in _FACE_UP])
        faces = [_FACE_UP[i].as_matrix() for i in np.flatnonzero(heights <= heights.min() + 1e-12)]
    g = Rg[:, 1]
    best, best_key = None, None
    for F in faces:
        M = F @ Rg.T
        yaw = np.arctan2(M[0, 1] - M[1, 0], M[0, 0] + M[1, 1])
        v = F[:, 1]
        if obj.long_axis_cost and math.hypot(v[0], v[1]) > 1e-9 and math.hypot(g[0], g[1]) > 1e-9:
            yaw = np.arctan2(g[1], g[0]) - np.arctan2(v[1], v[0])
        R = Rotation.from_euler("z", yaw).as_matrix() @ F
        key = (round(float(R[:, 1] @ g), 9) if obj.long_axis_cost else 0.0, float(np.trace(Rg.T @ R)))
        if best_key is None or key > best_key:
            best, best_key = R, key
    return Rotation.from_matrix(best).as_quat()


ALIGN_MAX_YAW = {"cube": math.radians(45.0), "cuboid": math.radians(90.0)}
"""Default largest turn about the vertical [rad] of one step of :func:`alignment_steps`, per object: the
grasp planner finds the cube's in-hand turns about the vertical reliably up to about 45 degrees, the
cuboid's (whose cost ignores the spin about its long axis) up to about 135 degrees."""


def alignment_steps(orientation, goal_orientation, obj="cube", max_yaw: float | None = None) -> list:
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
    obj = get_object(obj)
    if max_yaw is None:
        max_yaw = ALIGN_MAX_YAW.get(obj.name, ALIGN_MAX_YAW["cube"])
    if isinstance(max_yaw, bool) or not (isinstance(max_yaw, (int, float)) and math.isfinite(max_yaw)
                                         and 0.0 < max_yaw <= math.pi):
        raise InvalidInputError(f"max_yaw must lie in (0, pi] rad, got {max_yaw!r}")
    here = quat_to_matrix(resting_orientation(orientation, obj))
    face = None if not obj.long_axis_cost else Rotation.from_matrix(here).as_quat()
    target = quat_to_matrix(resting_orientation(goal_orientation, obj, face))

    def yaw_to_target(M):  # the turn about the vertical from M to the target, or None (another face down)
        D = target @ M.T
        return math.atan2(D[1, 0], D[0, 0]) if D[2, 2] > math.cos(math.radians(1.0)) else None

    def tilts(M):  # 90 degree turns about the object's horizontal axes
        for i in range(3):
            a = M[:, i]
            if abs(a[2]) < 1e-6:
                for sign in (1.0, -1.0):
                    yield Rotation.from_rotvec(sign * math.pi / 2 * a / np.linalg.norm(a)).as_matrix() @ M

    best = None
    frontier = [(here, [])]
    max_tilts = 0 if obj.long_axis_cost else 3  # two tilts reach any face; three vary the yaw
    for depth in range(max_tilts + 1):
        nxt = []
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
    _, out, M, yaw, turns = best
    for k in range(1, turns + 1):
        out.append(Rotation.from_euler("z", yaw * k / turns).as_matrix() @ M)
    if out:
        out[-1] = target
    return [Rotation.from_matrix(R).as_quat() for R in out]


def validate_goal(pose: Pose, level: int, obj="cube") -> None:
    """Check that ``pose`` is a valid goal for ``obj`` at ``level``.

    A valid goal has every corner of the object inside the arena circle
    (radius :data:`ARENA_RADIUS`), no corner below the floor and the centre no
    higher than :data:`MAX_HEIGHT`. Raises :class:`InvalidInputError` naming the
    violated bound.
    """
    level = _check_level(level)
    obj = get_object(obj)
    corners = pose.transform(obj.corners)
    r = float(np.max(np.hypot(corners[:, 0], corners[:, 1])))
    if r > ARENA_RADIUS + _TOL:
        raise InvalidInputError(
            f"goal position {pose.position.tolist()} puts a corner of the {obj.name} at radius {r:.4f} m, "
            f"outside the arena (radius <= {ARENA_RADIUS} m)"
        )
    zmin = float(corners[:, 2].min())
    if zmin < -_TOL:
        raise InvalidInputError(
            f"goal pose {pose!r} puts a corner of the {obj.name} at z = {zmin:.4f} m, below the floor (z >= 0)"
        )
    if pose.position[2] > MAX_HEIGHT + _TOL:
        raise InvalidInputError(
            f"goal height {pose.position[2]:.4f} m is above the highest goal (z <= {MAX_HEIGHT} m)"
        )


def evaluate_state(goal: Goal, pose: Pose) -> float:
    """The RRC per-step cost of the object at ``pose`` for ``goal`` (0 at the goal; reward = -cost).

    Position part: ``(|dxy| / (2 * ARENA_RADIUS) + |dz| / MAX_HEIGHT) / 2``.
    Levels 1-3 return the position part. Level 4 returns
    ``(position + angle / pi) / 2``, where ``angle`` is the rotation angle between
    the actual and the goal orientation for the cube, and the angle between the
    long (y) axes for the cuboid.
    """
    if not isinstance(goal, Goal):
        raise InvalidInputError(f"goal must be a Goal, got {type(goal).__name__}")
    if not isinstance(pose, Pose):
        raise InvalidInputError(f"pose must be a Pose, got {type(pose).__name__}")
    d = pose.position - goal.pose.position
    position_error = (np.hypot(d[0], d[1]) / (2.0 * ARENA_RADIUS) + abs(d[2]) / MAX_HEIGHT) / 2.0
    if goal.level != 4:
        return float(position_error)
    return float((position_error + orientation_error(goal, pose.orientation)) / 2.0)


def orientation_error(goal: Goal, orientation) -> float:
    """Orientation part of the level-4 cost, in [0, 1]: angle / pi (long-axis angle for the cuboid)."""
    actual = Rotation.from_quat(orientation)
    target = Rotation.from_quat(goal.pose.orientation)
    if goal.obj.long_axis_cost:
        a = actual.apply([0.0, 1.0, 0.0])
        b = target.apply([0.0, 1.0, 0.0])
        angle = np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))
    else:
        angle = (target.inv() * actual).magnitude()
    return float(angle / np.pi)
