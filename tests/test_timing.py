"""Time parametrisation of waypoint paths: options, input checks, path geometry, statuses, fixed-rate baseline."""

import math
import typing

import numpy as np
import pytest
from timing_paths import TAU_MAX, HeavyRobot, make_path, straight_line

from rrc_opt import InvalidInputError, RrcOptError
from rrc_opt.traj.timing import (
    JOINT_LIMIT_TOLERANCE,
    PROFILES,
    Profile,
    TimingOptions,
    TimingResult,
    TimingStatus,
    fixed_rate_duration,
    time_parametrize,
)


# ---------------------------------------------------------------------------- options
def test_option_defaults():
    o = TimingOptions()
    assert (o.velocity_limit, o.acceleration_limit, o.object_acceleration_limit) == (1.5, 30.0, 1.0)
    assert o.grid_points == 200 and o.use_torque is True and 0.0 < o.torque_margin < TAU_MAX
    assert o.profile == "time_optimal"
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


def test_literal_types_list_every_value():
    assert typing.get_args(Profile) == PROFILES == ("time_optimal", "smooth")
    assert set(typing.get_args(TimingStatus)) == {"ok", "spline_outside_joint_limits", "toppra_failed", "smooth_failed"}
    assert [f for f in TimingResult.__dataclass_fields__] == [
        "trajectory", "found", "status", "solve_time", "fixed_rate_duration", "reason", "grid_points"]


def test_torque_bound():
    """0.396 - margin, raised to the largest static torque + 5 mN m, never above 0.396 (per joint)."""
    o = TimingOptions(torque_margin=0.1)
    G = np.zeros((3, 9))
    G[:, 1] = [0.1, -0.35, 0.2]  # largest |gravity| 0.35: bound 0.355
    G[1, 2] = 0.394  # capped at 0.396
    G[2, 5] = -0.2915  # 0.2965 > 0.296
    expected = np.full(9, 0.296)
    expected[1], expected[2], expected[5] = 0.355, 0.396, 0.2965
    np.testing.assert_allclose(o.torque_bound(G), expected, rtol=0, atol=1e-15)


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


# ---------------------------------------------------------------------------- geometry and statuses
@pytest.mark.parametrize("profile", PROFILES)
def test_duplicates_are_merged(robot, profile):
    rng = np.random.default_rng(11)
    Q, P, R = make_path(robot, rng, 15, 0.1)
    options = TimingOptions(profile=profile)
    base = time_parametrize(Q, P, R, robot, options)
    idx = np.repeat(np.arange(15), 1 + (np.arange(15) % 3 == 0))  # every third waypoint twice
    dup = time_parametrize(Q[idx], P[idx], R[idx], robot, options)
    assert dup.found and dup.trajectory.duration == pytest.approx(base.trajectory.duration, rel=1e-12)
    tw = dup.trajectory.waypoint_times
    assert tw.shape == (len(idx),)
    np.testing.assert_allclose(tw, base.trajectory.waypoint_times[idx], atol=1e-12)
    np.testing.assert_allclose(dup.trajectory.q(tw), Q[idx], atol=1e-6)


def test_path_parameter_is_normalised_joint_arc_length(robot):
    """s at the waypoints: cumulative Euclidean joint distance over the total, duplicates sharing theirs."""
    Q, P, R = make_path(robot, np.random.default_rng(4), 12, 0.2)
    idx = np.r_[np.arange(6), 5, np.arange(6, 12)]
    res = time_parametrize(Q[idx], P[idx], R[idx], robot)
    arc = np.concatenate(([0.0], np.cumsum(np.sqrt(np.sum(np.diff(Q, axis=0) ** 2, axis=1)))))
    np.testing.assert_allclose(res.trajectory.waypoint_parameters, (arc / arc[-1])[idx], rtol=0, atol=1e-15)


