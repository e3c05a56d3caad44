"""Property-based tests of the task's and the robot's entry points: poses, objects, goals, states, goal
sampling, the reward, the kinematics and the IK.

Each test feeds 1000 generated argument sets, most with one or more bad arguments (see fuzz_inputs), and
checks that a call either returns a result of the documented type and shape or raises InvalidInputError
naming a bad argument.
"""

import json
import math

import fuzz_inputs as fz
import numpy as np
from fuzz_inputs import FUZZ, OBJ, Arg, calls, check_call, either, maps, values
from hypothesis import given

import rrc_opt
from rrc_opt import Goal, ObjectSpec, Pose, State
from rrc_opt.model.objects import get_object
from rrc_opt.planning.alignment import resting_orientation


@FUZZ
@given(args=calls({"position": fz.vector((3,), -10, 10)}, {"orientation": fz.quaternion()}))
def test_pose(args):
    failed, pose = check_call(Pose, args)
    if not failed:
        assert pose.position.shape == (3,) and pose.orientation.shape == (4,)
        assert abs(np.linalg.norm(pose.orientation) - 1.0) < 1e-12
        assert pose.matrix().shape == (4, 4) and np.all(np.isfinite(pose.matrix()))


NOT_A_TRANSFORM = either(
    fz.JUNK, fz.array((3, 3)), fz.array((4,)), values([np.full((4, 4), np.nan), np.zeros((4, 4))]),
    maps(fz.inside, lambda p: p.matrix() @ np.diag([1.5, 1.5, 1.5, 1.0])),  # scaled
    maps(fz.inside, lambda p: p.matrix() @ np.diag([1.0, 1.0, -1.0, 1.0])),  # a reflection
    maps(fz.inside, lambda p: p.matrix() + np.array([[0, 0, 0, 0]] * 3 + [[0.5, 0, 0, 0]])),  # not (0, 0, 0, 1) below
)


@FUZZ
@given(args=calls({"T": Arg(maps(fz.ANY_POSES.good, lambda p: p.matrix()), NOT_A_TRANSFORM)}))
def test_pose_from_matrix(args):
    failed, pose = check_call(Pose.from_matrix, args, positional=["T"])
    if not failed:
        assert isinstance(pose, Pose)
        np.testing.assert_allclose(pose.matrix(), np.asarray(args["T"][0]), atol=1e-9)


@FUZZ
@given(args=calls({"name": Arg(lambda rng: "o" + fz.text(rng), values(["", None, 1, True, b"x"])),
              "size": Arg(fz.array((3,), 1e-3, 0.2), either(fz.vector((3,)).bad, fz.array((3,), -0.2, 0.0))),
              "mass": fz.number(0.0, 10.0, low_open=True)},
             {"friction": fz.number(0.0, 2.0, low_open=True), "long_axis_cost": fz.flag()}))
def test_object_spec(args):
    failed, spec = check_call(ObjectSpec, args)
    if not failed:
        assert spec.size.shape == (3,) and spec.corners.shape == (8, 3) and spec.mass > 0 and spec.friction > 0
        assert isinstance(spec.long_axis_cost, bool)


@FUZZ
@given(args=calls({"obj": fz.OBJECTS}))
def test_get_object(args):
    failed, spec = check_call(get_object, args, aliases=OBJ)
    assert failed or isinstance(spec, ObjectSpec)


@FUZZ
@given(args=calls({"pose": fz.GOAL_POSES, "level": fz.LEVELS}, {"obj": fz.OBJECTS}))
def test_goal(args):
    failed, goal = check_call(Goal, args, aliases=OBJ)
    if not failed:
        assert goal.level in (1, 2, 3, 4) and type(goal.level) is int and isinstance(goal.obj, ObjectSpec)
        assert_same_goal(Goal.from_json(goal.to_json(), goal.obj), goal)


def assert_same_goal(a, b):
    assert a.level == b.level and a.obj == b.obj
    np.testing.assert_array_equal(a.pose.position, b.pose.position)
    np.testing.assert_allclose(a.pose.orientation, b.pose.orientation, rtol=0, atol=1e-15)


@FUZZ
@given(args=calls({"pose": fz.GOAL_POSES, "level": fz.LEVELS}, {"obj": fz.OBJECTS}))
def test_validate_goal(args):
    failed, out = check_call(rrc_opt.validate_goal, args, aliases=OBJ)
    assert failed or out is None


