"""The organisers' simulator as a second platform: kinematics, goals and reward against theirs, an episode.

Needs the ``pybullet`` extra (``trifinger_simulation``); CI installs it with the test extra.
"""

import json

import numpy as np
import pytest

from rrc_opt import CUBE, CUBOID, Goal, Pose, State, evaluate_state
from rrc_opt.control.episode import plan_and_execute
from rrc_opt.control.options import EpisodeOptions
from rrc_opt.errors import InvalidInputError
from rrc_opt.evaluation.problems import episode_problem
from rrc_opt.model.mujoco_scene import build_scene
from rrc_opt.model.platform import Platform, make_platform
from rrc_opt.model.trifinger import JOINT_LOWER, JOINT_UPPER
from rrc_opt.planning import PlanOptions

pytest.importorskip("trifinger_simulation")
from trifinger_simulation.tasks import move_cube, move_cuboid

from rrc_opt.model.pybullet_platform import PyBulletPlatform


@pytest.fixture(scope="module")
def cube_platform():
    return PyBulletPlatform("cube")


def test_both_platforms_implement_the_interface(cube_platform):
    assert isinstance(cube_platform, Platform)
    assert isinstance(build_scene("cube"), Platform)
    assert isinstance(make_platform("pybullet", CUBOID), PyBulletPlatform)
    with pytest.raises(InvalidInputError):
        make_platform("gazebo", CUBE)
    with pytest.raises(InvalidInputError):
        EpisodeOptions(platform="gazebo")


def test_fingertips_agree_with_the_mujoco_scene(cube_platform):
    scene = build_scene("cube")
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(20):
        q = rng.uniform(JOINT_LOWER, JOINT_UPPER)
        cube_platform.reset(q)
        scene.reset(q)
        worst = max(worst, float(np.abs(cube_platform.fingertip_positions() - scene.fingertip_positions()).max()))
        assert np.array_equal(cube_platform.joint_positions(), q)
    assert worst <= 1e-6


def test_the_object_pose_is_seen_late_at_10_hz(cube_platform):
    """A capture every 100 steps, seen 90 steps after the step it was taken in: after n steps the pose seen
    is that after a multiple of 100 steps, 91-190 steps ago."""
    robot_q = np.tile([0.0, 0.9, -1.7], 3)
    cube_platform.reset(robot_q, object_pose=Pose([0.05, 0.0, 0.0325]))
    ages, stamps = [], []
    true = [cube_platform.true_object_pose()]  # after 0, 1, 2, ... steps (the unpowered fingers fall on the cube)
    for _ in range(400):
        cube_platform.step(1)
        true.append(cube_platform.true_object_pose())
        ages.append(round((cube_platform.time - cube_platform.observed_at) * 1000))
        stamps.append(round(cube_platform.observed_at * 1000))
        seen = cube_platform.object_pose()
        assert np.array_equal(seen.position, true[stamps[-1]].position)  # the pose after that many steps
    assert min(ages[200:]) == 91 and max(ages[200:]) == 190
    assert set(stamps) == {0, 100, 200, 300}
    assert np.linalg.norm(true[-1].position - true[0].position) > 1e-3  # it moved: the test can tell


@pytest.mark.parametrize("obj, task", [("cube", move_cube), ("cuboid", move_cuboid)])
def test_goals_and_costs_agree_with_the_organisers(obj, task):
    rng = np.random.default_rng(5)
    spec = CUBE if obj == "cube" else CUBOID
    for level in (1, 2, 3, 4):
        for _ in range(25):
            g = rrc_goal(level, spec, rng)
            theirs_goal = task.Pose(g.pose.position, g.pose.orientation)
            p = Pose(rng.uniform([-0.1, -0.1, 0.01], [0.1, 0.1, 0.1]), _random_quat(rng))
            theirs_pose = task.Pose(p.position, p.orientation)
            assert evaluate_state(g, p) == pytest.approx(task.evaluate_state(theirs_goal, theirs_pose, level),
                                                         abs=1e-8)


def rrc_goal(level, spec, rng):
    from rrc_opt import sample_goal

    return sample_goal(level, spec, rng)


def _random_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


