"""TOPPRA timing: limits, waypoints and derivatives checked on the 1 kHz samples; the grid; failures."""

import dataclasses
import itertools
import math

import numpy as np
import pytest
from timing_paths import OPTIONS, TAU_MAX, H, HeavyRobot, make_path, object_accelerations, straight_line, torques

from rrc_opt import InvalidInputError
from rrc_opt import geometry as se3
from rrc_opt.traj.timing import TimingOptions, fixed_rate_duration, time_parametrize
from rrc_opt.traj.toppra_backend import make_grid


# ---------------------------------------------------------------------------- the grid
@pytest.mark.parametrize("grid_points", [2, 7, 200])
def test_grid_holds_every_knot_and_splits_intervals_evenly(grid_points):
    knots = np.array([0.0, 0.013, 0.3, 0.31, 0.75, 1.0])
    grid = make_grid(knots, grid_points)
    assert grid[0] == 0.0 and grid[-1] == 1.0 and np.all(np.diff(grid) > 0.0)
    assert np.all(np.isin(knots, grid))
    for a, b in itertools.pairwise(knots):
        inside = grid[(grid >= a) & (grid <= b)]
        pieces = len(inside) - 1
        assert pieces == max(1, round((b - a) * (grid_points - 1)))
        np.testing.assert_allclose(np.diff(inside), (b - a) / pieces, rtol=1e-9)


# ---------------------------------------------------------------------------- the timed path
@pytest.mark.parametrize("opt", list(OPTIONS))
@pytest.mark.parametrize("n, amp, seed", [(10, 0.0, 0), (30, 0.1, 1), (50, 0.2, 2), (50, 0.3, 3)])
def test_timed_path_at_1khz(robot, opt, n, amp, seed):
    options = OPTIONS[opt]
    rng = np.random.default_rng(seed)
    Q, P, R = make_path(robot, rng, n, amp)
    res = time_parametrize(Q, P, R, robot, options)
    assert res.found and res.status == "ok" and res.solve_time > 0.0
    traj = res.trajectory
    assert res.grid_points == len(traj.grid)  # one attempt
    S = traj.sample()
    t, q, dq, ddq = S["t"], S["q"], S["dq"], S["ddq"]
    m = len(t)
    assert all(S[k].shape == (m, d) for k, d in (("q", 9), ("dq", 9), ("ddq", 9), ("positions", 3), ("quaternions", 4)))

    # 1 kHz from 0 to the end, end point included.
    assert t[0] == 0.0 and t[-1] == traj.duration
    np.testing.assert_allclose(np.diff(t)[:-1], H, rtol=1e-9)
    assert 0.0 < t[-1] - t[-2] <= H + 1e-12

    # Starts and ends at rest at the first and last waypoints.
    np.testing.assert_allclose(q[0], Q[0], atol=1e-12)
    np.testing.assert_allclose(q[-1], Q[-1], atol=1e-9)
    np.testing.assert_allclose(dq[[0, -1]], 0.0, atol=1e-9)

    # Passes through every waypoint, in order, with the object at the waypoint's pose.
    tw = traj.waypoint_times
    assert tw.shape == (n,) and tw[0] == 0.0 and tw[-1] == pytest.approx(traj.duration, abs=1e-12)
    assert np.all(np.diff(tw) > 0.0)
    np.testing.assert_allclose(traj.q(tw), Q, atol=1e-6)
    pw, rw = traj.object_pose(tw)
    np.testing.assert_allclose(pw, P, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(rw * R, axis=1)), 1.0, atol=1e-9)

    # Limits on the samples, 1 % allowance for what happens between grid points.
    assert np.all(q >= robot.lower - 1e-6) and np.all(q <= robot.upper + 1e-6)
    assert np.abs(dq).max() <= 1.01 * options.velocity_limit
    assert np.abs(ddq).max() <= 1.01 * options.acceleration_limit
    tau = torques(robot, S)
    assert np.abs(tau).max() <= 1.01 * (TAU_MAX - options.torque_margin)  # gravity < 0.21 N m here
    acc = object_accelerations(S)
    assert np.abs(acc).max() <= 1.01 * options.object_acceleration_limit

    # Time-optimal (bang-bang): almost always some constraint is nearly active.
    usage = np.maximum.reduce([
        np.abs(dq).max(axis=1) / options.velocity_limit,
        np.abs(ddq).max(axis=1) / options.acceleration_limit,
        np.abs(tau).max(axis=1) / (TAU_MAX - options.torque_margin),
    ])[1 : len(acc) + 1]
    usage = np.maximum(usage, np.abs(acc).max(axis=1) / options.object_acceleration_limit)
    assert np.mean(usage >= 0.95) >= 0.8

    # dq is the time derivative of q and ddq that of dq: the trapezoid rule on each
    # sample interval is exact up to max|ddq| H^2 / 4 (resp. max|dddq| H^2 / 4, dddq
    # being unbounded at the grid times, so ddq is compared by the mean-value theorem).
    dq_mid = (q[1:] - q[:-1]) / np.diff(t)[:, None]
    err = np.abs(dq_mid - 0.5 * (dq[1:] + dq[:-1]))
    assert err.max() <= 1.01 * options.acceleration_limit * H / 4 + 1e-12
    ddq_mid = (dq[1:] - dq[:-1]) / np.diff(t)[:, None]
    assert np.abs(ddq_mid).max() <= 1.01 * options.acceleration_limit

    # Orientation: unit quaternions moving monotonically along the 0.5 rad geodesic of the
    # waypoints, so the sample-to-sample angles add up to 0.5 rad.
    np.testing.assert_allclose(np.linalg.norm(S["quaternions"], axis=1), 1.0, atol=1e-12)
    steps = se3.rotation_angle(S["quaternions"][1:], S["quaternions"][:-1])
    assert steps.max() < 0.05
    assert steps.sum() == pytest.approx(0.5, abs=1e-5)

    # Durations: no slower than the fixed-rate baseline; no faster than the bound
    # sum_k max_j |dq_kj| / v, which ignores accelerations (through every waypoint, each
    # joint travels at least |dq_kj| per segment, at most v fast).
    assert res.fixed_rate_duration == pytest.approx(fixed_rate_duration(Q, P, robot, options), rel=1e-12)
    assert traj.duration <= res.fixed_rate_duration
    velocity_bound = np.abs(np.diff(Q, axis=0)).max(axis=1).sum() / options.velocity_limit
    assert traj.duration >= velocity_bound


