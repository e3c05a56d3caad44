"""The timed path: a joint-space path and the object's poses along it, as functions of time.

The path geometry is a function of the path parameter ``s`` in [0, 1]: joints
``q(s)`` (9,) [rad] and object positions ``p(s)`` (3,) [m] are cubic splines in
``s`` through the waypoints, and the object orientation is the slerp between
the neighbouring waypoints at the same fraction of ``s``
(:func:`rrc_opt.traj.timing.time_parametrize` builds them).

The timing is a law ``s(t)``, one of two kinds:

- on a grid of ``s`` (the TOPPRA output, :mod:`rrc_opt.traj.toppra_backend`)
  the path acceleration ``sdd`` is constant on each grid interval, so ``s(t)``
  is C1 and piecewise quadratic and ``sd^2`` is linear in ``s`` on an interval;
  ``q`` and ``dq`` are continuous, ``ddq`` is piecewise continuous and jumps at
  the grid times;
- the minimum-jerk polynomial ``s(t) = 10 u^3 - 15 u^4 + 6 u^5``, ``u = t / T``
  (:mod:`rrc_opt.traj.smooth`), with continuous ``ddq``.

Then ``dq = q'(s) sd`` and ``ddq = q''(s) sd^2 + q'(s) sdd``. Times outside
``[0, duration]`` are clamped.
"""

from __future__ import annotations

import math
from typing import TypedDict

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

from .._checks import number
from ..errors import InvalidInputError
from ..geometry import slerp
from .smooth import min_jerk

__all__ = ["Trajectory", "TrajectorySamples", "MAX_SAMPLES"]

Array = NDArray[np.float64]

MAX_SAMPLES = 10_000_000
"""Most samples of one :meth:`Trajectory.sample` (each is 35 float64 numbers, 280 bytes)."""
_SMOOTH_TABLE = 201
"""Samples of the minimum-jerk law kept as the grid of a smooth trajectory (for :meth:`Trajectory.time_at`)."""


class TrajectorySamples(TypedDict):
    """Samples of a :class:`Trajectory` (:meth:`Trajectory.sample`), m of them.

    Keys: ``t`` (m,) [s]; ``q`` [rad], ``dq`` [rad/s], ``ddq`` [rad/s^2], each (m, 9);
    ``positions`` (m, 3) [m]; ``quaternions`` (m, 4) (x, y, z, w).
    """

    t: Array
    q: Array
    dq: Array
    ddq: Array
    positions: Array
    quaternions: Array


