"""Time-optimal timing of a spline path with TOPPRA, and the constraints it is solved under.

TOPPRA (``seidel`` solver, rest to rest) runs on a grid of about
``grid_points`` values of ``s`` (:func:`make_grid`: every knot, each knot
interval split evenly) under, for every joint ``j``:

- ``|dq_j| <= velocity_limit``,
- ``|ddq_j| <= acceleration_limit``,
- ``|tau_j| <= 0.396 - torque_margin`` with ``tau`` from the robot's inverse
  dynamics (gravity included, no friction); where gravity alone needs more
  than that along the path (stretched fingers: up to 0.37 N m), the bound of
  that joint is raised to its largest static torque on the path plus 5 mN m,
  never above 0.396 N m (no timing can lower a static torque;
  :meth:`~rrc_opt.traj.timing.TimingOptions.torque_bound`),
- per axis of the object position ``p(s)``:
  ``|p'(s) sdd + p''(s) sd^2| <= object_acceleration_limit``;
- where ``object_angular_acceleration_limit`` is set, per axis of the object's
  body frame, ``|w(s) sdd| <= object_angular_acceleration_limit`` with ``w(s)``
  the rotation per unit ``s`` of the slerp segment ``s`` lies on (constant on it).

The velocity bound holds at the grid points. The acceleration, torque and
object constraints hold at both ends and at the middle of every grid interval
with that interval's constant path acceleration (``ThreePointConstraint``),
which is exactly how the output trajectory moves (piecewise-constant ``sdd``,
so ``sd^2`` is linear in ``s`` on an interval). TOPPRA's own interpolation
scheme uses the two ends only; with it, sharp bends of the spline (``q''``
changing by half within an interval) overshot the limits by up to 2.5 %
between grid points at 200 points, the midpoint row brings that under 1 %
(checked on 1 kHz samples by the tests) for about 40 % more solve time. The
spline's knots are grid points because ``|q''|`` peaks there.

TOPPRA is imported on first use (it imports matplotlib, a fraction of a second),
and the constraint classes, subclasses of its ``LinearConstraint``, are built then.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from functools import lru_cache
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

if TYPE_CHECKING:
    from .timing import RobotDynamics, TimingOptions, WrenchLimits

__all__ = ["make_grid", "solve_toppra"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]
ConstraintParams = tuple[Array, Array, Array, Array, Array, None, None]
"""TOPPRA's canonical linear constraint parameters ``(a, b, c, F, g, ubound, xbound)`` (no bounds here)."""


def make_grid(knots: Array, grid_points: int) -> Array:
    """TOPPRA grid of about ``grid_points`` values of ``s``: every knot, each knot interval split evenly.

    Interval ``i`` of length ``d_i`` gets ``max(1, round(d_i (grid_points - 1)))``
    pieces. The knots are where the spline's third derivative jumps and
    ``|q''|`` peaks, so they must be grid points.

    Args:
        knots: (k,) increasing path parameters from 0 to 1; grid_points: >= 2.

    Returns:
        (N + 1,) increasing grid from ``knots[0]`` to 1.
    """
    pieces = np.maximum(1, np.rint(np.diff(knots) * (grid_points - 1)).astype(int))
    first = np.repeat(np.cumsum(pieces) - pieces, pieces)  # index of each piece's interval start
    frac = (np.arange(first.size) - first) / np.repeat(pieces, pieces)
    return np.append(np.repeat(knots[:-1], pieces) + frac * np.repeat(np.diff(knots), pieces), 1.0)