def test_spline_leaving_joint_limits_is_a_status(robot):
    """A joint that ramps onto its upper limit and stays there: the C2 spline overshoots."""
    n = 20
    Q = np.tile(np.array([0.4, 0.8, -1.8]), (n, 3))
    Q[:, 0] = np.linspace(-0.3, 0.7, n)  # keeps the waypoints distinct
    Q[:, 1] = np.minimum(0.8 + 0.154 * np.arange(n), 1.57)
    P = np.zeros((n, 3))
    R = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    res = time_parametrize(Q, P, R, robot, TimingOptions(use_torque=False))
    assert not res.found and res.status == "spline_outside_joint_limits" and "limits" in res.reason
    S = res.trajectory.sample()
    assert S["q"][:, 1].max() > robot.upper[1] + JOINT_LIMIT_TOLERANCE
    np.testing.assert_allclose(res.trajectory.q(res.trajectory.waypoint_times), Q, atol=1e-6)


def test_valid_result_fields(robot):
    Q, P, R = make_path(robot, np.random.default_rng(2), 10)
    res = time_parametrize(Q, P, R, robot)
    assert res.found and res.status == "ok" and res.reason == "" and res.solve_time > 0.0
    with pytest.raises(AttributeError):
        res.found = False  # frozen


def test_smooth_failure_is_a_status(robot):
    Q, P, R = make_path(robot, np.random.default_rng(5), 10)
    res = time_parametrize(Q, P, R, HeavyRobot(robot), TimingOptions(profile="smooth"))
    assert not res.found and res.trajectory is None
    assert res.status == "smooth_failed" and res.reason
    assert res.fixed_rate_duration == math.inf


# ---------------------------------------------------------------------------- fixed-rate baseline
def test_fixed_rate_duration_closed_form():
    """Equal joint steps d (joint 4) on a line: each of the n - 1 segments takes max(d / v, sqrt(d / a)),
    the velocity change from and to rest being the largest; the object steps bound it the same way."""
    Q, P, _, _, _ = straight_line(11)
    d = 0.05  # joint 4's step [rad]
    for v, a in ((3.0, 30.0), (10.0, 1.0)):
        o = TimingOptions(velocity_limit=v, acceleration_limit=a)
        assert fixed_rate_duration(Q, P, options=o) == pytest.approx(10 * max(d / v, math.sqrt(d / a)), rel=1e-12)
    P = np.linspace(0.0, 1.0, 11)[:, None] * np.array([0.0, 0.0, 0.02])  # 2 mm object steps
    o = TimingOptions(velocity_limit=10.0, acceleration_limit=100.0, object_acceleration_limit=0.01)
    assert fixed_rate_duration(Q, P, options=o) == pytest.approx(10 * math.sqrt(0.002 / 0.01), rel=1e-12)
    with pytest.raises(InvalidInputError):
        fixed_rate_duration(Q[:1], P[:1])
    with pytest.raises(InvalidInputError):
        fixed_rate_duration(Q, P[:-1])


def test_fixed_rate_duration_keeps_torques(robot):
    """With the robot, the segment time is the smallest that keeps the torques within the bound: the
    torques at a slightly shorter time exceed it (bisection to 2^-30), and gravity alone too high is inf."""
    Q, P, _ = make_path(robot, np.random.default_rng(3), 8, 0.2)
    o = TimingOptions(velocity_limit=10.0, acceleration_limit=1000.0, object_acceleration_limit=100.0,
                      torque_margin=0.3)
    T = fixed_rate_duration(Q, P, robot, o)
    assert fixed_rate_duration(Q, P, None, o) < T  # the torque bound is what limits here
    bound = o.torque_bound(np.array([robot.gravity_torques(q) for q in Q]))
    steps = np.diff(np.vstack([np.zeros(9), np.diff(Q, axis=0), np.zeros(9)]), axis=0)
    vel = np.vstack([np.diff(Q, axis=0), np.zeros(9)])

    def worst(h):
        return max(np.max(np.abs(robot.inverse_dynamics(q, v / h, a / h**2)) / bound) for q, v, a in zip(Q, vel, steps))

    dt = T / (len(Q) - 1)
    assert worst(dt) <= 1.0 < worst(0.999 * dt)
    assert fixed_rate_duration(Q, P, HeavyRobot(robot), o) == math.inf
