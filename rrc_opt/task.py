"""The RRC 2020 task: goals, robot state, goal sampling and the reward.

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
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from ._checks import as_array, as_rng, instance, unit_quaternion
from .errors import InvalidInputError
from .geometry import Pose, quat_to_matrix, rotation_angle, yaw_quat
from .model.objects import CUBE, ObjectSpec, get_object
from .workspace import ARENA_RADIUS, MAX_HEIGHT, workspace_violation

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
    "goal_cost",
    "goal_costs",
    "orientation_error",
    "resting_faces",
    "bounding_radius",
    "LEVELS",
]

Array = NDArray[np.float64]

EPISODE_STEPS = 120_000
"""Control steps of an episode at 1 kHz (two minutes)."""
LEVELS = (1, 2, 3, 4)


@dataclass(frozen=True)
class Goal:
    """A goal pose for ``obj`` at difficulty ``level`` (1-4). Validated when built (see :func:`validate_goal`)."""

    pose: Pose
    level: int
    obj: ObjectSpec = CUBE

    def __post_init__(self) -> None:
        object.__setattr__(self, "obj", get_object(self.obj))
        validate_goal(self.pose, self.level, self.obj)
        object.__setattr__(self, "level", int(self.level))

    def to_dict(self, *, bare: bool = False) -> dict[str, Any]:
        """The RRC goal format ``{"difficulty": ..., "goal": {"position": ..., "orientation": ...}}``, or with
        ``bare`` the pose alone, ``{"position": ..., "orientation": ...}`` (what the organisers'
        ``move_cube.goal_to_json`` writes)."""
        pose = {"position": self.pose.position.tolist(), "orientation": self.pose.orientation.tolist()}
        return pose if bare else {"difficulty": self.level, "goal": pose}

    def to_json(self, path: str | os.PathLike[str] | None = None, *, bare: bool = False) -> str:
        """Serialise to the RRC goal JSON format (``bare``: the pose alone, see :meth:`to_dict`); also write it
        to ``path`` when given."""
        text = json.dumps(self.to_dict(bare=bare))
        if path is not None:
            with open(path, "w", encoding="utf-8") as f:
                f.write(text)
        return text

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], obj: ObjectSpec | str = "cube", level: int | None = None) -> Goal:
        """Read either RRC goal format (see :meth:`to_dict`). Neither names the object: pass ``obj``. The bare
        pose carries no difficulty: pass ``level`` (with the other format it must match the file's, if given)."""
        if not isinstance(data, Mapping):
            raise InvalidInputError(f"goal data must be a JSON object, got {data!r}")
        if level is not None:
            level = _check_level(level)  # (True and 1.0 would pass for the difficulty 1)
        try:
            if "goal" in data:
                pose, file_level = data["goal"], data["difficulty"]
                if level is not None and level != file_level:
                    raise InvalidInputError(f"level {level!r} given for a goal of difficulty {file_level!r}")
            else:
                pose, file_level = data, level
                if file_level is None:
                    raise InvalidInputError(
                        f"a bare goal pose {dict(data)!r} has no difficulty: pass level (1, 2, 3 or 4)")
            if not isinstance(pose, Mapping):
                raise TypeError(f"the pose {pose!r} is not a mapping")
            return cls(Pose(pose["position"], pose["orientation"]), file_level, get_object(obj))
        except (KeyError, TypeError) as exc:
            raise InvalidInputError(
                'goal data must look like {"difficulty": 4, "goal": {"position": [x, y, z], '
                '"orientation": [x, y, z, w]}} or {"position": [x, y, z], "orientation": [x, y, z, w]}, '
                f"got {data!r}"
            ) from exc

    @classmethod
    def from_json(cls, source: str | os.PathLike[str], obj: ObjectSpec | str = "cube",
                  level: int | None = None) -> Goal:
        """Read a goal in either format (see :meth:`from_dict`) from a JSON string or from a file path."""
        if not isinstance(source, (str, os.PathLike)):
            raise InvalidInputError(f"source must be a JSON string or a file path, got {type(source).__name__}")
        text = str(source)
        if not text.lstrip().startswith("{"):
            try:
                with open(source, encoding="utf-8") as f:
                    text = f.read()
            except (OSError, UnicodeDecodeError) as exc:
                raise InvalidInputError(f"source {text[:80]!r} is neither goal JSON ('{{...}}') nor a readable "
                                        f"goal file: {exc}") from exc
        try:
            data = json.loads(text)
        except (json.JSONDecodeError, RecursionError) as exc:
            raise InvalidInputError(f"goal source is not valid JSON: {exc}") from exc
        return cls.from_dict(data, obj, level)


@dataclass(frozen=True, eq=False)
class State:
    """Robot and object state.

    Attributes:
        q: (9,) joint positions [rad], finger 0, 120, 240; upper, middle, lower joint each.
        dq: (9,) joint velocities [rad/s].
        object_pose: pose of the object's centre in the world frame.
        obj: the object being manipulated (an :class:`~rrc_opt.ObjectSpec`, or its name).
    """

    q: Array
    dq: Array
    object_pose: Pose
    obj: ObjectSpec

    def __post_init__(self) -> None:
        q = as_array(self.q, (9,), "q").copy()
        dq = as_array(self.dq, (9,), "dq").copy()
        q.setflags(write=False)
        dq.setflags(write=False)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "dq", dq)
        object.__setattr__(self, "obj", get_object(self.obj))
        instance(self.object_pose, "object_pose", Pose)


