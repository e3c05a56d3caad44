"""TOPPRA time parametrisation: limits, waypoints and derivatives checked on the 1 kHz samples."""

import dataclasses
import math

import numpy as np
import pytest

from rrc_opt import InvalidInputError, RrcOptError
from rrc_opt import geometry as se3
from rrc_opt.traj.timing import (
    JOINT_LIMIT_TOLERANCE,
    TimingOptions,
    Trajectory,
    fixed_rate_duration,
    time_parametrize,
)

H = 1e-3  # sample period [s]
TAU_MAX = 0.396  # robot torque limit [N m]
# A joint box where gravity needs at most ~0.21 N m, below every torque bound used here.
BOX_LO = np.tile([0.3, 0.3, -2.2], 3)
BOX_HI = np.tile([0.7, 0.8, -1.2], 3)


def make_path(robot, rng, n, amp=0.1):
    """(n, 9) joints: a line between random configurations plus ``amp``-scaled sine bends [rad];
    object positions: the fingertips' centroid (forward kinematics); orientations: a 0.5 rad slerp."""
    lam = np.linspace(0.0, 1.0, n)[:, None]
    for _ in range(1000):
        q0, q1 = rng.uniform(BOX_LO, BOX_HI), rng.uniform(BOX_LO, BOX_HI)
        Q = q0 + (q1 - q0) * lam
        for k in (1, 2, 3):
            Q = Q + rng.uniform(-amp, amp, 9) / k * np.sin(k * np.pi * lam)
        inside = np.all(robot.lower + 0.05 < Q) and np.all(robot.upper - 0.05 > Q)
        if inside and max(np.abs(robot.gravity_torques(q)).max() for q in Q) < 0.21:
            break
    else:  # pragma: no cover
        raise RuntimeError("no test path found")
    P = robot.fingertip_positions_batch(Q).mean(axis=1)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    R = se3.slerp(np.array([0.0, 0.0, 0.0, 1.0]), np.r_[axis * math.sin(0.25), math.cos(0.25)], lam[:, 0])
    return Q, P, R


def torques(robot, S):
    return np.array([robot.inverse_dynamics(q, dq, a) for q, dq, a in zip(S["q"], S["dq"], S["ddq"])])


def object_accelerations(S):
    """(m - 2, 3) central second differences of the uniformly spaced positions [m/s^2].

    p(s(t)) is C1 with a piecewise-continuous second derivative, so a central second
    difference is exactly a triangle-weighted mean of p'' over [t - H, t + H]: it never
    exceeds the true largest acceleration, no allowance for a finite-difference error.
    """
    p = S["positions"]
    if S["t"][-1] - S["t"][-2] < H - 1e-9:  # the shorter last interval
        p = p[:-1]
    return (p[2:] - 2.0 * p[1:-1] + p[:-2]) / H**2


OPTIONS = {
    "default": TimingOptions(),
    "torque_bound": TimingOptions(torque_margin=0.15, velocity_limit=6.0, acceleration_limit=60.0),
    "fast": TimingOptions(velocity_limit=10.0, acceleration_limit=100.0, object_acceleration_limit=5.0),
}


# ---------------------------------------------------------------------------- options
def test_option_defaults():
    o = TimingOptions()
    assert (o.velocity_limit, o.acceleration_limit, o.object_acceleration_limit) == (3.0, 30.0, 2.0)
    assert o.grid_points == 200 and o.use_torque is True and 0.0 < o.torque_margin < TAU_MAX
    with pytest.raises(AttributeError):
        o.velocity_limit = 5.0  # frozen


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(velocity_limit=0.0),
        dict(velocity_limit=-1.0),
        dict(velocity_limit=10.5),  # above the robot's 10 rad/s
        dict(velocity_limit=math.nan),
        dict(acceleration_limit=0.0),
        dict(acceleration_limit=math.inf),
        dict(torque_margin=0.0),
        dict(torque_margin=TAU_MAX),  # nothing left for the motion
        dict(object_acceleration_limit=-2.0),
        dict(object_acceleration_limit="2"),
        dict(grid_points=1),
        dict(grid_points=0),
        dict(grid_points=100.0),
        dict(grid_points=True),
        dict(use_torque="yes"),
        dict(profile="fast"),
    ],
)
def test_bad_options_raise(kwargs):
    with pytest.raises(InvalidInputError):
        TimingOptions(**kwargs)