def test_straight_line_matches_bang_bang_profile(robot):
    """A straight joint-space line with only velocity and acceleration limits: the fastest
    joint travels D with the trapezoidal profile of duration D / v + v / a."""
    Q, P, R, q0, q1 = straight_line(20)  # joint 4 travels farthest: D = 0.5 rad
    v, a = 2.0, 20.0
    res = time_parametrize(Q, P, R, robot, TimingOptions(velocity_limit=v, acceleration_limit=a, use_torque=False))
    D = 0.5
    assert v * v / a <= D  # the cruise speed is reached
    assert res.trajectory.duration == pytest.approx(D / v + v / a, rel=2e-3)
    S = res.trajectory.sample()
    assert np.abs(S["dq"][:, 4]).max() == pytest.approx(v, rel=2e-3)
    assert np.abs(S["ddq"]).max() <= a * (1 + 1e-6)
    # On the line every joint moves in proportion: dq = (q1 - q0) / D * |dq_4|.
    np.testing.assert_allclose(S["dq"], np.outer(S["dq"][:, 4] / 0.5, q1 - q0), atol=1e-9)


def test_gravity_above_torque_bound_raises_that_bound(robot):
    """Where gravity alone needs more than 0.396 - margin, that joint's bound becomes its
    largest static torque plus 5 mN m (no timing can lower a static torque)."""
    Q = np.tile([0.0, 1.2, -1.0], 3) + np.linspace(0.0, 1.0, 12)[:, None] * np.tile([0.2, -0.2, -0.4], 3)
    P = robot.fingertip_positions_batch(Q).mean(axis=1)
    R = np.tile([0.0, 0.0, 0.0, 1.0], (12, 1))
    options = TimingOptions(torque_margin=0.15)
    static = np.abs([robot.gravity_torques(q) for q in Q]).max(axis=0)
    assert static.max() > TAU_MAX - options.torque_margin + 0.02
    res = time_parametrize(Q, P, R, robot, options)
    assert res.found, res.status
    S = res.trajectory.sample()
    tau = np.abs(torques(robot, S)).max(axis=0)
    sampled_static = np.abs([robot.gravity_torques(q) for q in S["q"]]).max(axis=0)
    bound = np.minimum(np.maximum(TAU_MAX - options.torque_margin, np.maximum(static, sampled_static) + 0.005), TAU_MAX)
    assert np.all(tau <= 1.01 * bound)
    assert np.all(tau <= 1.01 * TAU_MAX)


def test_toppra_failure_is_a_status(robot):
    Q, P, R = make_path(robot, np.random.default_rng(5), 10)
    res = time_parametrize(Q, P, R, HeavyRobot(robot))
    assert not res.found and res.trajectory is None
    assert res.status == "toppra_failed" and res.reason
    assert res.fixed_rate_duration == math.inf
    # Without the torque constraint the same path is fine.
    assert time_parametrize(Q, P, R, HeavyRobot(robot), TimingOptions(use_torque=False)).found


