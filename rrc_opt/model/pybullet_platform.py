"""The organisers' simulator as a :class:`~rrc_opt.model.platform.Platform`: ``trifinger_simulation``'s
``TriFingerPlatform`` (PyBullet), behind the interface of the real robot's front end
(:class:`~rrc_opt.model.frontend.FrontendPlatform`).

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

from .._checks import integer
from ..errors import MissingDependencyError
from ..geometry import Pose
from .frontend import FrontendPlatform
from .objects import ObjectSpec
from .platform import reset_arguments

__all__ = ["PyBulletPlatform", "CAMERA_DELAY_STEPS"]

Array = NDArray[np.float64]

CAMERA_DELAY_STEPS = 90
"""Steps (1 ms) between an object-pose capture and its observation: ``trifinger_simulation``'s default,
"based on real robot data"."""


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


class PyBulletPlatform(FrontendPlatform):
    """``trifinger_simulation.TriFingerPlatform`` with the cube or the cuboid (see the module docstring).

    Args:
        obj: the object (an :class:`~rrc_opt.ObjectSpec` or its name).
        camera_delay_steps: steps [1 ms] from an object-pose capture to its observation (default 90).

    Attributes:
        frontend: the ``TriFingerPlatform`` of the current episode (rebuilt by :meth:`reset`).
        obj: the object.
    """

    def __init__(self, obj: ObjectSpec | str = "cube", *, camera_delay_steps: int = CAMERA_DELAY_STEPS) -> None:
        super().__init__(obj)
        self._pb, self._tp, self._objects, self._move_cube = _import()
        self.camera_delay_steps = integer(camera_delay_steps, "camera_delay_steps")
        self.frontend = None
        self.reset(np.tile([0.0, 0.9, -1.7], 3))

    def reset(self, q: ArrayLike, dq: ArrayLike | None = None, object_pose: Pose | None = None) -> None:
        """A new ``TriFingerPlatform`` with the fingers at ``q`` (velocities ``dq``) and the object at rest at
        ``object_pose`` (default: the arena's centre); controls and PD gains zero, time zero."""
        qa, dqa, object_pose = reset_arguments(q, dq, object_pose, self.obj)
        start = self._move_cube.Pose(position=object_pose.position.copy(),
                                     orientation=object_pose.orientation.copy())
        self.frontend = None  # the old one disconnects from its PyBullet server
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
        self.frontend, self.Action = p, p.Action
        self._client = client
        self._finger = p.simfinger.finger_id
        self._tips = list(p.simfinger.pybullet_tip_link_indices)
        self._start(qa, dqa)

    def _observe(self, t: int) -> Any:
        """The state after action ``t``'s step (the simulator has it at once)."""
        return self.frontend.get_robot_observation(t + 1)

    def _stamp(self, t: int) -> float:
        """The time of the state after action ``t`` (0 before the first action)."""
        return float(self.frontend.get_timestamp_ms(t + 1)) / 1000.0 if self._t else 0.0

    def _true_row(self, row: Array) -> None:
        """The object's pose in PyBullet, for the reward."""
        pos, quat = self.frontend.cube.get_state()
        row[:3] = pos
        row[3] = quat[3]
        row[4:7] = quat[:3]

    def _after_advance(self) -> None:
        """Empty the platform's action log (kept for its replays; about 300 MB in a 2-minute episode)."""
        log = getattr(self.frontend, "_action_log", None)
        if isinstance(log, dict) and isinstance(log.get("actions"), list):
            log["actions"].clear()

    def true_object_pose(self) -> Pose:
        """The object's pose in PyBullet now (not what the loop sees: for the reward and for checks)."""
        pos, quat = self.frontend.cube.get_state()
        return Pose(np.asarray(pos, dtype=float), np.asarray(quat, dtype=float))

    def fingertip_positions(self) -> Array:
        """(3, 3) fingertip positions [m] (the tip links' frames in PyBullet), rows finger 0, 120, 240."""
        pb = self._pb
        return np.array([pb.getLinkState(self._finger, i, computeForwardKinematics=True,
                                         physicsClientId=self._client)[4] for i in self._tips])
