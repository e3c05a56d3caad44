"""A real TriFinger as a :class:`~rrc_opt.model.platform.Platform`: ``robot_fingers``' front end
(``robot_interfaces``), the interface the organisers' simulator copies.

A thin adapter over :class:`~rrc_opt.model.frontend.FrontendPlatform`: the same torque actions and the
same joint PD in the step loop as on the PyBullet platform, the object pose from the robot's tracker
(``filtered_object_pose``, with the cameras' capture time). It needs the robot's software
(``robot_fingers``, ``robot_interfaces``, from the robot's own build, not from PyPI) and a robot: neither
is available where rrc_opt is tested, so this module is type-checked but has never run.

What differs from a simulator: a robot cannot be put into a state, so :meth:`RobotPlatform.reset` only
checks that the measured joints are those of the state the episode starts from (the object pose it leaves
to the tracker), and there is no true object pose: the reward is computed on the tracker's.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import number
from ..errors import InvalidInputError, MissingDependencyError
from ..geometry import Pose
from .frontend import FrontendPlatform
from .objects import ObjectSpec
from .platform import reset_arguments
from .trifinger import TriFinger

__all__ = ["RobotPlatform"]

Array = NDArray[np.float64]


class RobotPlatform(FrontendPlatform):
    """A TriFinger through ``robot_fingers.TriFingerPlatformWithObjectFrontend`` (see the module docstring).

    Args:
        obj: the object on the robot.
        frontend: the front end (default: a new ``TriFingerPlatformWithObjectFrontend``, which connects to
            the robot's back end). Any object with the front-end methods and an ``Action`` type, such as
            ``trifinger_simulation.TriFingerPlatform``, will do (that is how the adapter is tested).
        start_tolerance: largest difference [rad] between the measured joints and the ones :meth:`reset` is
            given.
    """

    def __init__(self, obj: ObjectSpec | str = "cube", frontend: Any = None, *, start_tolerance: float = 0.05) -> None:
        super().__init__(obj)
        if frontend is None:
            try:
                import robot_fingers
                import robot_interfaces
            except ImportError as exc:
                raise MissingDependencyError(
                    "a real TriFinger needs the robot's software (robot_fingers, robot_interfaces)") from exc
            frontend = robot_fingers.TriFingerPlatformWithObjectFrontend()
            action = robot_interfaces.trifinger.Action
        else:
            action = frontend.Action
        self.frontend, self.Action = frontend, action
        self.start_tolerance = number(start_tolerance, "start_tolerance", strict=True)
        self._robot = TriFinger.load()

    def reset(self, q: ArrayLike, dq: ArrayLike | None = None, object_pose: Pose | None = None) -> None:
        """Start an episode where the robot is: its measured joints must lie within ``start_tolerance`` of
        ``q`` (``dq`` and ``object_pose`` are the robot's and the tracker's, not set)."""
        qa, _, _ = reset_arguments(q, dq, object_pose, self.obj)
        t = self.frontend.get_current_timeindex()
        obs = self.frontend.get_robot_observation(t)
        measured = np.asarray(obs.position, dtype=float)
        off = float(np.max(np.abs(measured - qa)))
        if off > self.start_tolerance:
            raise InvalidInputError(f"the robot's joints {measured.tolist()} are {off:.3f} rad from the start "
                                    f"state's (at most {self.start_tolerance} rad): start from the measured state")
        self._start(measured, np.asarray(obs.velocity, dtype=float), int(t))

    def true_object_pose(self) -> Pose:
        """The tracker's pose (a robot has no other)."""
        return self.object_pose()

    def fingertip_positions(self) -> Array:
        """(3, 3) fingertip positions [m] of the measured joints (rrc_opt's kinematic model)."""
        return self._robot.fingertip_positions(self._q)
