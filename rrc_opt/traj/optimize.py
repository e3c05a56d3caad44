"""Contact-preserving trajectory optimisation of a grasped object's path (CasADi + IPOPT).

Decision variables: the joint configurations q_i (9,) and the object poses
(p_i (3,), unit quaternion u_i (4,)) at knots i = 1..N-1; knot 0 is the fixed
start. Constraints at every knot: each active fingertip stays on its contact
(``tips(q_i) = p_i + R(u_i) c_k``, the grasp is rigid), |u_i| = 1, joint
limits, a trust region ``|q_i - q_guess_i| <= trust_region`` around the
initial guess (the collision-free RRT path, or a straight line), a joint step
bound between consecutive knots, no corner of the object below the floor
(``floor_clearance`` above it at the inner knots) or outside the arena, the
centre below the goal height limit; at the last knot the goal region (position
within ``eps_position``, orientation within ``eps_angle``). Cost: squared joint
accelerations of the knot sequence plus squared object-pose accelerations, plus
``w_length`` x squared steps (path length) and ``w_goal`` x the squared
distance of the end to the goal.

Clearance: points along each finger's lower-link capsule (``clearance_points``
per link, with the capsule radius plus ``clearance``) stay above the floor and
beyond the plane that supports the object's box at its point nearest to them
in the initial guess (a separating plane fixed per knot and point, in the
object frame; never tighter than the guess itself).

The problem is built once per number of knots (the active fingers and the
goal kind are parameters: a finger that does not hold the object keeps its start
joints) and reused with new parameters. The result is re-verified with Coal by the caller
(:func:`verify_path`); collision avoidance rests on the trust region and that
check.

The problem's construction and its solve stay in one module (over 400 lines): the
order of the parameter vector and the kinds of the constraint rows, defined where the
problem is built, are what :meth:`TrajectoryOptimizer.solve` fills and bounds.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import Literal

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import geometry
from .._checks import check_fields, integer, number
from ..errors import InvalidInputError
from ..geometry import quat_to_matrix
from ..model.collision import CollisionModel
from ..model.trifinger import TriFinger
from ..workspace import ARENA_RADIUS, MAX_HEIGHT
from .symbolic import fingertip_function, points_function, rotation_expr

__all__ = ["OptOptions", "OptResult", "TrajectoryOptimizer", "GoalKind", "GOAL_KINDS", "MAX_KNOTS",
           "MAX_CLEARANCE_POINTS", "resample"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

Array = NDArray[np.float64]

GoalKind = Literal["position", "orientation", "long_axis"]
"""End constraint of :meth:`TrajectoryOptimizer.solve`."""
GOAL_KINDS: tuple[GoalKind, ...] = ("position", "orientation", "long_axis")
"""End constraints: position only (levels 1-3), full orientation (cube level 4), long axis (cuboid level 4)."""
_IpoptOption = bool | int | float | str

MAX_KNOTS = 512
"""Largest number of knots of an optimisation problem (:attr:`OptOptions.max_knots`)."""
MAX_CLEARANCE_POINTS = 100
"""Largest :attr:`OptOptions.clearance_points`."""
WALL_SAFETY = 30.0
"""IPOPT's wall-time limit in units of ``OptOptions.max_time`` when the planner runs on the work clock."""