@FUZZ
@given(args=calls({"q": fz.vector((9,), -3, 3), "dq": fz.vector((9,), -10, 10), "object_pose": fz.ANY_POSES,
                   "obj": fz.OBJECTS}))
def test_state(args):
    failed, state = check_call(State, args, aliases=OBJ)
    if not failed:
        assert state.q.shape == state.dq.shape == (9,) and not state.q.flags.writeable


@FUZZ
@given(args=calls({"level": fz.LEVELS}, {"obj": fz.OBJECTS, "rng": fz.SEEDS}))
def test_sample_goal(args):
    failed, goal = check_call(rrc_opt.sample_goal, args, aliases=OBJ)
    if not failed:
        assert isinstance(goal, Goal) and goal.level == args["level"][0]
        rrc_opt.validate_goal(goal.pose, goal.level, goal.obj)


@FUZZ
@given(args=calls({}, {"obj": fz.OBJECTS, "rng": fz.SEEDS}))
def test_sample_initial_pose(args):
    failed, pose = check_call(rrc_opt.sample_initial_pose, args, aliases=OBJ)
    if not failed:
        obj = get_object(args.get("obj", ("cube", False))[0])
        assert isinstance(pose, Pose)
        assert abs(pose.transform(obj.corners)[:, 2].min()) < 1e-9  # resting on the floor


@FUZZ
@given(args=calls({"goal": fz.GOALS, "pose": fz.ANY_POSES}))
def test_evaluate_state(args):
    failed, cost = check_call(rrc_opt.evaluate_state, args)
    if not failed:
        assert isinstance(cost, float) and math.isfinite(cost) and cost >= 0.0


# Cube goals (inside the cuboid's workspace too: the cube is the larger object), in the RRC JSON format, and
# such texts with a field replaced by a bad value, or not such texts at all.
def _sampled(rng):
    return rrc_opt.sample_goal(rng.randint(1, 4), "cube", rng.randrange(100))



_BAD_FIELDS = {
    "difficulty": [None, True, False, 0, 5, 1.5, "1", [1], {}],
    "position": [None, 1, "x", [], [0.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.05], [0.0, 0.0, 0.2], [0, "a", 0]],
    "orientation": [None, 1, "x", [0, 0, 0, 0], [0, 0, 0, 2.0], [0, 0, 1], [0, 0, 0, "1"]],
}


def _goal_text(rng):
    """The RRC JSON of a sampled goal with one field replaced by a bad value."""
    d = _sampled(rng).to_dict()
    key = rng.choice(list(_BAD_FIELDS))
    (d if key == "difficulty" else d["goal"])[key] = rng.choice(_BAD_FIELDS[key])
    return json.dumps(d)


def _text(rng):
    """A sampled goal in the RRC JSON format, with its difficulty or (bare) without."""
    g = _sampled(rng)
    return rng.choice([g.to_json(), json.dumps(g.to_dict(), indent=2), g.to_json(bare=True)])


GOAL_TEXTS = Arg(
    _text,
    either(_goal_text, values([
        "{", "{}", '{"difficulty": 1}', '{"goal": {}}', "{1: 2}", " {nan}", "{" * 5000, '{"difficulty": 1, "goal": []}',
        '{"difficulty": 1, "goal": {"position": 1}}'])),
)
FIELDS = ("goal", "difficulty", "level", "position", "orientation")
GOAL_SOURCES = Arg(GOAL_TEXTS.good, either(
    GOAL_TEXTS.bad, values(["", "[1, 2]", "no/such/goal.json", "/", ".", 0, 1, 2, 5, -1, 2**40, None, 1.5,
                                     b"{}", b"goal.json", [1], {"difficulty": 1}])))


GOAL_LEVELS = Arg(values([1, 2, 3, 4, None]), fz.optional(fz.LEVELS).bad)


def judged_level(args, key):
    """``args`` with the source (or data) and the level judged together: a bare pose needs a level, a goal with
    its difficulty takes only the same one."""
    data, level = args[key], args.get("level", (None, False))
    if data[1] or level[1]:
        return args
    d = json.loads(data[0]) if isinstance(data[0], str) else data[0]
    if "difficulty" not in d and level[0] is None:
        return {**args, key: (data[0], True)}  # a bare pose without a level
    if "difficulty" in d and level[0] is not None and level[0] != d["difficulty"]:
        return {**args, "level": (level[0], True)}  # another level than the file's
    return args


