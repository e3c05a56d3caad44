"""Property-based tests of the platforms by name and the PyBullet platform (the organisers' simulator; skipped
without ``trifinger_simulation``). Each PyBullet platform costs a simulator of its own: almost every generated
argument set is bad, and the valid resets reuse one platform."""

import fuzz_inputs as fz
import numpy as np
import pytest
from fuzz_inputs import FUZZ, OBJ, Arg, calls, check_call, values
from hypothesis import given

from rrc_opt import Pose
from rrc_opt.model.platform import Platform, make_platform

NAMES = Arg(values(["mujoco"]),  # ("pybullet": below, one platform for the module)
            values(["MuJoCo", "mujoco ", "bullet", "", None, 1, True, b"mujoco", ("mujoco",)]))


@FUZZ
@given(args=calls({"name": NAMES, "obj": fz.OBJECTS}, valid_every=25))
def test_make_platform(args):
    failed, platform = check_call(make_platform, args, aliases={**OBJ, "name": ("platform",)})
    assert failed or (isinstance(platform, Platform) and platform.joint_positions().shape == (9,))


@pytest.fixture(scope="module")
def pybullet_platform():
    pytest.importorskip("trifinger_simulation")
    from rrc_opt.model.pybullet_platform import PyBulletPlatform

    return PyBulletPlatform("cube")


@FUZZ
@given(args=calls({}, {"obj": fz.OBJECTS, "camera_delay_steps": fz.integer(0, 200)}, valid_every=200))
def test_pybullet_platform(args, pybullet_platform):
    from rrc_opt.model.pybullet_platform import PyBulletPlatform

    failed, platform = check_call(PyBulletPlatform, args, aliases=OBJ)
    assert failed or isinstance(platform.object_pose(), Pose)


@FUZZ
@given(args=calls({"q": fz.vector((9,), -1.0, 1.5)}, {"dq": fz.optional(fz.vector((9,), -1, 1)),
                                                      "object_pose": fz.optional(fz.ANY_POSES)}, valid_every=100))
def test_pybullet_reset(args, pybullet_platform):
    failed, _ = check_call(pybullet_platform.reset, args)
    if not failed:
        assert pybullet_platform.joint_positions().shape == (9,) and np.all(np.isfinite(
            pybullet_platform.true_object_pose().position))
