"""The TriFinger robot: Pinocchio model from the upstream URDF, kinematics, IK, gravity.

The URDF is ``urdf/pro/trifingerpro.urdf`` of the installed
``robot-properties-fingers`` package; nothing is copied. Joint order: finger 0,
120, 240; per finger the upper, middle and lower joint (the URDF's order).
Fingertip frames are ``finger_tip_link_0/_120/_240``: the centre of the
fingertip's spherical end.

The closed-form fingertip kinematics and IK are written out twice, vectorised
over many targets and in plain floats for one target (the planners' and the
sampler's inner loops, where numpy's per-call overhead would dominate); the two
forms are kept side by side in this module, which is why it runs past 400 lines.
"""

from __future__ import annotations

import logging
import math
import pathlib
from collections.abc import Iterator
from functools import lru_cache

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._checks import as_array, as_mask, number
from ..errors import InvalidInputError, ModelError

__all__ = [
    "TriFinger",
    "IKResult",
    "FINGER_NAMES",
    "JOINT_LOWER",
    "JOINT_UPPER",
    "VELOCITY_LIMIT",
    "TORQUE_LIMIT",
    "DEFAULT_Q",
    "urdf_path",
    "package_dir",
    "wall_mesh_path",
]

Array = NDArray[np.float64]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

FINGER_NAMES = ("0", "120", "240")
"""Finger suffixes in joint-vector order."""

JOINT_LOWER = np.tile([-0.33, 0.0, -2.7], 3)
"""Lower joint limits [rad] (the robot's soft limits, as in the URDF)."""
JOINT_UPPER = np.tile([1.0, 1.57, 0.0], 3)
"""Upper joint limits [rad]."""
VELOCITY_LIMIT = np.full(9, 10.0)
"""Joint velocity limits [rad/s]."""
TORQUE_LIMIT = np.full(9, 0.396)
"""Joint torque limits [N m]."""
DEFAULT_Q = np.tile([0.0, 0.9, -1.7], 3)
"""Default joint configuration [rad]: all fingertips above the floor."""

_LIMIT_TOL = 1e-9
_JOINT_PARTS = ("base_to_upper", "upper_to_middle", "middle_to_lower")


def package_dir() -> pathlib.Path:
    """Folder of the installed ``robot_properties_fingers`` package."""
    try:
        import robot_properties_fingers
    except ImportError as exc:  # pragma: no cover - a dependency
        raise ModelError("the robot-properties-fingers package is not installed") from exc
    return pathlib.Path(robot_properties_fingers.__file__).resolve().parent


def urdf_path() -> pathlib.Path:
    """Path of the TriFingerPro URDF inside the installed package."""
    path = package_dir() / "urdf" / "pro" / "trifingerpro.urdf"
    if not path.is_file():
        raise ModelError(f"TriFingerPro URDF not found at {path}")
    return path


def wall_mesh_path() -> pathlib.Path:
    """Path of the arena wall mesh (``high_table_boundary.stl``) inside the installed package."""
    path = package_dir() / "meshes" / "high_table_boundary.stl"
    if not path.is_file():
        raise ModelError(f"arena wall mesh not found at {path}")
    return path


class IKResult:
    """Outcome of an inverse-kinematics query.

    Attributes:
        q: joint positions [rad] ((3,) for one finger, (9,) for the hand); the
            best candidate found even when ``found`` is False.
        found: True when every requested fingertip is reached within the
            tolerance and within the joint limits.
        error: fingertip position error [m] of ``q`` (the largest over fingers).
    """

    __slots__ = ("error", "found", "q")

    def __init__(self, q: Array, found: bool, error: float) -> None:
        self.q = q
        self.found = bool(found)
        self.error = float(error)

    def __repr__(self) -> str:
        return f"IKResult(found={self.found}, error={self.error:.3g}, q={np.round(self.q, 4).tolist()})"

    def __iter__(self) -> Iterator[Array | bool | float]:  # allows ``q, ok, err = result``
        return iter((self.q, self.found, self.error))


