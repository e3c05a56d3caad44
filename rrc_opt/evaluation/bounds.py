"""A lower bound on the cost of an episode: the reward no motion within the limits can beat.

From the start, the fingertips must first reach the object: at least the distance from the nearest
fingertip (at the start joints) to the object's surface, at the largest fingertip speed the joint speed
limit allows (10 rad/s times the longest lever from a joint axis to a fingertip, 0.3 m: a generous bound);
the object does not move meanwhile. Then the object is carried to the goal position with each axis of its
acceleration bounded by ``object_acceleration_limit`` (the bound the planner's timing keeps): the fastest
such motion is bang-bang along the straight line, of duration ``2 sqrt(d / a)`` with ``a`` the acceleration
along the line that keeps every axis within the bound. Its position cost falls in proportion to the
distance left; the orientation part of the level-4 cost is taken to vanish once the approach is over (no
bound on turning is assumed, so the bound holds whatever the turn).

The bound reward is minus the per-step cost summed over that motion and zero afterwards, over the
episode's steps; every episode's reward is at most it (a ratio ``reward / bound`` >= 1, the nearer 1 the
nearer the physical limit).
"""

from __future__ import annotations

import math

import numpy as np

from ..task import Goal, State, goal_cost
from ..traj.timing import TimingOptions

__all__ = ["LowerBound", "lower_bound", "TIP_SPEED_LIMIT"]

TIP_SPEED_LIMIT = 10.0 * 0.3
"""Largest fingertip speed [m/s]: the joint speed limit (10 rad/s) times a lever above the finger's reach."""


class LowerBound:
    """The bound of one problem: ``approach_time`` [s] before the object can move, ``carry_time`` [s] of the
    fastest carry, and ``reward`` over ``duration`` [s] (negative: minus the least summed cost)."""

    __slots__ = ("approach_time", "carry_time", "duration", "reward")

    def __init__(self, approach_time: float, carry_time: float, reward: float, duration: float) -> None:
        self.approach_time, self.carry_time, self.reward, self.duration = approach_time, carry_time, reward, duration

    def __repr__(self) -> str:
        return (f"LowerBound(approach_time={self.approach_time:.3f} s, carry_time={self.carry_time:.3f} s, "
                f"reward={self.reward:.1f} over {self.duration:g} s)")


def lower_bound(state: State, goal: Goal, tips: np.ndarray, duration: float = 120.0, dt: float = 1e-3,
                timing: TimingOptions | None = None) -> LowerBound:
    """The :class:`LowerBound` of moving the object of ``state`` to ``goal`` (see the module docstring).

    Args:
        state: the start (the object's pose); goal: the goal.
        tips: (3, 3) fingertip positions [m] at the start joints (``TriFinger.fingertip_positions``).
        duration: episode length [s]; dt: control period [s].
        timing: the limits (``object_acceleration_limit``; default ``TimingOptions()``).
    """
    opts = TimingOptions() if timing is None else timing
    pose, obj = state.object_pose, state.obj
    local = (np.asarray(tips, dtype=float) - pose.position) @ pose.rotation
    outside = np.maximum(np.abs(local) - obj.half_size, 0.0)
    gap = float(np.min(np.linalg.norm(outside, axis=1)))
    t_approach = gap / TIP_SPEED_LIMIT
    d_vec = goal.pose.position - pose.position
    d = float(np.linalg.norm(d_vec))
    cost = goal_cost(goal)
    c0 = cost(pose.position, pose.orientation)
    steps = int(round(duration / dt))
    n_approach = min(steps, int(math.ceil(t_approach / dt)))
    total = c0 * n_approach
    if d > 0.0 and steps > n_approach:
        a = opts.object_acceleration_limit / float(np.max(np.abs(d_vec) / d))  # along the line, every axis <= limit
        T = 2.0 * math.sqrt(d / a)
        t = np.arange(1, steps - n_approach + 1) * dt
        # Distance covered by the bang-bang motion, as a share of d.
        half = T / 2.0
        covered = np.where(t < half, 0.5 * a * t**2, d - 0.5 * a * np.maximum(T - t, 0.0) ** 2) / d
        left = 1.0 - np.clip(covered, 0.0, 1.0)
        moving = left > 0.0
        # The position cost along the straight line falls with the distance left; the orientation part, at
        # level 4 half the cost, is taken as zero.
        p0 = cost(pose.position, goal.pose.orientation if goal.level == 4 else pose.orientation)
        total += float(np.sum(left[moving])) * p0
    else:
        T = 0.0
    return LowerBound(t_approach, T, -total, duration)
