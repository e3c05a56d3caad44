import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rrc_opt import CUBE, CUBOID, Goal, InvalidInputError, Pose, State, evaluate_state, sample_goal, sample_initial_pose
from rrc_opt.task import goal_cost, goal_costs, orientation_error
from rrc_opt.workspace import ARENA_RADIUS, MAX_HEIGHT


def test_reward_hand_computed_levels_1_to_3():
    for obj in (CUBE, CUBOID):
        for level in (1, 2, 3):
            h = obj.min_height
            goal_pos = {1: [0.05, 0.0, h], 2: [0.0, 0.0, h + 0.05], 3: [0.0, 0.05, 0.08]}[level]
            goal = Goal(Pose(goal_pos), level, obj)
            # 0.039 m off in x and 0.01 m off in z: (0.039/0.39 + 0.01/0.1)/2 = (0.1 + 0.1)/2 = 0.1
            actual = Pose(np.add(goal_pos, [0.039, 0.0, 0.01]), Rotation.from_euler("z", 1.0).as_quat())
            assert evaluate_state(goal, actual) == pytest.approx(0.1, abs=1e-12)
            assert evaluate_state(goal, goal.pose) == 0.0


def test_reward_hand_computed_level_4_cube():
    goal = Goal(Pose([0.0, 0.0, 0.06]), 4, CUBE)
    # Rotation of pi/2 about z, 0.078 m off in y: position (0.2 + 0)/2 = 0.1, orientation 0.5 -> 0.3.
    actual = Pose([0.0, 0.078, 0.06], Rotation.from_euler("z", np.pi / 2).as_quat())
    assert evaluate_state(goal, actual) == pytest.approx(0.3, abs=1e-12)
    # Rotation about an arbitrary axis by 0.3 rad: orientation error 0.3/pi.
    r = Rotation.from_rotvec(0.3 * np.array([1.0, 2.0, 2.0]) / 3.0)
    assert evaluate_state(goal, Pose([0, 0, 0.06], r.as_quat())) == pytest.approx(0.3 / np.pi / 2, abs=1e-12)


def test_reward_hand_computed_level_4_cuboid_long_axis_only():
    goal = Goal(Pose([0.0, 0.0, 0.06]), 4, CUBOID)
    # Rotation about the long (y) axis is free.
    spin = Pose([0.0, 0.0, 0.06], Rotation.from_euler("y", 1.2).as_quat())
    assert evaluate_state(goal, spin) == pytest.approx(0.0, abs=1e-12)
    # Turning the long axis by pi/2 (about z) costs (0 + 0.5)/2.
    turn = Pose([0.0, 0.0, 0.06], Rotation.from_euler("z", np.pi / 2).as_quat())
    assert evaluate_state(goal, turn) == pytest.approx(0.25, abs=1e-12)
    # The cube's cost does see the spin about y: (0 + 1.2/pi)/2.
    goal_cube = Goal(Pose([0.0, 0.0, 0.06]), 4, CUBE)
    assert evaluate_state(goal_cube, spin) == pytest.approx(1.2 / np.pi / 2, abs=1e-12)