def test_zero_holding_torques_time_the_path_as_the_plain_torque_constraint(robot):
    """The holding-torque constraint (its own a, b, c from inverse dynamics) with a zero offset gives the
    path velocities of TOPPRA's own joint-torque constraint."""
    rng = np.random.default_rng(21)
    Q, P, R = make_path(robot, rng, 30, amp=0.2)
    opts = TimingOptions(torque_margin=0.3)  # a bound of 0.096 N m that binds on this path
    plain = time_parametrize(Q, P, R, robot, opts)
    held = time_parametrize(Q, P, R, robot, opts, hold_torques=np.zeros((len(Q), 9)))
    assert plain.found and held.found
    np.testing.assert_allclose(held.trajectory.duration, plain.trajectory.duration, rtol=1e-9)


@pytest.mark.parametrize("profile", ["time_optimal", "smooth"])
def test_holding_torques_are_kept_within_the_bound_at_1khz(robot, profile):
    """Holding torques that add to gravity leave less torque for the motion: the timed path is slower, and its
    inverse-dynamics torque plus the holding torque stays within the bound on the 1 kHz samples."""
    rng = np.random.default_rng(22)
    Q, P, R = make_path(robot, rng, 30, amp=0.2)
    opts = TimingOptions(torque_margin=0.15, velocity_limit=10.0, acceleration_limit=200.0,
                         object_acceleration_limit=50.0, profile=profile)
    hold = 0.07 * np.sign(np.array([robot.gravity_torques(q) for q in Q]))
    free = time_parametrize(Q, P, R, robot, opts)
    held = time_parametrize(Q, P, R, robot, opts, hold_torques=hold)
    assert free.found and held.found
    assert held.trajectory.duration > 1.02 * free.trajectory.duration
    S = held.trajectory.sample(1000.0)
    knots = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))))
    knots /= knots[-1]
    path_s = held.trajectory.path_state(S["t"])[0]
    h = np.stack([np.interp(path_s, knots, hold[:, j]) for j in range(9)], axis=1)
    tau = torques(robot, S) + h
    bound = opts.torque_bound(np.array([robot.gravity_torques(q) for q in S["q"]]) + h)
    assert np.all(np.abs(tau).max(axis=0) <= bound * 1.01)
    with pytest.raises(InvalidInputError):
        time_parametrize(Q, P, R, robot, opts, hold_torques=np.zeros((len(Q) - 1, 9)))


def test_the_angular_acceleration_bound_holds_on_1khz_samples(robot):
    """With ``object_angular_acceleration_limit``, the object's angular acceleration (second differences of
    its body rotation between 1 kHz samples, away from the waypoints where the slerp's turn changes axis)
    stays within the bound, the bound is reached, and the motion is slower than without it."""
    rng = np.random.default_rng(3)
    Q, P, _ = make_path(robot, rng, 6)
    turn = np.r_[np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]) * math.sin(0.6), math.cos(0.6)]
    R = se3.slerp(np.array([0.0, 0.0, 0.0, 1.0]), turn, np.linspace(0.0, 1.0, 6))  # 69 degrees, one axis
    fast = TimingOptions(velocity_limit=10.0, acceleration_limit=100.0, object_acceleration_limit=5.0)
    limit = 4.0
    free = time_parametrize(Q, P, R, robot, fast).trajectory
    bound = time_parametrize(Q, P, R, robot, dataclasses.replace(fast, object_angular_acceleration_limit=limit))
    assert bound.found and free is not None
    traj = bound.trajectory
    S = traj.sample(1000.0)
    t, quats = S["t"], S["quaternions"]
    keep = slice(0, len(t) - 1 if t[-1] - t[-2] < 1e-3 - 1e-9 else len(t))
    t, quats = t[keep], quats[keep]
    w = se3.quat_log(se3.quat_multiply(se3.quat_conjugate(quats[:-1]), quats[1:])) / 1e-3  # body, per step
    alpha = np.diff(w, axis=0) / 1e-3
    near_waypoint = np.min(np.abs(t[1:-1, None] - traj.waypoint_times[None]), axis=1) < 2e-3
    peak = np.abs(alpha[~near_waypoint]).max()
    assert peak <= 1.01 * limit and peak >= 0.9 * limit
    assert traj.duration > free.duration


