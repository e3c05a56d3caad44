"""Tests of the MuJoCo scene: agreement with the Pinocchio model, rest, PD tracking, input checks."""

import numpy as np
import pytest

from rrc_opt.errors import InvalidInputError
from rrc_opt.geometry import Pose, rotation_angle
from rrc_opt.model.mujoco_scene import (
    JOINT_NAMES,
    MujocoScene,
    SceneOptions,
    build_scene,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
)
from rrc_opt.model.objects import CUBE, CUBOID
from rrc_opt.model.trifinger import package_dir

# Measured: positions agree to ~1e-16 m and gravity torques to ~1e-16 N m (MuJoCo fuses the
# tip link into the lower link, which combines the inertias exactly); the bounds leave margin
# for round-off only.
TIP_TOL = 1e-9  # m
GRAVITY_TOL = 1e-12  # N m


@pytest.fixture(scope="module")
def scene():
    return build_scene("cube")


def test_structure(scene, robot):
    m = scene.model
    assert isinstance(scene, MujocoScene)
    assert m.nu == 9 and m.nq == 9 + 7 and m.nv == 9 + 6
    assert m.opt.timestep == 0.001
    jids = [m.joint(n).id for n in JOINT_NAMES]
    np.testing.assert_array_equal(m.jnt_range[jids, 0], robot.model.lowerPositionLimit)
    np.testing.assert_array_equal(m.jnt_range[jids, 1], robot.model.upperPositionLimit)
    assert m.jnt_limited[jids].all()
    np.testing.assert_array_equal(m.actuator_forcerange, np.tile([-0.396, 0.396], (9, 1)))
    assert m.actuator_forcelimited.all() and not m.actuator_ctrllimited.any()
    assert scene.pd_gains == (0.0, 0.0)  # plain torque motors
    body = m.body("object").id
    assert m.body_mass[body] == pytest.approx(CUBE.mass)
    np.testing.assert_allclose(m.body_inertia[body], np.diag(CUBE.inertia), rtol=1e-12)
    np.testing.assert_allclose(m.geom_size[m.geom("object").id], CUBE.half_size)
    assert m.geom_friction[m.geom("object").id, 0] == CUBE.friction
    # The robot's mass equals the URDF's (Pinocchio) mass.
    assert m.body_mass[1:-1].sum() == pytest.approx(sum(i.mass for i in robot.model.inertias), abs=1e-12)
    text = scene.summary()
    assert "actuators (9)" in text and "cube" in text and "0.001" in text


def test_meshes_from_the_package(scene):
    from rrc_opt.model import mujoco_scene
    from rrc_opt.model.trifinger import urdf_path

    files = mujoco_scene._mesh_files(urdf_path().read_text(), package_dir())
    assert set(files) == {"center_axis_sim.stl", "int_sim.stl", "motor_sim.stl", "prox-sim.stl",
                          "tip_link_sim.stl", "tip_sim.stl"}
    for p in files.values():
        assert p.is_absolute() and p.is_file() and package_dir() in p.parents
    m = scene.model
    assert m.nmesh == 5  # the four collision meshes of the URDF + the arena wall
    wall = m.geom("arena_wall").id
    assert m.geom_contype[wall] == 0 and m.geom_conaffinity[wall] == 0  # visual only
    assert sum(m.geom(i).name.startswith("wall_") for i in range(m.ngeom)) == 36


def test_fingertips_agree_with_pinocchio(scene, robot):
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(200):
        q = rng.uniform(robot.lower, robot.upper)
        scene.reset(q)
        worst = max(worst, np.abs(scene.fingertip_positions() - robot.fingertip_positions(q)).max())
    assert worst < TIP_TOL, worst


def test_gravity_agrees_with_pinocchio(scene, robot):
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(50):
        q = rng.uniform(robot.lower, robot.upper)
        # A non-zero velocity must not leak into the gravity torques.
        scene.reset(q, dq=rng.uniform(-5.0, 5.0, 9))
        worst = max(worst, np.abs(scene.gravity_torques() - robot.gravity_torques(q)).max())
    assert worst < GRAVITY_TOL, worst


