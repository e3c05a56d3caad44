"""The planning loop's timing stage: a found path timed by TOPPRA, densified where the timed splines
leave the contacts.

The timed path is a spline through the waypoints; where its fingertips stray more than
:data:`MAX_CONTACT_DRIFT` from the contacts between waypoints, midpoints held by IK are inserted (at most
:data:`DENSIFY_ROUNDS` times) and the path is timed again.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..clock import Clock
from ..geometry import Pose, interpolate, quat_to_matrix
from ..grasp.distribution import WrenchDistributor
from ..grasp.grasp import Grasp
from ..grasp.sampler import GraspSampler
from ..grasp.wrench_space import GraspWrenchSpace
from ..model.trifinger import TriFinger
from ..traj.timing import DUPLICATE_TOLERANCE, TimingOptions, TimingResult, WrenchLimits, time_parametrize
from ..traj.trajectory import Trajectory
from .result import Plan, PlanStats

__all__ = ["time_plan", "spline_drift", "densify", "MAX_CONTACT_DRIFT", "DENSIFY_ROUNDS"]

Array = NDArray[np.float64]

GRAVITY_ACCELERATION = 9.81
"""[m/s^2]."""

MAX_CONTACT_DRIFT = 1e-3
"""Largest fingertip distance [m] from its contact on a timed trajectory before the path is densified."""
DENSIFY_ROUNDS = 2
"""Densifications of a path at most."""


def time_plan(robot: TriFinger, sampler: GraspSampler, plan: Plan, timing: TimingOptions, time_raw: bool,
              stats: PlanStats, clock: Clock | None = None) -> Plan:
    """``plan`` with its trajectory (and, with ``time_raw``, its raw trajectory) timed; the path densified
    where needed (see the module docstring). Records the stage's status, drift and time in ``stats``; charges
    ``clock`` (when given) a timing point per grid point and a pose check per inserted waypoint."""
    t = time.perf_counter()
    grasp = plan.grasp
    assert grasp is not None  # a found plan has a grasp
    P, Q, J = plan.positions, plan.quaternions, plan.joints
    if np.max(np.abs(J - J[0])) <= DUPLICATE_TOLERANCE:  # the start lay inside the goal region
        stats.timing_status = "no_motion"
        stats.time_timing = time.perf_counter() - t
        return plan
    limits = None if timing.wrench_force_cap is None else wrench_limits(grasp, timing)
    for rounds in range(DENSIFY_ROUNDS + 1):
        hold = None
        if timing.grasp_force is not None and timing.use_torque:
            hold = holding_torques(robot, grasp, P, Q, J, timing.grasp_force)
            if clock is not None:
                clock.charge("hold_force", len(P))
        res = time_parametrize(J, P, Q, robot, timing, hold, limits)
        if clock is not None:
            clock.charge("timing_point", _grid_points(res, timing))
        if not res.found or res.trajectory is None:
            break
        drift = spline_drift(robot, res.trajectory, grasp)
        stats.timing_drift = drift
        if drift <= MAX_CONTACT_DRIFT or rounds == DENSIFY_ROUNDS:
            break
        if clock is not None:
            clock.charge("pose_check", len(P) - 1)
        P, Q, J = densify(sampler, grasp, P, Q, J)
    changes: dict[str, object] = {}
    if len(P) != len(plan.positions):
        stats.timing_densified = len(P) - len(plan.positions)
        if plan.produced_by == "rrt":
            changes.update(raw_positions=P, raw_quaternions=Q, raw_joints=J)
        changes.update(positions=P, quaternions=Q, joints=J)
    stats.timing_status, stats.timing_reason = res.status, res.reason
    trajectory = res.trajectory if res.found else None
    changes["trajectory"] = trajectory
    if plan.produced_by == "rrt":
        changes["raw_trajectory"] = trajectory
    elif time_raw and len(plan.raw_joints) >= 2:
        raw = time_parametrize(plan.raw_joints, plan.raw_positions, plan.raw_quaternions, robot, timing)
        if clock is not None:
            clock.charge("timing_point", _grid_points(raw, timing))
        changes["raw_trajectory"] = raw.trajectory if raw.found else None
        stats.raw_timing_status = raw.status
    stats.time_timing = time.perf_counter() - t
    return dataclasses.replace(plan, **changes)  # type: ignore[arg-type]  # keys are Plan fields


def wrench_limits(grasp: Grasp, timing: TimingOptions) -> WrenchLimits:
    """The timing's :class:`~rrc_opt.traj.timing.WrenchLimits` of ``grasp``: its wrench space with fingertip
    forces in the friction pyramids of the object's friction and at most ``timing.wrench_force_cap``."""
    obj = grasp.obj
    cap = timing.wrench_force_cap
    if cap is None:
        raise ValueError("the timing options set no fingertip force cap")
    gws = GraspWrenchSpace.build(grasp.points, grasp.normals, obj.friction, cap, active=grasp.active)
    return WrenchLimits(gws.A, gws.b, gws.E, gws.scale, obj.mass, np.asarray(obj.inertia, dtype=float),
                        timing.wrench_margin)


