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
from functools import partial

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, check_fields, flag, instance, number, optional_number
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
_add_reduce = np.add.reduce
_max_reduce = np.maximum.reduce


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
        instance(self.pose, "ObjectReference.pose", Pose)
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
        check_fields(self, "ControlOptions", force_control=flag, friction=partial(optional_number, strict=True),
                     **dict.fromkeys(("kp", "kd", "min_normal_force", "max_tip_force", "kp_pos", "kd_pos", "kp_rot",
                                      "kd_rot"), number))


class GraspController:
    """Torques for tracking a joint reference and holding a grasp (see the module docstring).

    :meth:`torques` checks its inputs; :meth:`torques_unchecked` is the same control law for a loop that
    passes arrays it made itself (the episode runner), with the same numbers out. The force distribution
    goes through :meth:`~rrc_opt.grasp.WrenchDistributor.solve_unchecked` (the numbers of its ``solve``).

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
        o = self.options
        self._has_feedback = bool(o.kp_pos or o.kd_pos or o.kp_rot or o.kd_rot)
        # Work arrays and constants of the unchecked path.
        self._zero9 = np.zeros(9)
        self._zero9.setflags(write=False)
        self._zero6 = np.zeros(6)
        self._zero6.setflags(write=False)
        self._w_ff_still = np.concatenate([self.mass * (np.zeros(3) - GRAVITY), np.zeros(3)])  # m (0 - g)
        self._w_ff_still.setflags(write=False)
        self._gravity = tuple(GRAVITY.tolist())
        self._J = np.empty((3, 3, 9))
        self._tau_low = -TORQUE_LIMIT
        self._tau_high = TORQUE_LIMIT
        self._fingers: tuple[Grasp | None, tuple[int, ...]] = (None, ())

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
        a, v = self._checked(object_acceleration, object_velocity, reference)
        w_ff, w_fb = self._wrench(object_pose, a, v, reference)
        return w_ff.copy(), np.zeros(6) if w_fb is None else w_fb

    def _wrench(self, object_pose: Pose, a: Array | None, v: Array | None,
                reference: ObjectReference | None) -> tuple[Array, Array | None]:
        """:meth:`wrench` of checked arrays; the feedback None when it is zero (no reference or no gains).
        The feed-forward part may be a shared read-only array."""
        if reference is not None:
            a = reference.acceleration
        if a is None:
            w_ff = self._w_ff_still
        else:
            ax, ay, az = a.tolist()
            gx, gy, gz = self._gravity
            m = self.mass
            w_ff = np.array((m * (ax - gx), m * (ay - gy), m * (az - gz), 0.0, 0.0, 0.0))
        if reference is None or not self._has_feedback:
            return w_ff, None
        o = self.options
        w_fb = np.zeros(6)
        dv = reference.velocity - (self._zero6 if v is None else v)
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
        a, v = self._checked(object_acceleration, object_velocity, reference)
        return self._tip_forces(grasp, object_pose, a, v, reference)

    def _checked(self, object_acceleration: ArrayLike | None, object_velocity: ArrayLike | None,
                 reference: ObjectReference | None) -> tuple[Array | None, Array | None]:
        """The acceleration and velocity arguments of :meth:`wrench` as checked arrays, where they are used."""
        a = None if reference is not None or object_acceleration is None else as_array(
            object_acceleration, (3,), "object_acceleration")
        v = None if reference is None or object_velocity is None or not self._has_feedback else as_array(
            object_velocity, (6,), "object_velocity")
        return a, v

    def _tip_forces(self, grasp: Grasp, object_pose: Pose, a: Array | None, v: Array | None,
                    reference: ObjectReference | None) -> Array:
        """:meth:`tip_forces` of checked arrays (the distributor's unchecked solve: its inputs are a grasp's
        arrays and a wrench computed here)."""
        R = object_pose.rotation
        RT = R.T
        w_ff, w_fb = self._wrench(object_pose, a, v, reference)
        if w_fb is None:
            self.last_wrench = w_ff if w_ff is self._w_ff_still else w_ff + 0.0  # the read-only one shared
        else:
            self.last_wrench = w_ff + w_fb
        cap = self.options.max_tip_force
        capped: tuple[Array, float] | None = None  # the distribution with the least feedback over the cap
        d = self.distributor
        for k in _FEEDBACK_SCALES if w_fb is not None and w_fb.any() else (0.0,):
            # w_ff + k w_fb; without feedback w_ff + 0 (the last wrench: the same numbers)
            w = self.last_wrench if w_fb is None else w_ff + k * w_fb
            b = np.concatenate([RT @ w[:3], RT @ w[3:]])
            forces = d.solve_unchecked(grasp.points, grasp.normals, b, grasp.active)
            if forces is None:
                continue
            f: Array = forces @ RT
            peak = float(_max_reduce(np.sqrt(_add_reduce(f * f, axis=1))))  # the largest np.linalg.norm of a row
            if peak <= cap:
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
        dqr = None if dq_ref is None else as_array(dq_ref, (9,), "dq_ref")
        ddqr = None if ddq_ref is None else as_array(ddq_ref, (9,), "ddq_ref")
        holding = grasp is not None and force_scale > 0.0 and self.options.force_control
        acc, vel = None, None
        if holding:
            if object_pose is None:
                raise InvalidInputError("object_pose is needed to hold a grasp")
            acc, vel = self._checked(object_acceleration, object_velocity, reference)
        return self.torques_unchecked(qm, dqm, qr, dqr, ddqr, grasp, object_pose, acc, force_scale, vel, reference)

    def torques_unchecked(self, q: Array, dq: Array, q_ref: Array, dq_ref: Array | None = None,
                          ddq_ref: Array | None = None, grasp: Grasp | None = None, object_pose: Pose | None = None,
                          object_acceleration: Array | None = None, force_scale: float = 1.0,
                          object_velocity: Array | None = None, reference: ObjectReference | None = None) -> Array:
        """:meth:`torques` for a control loop, without input checks: every array a finite float64 array of
        the shape :meth:`torques` documents, ``object_pose`` given with ``grasp``; a new (9,) array [N m]."""
        o = self.options
        if dq_ref is None:
            dq_ref = self._zero9
        tau = self.feedforward_unchecked(q, dq_ref, ddq_ref, grasp, object_pose, object_acceleration, force_scale,
                                         object_velocity, reference)
        e = q_ref - q
        e *= o.kp
        tau += e
        e = dq_ref - dq
        e *= o.kd
        tau += e
        np.maximum(tau, self._tau_low, out=tau)
        np.minimum(tau, self._tau_high, out=tau)  # np.clip's numbers
        return tau

    def feedforward_unchecked(self, q: Array, dq_ref: Array | None = None, ddq_ref: Array | None = None,
                              grasp: Grasp | None = None, object_pose: Pose | None = None,
                              object_acceleration: Array | None = None, force_scale: float = 1.0,
                              object_velocity: Array | None = None,
                              reference: ObjectReference | None = None) -> Array:
        """The torques of :meth:`torques_unchecked` without the joint PD terms and not clipped: inverse
        dynamics at the reference plus the fingertip forces' ``sum_k J_k(q)^T f_k``; a new (9,) array [N m].
        For a loop whose joint PD runs elsewhere (:meth:`~rrc_opt.model.mujoco_scene.MujocoScene.set_pd_gains`)."""
        tau = self.robot.inverse_dynamics_unchecked(q, self._zero9 if dq_ref is None else dq_ref,
                                                    self._zero9 if ddq_ref is None else ddq_ref)
        if grasp is not None and force_scale > 0.0 and self.options.force_control:
            assert object_pose is not None  # checked by torques()
            f = self._tip_forces(grasp, object_pose, object_acceleration, object_velocity, reference)
            if force_scale != 1.0:
                f = f * float(force_scale)
            J = self.robot.fingertip_jacobians_unchecked(q, self._J)
            fingers = self._fingers[1] if self._fingers[0] is grasp else self._remember_fingers(grasp)
            for k in fingers:
                tau += J[k].T @ f[k]
        return tau

    def _remember_fingers(self, grasp: Grasp) -> tuple[int, ...]:
        """The active fingers of ``grasp`` (kept for the next steps, which hold the same grasp)."""
        fingers = tuple(int(k) for k in grasp.fingers)
        self._fingers = (grasp, fingers)
        return fingers
