"""What the episode loop needs of a robot platform (:class:`Platform`), and the platforms by name.

The loop talks to a platform and to nothing else: it resets it to a state, reads the joints and the object
pose *as observed*, sets the motors' controls and advances the time. Two implementations:

- ``"mujoco"``: :class:`~rrc_opt.model.mujoco_scene.MujocoScene`, the embedded MuJoCo simulation (the
  default). The object pose it reports is the simulated one, read exactly at every step.
- ``"pybullet"``: :class:`~rrc_opt.model.pybullet_platform.PyBulletPlatform`, the organisers'
  ``trifinger_simulation.TriFingerPlatform`` (PyBullet; ``pip install rrc-opt[pybullet]``), whose
  object pose comes from its camera model: 10 Hz, 90 ms late.

A real TriFinger reached through ``robot_interfaces`` would be a third implementation of the same methods:
its joint PD would run in the loop of :meth:`Platform.advance` as the PyBullet platform's does, and its
object pose would be the tracker's. It cannot run here (no robot), so none is shipped.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array
from ..errors import InvalidInputError
from ..geometry import Pose
from .objects import ObjectSpec

__all__ = ["Platform", "PLATFORMS", "make_platform", "reset_arguments"]

Array = NDArray[np.float64]

PLATFORMS = ("mujoco", "pybullet")
"""The platforms :func:`make_platform` builds by name."""


@runtime_checkable
class Platform(Protocol):
    """A TriFinger with an object, as the episode loop sees it. Joint vectors are (9,) in the project's order
    (finger 0, 120, 240; upper, middle, lower), SI units, quaternions (x, y, z, w).

    Attributes:
        obj: the object on the platform.
    """

    obj: ObjectSpec

    @property
    def timestep(self) -> float:
        """The length of one step of :meth:`advance` [s] (the motors' control period: 1 ms)."""
        ...

    def reset(self, q: ArrayLike, dq: ArrayLike | None = None, object_pose: Pose | None = None) -> None:
        """Put the fingers at ``q`` [rad] (velocities ``dq`` [rad/s], default zero) and the object at rest at
        ``object_pose`` (default: the arena's centre), controls and PD gains zero, time zero."""
        ...

    def joint_positions(self) -> Array:
        """(9,) measured joint positions [rad] (a new array)."""
        ...

    def joint_velocities(self) -> Array:
        """(9,) measured joint velocities [rad/s] (a new array)."""
        ...

    def object_pose(self) -> Pose:
        """The object's pose as the platform observes it now (on a camera-based platform: its latest,
        delayed estimate)."""
        ...

    @property
    def observed_at(self) -> float:
        """When the pose :meth:`object_pose` returns now was captured [s since the last reset]."""
        ...

    @property
    def pose_confidence(self) -> float:
        """How far :meth:`object_pose` can be trusted, in [0, 1] (1: exactly)."""
        ...

    def grasped(self, active: ArrayLike | None) -> None:
        """Tell the platform that the fingertips ``active`` (3,) bool hold the object from now on (None: that
        none does); a platform whose pose estimate uses the grasp follows it, others ignore it."""
        ...

    def true_object_pose(self) -> Pose:
        """The object's pose in the simulation now, whatever the loop observes (for the reward and for
        checks; a real robot has none)."""
        ...

    def object_velocity(self) -> Array:
        """(6,) the object's velocity as observed: linear [m/s] (world frame), angular [rad/s] (object
        frame)."""
        ...

    def fingertip_positions(self) -> Array:
        """(3, 3) fingertip positions [m], world frame, rows finger 0, 120, 240."""
        ...

    @property
    def pd_gains(self) -> tuple[float, float]:
        """The joint PD gains (kp [N m/rad], kd [N m s/rad]) of :meth:`set_pd_gains`."""
        ...

    def set_pd_gains(self, kp: float, kd: float) -> None:
        """Make each motor's torque ``ctrl - kp q - kd dq`` at every step, clamped to ±0.396 N m (zero gains:
        the controls are the torques)."""
        ...

    def set_torques_unchecked(self, tau: Array) -> None:
        """The motors' controls ``ctrl`` (9,) [N m] (see :meth:`set_pd_gains`), not checked."""
        ...

    def advance(self, n: int, increment: Array | None, poses: Array) -> None:
        """``n`` >= 1 steps: ``increment`` (9,) is added to the controls after each (None: held), and the
        object's *true* pose after each step, position (3,) and quaternion (w, x, y, z), goes to row ``j`` of
        ``poses`` (at least (n, 7)): the poses the reward is computed on."""
        ...


def reset_arguments(q: ArrayLike, dq: ArrayLike | None, object_pose: Pose | None,
                    obj: ObjectSpec) -> tuple[Array, Array, Pose]:
    """The checked arguments of :meth:`Platform.reset`: (q (9,), dq (9,), the object's pose), with the
    defaults filled in (zero velocities; resting at the arena's centre, identity orientation)."""
    qa = as_array(q, (9,), "q")
    dqa = np.zeros(9) if dq is None else as_array(dq, (9,), "dq")
    if object_pose is None:
        object_pose = Pose([0.0, 0.0, obj.min_height])
    elif not isinstance(object_pose, Pose):
        raise InvalidInputError(f"object_pose must be a Pose, got {type(object_pose).__name__}")
    return qa, dqa, object_pose


def make_platform(name: str, obj: ObjectSpec) -> Platform:
    """The platform called ``name`` (one of :data:`PLATFORMS`) with the object ``obj``, default settings.
    (MuJoCo's world options: :meth:`~rrc_opt.model.mujoco_scene.SceneOptions.build`.)"""
    if name == "mujoco":
        from .mujoco_scene import build_scene

        return build_scene(obj)
    if name == "pybullet":
        from .pybullet_platform import PyBulletPlatform

        return PyBulletPlatform(obj)
    raise InvalidInputError(f"platform must be one of {PLATFORMS}, got {name!r}")
