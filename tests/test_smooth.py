"""The minimum-jerk profile: the law itself, its shortest duration, and the timed path at 1 kHz."""

import dataclasses
import math

import numpy as np
import pytest
from timing_paths import OPTIONS, TAU_MAX, make_path, object_accelerations, straight_line, torques

from rrc_opt.traj.smooth import min_jerk
from rrc_opt.traj.timing import TimingOptions, time_parametrize


def test_min_jerk_law():
    """s = 10 u^3 - 15 u^4 + 6 u^5 with u = t / T: rest to rest, symmetric, peaks 1.875 / T and
    10 / sqrt(3) / T^2 (at u = 1/2 and u = 1/2 -+ sqrt(3) / 6); derivatives by central differences."""
    T = 2.5
    u = np.linspace(0.0, 1.0, 2001)
    s, sd, sdd = min_jerk(u, T)
    np.testing.assert_allclose(s, 10 * u**3 - 15 * u**4 + 6 * u**5, rtol=0, atol=1e-14)
    np.testing.assert_allclose(s + s[::-1], 1.0, atol=1e-14)
    np.testing.assert_allclose([s[0], s[-1], sd[0], sd[-1], sdd[0], sdd[-1]], [0, 1, 0, 0, 0, 0], atol=1e-15)
    assert sd.max() == pytest.approx(1.875 / T, rel=1e-12)
    a = 0.5 - math.sqrt(3) / 6
    assert float(min_jerk(a, T)[2]) == pytest.approx(10 / math.sqrt(3) / T**2, rel=1e-12)
    assert np.abs(sdd).max() <= 10 / math.sqrt(3) / T**2 * (1 + 1e-12)
    h = 1e-6
    uu = np.linspace(0.05, 0.95, 19)
    np.testing.assert_allclose(min_jerk(uu, T)[1], (min_jerk(uu + h, T)[0] - min_jerk(uu - h, T)[0]) / (2 * h * T),
                               rtol=1e-7)
    np.testing.assert_allclose(min_jerk(uu, T)[2], (min_jerk(uu + h, T)[1] - min_jerk(uu - h, T)[1]) / (2 * h * T),
                               rtol=1e-6, atol=1e-9)
    assert min_jerk(0.5, T)[0].shape == ()


@pytest.mark.parametrize("opt", list(OPTIONS))
@pytest.mark.parametrize("n, amp, seed", [(10, 0.0, 0), (50, 0.3, 3)])
def test_smooth_profile_at_1khz(robot, opt, n, amp, seed):
    options = dataclasses.replace(OPTIONS[opt], profile="smooth")
    Q, P, R = make_path(robot, np.random.default_rng(seed), n, amp)
    res = time_parametrize(Q, P, R, robot, options)
    assert res.found, res.status
    assert res.status == "ok"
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
             np.abs(tau).max() / (TAU_MAX - options.torque_margin),
             np.abs(acc).max() / options.object_acceleration_limit]
    assert max(usage) <= 1.01 and max(usage) >= 0.98
    # Never faster than the time-optimal profile under the same limits; much smoother.
    fast = time_parametrize(Q, P, R, robot, OPTIONS[opt]).trajectory
    assert traj.duration >= 0.999 * fast.duration

    def jerk(S):
        return np.sqrt(np.mean((np.diff(S["ddq"], axis=0) / np.diff(S["t"])[:, None]) ** 2))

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
    Q, P, R, _, _ = straight_line(20)  # D = 0.5 rad on joint 4
    for v, a in ((2.0, 20.0), (10.0, 5.0)):
        res = time_parametrize(Q, P, R, robot, TimingOptions(velocity_limit=v, acceleration_limit=a, use_torque=False,
                                                             profile="smooth"))
        assert res.trajectory.duration == pytest.approx(max(1.875 * 0.5 / v, math.sqrt(10 / math.sqrt(3) * 0.5 / a)),
                                                        rel=1e-4)