class _Chain:
    """Kinematic parameters of one finger, read from the Pinocchio model.

    The finger is ``T_base * Ry(q1) * Tr(p1) * Rx(q2) * Tr(p2) * Rx(q3) * Tr(p3)``.
    Scalars are kept as Python floats for the scalar IK.
    """

    def __init__(self, R0: Array, t0: Array, p1: Array, p2: Array, p3: Array) -> None:
        self.R0, self.t0, self.p1, self.p2, self.p3 = R0, t0, p1, p2, p3
        self.a = float(p1[0] + p2[0] + p3[0])
        self.R = tuple(float(v) for v in R0.ravel())
        self.t = tuple(float(v) for v in t0)
        self.p1y, self.p1z = float(p1[1]), float(p1[2])
        self.p2y, self.p2z = float(p2[1]), float(p2[2])
        self.p3y, self.p3z = float(p3[1]), float(p3[2])
        self.L2, self.L3 = math.hypot(self.p2y, self.p2z), math.hypot(self.p3y, self.p3z)
        self.al2, self.al3 = math.atan2(self.p2z, self.p2y), math.atan2(self.p3z, self.p3y)


def _read_chains(model: pin.Model, tip_ids: list[int]) -> list[_Chain]:
    chains = []
    for k, name in enumerate(FINGER_NAMES):
        j1, j2, j3 = (model.getJointId(f"finger_{s}_joint_{name}") for s in _JOINT_PARTS)
        kinds = [model.joints[j].shortname() for j in (j1, j2, j3)]
        frame = model.frames[tip_ids[k]]
        ok = (
            kinds == ["JointModelRY", "JointModelRX", "JointModelRX"]
            and model.parents[j1] == 0
            and model.parents[j2] == j1
            and model.parents[j3] == j2
            and frame.parentJoint == j3
            and all(np.allclose(model.jointPlacements[j].rotation, np.eye(3)) for j in (j2, j3))
            and np.allclose(frame.placement.rotation, np.eye(3))
        )
        if not ok:
            raise ModelError(f"finger {name}: unexpected kinematic structure {kinds}; closed-form IK needs Ry-Rx-Rx")
        M0 = model.jointPlacements[j1]
        chains.append(
            _Chain(
                M0.rotation.copy(),
                M0.translation.copy(),
                model.jointPlacements[j2].translation.copy(),
                model.jointPlacements[j3].translation.copy(),
                frame.placement.translation.copy(),
            )
        )
    return chains