@pytest.mark.parametrize("level", [1, 2, 3, 4])
def test_goal_json_in_both_formats_is_read_and_written_back_unchanged(level, tmp_path):
    move_cube.seed(level)
    theirs = move_cube.sample_goal(level)
    bare = move_cube.goal_to_json(theirs)
    goal = Goal.from_json(bare, "cube", level=level)
    assert json.loads(goal.to_json(bare=True)) == json.loads(bare)  # the same numbers (0 and 0.0 alike)
    assert goal.level == level
    full = json.dumps({"difficulty": level, "goal": json.loads(bare)})
    path = tmp_path / "goal.json"
    path.write_text(full)
    assert json.loads(Goal.from_json(path).to_json()) == json.loads(full)
    with pytest.raises(InvalidInputError, match="level"):
        Goal.from_json(bare, "cube")  # a bare pose carries no difficulty
    with pytest.raises(InvalidInputError, match="difficulty"):
        Goal.from_json(full, "cube", level=level % 4 + 1)


def test_an_episode_runs_on_pybullet_and_its_reward_is_the_organisers_cost(cube_platform):
    """4 s at level 4: grasped and carried without a false drop (the pose seen is late), and the reward is
    minus the organisers' evaluate_state summed over every step, on the true pose."""
    state, goal = episode_problem("cube", 4, 0)
    rows = []
    advance = cube_platform.advance

    def recording(n, increment, poses):
        advance(n, increment, poses)
        rows.extend(poses[:n].copy())

    cube_platform.advance = recording
    try:
        res = plan_and_execute(state, goal, options=EpisodeOptions(duration=4.0, plan=PlanOptions(seed=0)),
                               platform=cube_platform)
    finally:
        del cube_platform.advance
    assert res.steps == 4000 and len(rows) == 4000
    assert any(text == "grasped" for _, text in res.events) and res.drops == 0
    theirs_goal = move_cube.Pose(goal.pose.position, goal.pose.orientation)
    theirs = [move_cube.evaluate_state(theirs_goal, move_cube.Pose(r[:3], np.r_[r[4:7], r[3]]), 4) for r in rows]
    assert -res.reward == pytest.approx(sum(theirs), rel=1e-9)
    assert res.final_cost == pytest.approx(theirs[-1], abs=1e-9)
    moved = np.linalg.norm(rows[-1][:3] - state.object_pose.position)
    assert moved > 0.01  # the object was carried


def test_plan_and_execute_takes_a_platform_by_name():
    state, goal = episode_problem("cuboid", 2, 1)
    res = plan_and_execute(State(state.q, state.dq, state.object_pose, CUBOID), goal,
                           options=EpisodeOptions(duration=0.3), platform="pybullet")
    assert res.steps == 300
    with pytest.raises(InvalidInputError):
        plan_and_execute(state, goal, platform="bullet")
    with pytest.raises(InvalidInputError):
        plan_and_execute(state, goal, platform=PyBulletPlatform("cube"))  # not the goal's object


def test_the_real_robot_adapter_runs_on_the_organisers_front_end(cube_platform):
    """RobotPlatform talks to any front end with the robot_interfaces calls: here the simulator's."""
    from rrc_opt.errors import MissingDependencyError
    from rrc_opt.model.robot_platform import RobotPlatform

    with pytest.raises(MissingDependencyError):
        RobotPlatform("cube")  # no robot software here
    q = np.tile([0.0, 0.9, -1.7], 3)
    cube_platform.reset(q)
    frontend = cube_platform.frontend
    frontend.append_desired_action(frontend.Action(torque=np.zeros(9)))
    robot = RobotPlatform("cube", frontend=frontend)
    assert isinstance(robot, Platform)
    with pytest.raises(InvalidInputError, match="measured"):
        robot.reset(q + 0.3)
    robot.reset(q)
    robot.set_pd_gains(3.0, 0.05)
    robot.set_torques_unchecked(3.0 * q)
    poses = np.empty((300, 7))
    robot.advance(300, None, poses)
    assert np.abs(robot.joint_positions() - q).max() < 0.1  # held near q (without gravity compensation)
    assert np.allclose(robot.fingertip_positions(), cube_platform.fingertip_positions(), atol=1e-6)
    seen = robot.object_pose()
    assert np.array_equal(poses[-1, :3], seen.position)  # no ground truth: the reward's pose is the tracker's
    assert 0.09 <= robot.time - robot.observed_at <= 0.19