def test_velocity_limit_may_equal_robot_limit():
    assert TimingOptions(velocity_limit=10).velocity_limit == 10.0


# ---------------------------------------------------------------------------- bad input
def test_bad_inputs_raise_typed_errors(robot, rng):
    Q, P, R = make_path(robot, rng, 10)
    bad = {
        "joints (n, 8)": (Q[:, :8], P, R),
        "joints 1-D": (Q[0], P[:1], R[:1]),
        "positions length": (Q, P[:-1], R),
        "positions (n, 2)": (Q, P[:, :2], R),
        "quaternions length": (Q, P, R[:-1]),
        "nan joint": (np.where(np.arange(9) == 4, np.nan, Q), P, R),
        "inf position": (Q, np.where(np.arange(3) == 1, np.inf, P), R),
        "non-unit quaternion": (Q, P, 1.1 * R),
        "zero quaternion": (Q, P, np.zeros_like(R)),
        "one waypoint": (Q[:1], P[:1], R[:1]),
        "no waypoint": (Q[:0], P[:0], R[:0]),
        "not numeric": ([["a"] * 9] * 10, P, R),
    }
    for name, args in bad.items():
        with pytest.raises(InvalidInputError) as exc:
            time_parametrize(*args, robot)
        assert isinstance(exc.value, (RrcOptError, ValueError)), name
    with pytest.raises(InvalidInputError):
        time_parametrize(Q, P, R, robot, options={"velocity_limit": 3.0})


def test_degenerate_path_raises(robot, rng):
    Q, P, R = make_path(robot, rng, 10)
    same = np.repeat(Q[:1], 10, axis=0)
    with pytest.raises(InvalidInputError, match="two distinct waypoints"):
        time_parametrize(same, P, R, robot)
    # Joint changes below the duplicate tolerance do not count as distinct.
    with pytest.raises(InvalidInputError, match="two distinct waypoints"):
        time_parametrize(same + 1e-9 * rng.normal(size=same.shape), P, R, robot)


# ---------------------------------------------------------------------------- the timed path
@pytest.mark.parametrize("opt", list(OPTIONS))
@pytest.mark.parametrize("n, amp, seed", [(10, 0.0, 0), (30, 0.1, 1), (50, 0.2, 2), (50, 0.3, 3)])
def test_timed_path_at_1khz(robot, opt, n, amp, seed):
    options = OPTIONS[opt]
    rng = np.random.default_rng(seed)
    Q, P, R = make_path(robot, rng, n, amp)
    res = time_parametrize(Q, P, R, robot, options)
    assert res.ok and res.status == "ok" and res.solve_time > 0.0
    traj = res.trajectory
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