@dataclass(frozen=True)
class OptOptions:
    """Options of :class:`TrajectoryOptimizer` (validated when built).

    Attributes:
        knot_spacing: target pose distance between knots (:func:`rrc_opt.geometry.distance` units).
        min_knots, max_knots: bounds on the number of knots, 3 <= min_knots <= max_knots <= :data:`MAX_KNOTS`
            (a problem is built per number of knots, in about a second for the default 64).
        trust_region: largest joint deviation from the initial guess [rad].
        max_joint_step: largest joint change between consecutive knots [rad].
        w_length, w_goal: cost weights (see the module docstring).
        max_iter: IPOPT iterations at most.
        max_time: time [s] an optimisation may take: the planner starts one only with that much of its
            budget left. With a wall-clock planner it is also IPOPT's wall-time limit; on the work clock
            IPOPT stops at ``max_iter`` alone (with a wall-time safety limit of
            :data:`WALL_SAFETY` x ``max_time``, which a healthy run never reaches), so that runs do not
            depend on the machine's load.
        clearance: margin [m] kept by the lower links beyond their capsules.
        clearance_points: points per lower link for the clearance constraints (0: none; at most
            :data:`MAX_CLEARANCE_POINTS`).
        floor_clearance: height [m] the object's lowest corner keeps above the floor at the inner knots,
            ramped linearly from 0 over the first and the last ``floor_ramp`` knots (the path starts, and
            may end, on the floor): an object dragged over the floor meets friction the grasp must overcome.
        floor_ramp: knots of that ramp (>= 1).
    """

    knot_spacing: float = 0.03
    min_knots: int = 16
    max_knots: int = 64
    trust_region: float = 0.3
    max_joint_step: float = 0.2
    w_length: float = 0.1
    w_goal: float = 100.0
    max_iter: int = 150
    max_time: float = 0.3
    clearance: float = 0.003
    clearance_points: int = 7
    floor_clearance: float = 0.005
    floor_ramp: int = 3

    def __post_init__(self) -> None:
        positive = partial(number, strict=True)
        check_fields(self, "OptOptions", knot_spacing=positive, trust_region=positive, max_joint_step=positive,
                     max_time=positive, w_length=number, w_goal=number, floor_clearance=number, clearance=number,
                     min_knots=partial(integer, low=3, high=MAX_KNOTS), max_knots=partial(integer, low=3,
                                                                                          high=MAX_KNOTS),
                     max_iter=partial(integer, low=1), floor_ramp=partial(integer, low=1),
                     clearance_points=partial(integer, high=MAX_CLEARANCE_POINTS))
        if self.min_knots > self.max_knots:
            raise InvalidInputError(f"OptOptions.min_knots must be <= max_knots, got {self.min_knots} > "
                                    f"{self.max_knots}")


@dataclass
class OptResult:
    """Outcome of one optimisation.

    Attributes:
        found: IPOPT converged (the end meets the goal region); re-verify before use.
        status: IPOPT's own return status as CasADi reports it (``"Solve_Succeeded"``,
            ``"Infeasible_Problem_Detected"``, ``"Maximum_Iterations_Exceeded"``, ...: a set defined by
            IPOPT, hence a plain ``str``), or ``"error: <message>"`` when CasADi raised before a result.
        iterations: IPOPT iterations. solve_time: wall time of the solve [s]. objective: the cost at the result.
        positions (N, 3) [m], quaternions (N, 4) (x, y, z, w), joints (N, 9) [rad]: the knots, start first.
    """

    found: bool
    status: str
    iterations: int
    solve_time: float
    objective: float
    positions: Array
    quaternions: Array
    joints: Array