def test_object_rests_and_fingers_hold(scene, robot):
    start = Pose([0.0, 0.0, 0.0325])
    scene.reset(robot.default_q, object_pose=start)
    tips0 = scene.fingertip_positions()
    for _ in range(500):
        scene.set_torques(scene.gravity_torques())
        scene.step()
    pose = scene.object_pose()
    assert abs(pose.position[2] - 0.0325) < 1e-3
    assert np.linalg.norm(pose.position[:2]) < 1e-3
    assert abs(abs(pose.orientation[3]) - 1.0) < 1e-6
    assert np.abs(scene.fingertip_positions() - tips0).max() < 3e-3
    assert scene.time == pytest.approx(0.5)


@pytest.mark.parametrize("obj", [CUBE, CUBOID])
def test_object_inertia_at_its_centre_and_resting_on_every_face(obj, robot):
    """The object's centre of mass and inertia frame are the box's: it rests on any of its faces, at any yaw."""
    from scipy.spatial.transform import Rotation

    sc = build_scene(obj)
    b = sc.model.body("object").id
    np.testing.assert_allclose(sc.model.body_ipos[b], 0.0, atol=1e-15)
    np.testing.assert_allclose(sc.model.body_inertia[b], np.diag(obj.inertia), rtol=1e-12)
    assert sc.model.body_mass[b] == pytest.approx(obj.mass)
    rng = np.random.default_rng(4)
    for down in Rotation.from_euler("xyz", [[0, 0, 0], [180, 0, 0], [90, 0, 0], [-90, 0, 0], [0, 90, 0], [0, -90, 0]],
                                    degrees=True):
        R = Rotation.from_euler("z", rng.uniform(0, 360), degrees=True) * down
        h = float(np.abs(R.apply(np.diag(obj.half_size))[:, 2]).max())
        start = Pose([0.03, -0.02, h], R.as_quat())
        sc.reset(robot.default_q, object_pose=start)
        for _ in range(5):
            sc.set_torques(sc.gravity_torques())
            sc.step(100)
        pose = sc.object_pose()
        assert np.linalg.norm(pose.position - start.position) < 1e-3
        assert abs(abs(pose.orientation @ start.orientation) - 1.0) < 1e-5


def test_pd_tracks_joint_target(scene, robot):
    # Target with the fingertips above the cube (z = 0.093 m): no contact on the way.
    q_des = np.tile([0.2, 1.1, -1.9], 3)
    kp, kd = 1.5, 0.08  # N m / rad, N m s / rad
    scene.reset(robot.default_q)
    for _ in range(1000):
        q, dq = scene.joint_positions(), scene.joint_velocities()
        applied = scene.set_torques(kp * (q_des - q) - kd * dq + scene.gravity_torques())
        assert np.all(np.abs(applied) <= 0.396)
        scene.step()
    assert np.abs(scene.joint_positions() - q_des).max() < 0.02


def test_set_torques_clips(scene, robot):
    scene.reset(robot.default_q)
    applied = scene.set_torques(np.full(9, 2.0))
    np.testing.assert_array_equal(applied, np.full(9, 0.396))
    np.testing.assert_array_equal(scene.data.ctrl[scene.actuator_ids], np.full(9, 0.396))


def test_quaternion_helpers_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        np.testing.assert_array_equal(quat_wxyz_to_xyzw(quat_xyzw_to_wxyz(q)), q)
        np.testing.assert_array_equal(quat_xyzw_to_wxyz(q), [q[3], q[0], q[1], q[2]])
    np.testing.assert_array_equal(quat_xyzw_to_wxyz([0, 0, 0, 1]), [1, 0, 0, 0])


def test_object_pose_round_trip(scene, robot):
    rng = np.random.default_rng(4)
    q = rng.normal(size=4)
    pose = Pose([0.05, -0.02, 0.08], q / np.linalg.norm(q))
    scene.reset(robot.default_q, object_pose=pose)
    got = scene.object_pose()
    np.testing.assert_allclose(got.position, pose.position, atol=1e-15)
    np.testing.assert_allclose(got.orientation, pose.orientation, atol=1e-15)
    np.testing.assert_allclose(scene.data.xquat[scene.model.body("object").id], quat_xyzw_to_wxyz(pose.orientation))