class Trajectory:
    """A path in joint space timed on a grid of the path parameter (TOPPRA) or by the minimum-jerk law.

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
        grid: (N + 1,) grid of ``s`` (for the smooth law: samples of it at N + 1 = 201 even times);
        grid_times: (N + 1,) its times [s]; grid_velocities: (N + 1,) path velocities ``sd`` [1/s] there.
    """

    def __init__(self, joint_spline: CubicSpline, position_spline: CubicSpline, knots: Array, quaternions: Array,
                 waypoint_parameters: Array, *, grid: Array | None = None, sd: Array | None = None,
                 smooth_duration: float | None = None) -> None:
        """Build from the path splines and either a timed grid or the duration of the minimum-jerk law.

        Args:
            joint_spline: q(s), (9,) per ``s`` [rad]; position_spline: p(s), (3,) [m].
            knots: (k,) distinct waypoint parameters, increasing from 0 to 1.
            quaternions: (k, 4) unit quaternions (x, y, z, w) at the knots.
            waypoint_parameters: (n,) ``s`` of every input waypoint.
            grid: (N + 1,) increasing ``s`` grid from 0 to 1; sd: (N + 1,) path velocities [1/s] (>= 0) at it,
                positive on every interval (``sd[i] + sd[i + 1] > 0``).
            smooth_duration: instead of ``grid`` and ``sd``: ``s(t)`` is the minimum-jerk law of this
                duration [s] (> 0).

        Raises:
            InvalidInputError: neither or both of (``grid``, ``sd``) and ``smooth_duration`` given.
        """
        self._smooth: float | None = None
        if smooth_duration is not None:
            if grid is not None or sd is not None:
                raise InvalidInputError("Trajectory takes either grid and sd or smooth_duration, not both")
            self._smooth = float(smooth_duration)
            t = np.linspace(0.0, self._smooth, _SMOOTH_TABLE)
            grid, sd, _ = min_jerk(t / self._smooth, self._smooth)
        elif grid is None or sd is None:
            raise InvalidInputError("Trajectory needs grid and sd, or smooth_duration")
        self._q = joint_spline
        self._dq = joint_spline.derivative(1)
        self._ddq = joint_spline.derivative(2)
        self._p = position_spline
        self._knots = knots
        self._quat = quaternions
        self.grid: Array = grid
        self.grid_velocities: Array = sd
        ds = np.diff(grid)
        with np.errstate(divide="ignore", invalid="ignore"):
            self._u = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * ds)  # constant sdd per interval [1/s^2]
        if self._smooth is None:
            self.grid_times: Array = np.concatenate(([0.0], np.cumsum(2.0 * ds / (sd[:-1] + sd[1:]))))
        else:
            self.grid_times = t
        self.duration = float(self.grid_times[-1])
        self.waypoint_parameters = waypoint_parameters
        self.waypoint_times = self.time_at(waypoint_parameters)

    def retimed(self, duration: float) -> Trajectory:
        """The same path on the minimum-jerk law of ``duration`` [s] (> 0): rest to rest, ``ddq`` continuous.
        For motions of a chosen length (the limits of the original timing are not checked)."""
        d = number(duration, "duration [s]", strict=True)
        return Trajectory(self._q, self._p, self._knots, self._quat, self.waypoint_parameters, smooth_duration=d)

    # ---------------------------------------------------------------- path parameter
    def path_state(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """Path parameter ``s``, ``sd`` [1/s], ``sdd`` [1/s^2] at times ``t`` (scalar or (m,)) [s]."""
        tc = np.clip(_scalar_or_vector(t, "t [s]"), 0.0, self.duration)
        if self._smooth is not None:
            return min_jerk(tc / self._smooth, self._smooth)
        i = np.clip(np.searchsorted(self.grid_times, tc, side="right") - 1, 0, len(self._u) - 1)
        tau = tc - self.grid_times[i]
        sd0, u = self.grid_velocities[i], self._u[i]
        s = np.clip(self.grid[i] + sd0 * tau + 0.5 * u * tau * tau, self.grid[i], self.grid[i + 1])
        return s, np.maximum(sd0 + u * tau, 0.0), u

    def time_at(self, s: ArrayLike) -> Array:
        """Times [s] at which the path parameter reaches ``s`` (scalar or (m,), clamped to [0, 1])."""
        sc = np.clip(_scalar_or_vector(s, "s"), self.grid[0], self.grid[-1])
        if self._smooth is not None:  # invert the monotone polynomial: table, then Newton steps
            u: Array = np.interp(sc, self.grid, self.grid_times / self._smooth)
            for _ in range(4):
                v, dv, _ = min_jerk(u, 1.0)
                u = np.clip(u - np.where(dv > 1e-9, (v - sc) / np.maximum(dv, 1e-9), 0.0), 0.0, 1.0)
            return u * self._smooth
        i = np.clip(np.searchsorted(self.grid, sc, side="right") - 1, 0, len(self._u) - 1)
        d = sc - self.grid[i]
        f = d / (self.grid[i + 1] - self.grid[i])
        sd0, sd_next = self.grid_velocities[i], self.grid_velocities[i + 1]
        sd1 = np.sqrt((1.0 - f) * sd0 * sd0 + f * sd_next * sd_next)  # sd^2 is linear in s; exact at the ends
        denom = sd0 + sd1
        times: Array = self.grid_times[i] + np.where(d > 0.0, 2.0 * d / np.where(denom > 0.0, denom, 1.0), 0.0)
        return times

    # ---------------------------------------------------------------- joints
    def q(self, t: ArrayLike) -> Array:
        """Joint positions [rad], (9,) for a scalar ``t`` or (m, 9) for (m,) times [s]."""
        q: Array = self._q(self.path_state(t)[0])
        return q

    def dq(self, t: ArrayLike) -> Array:
        """Joint velocities [rad/s] ``q'(s) sd``, (9,) or (m, 9)."""
        s, sd, _ = self.path_state(t)
        dq: Array = self._dq(s) * sd[..., None]
        return dq

    def ddq(self, t: ArrayLike) -> Array:
        """Joint accelerations [rad/s^2] ``q''(s) sd^2 + q'(s) sdd``, (9,) or (m, 9)."""
        s, sd, u = self.path_state(t)
        ddq: Array = self._ddq(s) * (sd * sd)[..., None] + self._dq(s) * u[..., None]
        return ddq

    # ---------------------------------------------------------------- object
    def object_pose(self, t: ArrayLike) -> tuple[Array, Array]:
        """Object pose at ``t``: positions [m] (3,) or (m, 3), quaternions (x, y, z, w) (4,) or (m, 4).

        The position is the cubic spline p(s) through the waypoint positions
        (the curve whose acceleration is bounded); the orientation is the slerp
        between the neighbouring waypoints at the same fraction of ``s``.
        """
        s = self.path_state(t)[0]
        k = np.clip(np.searchsorted(self._knots, s, side="right") - 1, 0, len(self._knots) - 2)
        f = (s - self._knots[k]) / (self._knots[k + 1] - self._knots[k])
        positions: Array = self._p(s)
        return positions, slerp(self._quat[k], self._quat[k + 1], f)

    def sample(self, rate: float = 1000.0) -> TrajectorySamples:
        """Samples at ``rate`` [Hz] from 0, plus the end point.

        Returns ``t`` (m,) [s], ``q``, ``dq``, ``ddq`` (m, 9), ``positions`` (m, 3),
        ``quaternions`` (m, 4) (a :class:`TrajectorySamples` dict). The last
        interval is shorter than ``1 / rate`` unless the duration is a multiple of it.

        Raises:
            InvalidInputError: ``rate`` not a finite number > 0, or so high that the samples would be more
                than :data:`MAX_SAMPLES`.
        """
        rate = number(rate, "rate [Hz]", strict=True)
        if self.duration * rate >= MAX_SAMPLES:
            raise InvalidInputError(f"rate {rate!r} Hz gives more than {MAX_SAMPLES} samples over "
                                    f"{self.duration:.4g} s; at most {MAX_SAMPLES / max(self.duration, 1e-9):.4g} Hz")
        dt = 1.0 / rate
        t: Array = np.arange(int(math.floor(self.duration / dt + 1e-9)) + 1, dtype=np.float64) * dt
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

    def __repr__(self) -> str:
        return (f"Trajectory(duration={self.duration:.4g} s, grid={len(self.grid)}, "
                f"waypoints={len(self.waypoint_times)})")


def _scalar_or_vector(value: ArrayLike, name: str) -> Array:
    """``value`` as a float64 scalar (a 0-d array) or (m,) array, without NaN (infinities are clamped like any
    value outside the range); :class:`InvalidInputError` naming ``name`` otherwise."""
    try:
        arr = np.asarray(value)
        ok = arr.dtype.kind in "fiu" and arr.ndim <= 1
    except (TypeError, ValueError):  # a ragged sequence
        ok = False
    if not ok or np.isnan(arr).any():
        raise InvalidInputError(f"{name} must be a number or an (m,) array of numbers, not NaN, got {value!r}")
    out: Array = arr.astype(np.float64, copy=False)
    return out
