"""Time parametrisation of a joint-space waypoint path: options, result and the dispatch to a timing law.

The path is given as waypoints: joint positions (n, 9) [rad] and the object
poses at them, positions (n, 3) [m] and quaternions (n, 4) (x, y, z, w).

Geometry. Consecutive duplicate waypoints (joint distance <= ``DUPLICATE_TOLERANCE``)
are dropped; the path parameter ``s`` in [0, 1] is the normalised cumulative
joint-space arc length (Euclidean) at the waypoints. Joints and object positions
are natural cubic splines in ``s`` (C2, zero curvature at the ends; the
chord-length parameter keeps overshoot between waypoints small). The object
position is a spline rather than a straight line between waypoints: with
straight lines its velocity would jump at every waypoint and no acceleration
bound could hold. The object orientation is slerped between waypoints at the
same ``s`` fraction. A spline leaving the joint limits by more than
``JOINT_LIMIT_TOLERANCE`` is reported as a status.

Timing, under the limits of :class:`TimingOptions` (joint speed, joint
acceleration, joint torque from the robot's inverse dynamics, object
acceleration per axis), by one of the laws of :data:`PROFILES`:

- ``"time_optimal"``: TOPPRA, rest to rest, on a grid of ``s``
  (:mod:`rrc_opt.traj.toppra_backend`); ``ddq`` jumps at the grid times;
- ``"smooth"``: the minimum-jerk time scaling of the shortest duration that
  keeps the same limits (:mod:`rrc_opt.traj.smooth`); ``ddq`` is continuous,
  never faster than TOPPRA.

The result is a :class:`~rrc_opt.traj.trajectory.Trajectory`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from .._checks import as_array, check_fields, choice, flag, integer, number, optional_number
from ..errors import InvalidInputError
from ..model.trifinger import TORQUE_LIMIT, VELOCITY_LIMIT
from .smooth import smooth_duration
from .toppra_backend import make_grid, solve_toppra
from .trajectory import Trajectory

__all__ = [
    "TimingOptions",
    "TimingResult",
    "TimingStatus",
    "Profile",
    "RobotDynamics",
    "Trajectory",
    "time_parametrize",
    "fixed_rate_duration",
    "PROFILES",
    "MAX_GRID_POINTS",
    "DUPLICATE_TOLERANCE",
    "JOINT_LIMIT_TOLERANCE",
    "WrenchLimits",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]

Profile = Literal["time_optimal", "smooth"]
"""Time-scaling law of :class:`TimingOptions`."""
TimingStatus = Literal["ok", "spline_outside_joint_limits", "toppra_failed", "smooth_failed"]
"""Status of a :class:`TimingResult`."""

DUPLICATE_TOLERANCE = 1e-6
"""Consecutive waypoints closer than this in joint space [rad] are merged."""
JOINT_LIMIT_TOLERANCE = 1e-3
"""Largest excursion [rad] of the joint spline beyond the joint limits accepted as ok."""
PROFILES: tuple[Profile, ...] = ("time_optimal", "smooth")
"""Time-scaling laws of :class:`TimingOptions`."""
MAX_GRID_POINTS = 10_000
"""Largest :attr:`TimingOptions.grid_points` (TOPPRA takes about 15 ms for 500)."""
_STATIC_TORQUE_ALLOWANCE = 0.005
"""Torque [N m] above the largest static torque of a path granted where gravity alone exceeds the bound."""
_SPLINE_CHECK_SAMPLES = 16
"""Samples per waypoint interval when checking the spline against the joint limits."""


class RobotDynamics(Protocol):
    """What the timing needs of a robot (a :class:`~rrc_opt.model.trifinger.TriFinger` has it)."""

    @property
    def lower(self) -> Array:
        """(9,) lower joint limits [rad]."""

    @property
    def upper(self) -> Array:
        """(9,) upper joint limits [rad]."""

    def gravity_torques(self, q: Array) -> Array:
        """(9,) joint torques [N m] holding ``q`` (9,) [rad] against gravity."""

    def inverse_dynamics(self, q: Array, dq: Array, ddq: Array) -> Array:
        """(9,) joint torques [N m] for accelerations ``ddq`` [rad/s^2] at ``q`` [rad], ``dq`` [rad/s]."""


@dataclass(frozen=True)
class TimingOptions:
    """Options of :func:`time_parametrize` (validated when built).

    Attributes:
        velocity_limit: joint speed bound [rad/s], at most the robot's 10 rad/s. The defaults of this bound
            (1.5) and of ``object_acceleration_limit`` (1.0) are measured: against 3.0 and 2.0, on the same 20
            seeded episodes per cell, the cube ended within 0.02 of a level-4 goal in 80 % of them instead of
            60 %, with fewer drops, and no cell of either object at levels 1-4 got worse beyond its spread
            (README's figures).
        acceleration_limit: joint acceleration bound [rad/s^2].
        torque_margin: torque kept free for the PD and force terms [N m]; the
            constraint is ``|tau| <= 0.396 - torque_margin`` (see :meth:`torque_bound`).
        object_acceleration_limit: bound on each axis of the object's linear
            acceleration [m/s^2], so the grasp holds.
        object_angular_acceleration_limit: when set, the bound on each axis (object frame) of the object's
            angular acceleration [rad/s^2] along the slerp segments between the path's poses (the turn a grasp
            must make the object follow; at a pose where the axis of the turn changes, the angular velocity
            changes direction). None: no such bound. Time-optimal profile only.
        grid_points: about how many TOPPRA grid points along the path, 2 to :data:`MAX_GRID_POINTS`;
            every waypoint is one, so a path with more waypoints gets more.
        use_torque: whether to add the joint-torque constraint.
        grasp_force: when set, the least normal force [N] each active fingertip squeezes the object with
            while carrying it (the controller's ``ControlOptions.min_normal_force``): the planner charges the
            joint torques of the forces that hold the object so, through the fingertip Jacobians, to the
            torque limits (``hold_torques`` of :func:`time_parametrize`). None: not charged.
        wrench_force_cap: when set, the fingertip force cap [N] of the grasp's wrench space: the planner
            keeps the wrench the object's motion needs (``m (a - g)``, ``I alpha + omega x I omega``) inside
            the wrench space of the grasp's contacts with forces in their friction pyramids and at most this
            large (the controller's ``ControlOptions.max_tip_force``), less ``wrench_margin`` [N]. None: no
            such constraint (time-optimal profile only).
        wrench_margin: see ``wrench_force_cap`` [N], >= 0.
        profile: ``"time_optimal"`` (TOPPRA) or ``"smooth"``: the minimum-jerk
            time scaling ``s = 10 u^3 - 15 u^4 + 6 u^5``, ``u = t / T``, with the
            smallest ``T`` that keeps the same limits (closed form, see
            :mod:`rrc_opt.traj.smooth`); slower, with continuous accelerations.

    Raises:
        InvalidInputError: a value outside its range (named in the message).
    """

    velocity_limit: float = 1.5
    acceleration_limit: float = 30.0
    torque_margin: float = 0.1
    object_acceleration_limit: float = 1.0
    object_angular_acceleration_limit: float | None = None
    grid_points: int = 200
    use_torque: bool = True
    profile: Profile = "time_optimal"
    grasp_force: float | None = None
    wrench_force_cap: float | None = None
    wrench_margin: float = 0.0

    def __post_init__(self) -> None:
        positive = partial(number, strict=True)
        check_fields(self, "TimingOptions", grasp_force=optional_number,
                     wrench_force_cap=partial(optional_number, strict=True), wrench_margin=number,
                     object_angular_acceleration_limit=partial(optional_number, strict=True),
                     velocity_limit=partial(number, strict=True, high=float(VELOCITY_LIMIT.min())),
                     acceleration_limit=positive, torque_margin=positive, object_acceleration_limit=positive,
                     grid_points=partial(integer, low=2, high=MAX_GRID_POINTS), use_torque=flag,
                     profile=partial(choice, choices=PROFILES))
        tmax = float(TORQUE_LIMIT.min())
        if self.torque_margin >= tmax:
            raise InvalidInputError(f"TimingOptions.torque_margin must be in (0, {tmax}) N m, "
                                    f"got {self.torque_margin!r}")

    def torque_bound(self, gravity: ArrayLike) -> Array:
        """Per-joint torque bound (9,) [N m] on a path with gravity torques ``gravity`` (m, 9) [N m].

        ``0.396 - torque_margin``; where gravity alone needs more than that on the
        path, that joint's bound is its largest static torque plus 5 mN m (no
        timing can lower a static torque), never above the robot's 0.396 N m.
        """
        limit = float(TORQUE_LIMIT.min())
        static = np.abs(gravity).max(axis=0)
        bound: Array = np.minimum(np.maximum(limit - self.torque_margin, static + _STATIC_TORQUE_ALLOWANCE), limit)
        return bound


@dataclass(frozen=True)
class TimingResult:
    """Outcome of :func:`time_parametrize`.

    Attributes:
        trajectory: the timed path, or None when no timing was found. It is also
            given when ``found`` is False because the spline leaves the joint
            limits (for inspection; do not execute it).
        found: True when the trajectory is valid.
        status: ``"ok"``; ``"spline_outside_joint_limits"`` (by more than
            :data:`JOINT_LIMIT_TOLERANCE`); ``"toppra_failed"`` (TOPPRA's return code
            or error in ``reason``); ``"smooth_failed"`` (gravity alone above a torque bound).
        solve_time: wall time of the call [s].
        fixed_rate_duration: duration [s] of tracking the same waypoints at a
            fixed rate within the same velocity and acceleration limits
            (:func:`fixed_rate_duration`), the baseline TOPPRA is compared with.
        reason: what went wrong, in words ("" when ``found``).
        grid_points: TOPPRA grid points solved over every attempt of the call (the reversed path's and the
            coarser grids' too, where the first attempt failed); 0 for the smooth profile.
    """

    trajectory: Trajectory | None
    found: bool
    status: TimingStatus
    solve_time: float
    fixed_rate_duration: float
    reason: str = ""
    grid_points: int = 0


@dataclass(frozen=True, eq=False)
class WrenchLimits:
    """A grasp's wrench space for the timing (see :class:`~rrc_opt.grasp.GraspWrenchSpace`): the wrench the
    object's motion needs (force, torque divided by ``scale``, object frame) must satisfy
    ``A w <= b - margin`` and ``|E w| <= eq_tol``.

    Attributes:
        A: (f, 6); b: (f,) [N]; E: (e, 6); scale: torque scale [m]; mass [kg]; inertia: (3, 3) about the
        centre [kg m^2]; margin: kept free for disturbances [N]; eq_tol: allowance on the unreachable
        directions [N]; gravity: (3,) [m/s^2], world frame.
    """

    A: Array
    b: Array
    E: Array
    scale: float
    mass: float
    inertia: Array
    margin: float = 0.0
    eq_tol: float = 1e-3
    gravity: Array = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))


def time_parametrize(joints: ArrayLike, positions: ArrayLike, quaternions: ArrayLike, robot: RobotDynamics,
                     options: TimingOptions | None = None, hold_torques: ArrayLike | None = None,
                     wrench: WrenchLimits | None = None) -> TimingResult:
    """Time-optimal (or smooth) rest-to-rest timing of a waypoint path (see the module docstring).

    Args:
        joints: (n, 9) joint positions [rad] at the waypoints, n >= 2.
        positions: (n, 3) object positions [m] at the waypoints.
        quaternions: (n, 4) unit object quaternions (x, y, z, w) (renormalised).
        robot: a :class:`~rrc_opt.model.trifinger.TriFinger` (joint limits, inverse dynamics).
        options: :class:`TimingOptions` (default: ``TimingOptions()``).
        hold_torques: optional (n, 9) joint torques [N m] at the waypoints that do not depend on the timing
            (the fingertip forces that squeeze and hold the object, through the fingertip Jacobians); the
            torque constraint becomes ``|tau(q, dq, ddq) + hold(s)| <= bound``, ``hold(s)`` linear in ``s``
            between the waypoints, and they count as static torque in :meth:`TimingOptions.torque_bound`.
        wrench: optional :class:`WrenchLimits`: the object's required wrench stays in the grasp's wrench
            space (time-optimal profile only).

    Returns:
        A :class:`TimingResult`; a TOPPRA failure is a status, not an exception.

    Raises:
        InvalidInputError: wrong shapes, non-finite values, non-unit
            quaternions or fewer than two distinct waypoints.
    """
    t0 = time.perf_counter()
    opts = TimingOptions() if options is None else options
    if not isinstance(opts, TimingOptions):
        raise InvalidInputError(f"options must be a TimingOptions, got {type(opts).__name__}")
    Q = as_array(joints, (-1, 9), "joints")
    n = Q.shape[0]
    P = as_array(positions, (n, 3), "positions")
    R = as_array(quaternions, (n, 4), "quaternions")
    norms = np.linalg.norm(R, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        k = int(np.argmax(np.abs(norms - 1.0)))
        raise InvalidInputError(f"quaternions must be unit (x, y, z, w); row {k} has norm {norms[k]:.6g}")
    R = R / norms[:, None]
    H = None if hold_torques is None else as_array(hold_torques, (n, 9), "hold_torques")

    # Geometry: drop duplicates, chord-length parameter in [0, 1].
    step = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    keep = np.concatenate(([True], step > DUPLICATE_TOLERANCE))
    if keep.sum() < 2:
        raise InvalidInputError(
            f"the path needs at least two distinct waypoints (joint distance > {DUPLICATE_TOLERANCE} rad), got n={n}")
    Qk, Pk, Rk = Q[keep], P[keep], R[keep]
    length = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(Qk, axis=0), axis=1))))
    knots = length / length[-1]
    knots[-1] = 1.0
    s_all = knots[np.cumsum(keep) - 1]  # merged duplicates share the parameter of the first
    fixed_rate = fixed_rate_duration(Qk, Pk, robot, opts)

    q_spline = CubicSpline(knots, Qk, bc_type="natural")
    p_spline = CubicSpline(knots, Pk, bc_type="natural")
    hold = None if H is None else _linear(knots, H[keep])

    solved = 0  # TOPPRA grid points over every attempt

    def done(traj: Trajectory | None, status: TimingStatus, reason: str = "") -> TimingResult:
        dt = time.perf_counter() - t0
        logger.debug("time_parametrize: n=%d, status=%s, %.2f ms", n, status, 1e3 * dt)
        return TimingResult(traj, status == "ok", status, dt, fixed_rate, reason, solved)

    excess = _limit_excess(q_spline, knots, robot.lower, robot.upper)
    if opts.profile == "smooth":
        T = smooth_duration(q_spline, p_spline, robot, opts, hold)
        if not math.isfinite(T):
            return done(None, "smooth_failed", "static torque above the limit")
        traj = Trajectory(q_spline, p_spline, knots, Rk, s_all, smooth_duration=T)
    else:
        grid = make_grid(knots, opts.grid_points)
        sd, reason = solve_toppra(q_spline, knots, Qk, p_spline, grid, robot, opts, hold, wrench, Rk)
        solved = len(grid)
        if sd is None:
            sd = _reversed_toppra(knots, Qk, Pk, Rk, None if H is None else H[keep], grid, robot, opts, wrench)
            solved += len(grid)
        for points in (opts.grid_points // 2, opts.grid_points // 4):
            if sd is not None or points < 2:
                break
            # TOPPRA's two-dimensional LPs (seidel) meet nearly parallel rows on a fine grid, the three-point
            # rows of a stage nearly those of its start: a path it calls uncontrollable at 200 points may
            # solve at 100 (the three-point rows keep the limits between the grid points either way).
            grid = make_grid(knots, points)
            sd, _ = solve_toppra(q_spline, knots, Qk, p_spline, grid, robot, opts, hold, wrench, Rk)
            solved += len(grid)
            if sd is not None:
                logger.debug("TOPPRA solved the path on a grid of %d points", len(grid))
        if sd is None:
            return done(None, "toppra_failed", reason)
        traj = Trajectory(q_spline, p_spline, knots, Rk, s_all, grid=grid, sd=sd)
    if excess > JOINT_LIMIT_TOLERANCE:
        logger.info("the joint spline leaves the joint limits by %.3g rad", excess)
        return done(traj, "spline_outside_joint_limits", f"the joint spline leaves the limits by {excess:.3g} rad")
    return done(traj, "ok")


def _reversed_toppra(knots: Array, Qk: Array, Pk: Array, Rk: Array, Hk: Array | None, grid: Array,
                     robot: RobotDynamics, opts: TimingOptions, wrench: WrenchLimits | None) -> Array | None:
    """TOPPRA's path velocities on ``grid`` (N + 1,) found on the reversed path, for a path on which it failed.

    Every limit is invariant under time reversal: joint and object accelerations are unchanged, velocities
    change sign and enter the velocity bounds by their magnitude and the inverse dynamics (Coriolis and
    centrifugal terms, no friction) and the object's ``omega x I omega`` quadratically. So the reversed
    path's time-optimal profile, read backwards (``sd(s) = sd_rev(1 - s)``), is the forward path's; the
    natural splines through the reversed waypoints at ``1 - knots`` are the forward ones mirrored. TOPPRA's
    backward-forward passes are not symmetric numerically: with one joint's static torque near its bound,
    it may call one direction uncontrollable and solve the other. None when it fails both ways."""
    knots_r = 1.0 - knots[::-1]
    knots_r[0], knots_r[-1] = 0.0, 1.0
    Qr, Pr = Qk[::-1].copy(), Pk[::-1].copy()
    hold_r = None if Hk is None else _linear(knots_r, Hk[::-1].copy())
    sd, reason = solve_toppra(CubicSpline(knots_r, Qr, bc_type="natural"), knots_r, Qr,
                              CubicSpline(knots_r, Pr, bc_type="natural"), 1.0 - grid[::-1], robot, opts, hold_r,
                              wrench, Rk[::-1].copy())
    if sd is None:
        logger.debug("TOPPRA on the reversed path failed too: %s", reason)
        return None
    logger.debug("TOPPRA solved the reversed path")
    out: Array = sd[::-1].copy()
    return out


def _linear(knots: Array, values: Array) -> Callable[[Array], Array]:
    """``f(s)`` (m,) -> (m, 9): ``values`` (k, 9) at ``knots`` (k,), linear between them."""

    def f(s: Array) -> Array:
        s = np.asarray(s, dtype=float)
        return np.stack([np.interp(s, knots, values[:, j]) for j in range(values.shape[1])], axis=-1)

    return f


def fixed_rate_duration(joints: ArrayLike, positions: ArrayLike, robot: RobotDynamics | None = None,
                        options: TimingOptions | None = None) -> float:
    """Duration [s] of tracking waypoints at a fixed rate within the limits of ``options``.

    Every segment between consecutive waypoints takes the same time ``dt`` at
    constant velocity, starting and ending at rest (how the RRC 2020 system
    executed its waypoints: a fixed number of control steps each). ``dt`` is the
    smallest value for which every segment's joint velocity is within the
    velocity limit and every velocity change between segments (from and to rest
    included), spread over one segment time, keeps the joint acceleration, the
    object's acceleration (per axis) and, with ``robot`` and ``use_torque``,
    the inverse-dynamics torque within the same bounds as :func:`time_parametrize`.

    Args:
        joints: (n, 9) [rad]; positions: (n, 3) object positions [m]; n >= 2.
        robot: for the torque check (None: no torque check).
        options: :class:`TimingOptions` (default: ``TimingOptions()``).

    Returns:
        The duration [s]; ``inf`` when no segment time keeps the torques within
        bounds (gravity alone above the torque limit).

    Raises:
        InvalidInputError: wrong shapes, non-finite values or fewer than two waypoints.
    """
    opts = TimingOptions() if options is None else options
    Q = as_array(joints, (-1, 9), "joints")
    if len(Q) < 2:
        raise InvalidInputError(f"joints needs at least two waypoints, got {len(Q)}")
    P = as_array(positions, (len(Q), 3), "positions")

    def pad(X: Array) -> Array:
        """Steps of ``X`` with a zero step before and after (from and to rest)."""
        return np.vstack([np.zeros(X.shape[1]), np.diff(X, axis=0), np.zeros(X.shape[1])])

    steps, dsteps = np.diff(Q, axis=0), np.diff(pad(Q), axis=0)
    dp = np.diff(pad(P), axis=0)
    dt = max(
        float(np.abs(steps).max()) / opts.velocity_limit,
        math.sqrt(float(np.abs(dsteps).max()) / opts.acceleration_limit),
        math.sqrt(float(np.abs(dp).max()) / opts.object_acceleration_limit),
        1e-6,
    )
    if robot is not None and opts.use_torque:
        tau_max = opts.torque_bound(np.array([robot.gravity_torques(q) for q in Q]))
        vel = np.vstack([steps, np.zeros(9)])  # velocity leaving each waypoint, times dt

        def torque_ok(h: float) -> bool:
            return all(np.all(np.abs(robot.inverse_dynamics(q, v / h, a / h**2)) <= tau_max)
                       for q, v, a in zip(Q, vel, dsteps))

        if not torque_ok(dt):
            lo, hi = dt, 2.0 * dt
            for _ in range(40):  # static torques above the limit: no dt is slow enough
                if torque_ok(hi):
                    break
                lo, hi = hi, 2.0 * hi
            else:
                return math.inf
            for _ in range(30):
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if torque_ok(mid) else (mid, hi)
            dt = hi
    return (len(Q) - 1) * dt


def _limit_excess(spline: CubicSpline, knots: Array, lower: Array, upper: Array) -> float:
    """Largest excursion [rad] of the spline beyond the joint limits (0 when inside), sampled densely."""
    f = np.linspace(0.0, 1.0, _SPLINE_CHECK_SAMPLES, endpoint=False)
    s = np.append((knots[:-1, None] + np.diff(knots)[:, None] * f).ravel(), 1.0)
    q = spline(s)
    return float(max(np.max(lower - q), np.max(q - upper), 0.0))
