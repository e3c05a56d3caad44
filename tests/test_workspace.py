"""Tests of rrc_opt.workspace: the workspace test in its two forms, its bounds, and the start repair."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rrc_opt import CUBE, CUBOID, Pose
from rrc_opt.workspace import (
    ARENA_RADIUS,
    EPS,
    MAX_HEIGHT,
    START_SINK_TOLERANCE,
    in_workspace,
    repair_start,
    workspace_violation,
)

OBJECTS = pytest.mark.parametrize("obj", [CUBE, CUBOID], ids=["cube", "cuboid"])


def world_corners(obj, pose):
    """The object's eight corners in the world frame, through SciPy."""
    return Rotation.from_quat(pose.orientation).apply(obj.corners) + pose.position


def reference(obj, pose, floor_tol=0.0):
    """The workspace bounds computed here: (lowest corner ok, corner radius ok, centre height ok)."""
    C = world_corners(obj, pose)
    return (C[:, 2].min() >= -EPS - floor_tol, np.hypot(C[:, 0], C[:, 1]).max() <= ARENA_RADIUS + EPS,
            pose.position[2] <= MAX_HEIGHT + EPS)


def test_constants():
    assert ARENA_RADIUS == 0.195 and MAX_HEIGHT == 0.1 and EPS == 1e-6 and START_SINK_TOLERANCE == 0.002


@OBJECTS
@pytest.mark.parametrize("floor_tol", [0.0, START_SINK_TOLERANCE])
def test_both_forms_agree_with_the_bounds_on_random_poses(obj, floor_tol):
    rng = np.random.default_rng(1)
    seen = {True: 0, False: 0}
    messages = {"lowest corner": 0, "corner radius": 0, "centre z": 0}
    for _ in range(2000):
        pose = Pose(rng.uniform([-0.2, -0.2, -0.01], [0.2, 0.2, 0.12]), Rotation.random(random_state=rng).as_quat())
        ok = in_workspace(obj.corners, pose.position, pose.rotation, floor_tol)
        violation = workspace_violation(obj.corners, pose, floor_tol)
        assert isinstance(ok, bool) and isinstance(violation, str)
        assert ok == (violation == "")
        bounds = reference(obj, pose, floor_tol)
        assert ok == all(bounds)
        # The message names exactly the violated bounds.
        for name, good in zip(messages, bounds):
            assert (name in violation) == (not good), (violation, bounds)
            messages[name] += not good
        seen[ok] += 1
    assert min(seen.values()) > 100 and min(messages.values()) > 50  # every case is exercised


def at_radius(obj, r, z=None, yaw=0.0):
    """A pose of ``obj`` resting flat, turned by ``yaw`` about z, moved along x until its farthest corner is
    at radius ``r`` (bisection), at centre height ``z`` (default: resting on the floor)."""
    q = Rotation.from_euler("z", yaw).as_quat()
    C = Rotation.from_quat(q).apply(obj.corners)
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.hypot(C[:, 0] + mid, C[:, 1]).max() < r else (lo, mid)
    return Pose([lo, 0.0, obj.min_height if z is None else z], q)


@OBJECTS
@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_bounds_at_the_arena_radius(obj, yaw):
    for r, inside in ((ARENA_RADIUS - 1e-3, True), (ARENA_RADIUS, True), (ARENA_RADIUS + 0.5 * EPS, True),
                      (ARENA_RADIUS + 2 * EPS, False), (ARENA_RADIUS + 1e-3, False)):
        pose = at_radius(obj, r, yaw=yaw)
        assert np.hypot(*world_corners(obj, pose)[:, :2].T).max() == pytest.approx(r, abs=1e-12)
        assert in_workspace(obj.corners, pose.position, pose.rotation) is inside, r
        violation = workspace_violation(obj.corners, pose)
        assert (violation == "") is inside
        if not inside:
            assert violation.startswith("corner radius") and f"{r:.4f}" in violation and "0.195" in violation


@OBJECTS
def test_bounds_at_the_floor_and_the_height_limit(obj):
    h = obj.min_height
    for z, tol, inside in ((h, 0.0, True), (h - 0.5 * EPS, 0.0, True), (h - 2 * EPS, 0.0, False),
                           (h - 0.002, 0.002, True), (h - 0.002 - 2 * EPS, 0.002, False), (h + 0.01, 0.0, True)):
        pose = Pose([0.01, -0.02, z])
        assert in_workspace(obj.corners, pose.position, pose.rotation, tol) is inside, (z, tol)
        violation = workspace_violation(obj.corners, pose, tol)
        assert (violation == "") is inside
        if not inside:
            assert violation.startswith("lowest corner") and f"(>= {-tol if tol else 0.0:g})" in violation
    for z, inside in ((MAX_HEIGHT, True), (MAX_HEIGHT + 0.5 * EPS, True), (MAX_HEIGHT + 2 * EPS, False)):
        pose = Pose([0.0, 0.0, z])
        assert in_workspace(obj.corners, pose.position, pose.rotation) is inside
        assert (workspace_violation(obj.corners, pose) == "") is inside
    assert workspace_violation(obj.corners, Pose([0.0, 0.0, 0.2])) == "centre z = 0.2000 m (<= 0.1)"
    # Every bound at once.
    many = workspace_violation(obj.corners, Pose([0.5, 0.0, 0.2], Rotation.from_euler("x", 0.3).as_quat()), 0.0)
    assert many.count(",") == 1 and "corner radius" in many and "centre z" in many
    low = workspace_violation(obj.corners, Pose([0.5, 0.0, 0.0]))
    assert low.startswith("lowest corner") and "corner radius" in low


