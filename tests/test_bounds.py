"""The lower bound of an episode's cost: the closed form on known motions, and no episode beats it."""

import math

import numpy as np
import pytest

from rrc_opt import CUBE, Goal, Pose, State
from rrc_opt.evaluation.bounds import TIP_SPEED_LIMIT, lower_bound
from rrc_opt.task import goal_cost
from rrc_opt.traj.timing import TimingOptions


def test_bound_of_a_straight_carry_is_the_bang_bang_closed_form(robot):
    """A cube 0.1 m from its goal along x with the fingertips touching it: no approach, the carry takes
    2 sqrt(d / a), and the summed cost is that of the distance left along the bang-bang motion."""
    start = Pose([0.0, 0.0, CUBE.min_height])
    goal = Goal(Pose([0.1, 0.0, CUBE.min_height]), 1, CUBE)
    state = State(robot.default_q, np.zeros(9), start, CUBE)
    tips = np.array([[CUBE.half_size[0], 0.0, CUBE.min_height], [0.0, 0.05, 0.2], [0.0, -0.05, 0.2]])
    b = lower_bound(state, goal, tips, duration=2.0, timing=TimingOptions(object_acceleration_limit=2.0))
    assert b.approach_time == 0.0
    assert b.carry_time == pytest.approx(2 * math.sqrt(0.1 / 2.0))
    dt, T, a, c0 = 1e-3, b.carry_time, 2.0, goal_cost(goal)(start.position, start.orientation)
    t = np.arange(1, 2001) * dt
    covered = np.where(t < T / 2, 0.5 * a * t**2, 0.1 - 0.5 * a * np.maximum(T - t, 0) ** 2)
    expected = -c0 * np.sum(np.clip(1 - covered / 0.1, 0, 1))
    assert b.reward == pytest.approx(expected, rel=1e-9)


def test_the_approach_counts_at_the_start_cost(robot):
    start = Pose([0.0, 0.0, CUBE.min_height])
    goal = Goal(Pose([0.0, 0.0, CUBE.min_height + 0.05]), 2, CUBE)
    state = State(robot.default_q, np.zeros(9), start, CUBE)
    tips = robot.fingertip_positions(robot.default_q)
    b = lower_bound(state, goal, tips, duration=1.0)
    local = (tips - start.position) @ start.rotation
    gap = np.min(np.linalg.norm(np.maximum(np.abs(local) - CUBE.half_size, 0), axis=1))
    assert b.approach_time == pytest.approx(gap / TIP_SPEED_LIMIT)
    c0 = goal_cost(goal)(start.position, start.orientation)
    assert b.reward <= -c0 * math.ceil(b.approach_time / 1e-3) + 1e-9


def test_no_episode_beats_its_bound(robot):
    """Short episodes of the sweep: every reward is at most its bound (a ratio of at least 1)."""
    from rrc_opt.evaluation import EpisodeSpec, run_episode

    for level in (2, 4):
        row = run_episode(EpisodeSpec("cube", level, 0, duration=3.0))
        assert row["status"] == "ok"
        assert row["reward"] <= row["reward_bound"] < 0