def _check_level(level: object) -> int:
    if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or int(level) not in LEVELS:
        raise InvalidInputError(f"level must be one of {LEVELS}, got {level!r}")
    return int(level)


def bounding_radius(obj: ObjectSpec) -> float:
    """Radius of the object's bounding sphere (centre to corner) [m]."""
    return float(np.linalg.norm(obj.half_size))


def _random_xy(obj: ObjectSpec, rng: np.random.Generator) -> Array:
    r = (ARENA_RADIUS - bounding_radius(obj)) * np.sqrt(rng.uniform())
    theta = rng.uniform(0.0, 2.0 * np.pi)
    return np.array([r * np.cos(theta), r * np.sin(theta)])


def sample_goal(level: int, obj: ObjectSpec | str = "cube", rng: np.random.Generator | int = 0) -> Goal:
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
    spec = get_object(obj)
    gen = as_rng(rng)
    h = spec.min_height
    if level == 2:
        pos = np.array([0.0, 0.0, h + 0.05])
    else:
        xy = _random_xy(spec, gen)
        if level == 1:
            z = h
        elif level == 3:
            z = gen.uniform(h, MAX_HEIGHT)
        else:
            z = gen.uniform(bounding_radius(spec), MAX_HEIGHT)
        pos = np.array([xy[0], xy[1], z])
    if level == 4:
        quat = Rotation.random(random_state=gen).as_quat()
    else:
        quat = yaw_quat(gen.uniform(0.0, 2.0 * np.pi))
    return Goal(Pose(pos, quat), level, spec)


# The six rotations that turn each face of the object up (the object's +z, -z, -x, +x, -y, +y axes).
_FACE_UP = (
    Rotation.identity(),
    Rotation.from_euler("x", np.pi),
    Rotation.from_euler("y", np.pi / 2),
    Rotation.from_euler("y", -np.pi / 2),
    Rotation.from_euler("x", -np.pi / 2),
    Rotation.from_euler("x", np.pi / 2),
)


def resting_faces(obj: ObjectSpec | str = "cube") -> tuple[list[Rotation], float]:
    """The rotations that rest ``obj`` on one of its largest faces (any face for the cube, the four long
    faces for the cuboid, never a 2 x 2 cm end), and the centre height [m] when resting so."""
    faces, low = _resting_faces(get_object(obj))
    return [_FACE_UP[i] for i in faces], low


@lru_cache(maxsize=16)
def _resting_faces(spec: ObjectSpec) -> tuple[tuple[int, ...], float]:
    """Indices into ``_FACE_UP`` of the resting rotations of ``spec`` and its resting centre height [m]
    (computed once per object)."""
    # Centre height when resting in each orientation: the rotated half-extent along world z.
    heights = np.array([np.abs(r.apply(np.diag(spec.half_size))[:, 2]).max() for r in _FACE_UP])
    low = float(heights.min())
    return tuple(int(i) for i in np.flatnonzero(heights <= low + 1e-12)), low


def sample_initial_pose(obj: ObjectSpec | str = "cube", rng: np.random.Generator | int = 0) -> Pose:
    """Sample an initial object pose resting on the floor with a random face up and random yaw.

    The position is drawn like a level-1 goal. The object rests on one of its
    largest faces (:func:`resting_faces`).
    """
    spec = get_object(obj)
    gen = as_rng(rng)
    xy = _random_xy(spec, gen)
    faces, height = resting_faces(spec)
    face = faces[int(gen.integers(len(faces)))]
    rot = Rotation.from_euler("z", gen.uniform(0.0, 2.0 * np.pi)) * face
    return Pose(np.array([xy[0], xy[1], height]), rot.as_quat())