def test_derivatives_at_random_times(robot):
    """dq, ddq against central differences of q, dq (h = 1e-6 s) inside the grid intervals,
    where q(t) is a polynomial (the spline's knots are grid points)."""
    rng = np.random.default_rng(7)
    Q, P, R = make_path(robot, rng, 30, 0.2)
    traj = time_parametrize(Q, P, R, robot).trajectory
    gt = traj.grid_times
    i = rng.integers(0, len(gt) - 1, size=200)
    t = gt[i] + rng.uniform(0.1, 0.9, size=200) * np.diff(gt)[i]
    h = 1e-6
    np.testing.assert_allclose(traj.dq(t), (traj.q(t + h) - traj.q(t - h)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(traj.ddq(t), (traj.dq(t + h) - traj.dq(t - h)) / (2 * h), atol=1e-5)
    # sd is the derivative of s: the path parameter and the times agree both ways.
    s, sd, sdd = traj.path_state(t)
    np.testing.assert_allclose(traj.time_at(s), t, atol=1e-12)
    np.testing.assert_allclose(sd, (traj.path_state(t + h)[0] - traj.path_state(t - h)[0]) / (2 * h), rtol=1e-6, atol=1e-9)


def test_straight_line_matches_bang_bang_profile(robot):
    """A straight joint-space line with only velocity and acceleration limits: the fastest
    joint travels D with the trapezoidal profile of duration D / v + v / a."""
    q0, q1 = np.tile([0.3, 0.4, -2.0], 3), np.tile([0.7, 0.6, -1.6], 3)
    q1[4] = 0.9  # joint 4 travels farthest: D = 0.5 rad
    Q = q0 + np.linspace(0.0, 1.0, 20)[:, None] * (q1 - q0)
    P = np.zeros((20, 3))
    R = np.tile([0.0, 0.0, 0.0, 1.0], (20, 1))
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


def test_duplicates_are_merged(robot):
    rng = np.random.default_rng(11)
    Q, P, R = make_path(robot, rng, 15, 0.1)
    base = time_parametrize(Q, P, R, robot)
    idx = np.repeat(np.arange(15), 1 + (np.arange(15) % 3 == 0))  # every third waypoint twice
    dup = time_parametrize(Q[idx], P[idx], R[idx], robot)
    assert dup.ok and dup.trajectory.duration == pytest.approx(base.trajectory.duration, rel=1e-12)
    tw = dup.trajectory.waypoint_times
    assert tw.shape == (len(idx),)
    np.testing.assert_allclose(tw, base.trajectory.waypoint_times[idx], atol=1e-12)
    np.testing.assert_allclose(dup.trajectory.q(tw), Q[idx], atol=1e-6)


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
    assert res.ok, res.status
    S = res.trajectory.sample()
    tau = np.abs(torques(robot, S)).max(axis=0)
    sampled_static = np.abs([robot.gravity_torques(q) for q in S["q"]]).max(axis=0)
    bound = np.minimum(np.maximum(TAU_MAX - options.torque_margin, np.maximum(static, sampled_static) + 0.005), TAU_MAX)
    assert np.all(tau <= 1.01 * bound)
    assert np.all(tau <= 1.01 * TAU_MAX)


def test_spline_leaving_joint_limits_is_a_status(robot):
    """A joint that ramps onto its upper limit and stays there: the C2 spline overshoots."""
    n = 20
    Q = np.tile(np.array([0.4, 0.8, -1.8]), (n, 3))
    Q[:, 0] = np.linspace(-0.3, 0.7, n)  # keeps the waypoints distinct
    Q[:, 1] = np.minimum(0.8 + 0.154 * np.arange(n), 1.57)
    P = np.zeros((n, 3))
    R = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    res = time_parametrize(Q, P, R, robot, TimingOptions(use_torque=False))
    assert not res.ok and res.status == "spline_outside_joint_limits"
    S = res.trajectory.sample()
    assert S["q"][:, 1].max() > robot.upper[1] + JOINT_LIMIT_TOLERANCE
    np.testing.assert_allclose(res.trajectory.q(res.trajectory.waypoint_times), Q, atol=1e-6)


class _HeavyRobot:
    """The robot with 0.5 N m more on every joint: no timing can meet the torque bounds."""

    def __init__(self, robot):
        self._robot, self.lower, self.upper = robot, robot.lower, robot.upper

    def gravity_torques(self, q):
        return self._robot.gravity_torques(q) + 0.5

    def inverse_dynamics(self, q, dq, ddq):
        return self._robot.inverse_dynamics(q, dq, ddq) + 0.5


def test_toppra_failure_is_a_status(robot):
    Q, P, R = make_path(robot, np.random.default_rng(5), 10)
    res = time_parametrize(Q, P, R, _HeavyRobot(robot))
    assert not res.ok and res.trajectory is None
    assert res.status.startswith("toppra_failed")
    assert res.fixed_rate_duration == math.inf
    # Without the torque constraint the same path is fine.
    assert time_parametrize(Q, P, R, _HeavyRobot(robot), TimingOptions(use_torque=False)).ok


def test_evaluation_shapes_and_clamping(robot):
    Q, P, R = make_path(robot, np.random.default_rng(9), 12)
    traj = time_parametrize(Q, P, R, robot).trajectory
    assert isinstance(traj, Trajectory) and traj.duration > 0
    T = traj.duration
    for f in (traj.q, traj.dq, traj.ddq):
        assert f(0.3 * T).shape == (9,) and f(np.array([0.1, 0.2, 0.3])).shape == (3, 9)
        np.testing.assert_array_equal(f(-1.0), f(0.0))
        np.testing.assert_array_equal(f(T + 1.0), f(T))
    p, r = traj.object_pose(0.5 * T)
    assert p.shape == (3,) and r.shape == (4,)
    p, r = traj.object_pose(np.linspace(0.0, T, 7))
    assert p.shape == (7, 3) and r.shape == (7, 4)
    np.testing.assert_allclose(traj.q(T + 1.0), Q[-1], atol=1e-9)
    np.testing.assert_allclose(traj.dq(T + 1.0), 0.0, atol=1e-9)
    S = traj.sample(rate=250.0)
    assert S["t"][-1] == T and np.all(np.diff(S["t"]) <= 4e-3 + 1e-12)
    for rate in (0.0, -5.0, math.nan, "fast"):
        with pytest.raises(InvalidInputError):
            traj.sample(rate)


# ---------------------------------------------------------------------------- smooth profile
@pytest.mark.parametrize("opt", list(OPTIONS))
@pytest.mark.parametrize("n, amp, seed", [(10, 0.0, 0), (50, 0.3, 3)])
def test_smooth_profile_at_1khz(robot, opt, n, amp, seed):
    options = dataclasses.replace(OPTIONS[opt], profile="smooth")
    Q, P, R = make_path(robot, np.random.default_rng(seed), n, amp)
    res = time_parametrize(Q, P, R, robot, options)
    assert res.ok, res.status
    traj = res.trajectory
    S = traj.sample()
    q, dq, ddq = S["q"], S["dq"], S["ddq"]
    np.testing.assert_allclose(q[[0, -1]], Q[[0, -1]], atol=1e-9)
    np.testing.assert_allclose(dq[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(ddq[[0, -1]], 0.0, atol=1e-9)  # starts and stops without an acceleration step
    np.testing.assert_allclose(traj.q(traj.waypoint_times), Q, atol=1e-6)
    # Limits within 1 %, and the slowest of them reached (the duration is the smallest that keeps them).
    tau = torques(robot, S)
    acc = object_accelerations(S)
    usage = [np.abs(dq).max() / options.velocity_limit, np.abs(ddq).max() / options.acceleration_limit,
             np.abs(tau).max() / (TAU_MAX - options.torque_margin), np.abs(acc).max() / options.object_acceleration_limit]
    assert max(usage) <= 1.01 and max(usage) >= 0.98
    # Never faster than the time-optimal profile under the same limits; much smoother.
    fast = time_parametrize(Q, P, R, robot, OPTIONS[opt]).trajectory
    assert traj.duration >= 0.999 * fast.duration
    jerk = lambda S: np.sqrt(np.mean((np.diff(S["ddq"], axis=0) / np.diff(S["t"])[:, None]) ** 2))  # noqa: E731
    assert jerk(S) < jerk(fast.sample())
    # ddq continuous: steps between samples bounded by the jerk of the polynomial scaling.
    assert np.abs(np.diff(ddq, axis=0)).max() < 0.05 * max(1.0, np.abs(ddq).max())
    # Derivatives and the inverse of s(t) by central differences.
    t = np.random.default_rng(1).uniform(0.01, traj.duration - 0.01, 100)
    h = 1e-6
    np.testing.assert_allclose(traj.dq(t), (traj.q(t + h) - traj.q(t - h)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(traj.ddq(t), (traj.dq(t + h) - traj.dq(t - h)) / (2 * h), atol=1e-4)
    np.testing.assert_allclose(traj.time_at(traj.path_state(t)[0]), t, atol=1e-9)


def test_smooth_straight_line_closed_form(robot):
    """On a straight joint line the minimum-jerk scaling peaks at 1.875 D / T in velocity and at
    10 / sqrt(3) D / T^2 in acceleration: T = max(1.875 D / v, sqrt(5.7735 D / a))."""
    q0, q1 = np.tile([0.3, 0.4, -2.0], 3), np.tile([0.7, 0.6, -1.6], 3)
    q1[4] = 0.9  # D = 0.5 rad on joint 4
    Q = q0 + np.linspace(0.0, 1.0, 20)[:, None] * (q1 - q0)
    P, R = np.zeros((20, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (20, 1))
    for v, a in ((2.0, 20.0), (10.0, 5.0)):
        res = time_parametrize(Q, P, R, robot, TimingOptions(velocity_limit=v, acceleration_limit=a, use_torque=False,
                                                             profile="smooth"))
        assert res.trajectory.duration == pytest.approx(max(1.875 * 0.5 / v, math.sqrt(10 / math.sqrt(3) * 0.5 / a)), rel=1e-4)