class _Problem:
    """One NLP structure: N knots, a set of active fingers, a goal kind."""

    def __init__(self, robot: TriFinger, corners: Array, n: int, opts: OptOptions,
                 clearance_fn: ca.Function | None, n_points: int, radius: float, wall_time: float) -> None:
        self.n = n
        A = ca.SX.sym("a", 3)  # 1 for the fingers that hold the object, 0 for those held at their start joints
        K = ca.SX.sym("k", 2)  # goal kind: (full orientation, long axis); both 0 for position only
        tips = fingertip_function(robot)
        m = n - 1
        F = ca.SX.sym("F", 4, max(m * n_points, 1))  # separating planes: normal (3) and offset per knot and point
        Q = ca.SX.sym("q", 9, m)
        P = ca.SX.sym("p", 3, m)
        U = ca.SX.sym("u", 4, m)
        q0 = ca.SX.sym("q0", 9)
        p0 = ca.SX.sym("p0", 3)
        u0 = ca.SX.sym("u0", 4)
        C = ca.SX.sym("c", 3, 3)  # tip centres in the object frame, one column per finger
        pg = ca.SX.sym("pg", 3)
        ug = ca.SX.sym("ug", 4)  # goal orientation (quaternion) or, for long_axis, the goal axis in its first 3
        g: list[ca.SX] = []
        lbg_parts: list[tuple[str, int]] = []
        Qa = ca.horzcat(q0, Q)
        Pa = ca.horzcat(p0, P)
        Ua = ca.horzcat(u0, U)
        corners = np.asarray(corners)
        for i in range(m):
            qi, pi, ui = Q[:, i], P[:, i], U[:, i]
            R = rotation_expr(ui)
            t = tips(qi)
            for k in range(3):
                contact = t[3 * k : 3 * k + 3] - (pi + R @ C[:, k])
                held = qi[3 * k : 3 * k + 3] - q0[3 * k : 3 * k + 3]
                g.append(A[k] * contact + (1 - A[k]) * held)
                lbg_parts.append(("eq", 3))
            g.append(ca.sumsqr(ui) - 1)
            lbg_parts.append(("eq", 1))
            W = R @ ca.SX(corners.T) + ca.repmat(pi, 1, 8)
            g.append(W[2, :].T)
            lbg_parts.append(("floor", 8))
            g.append((W[0, :] ** 2 + W[1, :] ** 2).T)
            lbg_parts.append(("arena", 8))
            g.append(Qa[:, i + 1] - Qa[:, i])
            lbg_parts.append(("step", 9))
            if n_points and clearance_fn is not None:
                X = clearance_fn(qi)  # (3, n_points) world points on the lower links
                L = R.T @ (X - ca.repmat(pi, 1, n_points))
                Fi = F[:, i * n_points : (i + 1) * n_points]
                g.append((ca.sum1(Fi[:3, :] * L) - Fi[3, :]).T)
                lbg_parts.append(("clear", n_points))
                g.append((X[2, :] - radius).T)
                lbg_parts.append(("pfloor", n_points))
        pe, ue = P[:, m - 1], U[:, m - 1]
        g.append(ca.sumsqr(pe - pg))
        lbg_parts.append(("goal_p", 1))
        # sin^2(angle / 2) for the full orientation; 1 - cos(angle between long axes) for the long axis.
        rot_err = K[0] * (1 - ca.dot(ue, ug) ** 2) + K[1] * (1 - ca.dot(rotation_expr(ue)[:, 1], ug[:3]))
        g.append(rot_err)
        lbg_parts.append(("goal_r", 1))
        # Cost.
        acc = ca.SX(0)
        for i in range(1, n - 1):
            acc += ca.sumsqr(Qa[:, i + 1] - 2 * Qa[:, i] + Qa[:, i - 1])
            acc += ca.sumsqr(Pa[:, i + 1] - 2 * Pa[:, i] + Pa[:, i - 1]) / geometry.POSITION_SCALE**2
            acc += ca.sumsqr(Ua[:, i + 1] - 2 * Ua[:, i] + Ua[:, i - 1])
        length = sum(ca.sumsqr(Qa[:, i + 1] - Qa[:, i]) for i in range(n - 1))
        goal_term = ca.sumsqr(pe - pg) / geometry.POSITION_SCALE**2 + rot_err
        J = acc * (n - 1) ** 2 + opts.w_length * length * (n - 1) + opts.w_goal * goal_term
        x = ca.vertcat(ca.vec(Q), ca.vec(P), ca.vec(U))
        p = ca.vertcat(q0, p0, u0, ca.vec(C), pg, ug, ca.vec(F), A, K)
        nlp = {"x": x, "p": p, "f": J, "g": ca.vertcat(*g)}
        ipopt: dict[str, _IpoptOption] = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.max_iter": int(opts.max_iter),
            "ipopt.tol": 1e-6,
            "ipopt.constr_viol_tol": 1e-8,
            "ipopt.max_wall_time": float(wall_time),
            "ipopt.sb": "yes",
        }
        self.solver = ca.nlpsol("trajopt", "ipopt", nlp, ipopt)
        self.parts = lbg_parts
        self.m = m

    def bounds_g(self, max_step: float, eps_p: float, rot_bound: float | None) -> tuple[Array, Array]:
        """Lower and upper bounds of the constraint rows: joint step bound [rad], goal radius [m] and the
        bound on the rotation error term (None: no rotation goal)."""
        lb: list[float] = []
        ub: list[float] = []
        for kind, k in self.parts:
            if kind == "eq":
                lb += [0.0] * k
                ub += [0.0] * k
            elif kind in ("floor", "clear", "pfloor"):
                lb += [0.0] * k
                ub += [np.inf] * k
            elif kind == "arena":
                lb += [-np.inf] * k
                ub += [ARENA_RADIUS**2] * k
            elif kind == "step":
                lb += [-max_step] * k
                ub += [max_step] * k
            elif kind == "goal_p":
                lb.append(-np.inf)
                ub.append(eps_p**2)
            elif kind == "goal_r":
                lb.append(-np.inf)
                ub.append(np.inf if rot_bound is None else rot_bound)
        return np.array(lb), np.array(ub)