def solve_toppra(q_spline: CubicSpline, knots: Array, Qk: Array, p_spline: CubicSpline, grid: Array,
                 robot: RobotDynamics, opts: TimingOptions,
                 hold: Callable[[Array], Array] | None = None, wrench: WrenchLimits | None = None,
                 quaternions: Array | None = None) -> tuple[Array | None, str]:
    """Time-optimal rest-to-rest path velocities on ``grid`` under the limits of ``opts``.

    Args:
        q_spline: the joint spline q(s) (9,) [rad] through ``Qk`` (k, 9) at ``knots`` (k,) (natural ends);
            TOPPRA's path is the same spline, rebuilt by ``toppra.SplineInterpolator``.
        p_spline: the object position spline p(s) (3,) [m].
        grid: (N + 1,) grid of ``s`` (:func:`make_grid`).
        robot: inverse dynamics and gravity (used when ``opts.use_torque``).
        opts: the limits.
        hold: optional ``hold(s)`` (m,) -> (m, 9): timing-independent joint torques [N m] added to the
            inverse dynamics in the torque constraint (and to the static torque of its bound).
        wrench: optional :class:`~rrc_opt.traj.timing.WrenchLimits`: the wrench the object's motion needs
            (object frame) must lie in the grasp's wrench space, with a margin; needs ``quaternions``, the
            object's orientations (k, 4) at the knots.

    Returns:
        ``(sd (N + 1,) [1/s], "")`` with ``sd >= 0`` and no two consecutive zeros, or ``(None, reason)``
        when TOPPRA fails (its return code, or the numerical error it raised).
    """
    ta = _toppra()
    algo, constraint = ta.algorithm, ta.constraint
    path = ta.SplineInterpolator(knots, Qk, bc_type="natural")
    colloc = constraint.DiscretizationType.Collocation
    second_order = [
        constraint.JointAccelerationConstraint(np.full(9, opts.acceleration_limit), discretization_scheme=colloc),
        _object_constraint_class()(p_spline, opts.object_acceleration_limit),
    ]
    if opts.object_angular_acceleration_limit is not None and quaternions is not None:
        second_order.append(_angular_constraint_class()(knots, quaternions, opts.object_angular_acceleration_limit))
    if opts.use_torque:
        static = np.array([robot.gravity_torques(q) for q in q_spline(grid)])
        if hold is None:
            tau = opts.torque_bound(static)
            second_order.append(
                constraint.JointTorqueConstraint(
                    lambda q, v, a: robot.inverse_dynamics(q, v, a),
                    np.stack([-tau, tau], axis=1),
                    np.zeros(9),
                    discretization_scheme=colloc,
                )
            )
        else:
            tau = opts.torque_bound(static + hold(grid))
            second_order.append(_held_torque_class()(q_spline, robot, hold, tau))
    if wrench is not None:
        if quaternions is None:
            raise ValueError("the wrench constraint needs the object's orientations at the knots")
        second_order.append(_wrench_class()(p_spline, knots, quaternions, wrench))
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
        return None, str(getattr(code, "name", str(code)))
    sd = np.maximum(np.asarray(sd, dtype=float), 0.0)
    if np.any(sd[:-1] + sd[1:] <= 1e-12):
        return None, "zero path velocity inside the path"
    return sd, ""


def _segment_rotations(knots: Array, Qk: Array) -> Array:
    """(k - 1, 3) body rotation per unit ``s`` of each slerp segment between the quaternions ``Qk`` (k, 4)
    at ``knots`` (k,) (constant on the segment)."""
    from ..geometry import quat_conjugate, quat_log, quat_multiply

    rel = quat_multiply(quat_conjugate(Qk[:-1]), Qk[1:])
    out: Array = quat_log(rel) / np.diff(knots)[:, None]
    return out


def _segment_of(knots: Array, s: Array) -> Array:
    """Index of the segment between ``knots`` that each path parameter of ``s`` lies on."""
    out: Array = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(knots) - 2)
    return out


@lru_cache(maxsize=1)
def _toppra() -> ModuleType:
    """The ``toppra`` package with its ``algorithm`` and ``constraint`` modules, imported on first use."""
    import toppra
    import toppra.algorithm
    import toppra.constraint

    module: ModuleType = toppra
    return module


def _bound_each_axis(constraint: Any, limit: float, text: str) -> None:
    """Make ``constraint`` (a TOPPRA LinearConstraint) the bound ``|x_i| <= limit`` on 3 axes, the same at
    every grid point: ``F = [I; -I]``, ``g = limit`` (6 rows); ``text`` is its line in TOPPRA's printout."""
    constraint.dof = 3
    constraint.identical = True
    constraint._F = np.vstack((np.eye(3), -np.eye(3)))
    constraint._g = np.full(6, float(limit))
    constraint._format_string = f"    {text}\n"


