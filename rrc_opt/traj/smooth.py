"""The minimum-jerk time scaling of a path and its shortest duration under the timing limits.

The law ``s(t) = 10 u^3 - 15 u^4 + 6 u^5``, ``u = t / T``, takes the path
parameter from 0 to 1 starting and ending with zero path velocity and
acceleration; ``ddq`` is continuous (the jerk is bounded, with steps where the
joint spline's third derivative steps). Velocities scale with ``1 / T`` and
accelerations with ``1 / T^2``, and the inverse-dynamics torque is gravity plus
a part scaling with ``1 / T^2``, so the smallest ``T`` that keeps the limits of
:class:`~rrc_opt.traj.timing.TimingOptions` (joint speed, joint acceleration,
joint torque, object acceleration per axis; the torque bound as for TOPPRA,
:meth:`~rrc_opt.traj.timing.TimingOptions.torque_bound`) is a maximum of
closed-form bounds over ``SMOOTH_SAMPLES`` samples of ``u``. It is never faster
than TOPPRA under the same limits (``profile="smooth"``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

if TYPE_CHECKING:
    from .timing import RobotDynamics, TimingOptions

__all__ = ["min_jerk", "smooth_duration", "SMOOTH_SAMPLES"]

Array = NDArray[np.float64]

SMOOTH_SAMPLES = 1001
"""Samples of ``u`` in [0, 1] at which the limits of the smooth time scaling are evaluated."""


def min_jerk(u: ArrayLike, T: float) -> tuple[Array, Array, Array]:
    """Minimum-jerk scaling ``s(u) = 10 u^3 - 15 u^4 + 6 u^5`` at ``u = t / T`` (scalar or (m,), in [0, 1])
    for the duration ``T`` [s]: ``s``, ``sd`` [1/s], ``sdd`` [1/s^2], each shaped like ``u``."""
    u = np.asarray(u, dtype=float)
    u2 = u * u
    s = u2 * u * (10.0 - 15.0 * u + 6.0 * u2)
    sd = 30.0 * u2 * (1.0 - u) ** 2 / T
    sdd = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u) / (T * T)
    return s, sd, sdd


def smooth_duration(q_spline: CubicSpline, p_spline: CubicSpline, robot: RobotDynamics, opts: TimingOptions,
                    hold: Callable[[Array], Array] | None = None) -> float:
    """Smallest duration [s] of the minimum-jerk scaling that keeps the limits of ``opts``.

    With ``u = t / T`` the velocities scale as 1/T and the accelerations as 1/T^2;
    the inverse-dynamics torque is ``g(q) + d(q, u) / T^2`` with ``d`` the
    torque of the T = 1 motion less gravity. Each limit gives a lower bound on
    ``T`` at every sample; the largest is the duration (inf when gravity alone
    breaks a torque bound).

    Args:
        q_spline: joints q(s) (9,) [rad]; p_spline: object position p(s) (3,) [m], for s in [0, 1].
        robot: gravity and inverse dynamics (used when ``opts.use_torque``).
        opts: the limits.
        hold: optional ``hold(s)`` (m,) -> (m, 9), timing-independent joint torques [N m] added to the
            static torque (see :func:`~rrc_opt.traj.timing.time_parametrize`).
    """
    u = np.linspace(0.0, 1.0, SMOOTH_SAMPLES)
    s, sd, sdd = min_jerk(u, 1.0)
    d1, d2 = q_spline.derivative(1)(s), q_spline.derivative(2)(s)
    v = d1 * sd[:, None]
    a = d2 * (sd * sd)[:, None] + d1 * sdd[:, None]
    pa = p_spline.derivative(2)(s) * (sd * sd)[:, None] + p_spline.derivative(1)(s) * sdd[:, None]
    bounds = [float(np.abs(v).max()) / opts.velocity_limit,
              math.sqrt(float(np.abs(a).max()) / opts.acceleration_limit),
              math.sqrt(float(np.abs(pa).max()) / opts.object_acceleration_limit)]
    if opts.use_torque:
        Q = q_spline(s)
        grav = np.array([robot.gravity_torques(q) for q in Q])
        g = grav if hold is None else grav + hold(s)
        tau = opts.torque_bound(g)
        dyn = np.array([robot.inverse_dynamics(q, vi, ai) for q, vi, ai in zip(Q, v, a)]) - grav
        up, lo = tau - g, tau + g  # need dyn / T^2 <= up and -dyn / T^2 <= lo
        if np.any(up < 0.0) or np.any(lo < 0.0):
            return math.inf
        with np.errstate(divide="ignore", invalid="ignore"):
            need = np.where(dyn > 0.0, dyn / up, np.where(dyn < 0.0, -dyn / lo, 0.0))
        bounds.append(math.sqrt(float(np.nanmax(need))))
    return max(bounds + [1e-6])