# ---------------------------------------------------------------------------- time reversal
def _solve(robot, Q, P, R, options, H=None, reverse=False):
    """Path velocities (N + 1,) on the forward path's grid, TOPPRA run forwards or on the reversed path."""
    from scipy.interpolate import CubicSpline

    from rrc_opt.traj import timing
    from rrc_opt.traj.toppra_backend import solve_toppra

    length = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))))
    knots = length / length[-1]
    grid = make_grid(knots, options.grid_points)
    if reverse:
        return grid, timing._reversed_toppra(knots, Q, P, R, H, grid, robot, options, None)
    hold = None if H is None else timing._linear(knots, H)
    sd, _ = solve_toppra(CubicSpline(knots, Q, bc_type="natural"), knots, Q, CubicSpline(knots, P, bc_type="natural"),
                         grid, robot, options, hold, None, R)
    return grid, sd


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_reversed_path_read_backwards_gives_the_forward_profile(robot, seed):
    """Time reversal leaves every limit as it is (accelerations unchanged, velocities entering by magnitude or
    quadratically), so the time-optimal profile found on the reversed path, read backwards, is the forward
    one: joint, torque with holding torques, and object limits binding."""
    rng = np.random.default_rng(seed)
    Q, P, R = make_path(robot, rng, 12, amp=0.2)
    H = rng.uniform(-0.05, 0.05, (len(Q), 9))
    options = TimingOptions(torque_margin=0.2, object_acceleration_limit=0.5)
    grid, forward = _solve(robot, Q, P, R, options, H)
    _, backward = _solve(robot, Q, P, R, options, H, reverse=True)
    assert forward is not None and backward is not None
    duration = [np.sum(2.0 * np.diff(grid) / (sd[1:] + sd[:-1])) for sd in (forward, backward)]
    assert duration[1] == pytest.approx(duration[0], rel=2e-3)
    inner = slice(5, -5)  # away from the rest-to-rest ends, where sd is near 0
    np.testing.assert_allclose(backward[inner], forward[inner], rtol=0.05, atol=1e-3)  # the grid's one-sided rows


# Two free moves of one finger, as traced in episodes (an approach, a release).
_STRETCHED = np.array([[0.403, 0.348, -1.762, 0.131, 1.519, -1.718, 0.776, 0.582, -1.155],
                       [0.403, 0.348, -1.762, 0.117, 1.388, -1.572, 0.776, 0.582, -1.155]])
_RELEASE = np.array([[0.503, 0.31, -1.145, 0.01, 0.386, -1.461, 0.793, 0.927, -0.839],
                     [0.616, 0.494, -1.634, 0.012, 0.495, -1.856, 0.959, 1.257, -1.321]])


@pytest.mark.parametrize("Q, backwards, grid", [(_STRETCHED, True, 200), (_RELEASE, False, 100)])
def test_a_leg_toppra_calls_uncontrollable_is_timed_backwards_or_on_a_coarser_grid(robot, Q, backwards, grid):
    """Legs TOPPRA calls uncontrollable forwards on its 200-point grid: one with a joint's static torque at 0.32
    N m (its bound 0.346 N m) solves backwards; one far from every bound solves neither way at 200 points
    (its LPs' three-point rows nearly parallel) and solves at 100. Either way the timing is found, and on
    1 kHz samples it keeps every limit and starts and ends at rest."""
    from rrc_opt.control.options import FREE_MOTION as options
    from rrc_opt.control.options import EpisodeOptions

    P = np.tile([0.0, 0.0, 0.0325], (2, 1))
    R = np.tile([0.0, 0.0, 0.0, 1.0], (2, 1))
    assert _solve(robot, Q, P, R, options)[1] is None  # forwards on the full grid
    assert (_solve(robot, Q, P, R, options, reverse=True)[1] is not None) == backwards
    res = time_parametrize(Q, P, R, robot, options)
    assert res.found, res.reason
    assert len(res.trajectory.grid) == grid  # make_grid of about that many points
    assert res.grid_points == 2 * 200 + (0 if backwards else grid)  # every attempt's points, to be charged
    S = res.trajectory.sample()
    np.testing.assert_allclose(S["q"][[0, -1]], Q, atol=1e-9)
    np.testing.assert_allclose(S["dq"][[0, -1]], 0.0, atol=1e-9)
    assert np.abs(S["dq"]).max() <= 1.01 * options.velocity_limit
    assert np.abs(S["ddq"]).max() <= 1.01 * options.acceleration_limit
    static = np.abs([robot.gravity_torques(q) for q in S["q"]]).max(axis=0)
    bound = np.maximum(TAU_MAX - options.torque_margin, static + 0.005)
    assert np.all(np.abs(torques(robot, S)).max(axis=0) <= 1.01 * bound)
    assert res.trajectory.duration < EpisodeOptions().approach_time  # the fixed move it would be instead