@lru_cache(maxsize=1)
def _object_constraint_class() -> type[Any]:
    """The TOPPRA constraint ``|p'(s) u + p''(s) x| <= a_max`` per axis (class built on first use)."""
    _toppra()
    from toppra.constraint import LinearConstraint

    class ObjectAccelerationConstraint(LinearConstraint):  # type: ignore[misc]  # toppra has no type information
        """Canonical linear constraint on the object's linear acceleration (collocation; see ThreePointConstraint).

        With ``u = sdd`` and ``x = sd^2``: ``a = p'(s)``, ``b = p''(s)``, ``c = 0``,
        ``F = [I; -I]``, ``g = a_max`` (3 axes, 6 rows).
        """

        def __init__(self, position_spline: CubicSpline, a_max: float) -> None:
            super().__init__()
            self._dp = position_spline.derivative(1)
            self._ddp = position_spline.derivative(2)
            _bound_each_axis(self, a_max, f"Object acceleration limit: {a_max} m/s^2 per axis")

        def compute_constraint_params(self, path: object, gridpoints: Array) -> ConstraintParams:
            a, b = self._dp(gridpoints), self._ddp(gridpoints)
            return a, b, np.zeros_like(a), self._F, self._g, None, None

    return ObjectAccelerationConstraint


@lru_cache(maxsize=1)
def _angular_constraint_class() -> type[Any]:
    """The TOPPRA constraint ``|w(s) u| <= alpha_max`` per body axis (class built on first use)."""
    _toppra()
    from toppra.constraint import LinearConstraint

    class AngularAccelerationConstraint(LinearConstraint):  # type: ignore[misc]  # toppra has no type information
        """Canonical linear constraint on the object's angular acceleration along its slerp segments.

        With ``u = sdd`` and ``x = sd^2``: ``a = w(s)`` (the body rotation per unit ``s`` of the segment, constant
        on it, so its angular acceleration is ``w u``), ``b = c = 0``, ``F = [I; -I]``, ``g = alpha_max``.
        """

        def __init__(self, knots: Array, Qk: Array, alpha_max: float) -> None:
            super().__init__()
            self._knots = knots
            self._w = _segment_rotations(knots, Qk)
            _bound_each_axis(self, alpha_max, f"Object angular acceleration limit: {alpha_max} rad/s^2 per axis")

        def compute_constraint_params(self, path: object, gridpoints: Array) -> ConstraintParams:
            a = self._w[_segment_of(self._knots, np.asarray(gridpoints, dtype=float))]
            return a, np.zeros_like(a), np.zeros_like(a), self._F, self._g, None, None

    return AngularAccelerationConstraint


@lru_cache(maxsize=1)
def _held_torque_class() -> type[Any]:
    """The TOPPRA constraint ``|tau(q, q' sd, q' sdd + q'' sd^2) + hold(s)| <= bound`` (class built on first use)."""
    _toppra()
    from toppra.constraint import LinearConstraint

    class HeldTorqueConstraint(LinearConstraint):  # type: ignore[misc]  # toppra has no type information
        """Canonical linear constraint on the joint torques with a timing-independent offset (collocation).

        With ``u = sdd`` and ``x = sd^2``: ``tau = M q' u + (M q'' + C(q, q') q') x + g(q)``, from inverse
        dynamics as ``a = ID(q, 0, q') - g``, ``b = ID(q, q', q'') - g``, ``c = g + hold(s)``;
        ``F = [I; -I]``, ``g = bound`` (9 joints, 18 rows).
        """

        def __init__(self, q_spline: CubicSpline, robot: RobotDynamics, hold: Callable[[Array], Array],
                     bound: Array) -> None:
            super().__init__()
            self._q, self._dq, self._ddq = q_spline, q_spline.derivative(1), q_spline.derivative(2)
            self._robot, self._hold = robot, hold
            self.dof = 9
            self.identical = True
            self._F = np.vstack((np.eye(9), -np.eye(9)))
            self._g = np.concatenate([bound, bound])
            self._format_string = "    Joint torque limits with holding torques\n"

        def compute_constraint_params(self, path: object, gridpoints: Array) -> ConstraintParams:
            Q, D1, D2 = self._q(gridpoints), self._dq(gridpoints), self._ddq(gridpoints)
            z = np.zeros(9)
            c = np.array([self._robot.inverse_dynamics(q, z, z) for q in Q])
            a = np.array([self._robot.inverse_dynamics(q, z, d1) for q, d1 in zip(Q, D1)]) - c
            b = np.array([self._robot.inverse_dynamics(q, d1, d2) for q, d1, d2 in zip(Q, D1, D2)]) - c
            return a, b, c + self._hold(gridpoints), self._F, self._g, None, None

    return HeldTorqueConstraint


