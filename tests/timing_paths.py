"""Test paths and independent checks shared by the timing tests (joint paths, torques, object accelerations)."""

import math

import numpy as np

from rrc_opt import geometry as se3
from rrc_opt.traj.timing import TimingOptions

H = 1e-3  # sample period [s]
TAU_MAX = 0.396  # robot torque limit [N m]
# A joint box where gravity needs at most ~0.21 N m, below every torque bound used here.
BOX_LO = np.tile([0.3, 0.3, -2.2], 3)
BOX_HI = np.tile([0.7, 0.8, -1.2], 3)

OPTIONS = {
    "default": TimingOptions(),
    "torque_bound": TimingOptions(torque_margin=0.15, velocity_limit=6.0, acceleration_limit=60.0),
    "fast": TimingOptions(velocity_limit=10.0, acceleration_limit=100.0, object_acceleration_limit=5.0),
}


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


def straight_line(n=20):
    """A straight joint-space line on which joint 4 travels farthest (D = 0.5 rad), the object at rest."""
    q0, q1 = np.tile([0.3, 0.4, -2.0], 3), np.tile([0.7, 0.6, -1.6], 3)
    q1[4] = 0.9
    Q = q0 + np.linspace(0.0, 1.0, n)[:, None] * (q1 - q0)
    return Q, np.zeros((n, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), q0, q1


def torques(robot, S):
    """(m, 9) inverse-dynamics torques [N m] of the samples ``S``."""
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


class HeavyRobot:
    """The robot with 0.5 N m more on every joint: no timing can meet the torque bounds."""

    def __init__(self, robot):
        self._robot, self.lower, self.upper = robot, robot.lower, robot.upper

    def gravity_torques(self, q):
        return self._robot.gravity_torques(q) + 0.5

    def inverse_dynamics(self, q, dq, ddq):
        return self._robot.inverse_dynamics(q, dq, ddq) + 0.5