def _wrap(a: Array) -> Array:
    """Angles [rad] wrapped to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


class TriFinger:
    """The TriFingerPro robot in Pinocchio.

    Build with :meth:`load`. The instance owns one ``pinocchio.Data``; it is not
    thread-safe (make one instance per thread).

    Attributes:
        model, data: Pinocchio model and data.
        tip_frame_ids: the three fingertip frame ids.
        lower, upper: (9,) joint limits [rad].
        velocity_limit: (9,) [rad/s]. torque_limit: (9,) [N m].
        default_q: (9,) default configuration [rad].
    """

    nq = 9
    n_fingers = 3

    def __init__(self, model: pin.Model) -> None:
        self.model = model
        self.data = model.createData()
        self.tip_frame_ids: list[int] = [model.getFrameId(f"finger_tip_link_{n}") for n in FINGER_NAMES]
        if any(i >= model.nframes for i in self.tip_frame_ids) or model.nq != 9:
            raise ModelError("the model lacks the fingertip frames or does not have 9 joints")
        self.lower = JOINT_LOWER.copy()
        self.upper = JOINT_UPPER.copy()
        self.velocity_limit = VELOCITY_LIMIT.copy()
        self.torque_limit = TORQUE_LIMIT.copy()
        self.default_q = DEFAULT_Q.copy()
        self._chains = _read_chains(model, self.tip_frame_ids)
        self._lim = tuple(float(v) for v in (*self.lower[:3], *self.upper[:3]))
        self._default_seeds = [self.default_q[3 * k : 3 * k + 3] for k in range(3)]
        for arr in (self.lower, self.upper, self.velocity_limit, self.torque_limit, self.default_q):
            arr.setflags(write=False)

    @classmethod
    def load(cls) -> TriFinger:
        """Load the TriFingerPro URDF from the installed robot-properties-fingers package."""
        return cls(_load_model())

    # ------------------------------------------------------------------ checks
    def check_q(self, q: ArrayLike, name: str = "q") -> Array:
        """``q`` as a finite (9,) float array; :class:`~rrc_opt.InvalidInputError` naming ``name`` otherwise."""
        return as_array(q, (9,), name)

    def within_limits(self, q: ArrayLike, tol: float = _LIMIT_TOL) -> bool:
        """True when every joint of ``q`` (9,) lies within its limits (± ``tol`` rad)."""
        q = self.check_q(q)
        tol = number(tol, "tol [rad]")
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    # ------------------------------------------------------------- kinematics
    def fingertip_positions(self, q: ArrayLike) -> Array:
        """(3, 3) world positions [m] of the fingertips (rows: finger 0, 120, 240) at ``q`` (9,)."""
        q = self.check_q(q)
        m, d = self.model, self.data
        pin.forwardKinematics(m, d, q)
        out = np.empty((3, 3))
        for k, fid in enumerate(self.tip_frame_ids):
            out[k] = pin.updateFramePlacement(m, d, fid).translation
        return out

    def fingertip_positions_batch(self, Q: ArrayLike) -> Array:
        """(n, 3, 3) fingertip positions [m] for (n, 9) configurations (vectorised, closed form)."""
        Qa = as_array(Q, (-1, 9), "Q")
        return np.stack([self._finger_fk_batch(k, Qa[:, 3 * k : 3 * k + 3]) for k in range(3)], axis=1)

    def fingertip_jacobians(self, q: ArrayLike) -> Array:
        """(3, 3, 9) linear Jacobians d(tip position)/dq of the fingertips, world axes.

        ``J[k] @ dq`` is the velocity [m/s] of fingertip ``k``.
        """
        q = self.check_q(q)
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        J = np.empty((3, 3, 9))
        for k, fid in enumerate(self.tip_frame_ids):
            J[k] = pin.getFrameJacobian(m, d, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        return J

    def fingertip_jacobians_unchecked(self, q: Array, out: Array | None = None) -> Array:
        """:meth:`fingertip_jacobians` for hot loops: ``q`` a finite float64 (9,) array (not checked); the
        Jacobians are written into ``out`` ((3, 3, 9) float64, C order) when given, and returned."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, q)
        J = np.empty((3, 3, 9)) if out is None else out
        frame_jacobian, frame = pin.getFrameJacobian, pin.LOCAL_WORLD_ALIGNED
        for k, fid in enumerate(self.tip_frame_ids):
            J[k] = frame_jacobian(m, d, fid, frame)[:3]
        return J

    def gravity_torques(self, q: ArrayLike) -> Array:
        """(9,) joint torques [N m] that hold ``q`` (9,) against gravity (Pinocchio RNEA)."""
        tau: Array = pin.computeGeneralizedGravity(self.model, self.data, self.check_q(q)).copy()
        return tau

    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> Array:
        """(9,) joint torques [N m] for accelerations ``ddq`` [rad/s^2] at ``(q, dq)`` (RNEA, gravity included)."""
        m, d = self.model, self.data
        tau: Array = pin.rnea(m, d, self.check_q(q), self.check_q(dq, "dq"), self.check_q(ddq, "ddq")).copy()
        return tau

    def inverse_dynamics_unchecked(self, q: Array, dq: Array, ddq: Array) -> Array:
        """:meth:`inverse_dynamics` for hot loops: finite float64 (9,) arrays (not checked); a new (9,) array."""
        tau: Array = pin.rnea(self.model, self.data, q, dq, ddq)  # Pinocchio returns a new array
        return tau

    # ---------------------------------------------------------------- closed form
    def _finger_fk_batch(self, k: int, q3: Array) -> Array:
        """(n, 3) world positions [m] of fingertip ``k`` at the finger's (n, 3) joint positions ``q3``."""
        c = self._chains[k]
        q1, q2, q3_ = q3[:, 0], q3[:, 1], q3[:, 2]
        s2, c2 = np.sin(q2), np.cos(q2)
        s23, c23 = np.sin(q2 + q3_), np.cos(q2 + q3_)
        y = c.p1y + c2 * c.p2y - s2 * c.p2z + c23 * c.p3y - s23 * c.p3z
        z = c.p1z + s2 * c.p2y + c2 * c.p2z + s23 * c.p3y + c23 * c.p3z
        x = np.full_like(y, c.a)
        s1, c1 = np.sin(q1), np.cos(q1)
        local = np.stack([c1 * x + s1 * z, y, -s1 * x + c1 * z], axis=1)
        out: Array = local @ c.R0.T + c.t0
        return out

    def ik_finger(self, finger: int, target: ArrayLike, seed: ArrayLike | None = None, tol: float = 1e-6) -> IKResult:
        """Joint positions (3,) that put fingertip ``finger`` (0, 1, 2) at ``target`` (3,) [m].

        Closed form: all (up to four) solutions are computed, those within the
        joint limits are kept and the one nearest to ``seed`` (3,) (default: the
        default configuration) is returned. When no solution exists within the
        limits, ``found`` is False and ``q`` is the nearest clipped candidate.
        """
        finger = self._finger(finger)
        t = as_array(target, (3,), "target")
        s = self._default_seeds[finger] if seed is None else as_array(seed, (3,), "seed")
        return self.ik_finger_unchecked(finger, t, s, number(tol, "tol [m]"))

    def ik(
        self, targets: ArrayLike, seed: ArrayLike | None = None, active: ArrayLike | None = None, tol: float = 1e-6
    ) -> IKResult:
        """Joint positions (9,) that put the fingertips at ``targets`` (3, 3) [m].

        Args:
            targets: (3, 3) target rows for finger 0, 120, 240.
            seed: (9,) configuration to stay near (default: :attr:`default_q`);
                inactive fingers keep their seed joints.
            active: (3,) booleans, fingers to solve for (default: all).
            tol: position tolerance [m].
        """
        T = as_array(targets, (3, 3), "targets")
        q = self.default_q.copy() if seed is None else self.check_q(seed, "seed").copy()
        act = np.ones(3, bool) if active is None else as_mask(active, 3, "active")
        tol = number(tol, "tol [m]")
        ok, err = True, 0.0
        for k in np.flatnonzero(act):
            r = self.ik_finger_unchecked(int(k), T[k], q[3 * k : 3 * k + 3], tol)
            q[3 * k : 3 * k + 3] = r.q
            ok &= r.found
            err = max(err, r.error)
        return IKResult(q, ok, err)

    def ik_finger_batch(
        self, finger: int, targets: ArrayLike, seeds: ArrayLike | None = None, tol: float = 1e-6
    ) -> tuple[Array, NDArray[np.bool_], Array]:
        """Vectorised :meth:`ik_finger` over (n, 3) targets.

        Args:
            finger: 0, 1 or 2.
            targets: (n, 3) fingertip positions [m].
            seeds: (n, 3) or (3,) joint positions to stay near (default: default configuration).

        Returns:
            (q (n, 3), found (n,) bool, error (n,) [m]).
        """
        finger = self._finger(finger)
        targets = as_array(targets, (-1, 3), "targets")
        tol = number(tol, "tol [m]")
        n = len(targets)
        S: Array
        if seeds is None:
            S = np.broadcast_to(self.default_q[3 * finger : 3 * finger + 3], (n, 3))
        else:
            S = np.asarray(seeds, dtype=float)
            S = as_array(np.broadcast_to(S, (n, 3)) if S.shape == (3,) else S, (n, 3), "seeds")
        c = self._chains[finger]
        lo, hi = self.lower[:3], self.upper[:3]
        local = (targets - c.t0) @ c.R0
        X, Y, Z = local[:, 0], local[:, 1], local[:, 2]
        a = c.a
        rxz2 = X * X + Z * Z - a * a
        zin_abs = np.sqrt(np.maximum(rxz2, 0.0))
        L2, L3, al2, al3 = c.L2, c.L3, c.al2, c.al3
        cands = []
        for sz in (-1.0, 1.0):
            zin = sz * zin_abs
            q1 = _wrap(np.arctan2(X, Z) - np.arctan2(a, zin))
            ty, tz = Y - c.p1y, zin - c.p1z
            cc = np.clip((ty * ty + tz * tz - L2 * L2 - L3 * L3) / (2 * L2 * L3), -1.0, 1.0)
            for se in (-1.0, 1.0):
                q3 = _wrap(al2 - al3 + se * np.arccos(cc))
                wy = c.p2y + np.cos(q3) * c.p3y - np.sin(q3) * c.p3z
                wz = c.p2z + np.sin(q3) * c.p3y + np.cos(q3) * c.p3z
                q2 = _wrap(np.arctan2(tz, ty) - np.arctan2(wz, wy))
                cands.append(np.stack([q1, q2, q3], axis=1))
        C = np.stack(cands, axis=1)  # (n, 4, 3)
        Cc = np.clip(C, lo, hi)
        F = self._finger_fk_batch(finger, Cc.reshape(-1, 3)).reshape(n, 4, 3)
        err = np.linalg.norm(F - targets[:, None, :], axis=2)
        inside = np.all((lo - _LIMIT_TOL <= C) & (hi + _LIMIT_TOL >= C), axis=2)
        good = inside & (err <= tol)
        dist = np.linalg.norm(Cc - S[:, None, :], axis=2)
        # Prefer good solutions nearest the seed; otherwise the smallest error.
        score = np.where(good, dist, 1e6 + err)
        best = np.argmin(score, axis=1)
        idx = np.arange(n)
        return Cc[idx, best], good[idx, best], err[idx, best]

    def ik_finger_unchecked(self, finger: int, target: Array, seed: Array, tol: float = 1e-6) -> IKResult:
        """:meth:`ik_finger` without input checks, for hot loops: ``finger`` an int in 0..2, ``target`` (3,)
        and ``seed`` (3,) finite float arrays (the scalar version of :meth:`ik_finger_batch`, an order of
        magnitude faster for one target)."""
        c = self._chains[finger]
        R, t = c.R, c.t
        tx, ty_, tz_ = float(target[0]), float(target[1]), float(target[2])
        dx, dy, dz = tx - t[0], ty_ - t[1], tz_ - t[2]
        X = R[0] * dx + R[3] * dy + R[6] * dz
        Y = R[1] * dx + R[4] * dy + R[7] * dz
        Z = R[2] * dx + R[5] * dy + R[8] * dz
        a, L2, L3 = c.a, c.L2, c.L3
        zin_abs = math.sqrt(max(X * X + Z * Z - a * a, 0.0))
        lo1, lo2, lo3, hi1, hi2, hi3 = self._lim
        s1, s2, s3 = float(seed[0]), float(seed[1]), float(seed[2])
        b1 = b2 = b3 = 0.0
        best_score = math.inf
        pi, tau = math.pi, 2.0 * math.pi
        base1 = math.atan2(X, Z)
        for sz in (-1.0, 1.0):
            zin = sz * zin_abs
            q1 = (base1 - math.atan2(a, zin) + pi) % tau - pi
            ty, tz = Y - c.p1y, zin - c.p1z
            cc = (ty * ty + tz * tz - L2 * L2 - L3 * L3) / (2.0 * L2 * L3)
            ac = math.acos(-1.0 if cc < -1.0 else (1.0 if cc > 1.0 else cc))
            base2 = math.atan2(tz, ty)
            for se in (-1.0, 1.0):
                q3 = (c.al2 - c.al3 + se * ac + pi) % tau - pi
                cq3, sq3 = math.cos(q3), math.sin(q3)
                wy = c.p2y + cq3 * c.p3y - sq3 * c.p3z
                wz = c.p2z + sq3 * c.p3y + cq3 * c.p3z
                q2 = (base2 - math.atan2(wz, wy) + pi) % tau - pi
                out = max(lo1 - q1, q1 - hi1, 0.0) + max(lo2 - q2, q2 - hi2, 0.0) + max(lo3 - q3, q3 - hi3, 0.0)
                score = (q1 - s1) ** 2 + (q2 - s2) ** 2 + (q3 - s3) ** 2 + (1e6 * out if out > _LIMIT_TOL else 0.0)
                if score < best_score:
                    best_score, b1, b2, b3 = score, q1, q2, q3
        q1 = min(max(b1, lo1), hi1)
        q2 = min(max(b2, lo2), hi2)
        q3 = min(max(b3, lo3), hi3)
        fx, fy, fz = self._fk_one(c, q1, q2, q3)
        err = math.sqrt((fx - tx) ** 2 + (fy - ty_) ** 2 + (fz - tz_) ** 2)
        return IKResult(np.array((q1, q2, q3)), err <= tol, err)

    @staticmethod
    def _fk_one(c: _Chain, q1: float, q2: float, q3: float) -> tuple[float, float, float]:
        # Scalar closed-form fingertip position of one finger (world frame).
        s2, c2 = math.sin(q2), math.cos(q2)
        s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
        y = c.p1y + c2 * c.p2y - s2 * c.p2z + c23 * c.p3y - s23 * c.p3z
        z = c.p1z + s2 * c.p2y + c2 * c.p2z + s23 * c.p3y + c23 * c.p3z
        x = c.a
        s1, c1 = math.sin(q1), math.cos(q1)
        lx, lz = c1 * x + s1 * z, -s1 * x + c1 * z
        R, t = c.R, c.t
        return (
            R[0] * lx + R[1] * y + R[2] * lz + t[0],
            R[3] * lx + R[4] * y + R[5] * lz + t[1],
            R[6] * lx + R[7] * y + R[8] * lz + t[2],
        )

    @staticmethod
    def _finger(finger: int) -> int:
        if finger.__class__ is int and 0 <= finger < 3:
            return finger
        if isinstance(finger, bool) or not isinstance(finger, (int, np.integer)) or not 0 <= finger < 3:
            raise InvalidInputError(f"finger must be 0, 1 or 2 (fingers 0, 120, 240), got {finger!r}")
        return int(finger)


@lru_cache(maxsize=1)
def _load_model() -> pin.Model:
    path = urdf_path()
    logger.debug("loading %s", path)
    return pin.buildModelFromUrdf(str(path))