def test_cuboid_and_friction_override():
    s = build_scene(CUBOID, friction=0.8)
    m = s.model
    np.testing.assert_allclose(m.geom_size[m.geom("object").id], CUBOID.half_size)
    assert m.geom_friction[m.geom("object").id, 0] == 0.8
    assert s.object_pose().position[2] == pytest.approx(CUBOID.min_height)


@pytest.mark.parametrize(
    "call",
    [
        lambda s: s.set_torques(np.zeros(8)),
        lambda s: s.set_torques(np.r_[np.zeros(8), np.nan]),
        lambda s: s.set_torques(np.r_[np.zeros(8), np.inf]),
        lambda s: s.reset(np.zeros(3)),
        lambda s: s.reset(np.zeros(9), dq=np.full(9, np.nan)),
        lambda s: s.reset(np.zeros(9), object_pose=[0, 0, 0.1]),
        lambda s: s.step(0),
        lambda s: s.step(1.5),
    ],
)
def test_bad_input_raises(scene, call):
    with pytest.raises(InvalidInputError):
        call(scene)


@pytest.mark.parametrize(
    "kwargs",
    [{"obj": "sphere"}, {"timestep": 0.0}, {"joint_damping": -1.0}, {"friction": float("nan")}],
)
def test_bad_build_arguments(kwargs):
    with pytest.raises(InvalidInputError):
        build_scene(**kwargs)


def test_bad_quaternions():
    with pytest.raises(InvalidInputError):
        quat_xyzw_to_wxyz([0, 0, 1])
    with pytest.raises(InvalidInputError):
        quat_wxyz_to_xyzw([np.nan, 0, 0, 1])


def test_wall_stops_the_object(scene, robot):
    scene.reset(robot.default_q, object_pose=Pose([0.1, 0.0, 0.0325]))
    scene.data.qvel[scene.model.jnt_dofadr[scene.model.joint("object_joint").id]] = 1.0  # 1 m/s along +x
    reach = 0.0
    for _ in range(1000):
        scene.set_torques(scene.gravity_torques())
        scene.step()
        reach = max(reach, scene.object_pose().position[0])
    # Face at most a few mm (soft contact) beyond the ring's inner radius 0.195 m.
    assert 0.15 < reach < 0.195 - 0.0325 + 3e-3


def test_fast_readers_and_unchecked_torques(scene, robot):
    """The readers give what the checked constructors and index arrays give, as copies; set_torques_unchecked
    writes the motors as they are."""
    rng = np.random.default_rng(7)
    a = scene.model.jnt_qposadr[scene.model.joint("object_joint").id]
    for _ in range(20):
        q = rng.normal(size=4)
        scene.reset(robot.default_q + rng.normal(scale=0.1, size=9), rng.normal(scale=0.1, size=9),
                    Pose(rng.normal(scale=0.05, size=3) + [0, 0, 0.1], q / np.linalg.norm(q)))
        scene.step(3)
        qpos = scene.data.qpos
        expected = Pose(qpos[a : a + 3], quat_wxyz_to_xyzw(qpos[a + 3 : a + 7]))  # checked, renormalised
        got = scene.object_pose()
        np.testing.assert_array_equal(got.position, expected.position)
        np.testing.assert_array_equal(got.orientation, expected.orientation)  # to the bit
        for reader, index, buffer in ((scene.joint_positions, scene.qpos_adr, qpos),
                                      (scene.joint_velocities, scene.qvel_adr, scene.data.qvel)):
            values = reader()
            np.testing.assert_array_equal(values, buffer[index])
            values[:] = 7.0  # a copy: the scene is untouched
            assert not np.any(buffer[index] == 7.0)
        tau = rng.uniform(-0.3, 0.3, size=9)
        scene.set_torques_unchecked(tau)
        np.testing.assert_array_equal(scene.data.ctrl[scene.actuator_ids], tau)
    scene.data.qpos[a + 3 : a + 7] = [2.0, 0.0, 0.0, 0.0]  # not a unit quaternion: the checked Pose's error
    with pytest.raises(InvalidInputError, match="unit quaternion"):
        scene.object_pose()
    scene.reset(robot.default_q)