@FUZZ
@given(args=calls({"source": GOAL_SOURCES}, {"obj": fz.OBJECTS, "level": GOAL_LEVELS}))
def test_goal_from_json(args):
    failed, goal = check_call(Goal.from_json, judged_level(args, "source"), aliases={**OBJ, "source": FIELDS})
    if not failed:
        assert isinstance(goal, Goal)
        assert_same_goal(Goal.from_json(goal.to_json(), goal.obj), goal)


def _loads(text):
    try:
        return json.loads(text)
    except (ValueError, RecursionError):
        return text


@FUZZ
@given(args=calls({"data": Arg(maps(GOAL_TEXTS.good, json.loads), either(
    maps(GOAL_TEXTS.bad, _loads), fz.JUNK, values([{}, {"goal": 1}, {"difficulty": 1}, {"a": None}])))},
    {"obj": fz.OBJECTS, "level": GOAL_LEVELS}))
def test_goal_from_dict(args):
    failed, goal = check_call(Goal.from_dict, judged_level(args, "data"), aliases={**OBJ, "data": FIELDS})
    assert failed or isinstance(goal, Goal)


@FUZZ
@given(args=calls({"finger": fz.integer(0, 2, cap=2), "target": fz.vector((3,), -0.3, 0.3)},
             {"seed": fz.optional(fz.vector((3,), -3, 3)), "tol": fz.number(0.0, 1e-2)}))
def test_ik_finger(args, robot):
    failed, res = check_call(robot.ik_finger, args)
    if not failed:
        assert res.q.shape == (3,) and isinstance(res.found, bool) and res.error >= 0.0
        if res.found:
            k = int(args["finger"][0])
            tip = robot.fingertip_positions(np.concatenate([res.q] * 3))[k]
            assert np.linalg.norm(tip - np.asarray(args["target"][0], dtype=float)) <= args.get(
                "tol", (1e-6, False))[0] + 1e-9


MASKS = Arg(lambda rng: [rng.random() < 0.7 for _ in range(3)] if rng.random() < 0.5 else np.array([True] * 3),
            values([[True, False], [], [0.5, 1.0, 0.0], ["yes", "no", "no"], [None, None, None], "abc",
                             [np.nan, 1.0, 1.0], 3, [2, 0, 1], np.ones(4, bool)]))


@FUZZ
@given(args=calls({"targets": fz.vector((3, 3), -0.3, 0.3)},
             {"seed": fz.optional(fz.vector((9,), -3, 3)), "active": fz.optional(MASKS), "tol": fz.number(0.0, 1e-2)}))
def test_ik(args, robot):
    failed, res = check_call(robot.ik, args)
    if not failed:
        assert res.q.shape == (9,) and isinstance(res.found, bool) and res.error >= 0.0


@FUZZ
@given(args=calls({"q": fz.vector((9,), -3, 3)}))
def test_kinematics(args, robot):
    """fingertip_positions, fingertip_jacobians, gravity_torques and within_limits, each with every
    generated argument set."""
    for method, shape in (("fingertip_positions", (3, 3)), ("fingertip_jacobians", (3, 3, 9)),
                          ("gravity_torques", (9,))):
        failed, out = check_call(getattr(robot, method), args, positional=["q"])
        assert failed or (out.shape == shape and np.all(np.isfinite(out)))
    failed, out = check_call(robot.within_limits, args, positional=["q"])
    assert failed or isinstance(out, bool)


@FUZZ
@given(args=calls({"q": fz.vector((9,), -3, 3), "dq": fz.vector((9,), -10, 10), "ddq": fz.vector((9,), -50, 50)}))
def test_inverse_dynamics(args, robot):
    failed, tau = check_call(robot.inverse_dynamics, args)
    if not failed:
        assert tau.shape == (9,) and np.all(np.isfinite(tau))


@FUZZ
@given(args=calls({"goal_orientation": fz.quaternion()},
                  {"obj": fz.OBJECTS, "start_orientation": fz.optional(fz.quaternion())}))
def test_resting_orientation(args):
    failed, q = check_call(resting_orientation, args, aliases=OBJ)
    if not failed:
        assert q.shape == (4,) and abs(np.linalg.norm(q) - 1.0) < 1e-9
