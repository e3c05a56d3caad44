"""A :class:`~rrc_opt.model.platform.Platform` over the TriFinger's front-end interface (``robot_interfaces``).

The real robot's front end and the organisers' simulator (``trifinger_simulation.TriFingerPlatform``) share
one interface: ``append_desired_action(action) -> t`` sends the action of time index ``t`` (one 1 ms step),
``get_robot_observation(t)`` gives the joints, ``get_camera_observation(t)`` the object pose as the tracker
estimates it (``filtered_object_pose``: position, orientation (x, y, z, w), confidence) with the capture
time of its frames (``cameras[i].timestamp`` [s]), and ``get_timestamp_ms(t)`` the time of index ``t``.
:class:`FrontendPlatform` runs the episode loop's side of it: torque actions, the joint PD of
:meth:`FrontendPlatform.set_pd_gains` computed here once per step from the last joint observation, the
object pose and its age from the camera observation. Its subclasses say how a front end is made and reset,
which observation follows a step, and where the reward's pose comes from
(:class:`~rrc_opt.model.pybullet_platform.PyBulletPlatform`, :class:`~rrc_opt.model.robot_platform.RobotPlatform`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, number
from ..errors import InvalidInputError
from ..geometry import Pose, rotation_error
from .objects import ObjectSpec, get_object

__all__ = ["FrontendPlatform", "TORQUE_LIMIT"]

Array = NDArray[np.float64]

TORQUE_LIMIT = 0.396
"""The motors' torque limit [N m]."""