def test_motor_force_is_clamped_to_the_torque_limit(scene, robot):
    """Controls beyond the limit (set_torques_unchecked does not clip) give the limit's torque: the same
    motion as the clipped control."""
    ends = []
    for u in (np.full(9, 5.0), np.full(9, 0.396)):
        scene.reset(robot.default_q)
        scene.set_torques_unchecked(u)
        scene.step(50)
        ends.append(scene.joint_positions())
        np.testing.assert_allclose(scene.data.actuator_force, 0.396)
    np.testing.assert_array_equal(ends[0], ends[1])


@pytest.mark.parametrize("k", [1, 4])
def test_scene_pd_is_the_python_pd_loop(robot, k):
    """set_pd_gains + advance with a moving set point give the steps of a Python loop that computes
    clip(tau_ff + kp (q_ref(t) - q) + kd (dq_ref - dq)) before every step (to rounding); the object's qpos
    after each step goes to the buffer; the gains go back to zero."""
    kp, kd = 4.0, 0.03
    rng = np.random.default_rng(k)
    loop, pd = build_scene("cube"), build_scene("cube")
    q0 = robot.default_q
    dq_ref, ddq_ref = rng.normal(scale=0.3, size=(2, 9))
    tau_ff = rng.normal(scale=0.2, size=9)
    for sc in (loop, pd):
        sc.reset(q0, object_pose=Pose([0.0, 0.0, 0.1]))  # the object falls: its qpos changes every step
    pd.set_pd_gains(kp, kd)
    assert pd.pd_gains == (kp, kd) and loop.pd_gains == (0.0, 0.0)
    dt = float(pd.model.opt.timestep)
    poses = np.zeros((k, 7))
    a = pd.model.jnt_qposadr[pd.model.joint("object_joint").id]
    saturated = 0
    for period in range(60):
        t0 = period * k * dt
        pd.set_torques_unchecked(tau_ff + kp * (q0 + t0 * dq_ref) + kd * (dq_ref + t0 * ddq_ref))
        pd.advance(k, dt * (kp * dq_ref + kd * ddq_ref), poses)
        for j in range(k):
            t = t0 + j * dt
            tau = tau_ff + kp * (q0 + t * dq_ref - loop.joint_positions()) + kd * (
                dq_ref + t * ddq_ref - loop.joint_velocities())
            saturated += int(np.any(np.abs(tau) > 0.396))
            loop.set_torques(tau)
            loop.step()
            np.testing.assert_allclose(poses[j], loop.data.qpos[a : a + 7], atol=1e-12)
        np.testing.assert_allclose(pd.joint_positions(), loop.joint_positions(), atol=1e-12)
        np.testing.assert_allclose(pd.joint_velocities(), loop.joint_velocities(), atol=1e-9)
    assert saturated > 0  # the clamp was exercised
    pd.set_pd_gains(0.0, 0.0)
    assert pd.pd_gains == (0.0, 0.0)
    with pytest.raises(InvalidInputError):
        pd.set_pd_gains(-1.0, 0.0)


def _pinch_turn(robot, tip_condim):
    """Without gravity, fingers 0 and 240 pinch the cube across x with 1 N; then a torque of 1 mN m about x
    (the contact line) acts on it for 0.4 s. Returns the cube's rotation angle [rad] over that time."""
    scene = SceneOptions(tip_condim=tip_condim).build("cube")
    m, d = scene.model, scene.data
    m.opt.gravity[:] = 0.0
    centre, axis, reach = np.array([0.0, 0.0, 0.07]), np.array([1.0, 0.0, 0.0]), CUBE.half_size[0] + 0.012
    targets = robot.fingertip_positions(robot.default_q)
    targets[0], targets[2] = centre + reach * axis, centre - reach * axis
    ik = robot.ik(targets, active=[True, False, True])
    assert ik.found
    scene.reset(ik.q, object_pose=Pose(centre))
    scene.set_pd_gains(10.0, 0.05)
    body = m.body("object").id
    start = None
    for step in range(800):
        J = robot.fingertip_jacobians(scene.joint_positions())
        scene.set_torques_unchecked(J[0].T @ -axis + J[2].T @ axis + 10.0 * ik.q)  # 1 N inwards each
        if step == 400:
            start = scene.object_pose()
            d.xfrc_applied[body, 3:] = 1e-3 * axis
        scene.step()
    end = scene.object_pose()
    assert np.linalg.norm(end.position - centre) < 0.005  # still pinched
    return float(rotation_angle(end.orientation, start.orientation))