def holding_torques(robot: TriFinger, grasp: Grasp, P: Array, Q: Array, J: Array, normal_force: float) -> Array:
    """(n, 9) joint torques [N m] of the fingertip forces that hold the object still against gravity at each
    pose of a path (P (n, 3), Q (n, 4), joints J (n, 9)): the least-norm forces in the friction pyramids with
    at least ``normal_force`` [N] at every active contact, through the fingertip Jacobians. Zero at a pose
    where no such forces exist."""
    obj = grasp.obj
    dist = WrenchDistributor(3, mu=obj.friction, min_normal_force=normal_force)
    out = np.zeros((len(P), 9))
    weight = np.array([0.0, 0.0, obj.mass * GRAVITY_ACCELERATION])
    for i in range(len(P)):
        R = quat_to_matrix(Q[i])
        res = dist.solve(grasp.points, grasp.normals, np.concatenate([R.T @ weight, np.zeros(3)]),
                         active=grasp.active)
        if not res.found:
            continue
        f = res.forces @ R.T  # world frame
        Jac = robot.fingertip_jacobians(J[i])
        out[i] = np.einsum("kij,ki->j", Jac, f)
    return out


def _grid_points(res: TimingResult, timing: TimingOptions) -> int:
    """Grid points of a timing run: those TOPPRA solved over all its attempts, or the profile's samples."""
    if res.grid_points:
        return res.grid_points
    traj = res.trajectory
    grid = getattr(traj, "grid", None) if traj is not None else None
    return int(len(grid)) if grid is not None and len(grid) else int(timing.grid_points)


def spline_drift(robot: TriFinger, traj: Trajectory, grasp: Grasp) -> float:
    """Largest distance [m] of an active fingertip from its contact on ``traj`` at a quarter, half and
    three quarters of every waypoint interval (where the splines stray most)."""
    tw = np.unique(traj.waypoint_times)
    ts = (tw[:-1, None] + np.diff(tw)[:, None] * np.array([0.25, 0.5, 0.75])).ravel()
    tips = robot.fingertip_positions_batch(traj.q(ts))
    pos, quat = traj.object_pose(ts)
    R = Rotation.from_quat(quat).as_matrix()
    local = grasp.points - grasp.normals * grasp.tip_radius
    targets = np.einsum("mij,kj->mki", R, local) + pos[:, None, :]
    return float(np.max(np.linalg.norm(tips[:, grasp.active] - targets[:, grasp.active], axis=2)))


def densify(sampler: GraspSampler, grasp: Grasp, P: Array, Q: Array, J: Array) -> tuple[Array, Array, Array]:
    """The path with a midpoint inserted in every interval: the interpolated pose, held by IK seeded from
    the mean of the neighbours' joints (the mean itself where IK or the collision check fails there, or
    where IK lands farther from the mean than half the neighbours' joint distance + 0.05 rad)."""
    n = len(P)
    Pm, Qm = np.empty((n - 1, 3)), np.empty((n - 1, 4))
    for i in range(n - 1):
        a, b = interpolate(P[i], Q[i], P[i + 1], Q[i + 1], [0.5])
        Pm[i], Qm[i] = a[0], b[0]
    Jm = np.empty((n - 1, 9))
    for i in range(n - 1):
        seed = 0.5 * (J[i] + J[i + 1])
        j = sampler.realise(grasp, Pose(Pm[i], Qm[i]), seed)
        near = 0.5 * float(np.max(np.abs(J[i + 1] - J[i]))) + 0.05  # on the same IK branch as the chord
        Jm[i] = seed if j is None or np.max(np.abs(j - seed)) > near else j
    out = (np.empty((2 * n - 1, 3)), np.empty((2 * n - 1, 4)), np.empty((2 * n - 1, 9)))
    for X, A, M in zip(out, (P, Q, J), (Pm, Qm, Jm)):
        X[0::2], X[1::2] = A, M
    return out
