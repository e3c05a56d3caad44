"""Tests of rrc_opt.planning.alignment: the resting orientation nearest a goal, and the tilts and turns that
align a resting object with it."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rrc_opt import CUBE, CUBOID, InvalidInputError, sample_initial_pose
from rrc_opt.planning.alignment import ALIGN_MAX_YAW, alignment_steps, resting_orientation


def nearness(goal, R, long_axis):
    """How far the rotations ``R`` (one or many) are from ``goal`` as the level-4 cost measures it: (the angle
    between the long (y) axes for the cuboid, else 0; the rotation angle), vectorised."""
    angle = (goal.inv() * R).magnitude()
    if not long_axis:
        return np.zeros_like(angle), angle
    return np.arccos(np.clip(R.apply([0, 1, 0]) @ goal.apply([0, 1, 0]), -1, 1)), angle


def assert_none_nearer(goal, best, others, long_axis):
    """No rotation of ``others`` is nearer to ``goal`` than ``best``: by the first key, then by the second."""
    b_axis, b_angle = nearness(goal, best, long_axis)
    o_axis, o_angle = nearness(goal, others, long_axis)
    assert np.all(o_axis >= b_axis - 1e-9)
    tie = o_axis <= b_axis + 1e-9
    assert np.all(o_angle[tie] >= b_angle - 1e-9)


@pytest.mark.parametrize("obj", [CUBE, CUBOID], ids=["cube", "cuboid"])
def test_resting_orientation_is_nearest_resting_pose(obj):
    rng = np.random.default_rng(4)
    for _ in range(50):
        goal = Rotation.random(random_state=rng)
        q = resting_orientation(goal.as_quat(), obj)
        R = Rotation.from_quat(q)
        # It rests on a largest face: the centre height equals the smallest half size.
        assert np.abs(R.apply(np.diag(obj.half_size))[:, 2]).max() == pytest.approx(obj.min_height)
        # No sampled resting orientation is nearer to the goal, as the level-4 cost measures it: by the
        # rotation angle, for the cuboid by the long-axis angle (and then by the rotation angle).
        others = Rotation.from_quat([sample_initial_pose(obj, rng).orientation for _ in range(200)])
        assert_none_nearer(goal, R, others, obj.long_axis_cost)
        # Yaw only: the face down in the start stays down.
        start = Rotation.from_quat(sample_initial_pose(obj, rng).orientation)
        qy = Rotation.from_quat(resting_orientation(goal.as_quat(), obj, start.as_quat()))
        np.testing.assert_allclose(qy.inv().apply([0, 0, 1]), start.inv().apply([0, 0, 1]), atol=1e-9)
        # ... and no other yaw of it is nearer.
        yaws = Rotation.from_euler("z", np.linspace(0, 2 * np.pi, 73)[:, None]) * start
        assert_none_nearer(goal, qy, yaws, obj.long_axis_cost)


@pytest.mark.parametrize("obj", [CUBE, CUBOID], ids=["cube", "cuboid"])
def test_alignment_steps_are_tilts_and_bounded_turns_to_the_resting_target(obj):
    max_yaw = ALIGN_MAX_YAW[obj.name]
    rng = np.random.default_rng(8)
    counts = []
    for _ in range(60):
        start = Rotation.from_quat(sample_initial_pose(obj, rng).orientation)
        # (a measured start: off its resting orientation by a little)
        measured = Rotation.from_rotvec(rng.normal(scale=0.01, size=3)) * start
        goal = Rotation.random(random_state=rng)
        steps = alignment_steps(measured.as_quat(), goal.as_quat(), obj)
        snapped = Rotation.from_quat(resting_orientation(measured.as_quat(), obj))
        assert (snapped.inv() * start).magnitude() < 0.05  # the nearest resting orientation
        start = snapped
        face = None if not obj.long_axis_cost else start.as_quat()
        target = Rotation.from_quat(resting_orientation(goal.as_quat(), obj, face))
        counts.append(len(steps))
        if not steps:
            assert (target.inv() * start).magnitude() < 1e-6
            continue
        assert (Rotation.from_quat(steps[-1]).inv() * target).magnitude() < 1e-9
        prev, tilts = start, 0
        for q in steps:
            R = Rotation.from_quat(q)
            # It rests on a largest face.
            assert np.abs(R.apply(np.diag(obj.half_size))[:, 2]).max() == pytest.approx(obj.min_height)
            w = (R * prev.inv()).as_rotvec()  # world frame
            angle = np.linalg.norm(w)
            if abs(w[2]) > 1e-6 * max(angle, 1):  # a turn about the vertical
                assert np.linalg.norm(w[:2]) < 1e-6 and angle <= max_yaw + 1e-9
            else:  # a 90 degree tilt about a horizontal axis, one of the object's
                assert angle == pytest.approx(np.pi / 2) and not obj.long_axis_cost
                assert np.max(np.abs(prev.inv().apply(w / angle))) == pytest.approx(1.0)
                tilts += 1
            prev = R
        # At least as many tilts as the faces need: 0 (same face down), 1 (a neighbour) or 2 (the opposite
        # face); more only where they save turns about the vertical (at most 3).
        down = lambda r: np.round(r.inv().apply([0, 0, -1]))  # noqa: E731
        need = 0 if np.all(down(start) == down(target)) else (2 if np.all(down(start) == -down(target)) else 1)
        assert need <= tilts <= 3
    assert max(counts) <= (4 if not obj.long_axis_cost else 2)
    assert min(counts) >= 0 and np.mean(counts) > 1  # (the random goals need steps)


def test_alignment_steps_bad_input():
    q = [0, 0, 0, 1]
    for bad in (0.0, -0.1, np.inf, 4.0, True):
        with pytest.raises(InvalidInputError, match="max_yaw"):
            alignment_steps(q, q, CUBE, bad)
    with pytest.raises(InvalidInputError):
        alignment_steps([0, 0, 0, 0], q, CUBE)
