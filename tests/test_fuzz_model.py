"""Property-based tests of the model's entry points: the collision model and the MuJoCo scene.

Each test feeds 1000 generated argument sets, most with one or more bad arguments (see fuzz_inputs), and
checks that a call either returns a result of the documented type and shape or raises InvalidInputError
naming a bad argument. The models are built once per module; the scene builder's generated arguments are
almost all bad, so that few scenes are compiled.
"""

import math

import fuzz_inputs as fz
import numpy as np
import pytest
from fuzz_inputs import FUZZ, OBJ, Arg, calls, check_call, values
from hypothesis import given

from rrc_opt import CUBE, Pose, TriFinger
from rrc_opt.geometry import quat_to_matrix
from rrc_opt.model.collision import CollisionModel
from rrc_opt.model.mujoco_scene import MujocoScene, SceneOptions, build_scene
from rrc_opt.model.observation import FilterOptions, ObservationModel, ObservedPlatform, PoseFilter
from rrc_opt.model.perturb import Fault

JOINTS = fz.vector((9,), -3.0, 3.0)
DEFAULT_Q = TriFinger.load().default_q


@pytest.fixture(scope="module")
def collision(robot):
    return CollisionModel(robot, "cube")


@pytest.fixture(scope="module")
def scene():
    return build_scene("cube")


NAMES = ("upper", "middle", "lower", "tip")
PAIRS = Arg(
    values([None, CollisionModel.tip_contacts(), CollisionModel.tips_on_floor([0, 2]), [("tip_0", "object")],
            [("object", "tip_120"), ("tip_240", "floor")], frozenset(), []]),
    values([5, "tip_0", [5], [("tip_0",)], [("tip_0", "wall")], [("upper_0", "upper_120")], [None],
            [("tip_0", "object", "floor")], frozenset({frozenset({"tip_0", "nothing"})}), {"tip_0": 1},
            [["tip_0", "tip_0"]]]),
)
POSES_OR_NONE = fz.optional(fz.ANY_POSES)


@FUZZ
@given(args=calls({"q": JOINTS}, {"object_pose": POSES_OR_NONE, "allowed": PAIRS}))
def test_collision_queries(args, collision):
    """in_collision, min_distance, distances and colliding_pairs, each with every generated argument set."""
    failed, hit = check_call(collision.in_collision, args)
    assert failed or isinstance(hit, bool)
    failed, out = check_call(collision.min_distance, args)
    if not failed:
        d, pair = out
        assert not math.isnan(d) and isinstance(pair, tuple) and len(pair) == 2
    failed, out = check_call(collision.distances, args)
    if not failed:  # (a link above the wall's top is infinitely clear of it)
        assert out and all(math.isfinite(v) or (v == math.inf and b == "wall") for (_, b), v in out.items())
    failed, out = check_call(collision.colliding_pairs, args)
    if not failed:
        assert all(isinstance(p, tuple) and len(p) == 2 for p in out) and bool(out) == hit


@FUZZ
@given(args=calls({"robot": fz.instance_of(values([TriFinger.load()])), "obj": fz.OBJECTS},
                  {"margin": fz.number(0.0, 0.01)},
                  valid_every=20))
def test_collision_model(args):
    failed, model = check_call(CollisionModel, args, aliases=OBJ)
    if not failed:
        assert model.margin == args.get("margin", (0.001, False))[0] and isinstance(model.in_collision(
            model.robot.default_q), bool)


TIP_FRICTION = Arg(lambda rng: (rng.uniform(0, 0.01), rng.uniform(0, 0.001)),
                   values([(0.001,), (0.001, 0.0001, 0.0), "ab", None, 0.001, (math.nan, 0.0),
                                    (-0.001, 0.0), ("a", "b"), (True, False)]))


@FUZZ
@given(args=calls({}, {"obj": fz.OBJECTS, "timestep": fz.number(0.0, 0.002, low_open=True),
                       "joint_damping": fz.number(0.0, 0.05),
                       "friction": fz.optional(fz.number(0.0, 2.0, low_open=True)),
                       "mass": fz.optional(fz.number(0.0, 1.0, low_open=True)),
                       "tip_condim": Arg(values([3, 4, 6, np.int64(4)]), values([0, 1, 2, 5, 3.0, True, "3", None])),
                       "tip_friction": TIP_FRICTION}, valid_every=40))
def test_build_scene(args):
    failed, scene = check_call(build_scene, args, aliases=OBJ)
    if not failed:
        assert isinstance(scene, MujocoScene) and scene.joint_positions().shape == (9,)


@FUZZ
@given(args=calls({"q": JOINTS}, {"dq": fz.optional(fz.vector((9,), -10, 10)), "object_pose": POSES_OR_NONE}))
def test_scene_reset(args, scene):
    failed, _ = check_call(scene.reset, args)
    if not failed:
        assert scene.time == 0.0 and isinstance(scene.object_pose(), Pose)
        assert scene.fingertip_positions().shape == (3, 3) and scene.gravity_torques().shape == (9,)


