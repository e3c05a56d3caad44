"""Seeded planning problems shared by the benchmarks.

The object starts near the centre, on the floor (as after the move-to-centre
primitive), with the fingers at the default configuration. For level 4 the
start is aligned with the goal on the floor: the cube by yaw and pitch (its
face nearest the goal's down face is down, as after the align-yaw and
align-pitch primitives), the cuboid by yaw only (align-pitch does not matter to
its cost). Other levels start at a random yaw.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from rrc_opt import Pose, State, TriFinger, sample_goal
from rrc_opt.model.objects import get_object
from rrc_opt.planning.alignment import resting_orientation


def problems(obj, level: int, n: int, seed0: int = 0, pitch_align: bool | None = None):
    """``n`` (state, goal) pairs for ``obj`` at ``level``, seeds ``seed0 .. seed0 + n - 1``."""
    obj = get_object(obj)
    q0 = TriFinger.load().default_q
    if pitch_align is None:
        pitch_align = not obj.long_axis_cost
    out = []
    for seed in range(seed0, seed0 + n):
        rng = np.random.default_rng(seed)
        goal = sample_goal(level, obj, rng)
        xy = rng.uniform(-0.02, 0.02, 2)
        if level == 4:
            face = None if pitch_align else Pose([0, 0, obj.min_height]).orientation
            q = resting_orientation(goal.pose.orientation, obj, face)
        else:
            q = Rotation.from_euler("z", rng.uniform(0, 2 * np.pi)).as_quat()
        out.append((State(q0, np.zeros(9), Pose([xy[0], xy[1], obj.min_height], q), obj), goal))
    return out
