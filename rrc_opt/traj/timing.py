"""Time parametrisation of a joint-space path with TOPPRA.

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

Timing. TOPPRA (``seidel`` solver, rest to rest) on a grid of about
``grid_points`` values of ``s`` (every knot, each knot interval split evenly)
under, for every joint ``j``:

- ``|dq_j| <= velocity_limit``,
- ``|ddq_j| <= acceleration_limit``,
- ``|tau_j| <= 0.396 - torque_margin`` with ``tau`` from Pinocchio inverse
  dynamics (gravity included, no friction); where gravity alone needs more
  than that along the path (stretched fingers: up to 0.37 N m), the bound of
  that joint is raised to its largest static torque on the path plus 5 mN m,
  never above 0.396 N m (no timing can lower a static torque),
- per axis of the object position ``p(s)``:
  ``|p'(s) sdd + p''(s) sd^2| <= object_acceleration_limit``.

The velocity bound holds at the grid points. The acceleration, torque and
object constraints hold at both ends and at the middle of every grid interval
with that interval's constant path acceleration, which is exactly how the
output trajectory moves (piecewise-constant ``sdd``, so ``sd^2`` is linear in
``s`` on an interval). TOPPRA's own interpolation scheme uses the two ends
only; with it, sharp bends of the spline (``q''`` changing by half within an
interval) overshot the limits by up to 2.5 % between grid points at 200
points, the midpoint row brings that under 1 % (checked on 1 kHz samples by
the tests) for about 40 % more solve time. The spline's knots are grid points
because ``|q''|`` peaks there. ``ddq`` is piecewise continuous: it jumps at the
grid times; ``q`` and ``dq`` are continuous.

Smooth profile (``profile="smooth"``). The minimum-jerk time scaling
``s(t) = 10 u^3 - 15 u^4 + 6 u^5``, ``u = t / T``, starts and ends with zero
path velocity and acceleration, and ``ddq`` is continuous (the jerk is bounded,
with steps where the spline's third derivative steps). Velocities scale with
``1 / T`` and accelerations with ``1 / T^2``, and the torque is gravity plus a
part scaling with ``1 / T^2``, so the smallest ``T`` that keeps every limit
above is a maximum of closed-form bounds over 1001 samples of ``u``. It is
never faster than TOPPRA under the same limits.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.interpolate import CubicSpline

from .._checks import as_array
from ..errors import InvalidInputError
from ..geometry import slerp
from ..model.trifinger import TORQUE_LIMIT, VELOCITY_LIMIT

__all__ = [
    "TimingOptions",
    "Trajectory",
    "TimingResult",
    "time_parametrize",
    "fixed_rate_duration",
    "PROFILES",
    "DUPLICATE_TOLERANCE",
    "JOINT_LIMIT_TOLERANCE",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

DUPLICATE_TOLERANCE = 1e-6
"""Consecutive waypoints closer than this in joint space [rad] are merged."""
JOINT_LIMIT_TOLERANCE = 1e-3
"""Largest excursion [rad] of the joint spline beyond the joint limits accepted as ok."""
PROFILES = ("time_optimal", "smooth")
"""Time-scaling laws of :class:`TimingOptions`."""
_SMOOTH_SAMPLES = 1001
"""Samples of the smooth time scaling at which its limits are evaluated."""
_SPLINE_CHECK_SAMPLES = 16
"""Samples per waypoint interval when checking the spline against the joint limits."""


@dataclass(frozen=True)
class TimingOptions:
    """Options of :func:`time_parametrize` (validated when built).

    Attributes:
        velocity_limit: joint speed bound [rad/s], at most the robot's 10 rad/s.
        acceleration_limit: joint acceleration bound [rad/s^2].
        torque_margin: torque kept free for the PD and force terms [N m]; the
            constraint is ``|tau| <= 0.396 - torque_margin``.
        object_acceleration_limit: bound on each axis of the object's linear
            acceleration [m/s^2], so the grasp holds.
        grid_points: about how many TOPPRA grid points along the path (>= 2);
            every waypoint is one, so a path with more waypoints gets more.
        use_torque: whether to add the joint-torque constraint.
        profile: ``"time_optimal"`` (TOPPRA) or ``"smooth"``: the minimum-jerk
            time scaling ``s = 10 u^3 - 15 u^4 + 6 u^5``, ``u = t / T``, with the
            smallest ``T`` that keeps the same limits (closed form, see
            :func:`time_parametrize`); slower, with continuous accelerations.
    """

    velocity_limit: float = 3.0
    acceleration_limit: float = 30.0
    torque_margin: float = 0.1
    object_acceleration_limit: float = 2.0
    grid_points: int = 200
    use_torque: bool = True
    profile: str = "time_optimal"

    def __post_init__(self):
        for name in ("velocity_limit", "acceleration_limit", "torque_margin", "object_acceleration_limit"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v) or v <= 0:
                raise InvalidInputError(f"TimingOptions.{name} must be finite and > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        vmax = float(VELOCITY_LIMIT.min())
        if self.velocity_limit > vmax:
            raise InvalidInputError(f"TimingOptions.velocity_limit must be <= {vmax} rad/s (the robot's limit), got {self.velocity_limit!r}")
        tmax = float(TORQUE_LIMIT.min())
        if self.torque_margin >= tmax:
            raise InvalidInputError(f"TimingOptions.torque_margin must be in (0, {tmax}) N m, got {self.torque_margin!r}")
        g = self.grid_points
        if isinstance(g, bool) or not isinstance(g, (int, np.integer)) or g < 2:
            raise InvalidInputError(f"TimingOptions.grid_points must be an integer >= 2, got {g!r}")
        object.__setattr__(self, "grid_points", int(g))
        if not isinstance(self.use_torque, (bool, np.bool_)):
            raise InvalidInputError(f"TimingOptions.use_torque must be a bool, got {self.use_torque!r}")
        object.__setattr__(self, "use_torque", bool(self.use_torque))
        if self.profile not in PROFILES:
            raise InvalidInputError(f"TimingOptions.profile must be one of {PROFILES}, got {self.profile!r}")


class Trajectory:
    """A path in joint space timed by TOPPRA (or by the smooth profile).

    The path parameter moves with constant acceleration on each grid interval
    (TOPPRA's model): ``s(t)`` is C1 and piecewise quadratic, so ``q`` and
    ``dq`` are continuous and ``ddq`` jumps at the grid times. With the smooth
    profile ``s(t)`` is the minimum-jerk polynomial and ``ddq`` is continuous.
    Times outside ``[0, duration]`` are clamped.

    Attributes:
        duration: total time [s].
        waypoint_times: (n,) time [s] at which each input waypoint is passed
            (merged duplicates share a time).
        waypoint_parameters: (n,) path parameter ``s`` in [0, 1] of each input waypoint.
        grid: (N + 1,) TOPPRA grid of ``s``; grid_times: (N + 1,) its times [s];
        grid_velocities: (N + 1,) path velocities ``sd`` [1/s] at the grid.
    """

    def __init__(self, joint_spline: CubicSpline, position_spline: CubicSpline, knots: np.ndarray,
                 quaternions: np.ndarray, grid: np.ndarray, sd: np.ndarray, waypoint_parameters: np.ndarray,
                 smooth_duration: float | None = None):
        """Build from the path splines and TOPPRA's output, or with the smooth time scaling.

        Args:
            joint_spline: q(s), (9,) per ``s`` [rad]; position_spline: p(s), (3,) [m].
            knots: (k,) distinct waypoint parameters, increasing from 0 to 1.
            quaternions: (k, 4) unit quaternions (x, y, z, w) at the knots.
            grid: (N + 1,) increasing ``s`` grid; sd: (N + 1,) path velocities [1/s] (>= 0).
            waypoint_parameters: (n,) ``s`` of every input waypoint.
            smooth_duration: when given, ``s(t)`` is the minimum-jerk scaling of this duration [s]
                (``grid`` and ``sd`` are then ignored and replaced by samples of it).
        """
        self._smooth = None if smooth_duration is None else float(smooth_duration)
        if self._smooth is not None:
            t = np.linspace(0.0, self._smooth, 201)
            grid, sd, _ = _min_jerk(t / self._smooth, self._smooth)
        self._q = joint_spline
        self._dq = joint_spline.derivative(1)
        self._ddq = joint_spline.derivative(2)
        self._p = position_spline
        self._knots = knots
        self._quat = quaternions
        self.grid = grid
        self.grid_velocities = sd
        ds = np.diff(grid)
        with np.errstate(divide="ignore", invalid="ignore"):
            self._u = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * ds)  # constant sdd per interval [1/s^2]
        if self._smooth is None:
            self.grid_times = np.concatenate(([0.0], np.cumsum(2.0 * ds / (sd[:-1] + sd[1:]))))
        else:
            self.grid_times = t
        self.duration = float(self.grid_times[-1])
        self.waypoint_parameters = waypoint_parameters
        self.waypoint_times = self.time_at(waypoint_parameters)

    # ---------------------------------------------------------------- path parameter
    def path_state(self, t):
        """Path parameter ``s``, ``sd`` [1/s], ``sdd`` [1/s^2] at times ``t`` (scalar or (m,)) [s]."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        if self._smooth is not None:
            return _min_jerk(t / self._smooth, self._smooth)
        i = np.clip(np.searchsorted(self.grid_times, t, side="right") - 1, 0, len(self._u) - 1)
        tau = t - self.grid_times[i]
        sd0, u = self.grid_velocities[i], self._u[i]
        s = np.clip(self.grid[i] + sd0 * tau + 0.5 * u * tau * tau, self.grid[i], self.grid[i + 1])
        return s, np.maximum(sd0 + u * tau, 0.0), u

    def time_at(self, s):
        """Times [s] at which the path parameter reaches ``s`` (scalar or (m,), clamped to [0, 1])."""
        s = np.clip(np.asarray(s, dtype=float), self.grid[0], self.grid[-1])
        if self._smooth is not None:  # invert the monotone polynomial: table, then Newton steps
            u = np.interp(s, self.grid, self.grid_times / self._smooth)
            for _ in range(4):
                v, dv, _ = _min_jerk(u, 1.0)
                u = np.clip(u - np.where(dv > 1e-9, (v - s) / np.maximum(dv, 1e-9), 0.0), 0.0, 1.0)
            return u * self._smooth
        i = np.clip(np.searchsorted(self.grid, s, side="right") - 1, 0, len(self._u) - 1)
        d = s - self.grid[i]
        f = d / (self.grid[i + 1] - self.grid[i])
        sd0, sd_next = self.grid_velocities[i], self.grid_velocities[i + 1]
        sd1 = np.sqrt((1.0 - f) * sd0 * sd0 + f * sd_next * sd_next)  # sd^2 is linear in s; exact at the ends
        denom = sd0 + sd1
        return self.grid_times[i] + np.where(d > 0.0, 2.0 * d / np.where(denom > 0.0, denom, 1.0), 0.0)

    # ---------------------------------------------------------------- joints
    def q(self, t) -> np.ndarray:
        """Joint positions [rad], (9,) for a scalar ``t`` or (m, 9) for (m,) times [s]."""
        return self._q(self.path_state(t)[0])

    def dq(self, t) -> np.ndarray:
        """Joint velocities [rad/s] ``q'(s) sd``, (9,) or (m, 9)."""
        s, sd, _ = self.path_state(t)
        return self._dq(s) * sd[..., None]

    def ddq(self, t) -> np.ndarray:
        """Joint accelerations [rad/s^2] ``q''(s) sd^2 + q'(s) sdd``, (9,) or (m, 9)."""
        s, sd, u = self.path_state(t)
        return self._ddq(s) * (sd * sd)[..., None] + self._dq(s) * u[..., None]

    # ---------------------------------------------------------------- object
    def object_pose(self, t):
        """Object pose at ``t``: positions [m] (3,) or (m, 3), quaternions (x, y, z, w) (4,) or (m, 4).

        The position is the cubic spline p(s) through the waypoint positions
        (the curve whose acceleration is bounded); the orientation is the slerp
        between the neighbouring waypoints at the same fraction of ``s``.
        """
        s = self.path_state(t)[0]
        k = np.clip(np.searchsorted(self._knots, s, side="right") - 1, 0, len(self._knots) - 2)
        f = (s - self._knots[k]) / (self._knots[k + 1] - self._knots[k])
        return self._p(s), slerp(self._quat[k], self._quat[k + 1], f)

    def sample(self, rate: float = 1000.0) -> dict:
        """Samples at ``rate`` [Hz] from 0, plus the end point.

        Returns a dict of ``t`` (m,) [s], ``q``, ``dq``, ``ddq`` (m, 9),
        ``positions`` (m, 3), ``quaternions`` (m, 4). The last interval is
        shorter than ``1 / rate`` unless the duration is a multiple of it.
        """
        if isinstance(rate, bool) or not isinstance(rate, (int, float, np.integer, np.floating)) or not math.isfinite(rate) or rate <= 0:
            raise InvalidInputError(f"rate must be finite and > 0 [Hz], got {rate!r}")
        dt = 1.0 / float(rate)
        t = np.arange(int(math.floor(self.duration / dt + 1e-9)) + 1) * dt
        if self.duration - t[-1] > 1e-9 * max(1.0, self.duration):
            t = np.append(t, self.duration)
        else:
            t[-1] = self.duration
        s, sd, u = self.path_state(t)
        dqs = self._dq(s)
        positions, quaternions = self.object_pose(t)
        return {
            "t": t,
            "q": self._q(s),
            "dq": dqs * sd[:, None],
            "ddq": self._ddq(s) * (sd * sd)[:, None] + dqs * u[:, None],
            "positions": positions,
            "quaternions": quaternions,
        }

    def __repr__(self):
        return f"Trajectory(duration={self.duration:.4g} s, grid={len(self.grid)}, waypoints={len(self.waypoint_times)})"


@dataclass(frozen=True)
class TimingResult:
    """Outcome of :func:`time_parametrize`.

    Attributes:
        trajectory: the timed path, or None when TOPPRA failed. It is also
            given when ``ok`` is False because the spline leaves the joint
            limits (for inspection; do not execute it).
        ok: True when the trajectory is valid.
        status: ``"ok"``, ``"spline_outside_joint_limits"`` (by more than
            :data:`JOINT_LIMIT_TOLERANCE`) or ``"toppra_failed: <reason>"``.
        solve_time: wall time of the call [s].
        fixed_rate_duration: duration [s] of tracking the same waypoints at a
            fixed rate within the same velocity and acceleration limits
            (:func:`fixed_rate_duration`), the baseline TOPPRA is compared with.
    """

    trajectory: Trajectory | None
    ok: bool
    status: str
    solve_time: float
    fixed_rate_duration: float


def time_parametrize(joints, positions, quaternions, robot, options: TimingOptions | None = None) -> TimingResult:
    """Time-optimal rest-to-rest timing of a waypoint path (see the module docstring).

    Args:
        joints: (n, 9) joint positions [rad] at the waypoints, n >= 2.
        positions: (n, 3) object positions [m] at the waypoints.
        quaternions: (n, 4) unit object quaternions (x, y, z, w) (renormalised).
        robot: a :class:`~rrc_opt.model.trifinger.TriFinger` (joint limits, inverse dynamics).
        options: :class:`TimingOptions` (default: ``TimingOptions()``).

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

    # Geometry: drop duplicates, chord-length parameter in [0, 1].
    step = np.linalg.norm(np.diff(Q, axis=0), axis=1)
    keep = np.concatenate(([True], step > DUPLICATE_TOLERANCE))
    if keep.sum() < 2:
        raise InvalidInputError(f"the path needs at least two distinct waypoints (joint distance > {DUPLICATE_TOLERANCE} rad), got n={n}")
    Qk, Pk, Rk = Q[keep], P[keep], R[keep]
    length = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(Qk, axis=0), axis=1))))
    knots = length / length[-1]
    knots[-1] = 1.0
    s_all = knots[np.cumsum(keep) - 1]  # merged duplicates share the parameter of the first
    fixed_rate = fixed_rate_duration(Qk, Pk, robot, opts)

    q_spline = CubicSpline(knots, Qk, bc_type="natural")
    p_spline = CubicSpline(knots, Pk, bc_type="natural")

    def done(traj, ok, status):
        dt = time.perf_counter() - t0
        logger.debug("time_parametrize: n=%d, status=%s, %.2f ms", n, status, 1e3 * dt)
        return TimingResult(traj, ok, status, dt, fixed_rate)

    excess = _limit_excess(q_spline, knots, robot.lower, robot.upper)
    grid = _make_grid(knots, opts.grid_points)
    if opts.profile == "smooth":
        T = _smooth_duration(q_spline, p_spline, robot, opts)
        if not math.isfinite(T):
            return done(None, False, "smooth_failed: static torque above the limit")
        traj = Trajectory(q_spline, p_spline, knots, Rk, grid, grid, s_all, smooth_duration=T)
    else:
        sd, reason = _solve_toppra(q_spline, knots, Qk, p_spline, grid, robot, opts)
        if sd is None:
            return done(None, False, f"toppra_failed: {reason}")
        traj = Trajectory(q_spline, p_spline, knots, Rk, grid, sd, s_all)
    if excess > JOINT_LIMIT_TOLERANCE:
        logger.info("the joint spline leaves the joint limits by %.3g rad", excess)
        return done(traj, False, "spline_outside_joint_limits")
    return done(traj, True, "ok")


def fixed_rate_duration(joints, positions, robot=None, options: TimingOptions | None = None) -> float:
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
    """
    opts = TimingOptions() if options is None else options
    Q = as_array(joints, (-1, 9), "joints")
    if len(Q) < 2:
        raise InvalidInputError(f"joints needs at least two waypoints, got {len(Q)}")
    P = as_array(positions, (len(Q), 3), "positions")
    pad = lambda X: np.vstack([np.zeros(X.shape[1]), np.diff(X, axis=0), np.zeros(X.shape[1])])  # noqa: E731
    steps, dsteps = np.diff(Q, axis=0), np.diff(pad(Q), axis=0)
    dp = np.diff(pad(P), axis=0)
    dt = max(
        float(np.abs(steps).max()) / opts.velocity_limit,
        math.sqrt(float(np.abs(dsteps).max()) / opts.acceleration_limit),
        math.sqrt(float(np.abs(dp).max()) / opts.object_acceleration_limit),
        1e-6,
    )
    if robot is not None and opts.use_torque:
        limit = float(TORQUE_LIMIT.min())
        static = np.abs(np.array([robot.gravity_torques(q) for q in Q])).max(axis=0)
        tau_max = np.minimum(np.maximum(limit - opts.torque_margin, static + 0.005), limit)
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


# ---------------------------------------------------------------------- helpers
def _min_jerk(u, T: float):
    """Minimum-jerk scaling ``s(u) = 10 u^3 - 15 u^4 + 6 u^5`` at ``u = t / T``: s, sd [1/s], sdd [1/s^2]."""
    u = np.asarray(u, dtype=float)
    u2 = u * u
    s = u2 * u * (10.0 - 15.0 * u + 6.0 * u2)
    sd = 30.0 * u2 * (1.0 - u) ** 2 / T
    sdd = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (T * T)
    return s, sd, sdd


def _torque_bound(G: np.ndarray, opts: TimingOptions) -> np.ndarray:
    """Per-joint torque bound [N m]: 0.396 - margin, raised to the largest static torque in the gravity
    torques ``G`` (m, 9) along the path + 5 mN m, never above 0.396."""
    limit = float(TORQUE_LIMIT.min())
    return np.minimum(np.maximum(limit - opts.torque_margin, np.abs(G).max(axis=0) + 0.005), limit)


def _smooth_duration(q_spline, p_spline, robot, opts: TimingOptions) -> float:
    """Smallest duration [s] of the minimum-jerk scaling that keeps the limits of ``opts``.

    With ``u = t / T`` the velocities scale as 1/T and the accelerations as 1/T^2;
    the inverse-dynamics torque is ``g(q) + d(q, u) / T^2`` with ``d`` the
    torque of the T = 1 motion less gravity. Each limit gives a lower bound on
    ``T`` at every sample; the largest is the duration (inf when gravity alone
    breaks a torque bound).
    """
    u = np.linspace(0.0, 1.0, _SMOOTH_SAMPLES)
    s, sd, sdd = _min_jerk(u, 1.0)
    d1, d2 = q_spline.derivative(1)(s), q_spline.derivative(2)(s)
    v = d1 * sd[:, None]
    a = d2 * (sd * sd)[:, None] + d1 * sdd[:, None]
    pa = p_spline.derivative(2)(s) * (sd * sd)[:, None] + p_spline.derivative(1)(s) * sdd[:, None]
    bounds = [float(np.abs(v).max()) / opts.velocity_limit,
              math.sqrt(float(np.abs(a).max()) / opts.acceleration_limit),
              math.sqrt(float(np.abs(pa).max()) / opts.object_acceleration_limit)]
    if opts.use_torque:
        Q = q_spline(s)
        g = np.array([robot.gravity_torques(q) for q in Q])
        tau = _torque_bound(g, opts)
        dyn = np.array([robot.inverse_dynamics(q, vi, ai) for q, vi, ai in zip(Q, v, a)]) - g
        up, lo = tau - g, tau + g  # need dyn / T^2 <= up and -dyn / T^2 <= lo
        if np.any(up < 0.0) or np.any(lo < 0.0):
            return math.inf
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(dyn > 0.0, dyn / up, np.where(dyn < 0.0, -dyn / lo, 0.0))
        bounds.append(math.sqrt(float(np.nanmax(need))))
    return max(bounds + [1e-6])


def _make_grid(knots: np.ndarray, grid_points: int) -> np.ndarray:
    """TOPPRA grid of about ``grid_points`` values of ``s``: every knot, each knot interval split evenly.

    Interval ``i`` of length ``d_i`` gets ``max(1, round(d_i (grid_points - 1)))``
    pieces. The knots are where the spline's third derivative jumps and
    ``|q''|`` peaks, so they must be grid points.
    """
    pieces = np.maximum(1, np.rint(np.diff(knots) * (grid_points - 1)).astype(int))
    first = np.repeat(np.cumsum(pieces) - pieces, pieces)  # index of each piece's interval start
    frac = (np.arange(first.size) - first) / np.repeat(pieces, pieces)
    return np.append(np.repeat(knots[:-1], pieces) + frac * np.repeat(np.diff(knots), pieces), 1.0)


def _limit_excess(spline: CubicSpline, knots: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Largest excursion [rad] of the spline beyond the joint limits (0 when inside), sampled densely."""
    f = np.linspace(0.0, 1.0, _SPLINE_CHECK_SAMPLES, endpoint=False)
    s = np.append((knots[:-1, None] + np.diff(knots)[:, None] * f).ravel(), 1.0)
    q = spline(s)
    return float(max(np.max(lower - q), np.max(q - upper), 0.0))


def _solve_toppra(q_spline, knots, Qk, p_spline, grid, robot, opts: TimingOptions):
    """Run TOPPRA; return ``(sd (N + 1,), None)`` or ``(None, reason)``."""
    ta, algo, constraint = _toppra()
    path = ta.SplineInterpolator(knots, Qk, bc_type="natural")
    colloc = constraint.DiscretizationType.Collocation
    second_order = [
        constraint.JointAccelerationConstraint(np.full(9, opts.acceleration_limit), discretization_scheme=colloc),
        _object_constraint_class()(p_spline, opts.object_acceleration_limit),
    ]
    if opts.use_torque:
        tau = _torque_bound(np.array([robot.gravity_torques(q) for q in q_spline(grid)]), opts)
        second_order.append(
            constraint.JointTorqueConstraint(
                lambda q, v, a: robot.inverse_dynamics(q, v, a),
                np.stack([-tau, tau], axis=1),
                np.zeros(9),
                discretization_scheme=colloc,
            )
        )
    three_point = _three_point_class()
    constraints = [constraint.JointVelocityConstraint(np.full(9, opts.velocity_limit))]
    constraints += [three_point(c) for c in second_order]
    try:
        instance = algo.TOPPRA(constraints, path, gridpoints=grid, solver_wrapper="seidel")
        _, sd, _ = instance.compute_parameterization(0.0, 0.0)
        code = instance.problem_data.return_code
    except (ValueError, ArithmeticError, RuntimeError, ta.exceptions.ToppraError) as exc:  # numerical failures
        logger.info("TOPPRA raised %r", exc)
        return None, f"{type(exc).__name__}: {exc}"
    if code != algo.ParameterizationReturnCode.Ok or sd is None or not np.all(np.isfinite(sd)):
        logger.info("TOPPRA failed: %s", code)
        return None, getattr(code, "name", str(code))
    sd = np.maximum(np.asarray(sd, dtype=float), 0.0)
    if np.any(sd[:-1] + sd[1:] <= 1e-12):
        return None, "zero path velocity inside the path"
    return sd, None


@lru_cache(maxsize=1)
def _toppra():
    """Import toppra lazily (it imports matplotlib, ~1 s)."""
    import toppra
    import toppra.algorithm
    import toppra.constraint

    return toppra, toppra.algorithm, toppra.constraint


@lru_cache(maxsize=1)
def _object_constraint_class():
    """The TOPPRA constraint ``|p'(s) u + p''(s) x| <= a_max`` per axis (class built on first use)."""
    _, _, constraint = _toppra()

    class ObjectAccelerationConstraint(constraint.LinearConstraint):
        """Canonical linear constraint on the object's linear acceleration (collocation; see ThreePointConstraint).

        With ``u = sdd`` and ``x = sd^2``: ``a = p'(s)``, ``b = p''(s)``, ``c = 0``,
        ``F = [I; -I]``, ``g = a_max`` (3 axes, 6 rows).
        """

        def __init__(self, position_spline: CubicSpline, a_max: float):
            super().__init__()
            self._dp = position_spline.derivative(1)
            self._ddp = position_spline.derivative(2)
            self.dof = 3
            self.identical = True
            self._F = np.vstack((np.eye(3), -np.eye(3)))
            self._g = np.full(6, float(a_max))
            self._format_string = f"    Object acceleration limit: {a_max} m/s^2 per axis\n"

        def compute_constraint_params(self, path, gridpoints):
            a, b = self._dp(gridpoints), self._ddp(gridpoints)
            return a, b, np.zeros_like(a), self._F, self._g, None, None

    return ObjectAccelerationConstraint


@lru_cache(maxsize=1)
def _three_point_class():
    """Wrapper enforcing a collocation constraint at both ends and the middle of every grid interval."""
    _, _, constraint = _toppra()

    class ThreePointConstraint(constraint.LinearConstraint):
        """Canonical linear constraint ``a(s) u + b(s) x + c(s) = v, F v <= g`` on stage ``i``
        at ``s_i``, ``(s_i + s_{i+1}) / 2`` and ``s_{i+1}``.

        On stage ``i`` the path acceleration ``u`` is constant, so ``x`` at a
        distance ``d`` past ``s_i`` is ``x + 2 d u``: the constraint there is
        ``(a + 2 d b) u + b x + c``, linear in ``(u, x)``. TOPPRA's
        interpolation scheme uses the two ends; the midpoint cuts the
        overshoot between grid points. ``base`` must be pointwise in ``s``
        (its parameters at any ``s`` array), with identical ``F``, ``g``.
        """

        def __init__(self, base):
            super().__init__()
            base.set_discretization_type(constraint.DiscretizationType.Collocation)
            self.base = base
            self.dof = base.get_dof()
            self.identical = True
            self._format_string = "    Three-point version of:\n" + base._format_string

        def compute_constraint_params(self, path, gridpoints):
            a, b, c, F, g, _, _ = self.base.compute_constraint_params(path, gridpoints)
            mid = 0.5 * (gridpoints[:-1] + gridpoints[1:])
            am, bm, cm, _, _, _, _ = self.base.compute_constraint_params(path, mid)
            d = np.diff(gridpoints)[:, None]
            m = a.shape[1]
            A, B, C = (np.tile(v, (1, 3)) for v in (a, b, c))  # last stage: its own point only
            A[:-1, m : 2 * m], B[:-1, m : 2 * m], C[:-1, m : 2 * m] = am + d * bm, bm, cm
            A[:-1, 2 * m :], B[:-1, 2 * m :], C[:-1, 2 * m :] = a[1:] + 2.0 * d * b[1:], b[1:], c[1:]
            k = F.shape[0]
            F3 = np.zeros((3 * k, 3 * m))
            for j in range(3):
                F3[j * k : (j + 1) * k, j * m : (j + 1) * m] = F
            return A, B, C, F3, np.tile(g, 3), None, None

    return ThreePointConstraint