@FUZZ
@given(args=calls({"tau": fz.vector((9,), -1.0, 1.0), "n": fz.integer(1, 5)}))
def test_scene_set_torques_and_step(args, scene):
    """set_torques with the generated torques, then step with the generated number of steps."""
    n = args.pop("n")
    scene.reset(DEFAULT_Q)
    failed, applied = check_call(scene.set_torques, args)
    if not failed:
        assert applied.shape == (9,) and np.all(np.abs(applied) <= scene.torque_limit)
    failed, _ = check_call(scene.step, {"n": n})
    if not failed:
        assert scene.time == pytest.approx(n[0] * scene.model.opt.timestep)
        assert isinstance(scene.object_pose(), Pose) and np.all(np.isfinite(scene.joint_positions()))


@FUZZ
@given(args=calls({"kp": fz.number(0.0, 20.0), "kd": fz.number(0.0, 1.0)}))
def test_scene_pd_gains(args, scene):
    failed, _ = check_call(scene.set_pd_gains, args)
    if not failed:
        assert scene.pd_gains == (float(args["kp"][0]), float(args["kd"][0]))
    scene.set_pd_gains(0.0, 0.0)


@FUZZ
@given(args=calls({}, {"friction": fz.optional(fz.number(0.0, 2.0, low_open=True)),
                       "mass": fz.optional(fz.number(0.0, 1.0, low_open=True)),
                       "tip_condim": Arg(values([3, 4, 6]), values([0, 5, 3.0, True, "4", None])),
                       "tip_torsional_friction": fz.number(0.0, 0.01), "tip_rolling_friction": fz.number(0.0, 0.001),
                       "impratio": fz.number(0.0, 1000.0, low_open=True)}))
def test_scene_options(args):
    failed, opts = check_call(SceneOptions, args)
    assert failed or isinstance(opts, SceneOptions)


def _rotation(rng):
    q = fz.unit_quaternion(rng)
    return quat_to_matrix(q / np.linalg.norm(q)).tolist()


def _not_a_rotation(rng):
    return rng.choice([np.eye(3) * 2.0, -np.eye(3), np.zeros((3, 3)), fz.bad_array((3, 3))(rng)])


@pytest.fixture(scope="module")
def pose_filter():
    return PoseFilter(CUBE)


@FUZZ
@given(args=calls({"position": fz.vector((3,), -0.3, 0.3), "rotation": Arg(_rotation, _not_a_rotation),
                   "t": Arg(fz.floats_in(0.0, 100.0), values([math.nan, math.inf, "1", None, True])),
                   "confidence": fz.number(0.0, 1.0, cap=1.0)}))
def test_pose_filter_update(pose_filter, args):
    pose_filter.reset(Pose([0.0, 0.0, 0.1]), 0.0)
    failed, _ = check_call(pose_filter.update, args)
    p, R = pose_filter.world()
    assert np.all(np.isfinite(p)) and np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    if failed:  # a refused frame changes nothing
        assert np.array_equal(p, [0.0, 0.0, 0.1]) and np.array_equal(R, np.eye(3)) and pose_filter.confidence == 1.0


@FUZZ
@given(args=calls({"inner": Arg(values(["scene"]), values([None, "mujoco", 1, object()])),
                   "model": Arg(values(["exact", "cube", "cuboid", "tracker", ObservationModel(camera_rate=5.0)]),
                                values(["camera", None, 3, "Tracker", FilterOptions()]))},
                  {"seed": Arg(values([0, 7, 2**31, np.int64(3)]), values([-1, 1.5, "0", None, True]))}))
def test_observed_platform(args, scene):
    args = {k: ((scene if v == "scene" else v), bad) for k, (v, bad) in args.items()}
    failed, sim = check_call(ObservedPlatform, args, aliases={"model": ("observation",), "seed": ("rng",)})
    if not failed:
        sim.reset(DEFAULT_Q)
        assert sim.object_pose().position.shape == (3,) and sim.joint_positions().shape == (9,)
        assert 0.0 <= sim.pose_confidence <= 1.0


@FUZZ
@given(args=calls({"active": Arg(values([None, [True, True, True], np.array([1, 0, 1], dtype=bool), (False,) * 3]),
                                 values([[True, True], "all", [1.5, 0, 0], 3]))}))
def test_observed_platform_grasped(args, observed):
    check_call(observed.grasped, args)


@pytest.fixture(scope="module")
def observed(scene):
    sim = ObservedPlatform(scene, "cube", seed=0)
    sim.reset(DEFAULT_Q)
    return sim


@FUZZ
@given(args=calls({"value": Arg(values([Fault("knock", 1.0), {"kind": "drop", "time": 0.5},
                                        {"kind": "block", "time": 2.0, "finger": 2, "duration": 0.1}]),
                                values([None, "knock", ("knock", 1.0), {"kind": "knock"}, {"kind": 1, "time": 1.0},
                                        {"kind": "knock", "time": 1.0, "force": 2.0}]))}))
def test_fault_of(args):
    failed, fault = check_call(Fault.of, args, aliases={"value": ("fault", "Fault")})
    assert failed or isinstance(fault, Fault)