@pytest.mark.parametrize("obj", [CUBE, CUBOID], ids=["cube", "cuboid"])
@pytest.mark.parametrize("level", [1, 2, 3, 4])
def test_sampled_goals_valid_for_level(obj, level):
    rng = np.random.default_rng(level)
    for _ in range(300):
        g = sample_goal(level, obj, rng)
        corners = g.pose.transform(obj.corners)
        assert np.hypot(corners[:, 0], corners[:, 1]).max() <= ARENA_RADIUS + 1e-9
        assert corners[:, 2].min() >= -1e-9
        z = g.pose.position[2]
        assert z <= MAX_HEIGHT + 1e-12
        if level == 1:
            assert z == pytest.approx(obj.min_height)
            assert corners[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        elif level == 2:
            np.testing.assert_allclose(g.pose.position, [0, 0, obj.min_height + 0.05])
        elif level == 3:
            assert obj.min_height <= z
        assert g.level == level and g.obj == obj


def test_level4_orientations_cover_rotation_space():
    rng = np.random.default_rng(0)
    quats = np.array([sample_goal(4, CUBE, rng).pose.orientation for _ in range(2000)])
    # A uniform rotation is a uniform unit quaternion: w has density (2/pi) sqrt(1 - w^2), so E[|w|] = 4 / (3 pi).
    assert np.mean(np.abs(quats[:, 3])) == pytest.approx(4 / (3 * np.pi), abs=0.02)


@pytest.mark.parametrize("obj", [CUBE, CUBOID], ids=["cube", "cuboid"])
def test_initial_pose_rests_on_floor(obj):
    rng = np.random.default_rng(3)
    ups = set()
    for _ in range(300):
        p = sample_initial_pose(obj, rng)
        corners = p.transform(obj.corners)
        assert corners[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        assert np.hypot(corners[:, 0], corners[:, 1]).max() <= ARENA_RADIUS + 1e-9
        # Which object axis points up.
        ups.add(int(np.argmax(np.abs(p.rotation[2]))) * 2 + int(p.rotation[2][np.argmax(np.abs(p.rotation[2]))] < 0))
    expected = 6 if obj is CUBE else 4  # the cuboid never stands on an end
    assert len(ups) == expected


def test_sampling_is_deterministic():
    a = sample_goal(4, CUBE, np.random.default_rng(7))
    b = sample_goal(4, CUBE, 7)
    assert a.pose == b.pose


def test_goal_json_round_trip(tmp_path):
    g = sample_goal(4, CUBOID, 1)
    text = g.to_json()
    data = json.loads(text)
    assert set(data) == {"difficulty", "goal"} and data["difficulty"] == 4
    back = Goal.from_json(text, obj="cuboid")
    np.testing.assert_allclose(back.pose.position, g.pose.position)
    np.testing.assert_allclose(back.pose.orientation, g.pose.orientation)
    path = tmp_path / "goal.json"
    g.to_json(path)
    assert Goal.from_json(path, obj=CUBOID).pose == back.pose


@pytest.mark.parametrize(
    "make",
    [
        lambda: Pose([0.0, 0.0]),
        lambda: Pose([0.0, np.nan, 0.0]),
        lambda: Pose([0.0, 0.0, np.inf]),
        lambda: Pose([0, 0, 0], [0, 0, 0, 0]),
        lambda: Pose([0, 0, 0], [0, 0, 0, 2]),
        lambda: Pose([0, 0, 0], [0, 0, 1]),
        lambda: Goal(Pose([0, 0, 0.05]), 5),
        lambda: Goal(Pose([0, 0, 0.05]), 0),
        lambda: Goal(Pose([0, 0, 0.05]), 4, "sphere"),
        lambda: Goal(Pose([0.19, 0, 0.05]), 4),  # a corner outside the arena
        lambda: Goal(Pose([0.0, 0, 0.2]), 3),  # too high
        lambda: Goal(Pose([0.0, 0, 0.01]), 1),  # the cube would sink into the floor
        lambda: sample_goal(2.5, CUBE, 0),
        lambda: sample_goal(1, "ball", 0),
        lambda: sample_goal(1, CUBE, "seed"),
        lambda: State(np.zeros(8), np.zeros(9), Pose([0, 0, 0.0325]), CUBE),
        lambda: State(np.zeros(9), np.full(9, np.nan), Pose([0, 0, 0.0325]), CUBE),
        lambda: Goal.from_json('{"difficulty": 1}'),
        lambda: Goal.from_json("{not json"),
    ],
)
def test_bad_input_raises_typed_error(make):
    with pytest.raises(InvalidInputError):
        make()


def test_error_names_valid_range():
    with pytest.raises(InvalidInputError, match=r"\(1, 2, 3, 4\)"):
        sample_goal(7, CUBE, 0)
    with pytest.raises(InvalidInputError, match="cube"):
        Goal(Pose([0, 0, 0.05]), 1, "ball")


def test_orientation_error_range():
    rng = np.random.default_rng(5)
    g = sample_goal(4, CUBE, rng)
    for _ in range(100):
        e = orientation_error(g, Rotation.random(random_state=rng).as_quat())
        assert 0.0 <= e <= 1.0


@pytest.mark.parametrize("obj", [CUBE, CUBOID])
@pytest.mark.parametrize("level", [1, 2, 3, 4])
def test_vectorised_costs_are_the_scalar_cost(obj, level):
    """goal_costs on a batch of poses (quaternions slightly off unit, as a simulator keeps them) equals
    goal_cost pose by pose on the normalised quaternions."""
    rng = np.random.default_rng(level)
    goal = sample_goal(level, obj, rng)
    P = rng.uniform([-0.2, -0.2, 0.0], [0.2, 0.2, 0.1], size=(50, 3))
    Q = Rotation.random(50, random_state=rng).as_quat() * rng.uniform(0.999, 1.001, size=(50, 1))
    Q[0] = goal.pose.orientation  # at the goal's orientation: angle 0
    P[0] = goal.pose.position
    scalar = goal_cost(goal)
    expected = [scalar(p, q / np.linalg.norm(q)) for p, q in zip(P, Q)]
    np.testing.assert_allclose(goal_costs(goal)(P, Q), expected, rtol=1e-12, atol=1e-12)
    assert goal_costs(goal)(P[:1], Q[:1])[0] == pytest.approx(0.0, abs=1e-8)  # acos near 1: sqrt(eps)
    with pytest.raises(InvalidInputError):
        goal_costs("goal")
