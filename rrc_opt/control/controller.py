"""Joint-space PD tracking with inverse-dynamics feed-forward and fingertip forces.

For a reference ``(q_ref, dq_ref, ddq_ref)`` and, while holding the object,
the grasp's contacts, the torques are::

    tau = RNEA(q, dq_ref, ddq_ref) + kp (q_ref - q) + kd (dq_ref - dq) + sum_k J_k(q)^T f_k

``RNEA`` is Pinocchio's inverse dynamics (gravity included) at the measured
configuration, ``J_k`` the fingertip Jacobian of finger ``k`` and ``f_k`` the
force the fingertip applies to the object: the minimum-norm contact forces
(:class:`~rrc_opt.grasp.WrenchDistributor`, friction pyramids, a minimum normal
force that squeezes the object) that give the object the wrench (world frame,
torque about the centre)::

    F   = m (a_ref - g) + kp_pos (p_ref - p) + kd_pos (v_ref - v)
    tau =                 kp_rot log(R_ref R^T) + kd_rot (w_ref - w)

``log`` is the rotation vector of the orientation error. The feedback part
needs an :class:`ObjectReference` and the measured object velocity; without
them (or with zero gains) the wrench is the feed-forward ``m (a_ref - g)`` with
no torque. The reference's angular acceleration is left out: ``I alpha`` is
about 1e-4 N m for these objects. The forces are computed in the object frame
(the planner's pyramids) from the object's measured orientation. When no forces
in the cones give the wrench, or the largest exceeds ``max_tip_force``, the
feedback part is halved (twice) and then dropped; a feed-forward distribution
above the cap is scaled down to it. Torques are clipped to the motors' ±0.396 N m.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, number
from ..errors import InvalidInputError
from ..geometry import Pose, rotation_error
from ..grasp.distribution import WrenchDistributor
from ..grasp.grasp import Grasp
from ..model.trifinger import TORQUE_LIMIT, TriFinger

__all__ = ["ControlOptions", "GraspController", "ObjectReference", "GRAVITY"]

Array = NDArray[np.float64]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravity [m/s^2], world frame."""

_FEEDBACK_SCALES = (1.0, 0.5, 0.25, 0.0)
"""Shares of the feedback wrench tried in turn when the full wrench cannot be distributed."""


