"""Pushes: a planned push is reachable, on its line and free of collisions (checked again here by Coal's own
pair list), it ends with the object inside the arena; and in MuJoCo a cuboid lying where no grasp exists is
pushed out of that place and grasped."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rrc_opt import InvalidInputError, Pose
from rrc_opt.control import EpisodeOptions, plan_and_execute
from rrc_opt.model.objects import CUBOID
from rrc_opt.planning import Planner, PlanOptions
from rrc_opt.planning.push import PushOptions, plan_push
from rrc_opt.task import Goal, State
from rrc_opt.workspace import START_SINK_TOLERANCE, workspace_violation

Q_HOME = np.tile([0.0, 0.9, -1.7], 3)
# A cuboid lying near the rim in front of finger 0's base, its long axis 40 degrees off the tangent: finger 0
# alone reaches it, so no grasp of two or three fingertips exists there.
STUCK = Pose([0.041032439068888815, 0.14570581358184548, 0.01],
             [0.6438417265441085, 0.2923488176146799, 0.6438417265441087, -0.2923488176146799])


@pytest.fixture(scope="module")
def planner():
    return Planner("cuboid")


def test_no_grasp_exists_where_the_stuck_cuboid_lies(planner):
    sampler = planner.sampler(PlanOptions().grasp)
    assert not list(itertools.islice(sampler.sample(STUCK, Q_HOME, 0, budget=2.0), 1))


def test_a_planned_push_is_on_its_line_reachable_and_collision_free(planner):
    o = PushOptions()
    push = plan_push(planner.robot, planner.collision, STUCK, Q_HOME, options=o)
    assert push is not None
    robot, col, f = planner.robot, planner.collision, push.finger
    u = push.direction
    assert u[2] == 0.0 and np.linalg.norm(u) == pytest.approx(1.0)
    others = np.ones(9, bool)
    others[3 * f : 3 * f + 3] = False
    for q in (push.above, *push.path, push.back):  # the other fingers wait at home
        assert np.array_equal(q[others], Q_HOME[others]) and robot.within_limits(q)
    tips = np.array([robot.fingertip_positions(q)[f] for q in push.path])
    start = tips[0]
    s = (tips - start) @ u  # along the push: from 0 to its distance, evenly
    assert np.allclose(tips, start + np.outer(s, u), atol=1e-6)  # a straight horizontal line
    assert s[0] == 0.0 and s[-1] == pytest.approx(push.distance, abs=1e-6)
    assert np.all(np.diff(s) > 0) and np.max(np.diff(s)) <= o.step + 1e-9
    assert np.all(np.abs(np.diff(push.path, axis=0)) <= o.max_joint_step)
    assert robot.fingertip_positions(push.above)[f] == pytest.approx(start + [0, 0, o.lift], abs=1e-6)
    # Behind the object before the push: the gap to the nearest point of the box is the clearance.
    local = STUCK.rotation.T @ (start - STUCK.position)
    nearest = np.clip(local, -CUBOID.half_size, CUBOID.half_size)
    assert np.linalg.norm(local - nearest) - col.tip_radius == pytest.approx(o.clearance, abs=1e-6)
    # Coal's pair list, with the object where the push has carried it: only the pushing tip may touch it.
    tip_object = {(f"tip_{['0', '120', '240'][f]}", "object")}
    for q, si in zip(push.path, s):
        moved = Pose(STUCK.position + max(0.0, si - o.clearance) * u, STUCK.orientation)
        assert set(map(tuple, col.colliding_pairs(q, moved))) <= tip_object
    assert col.colliding_pairs(push.above, STUCK) == []
    end = Pose(STUCK.position + (push.distance - o.clearance) * u, STUCK.orientation)
    assert workspace_violation(CUBOID.corners, end, START_SINK_TOLERANCE) == ""


def test_no_push_near_the_target_and_bad_options_are_refused(planner):
    near = Pose([0.03, 0.02, 0.01], STUCK.orientation)
    assert plan_push(planner.robot, planner.collision, near, Q_HOME) is None
    for bad in ({"speed": 0.0}, {"angles": ()}, {"side_distance": 0.2, "max_distance": 0.1}, {"max_pushes": 1.5},
                {"step": -1.0}):
        with pytest.raises(InvalidInputError):
            PushOptions(**bad)
    with pytest.raises(InvalidInputError):
        plan_push(planner.robot, planner.collision, STUCK, Q_HOME, target=(0.0, np.nan))


def _pushed_and_grasped(start: Pose, goal: Goal, duration: float, within: float):
    """The episode from the cuboid at ``start``: it pushes the object, then grasps it within ``within`` [s]."""
    state = State(Q_HOME, np.zeros(9), start, CUBOID)
    res = plan_and_execute(state, goal, options=EpisodeOptions(duration=duration, stop_at="grasped"))
    assert any(e.startswith("push 1:") for _, e in res.events)
    t_grasp = [t for t, e in res.events if e == "grasped"]
    assert t_grasp and t_grasp[0] < within
    return res


def _waits_without_pushes(start: Pose, goal: Goal, duration: float) -> None:
    """Without pushes the loop only waits: the object is never grasped and stays where it is."""
    state = State(Q_HOME, np.zeros(9), start, CUBOID)
    idle = plan_and_execute(state, goal, options=EpisodeOptions(duration=duration, stop_at="grasped",
                                                                push=PushOptions(max_pushes=0)))
    assert "grasped" not in [e for _, e in idle.events]
    assert np.allclose(idle.final_pose.position, start.position, atol=0.002)


def test_a_cuboid_where_no_grasp_exists_is_pushed_and_grasped():
    goal = Goal(Pose([0.0, 0.0, 0.06], [0.0, 0.0, 0.9165206239114964, 0.3999874322336658]), 2, CUBOID)
    res = _pushed_and_grasped(STUCK, goal, 20.0, 10.0)
    assert np.hypot(*res.final_pose.position[:2]) < np.hypot(*STUCK.position[:2]) - 0.03
    _waits_without_pushes(STUCK, goal, 8.0)


# A cuboid standing on an end by the rim (the start of "anywhere" cuboid level 1 #14): no grasp exists, and a
# push at the height of its centre would take the pushing finger's links through it or the wall.
STANDING = Pose([0.04411255702688836, -0.17486507672559318, 0.04],
                [-0.34108812652099546, 0.6194020422523624, 0.6194020422523624, -0.3410881265209955])


def test_a_standing_cuboid_is_pushed_near_its_top_on_a_way_that_clears_it(planner):
    o = PushOptions()
    robot, col = planner.robot, planner.collision
    sampler = planner.sampler(PlanOptions().grasp)
    assert not list(itertools.islice(sampler.sample(STANDING, Q_HOME, 0, budget=2.0), 1))
    top = float(np.max(STANDING.rotation @ CUBOID.corners.T, axis=1)[2] + STANDING.position[2])
    assert top == pytest.approx(0.08)
    push = plan_push(robot, col, STANDING, Q_HOME, options=o)
    assert push is not None
    f = push.finger
    start = robot.fingertip_positions(push.path[0])[f]
    assert start[2] == pytest.approx(top - o.top_offset, abs=1e-6)  # near the top, not at the centre
    assert robot.fingertip_positions(push.above)[f] == pytest.approx(start + [0, 0, o.lift], abs=1e-6)
    # The way from home to above the start and down, in joint space, at 200 points per leg: no pair of Coal's
    # list collides (the object where it stands) and no link crosses the wall.
    for a, b in itertools.pairwise([Q_HOME, push.above, push.path[0]]):
        for s in np.linspace(0.0, 1.0, 200):
            assert col.colliding_pairs(a + s * (b - a), STANDING) == []


def test_a_standing_cuboid_where_no_grasp_exists_is_toppled_and_grasped():
    goal = Goal(Pose([-0.019474229986446632, -0.13333506079686713, 0.01], [0.0, 0.0, 0.8616462888591595,
                                                                           0.5075092835557177]), 1, CUBOID)
    res = _pushed_and_grasped(STANDING, goal, 12.0, 10.0)
    long_axis = res.final_pose.rotation[:, 1]
    assert abs(long_axis[2]) < 0.3  # it no longer stands


# A cuboid leaning on the wall's step, its upper end over the wall (where cuboid level 4 #18 came to rest after
# a drop): outside the workspace, so no plan starts from here.
LEANING = Pose([0.1657129, -0.03090552, 0.03225246],
               [0.7439469202403712, 0.5868928789367016, 0.2124348417910655, 0.23868633499105446])


def test_a_cuboid_leaning_on_the_wall_is_pushed_off_it_and_grasped():
    assert workspace_violation(CUBOID.corners, LEANING, START_SINK_TOLERANCE) != ""
    goal = Goal(Pose([0.0, 0.0, 0.06], [0.0, 0.0, 0.0, 1.0]), 2, CUBOID)
    _pushed_and_grasped(LEANING, goal, 25.0, 25.0)
    _waits_without_pushes(LEANING, goal, 6.0)


# A cuboid lying with an end against the wall (where cuboid level 4 #7 came to rest after a drop): no grasp
# exists, and the one finger that reaches it cannot come down behind it, nor beside its centre (its lower link
# would cross the wall), only beside a point nearer its inner end.
AT_WALL = Pose([-0.14912, -0.05649, 0.01], [0.0, 0.0, -0.8616823050101011, 0.5074481305832933])


def test_a_cuboid_with_an_end_at_the_wall_is_pushed_beside_its_inner_end(planner):
    robot, col = planner.robot, planner.collision
    corners = AT_WALL.rotation @ CUBOID.corners.T + AT_WALL.position[:, None]
    assert np.max(np.hypot(corners[0], corners[1])) > 0.194  # an end at the wall (inner radius 0.195 m)
    sampler = planner.sampler(PlanOptions().grasp)
    assert not list(itertools.islice(sampler.sample(AT_WALL, Q_HOME, 0, budget=2.0), 1))
    assert plan_push(robot, col, AT_WALL, Q_HOME, options=PushOptions(offsets=())) is None
    o = PushOptions()
    push = plan_push(robot, col, AT_WALL, Q_HOME, options=o)
    assert push is not None
    start = robot.fingertip_positions(push.path[0])[push.finger]
    # Its line passes a point of the long axis at one of the offsets, not the centre.
    axis = AT_WALL.rotation[:, 1]  # the cuboid's long axis (0.04 m half length), horizontal here
    rel = start - AT_WALL.position
    u = push.direction
    # Where the line start + t u meets the long axis: solve rel + t u = s axis in the horizontal plane.
    _, s = np.linalg.solve(np.column_stack([u[:2], -axis[:2]]), -rel[:2])
    assert min(abs(abs(s) - f * 0.04) for f in o.offsets) < 1e-6


def test_a_cuboid_with_an_end_at_the_wall_is_grasped_within_10_s():
    _pushed_and_grasped(AT_WALL, Goal(Pose([0.0, 0.0, 0.06], [0.0, 0.0, 0.0, 1.0]), 2, CUBOID), 10.0, 10.0)
