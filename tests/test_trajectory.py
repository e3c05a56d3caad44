"""The timed path: evaluation, derivatives, the path parameter and its inverse, sampling."""

import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from timing_paths import make_path

from rrc_opt import InvalidInputError
from rrc_opt.traj.timing import time_parametrize
from rrc_opt.traj.trajectory import Trajectory


def line_trajectory(**timing):
    """A straight joint line q(s) = q0 + s (q1 - q0) and object line p(s) = s (0.1, 0, 0), a quarter turn
    about z, timed by ``timing`` (grid and sd, or smooth_duration)."""
    q0, q1 = np.zeros(9), np.linspace(0.1, 0.9, 9)
    knots = np.array([0.0, 0.5, 1.0])
    Q = q0 + knots[:, None] * (q1 - q0)
    P = knots[:, None] * np.array([0.1, 0.0, 0.0])
    half = np.pi / 4 * knots  # half angles of 0, 45 and 90 degrees about z
    R = np.stack([np.zeros(3), np.zeros(3), np.sin(half), np.cos(half)], axis=1)
    traj = Trajectory(CubicSpline(knots, Q, bc_type="natural"), CubicSpline(knots, P, bc_type="natural"), knots, R,
                      knots, **timing)
    return traj, q0, q1


def test_grid_timing_closed_form():
    """sd = (0, 1, 0) on the grid (0, 0.5, 1): accelerate at 1/s^2 for 1 s, then brake: s = t^2 / 2, then
    s = 1 - (2 - t)^2 / 2; duration 2 s."""
    traj, q0, q1 = line_trajectory(grid=np.array([0.0, 0.5, 1.0]), sd=np.array([0.0, 1.0, 0.0]))
    assert traj.duration == pytest.approx(2.0, rel=1e-15)
    np.testing.assert_allclose(traj.grid_times, [0.0, 1.0, 2.0], rtol=0, atol=1e-15)
    t = np.linspace(0.0, 2.0, 41)
    s_ref = np.where(t <= 1.0, t**2 / 2, 1.0 - (2.0 - t) ** 2 / 2)
    sd_ref = np.where(t <= 1.0, t, 2.0 - t)
    sdd_ref = np.where(t < 1.0, 1.0, -1.0)
    s, sd, sdd = traj.path_state(t)
    np.testing.assert_allclose(s, s_ref, atol=1e-15)
    np.testing.assert_allclose(sd, sd_ref, atol=1e-15)
    np.testing.assert_allclose(sdd, sdd_ref, atol=1e-15)
    np.testing.assert_allclose(traj.time_at(s_ref), t, atol=1e-7)  # sqrt near the rest points
    np.testing.assert_allclose(traj.q(t), q0 + np.outer(s_ref, q1 - q0), atol=1e-14)
    np.testing.assert_allclose(traj.dq(t), np.outer(sd_ref, q1 - q0), atol=1e-14)
    np.testing.assert_allclose(traj.ddq(t), np.outer(sdd_ref, q1 - q0), atol=1e-13)
    p, r = traj.object_pose(t)
    np.testing.assert_allclose(p, np.outer(s_ref, [0.1, 0.0, 0.0]), atol=1e-15)
    # Orientation: the slerp between the waypoints, here a turn about z by s * 90 degrees.
    angle = s_ref * np.pi / 2
    np.testing.assert_allclose(np.abs(r[:, 3]), np.cos(angle / 2), atol=1e-12)
    np.testing.assert_allclose(np.abs(r[:, 2]), np.sin(angle / 2), atol=1e-12)
    np.testing.assert_allclose(traj.waypoint_times, [0.0, 1.0, 2.0], atol=1e-15)
    assert repr(traj) == "Trajectory(duration=2 s, grid=3, waypoints=3)"


def test_smooth_timing_closed_form():
    """The minimum-jerk law of duration T: s(T / 2) = 1 / 2, sd(T / 2) = 1.875 / T, rest at both ends."""
    T = 1.6
    traj, q0, q1 = line_trajectory(smooth_duration=T)
    assert traj.duration == T and len(traj.grid) == 201
    s, sd, sdd = traj.path_state(np.array([0.0, T / 2, T]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0], atol=1e-15)
    np.testing.assert_allclose(sd, [0.0, 1.875 / T, 0.0], atol=1e-15)
    np.testing.assert_allclose(sdd, 0.0, atol=1e-14)
    u = np.linspace(0.0, 1.0, 37)
    np.testing.assert_allclose(traj.time_at(10 * u**3 - 15 * u**4 + 6 * u**5), u * T, atol=1e-9)
    np.testing.assert_allclose(traj.dq(T / 2), 1.875 / T * (q1 - q0), atol=1e-14)


def test_retimed_is_the_same_path_on_the_minimum_jerk_law():
    """A grid-timed trajectory retimed to T: the path of the original at every s, the minimum-jerk law's
    closed form in time (s(T / 2) = 1 / 2, sd(T / 2) = 1.875 / T), at rest at both ends."""
    traj = line_trajectory(grid=np.array([0.0, 0.5, 1.0]), sd=np.array([0.0, 1.0, 0.0]))[0]
    T = 0.5
    fast = traj.retimed(T)
    assert fast.duration == T and traj.duration == pytest.approx(2.0)
    t = np.linspace(0.0, T, 23)
    s = fast.path_state(t)[0]
    np.testing.assert_allclose(fast.q(t), traj.q(traj.time_at(s)), atol=1e-9)
    p_fast, r_fast = fast.object_pose(t)
    p, r = traj.object_pose(traj.time_at(s))
    np.testing.assert_allclose(p_fast, p, atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(r_fast * r, axis=1)), 1.0, atol=1e-9)
    s_mid, sd_mid, _ = fast.path_state(T / 2)
    assert s_mid == pytest.approx(0.5, abs=1e-15) and sd_mid == pytest.approx(1.875 / T, abs=1e-12)
    np.testing.assert_allclose(fast.dq(np.array([0.0, T])), 0.0, atol=1e-14)
    for bad in (0.0, -1.0, math.nan, "1"):
        with pytest.raises(InvalidInputError):
            traj.retimed(bad)


def test_constructor_needs_one_timing():
    grid, sd = np.array([0.0, 0.5, 1.0]), np.array([0.0, 1.0, 0.0])
    for timing in ({}, {"grid": grid}, {"sd": sd}, {"grid": grid, "sd": sd, "smooth_duration": 1.0},
                   {"grid": grid, "smooth_duration": 1.0}):
        with pytest.raises(InvalidInputError):
            line_trajectory(**timing)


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
    s, sd, _ = traj.path_state(t)
    np.testing.assert_allclose(traj.time_at(s), t, atol=1e-12)
    np.testing.assert_allclose(sd, (traj.path_state(t + h)[0] - traj.path_state(t - h)[0]) / (2 * h),
                               rtol=1e-6, atol=1e-9)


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


def test_samples_agree_with_evaluation(robot):
    Q, P, R = make_path(robot, np.random.default_rng(8), 12, 0.2)
    traj = time_parametrize(Q, P, R, robot).trajectory
    S = traj.sample(rate=500.0)
    assert set(S) == {"t", "q", "dq", "ddq", "positions", "quaternions"}
    for key, f in (("q", traj.q), ("dq", traj.dq), ("ddq", traj.ddq)):
        np.testing.assert_allclose(S[key], f(S["t"]), rtol=0, atol=1e-15)
    p, r = traj.object_pose(S["t"])
    np.testing.assert_allclose(S["positions"], p, rtol=0, atol=1e-15)
    np.testing.assert_allclose(S["quaternions"], r, rtol=0, atol=1e-15)
