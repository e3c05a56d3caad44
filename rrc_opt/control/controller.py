"""Joint-space PD tracking with inverse-dynamics feed-forward and fingertip forces.

For a reference ``(q_ref, dq_ref, ddq_ref)`` and, while holding the object,
the grasp's contacts, the torques are::

    tau = RNEA(q, dq_ref, ddq_ref) + kp (q_ref - q) + kd (dq_ref - dq) + sum_k J_k(q)^T f_k

``RNEA`` is Pinocchio's inverse dynamics (gravity included) at the measured
configuration, ``J_k`` the fingertip Jacobian of finger ``k`` and ``f_k`` the
force the fingertip applies to the object: the minimum-norm contact forces
(:class:`~rrc_opt.grasp.WrenchDistributor`, friction pyramids, a minimum normal
force that squeezes the object) that give the object the wrench
``m (a_ref - g)`` with no torque, computed in the object frame (the planner's
pyramids) from the object's measured orientation, scaled down when one of
them exceeds ``max_tip_force``. Torques are clipped to the motors' ±0.396 N m.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .._checks import as_array, number
from ..errors import InvalidInputError
from ..grasp.forces import WrenchDistributor
from ..grasp.grasp import Grasp
from ..model.trifinger import TORQUE_LIMIT, TriFinger
from ..task import Pose

__all__ = ["ControlOptions", "GraspController", "GRAVITY"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravity [m/s^2], world frame."""


@dataclass(frozen=True)
class ControlOptions:
    """Options of :class:`GraspController` (validated when built).

    Attributes:
        kp: joint stiffness [N m / rad].
        kd: joint damping [N m s / rad].
        min_normal_force: least normal force of every active fingertip while holding [N].
        friction: friction coefficient assumed by the force distribution (the object's when None).
        max_tip_force: largest fingertip force [N]; larger distributions are scaled down to it (a
            grasp near the edge of force closure needs large internal forces that the motors, at
            ±0.396 N m, cannot give while also holding their positions).
    """

    kp: float = 10.0
    kd: float = 0.1
    min_normal_force: float = 1.0
    friction: float | None = None
    max_tip_force: float = 3.0

    def __post_init__(self):
        for name in ("kp", "kd", "min_normal_force", "max_tip_force"):
            number(getattr(self, name), f"ControlOptions.{name}")
        if self.friction is not None:
            number(self.friction, "ControlOptions.friction", strict=True)


class GraspController:
    """Torques for tracking a joint reference and holding a grasp (see the module docstring).

    Args:
        robot: the :class:`~rrc_opt.TriFinger`.
        mass: object mass [kg].
        friction: the object's friction coefficient (used unless ``options.friction`` is set).
        options: :class:`ControlOptions`.
    """

    def __init__(self, robot: TriFinger, mass: float, friction: float, options: ControlOptions | None = None):
        self.robot = robot
        self.options = options or ControlOptions()
        if not isinstance(self.options, ControlOptions):
            raise InvalidInputError(f"options must be ControlOptions, got {type(self.options).__name__}")
        self.mass = number(mass, "mass [kg]", strict=True)
        mu = self.options.friction if self.options.friction is not None else float(friction)
        self.distributor = WrenchDistributor(3, mu=mu, min_normal_force=self.options.min_normal_force)
        self.last_forces = np.zeros((3, 3))
        self.distributor_forces = np.zeros((3, 3))  # before the cap
        self.force_failures = 0

    def tip_forces(self, grasp: Grasp, object_pose: Pose, object_acceleration=None) -> np.ndarray:
        """(3, 3) forces [N] the fingertips apply to the object (world frame; zero rows for inactive
        fingers, all zero when no forces in the friction cones give the wrench)."""
        R = object_pose.rotation
        a = np.zeros(3) if object_acceleration is None else object_acceleration
        F = self.mass * (a - GRAVITY)
        res = self.distributor.solve(grasp.points, grasp.normals, np.concatenate([R.T @ F, np.zeros(3)]),
                                     active=grasp.active)
        if not res.found:
            self.force_failures += 1
            self.last_forces = np.zeros((3, 3))
            self.distributor_forces = np.zeros((3, 3))
        else:
            f = res.forces @ R.T
            self.distributor_forces = f.copy()
            peak = float(np.max(np.linalg.norm(f, axis=1)))
            if peak > self.options.max_tip_force:  # keep the directions, cap the magnitude
                f *= self.options.max_tip_force / peak
            self.last_forces = f
        return self.last_forces

    def torques(self, q, dq, q_ref, dq_ref=None, ddq_ref=None, grasp: Grasp | None = None,
                object_pose: Pose | None = None, object_acceleration=None, force_scale: float = 1.0) -> np.ndarray:
        """Joint torques (9,) [N m], clipped to the motor limits.

        Args:
            q, dq: measured joint positions [rad] and velocities [rad/s], (9,).
            q_ref, dq_ref, ddq_ref: the reference (9,) [rad, rad/s, rad/s^2]; velocity and
                acceleration default to zero.
            grasp: the grasp being held, or None (no fingertip forces).
            object_pose: the object's measured pose (needed with ``grasp``).
            object_acceleration: (3,) reference acceleration of the object [m/s^2] (default zero).
            force_scale: factor on the fingertip forces in [0, 1] (ramps when grasping or releasing).
        """
        q = as_array(q, (9,), "q")
        dq = as_array(dq, (9,), "dq")
        q_ref = as_array(q_ref, (9,), "q_ref")
        dq_ref = np.zeros(9) if dq_ref is None else as_array(dq_ref, (9,), "dq_ref")
        ddq_ref = np.zeros(9) if ddq_ref is None else as_array(ddq_ref, (9,), "ddq_ref")
        o = self.options
        tau = self.robot.inverse_dynamics(q, dq_ref, ddq_ref) + o.kp * (q_ref - q) + o.kd * (dq_ref - dq)
        if grasp is not None and force_scale > 0.0:
            if object_pose is None:
                raise InvalidInputError("object_pose is needed to hold a grasp")
            f = self.tip_forces(grasp, object_pose, object_acceleration) * float(force_scale)
            J = self.robot.fingertip_jacobians(q)
            for k in grasp.fingers:
                tau += J[k].T @ f[k]
        return np.clip(tau, -TORQUE_LIMIT, TORQUE_LIMIT)