def validate_goal(pose: Pose, level: int, obj: ObjectSpec | str = "cube") -> None:
    """Check that ``pose`` is a valid goal for ``obj`` at ``level``: in the workspace
    (:func:`~rrc_opt.workspace.workspace_violation`: every corner inside the arena circle of radius
    :data:`ARENA_RADIUS`, none below the floor, the centre no higher than :data:`MAX_HEIGHT`).
    Raises :class:`InvalidInputError` naming the violated bounds.
    """
    _check_level(level)
    spec = get_object(obj)
    instance(pose, "pose", Pose)
    violation = workspace_violation(spec.corners, pose)
    if violation:
        raise InvalidInputError(f"goal pose {pose!r} for the {spec.name} is outside the workspace: {violation}")


def goal_cost(goal: Goal) -> Callable[[ArrayLike, ArrayLike], float]:
    """A fast ``cost(position (3,), quaternion (4,)) -> float``: the RRC per-step cost of the object at that
    pose for ``goal`` (0 at the goal; reward = -cost).

    Position part: ``(|dxy| / (2 * ARENA_RADIUS) + |dz| / MAX_HEIGHT) / 2``.
    Levels 1-3 return the position part. Level 4 returns ``(position + angle / pi) / 2``, where ``angle``
    is the rotation angle between the actual and the goal orientation for the cube, and the angle between
    the long (y) axes for the cuboid (:func:`orientation_error`).
    """
    instance(goal, "goal", Goal)
    gx, gy, gz = (float(v) for v in goal.pose.position)
    gq = goal.pose.orientation
    level4, long_axis = goal.level == 4, goal.obj.long_axis_cost
    ax, ay, az = (float(v) for v in goal.pose.rotation[:, 1])

    def cost(p: ArrayLike, q: ArrayLike) -> float:
        x, y, z = (float(v) for v in np.asarray(p).reshape(3))
        pos = (math.hypot(x - gx, y - gy) / (2 * ARENA_RADIUS) + abs(z - gz) / MAX_HEIGHT) / 2.0
        if not level4:
            return pos
        if long_axis:
            qx, qy, qz, qw = (float(v) for v in np.asarray(q).reshape(4))
            c = 2 * (qx * qy - qz * qw) * ax + (1 - 2 * (qx * qx + qz * qz)) * ay + 2 * (qy * qz + qx * qw) * az
            ang = math.acos(max(-1.0, min(1.0, c)))
        else:
            ang = float(rotation_angle(q, gq))
        return (pos + ang / math.pi) / 2.0

    return cost


def goal_costs(goal: Goal) -> Callable[[Array, Array], Array]:
    """:func:`goal_cost` for many poses at once: ``costs(positions (n, 3), quaternions (n, 4) (x, y, z, w))
    -> (n,)``, the same formulas vectorised (equal to :func:`goal_cost` to rounding; the quaternions are
    normalised first)."""
    instance(goal, "goal", Goal)
    g = goal.pose.position
    gq = goal.pose.orientation
    level4, long_axis = goal.level == 4, goal.obj.long_axis_cost
    axis = goal.pose.rotation[:, 1]

    def costs(P: Array, Q: Array) -> Array:
        d = P - g
        pos = (np.hypot(d[:, 0], d[:, 1]) / (2 * ARENA_RADIUS) + np.abs(d[:, 2]) / MAX_HEIGHT) / 2.0
        if not level4:
            return np.asarray(pos, dtype=float)
        Q = Q / np.linalg.norm(Q, axis=1, keepdims=True)
        if long_axis:
            x, y, z, w = Q.T
            c = 2 * (x * y - z * w) * axis[0] + (1 - 2 * (x * x + z * z)) * axis[1] + 2 * (y * z + x * w) * axis[2]
            ang = np.arccos(np.clip(c, -1.0, 1.0))
        else:
            ang = rotation_angle(Q, gq)
        return np.asarray((pos + ang / math.pi) / 2.0, dtype=float)

    return costs


def evaluate_state(goal: Goal, pose: Pose) -> float:
    """The RRC per-step cost of the object at ``pose`` for ``goal`` (see :func:`goal_cost`)."""
    instance(pose, "pose", Pose)
    return goal_cost(goal)(pose.position, pose.orientation)


def orientation_error(goal: Goal, orientation: ArrayLike) -> float:
    """Orientation part of the level-4 cost, in [0, 1]: angle / pi (long-axis angle for the cuboid)."""
    instance(goal, "goal", Goal)
    q = unit_quaternion(orientation, "orientation")
    if goal.obj.long_axis_cost:
        angle = math.acos(max(-1.0, min(1.0, float(quat_to_matrix(q)[:, 1] @ goal.pose.rotation[:, 1]))))
    else:
        angle = float(rotation_angle(q, goal.pose.orientation))
    return angle / math.pi
