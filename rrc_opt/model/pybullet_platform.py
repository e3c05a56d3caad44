"""The organisers' simulator as a :class:`~rrc_opt.model.platform.Platform`: ``trifinger_simulation``'s
``TriFingerPlatform`` (PyBullet), behind the interface of the real robot's front end.

Needs the optional extra ``pip install rrc-opt[pybullet]`` (``trifinger-simulation``, which brings
PyBullet). What the platform is, as this adapter uses it:

- one ``append_desired_action`` is one 1 ms PyBullet step. The adapter sends torque actions; the joint PD of
  :meth:`PyBulletPlatform.set_pd_gains` runs here, once per step, on the joint observation after the last
  step. The platform itself then clips every torque to ±0.396 N m, subtracts its safety damping
  (0.08, 0.08, 0.04 N m s/rad per upper, middle, lower joint) and clips again; PyBullet caps the joint speed
  at 10 rad/s;
- the object's pose comes from the platform's camera model: a capture every 100 steps (10 Hz), seen 90 steps
  later (``camera_delay_steps``), so the pose the loop sees is 90-189 ms old. The reward is computed on the
  true pose (as on the MuJoCo platform), which the adapter reads from PyBullet only for that;
- the cube is the platform's own (``cube_v2``: 6.5 cm, 0.094 kg, a mesh with a 1 mm collision margin, so
  it rests 1 mm above its nominal height; PyBullet computes its inertia from the mesh). The platform has no
  cuboid: the adapter puts ``trifinger_simulation.collision_objects.Cuboid`` (a box of the cuboid's size and
  mass) where the platform's cube would be, and the platform's camera model observes it as it does the
  cube;
- friction: PyBullet multiplies the two bodies' coefficients: fingertip-object 0.5 (fingers 0.5, objects
  1.0), object-floor 1.0;
- the platform logs every action with its observations (for its replays); the adapter empties that log
  after each :meth:`PyBulletPlatform.advance`, so that a 2-minute episode does not keep about 300 MB.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, number
from ..errors import InvalidInputError, MissingDependencyError
from ..geometry import Pose, rotation_error
from .objects import ObjectSpec, get_object
from .platform import reset_arguments

__all__ = ["PyBulletPlatform", "CAMERA_DELAY_STEPS"]

Array = NDArray[np.float64]

CAMERA_DELAY_STEPS = 90
"""Steps (1 ms) between an object-pose capture and its observation: ``trifinger_simulation``'s default,
"based on real robot data"."""

_TORQUE_LIMIT = 0.396


def _import() -> tuple[Any, Any, Any, Any]:
    """(pybullet, trifinger_platform, collision_objects, move_cube) of ``trifinger_simulation``."""
    try:
        with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
            warnings.simplefilter("ignore")  # its numpy.core and gym notices
            import pybullet
            from trifinger_simulation import collision_objects, trifinger_platform
            from trifinger_simulation.tasks import move_cube
    except ImportError as exc:
        raise MissingDependencyError(
            "the PyBullet platform needs trifinger_simulation: pip install 'rrc-opt[pybullet]'") from exc
    return pybullet, trifinger_platform, collision_objects, move_cube


class PyBulletPlatform:
    """``trifinger_simulation.TriFingerPlatform`` with the cube or the cuboid (see the module docstring).

    Args:
        obj: the object (an :class:`~rrc_opt.ObjectSpec` or its name).
        camera_delay_steps: steps [1 ms] from an object-pose capture to its observation (default 90).

    Attributes:
        platform: the ``TriFingerPlatform`` of the current episode (rebuilt by :meth:`reset`).
        obj: the object.
    """

    def __init__(self, obj: ObjectSpec | str = "cube", *, camera_delay_steps: int = CAMERA_DELAY_STEPS) -> None:
        self._pb, self._tp, self._objects, self._move_cube = _import()
        self.obj = get_object(obj)
        if isinstance(camera_delay_steps, bool) or not isinstance(camera_delay_steps, int) or camera_delay_steps < 0:
            raise InvalidInputError(f"camera_delay_steps must be an integer >= 0, got {camera_delay_steps!r}")
        self.camera_delay_steps = camera_delay_steps
        self.platform: Any = None
        self._ctrl = np.zeros(9)
        self._kp = self._kd = 0.0
        self.reset(np.tile([0.0, 0.9, -1.7], 3))

    # -------------------------------------------------------------- the episode
    def reset(self, q: ArrayLike, dq: ArrayLike | None = None, object_pose: Pose | None = None) -> None:
        """A new ``TriFingerPlatform`` with the fingers at ``q`` (velocities ``dq``) and the object at rest at
        ``object_pose`` (default: the arena's centre); controls and PD gains zero, time zero."""
        qa, dqa, object_pose = reset_arguments(q, dq, object_pose, self.obj)
        start = self._move_cube.Pose(position=object_pose.position.copy(),
                                     orientation=object_pose.orientation.copy())
        self.platform = None  # the old one disconnects from its PyBullet server
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = self._tp.TriFingerPlatform(visualization=False, initial_robot_position=qa, initial_object_pose=start,
                                           enable_cameras=False, time_step_s=0.001,
                                           object_type=self._tp.ObjectType.COLORED_CUBE,
                                           camera_delay_steps=self.camera_delay_steps)
        client = p.simfinger._pybullet_client_id
        if self.obj.name != "cube":  # the platform's camera model observes whatever object is its ``cube``
            p.cube = self._objects.Cuboid(position=start.position, orientation=start.orientation,
                                          half_extents=self.obj.half_size.tolist(), mass=self.obj.mass,
                                          color_rgba=[0.8, 0.2, 0.2, 1.0], pybullet_client_id=client)
        p.simfinger.reset_finger_positions_and_velocities(qa, dqa)
        self.platform = p
        self._client = client
        self._finger = p.simfinger.finger_id
        self._tips = list(p.simfinger.pybullet_tip_link_indices)
        self._t = 0  # the next action's time index
        self._q = qa.copy()
        self._dq = dqa.copy()
        self._ctrl = np.zeros(9)
        self._kp = self._kd = 0.0
        self._seen: list[tuple[float, Pose]] = []  # the last two distinct observations (time [s], pose)

    @property
    def timestep(self) -> float:
        """One step of :meth:`advance` [s]: the platform's 1 ms."""
        return 0.001

    @property
    def time(self) -> float:
        """Time [s] since the last reset."""
        return self._t * 0.001

    def joint_positions(self) -> Array:
        """(9,) joint positions [rad] after the last step (a copy)."""
        return self._q.copy()

    def joint_velocities(self) -> Array:
        """(9,) joint velocities [rad/s] after the last step (a copy)."""
        return self._dq.copy()

    def camera_observation(self) -> tuple[Pose, float, float]:
        """The latest object-pose observation: (pose, capture time [s], confidence in [0, 1])."""
        cam = self.platform.get_camera_observation(max(self._t - 1, 0))  # the current time index
        est = cam.filtered_object_pose
        stamp = cam.cameras[0].timestamp
        pose = Pose(np.asarray(est.position, dtype=float), np.asarray(est.orientation, dtype=float))
        return pose, 0.0 if stamp is None else float(stamp), float(est.confidence)

    def object_pose(self) -> Pose:
        """The object's pose as the platform's camera model gives it now (90-189 ms old)."""
        pose, stamp, _ = self.camera_observation()
        if not self._seen or self._seen[-1][0] != stamp:
            self._seen = [*self._seen[-1:], (stamp, pose)]
        return pose

    @property
    def observed_at(self) -> float:
        """The capture time [s] of the pose :meth:`object_pose` returns now."""
        return self.camera_observation()[1]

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

    def true_object_pose(self) -> Pose:
        """The object's pose in PyBullet now (not what the loop sees: for the reward and for checks)."""
        pos, quat = self.platform.cube.get_state()
        return Pose(np.asarray(pos, dtype=float), np.asarray(quat, dtype=float))

    def fingertip_positions(self) -> Array:
        """(3, 3) fingertip positions [m] (the tip links' frames in PyBullet), rows finger 0, 120, 240."""
        pb = self._pb
        return np.array([pb.getLinkState(self._finger, i, computeForwardKinematics=True,
                                         physicsClientId=self._client)[4] for i in self._tips])

    # ------------------------------------------------------------- the motors
    @property
    def pd_gains(self) -> tuple[float, float]:
        """The (kp, kd) of :meth:`set_pd_gains`."""
        return self._kp, self._kd

    def set_pd_gains(self, kp: float, kd: float) -> None:
        """Each motor's torque becomes ``ctrl - kp q - kd dq`` [N m], computed here at every step from the
        joints after the last step, then clamped to ±0.396 N m (and passed through the platform's own safety
        damping). ``kp`` [N m/rad] and ``kd`` [N m s/rad] >= 0."""
        self._kp = number(kp, "kp")
        self._kd = number(kd, "kd")

    def set_torques_unchecked(self, tau: Array) -> None:
        """The motors' controls ``ctrl`` (9,) [N m] (see :meth:`set_pd_gains`)."""
        self._ctrl[:] = tau

    def set_torques(self, tau: ArrayLike) -> Array:
        """Set the joint torques (9,) [N m] (with zero PD gains); clipped to ±0.396 N m. Returns them."""
        applied = np.clip(as_array(tau, (9,), "tau"), -_TORQUE_LIMIT, _TORQUE_LIMIT)
        self._ctrl[:] = applied
        return applied

    def advance(self, n: int, increment: Array | None, poses: Array) -> None:
        """``n`` steps (see :meth:`~rrc_opt.model.platform.Platform.advance`); the true poses go to ``poses``."""
        p, cube = self.platform, self.platform.cube
        ctrl, kp, kd = self._ctrl, self._kp, self._kd
        action = p.Action
        for j in range(n):
            tau = ctrl - kp * self._q - kd * self._dq
            np.clip(tau, -_TORQUE_LIMIT, _TORQUE_LIMIT, out=tau)
            t = p.append_desired_action(action(torque=tau))
            obs = p.get_robot_observation(t + 1)  # the state after this step
            self._q = np.asarray(obs.position, dtype=float)
            self._dq = np.asarray(obs.velocity, dtype=float)
            pos, quat = cube.get_state()
            row = poses[j]
            row[:3] = pos
            row[3] = quat[3]
            row[4:7] = quat[:3]
            if increment is not None:
                ctrl += increment
        self._t += n
        log = getattr(p, "_action_log", None)
        if isinstance(log, dict) and isinstance(log.get("actions"), list):
            log["actions"].clear()

    def step(self, n: int = 1) -> None:
        """Advance ``n`` steps holding the controls (as :meth:`advance`, the poses dropped)."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InvalidInputError(f"n must be a positive integer, got {n!r}")
        self.advance(int(n), None, np.empty((int(n), 7)))

    def __repr__(self) -> str:
        return f"PyBulletPlatform({self.obj.name!r}, t={self.time:.3f} s)"