def test_pinch_resists_a_torque_about_its_contact_line_with_torsional_friction(robot):
    """Point contacts (condim 3) cannot resist a turn about the line through them; the fingertips' torsional
    friction (condim 4, SceneOptions) holds the cube against a small torque."""
    assert _pinch_turn(robot, 3) > 0.3
    assert _pinch_turn(robot, 4) < 0.05


def test_scene_options():
    """The world's options reach the model: the object's friction and mass (inertia scaled), the fingertip
    geoms' contact dimension, priority and friction; bad values are refused."""
    scene = SceneOptions(friction=0.3, mass=0.12, tip_condim=6, tip_torsional_friction=0.002).build("cube")
    m = scene.model
    body, geom = m.body("object").id, m.geom("object").id
    assert m.body_mass[body] == pytest.approx(0.12) and m.geom_friction[geom, 0] == pytest.approx(0.3)
    np.testing.assert_allclose(m.body_inertia[body], np.diag(CUBE.inertia) * 0.12 / CUBE.mass, rtol=1e-12)
    tips = [g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name.startswith("finger_lower_link")]
    assert len(tips) == 6
    for g in tips:
        assert m.geom_condim[g] == 6 and m.geom_priority[g] > m.geom_priority[geom]
        np.testing.assert_allclose(m.geom_friction[g], [0.3, 0.002, 1e-4])
    nominal = SceneOptions().build("cube").model  # torsional friction by default
    assert all(nominal.geom_condim[g] == 4 and nominal.geom_priority[g] > nominal.geom_priority[geom] for g in tips)
    np.testing.assert_allclose(nominal.geom_friction[tips[0]][:2], [CUBE.friction, 0.001])
    point = SceneOptions(tip_condim=3).build("cube").model
    assert all(point.geom_condim[g] == 3 and point.geom_priority[g] == 0 for g in tips)
    for bad in (dict(tip_condim=5), dict(tip_condim=True), dict(friction=0.0), dict(mass=-1.0),
                dict(tip_torsional_friction=float("nan"))):
        with pytest.raises(InvalidInputError):
            SceneOptions(**bad)


def _slide_on_tilted_floor(impratio: float, degrees: float) -> float:
    """How far [m] the cuboid, resting on the floor with gravity tilted by ``degrees`` (below its friction
    angle of 26.6 degrees), slides along the tilt in 3 s."""
    scene = build_scene("cuboid", impratio=impratio)
    scene.reset(np.tile([0.0, 0.9, -1.7], 3), object_pose=Pose([0.0, 0.0, 0.01]))
    tilt = np.radians(degrees)
    scene.model.opt.gravity[:] = [9.81 * np.sin(tilt), 0.0, -9.81 * np.cos(tilt)]
    scene.set_torques(scene.gravity_torques())
    scene.step(200)
    x0 = scene.object_pose().position[0]
    scene.step(3000)
    return float(scene.object_pose().position[0] - x0)


def test_a_resting_object_below_its_friction_limit_creeps_less_with_a_larger_impratio():
    """MuJoCo's soft friction lets an object loaded below its friction limit slide, at a speed about
    proportional to the load over ``impratio``: the friction of a real contact holds it still. At 15 degrees
    (the tangential load 54 % of the limit) the cuboid slides 0.2 mm in 3 s with impratio 10, a tenth of that
    with 100; held in a grasp for a minute, such creep amounts to millimetres."""
    slides = {imp: _slide_on_tilted_floor(imp, 15.0) for imp in (10.0, 100.0)}
    assert 0.0 < slides[100.0] < 0.03e-3 < 0.1e-3 < slides[10.0]
    assert slides[10.0] / slides[100.0] == pytest.approx(10.0, rel=0.3)
    assert abs(_slide_on_tilted_floor(100.0, 5.0)) < 0.5 * slides[100.0]  # about proportional to the load
    with pytest.raises(InvalidInputError, match="impratio"):
        build_scene("cube", impratio=0.0)