class FrontendPlatform:
    """The loop's side of a front end (see the module docstring). Subclasses set ``frontend`` and ``Action``
    (the front end's action type, called as ``Action(torque=...)``) in :meth:`reset`, and may override
    :meth:`_observe` and :meth:`_true_row`.

    Attributes:
        obj: the object.
        frontend: the front end of the current episode.
    """

    frontend: Any
    Action: Any

    def __init__(self, obj: ObjectSpec | str) -> None:
        self.obj = get_object(obj)
        self._t = 0  # actions sent since the reset
        self._index = 0  # the front end's time index of the last action (at a reset: its current index)
        self._q = np.zeros(9)
        self._dq = np.zeros(9)
        self._ctrl = np.zeros(9)
        self._kp = self._kd = 0.0
        self._seen: list[tuple[float, Pose]] = []
        self._camera: tuple[int, tuple[Pose, float, float]] | None = None  # (actions sent, the observation)

    def _start(self, q: Array, dq: Array, index: int = 0) -> None:
        """Zero controls, gains, time and observations, the joints at ``q``, ``dq``, the front end at its time
        index ``index`` (a subclass's reset)."""
        self._t = 0
        self._index = index
        self._q, self._dq = q.copy(), dq.copy()
        self._ctrl = np.zeros(9)
        self._kp = self._kd = 0.0
        self._seen = []  # the last two distinct object observations (capture time [s], pose)
        self._camera = None

    # ----------------------------------------------------------- what a subclass may change
    def _observe(self, t: int) -> Any:
        """The robot observation the next action is computed from, after action ``t`` was sent: the front
        end's observation of index ``t`` (a real robot's latest)."""
        return self.frontend.get_robot_observation(t)

    def _stamp(self, t: int) -> float:
        """The time [s] of the state :meth:`_observe` gives after action ``t``, on the cameras' clock."""
        return float(self.frontend.get_timestamp_ms(t)) / 1000.0

    def _true_row(self, row: Array) -> None:
        """Write the reward's pose, position (3,) and quaternion (w, x, y, z), into ``row`` (7,): without a
        ground truth, the pose observed."""
        pose = self.object_pose()
        row[:3] = pose.position
        row[3] = pose.orientation[3]
        row[4:7] = pose.orientation[:3]

    def _after_advance(self) -> None:
        """Called at the end of each :meth:`advance`."""

    # ----------------------------------------------------------- readings
    @property
    def timestep(self) -> float:
        """One step of :meth:`advance` [s]: the front end's 1 ms."""
        return 0.001

    @property
    def time(self) -> float:
        """Time [s] since the last reset (1 ms per action sent)."""
        return self._t * 0.001

    def joint_positions(self) -> Array:
        """(9,) joint positions [rad] of the last observation (a copy)."""
        return self._q.copy()

    def joint_velocities(self) -> Array:
        """(9,) joint velocities [rad/s] of the last observation (a copy)."""
        return self._dq.copy()

    def camera_observation(self) -> tuple[Pose, float, float]:
        """The latest object-pose observation: (pose, its age [s], confidence in [0, 1]); read once per step."""
        if self._camera is not None and self._camera[0] == self._t:
            return self._camera[1]
        t = self._index
        cam = self.frontend.get_camera_observation(t)
        est = cam.filtered_object_pose
        stamp = cam.cameras[0].timestamp
        age = 0.0 if stamp is None else self._stamp(t) - float(stamp)
        pose = Pose(np.asarray(est.position, dtype=float), np.asarray(est.orientation, dtype=float))
        seen = (pose, age, float(est.confidence))
        self._camera = (self._t, seen)
        return seen

    def object_pose(self) -> Pose:
        """The object's pose as the front end's tracker gives it now (late: see :attr:`observed_at`)."""
        pose, age, _ = self.camera_observation()
        at = round((self.time - age) * 1000.0) / 1000.0  # on the 1 ms grid of the steps
        if not self._seen or self._seen[-1][0] != at:
            self._seen = [*self._seen[-1:], (at, pose)]
        return pose

    @property
    def observed_at(self) -> float:
        """When the pose :meth:`object_pose` returns was captured [s since the last reset]."""
        return self.time - self.camera_observation()[1]

    @property
    def pose_confidence(self) -> float:
        """The tracker's confidence in the pose :meth:`object_pose` returns, in [0, 1]."""
        return self.camera_observation()[2]

    def grasped(self, active: ArrayLike | None) -> None:
        """Nothing to do: the pose is the tracker's."""

    def object_velocity(self) -> Array:
        """(6,) the object's velocity from its last two observed poses: linear [m/s] (world frame), angular
        [rad/s] (object frame); zero until two observations were seen."""
        self.object_pose()
        v = np.zeros(6)
        if len(self._seen) == 2:
            (t0, p0), (t1, p1) = self._seen
            dt = t1 - t0
            if dt > 0:
                v[:3] = (p1.position - p0.position) / dt
                v[3:] = p1.rotation.T @ rotation_error(p1.orientation, p0.orientation) / dt
        return v

    # ------------------------------------------------------------- the motors
    @property
    def pd_gains(self) -> tuple[float, float]:
        """The (kp, kd) of :meth:`set_pd_gains`."""
        return self._kp, self._kd

    def set_pd_gains(self, kp: float, kd: float) -> None:
        """Each motor's torque becomes ``ctrl - kp q - kd dq`` [N m], computed here at every step from the last
        joint observation, then clamped to ±0.396 N m (the front end may add its own safety terms). ``kp``
        [N m/rad] and ``kd`` [N m s/rad] >= 0."""
        self._kp = number(kp, "kp")
        self._kd = number(kd, "kd")

    def set_torques_unchecked(self, tau: Array) -> None:
        """The motors' controls ``ctrl`` (9,) [N m] (see :meth:`set_pd_gains`)."""
        self._ctrl[:] = tau

    def set_torques(self, tau: ArrayLike) -> Array:
        """Set the joint torques (9,) [N m] (with zero PD gains); clipped to ±0.396 N m. Returns them."""
        applied = np.clip(as_array(tau, (9,), "tau"), -TORQUE_LIMIT, TORQUE_LIMIT)
        self._ctrl[:] = applied
        return applied

    def advance(self, n: int, increment: Array | None, poses: Array) -> None:
        """``n`` steps (see :meth:`~rrc_opt.model.platform.Platform.advance`); the reward's poses go to
        ``poses``."""
        ctrl, kp, kd = self._ctrl, self._kp, self._kd
        send, action = self.frontend.append_desired_action, self.Action
        for j in range(n):
            tau = ctrl - kp * self._q - kd * self._dq
            np.clip(tau, -TORQUE_LIMIT, TORQUE_LIMIT, out=tau)
            self._index = t = send(action(torque=tau))
            obs = self._observe(t)
            self._q = np.asarray(obs.position, dtype=float)
            self._dq = np.asarray(obs.velocity, dtype=float)
            self._t += 1
            self._true_row(poses[j])
            if increment is not None:
                ctrl += increment
        self._after_advance()

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps holding the controls (as :meth:`advance`, the poses dropped)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InvalidInputError(f"n must be a positive integer, got {n!r}")
        self.advance(int(n), None, np.empty((int(n), 7)))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.obj.name!r}, t={self.time:.3f} s)"