class TrajectoryOptimizer:
    """Builds and caches the optimisation problems of one robot and object.

    Args:
        robot: the :class:`~rrc_opt.TriFinger`.
        collision: the :class:`~rrc_opt.model.collision.CollisionModel` of the robot and the object
            (the object's size and corners, the lower links' capsules).
        options: :class:`OptOptions`.
        wall_limit: stop IPOPT at ``options.max_time`` of wall time (a wall-clock planner); False: at
            ``max_iter`` (see :attr:`OptOptions.max_time`).
    """

    def __init__(self, robot: TriFinger, collision: CollisionModel, options: OptOptions | None = None,
                 wall_limit: bool = True) -> None:
        self.robot = robot
        self.wall_limit = bool(wall_limit)
        self.half_size = np.asarray(collision.obj.half_size, dtype=float)
        self.corners = np.asarray(collision.obj.corners, dtype=float)
        self.options = options or OptOptions()
        if not isinstance(self.options, OptOptions):
            raise InvalidInputError(f"options must be OptOptions, got {type(self.options).__name__}")
        self._problems: dict[int, _Problem] = {}
        # Clearance points along each finger's lower-link capsule, in its joint frame.
        cap = collision.capsules["lower"]
        k = self.options.clearance_points
        local = [cap.a + (cap.b - cap.a) * s for s in (np.linspace(0, 1, k) if k > 1 else [0.5][:k])]
        joints = [collision.geom_model.geometryObjects[collision.names.index(f"lower_{f}")].parentJoint
                  for f in ("0", "120", "240")]
        self._points = tuple((j, tuple(p)) for j in joints for p in local)
        self.n_points = len(self._points)
        self.radius = cap.radius + self.options.clearance
        self._clearance_fn = points_function(robot, self._points) if self.n_points else None

    def n_knots(self, length: float) -> int:
        """Knots for a path of ``length`` (pose distance): one per ``knot_spacing``, rounded up to the
        next of ``min_knots``, 2 x ``min_knots``, 4 x ... (at most ``max_knots``), so that few problem
        structures are ever built."""
        o = self.options
        need = math.ceil(length / o.knot_spacing) + 1
        n = o.min_knots
        while n < need and n < o.max_knots:
            n *= 2
        return int(min(n, o.max_knots))

    def problem(self, n: int) -> _Problem:
        """The problem with ``n`` knots, built on first use (about a second; see :meth:`prepare`)."""
        pr = self._problems.get(n)
        if pr is None:
            t0 = time.perf_counter()
            limit = self.options.max_time * (1.0 if self.wall_limit else WALL_SAFETY)
            pr = self._problems[n] = _Problem(self.robot, self.corners, n, self.options,
                                              self._clearance_fn, self.n_points, self.radius, limit)
            logger.debug("built the %d-knot trajectory problem in %.3f s", n, time.perf_counter() - t0)
        return pr

    def knot_counts(self) -> list[int]:
        """Every knot count :meth:`n_knots` can return."""
        out, n = [], self.options.min_knots
        while True:
            out.append(min(n, self.options.max_knots))
            if n >= self.options.max_knots:
                return out
            n *= 2

    def prepare(self) -> None:
        """Build every problem structure now (a one-time cost of a few seconds)."""
        for n in self.knot_counts():
            self.problem(n)

    def is_built(self, n: int) -> bool:
        """Whether the problem with ``n`` knots is built."""
        return n in self._problems

    def solve(self, guess: tuple[ArrayLike, ArrayLike, ArrayLike], tip_centres: ArrayLike, active: Sequence[bool],
              goal: tuple[ArrayLike, ArrayLike], kind: GoalKind, eps_position: float, eps_angle: float) -> OptResult:
        """Optimise a path.

        Args:
            guess: (positions (N, 3), quaternions (N, 4), joints (N, 9)) at the
                knots, start first; the start is kept fixed.
            tip_centres: (3, 3) fingertip centres in the object frame [m], rows per finger.
            active: (3,) bools, the fingers holding the object.
            goal: (position (3,), quaternion (4,)) of the goal target.
            kind: one of :data:`GOAL_KINDS`.
            eps_position: goal-region radius in position [m].
            eps_angle: goal-region angle [rad] (orientation, or long axis).

        Returns:
            An :class:`OptResult`; a failed solve is a status, not an exception.

        Raises:
            InvalidInputError: an unknown ``kind``, or a guess of fewer than 3 knots, wrong shapes or non-finite values.
        """
        if kind not in GOAL_KINDS:
            raise InvalidInputError(f"kind must be one of {GOAL_KINDS}, got {kind!r}")
        P, Q, J = (np.asarray(a, dtype=float) for a in guess)
        n = len(P)
        if n < 3 or Q.shape != (n, 4) or J.shape != (n, 9) or P.shape != (n, 3):
            raise InvalidInputError(f"guess needs >= 3 knots with shapes (N, 3), (N, 4), (N, 9); "
                                    f"got {P.shape}, {Q.shape}, {J.shape}")
        if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Q)) and np.all(np.isfinite(J))):
            raise InvalidInputError("guess must be finite")
        active = tuple(bool(a) for a in active)
        pr = self.problem(n)
        o = self.options
        # Keep quaternions on one hemisphere along the path so that differences are meaningful.
        Q = Q.copy()
        for i in range(1, n):
            if Q[i] @ Q[i - 1] < 0:
                Q[i] = -Q[i]
        pg, qg = np.asarray(goal[0], float), np.asarray(goal[1], float)
        if kind == "orientation" and qg @ Q[-1] < 0:
            qg = -qg
        ug = qg if kind != "long_axis" else np.append(quat_to_matrix(qg)[:, 1], 0.0)
        # IPOPT meets inequalities to within its constraint tolerance: aim 1 % inside the goal region.
        eps_position, eps_angle = 0.99 * eps_position, 0.99 * eps_angle
        rot_bound = None
        if kind == "orientation":
            rot_bound = math.sin(eps_angle / 2) ** 2
        elif kind == "long_axis":
            rot_bound = 1 - math.cos(eps_angle)
        lbg, ubg = pr.bounds_g(o.max_joint_step, eps_position, rot_bound)
        lbg = lbg.copy()
        if o.floor_clearance > 0:  # the object's corners: the clearance ramped up from the start and down to the end
            knot = np.arange(1, n)
            ramp = o.floor_clearance * np.minimum(1.0, np.minimum(knot, n - 1 - knot) / o.floor_ramp)
            rows = np.concatenate([np.full(k, name == "floor") for name, k in pr.parts])
            lbg[rows] = np.repeat(ramp, 8)
        clearance_fn = self._clearance_fn
        if clearance_fn is not None:  # the floor rows of the clearance points may not be tighter than the guess
            X = np.stack([np.asarray(clearance_fn(j)) for j in J[1:]])  # (m, 3, k)
            floor = np.minimum(X[:, 2, :] - self.radius, 0.0)
            rows = np.concatenate([np.full(k, name == "pfloor") for name, k in pr.parts])
            lbg[rows] = floor.ravel()
        lo = np.maximum(self.robot.lower, J[1:] - o.trust_region)
        hi = np.minimum(self.robot.upper, J[1:] + o.trust_region)
        lbx = np.concatenate([lo.ravel(), np.tile([-ARENA_RADIUS, -ARENA_RADIUS, 0.0], n - 1),
                              -np.ones(4 * (n - 1))])
        ubx = np.concatenate([hi.ravel(), np.tile([ARENA_RADIUS, ARENA_RADIUS, MAX_HEIGHT], n - 1),
                              np.ones(4 * (n - 1))])
        x0 = np.concatenate([np.clip(J[1:], lo, hi).ravel(), P[1:].ravel(), Q[1:].ravel()])
        planes = self._planes(P, Q, J)
        flags = np.array(active, dtype=float)
        kinds = np.array([kind == "orientation", kind == "long_axis"], dtype=float)
        p = np.concatenate([J[0], P[0], Q[0], np.asarray(tip_centres, float).T.ravel(order="F"), pg, ug, planes,
                            flags, kinds])
        t0 = time.perf_counter()
        try:
            sol = pr.solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        except RuntimeError as exc:  # CasADi raises on evaluation errors
            return OptResult(False, f"error: {exc}", 0, time.perf_counter() - t0, math.nan, P, Q, J)
        dt = time.perf_counter() - t0
        st = pr.solver.stats()
        x = np.asarray(sol["x"]).ravel()
        m = n - 1
        Jo = np.vstack([J[0], x[: 9 * m].reshape(m, 9)])
        Po = np.vstack([P[0], x[9 * m : 12 * m].reshape(m, 3)])
        Qo = np.vstack([Q[0], x[12 * m :].reshape(m, 4)])
        Qo /= np.linalg.norm(Qo, axis=1, keepdims=True)
        return OptResult(bool(st["success"]), str(st["return_status"]), int(st.get("iter_count", 0)), dt,
                         float(sol["f"]), Po, Qo, Jo)

    def _planes(self, P: Array, Q: Array, J: Array) -> Array:
        """Separating planes (normal, offset) per knot (1..N-1) and clearance point, from the guess."""
        k = self.n_points
        clearance_fn = self._clearance_fn
        if not k or clearance_fn is None:
            return np.zeros(4)
        h = self.half_size
        out = np.zeros((len(P) - 1, k, 4))
        for i in range(1, len(P)):
            R = quat_to_matrix(Q[i])
            X = np.asarray(clearance_fn(J[i]))  # (3, k)
            L = (X.T - P[i]) @ R  # (k, 3) object frame
            # The plane supporting the box at its point nearest each clearance point separates them.
            c = np.clip(L, -h, h)
            d = np.linalg.norm(L - c, axis=1)
            n = np.where(d[:, None] > 1e-9, (L - c) / np.maximum(d, 1e-12)[:, None], 0.0)
            inside = d <= 1e-9
            if np.any(inside):  # a point inside the box in the guess: its nearest face, kept no worse
                a = np.argmax(np.abs(L[inside]) - h, axis=1)
                n[inside] = np.eye(3)[a] * np.sign(L[inside, a])[:, None]
                d[inside] = (np.abs(L[inside, a]) - h[a])
                c[inside] = L[inside] - n[inside] * d[inside][:, None]
            out[i - 1, :, :3] = n
            out[i - 1, :, 3] = np.sum(n * c, axis=1) + np.minimum(self.radius, d)
        planes: Array = out.reshape(-1, 4).T.ravel(order="F")
        return planes


def resample(P: Array, Q: Array, J: Array, n: int) -> tuple[Array, Array, Array]:
    """``n`` knots spaced evenly in pose distance along a path (poses interpolated, joints linearly).

    Args:
        P: (m, 3) positions [m]; Q: (m, 4) quaternions (x, y, z, w); J: (m, 9) joints [rad]; m >= 2.
        n: knots wanted.

    Returns:
        (n, 3), (n, 4), (n, 9): the knots, the ends of the path included (the first pose n times when the
        path has zero length).
    """
    seg = geometry.segment_lengths(P, Q)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(P[:1], n, 0), np.repeat(Q[:1], n, 0), np.repeat(J[:1], n, 0)
    targets = np.linspace(0.0, s[-1], n)
    idx = np.clip(np.searchsorted(s, targets, side="right") - 1, 0, len(P) - 2)
    t = np.clip((targets - s[idx]) / np.maximum(seg[idx], 1e-15), 0.0, 1.0)
    Pn = P[idx] + t[:, None] * (P[idx + 1] - P[idx])
    Jn = J[idx] + t[:, None] * (J[idx + 1] - J[idx])
    Qn = geometry.slerp(Q[idx], Q[idx + 1], t)
    return Pn, Qn, Jn