@dataclass(frozen=True)
class ObjectReference:
    """Where the held object should be: pose and velocity (world frame).

    Attributes:
        pose: reference :class:`~rrc_opt.Pose`.
        velocity: (6,) linear [m/s] and angular [rad/s] reference velocity, world frame (default zero).
        acceleration: (3,) reference linear acceleration [m/s^2], world frame (default zero).
    """

    pose: Pose
    velocity: Array = field(default_factory=lambda: np.zeros(6))
    acceleration: Array = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if not isinstance(self.pose, Pose):
            raise InvalidInputError(f"ObjectReference.pose must be a Pose, got {type(self.pose).__name__}")
        object.__setattr__(self, "velocity", as_array(self.velocity, (6,), "ObjectReference.velocity"))
        object.__setattr__(self, "acceleration", as_array(self.acceleration, (3,), "ObjectReference.acceleration"))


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
        kp_pos: object position feedback gain [N/m].
        kd_pos: object linear velocity feedback gain [N s/m].
        kp_rot: object orientation feedback gain [N m/rad].
        kd_rot: object angular velocity feedback gain [N m s/rad].
        force_control: apply the fingertip forces while holding (False: PD tracking of the joint reference
            alone, the RRC 2020 system's Phase 3 controller).
    """

    kp: float = 10.0
    kd: float = 0.1
    min_normal_force: float = 1.0
    friction: float | None = None
    max_tip_force: float = 3.0
    kp_pos: float = 0.0
    kd_pos: float = 0.0
    kp_rot: float = 0.0
    kd_rot: float = 0.0
    force_control: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.force_control, bool):
            raise InvalidInputError(f"ControlOptions.force_control must be a bool, got {self.force_control!r}")
        for name in ("kp", "kd", "min_normal_force", "max_tip_force", "kp_pos", "kd_pos", "kp_rot", "kd_rot"):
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
        self.feedback_scale = 0.0  # share of the feedback wrench in the last forces
        self.last_wrench = np.zeros(6)  # the wrench last asked for (world frame)

    def wrench(self, object_pose: Pose, object_acceleration: ArrayLike | None = None,
               object_velocity: ArrayLike | None = None,
               reference: ObjectReference | None = None) -> tuple[Array, Array]:
        """The wrench the fingertips should apply to the object, split into feed-forward and feedback.

        Args:
            object_pose: the object's measured pose.
            object_acceleration: (3,) reference acceleration [m/s^2] (world; default zero), used
                when ``reference`` is None.
            object_velocity: (6,) measured linear [m/s] and angular [rad/s] velocity, world frame
                (default zero).
            reference: the :class:`ObjectReference`; None: no feedback.

        Returns:
            ``(w_ff, w_fb)``, each (6,) force [N] and torque about the centre [N m], world frame:
            ``m (a_ref - g)`` with zero torque, and the PD feedback (zero without a reference).
        """
        o = self.options
        if reference is not None:
            a = reference.acceleration
        elif object_acceleration is not None:
            a = as_array(object_acceleration, (3,), "object_acceleration")
        else:
            a = np.zeros(3)
        w_ff = np.concatenate([self.mass * (a - GRAVITY), np.zeros(3)])
        w_fb = np.zeros(6)
        if reference is not None and (o.kp_pos or o.kd_pos or o.kp_rot or o.kd_rot):
            v = np.zeros(6) if object_velocity is None else as_array(object_velocity, (6,), "object_velocity")
            dv = reference.velocity - v
            w_fb[:3] = o.kp_pos * (reference.pose.position - object_pose.position) + o.kd_pos * dv[:3]
            e_rot = rotation_error(reference.pose.orientation, object_pose.orientation)
            w_fb[3:] = o.kp_rot * e_rot + o.kd_rot * dv[3:]
        return w_ff, w_fb

    def tip_forces(self, grasp: Grasp, object_pose: Pose, object_acceleration: ArrayLike | None = None,
                   object_velocity: ArrayLike | None = None, reference: ObjectReference | None = None) -> Array:
        """(3, 3) forces [N] the fingertips apply to the object (world frame; zero rows for inactive
        fingers, all zero when no forces in the friction cones give even the feed-forward wrench).

        Arguments as in :meth:`wrench`. The share of the feedback wrench actually applied is left in
        ``feedback_scale`` (1, 0.5, 0.25 or 0), the requested wrench in ``last_wrench``.
        """
        R = object_pose.rotation
        w_ff, w_fb = self.wrench(object_pose, object_acceleration, object_velocity, reference)
        self.last_wrench = w_ff + w_fb
        cap = self.options.max_tip_force
        capped: tuple[Array, float] | None = None  # the distribution with the least feedback over the cap
        for k in _FEEDBACK_SCALES if w_fb.any() else (0.0,):
            w = w_ff + k * w_fb
            res = self.distributor.solve(grasp.points, grasp.normals, np.concatenate([R.T @ w[:3], R.T @ w[3:]]),
                                         active=grasp.active)
            if not res.found:
                continue
            f: Array = res.forces @ R.T
            if float(np.max(np.linalg.norm(f, axis=1))) <= cap:
                self.distributor_forces = f.copy()
                self.last_forces = f
                self.feedback_scale = k
                return f
            capped = (f, k)
        if capped is None:
            self.force_failures += 1
            self.last_forces = np.zeros((3, 3))
            self.distributor_forces = np.zeros((3, 3))
            self.feedback_scale = 0.0
            return self.last_forces
        f, self.feedback_scale = capped
        self.distributor_forces = f.copy()
        f = f * (cap / float(np.max(np.linalg.norm(f, axis=1))))  # keep the directions, cap the magnitude
        self.last_forces = f
        return f

    def torques(self, q: ArrayLike, dq: ArrayLike, q_ref: ArrayLike, dq_ref: ArrayLike | None = None,
                ddq_ref: ArrayLike | None = None, grasp: Grasp | None = None, object_pose: Pose | None = None,
                object_acceleration: ArrayLike | None = None, force_scale: float = 1.0,
                object_velocity: ArrayLike | None = None, reference: ObjectReference | None = None) -> Array:
        """Joint torques (9,) [N m], clipped to the motor limits.

        Args:
            q, dq: measured joint positions [rad] and velocities [rad/s], (9,).
            q_ref, dq_ref, ddq_ref: the reference (9,) [rad, rad/s, rad/s^2]; velocity and
                acceleration default to zero.
            grasp: the grasp being held, or None (no fingertip forces).
            object_pose: the object's measured pose (needed with ``grasp``).
            object_acceleration: (3,) reference acceleration of the object [m/s^2] (default zero;
                ignored when ``reference`` is given).
            force_scale: factor on the fingertip forces in [0, 1] (ramps when grasping or releasing).
            object_velocity: (6,) measured object velocity, linear [m/s] and angular [rad/s], world frame.
            reference: :class:`ObjectReference` for the object-pose feedback (None: none).
        """
        qm = as_array(q, (9,), "q")
        dqm = as_array(dq, (9,), "dq")
        qr = as_array(q_ref, (9,), "q_ref")
        dqr = np.zeros(9) if dq_ref is None else as_array(dq_ref, (9,), "dq_ref")
        ddqr = np.zeros(9) if ddq_ref is None else as_array(ddq_ref, (9,), "ddq_ref")
        o = self.options
        tau = self.robot.inverse_dynamics(qm, dqr, ddqr) + o.kp * (qr - qm) + o.kd * (dqr - dqm)
        if grasp is not None and force_scale > 0.0 and o.force_control:
            if object_pose is None:
                raise InvalidInputError("object_pose is needed to hold a grasp")
            f = self.tip_forces(grasp, object_pose, object_acceleration, object_velocity, reference)
            f = f * float(force_scale)
            J = self.robot.fingertip_jacobians(qm)
            for k in grasp.fingers:
                tau += J[k].T @ f[k]
        return np.asarray(np.clip(tau, -TORQUE_LIMIT, TORQUE_LIMIT), dtype=float)