def sunk_and_out(obj, rng, sink, out):
    """A random resting orientation (tilted by up to 0.05 rad), its lowest corner ``sink`` below the floor and
    its farthest corner ``out`` beyond the arena radius, in a random direction."""
    rot = Rotation.from_rotvec(rng.normal(scale=0.02, size=3)) * Rotation.from_euler("z", rng.uniform(0, 2 * math.pi))
    if obj is CUBOID and rng.uniform() < 0.5:
        rot = rot * Rotation.from_euler("y", math.pi / 2)  # on another long face
    C = rot.apply(obj.corners)
    u = rng.normal(size=2)
    u /= np.linalg.norm(u)
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.hypot(*(C[:, :2] + mid * u).T).max() < ARENA_RADIUS + out else (lo, mid)
    return Pose([lo * u[0], lo * u[1], -C[:, 2].min() - sink], rot.as_quat())


@OBJECTS
def test_repair_moves_by_at_most_the_tolerance_into_the_workspace(obj):
    rng = np.random.default_rng(2)
    tol = START_SINK_TOLERANCE
    for case in range(300):
        sink = rng.uniform(1e-6, tol) if case % 3 != 1 else rng.uniform(-0.01, 0.0)
        out = rng.uniform(1e-6, tol) if case % 3 != 2 else rng.uniform(-0.01, 0.0)
        pose = sunk_and_out(obj, rng, sink, out)
        fixed = repair_start(obj.corners, pose)
        shift = fixed.position - pose.position
        np.testing.assert_allclose(fixed.orientation, pose.orientation, atol=1e-15)
        assert workspace_violation(obj.corners, fixed) == "", (sink, out, workspace_violation(obj.corners, fixed))
        # Lifted by the sink exactly (when it sank); moved in by the reach past the wall, up to 15 % more when
        # a second corner reaches past it after the first move (plus the 0.1 µm step it adds to land inside).
        assert shift[2] == pytest.approx(max(sink, 0.0), abs=1e-12)
        assert np.linalg.norm(shift[:2]) <= (1.15 * out + 1e-6 if out > 0 else 0.0)
        if out > 0:  # ... towards the arena centre
            assert np.linalg.norm(fixed.position[:2]) < np.linalg.norm(pose.position[:2])


@OBJECTS
def test_repair_leaves_poses_in_the_workspace_or_needing_more_unchanged(obj):
    rng = np.random.default_rng(3)
    tol = START_SINK_TOLERANCE
    for _ in range(100):
        inside = sunk_and_out(obj, rng, rng.uniform(-0.01, 0.0), rng.uniform(-0.01, 0.0))
        assert repair_start(obj.corners, inside) is inside
        for sink, out in ((rng.uniform(tol + 1e-5, 0.01), rng.uniform(-0.01, 0.0)),
                          (rng.uniform(-0.01, 0.0), rng.uniform(tol + 1e-5, 0.01)),
                          (rng.uniform(tol + 1e-5, 0.01), rng.uniform(tol + 1e-5, 0.01))):
            pose = sunk_and_out(obj, rng, sink, out)
            assert repair_start(obj.corners, pose) is pose, (sink, out)
        # One bound within the tolerance, the other beyond it: only the first is repaired.
        pose = sunk_and_out(obj, rng, rng.uniform(1e-5, tol), rng.uniform(tol + 1e-5, 0.01))
        fixed = repair_start(obj.corners, pose)
        np.testing.assert_array_equal(fixed.position[:2], pose.position[:2])
        assert world_corners(obj, fixed)[:, 2].min() == pytest.approx(0.0, abs=1e-12)
        pose = sunk_and_out(obj, rng, rng.uniform(tol + 1e-5, 0.01), rng.uniform(1e-5, tol))
        fixed = repair_start(obj.corners, pose)
        assert fixed.position[2] == pose.position[2]
        assert np.hypot(*world_corners(obj, fixed)[:, :2].T).max() <= ARENA_RADIUS