@lru_cache(maxsize=1)
def _wrench_class() -> type[Any]:
    """The TOPPRA constraint: the object's required wrench in the grasp wrench space (class built on first use)."""
    _toppra()
    from toppra.constraint import LinearConstraint

    from ..geometry import quat_to_matrix, slerp

    class WrenchConstraint(LinearConstraint):  # type: ignore[misc]  # toppra has no type information
        """Canonical linear constraint ``A w <= b - margin``, ``|E w| <= eq_tol`` on the wrench ``w`` (object
        frame, torque scaled) the motion needs: with ``u = sdd``, ``x = sd^2``, the force
        ``m R^T (p' u + p'' x - g)`` and the torque ``I w_o u + (w_o x I w_o) x``, ``w_o`` the body
        angular velocity per unit ``s`` (constant on each slerp segment between knots)."""

        def __init__(self, p_spline: CubicSpline, knots: Array, Qk: Array, limits: WrenchLimits) -> None:
            super().__init__()
            self._dp, self._ddp = p_spline.derivative(1), p_spline.derivative(2)
            self._knots, self._Q, self._lim = knots, Qk, limits
            self._w = _segment_rotations(knots, Qk)  # body rotation per unit s, per segment
            E = limits.E
            self.dof = 6
            self.identical = True
            self._F = np.vstack([limits.A, E, -E])
            self._g = np.concatenate([limits.b - limits.margin, np.full(2 * len(E), limits.eq_tol)])
            self._format_string = "    Object wrench in the grasp wrench space\n"

        def compute_constraint_params(self, path: object, gridpoints: Array) -> ConstraintParams:
            s = np.asarray(gridpoints, dtype=float)
            k = _segment_of(self._knots, s)
            f = (s - self._knots[k]) / (self._knots[k + 1] - self._knots[k])
            lim = self._lim
            I = lim.inertia
            dp, ddp = self._dp(s), self._ddp(s)
            a, b, c = np.zeros((len(s), 6)), np.zeros((len(s), 6)), np.zeros((len(s), 6))
            for i in range(len(s)):
                R = quat_to_matrix(slerp(self._Q[k[i]], self._Q[k[i] + 1], f[i]))
                w = self._w[k[i]]
                a[i, :3], b[i, :3] = lim.mass * (R.T @ dp[i]), lim.mass * (R.T @ ddp[i])
                c[i, :3] = -lim.mass * (R.T @ lim.gravity)
                a[i, 3:], b[i, 3:] = I @ w / lim.scale, np.cross(w, I @ w) / lim.scale
            return a, b, c, self._F, self._g, None, None

    return WrenchConstraint


@lru_cache(maxsize=1)
def _three_point_class() -> type[Any]:
    """Wrapper enforcing a collocation constraint at both ends and the middle of every grid interval."""
    _toppra()
    from toppra.constraint import DiscretizationType, LinearConstraint

    class ThreePointConstraint(LinearConstraint):  # type: ignore[misc]  # toppra has no type information
        """Canonical linear constraint ``a(s) u + b(s) x + c(s) = v, F v <= g`` on stage ``i``
        at ``s_i``, ``(s_i + s_{i+1}) / 2`` and ``s_{i+1}``.

        On stage ``i`` the path acceleration ``u`` is constant, so ``x`` at a
        distance ``d`` past ``s_i`` is ``x + 2 d u``: the constraint there is
        ``(a + 2 d b) u + b x + c``, linear in ``(u, x)``. TOPPRA's
        interpolation scheme uses the two ends; the midpoint cuts the
        overshoot between grid points. ``base`` must be pointwise in ``s``
        (its parameters at any ``s`` array), with identical ``F``, ``g``.
        """

        def __init__(self, base: Any) -> None:  # a toppra LinearConstraint (untyped)
            super().__init__()
            base.set_discretization_type(DiscretizationType.Collocation)
            self.base = base
            self.dof = base.get_dof()
            self.identical = True
            self._format_string = "    Three-point version of:\n" + base._format_string

        def compute_constraint_params(self, path: object, gridpoints: Array) -> ConstraintParams:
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
